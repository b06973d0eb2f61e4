"""``indoorpose experiment lidar-mcl``: LIDAR AMCL on a simulated office (seed 004 [Yan2024], sections 4.1-4.3).

The office follows ``--seed``; the robot drives the corridor (0.5 m/s, a scan every 0.1 m, odometry
with 2 % scale and heading-rate noise); the LIDAR is RPLIDAR A1-like (360 beams, 12 m, 1 cm).

- tracking: AMCL started from the seed's initial-pose covariance (0.5^2, 0.5^2, (pi/12)^2) around
  the true start; position error along the run;
- global localization: uniform start; metres driven until the error stays under 0.5 m for 10 scans;
- standing still (seed 4.3): the filter started 0.8 m off with the seed's covariance while the robot
  stands; error after 20 scans (the same scans for every rule) with ours (update while the position
  covariance is above 0.001 m^2), the rule as the seed prints it (below) and none (AMCL waits for motion).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from indoorpose.execution import ExecutionConfig
from indoorpose.experiments._base import Experiment, ExperimentResult, ProgressFn, Ticks, parallel_map
from indoorpose.experiments._figures import bar_figure
from indoorpose.filters.lidar import LidarMCL, LidarMCLConfig
from indoorpose.filters.occupancy import FREE, Lidar2D, office_map
from indoorpose.tables import format_table

__all__ = ["LIDAR_MCL", "run_lidar_mcl", "corridor_run"]

SEED_COV = np.diag([0.5 ** 2, 0.5 ** 2, (math.pi / 12) ** 2])


def corridor_run(grid, rng, length_m: float, step_m: float = 0.1):
    """A drive along the corridor from a random start and direction: truth and noisy odometry (T, 3)."""
    fr = grid.cells == FREE
    rows = [r for r in range(grid.shape[0]) if fr[r].mean() > 0.97]
    y = (float(np.mean(rows)) + 0.5) * grid.resolution
    x_lo, x_hi = 1.0, grid.shape[1] * grid.resolution - 1.0
    n = int(length_m / step_m)
    x, d = rng.uniform(x_lo, x_hi), rng.choice([-1.0, 1.0])
    poses = []
    for _ in range(n):
        poses.append((x, y, 0.0 if d > 0 else math.pi))
        if not x_lo <= x + d * step_m <= x_hi:
            d = -d  # turn round at the end
            poses.append((x, y, 0.0 if d > 0 else math.pi))
        x += d * step_m
    truth = np.array(poses)
    inc = np.diff(truth, axis=0)
    inc[:, 2] = np.angle(np.exp(1j * inc[:, 2]))
    scale = 1.0 + rng.normal(0, 0.02)
    odo = np.zeros_like(truth)
    odo[0] = truth[0]
    for k, (dx, dy, dth) in enumerate(inc):
        c, s = math.cos(odo[k, 2] - truth[k, 2]), math.sin(odo[k, 2] - truth[k, 2])
        odo[k + 1, 0] = odo[k, 0] + scale * (c * dx - s * dy)
        odo[k + 1, 1] = odo[k, 1] + scale * (s * dx + c * dy)
        odo[k + 1, 2] = odo[k, 2] + dth + rng.normal(0, 0.003)
    return truth, odo


def _run(grid, cfg: LidarMCLConfig, rng_seed, start, truth, odo, scans) -> NDArray[np.float64]:
    """One drive's position error per scan, m (a task): AMCL from ``start`` (the seed's covariance around it) or,
    with ``start`` None, from a uniform (global) start."""
    mcl = LidarMCL(grid, cfg, np.random.default_rng(rng_seed))
    if start is not None:
        mcl.init_pose(start, SEED_COV)
    errs = []
    for k in range(len(truth)):
        if k:
            mcl.predict(odo[k - 1], odo[k])
        mcl.update(scans[k])
        est, _ = mcl.estimate()
        errs.append(float(np.hypot(*(est[:2] - truth[k, :2]))))
    return np.array(errs)


def _standing_still(grid, lidar, rng, cfg: LidarMCLConfig, seed: int, n_rep: int, tick) -> dict[str, list]:
    """Each standing-still rule (update while the covariance is above / below 0.001, or wait for motion) on the
    same start offsets and the same 20 scans (a paired comparison): per rule, ``(error m, updates)`` per run."""
    rules: dict[str, dict[str, Any]] = {"above": dict(update_when_still=True, still_rule="above"),
             "below": dict(update_when_still=True, still_rule="below"), "off": dict(update_when_still=False)}
    still: dict[str, list] = {k: [] for k in rules}
    for r in tick.over(range(n_rep)):
        truth, _ = corridor_run(grid, rng, 1.0)
        pose = truth[0]
        scans = [lidar.scan(grid, pose, rng) for _ in range(20)]
        off = pose + np.array([0.8 * math.cos(r), 0.8 * math.sin(r), 0.1])
        for key, kw in rules.items():
            mcl = LidarMCL(grid, LidarMCLConfig(max_particles=cfg.max_particles, **kw),
                           np.random.default_rng([seed, r, 3]))
            mcl.init_pose(off, SEED_COV)
            mcl.at_rest()  # ROS AMCL waits for motion before its first update
            updates = 0
            for ranges in scans:
                mcl.predict(pose, pose)
                updates += mcl.update(ranges)
            est, _ = mcl.estimate()
            still[key].append((float(np.hypot(*(est[:2] - pose[:2]))), updates))
    return still


def _lidar_cells(rows: list[dict], n_rep: int, found: list) -> list[list]:
    """The table's cells of the experiment's rows (tracking, global, the three standing-still rules)."""
    return [
        [rows[0]["case"], n_rep, f"{rows[0]['mean_m']:.3f}", f"{rows[0]['p95_m']:.3f}", f"{rows[0]['max_m']:.3f}", "-"],
        [rows[1]["case"], n_rep, f"{rows[1]['mean_m_after']:.3f}" if found else "-", "-", "-",
         f"{len(found)}/{n_rep} localized, median {rows[1]['median_m_driven']:.1f} m, max "
         f"{rows[1]['max_m_driven']:.1f} m driven" if found else f"0/{n_rep} localized"],
    ] + [[r["case"], n_rep, "-", "-", f"{r['max_m']:.3f}",
          f"median {r['median_m']:.3f} m after 20 scans ({r['updates_median']:.0f} updates)"] for r in rows[2:]]


def run_lidar_mcl(seed: int = 0, quick: bool = False, progress: ProgressFn | None = None,
                  execution: ExecutionConfig | None = None) -> ExperimentResult:
    """Tracking, global localization and the standing-still update on a simulated office.

    The drives and their scans are drawn here, in order; each tracking and global run is a task on ``execution``."""
    rng = np.random.default_rng([seed, 70])
    grid = office_map(rng)
    lidar = Lidar2D()
    n_rep = 2 if quick else 10
    length = 15.0 if quick else 40.0
    cfg = LidarMCLConfig(max_particles=2000, global_particles=8000) if quick else LidarMCLConfig()
    tick = Ticks(progress, 3 * n_rep)  # a tracking and a global run per drive, then the standing-still rules
    tasks = []
    for r in range(n_rep):
        truth, odo = corridor_run(grid, rng, length)
        for k, start in ((1, truth[0]), (2, None)):  # each run sees its own scans, drawn in the order they were
            tasks.append((grid, cfg, [seed, r, k], start, truth, odo, [lidar.scan(grid, p, rng) for p in truth]))
    runs = parallel_map(_run, tasks, execution, tick)
    track, glob = runs[0::2], []
    for e in runs[1::2]:
        ok = np.flatnonzero(np.convolve(e < 0.5, np.ones(10), "valid") == 10)
        glob.append((int(ok[0]) * 0.1 if len(ok) else None, e))
    still = _standing_still(grid, lidar, rng, cfg, seed, n_rep, tick)
    t_all = np.concatenate([x[20:] for x in track])
    found = [g for g, _ in glob if g is not None]
    after = np.concatenate([e[int(g / 0.1):] for g, e in glob if g is not None]) if found else np.array([np.nan])
    rows = [
        {"case": "tracking (seed's initial covariance)", "runs": n_rep, "mean_m": float(t_all.mean()),
         "p95_m": float(np.quantile(t_all, 0.95)), "max_m": float(t_all.max())},
        {"case": "global localization (uniform start)", "runs": n_rep, "localized": len(found),
         "median_m_driven": float(np.median(found)) if found else None,
         "max_m_driven": float(max(found)) if found else None, "mean_m_after": float(np.nanmean(after))},
    ]
    for key, case in (("above", "standing still, update while cov > 0.001 (ours)"),
                      ("below", "standing still, update while cov < 0.001 (seed 4.3 as printed)"),
                      ("off", "standing still, AMCL waits for motion")):
        e = np.array([x[0] for x in still[key]])
        rows.append({"case": case, "runs": n_rep, "median_m": float(np.median(e)), "max_m": float(e.max()),
                     "updates_median": float(np.median([x[1] for x in still[key]]))})
    cells = _lidar_cells(rows, n_rep, found)
    text = "\n".join([
        f"lidar-mcl: AMCL with a simulated RPLIDAR A1 (360 beams, 12 m, 1 cm) on a "
        f"{grid.shape[1] * grid.resolution:.0f} x "
        f"{grid.shape[0] * grid.resolution:.0f} m office (seed {seed}), {cfg.max_particles} particles max "
        f"({cfg.global_particles} for a global start), KLD sampling, {length:.0f} m corridor drives",
        format_table(["case", "runs", "mean err m", "p95 m", "max m", "notes"], cells),
        "",
        "seed 004 reports no accuracy figures for its AMCL; it describes the standing-still update (4.3), measured "
        "here: "
        "as printed (update while the covariance is below 0.001) the filter never updates from a wrong start, whose "
        "covariance is far above it; ours updates until it has settled",
    ])
    return ExperimentResult(text, rows, {"rows": rows})


def plot_lidar_mcl(result: ExperimentResult, out: Path) -> list[str]:
    """Position error per case (mean or median, and the largest)."""
    rows = result.rows
    mid = [r.get("mean_m", r.get("median_m", r.get("mean_m_after"))) for r in rows]
    top = [r.get("max_m", r.get("p95_m")) for r in rows]
    return [bar_figure(out / "lidar_mcl.png", [r["case"] for r in rows], {"mean / median": mid, "max / p95": top},
                       "position error [m]", "lidar-mcl: AMCL on the simulated office", horizontal=True,
                       xlabel="case")]

LIDAR_MCL = Experiment("lidar-mcl", run_lidar_mcl, plot=plot_lidar_mcl)
