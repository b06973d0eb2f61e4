"""One LIDAR AMCL update (likelihood field for 5,000 particles x 360 beams + KLD resampling) vs a per-particle loop.

On the simulated 30 x 20 m office at 5 cm cells, one core. The straightforward baseline scores
each particle in a Python loop over its beams (numpy per particle), timed on 50 particles and
scaled. Target (issue 7): <= 20 ms median per update.

    python benchmarks/lidar_update.py [--updates 30] [--json OUT]
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
from _util import parser, single_core, table, write_json


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--updates", type=int, default=30)
    p.add_argument("--numpy", action="store_true", help="the NumPy kernels (default: compiled, as a stream runs)")
    args = p.parse_args()
    single_core()
    from indoorpose.filters.lidar import LidarMCL, LidarMCLConfig, _p3_field, beam_log_likelihood
    from indoorpose.filters.occupancy import Lidar2D, office_map
    from indoorpose.kernels import use_compiled_kernels

    use_compiled_kernels(not args.numpy)

    rng = np.random.default_rng(0)
    grid = office_map(rng)
    lidar = Lidar2D()
    cfg = LidarMCLConfig(max_particles=5000, min_particles=5000)
    mcl = LidarMCL(grid, cfg, np.random.default_rng(1))
    pose = np.array([6.0, 9.5, 0.2])
    mcl.init_pose(pose, np.diag([1.0, 1.0, 0.3]))
    scan = lidar.scan(grid, pose, rng)
    field = _p3_field(grid, cfg)
    P = mcl.particles.copy()
    beam_log_likelihood(grid, P, scan, lidar.bearings, cfg, field)
    ts = []
    for _ in range(args.updates):
        t0 = time.perf_counter()
        beam_log_likelihood(grid, P, scan, lidar.bearings, cfg, field)
        ts.append(time.perf_counter() - t0)
    like_ms = float(np.median(ts)) * 1000
    ts = []
    for _ in range(args.updates):
        mcl.particles = P.copy()
        mcl.weights = np.full(len(P), 1.0 / len(P))
        mcl._moved = True
        t0 = time.perf_counter()
        mcl.update(scan)
        ts.append(time.perf_counter() - t0)
    upd_ms = float(np.median(ts)) * 1000
    # per-particle loop (numpy over the beams of one particle)
    sub = P[:50]
    t0 = time.perf_counter()
    for x, y, ph in sub:
        use = scan < cfg.max_range_m - 1e-3
        a = ph + lidar.bearings[use]
        ex, ey = x + scan[use] * np.cos(a), y + scan[use] * np.sin(a)
        col = np.floor(ex / grid.resolution).astype(int)
        row = np.floor(ey / grid.resolution).astype(int)
        ok = (row >= 0) & (row < grid.shape[0]) & (col >= 0) & (col < grid.shape[1])
        d = np.full(len(ex), cfg.max_range_m)
        d[ok] = grid.distance[row[ok], col[ok]]
        pz = cfg.z_hit * np.exp(-d * d / (2 * cfg.sigma_hit ** 2)) + cfg.z_rand / cfg.max_range_m
        math.log1p(float((pz ** 3).sum()))
    loop_ms = (time.perf_counter() - t0) / len(sub) * len(P) * 1000
    rows = [["likelihood field, 5000 x 360 (vectorized)", f"{like_ms:.1f}", ""],
            ["full update (likelihood + KLD resampling)", f"{upd_ms:.1f}", ""],
            ["per-particle loop (likelihood only, scaled from "
             "50)", f"{loop_ms:.0f}", f"{loop_ms / like_ms:.0f}x slower"]]
    print(f"LIDAR AMCL, {len(P)} particles x {lidar.n_beams} beams, {grid.shape[1]} x {grid.shape[0]} cells, "
          f"median of {args.updates}, one core")
    print(table(["what", "ms", "ratio"], rows))
    print(f"target <= 20 ms per update: {'met' if upd_ms <= 20 else 'NOT met'} ({upd_ms:.1f} ms)")
    write_json(args.json, {"likelihood_ms": like_ms, "update_ms": upd_ms, "loop_ms": loop_ms})
    return 0


if __name__ == "__main__":
    sys.exit(main())
