"""Per-frame cost of the live Foxglove view (``track --foxglove``) against the same ``track`` run without it.

The frames: a walk around seed 002's room BC129 (44 tags) rendered at 1296x730 (lens distortion, pixel noise
2-4), written as PNG files. Every method tracks the same files with the defaults (marker tracking, frames read
ahead on a second thread), as ``indoorpose track`` does:

- ``track``: no view;
- ``--foxglove``, no viewer: the server runs, nobody is connected (nothing is built);
- ``--foxglove``, one viewer: a WebSocket client on localhost subscribed to every channel, draining what it is
  sent (the cost a user watching the run pays: the JPEG of each frame, the scene, the annotations);
- ``--foxglove-mcap``: recording the same channels to an MCAP file, no server.

The methods run in turn, in rotating order, ``--rounds`` times; the time per frame is the median round's wall
time divided by the frames; the ratio is to ``track`` without a view in the same rounds.

    python benchmarks/foxglove_cost.py [--frames 120] [--rounds 3] [--json OUT]
"""

from __future__ import annotations

import asyncio
import json
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from _util import parser, single_core, table, write_json


class _Viewer(threading.Thread):
    """A Foxglove WebSocket client subscribed to every channel, counting what it receives."""

    def __init__(self, port: int, n_channels: int) -> None:
        super().__init__(daemon=True)
        self.port, self.n_channels = port, n_channels
        self.subscribed = threading.Event()
        self.stop = threading.Event()
        self.messages = 0
        self.bytes = 0

    def run(self) -> None:
        asyncio.run(self._run())

    async def _run(self) -> None:
        import websockets

        async with websockets.connect(f"ws://127.0.0.1:{self.port}", subprotocols=["foxglove.sdk.v1"],
                                      max_size=None) as ws:
            channels = []
            while not self.stop.is_set():
                try:
                    msg = await asyncio.wait_for(ws.recv(), 0.1)
                except asyncio.TimeoutError:
                    continue
                if isinstance(msg, str):
                    d = json.loads(msg)
                    if d["op"] == "advertise":
                        channels += [c["id"] for c in d["channels"]]
                        if len(channels) >= self.n_channels and not self.subscribed.is_set():
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                                {"id": i, "channelId": c} for i, c in enumerate(channels)]}))
                            await asyncio.sleep(0.5)
                            self.subscribed.set()
                else:
                    self.messages += 1
                    self.bytes += len(msg)


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=120, help="frames of the walk")
    p.add_argument("--rounds", type=int, default=3)
    args = p.parse_args()
    single_core()
    import cv2
    from tqdm import tqdm

    from indoorpose.localization.localize import Localizer
    from indoorpose.outputs.foxglove_view import FOXGLOVE_TOPICS, FoxgloveView
    from indoorpose.pipeline.track import TrackConfig, track_frames
    from indoorpose.readers.frame_readers import ReadAhead
    from indoorpose.readers.sources import FolderSource
    from indoorpose.sim.sequences import bc129_walk

    bar = tqdm(total=args.frames, desc="rendering the walk", file=sys.stderr, leave=False, disable=None)
    site, cam, frames = bc129_walk(args.frames, np.random.default_rng(0), progress=lambda: bar.update(1))
    bar.close()
    with tempfile.TemporaryDirectory() as tmp:
        paths = []
        for f in frames:
            paths.append(str(Path(tmp) / f"{f.index:05d}.png"))
            cv2.imwrite(paths[-1], f.image)

        def run(view_kind: str) -> dict:
            loc = Localizer(site, cam)
            fox = viewer = None
            if view_kind in ("no viewer", "one viewer"):
                fox = FoxgloveView(site, cam, port=0)
            elif view_kind == "mcap":
                fox = FoxgloveView(site, cam, port=None, mcap=Path(tmp) / "rec.mcap")
            if view_kind == "one viewer":
                viewer = _Viewer(fox.port, len(FOXGLOVE_TOPICS))
                viewer.start()
                if not viewer.subscribed.wait(10):
                    raise RuntimeError("the viewer did not subscribe")
            t0 = time.perf_counter()
            t_frame = t0
            located = 0
            for tf in track_frames(ReadAhead(FolderSource(paths, 30.0)), loc, TrackConfig(),
                                   with_images=fox is not None):
                located += tf.result.ok
                if fox is not None:
                    now = time.perf_counter()
                    fox.log(tf, tf.image, now - t_frame)
                    t_frame = now
            wall = time.perf_counter() - t0
            out = {"wall_s": wall, "located": located}
            if viewer is not None:  # let the last messages arrive, then hang up before the server stops
                time.sleep(0.3)
                viewer.stop.set()
                viewer.join(5)
                out.update(messages=viewer.messages, bytes=viewer.bytes)
            if fox is not None:
                fox.close()
            if view_kind == "mcap":
                out["mcap_bytes"] = (Path(tmp) / "rec.mcap").stat().st_size
            return out

        methods = {"track": "none", "track --foxglove, no viewer": "no viewer",
                   "track --foxglove, one viewer subscribed to all": "one viewer",
                   "track --foxglove-mcap (recording, no server)": "mcap"}
        run("none")  # compile the Numba kernels before timing
        names = list(methods)
        results: dict[str, list[dict]] = {n: [] for n in names}
        for r in range(args.rounds):
            for name in names[r % len(names):] + names[:r % len(names)]:  # rotating order
                results[name].append(run(methods[name]))
    n = len(frames)
    ms = {m: 1e3 * float(np.median([x["wall_s"] for x in res])) / n for m, res in results.items()}
    rows, out = [], {}
    for name in names:
        last = results[name][-1]
        sent = last.get("bytes", last.get("mcap_bytes"))
        rows.append([name, f"{ms[name]:.1f}", f"{ms[name] / ms['track']:.2f}x", last["located"],
                     "-" if sent is None else f"{sent / n / 1024:.0f}"])
        out[name] = {"ms_per_frame": ms[name], "ratio_to_track": ms[name] / ms["track"], "located": last["located"],
                     "kib_per_frame": None if sent is None else sent / n / 1024,
                     "messages": last.get("messages")}
    print(f"track on a walk around BC129: {n} frames of 1296x730 (noise 2-4), PNG files; median of {args.rounds} "
          "rounds, rotating order, one core for OpenCV")
    print(table(["method", "ms/frame", "vs track", "located", "KiB/frame sent or recorded"], rows))
    write_json(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
