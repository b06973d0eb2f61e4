"""Issue 37: ``indoorpose survey`` on many real-size photos streams them: memory stays flat as the photos grow.

Renders a survey walk through room BC129 once (``indoorpose simulate survey``, 3 MP PNGs at ``--scale 0.5``) with as
many photos as the largest size asks, then runs the whole command (detection on the execution layer, then the
survey) on the first N of them for each N, sampling the resident memory of the command and of all its processes
(the workers included) every 0.2 s.

    python benchmarks/survey_stream.py [--photos 250,1000] [--work DIR] [--workers 2] [--json OUT]

Prints per N: the command's seconds, photos per second, and the peak resident memory of its main process and of
all its processes together (MB). Flat memory: the peaks at 1,000 photos near those at 250.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

from _util import parser, table, write_json


def _render(work: Path, n: int, scale: float) -> Path:
    """The walk of ``n`` photos in ``work/all`` (rendered once, kept for later runs)."""
    out = work / "all"
    if len(list((out / "photos").glob("*.png"))) < n:
        overview = max(2, int(0.3 * (n - 16)))
        subprocess.run([sys.executable, "-m", "indoorpose.cli.main", "simulate", "survey", "--out", str(out),
                        "--overview", str(overview), "--close", str(n - 16 - overview), "--scale", str(scale),
                        "--quiet"], check=True)
    return out


def _subset(work: Path, src: Path, n: int) -> Path:
    """A folder of the first ``n`` photos (links)."""
    d = work / f"first_{n}" / "photos"
    d.mkdir(parents=True, exist_ok=True)
    for p in sorted((src / "photos").glob("*.png"))[:n]:
        link = d / p.name
        if not link.exists():
            link.symlink_to(p.resolve())
    return d


def _run_sampled(cmd: list[str]) -> tuple[float, float, float]:
    """(seconds, peak MB of the main process, peak MB of it and all its children) of a command."""
    import psutil

    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    ps = psutil.Process(proc.pid)
    peak_main = peak_all = 0.0
    while proc.poll() is None:
        try:
            main = ps.memory_info().rss
            total = main + sum(c.memory_info().rss for c in ps.children(recursive=True))
        except psutil.Error:
            continue
        peak_main, peak_all = max(peak_main, main), max(peak_all, total)
        time.sleep(0.2)
    err = proc.stderr.read() if proc.stderr else ""
    if proc.returncode not in (0, 1):
        raise RuntimeError(f"{' '.join(cmd)} exited {proc.returncode}:\n{err[-2000:]}")
    return time.perf_counter() - t0, peak_main / 2 ** 20, peak_all / 2 ** 20


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--photos", default="250,1000", help="numbers of photos, comma separated (default 250,1000)")
    p.add_argument("--work", default="survey_stream_work", help="where the photos are rendered (kept)")
    p.add_argument("--scale", type=float, default=0.5, help="of the 12 MP survey camera (0.5: 2016 x 1512)")
    p.add_argument("--workers", type=int, default=2, help="detection workers (a LocalCluster; 0: this process)")
    args = p.parse_args()
    sizes = [int(v) for v in args.photos.split(",")]
    work = Path(args.work)
    print(f"survey stream: rendering {max(sizes)} photos into {work} (once) ...", file=sys.stderr, flush=True)
    src = _render(work, max(sizes), args.scale)
    rows, results = [], []
    for n in sizes:
        photos = _subset(work, src, n)
        cmd = [sys.executable, "-m", "indoorpose.cli.main", "survey", str(photos), "--camera",
               str(src / "camera.yaml"), "--control", str(src / "control.yaml"), "--size", "0.10", "--out",
               str(photos.parent / "site.yaml"), "--quiet"]
        cmd += ["--workers", str(args.workers)] if args.workers else ["--scheduler", "serial"]
        print(f"survey stream: {n} photos ...", file=sys.stderr, flush=True)
        seconds, main_mb, all_mb = _run_sampled(cmd)
        results.append({"photos": n, "seconds": seconds, "peak_main_mb": main_mb, "peak_all_mb": all_mb})
        rows.append([n, f"{seconds:.0f}", f"{n / seconds:.1f}", f"{main_mb:.0f}", f"{all_mb:.0f}"])
    print(f"survey stream: indoorpose survey on rendered {src.name} photos (BC129, 44 tags), "
          f"{'%d workers' % args.workers if args.workers else 'serial'}")
    print(table(["photos", "seconds", "photos/s", "peak MB main", "peak MB all processes"], rows))
    write_json(args.json, {"rows": results})
    return 0


if __name__ == "__main__":
    sys.exit(main())
