"""``indoorpose experiment startup``: the robot pushed to another place while powered off (seed 004 [Yan2024], 4.1-4.3).

At shutdown the pose document holds the robot's pose in the corridor; while it is off, someone
pushes it at least 5 m along the corridor, facing either way (so the documented heading is wrong
half the time). At power-up the UWB module gives its position (5 cm noise). The robot stands for 20 LIDAR scans, then
drives.

- seed, as printed: the document and UWB disagree by more than 10 cm, so the particles start around the UWB
  position with the seed's covariance and the documented heading; LIDAR updates while standing when the
  covariance is below 0.001 (section 4.3 as printed, ``still_rule="below"``);
- the seed's start with our rule: the same start, LIDAR updating while standing as long as the covariance is
  above 0.001 (``LidarMCLConfig()``'s default, the rule the seed's purpose asks for);
- AMCL's plain start: the map's starting point (0, 0, 0) with AMCL's default covariance;
- global localization: particles uniform over the map;
- not moved: the same robot left where it was (the document is trusted).

Measured: the position and heading error after the standing scans (the start-up's result), the mean error while
driving, and the scans until the error stays under 0.3 m for 10 scans (a UWB fix of 5 cm starts inside that, so the
errors are the figures, not the count).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from indoorpose.execution import ExecutionConfig
from indoorpose.experiments._base import Experiment, ExperimentResult, ProgressFn, Ticks, parallel_map
from indoorpose.experiments._figures import bar_figure
from indoorpose.experiments.lidar_experiment import SEED_COV, corridor_run
from indoorpose.filters.lidar import LidarMCL, LidarMCLConfig
from indoorpose.filters.occupancy import Lidar2D, office_map
from indoorpose.filters.startup import PoseRecordDoc, StartupDecision, startup_pose
from indoorpose.tables import format_table

__all__ = ["STARTUP", "run_startup"]

STAND = 20


def _fix_time(errors: np.ndarray, hold: int = 10, thr: float = 0.3):
    ok = np.flatnonzero(np.convolve(errors < thr, np.ones(hold), "valid") == hold)
    return int(ok[0]) if len(ok) else None


def _start_run(grid, cfg: LidarMCLConfig, rng_seed, decision: StartupDecision, path, opath, standing_scans,
               driving_scans) -> dict:
    """One scheme on one path (a task): standing still, then the drive; when its error settled."""
    mcl = LidarMCL(grid, cfg, np.random.default_rng(rng_seed))
    mcl.start(decision)
    mcl.at_rest()
    errs = []
    for ranges in standing_scans:  # standing at power-up
        mcl.predict(path[0], path[0])
        mcl.update(ranges)
        errs.append(np.hypot(*(mcl.estimate()[0][:2] - path[0, :2])))
    dphi = float(mcl.estimate()[0][2] - path[0, 2])
    heading_error_deg = abs(float(np.degrees(np.arctan2(np.sin(dphi), np.cos(dphi)))))
    for k in range(1, len(path)):
        mcl.predict(opath[k - 1], opath[k])
        mcl.update(driving_scans[k - 1])
        errs.append(np.hypot(*(mcl.estimate()[0][:2] - path[k, :2])))
    e = np.array(errs)
    f = _fix_time(e)
    return {"source": decision.source, "fix_scan": f, "error_after_standing_m": float(e[STAND - 1]),
            "heading_error_after_standing_deg": heading_error_deg, "mean_error_driving_m": float(e[STAND:].mean()),
            "metres_driven": None if f is None else max(0.0, (f - STAND) * 0.1)}


def _decision(scheme: str, schemes: tuple[str, ...], doc: PoseRecordDoc, uwb) -> StartupDecision:
    """The start a scheme takes: the seed's rule (document and UWB; also when the robot was not moved), AMCL's
    plain (0, 0, 0), or a global start."""
    if scheme in (schemes[0], schemes[1], schemes[4]):
        return startup_pose(doc, uwb, now=60.0)
    if scheme == schemes[2]:
        return StartupDecision("plain", np.zeros(3), SEED_COV, "AMCL default")
    return StartupDecision("global", None, None, "global")


def _scheme_row(scheme: str, runs: list[dict]) -> dict:
    """A scheme's row: the errors after standing (median, largest; heading), the mean error while driving, runs
    settled under 0.3 m (and while standing), metres driven until then."""
    ok = [x for x in runs if x["fix_scan"] is not None]
    standing = [x for x in ok if x["fix_scan"] < STAND]
    m = [x["metres_driven"] for x in ok]
    after = [x["error_after_standing_m"] for x in runs]
    return {"scheme": scheme, "runs": len(runs), "correct": len(ok), "correct_while_standing": len(standing),
            "median_error_after_standing_m": float(np.median(after)), "max_error_after_standing_m": float(max(after)),
            "median_heading_error_after_standing_deg": float(np.median(
                [x["heading_error_after_standing_deg"] for x in runs])),
            "mean_error_driving_m": float(np.mean([x["mean_error_driving_m"] for x in runs])),
            "median_m_driven": float(np.median(m)) if m else None, "max_m_driven": float(max(m)) if m else None}


def run_startup(seed: int = 0, quick: bool = False, progress: ProgressFn | None = None,
                execution: ExecutionConfig | None = None) -> ExperimentResult:
    """Seed 004's start-up scheme as printed and with our standing rule vs AMCL's plain start vs global localization.

    The paths, fixes and scans are drawn here, in order; each scheme on each path is a task on ``execution``."""
    rng = np.random.default_rng([seed, 80])
    grid = office_map(rng)
    lidar = Lidar2D()
    n_rep = 2 if quick else 12
    cfg = LidarMCLConfig(max_particles=2000, global_particles=8000) if quick else LidarMCLConfig()
    printed = replace(cfg, still_rule="below")  # seed 004 4.3 as printed: update while standing if cov < 0.001
    schemes = ("seed 004 as printed (cov < 0.001)", "seed 004's start, our rule (cov > 0.001)",
               "AMCL plain start (0, 0, 0)", "global localization", "not moved (document trusted)")
    res: dict[str, list] = {s: [] for s in schemes}
    tick = Ticks(progress, n_rep * len(schemes))
    tasks = []
    for r in range(n_rep):
        length = 8.0 if quick else 20.0
        before, before_odo = corridor_run(grid, rng, length)  # the drive had it not been moved
        doc_pose = before[0]
        truth, odo = corridor_run(grid, rng, length)
        while np.hypot(*(truth[0, :2] - doc_pose[:2])) < 5.0:
            truth, odo = corridor_run(grid, rng, length)
        doc = PoseRecordDoc(0.0, tuple(doc_pose), tuple(map(tuple, np.diag([0.01, 0.01, 0.003]))))
        # the UWB fix and the scans are drawn once per path: every scheme on that path sees the same (paired)
        seen = {}
        for key, path in (("moved", truth), ("not moved", before)):
            seen[key] = (path[0, :2] + rng.normal(0, 0.05, 2),
                         [lidar.scan(grid, path[0], rng) for _ in range(STAND)],
                         [lidar.scan(grid, path[k], rng) for k in range(1, len(path))])
        for s in schemes:
            moved = s != schemes[4]
            path, opath = (truth, odo) if moved else (before, before_odo)
            uwb, standing_scans, driving_scans = seen["moved" if moved else "not moved"]
            tasks.append((grid, printed if s == schemes[0] else cfg, [seed, r, 5], _decision(s, schemes, doc, uwb),
                          path, opath, standing_scans, driving_scans))
    for k, run in enumerate(parallel_map(_start_run, tasks, execution, tick)):
        res[schemes[k % len(schemes)]].append(run)
    rows = [_scheme_row(s, res[s]) for s in schemes]
    cells = [[r["scheme"], r["runs"], f"{r['median_error_after_standing_m']:.3f}",
              f"{r['max_error_after_standing_m']:.3f}", f"{r['median_heading_error_after_standing_deg']:.1f}",
              f"{r['mean_error_driving_m']:.3f}", f"{r['correct']} ({r['correct_while_standing']})",
              "-" if r["median_m_driven"] is None else f"{r['median_m_driven']:.1f}"] for r in rows]
    text = "\n".join([
        f"startup: robot pushed 5+ m while powered off, UWB fix (5 cm) at power-up, {STAND} scans standing, then a "
        f"corridor drive ({n_rep} runs, {cfg.max_particles} particles, office seed {seed}); LIDAR updates while "
        "standing when the covariance is below 0.001 (seed 4.3 as printed) or above it (ours); after standing: the "
        "position error (median, largest) and the heading error (median); settled: runs whose error stays under "
        "0.3 m for 10 scans (in brackets: already while standing), and the metres driven until then (median)",
        format_table(["scheme", "runs", "after standing m", "largest m", "heading deg", "driving mean m", "settled",
                      "m driven"], cells),
        "",
        "seed 004 4.1: 'the robot is able to autonomously and quickly obtain an accurate position ... regardless of "
        "how far away the cart is from the starting point of the map' (no figures given)",
    ])
    return ExperimentResult(text, rows, {"rows": rows})


def plot_startup(result: ExperimentResult, out: Path) -> list[str]:
    """The position error after standing (median and largest) and the mean error while driving, per scheme."""
    rows = result.rows
    return [bar_figure(out / "startup_error.png", [r["scheme"] for r in rows],
                       {"median error after standing": [r["median_error_after_standing_m"] for r in rows],
                        "largest error after standing": [r["max_error_after_standing_m"] for r in rows],
                        "mean error while driving": [r["mean_error_driving_m"] for r in rows]},
                       "position error [m]", "startup: after the robot was moved while off", horizontal=True,
                       logy=True, xlabel="start-up scheme")]

STARTUP = Experiment("startup", run_startup, plot=plot_startup)
