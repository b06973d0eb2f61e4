"""Seed 002 section 7.1: focal length and principal point against the number of calibration images.

The seed took 64 chessboard photos and calibrated with the first n for n = 10..64: fx and fy sat
near 1290 px with 10-20 images, dropped to about 1257 px past 20 and were stationary (about 1255 px)
from 25 images on; cx and cy varied until about 40 images. Its explanation: "the first 20 images are
not different enough for a good calibration". We render 64 photos of a 9 x 6 chessboard (25 mm)
through a camera with the seed's final intrinsics (fx 1256, fy 1252, cx 694, cy 373 px, 1280 x 720),
the first 20 from nearly frontal poses (tilt <= 4 degrees) and the rest from varied ones (tilt <= 45
degrees), and calibrate with the first n images.

The poses are drawn from ``default_rng([seed, 71])``; photo ``k``'s image noise from ``default_rng([seed, 71, k])``.
The photos and the calibrations are tasks where ``execution`` says, with the same result anywhere.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from indoorpose.calibration import (
    CalibrationConfig,
    Pattern,
    PatternView,
    calibrate_views,
    calibration_convergence,
)
from indoorpose.execution import ExecutionConfig
from indoorpose.experiments._base import Experiment, ExperimentResult, ProgressFn, Ticks, parallel_map
from indoorpose.sim.boards import board_views, render_board, seed002_webcam
from indoorpose.tables import format_table

__all__ = ["CALIBRATION_CONVERGENCE", "run_calibration_convergence"]

#: seed 002 section 7.1 (text and Fig. 10-12): fx at a few image counts, final values
SEED_FX = {10: 1290.0, 20: 1290.0, 21: 1257.0, 25: 1255.0}
SEED_FINAL = {"fx": 1256.0, "fy": 1252.0, "cx": 694.0, "cy": 373.0}


def _photo(pattern: Pattern, camera, view, seed: int, k: int) -> PatternView | None:
    """Photo ``k`` rendered (noise from ``default_rng([seed, 71, k])``) and the pattern detected in it; None if not."""
    det = pattern.detect(render_board(pattern, camera, view, np.random.default_rng([seed, 71, k])))
    return None if det is None else PatternView(f"photo {k + 1}", det.image_points, det.object_points)


def run_calibration_convergence(seed: int = 0, quick: bool = False, out_dir: str | None = None,
                                execution: ExecutionConfig | None = None,
                                progress: ProgressFn | None = None) -> ExperimentResult:
    """Calibrate with the first n of 64 rendered photos (32 with ``quick``), n = 10..all; the photos and the
    calibrations are tasks where ``execution`` says (None: this process)."""
    n_total, n_frontal = (32, 10) if quick else (64, 20)
    camera = seed002_webcam()
    if quick:
        camera = camera.scaled(0.5)
    pattern = Pattern("chessboard", 9, 6, 0.025)
    rng = np.random.default_rng([seed, 71])
    poses = (board_views(pattern, camera, rng, n_frontal, max_tilt_deg=4.0, fill=(0.45, 0.6))
             + board_views(pattern, camera, rng, n_total - n_frontal))
    # units: a photo rendered and detected, a calibration of the convergence
    tick = Ticks(progress, 2 * len(poses))
    photos = parallel_map(_photo, [(pattern, camera, v, seed, k) for k, v in enumerate(poses)], execution, tick)
    views = [v for v in photos if v is not None]
    config = CalibrationConfig(min_views=6)
    full = calibrate_views(views, camera.known_size(), config)
    kept = [v for v, r in zip(views, full.views) if r.used]
    counts = list(range(5 if quick else 10, len(kept) + 1))
    tick.total = len(poses) + len(counts) + 1  # now that the views kept are known
    conv = calibration_convergence(kept, camera.known_size(), config, counts,
                                   map_tasks=lambda fn, tasks: parallel_map(fn, tasks, execution, tick))
    truth = {"fx": camera.fx, "fy": camera.fy, "cx": camera.cx, "cy": camera.cy}
    rows, cells = [], []
    show = [n for n in counts if n in (5, 8, 10, 15, 20, 21, 22, 25, 30, 32, 40, 50, 64) or n == counts[-1]]
    for i, n in enumerate(conv.counts):
        row = {"images": int(n), "fx": float(conv.fx[i]), "fy": float(conv.fy[i]), "cx": float(conv.cx[i]),
               "cy": float(conv.cy[i]), "std_fx": float(conv.std[i, 0])}
        rows.append(row)
        if n in show:
            seed_fx = next((SEED_FX[k] for k in sorted(SEED_FX, reverse=True) if n >= k), None) if not quick else None
            cells.append([n, f"{seed_fx:.0f}" if seed_fx else "-", f"{row['fx']:.1f}", f"{row['std_fx']:.1f}",
                          f"{row['fy']:.1f}", f"{row['cx']:.1f}", f"{row['cy']:.1f}"])
    last = [r for r in rows if r["images"] > counts[-1] - 35] if not quick else rows[-10:]
    mean_last = {k: float(np.mean([r[k] for r in last])) for k in ("fx", "fy", "cx", "cy")}
    text = "\n".join([
        f"calibration-convergence: seed 002 7.1 - {len(views)} rendered chessboard photos (9x6, 25 mm, "
        f"{camera.width}x{camera.height}), the first {n_frontal} nearly frontal; calibrated with the first n",
        format_table(["images", "seed fx", "fx", "sd fx", "fy", "cx", "cy"], cells),
        "",
        f"fx, fy within {100 * conv.tolerance:g} % of the all-images value from {conv.stable_from} images on "
        "(seed: stationary from about 25)",
        f"mean of the last {len(last)} values: fx {mean_last['fx']:.1f}, fy {mean_last['fy']:.1f}, "
        f"cx {mean_last['cx']:.1f}, cy {mean_last['cy']:.1f} px; truth {truth['fx']:.1f}, {truth['fy']:.1f}, "
        f"{truth['cx']:.1f}, {truth['cy']:.1f}" + ("" if quick else "; seed 1256, 1252, 694, 373"),
    ])
    if out_dir:
        from indoorpose.calibration.plots import plot_convergence

        Path(out_dir).mkdir(parents=True, exist_ok=True)
        plot_convergence(Path(out_dir) / "calibration_convergence.png", conv,
                         title="calibration-convergence: seed 002 7.1 in simulation", reference=truth,
                         reference_label="truth")
    summary = {"stable_from": conv.stable_from, "mean_of_last": mean_last, "truth": truth,
               "seed_final": SEED_FINAL, "views": len(views), "frontal": n_frontal}
    return ExperimentResult(text, rows, summary)


CALIBRATION_CONVERGENCE = Experiment("calibration-convergence", run_calibration_convergence)
