"""The execution layer on this machine: serial against a Dask LocalCluster of 2 workers, side by side.

1. ``track`` over 8 rendered sequences (walks around BC129, ``--frames`` each, PNG folders): ``track S1 ... S8
   --out-dir`` with ``--scheduler serial`` and with ``--workers 2``; the trajectories must be identical.
2. One long recording in windows: the 8 sequences back to back in one folder (``8 x --frames`` frames),
   ``track --window 2 --workers 2`` against the serial ``track``; identical byte for byte.
3. One experiment's repeats: omniview-sigma ``--quick`` with 8 tours (``run_omniview_sigma(repeats=8)``: the
   tours are tasks), serial and on 2 workers; identical results.
4. Overhead per task: 400 empty tasks on a running LocalCluster, and the cluster's start-up.
5. The fault case: 16 tasks of 0.4 s on 2 workers, one worker process terminated after the first result: the
   results must be complete and identical to the serial run.
6. Start-up of ``indoorpose locate`` on one image (the whole command, no scheduler asked for), this tree and, with
   ``--before-src DIR``, another checkout's ``src`` (the code before the execution layer).

Rows 1-3 give the whole command's (or call's) wall time, the cluster's start included, the tasks' own speed-up
(their times added up over the wall time of the tasks), and how many cores the serial run kept busy (its CPU
time over its wall time). The serial ``track`` is not one core's work: it decodes the next frames on a second
thread and OpenCV runs its own threads. A run that keeps ``b`` cores busy can gain at most ``2 / b`` from 2
workers on 2 cores (the "bound" column), before the cluster's start and any contention.

Targets (issue 24): speed-up at least 1.7x on 2 workers; ``locate`` on one image as fast as before.

    python benchmarks/scale.py [--frames 240] [--before-src OTHER/src] [--json OUT]
"""

from __future__ import annotations

import json
import os
import re
import resource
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


def _children_cpu_s() -> float:
    use = resource.getrusage(resource.RUSAGE_CHILDREN)
    return use.ru_utime + use.ru_stime


def _cli(args: list[str], env_src: str | None = None) -> tuple[float, subprocess.CompletedProcess, float]:
    """Run ``indoorpose ARGS``: its wall time [s], the finished process, and its CPU time [s] (all its threads)."""
    env = dict(os.environ)
    if env_src:
        env["PYTHONPATH"] = env_src
    c0, t0 = _children_cpu_s(), time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "indoorpose.cli.main", *args], capture_output=True, text=True, env=env)
    return time.perf_counter() - t0, done, _children_cpu_s() - c0


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=240, help="frames per sequence")
    p.add_argument("--before-src", metavar="DIR", help="another checkout's src, for the start-up comparison")
    args = p.parse_args()
    import cloudpickle

    from indoorpose.execution import ExecutionConfig, Executor

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    rows, out = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        seqs = [str(d / f"walk{k}" / "frames") for k in range(8)]
        for pair in range(0, 8, 2):  # rendered two at a time
            procs = [subprocess.Popen([sys.executable, "-m", "indoorpose", "simulate", "walk", "--out",
                                       str(d / f"walk{k}"), "--frames", str(args.frames), "--seed", str(k), "--quiet"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
                     for k in (pair, pair + 1)]
            for pr in procs:
                if pr.wait():
                    raise RuntimeError(pr.stderr.read())
        long = d / "long"
        long.mkdir()
        for k, sq in enumerate(seqs):  # back to back: walk k's stamps shifted by k x 10 s
            for f in sorted(Path(sq).iterdir()):
                os.link(f, long / f"{float(f.stem) + 10.0 * k:.6f}.png")
        common = ["--map", str(d / "walk0" / "site.yaml"), "--camera", str(d / "walk0" / "camera.yaml")]
        _cli(["track", seqs[0], *common, "--quiet", "--out", str(d / "warm.tum")])  # the Numba cache, before timing

        def compare(label, serial_args, parallel_args, outs):
            t = {}
            for how, extra in (("serial", serial_args), ("2 workers", parallel_args)):
                took, done, cpu = _cli(extra)
                if done.returncode not in (0,):
                    raise RuntimeError(done.stderr)
                task_sp = re.search(r"speed-up over one worker ([0-9.]+)x", done.stderr)
                t[how] = (took, float(task_sp.group(1)) if task_sp else float("nan"), cpu / took)
            same = all(Path(a).read_bytes() == Path(b).read_bytes() for a, b in outs())
            return row(label, t, same)

        def row(label, t, same):
            sp = t["serial"][0] / t["2 workers"][0]
            busy = t["serial"][2]
            rows.append([label, f"{t['serial'][0]:.1f}", f"{t['2 workers'][0]:.1f}", f"{sp:.2f}x",
                         f"{t['2 workers'][1]:.2f}x", f"{busy:.2f}", f"{2 / busy:.2f}x", "yes" if same else "NO"])
            return {"serial_s": t["serial"][0], "workers2_s": t["2 workers"][0], "speedup": sp,
                    "task_speedup": t["2 workers"][1], "serial_cores_busy": busy, "bound_2_cores": 2 / busy,
                    "identical": same}

        out["track"] = compare(
            f"track 8 sequences x {args.frames} frames",
            ["track", *seqs, *common, "--out-dir", str(d / "serial"), "--scheduler", "serial"],
            ["track", *seqs, *common, "--out-dir", str(d / "two"), "--workers", "2"],
            lambda: zip(sorted((d / "serial").iterdir()), sorted((d / "two").iterdir())))
        out["track_windows"] = compare(
            f"track 1 recording x {8 * args.frames} frames, --window 2",
            ["track", str(long), *common, "--out", str(d / "long_s.tum")],
            ["track", str(long), *common, "--out", str(d / "long_2.tum"), "--window", "2", "--workers", "2"],
            lambda: [(d / "long_s.tum", d / "long_2.tum")])
        from indoorpose.experiments.omniview_experiments import run_omniview_sigma

        exp, summaries = {}, {}
        for how, cfg in (("serial", ExecutionConfig("serial")), ("2 workers", ExecutionConfig("local", 2))):
            c0, t0 = time.process_time(), time.perf_counter()
            with Executor(cfg) as ex:
                res = run_omniview_sigma(0, quick=True, repeats=8, execution=ex)
            took = time.perf_counter() - t0
            exp[how] = (took, ex.summary.speedup, (time.process_time() - c0) / took)
            summaries[how] = json.dumps(res.summary, sort_keys=True)
        out["experiment"] = row("omniview-sigma --quick, 8 tours", exp, summaries["serial"] == summaries["2 workers"])
    print("serial against a LocalCluster of 2 workers (whole commands, the cluster's start included; tasks: "
          "their own times over their wall time; busy: the serial run's CPU time over its wall time; bound: 2 / busy)")
    print(table(["work", "serial s", "2 workers s", "speed-up", "tasks' speed-up", "serial busy", "bound",
                 "identical"], rows))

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
        time.sleep(3.0)  # the clusters above are gone
        start = {name: [] for name, _ in trees}
        for k in range(7):  # alternating which goes first
            for name, src in (trees if k % 2 == 0 else trees[::-1]):
                start[name].append(_cli(cmd, src)[0])
    srow = [[name, f"{np.median(v):.2f}"] for name, v in start.items()]
    print("\nindoorpose locate on one image (the whole command, median of 7)")
    print(table(["code", "s"], srow))
    out["locate_startup_s"] = {k: float(np.median(v)) for k, v in start.items()}
    write_json(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
