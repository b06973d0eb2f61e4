"""One omniview MCL update (predict + expected observations + SOC + resample) against a per-particle loop.

6,000 regular + 200 grounded samples on a 3,500-node graph (the seed's figures: 100 ms on a
1.5 GHz Athlon), 16 sectors, one core. The straightforward baseline computes each particle's
expected observation and SOC error in a Python loop (the reference the tests check the vectorized
code against); it is timed on a subset and scaled. Targets: <= 10 ms median per update (issue 5), <= 5 ms mean with
the lock checks (issue 38); the check's errors by the 16-sector kernel against the block kernel.
Then the two nearest nodes of the samples: the filter's grid against ``cKDTree`` alone, in the same run.

    python benchmarks/mcl_update.py [--steps 50] [--json OUT]
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
from _util import parser, single_core, table, write_json


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=50)
    p.add_argument("--nodes", type=int, default=3500)
    p.add_argument("--numpy", action="store_true", help="the NumPy kernels (default: compiled, as a stream runs)")
    args = p.parse_args()
    single_core()
    from indoorpose.kernels import use_compiled_kernels

    use_compiled_kernels(not args.numpy)
    from indoorpose.filters.appearance import ReferenceGraph, rotate_features
    from indoorpose.filters.omniview import MCLConfig, OmniviewMCL, soc_error

    rng = np.random.default_rng(0)
    N = args.nodes
    poses = np.column_stack([rng.uniform(0, 50, N), rng.uniform(0, 45, N), rng.uniform(-math.pi, math.pi, N)])
    graph = ReferenceGraph(poses, rng.uniform(0, 1, (N, 16, 3)))
    results = {}
    for label, exact in (("vectorized (rotation table)", False), ("vectorized (exact rotation)", True)):
        mcl = OmniviewMCL(graph, MCLConfig(exact_rotation=exact), np.random.default_rng(1))
        obs = rng.uniform(0, 1, (16, 3))
        o0, o1 = np.zeros(3), np.array([0.25, 0.0, 0.01])
        for _ in range(3):
            mcl.step(o0, o1, obs)
        ts, checks = [], []
        for _ in range(args.steps):
            t0 = time.perf_counter()
            mcl.step(o0, o1, obs)
            ts.append(time.perf_counter() - t0)
            checks.append(mcl.lock.due(mcl.n_steps))
        ts, checks = np.array(ts) * 1000, np.array(checks)
        results[label] = float(np.median(ts[~checks]))  # a plain update
        if not exact:
            lock = {"check_step_ms": float(np.median(ts[checks])), "mean_step_ms": float(ts.mean())}
    # the lock check's errors: the 16-sector kernel the filter runs against the block kernel of any sector count
    kernel = {}
    if not args.numpy:
        from indoorpose.filters.omniview._soc16_compiled import lane_soc_errors16, lane_table
        from indoorpose.filters.omniview._soc_compiled import soc_errors, sorting_network

        views = np.ascontiguousarray(graph.rotation_table().reshape(N, 64, 16, 3)[:, ::4].reshape(-1, 16, 3))
        lanes, net, o32 = lane_table(views), sorting_network(16), obs.astype(np.float32)
        runs = {"registers": lambda: lane_soc_errors16(lanes, o32, 0.01, len(views)),
                "block": lambda: soc_errors(views, o32, 0.01, *net)}
        for name, fn in runs.items():
            tk = []
            for _ in range(30):
                t0 = time.perf_counter()
                fn()
                tk.append(time.perf_counter() - t0)
            kernel[f"{name}_ms"] = float(np.median(tk)) * 1000
        kernel["views"] = len(views)
        kernel["same"] = bool(np.array_equal(runs["registers"](), runs["block"](), equal_nan=True))
    # straightforward loop over particles for the observation part (expected + SOC), on 300 particles
    sub = np.column_stack([rng.uniform(0, 50, 300), rng.uniform(0, 45, 300), rng.uniform(-3, 3, 300)])
    obs = rng.uniform(0, 1, (16, 3))
    t0 = time.perf_counter()
    for pose in sub:
        d = np.hypot(graph.poses[:, 0] - pose[0], graph.poses[:, 1] - pose[1])
        i0, i1 = np.argpartition(d, 2)[:2]
        v = []
        for i in (i0, i1):
            v.append(rotate_features(graph.features[i], np.array((pose[2] - graph.poses[i, 2]) * 16 / (2 * math.pi))))
        w0 = d[i1] / (d[i0] + d[i1])
        e = np.abs(w0 * v[0] + (1 - w0) * v[1] - obs).mean(axis=1)
        soc_error(e)
    loop_ms = (time.perf_counter() - t0) / 300 * 6200 * 1000
    results["per-particle loop (observation part only, scaled from 300)"] = loop_ms
    # the two nearest nodes of a step's 6,200 samples: the grid the filter uses against the KD-tree alone, the
    # samples around the graph's nodes as a tracking filter has them
    near = graph.poses[rng.integers(0, N, 6200), :2] + rng.normal(0, 1.0, (6200, 2))
    graph.nearest_two(near)  # the grid built once, as on the filter's first step
    nearest = {}
    for label, fn in (("grid (NearestTwo)", lambda: graph.nearest_two(near)),
                      ("cKDTree.query(k=2)", lambda: graph.tree.query(near, k=2))):
        tn = []
        for _ in range(100):
            t0 = time.perf_counter()
            fn()
            tn.append(time.perf_counter() - t0)
        nearest[label] = float(np.median(tn)) * 1000
    same = all(np.array_equal(a, b) for a, b in zip(graph.nearest_two(near), graph.tree.query(near, k=2)))
    # feature extraction: unwrap a 640 x 480 omni image (with the ring check) + 16 sector means
    from indoorpose.imaging.omni import OmniCamera, Unwrapper, sector_features
    from indoorpose.sim.store import Viewing, make_store, omni_image_from_panorama, render_panoramas

    plan = make_store(np.random.default_rng(1))
    img = omni_image_from_panorama(render_panoramas(plan, np.array([[5.0, 1.2, 0.3]]), Viewing(rows=32),
                                                    np.random.default_rng(2))[0])
    un = Unwrapper(OmniCamera(), 128, 32)
    tf = []
    for _ in range(200):
        t0 = time.perf_counter()
        sector_features(un(img), 16)
        tf.append(time.perf_counter() - t0)
    feat_ms = float(np.median(tf)) * 1000
    base = results["vectorized (rotation table)"]
    rows = [[k, f"{v:.1f}", f"{6200 / v:.0f}", f"{v / base:.1f}x"] for k, v in results.items()]
    print(f"One update, 6000 + 200 grounded samples, {N}-node graph, 16 sectors, median of the steps without a lock "
          f"check ({args.steps} steps), one core")
    print(table(["method", "ms/update", "samples/ms", "vs table"], rows))
    print(f"target <= 10 ms: {'met' if base <= 10 else 'NOT met'} ({base:.1f} ms)")
    print(f"with the lock check every {MCLConfig().lock.every} steps (view vs every node at 16 headings, "
          f"3-view candidates): {lock['check_step_ms']:.1f} ms per checking step, {lock['mean_step_ms']:.1f} ms "
          f"mean over all steps (target <= 5 ms: {'met' if lock['mean_step_ms'] <= 5 else 'NOT met'})")
    if not args.numpy:
        print(f"the check's {kernel['views']:,} SOC errors: sorted in registers {kernel['registers_ms']:.2f} ms, "
              f"by the block kernel (any sector count) {kernel['block_ms']:.2f} ms "
              f"({kernel['block_ms'] / kernel['registers_ms']:.1f}x; "
              f"{'the same bits' if kernel['same'] else 'BITS DIFFER'})")
    print(f"omni image 640x480 -> 16 sector features (unwrap + ring check): {feat_ms:.2f} ms "
          f"(target < 5 ms: {'met' if feat_ms < 5 else 'NOT met'}; the seed: 25 ms)")
    grid_ms, tree_ms = nearest["grid (NearestTwo)"], nearest["cKDTree.query(k=2)"]
    print(f"two nearest nodes of 6,200 samples: grid {grid_ms:.2f} ms, cKDTree {tree_ms:.2f} ms "
          f"({tree_ms / grid_ms:.1f}x; {'the same answer' if same else 'ANSWERS DIFFER'})")
    write_json(args.json, {"ms_per_update": results, "feature_ms": feat_ms, "lock_check": lock, "check_kernel": kernel,
                           "nearest_two_ms": nearest, "nearest_two_same": same})
    return 0


if __name__ == "__main__":
    sys.exit(main())
