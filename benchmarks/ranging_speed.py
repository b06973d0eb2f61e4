"""Speed and optimality of ``srls`` and ``classical_mds`` against a local ``scipy.optimize.least_squares`` range solver.

20 anchors in a 7 x 7 x 2.5 m room, ranges with 2 cm noise (and 10 % of the scenes with a
1 m blunder), one core. Each round times every method on the same scenes, interleaved. The
local solver minimizes the same SRLS cost ``sum (|s - x|^2 - r^2)^2`` from the anchors' centroid
(the straightforward thing to do); SRLS is the exact global solution, so its cost must never
be higher. A second set has nearly flat anchors (tags at 1.6-1.9 m, the sensor below them) and the
local solver starts anywhere in the room: it can end in the mirror minimum. Targets: ``srls`` <= 100 us per call (issue
18), ``classical_mds`` <= 100 us (issue 4).

    python benchmarks/ranging_speed.py [--scenes 200] [--repeat 15] [--json OUT]
"""

from __future__ import annotations

import sys
import time

import numpy as np
from _util import parser, single_core, table, write_json


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--scenes", type=int, default=200)
    p.add_argument("--repeat", type=int, default=15)
    p.add_argument("--anchors", type=int, default=20)
    args = p.parse_args()
    single_core()
    from scipy.optimize import least_squares

    from indoorpose.solvers import classical_mds, mds_locate, srls, srls_cost

    rng = np.random.default_rng(0)
    scenes = []
    for i in range(args.scenes):
        X = rng.uniform([0, 0, 0], [7, 7, 2.5], (args.anchors, 3))
        s = rng.uniform([1, 1, 0.5], [6, 6, 2.0])
        r = np.linalg.norm(X - s, axis=1) + rng.normal(0, 0.02, args.anchors)
        if i % 10 == 0:
            r[0] += 1.0
        D = np.zeros((args.anchors + 1,) * 2)
        D[:-1, :-1] = np.sum((X[:, None] - X[None]) ** 2, axis=-1)
        D[:-1, -1] = D[-1, :-1] = r**2
        scenes.append((X, np.abs(r), D, s))

    def local(X, r, _D):
        f = lambda p: np.sum((p - X) ** 2, axis=1) - r**2  # noqa: E731
        jac = lambda p: 2.0 * (p - X)  # noqa: E731
        return least_squares(f, X.mean(axis=0), jac=jac, method="lm", xtol=1e-12, ftol=1e-12).x

    methods = {
        "srls": lambda X, r, D: srls(X, r).position,
        "classical_mds (EDM -> points)": lambda X, r, D: classical_mds(D, 3),
        "mds_locate (EDM + Procrustes)": lambda X, r, D: mds_locate(X, r).position,
        "least_squares (local, LM)": local,
    }
    srls(scenes[0][0], scenes[0][1])  # compile before timing
    times = {m: [] for m in methods}
    for _ in range(args.repeat):
        for name, fn in methods.items():
            t0 = time.perf_counter()
            for X, r, D, _ in scenes:
                fn(X, r, D)
            times[name].append((time.perf_counter() - t0) / len(scenes))
    med = {m: float(np.median(t)) * 1e6 for m, t in times.items()}
    base = med["least_squares (local, LM)"]
    # optimality: SRLS cost vs the local solver's cost on every scene
    worse, gain, err_s, err_l = 0, [], [], []
    for X, r, D, s in scenes:
        ps, pl = srls(X, r).position, local(X, r, D)
        cs, cl = srls_cost(ps, X, r), srls_cost(pl, X, r)
        worse += cs > cl * (1 + 1e-9) + 1e-12
        gain.append(cl - cs)
        err_s.append(np.linalg.norm(ps - s))
        err_l.append(np.linalg.norm(pl - s))
    # nearly flat anchors (tags on the walls at 1.6-1.9 m, the sensor lower), the local solver
    # started anywhere in the room: it can end in the mirror minimum above the tags
    flat_worse_local, flat_worse_srls, n_flat = 0, 0, 200
    for _ in range(n_flat):
        X = np.column_stack([rng.uniform(0, 7, args.anchors), rng.uniform(0, 7, args.anchors),
                             rng.uniform(1.6, 1.9, args.anchors)])
        s = np.array([rng.uniform(1, 6), rng.uniform(1, 6), rng.uniform(0.3, 1.2)])
        r = np.abs(np.linalg.norm(X - s, axis=1) + rng.normal(0, 0.02, args.anchors))
        start = rng.uniform([0, 0, 0], [7, 7, 3])  # e.g. a stale estimate from elsewhere in the room
        f = lambda p: np.sum((p - X) ** 2, axis=1) - r**2  # noqa: E731
        pl = least_squares(f, start, jac=lambda p: 2.0 * (p - X), method="lm", xtol=1e-12, ftol=1e-12).x
        cs, cl = srls_cost(srls(X, r).position, X, r), srls_cost(pl, X, r)
        flat_worse_local += cl > cs * (1 + 1e-6) + 1e-12
        flat_worse_srls += cs > cl * (1 + 1e-9) + 1e-12
    rows = [[m, f"{v:.0f}", f"{base / v:.1f}x"] for m, v in med.items()]
    print(f"Per call, {args.anchors} anchors, median of {args.repeat} rounds over {args.scenes} scenes, one core")
    print(table(["method", "us/call", "speed-up vs least_squares"], rows))
    print()
    print(f"SRLS cost higher than the local solver's: {worse} of {len(scenes)} scenes "
          f"(local solver's excess cost: max {max(gain):.3g}, median {np.median(gain):.3g} m^4)")
    print(f"nearly flat anchors, local solver started anywhere in the room ({n_flat} scenes): it ends in a worse "
          f"minimum in {flat_worse_local}, "
          f"SRLS in {flat_worse_srls}")
    print(f"position error: SRLS median {1000 * np.median(err_s):.1f} mm, local LS median "
          f"{1000 * np.median(err_l):.1f} mm")
    for m in ("srls", "classical_mds (EDM -> points)"):
        print(f"target {m} <= 100 us: {'met' if med[m] <= 100 else 'NOT met'} ({med[m]:.0f} us)")
    write_json(args.json, {"us_per_call": med, "srls_worse_than_local": int(worse), "scenes": len(scenes),
                           "flat_scenes": n_flat, "flat_local_worse": int(flat_worse_local),
                           "flat_srls_worse": int(flat_worse_srls)})
    return 0


if __name__ == "__main__":
    sys.exit(main())
