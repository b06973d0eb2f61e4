"""The execution layer on this machine: serial against a Dask LocalCluster of 2 workers, side by side.

1. ``track`` over 8 rendered sequences (walks around BC129, 60 frames each, PNG folders): ``track S1 ... S8
   --out-dir`` with ``--scheduler serial`` and with ``--workers 2`` (the wall time of the whole command, the
   cluster's start included); the trajectories must be identical.
2. One experiment's repeats: ``omniview-kidnap --quick`` (its tours are tasks), serial and on 2 workers; the
   printed tables must be identical.
3. Overhead per task: 400 empty tasks on a running LocalCluster, and the cluster's start-up.
4. The fault case: 16 tasks of 0.4 s on 2 workers, one worker process terminated after the first result: the
   results must be complete and identical to the serial run.
5. Start-up of ``indoorpose locate`` on one image (the whole command, no scheduler asked for), this tree and, with
   ``--before-src DIR``, another checkout's ``src`` (the code before the execution layer).

Targets (issue 24): speed-up at least 1.7x on the 8 sequences; ``locate`` on one image as fast as before.

    python benchmarks/scale.py [--frames 60] [--before-src OTHER/src] [--json OUT]
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _util import parser, table, write_json


def _empty() -> None:
    return None


def _slow(seed: int) -> tuple[int, float, int]:
    time.sleep(0.4)
    return seed, float(np.random.default_rng(seed).random()), os.getpid()


def _cli(args: list[str], env_src: str | None = None) -> tuple[float, subprocess.CompletedProcess]:
    env = dict(os.environ)
    if env_src:
        env["PYTHONPATH"] = env_src
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "indoorpose.cli.main", *args], capture_output=True, text=True, env=env)
    return time.perf_counter() - t0, done


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=60, help="frames per sequence")
    p.add_argument("--before-src", metavar="DIR", help="another checkout's src, for the start-up comparison")
    args = p.parse_args()
    import cloudpickle

    from indoorpose.execution import ExecutionConfig, Executor

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    rows, out = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        seqs = []
        for k in range(8):
            w = d / f"walk{k}"
            t, done = _cli(["simulate", "walk", "--out", str(w), "--frames", str(args.frames), "--seed", str(k),
                            "--quiet"])
            if done.returncode:
                raise RuntimeError(done.stderr)
            seqs.append(str(w / "frames"))
        common = ["--map", str(d / "walk0" / "site.yaml"), "--camera", str(d / "walk0" / "camera.yaml"), "--quiet"]
        _cli(["track", seqs[0], *common, "--out", str(d / "warm.tum")])  # the Numba cache, before timing
        times = {}
        for how, extra in (("serial", ["--scheduler", "serial"]), ("2 workers", ["--workers", "2"])):
            t, done = _cli(["track", *seqs, *common, "--out-dir", str(d / how.replace(" ", "_")), *extra])
            if done.returncode:
                raise RuntimeError(done.stderr)
            times[how] = t
        same = all(a.read_text() == b.read_text() for a, b in zip(sorted((d / "serial").iterdir()),
                                                                   sorted((d / "2_workers").iterdir())))
        sp = times["serial"] / times["2 workers"]
        rows.append([f"track 8 sequences x {args.frames} frames", f"{times['serial']:.1f}", f"{times['2 workers']:.1f}",
                     f"{sp:.2f}x", "yes" if same else "NO"])
        out["track"] = {"serial_s": times["serial"], "workers2_s": times["2 workers"], "speedup": sp,
                        "identical": same}
        exp = {}
        for how, extra in (("serial", ["--scheduler", "serial"]), ("2 workers", ["--workers", "2"])):
            t, done = _cli(["experiment", "omniview-kidnap", "--quick", "--seed", "0", "--out", str(d / "exp"),
                            "--quiet", *extra])
            if done.returncode:
                raise RuntimeError(done.stderr)
            exp[how] = (t, done.stdout)
        sp = exp["serial"][0] / exp["2 workers"][0]
        same = exp["serial"][1] == exp["2 workers"][1]
        rows.append(["experiment omniview-kidnap --quick", f"{exp['serial'][0]:.1f}", f"{exp['2 workers'][0]:.1f}",
                     f"{sp:.2f}x", "yes" if same else "NO"])
        out["experiment"] = {"serial_s": exp["serial"][0], "workers2_s": exp["2 workers"][0], "speedup": sp,
                             "identical": same}
    print("serial against a LocalCluster of 2 workers (whole commands, the cluster's start included)")
    print(table(["work", "serial s", "2 workers s", "speed-up", "identical"], rows))

    t0 = time.perf_counter()
    ex = Executor(ExecutionConfig("local", 2))
    ex.client()
    start_s = time.perf_counter() - t0
    ex.map(_empty, [()] * 50)  # warm
    t0 = time.perf_counter()
    ex.map(_empty, [()] * 400)
    per_task_ms = 1e3 * (time.perf_counter() - t0) / 400
    ex.close()
    import psutil

    tasks = [(s,) for s in range(16)]
    expect = [r[:2] for r in Executor(ExecutionConfig("serial")).map(_slow, tasks)]
    got, killed = [], None
    with Executor(ExecutionConfig("local", 2)) as ex:
        for r in ex.imap(_slow, tasks, window=None):
            got.append(r)
            if killed is None:
                killed = next(p for p in ex.client().run(os.getpid).values() if p != r[2])
                psutil.Process(killed).terminate()
        failures = ex.summary.failures
    complete = len(got) == 16 and [r[:2] for r in got] == expect
    print(f"\nLocalCluster of 2 workers: start-up {start_s:.2f} s; {per_task_ms:.1f} ms per empty task (400 tasks)")
    print(f"fault: a worker terminated after the first of 16 tasks: {len(got)} results, {failures} failures, "
          f"identical to the serial run: {'yes' if complete else 'NO'}")
    out.update(cluster_start_s=start_s, ms_per_empty_task=per_task_ms,
               fault={"results": len(got), "failures": failures, "identical": complete})

    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        _cli(["simulate", "walk", "--out", str(d), "--frames", "2", "--quiet"])
        img = sorted((d / "frames").iterdir())[0]
        cmd = ["locate", str(img), "--map", str(d / "site.yaml"), "--camera", str(d / "camera.yaml"), "--format",
               "json"]
        trees = [("this tree", None)] + ([("before", args.before_src)] if args.before_src else [])
        for _, src in trees:
            _cli(cmd, src)  # caches
        start = {name: [] for name, _ in trees}
        for _ in range(5):
            for name, src in trees:
                start[name].append(_cli(cmd, src)[0])
    srow = [[name, f"{np.median(v):.2f}"] for name, v in start.items()]
    print("\nindoorpose locate on one image (the whole command, median of 5)")
    print(table(["code", "s"], srow))
    out["locate_startup_s"] = {k: float(np.median(v)) for k, v in start.items()}
    write_json(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
