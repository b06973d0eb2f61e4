"""Issue 38, row 4: ``indoorpose track --realtime`` on a 30 fps replay: frames dropped, and each frame's latency.

A walk made by ``indoorpose simulate walk`` (BC129, 1296x730 PNG files, noise 2-4, ``--frames`` at 30 fps, ``--seed``)
is replayed at the rate of its stamps, as a camera would deliver it; the tracker takes the newest frame whenever it
is free (``LatestFrame``), and a frame replaced before it was taken is dropped.

1. The whole command, ``--runs`` times as a user runs it: the drops it reports.
2. The same pipeline in this process (``LatestFrame`` over the folder, ``track_frames``): per frame, its age at its
   pose (from its stamp on the replay's clock, which starts when the tracker takes the first frame) and the time
   from when the tracker took it to its pose;
   their median, 99th percentile and maximum, by how the frame was searched (tracked or in full). Flat means the
   99th percentile stays within a frame interval (33 ms).

Target: no frame dropped while tags are in view; the latency flat.

    python benchmarks/realtime_drops.py [--frames 180] [--seed 7] [--runs 3] [--json OUT]
"""

from __future__ import annotations

import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _util import parser, table, write_json


def _command_drops(folder: Path, out: Path) -> tuple[int, int]:
    """``(dropped, frames)`` that ``indoorpose track --realtime`` reports for the walk in ``folder``."""
    done = subprocess.run([sys.executable, "-m", "indoorpose", "track", str(folder / "frames"), "--map",
                           str(folder / "site.yaml"), "--camera", str(folder / "camera.yaml"), "--out", str(out),
                           "--realtime", "--quiet"], capture_output=True, text=True, check=True)
    m = re.search(r"realtime: (\d+) of (\d+) frames dropped", done.stderr)
    if m is None:
        raise RuntimeError(f"track --realtime said nothing of drops: {done.stderr[-1000:]}")
    return int(m.group(1)), int(m.group(2))


def _latencies(folder: Path):
    """Per frame taken: ``(detection, age at the pose s, time in the tracker s)``, and the drops."""
    from indoorpose.camera import Camera
    from indoorpose.kernels import use_compiled_kernels
    from indoorpose.localization.localize import Localizer
    from indoorpose.pipeline.track import track_frames
    from indoorpose.readers.frame_readers import LatestFrame
    from indoorpose.readers.sources import FolderSource, FrameSource
    from indoorpose.sitemap import SiteMap

    use_compiled_kernels()  # as the command
    loc = Localizer(SiteMap.load(folder / "site.yaml"), Camera.load(folder / "camera.yaml"))
    loc.warm_up()
    src = LatestFrame(FolderSource(sorted(str(p) for p in (folder / "frames").iterdir())), pace=True)
    taken: list[float] = []

    class Noted(FrameSource):
        """The replay, each frame's take time noted."""

        def __iter__(self):
            for f in src:
                taken.append(time.monotonic())
                yield f

    rows = []
    t_stamp = None
    for tf in track_frames(Noted(), loc):
        now = time.monotonic()
        if t_stamp is None:  # the replay's clock: the first frame was delivered when the tracker took it
            t_stamp = tf.stamp_s
        rows.append((tf.detection, now - (taken[0] + tf.stamp_s - t_stamp), now - taken[-1]))
    return rows, src.dropped, src.delivered


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=180)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--runs", type=int, default=3)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "walk"
        subprocess.run([sys.executable, "-m", "indoorpose", "simulate", "walk", "--out", str(folder), "--frames",
                        str(args.frames), "--seed", str(args.seed), "--quiet"], check=True, capture_output=True)
        drops = [_command_drops(folder, Path(tmp) / f"rt{k}.jsonl") for k in range(args.runs)]
        rows, dropped, delivered = _latencies(folder)
    print(f"track --realtime, a {args.frames}-frame walk at 30 fps (simulate walk --seed {args.seed}, 1296x730 PNG)")
    print("the command: " + ", ".join(f"{d} of {n} dropped" for d, n in drops))
    out_rows, stats = [], {}
    for kind in ("tracked", "full", "all"):
        sel = [r for r in rows if kind == "all" or r[0] == kind]
        if not sel:
            continue
        age, busy = 1e3 * np.array([r[1] for r in sel]), 1e3 * np.array([r[2] for r in sel])
        stats[kind] = {"frames": len(sel), "age_ms": [float(np.median(age)), float(np.percentile(age, 99)),
                                                     float(age.max())],
                       "busy_ms": [float(np.median(busy)), float(np.percentile(busy, 99)), float(busy.max())]}
        out_rows.append([kind, len(sel), *(f"{v:.1f}" for v in stats[kind]["age_ms"]),
                         *(f"{v:.1f}" for v in stats[kind]["busy_ms"])])
    print(f"in this process: {dropped} of {delivered} dropped; per frame taken, ms")
    print(table(["searched", "frames", "age p50", "age p99", "age max", "tracker p50", "tracker p99", "tracker max"],
                out_rows))
    flat = stats["all"]["age_ms"][1] <= 1e3 / 30
    none = all(d == 0 for d, _ in drops) and dropped == 0
    print(f"target: no frame dropped: {'met' if none else 'NOT met'}; latency flat (p99 age <= 33 ms): "
          f"{'met' if flat else 'NOT met'}")
    write_json(args.json, {"command_drops": drops, "in_process": {"dropped": dropped, "delivered": delivered},
                           "latency": stats})
    return 0


if __name__ == "__main__":
    sys.exit(main())
