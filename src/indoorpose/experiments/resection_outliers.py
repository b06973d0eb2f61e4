"""Robustness of space resection to gross errors (seed 000 [CodingImages2020] section 2.2.2).

Random scenes: 8-40 points on 2-3 walls, 1-8 m from the camera, image noise 0.3-1 px, and a
fraction of the observations carrying gross errors of 3-30 px. Unit weight, Tukey weight and
OpenCV (SQPNP + ``solvePnPRefineLM``; ``solvePnPRansac``; RANSAC followed by LM on its inliers)
solve the same inputs; we report the median and 90th percentile camera-centre error.

Scene ``k`` of outlier level ``i`` is drawn from its own stream, ``default_rng([seed, i, k])``, so the scenes
can be solved in batches on workers (``execution``) with the same result as in this process.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from indoorpose.camera import Camera
from indoorpose.execution import ExecutionConfig
from indoorpose.experiments._base import Experiment, ExperimentResult, ProgressFn, Ticks, parallel_map
from indoorpose.experiments._figures import line_figure
from indoorpose.geometry import pose_from_rvec_tvec
from indoorpose.sim.sites import seed_table
from indoorpose.solvers.resection import resect
from indoorpose.tables import format_table

__all__ = ["RESECTION_OUTLIERS", "random_scene", "run_resection_outliers", "METHODS"]

METHODS = ("unit", "tukey", "sqpnp+lm", "ransac", "ransac+lm")
LEVELS = (0.0, 0.1, 0.2, 0.3)


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def random_scene(rng: np.random.Generator, camera: Camera, outlier_fraction: float):
    """One random scene.

    Returns
    -------
    world : ndarray (N, 3)
    pixels : ndarray (N, 2)
        Noisy observations, some with gross errors.
    R_world_to_cam : ndarray (3, 3)
    center : ndarray (3,)
    is_outlier : ndarray (N,) bool
    """
    n = int(rng.integers(8, 41))
    n_walls = int(rng.integers(2, 4))
    # walls in the camera frame: planes n.X = d facing the camera, at 1-8 m along their normal
    walls = []
    base = rng.uniform(-0.3, 0.3)
    for k in range(n_walls):
        yaw = base + (k - (n_walls - 1) / 2) * rng.uniform(0.6, 1.1)
        normal = np.array([np.sin(yaw), rng.uniform(-0.15, 0.15), -np.cos(yaw)])
        normal /= np.linalg.norm(normal)
        walls.append((normal, -rng.uniform(1.5, 7.0)))
    pts: list = []
    width, height = camera.known_size()
    while len(pts) < n:
        uv = rng.uniform([0, 0], [width - 1, height - 1])
        ray = np.array([(uv[0] - camera.cx) / camera.fx, (uv[1] - camera.cy) / camera.fy, 1.0])
        best = None
        for normal, d in walls:
            den = normal @ ray
            if abs(den) < 1e-9:
                continue
            t = d / den
            if t > 0 and (best is None or t < best):
                best = t
        if best is not None and 1.0 <= best * np.linalg.norm(ray) <= 8.0:
            pts.append(best * ray)
    Xc = np.array(pts)
    R = _random_rotation(rng)
    C = rng.uniform(-5, 5, 3)
    world = Xc @ R + C  # X_world = R^T X_cam + C
    pixels = camera.project(world, R, C)
    pixels += rng.normal(0, rng.uniform(0.3, 1.0), pixels.shape)
    k = int(round(outlier_fraction * n))
    is_out = np.zeros(n, bool)
    if k:
        idx = rng.choice(n, k, replace=False)
        is_out[idx] = True
        ang = rng.uniform(0, 2 * np.pi, k)
        mag = rng.uniform(3, 30, k)
        pixels[idx] += np.column_stack([np.cos(ang), np.sin(ang)]) * mag[:, None]
    return world, pixels, R, C, is_out


def _opencv_estimates(world, pixels, camera: Camera) -> dict[str, np.ndarray]:
    K, dist = camera.K, camera.dist_coeffs
    out = {}
    ok, rvec, tvec = cv2.solvePnP(world, pixels, K, dist, flags=cv2.SOLVEPNP_SQPNP)
    if ok:
        rvec, tvec = cv2.solvePnPRefineLM(world, pixels, K, dist, rvec, tvec)
        out["sqpnp+lm"] = pose_from_rvec_tvec(rvec, tvec)[1]
    ok, rvec, tvec, inl = cv2.solvePnPRansac(world, pixels, K, dist)
    if ok:
        out["ransac"] = pose_from_rvec_tvec(rvec, tvec)[1]
        if inl is not None and len(inl) >= 4:
            sel = np.asarray(inl).ravel()
            rv, tv = cv2.solvePnPRefineLM(world[sel], pixels[sel], K, dist, rvec, tvec)
            out["ransac+lm"] = pose_from_rvec_tvec(rv, tv)[1]
    return out


def _finite(v: float) -> float | None:
    return v if np.isfinite(v) else None


#: scenes per task: one scene takes about 15 ms, a task's round trip about 5 ms
_BATCH = 25


def _scene_errors(seed: int, level: int, first: int, stop: int, camera: Camera) -> list[dict[str, float]]:
    """Camera-centre errors [m] of every method on scenes ``first..stop-1`` of outlier level ``LEVELS[level]``;
    ``inf`` where a method failed. Scene ``k`` is drawn from ``default_rng([seed, level, k])``."""
    out = []
    for k in range(first, stop):
        world, pixels, R, C, _ = random_scene(np.random.default_rng([seed, level, k]), camera, LEVELS[level])
        est = {}
        for w in ("unit", "tukey"):
            r = resect(world, pixels, camera, weighting=w)
            if r.ok:
                est[w] = r.camera_center
        est.update(_opencv_estimates(world, pixels, camera))
        out.append({m: float(np.linalg.norm(est[m] - C)) if m in est else float("inf") for m in METHODS})
    return out


def run_resection_outliers(seed: int = 0, quick: bool = False, trials: int | None = None,
                           execution: ExecutionConfig | None = None,
                           progress: ProgressFn | None = None) -> ExperimentResult:
    """Run the experiment.

    Parameters
    ----------
    seed : int
    quick : bool
        40 scenes per level instead of 300.
    trials : int, optional
        Scenes per outlier level (overrides ``quick``).
    execution : ExecutionConfig or Executor, optional
        Where the batches of scenes are solved (None: this process); the result does not depend on it.
    progress : callable, optional
        ``progress(done, total)`` after each batch of scenes.

    Returns
    -------
    ExperimentResult
    """
    camera = Camera(1000.0, 1000.0, 639.5, 359.5, (-0.05, 0.01, 0.0, 0.0), 1280, 720)
    n_trials = trials or (40 if quick else 300)
    tasks = [(seed, i, a, min(a + _BATCH, n_trials), camera) for i in range(len(LEVELS))
             for a in range(0, n_trials, _BATCH)]
    batches = parallel_map(_scene_errors, tasks, execution, Ticks(progress, len(tasks)))
    errors: dict[float, dict[str, list]] = {lvl: {m: [] for m in METHODS} for lvl in LEVELS}
    for (_, i, *_), batch in zip(tasks, batches):
        for scene in batch:
            for m in METHODS:
                errors[LEVELS[i]][m].append(scene[m])
    failures = {lvl: {m: int(np.count_nonzero(np.isinf(errors[lvl][m]))) for m in METHODS} for lvl in LEVELS}
    rows = []
    table = []
    for lvl in LEVELS:
        row: dict[str, Any] = {"outlier_fraction": lvl, "trials": n_trials}
        cells = [f"{100 * lvl:.0f}%"]
        for m in METHODS:
            e = np.array(errors[lvl][m])  # failures count as infinite error
            p50 = float(np.percentile(e, 50, method="nearest"))
            p90 = float(np.percentile(e, 90, method="nearest"))
            row[m] = {"median_m": _finite(p50), "p90_m": _finite(p90), "failed": failures[lvl][m]}
            cells.append(f"{100 * p50:.2f} / {100 * p90:.2f}")
        rows.append(row)
        table.append(cells)
    pooled = {m: np.concatenate([errors[lvl][m] for lvl in (0.1, 0.2)]) for m in METHODS}
    med = {m: float(np.percentile(pooled[m], 50, method="nearest")) for m in METHODS}
    zero = {m: float(np.percentile(errors[0.0][m], 50, method="nearest")) for m in METHODS}
    summary: dict[str, Any] = {
        "tukey_over_unit_median_10_20pct": med["tukey"] / med["unit"],
        "tukey_over_ransac_lm_median_10_20pct": med["tukey"] / med["ransac+lm"],
        "tukey_over_unit_median_0pct": zero["tukey"] / zero["unit"],
        "targets": {"tukey_over_unit_10_20pct": "<= 0.6", "tukey_over_ransac_lm_10_20pct": "<= 1.1",
                    "tukey_over_unit_0pct": "<= 1.05"},
        "trials_per_level": n_trials,
        "failed": {f"{lvl:.1f}": failures[lvl] for lvl in LEVELS},
    }
    summary["targets_met"] = bool(summary["tukey_over_unit_median_10_20pct"] <= 0.6
                                  and summary["tukey_over_ransac_lm_median_10_20pct"] <= 1.1
                                  and summary["tukey_over_unit_median_0pct"] <= 1.05)
    # seed 000 Tables 2-3: plane and elevation error, unit vs Tukey, on real data
    st = seed_table("coded_resection_results")
    tru = st.array("true_X", "true_Y", "true_Z")
    uni = st.array("unit_X", "unit_Y", "unit_Z")
    tuk = st.array("tukey_X", "tukey_Y", "tukey_Z")
    plane_u = np.linalg.norm((uni - tru)[:, :2], axis=1)
    plane_t = np.linalg.norm((tuk - tru)[:, :2], axis=1)
    seed_gain = float(np.mean(1 - plane_t / plane_u))
    summary["seed000_mean_plane_improvement_from_tables"] = seed_gain
    summary["ours_median_improvement_10_20pct"] = 1 - summary["tukey_over_unit_median_10_20pct"]
    text = "\n".join([
        f"resection-outliers: {n_trials} random scenes per level (8-40 points on 2-3 walls, 1-8 m, "
        "noise 0.3-1 px, gross errors 3-30 px)",
        "camera-centre error, median / 90th percentile, cm",
        format_table(["outliers", *METHODS], table),
        "failed solves (counted as infinite error): "
        + (", ".join(f"{m} {sum(failures[lvl][m] for lvl in LEVELS)}" for m in METHODS)),
        "",
        format_table(["figure", "ours", "target", "seed 000 (real data)"], [
            ["Tukey / unit median, 10-20% outliers", f"{summary['tukey_over_unit_median_10_20pct']:.3f}", "<= 0.6",
             f"plane improvement {100 * seed_gain:.1f}% (Tables 2-3; text: 39.43%)"],
            ["Tukey / RANSAC+LM median, 10-20%", f"{summary['tukey_over_ransac_lm_median_10_20pct']:.3f}", "<= 1.1",
             "-"],
            ["Tukey / unit median, 0% outliers", f"{summary['tukey_over_unit_median_0pct']:.3f}", "<= 1.05", "-"],
        ]),
        f"targets met: {'yes' if summary['targets_met'] else 'NO'}",
    ])
    return ExperimentResult(text, rows, summary)


def plot_resection_outliers(result: ExperimentResult, out: Path) -> list[str]:
    """Median camera error against the outlier fraction, one line per estimator."""
    rows = result.rows
    x = [100 * r["outlier_fraction"] for r in rows]
    methods = [k for k in rows[0] if isinstance(rows[0][k], dict)]
    return [line_figure(out / "resection_outliers.png", x,
                        {m: [100 * r[m]["median_m"] for r in rows] for m in methods}, "outliers [% of observations]",
                        "median camera error [cm]", "resection-outliers: median error vs outlier fraction",
                        logy=True)]

RESECTION_OUTLIERS = Experiment("resection-outliers", run_resection_outliers, plot=plot_resection_outliers)
