"""Accuracy of the user-facing tools, side by side with their references, in one run:

- calibration: ``indoorpose calibrate``'s library path on rendered chessboard, ChArUco and circle-grid
  photos (30 per pattern, seed 002's webcam 1280 x 720): intrinsics against the true camera;
- printed sheets: a rasterized page (600 dpi) of ``markers apriltag``: every tag found, its black square's
  side against the requested size, and the scale bar against 100 mm;
- evaluate: our statistics against evo's APE on the same TUM files (a noisy estimate at 10 Hz against a
  30 Hz truth, no alignment and Sim(3)).

    python benchmarks/tools_accuracy.py [--quick] [--json OUT]
"""

from __future__ import annotations

import io
import sys
import tempfile
from pathlib import Path

import numpy as np
from _util import parser, single_core, table, write_json


def calibration_rows(n: int) -> list[list]:
    from indoorpose.calibration import Pattern, PatternView, calibrate_views
    from indoorpose.sim.boards import board_views, render_board, seed002_webcam

    cam = seed002_webcam()
    rows = []
    for pat in (Pattern("chessboard", 9, 6, 0.025), Pattern("charuco", 7, 5, 0.04), Pattern("acircles", 4, 11, 0.02)):
        rng = np.random.default_rng(5)
        views = []
        for k, v in enumerate(board_views(pat, cam, rng, n)):
            det = pat.detect(render_board(pat, cam, v, rng))
            if det is not None:
                views.append(PatternView(str(k), det.image_points, det.object_points))
        res = calibrate_views(views, cam.image_size)
        c = res.camera
        rows.append([pat.kind, f"{len(views)}/{n}", f"{res.rms_px:.3f}", f"{c.fx - cam.fx:+.2f}",
                     f"{c.fy - cam.fy:+.2f}",
                     f"{c.cx - cam.cx:+.2f}", f"{c.cy - cam.cy:+.2f}", f"{c.dist[0] - cam.dist[0]:+.4f}",
                     f"{res.std['fx']:.2f}"])
    return rows


def sheet_rows(dpi: int = 600) -> list[list]:
    import cv2

    from indoorpose.markers.detector import detect_markers
    from indoorpose.markers.sheets import sheet_figures

    rows = []
    for fam, size in (("apriltag_36h11", 0.05), ("aruco_6x6_250", 0.04)):
        ids = [0, 7, 42, 99]
        fig = next(sheet_figures(fam, ids, size, "a4"))
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=dpi)
        img = cv2.imdecode(np.frombuffer(buf.getvalue(), np.uint8), cv2.IMREAD_GRAYSCALE)
        dets = detect_markers(img, [fam])
        px_mm = dpi / 25.4
        sides = np.concatenate([np.linalg.norm(np.roll(d.corners, -1, axis=0) - d.corners, axis=1) for d in dets])
        err = sides / px_mm - size * 1000
        r = img.shape[0] - int(round(6.5 * px_mm))
        black = np.r_[0, (img[r] < 100).astype(int), 0]
        runs = np.flatnonzero(np.diff(black) == -1) - np.flatnonzero(np.diff(black) == 1)
        rows.append([fam, f"{len(dets)}/{len(ids)}", f"{size * 1000:g}", f"{np.mean(err):+.3f}",
                     f"{np.max(np.abs(err)):.3f}",
                     f"{runs.max() / px_mm:.2f}"])
    return rows


def evaluate_rows() -> list[list]:
    from evo.core import metrics, sync
    from evo.tools import file_interface
    from scipy.spatial.transform import Rotation

    from indoorpose.evaluation.evaluate import EvaluationConfig, evaluate_poses
    from indoorpose.trajectories import read_poses, write_tum

    rng = np.random.default_rng(3)
    rows = []
    with tempfile.TemporaryDirectory() as d:
        t = 50.0 + np.arange(3000) / 30.0
        P = np.column_stack([3 + 2 * np.cos(0.1 * t), 2 + np.sin(0.07 * t), 1.3 + 0.05 * np.sin(t)])
        R = Rotation.random(len(t), random_state=2).as_matrix()
        write_tum(Path(d) / "truth.tum", t, P, R)
        te = t[::3] + rng.uniform(-0.004, 0.004, len(t[::3]))
        E = np.column_stack([3 + 2 * np.cos(0.1 * te), 2 + np.sin(0.07 * te), 1.3 + 0.05 * np.sin(te)])
        E = E + rng.normal(0, 0.03, E.shape)
        write_tum(Path(d) / "est.tum", te, 1.1 * E @ Rotation.from_euler("z", 0.2).as_matrix().T + 0.5, R[::3])
        write_tum(Path(d) / "est0.tum", te, E, R[::3])
        for name, fname, align in (("site frame", "est0.tum", "none"), ("Sim(3) aligned", "est.tum", "sim3")):
            ours = evaluate_poses(read_poses(Path(d) / fname), read_poses(Path(d) / "truth.tum"),
                                      EvaluationConfig(align=align)).stats
            ref = file_interface.read_tum_trajectory_file(str(Path(d) / "truth.tum"))
            est = file_interface.read_tum_trajectory_file(str(Path(d) / fname))
            ref, est = sync.associate_trajectories(ref, est, max_diff=0.01)
            if align == "sim3":
                est.align(ref, correct_scale=True)
            ape = metrics.APE(metrics.PoseRelation.translation_part)
            ape.process_data((ref, est))
            theirs = ape.get_all_statistics()
            worst = max(abs(ours[f"{k}_m"] / theirs[k] - 1) for k in ("rmse", "mean", "median", "std", "max"))
            rows.append([name, ref.num_poses, f"{ours['rmse_m']:.6f}", f"{theirs['rmse']:.6f}",
                         f"{ours['median_m']:.6f}",
                         f"{theirs['median']:.6f}", f"{worst:.1e}"])
    return rows


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="12 photos per pattern instead of 30")
    args = p.parse_args()
    single_core()
    cal = calibration_rows(12 if args.quick else 30)
    print("calibration on rendered photos (true camera fx 1256, fy 1252, cx 694, cy 373 px, k1 -0.08): estimate - "
          "truth")
    print(table(["pattern", "found", "rms px", "d fx", "d fy", "d cx", "d cy", "d k1", "sd fx"], cal))
    sh = sheet_rows()
    print("\nprinted sheets rasterized at 600 dpi: black-square side - requested, mm; scale bar length, mm")
    print(table(["family", "found", "size mm", "mean err mm", "max |err| mm", "scale bar mm"], sh))
    ev = evaluate_rows()
    print("\nevaluate vs evo APE (translation) on the same files")
    print(table(["case", "matched", "rmse ours", "rmse evo", "median ours", "median evo", "max rel diff"], ev))
    write_json(args.json, {"calibration": cal, "sheets": sh, "evaluate": ev})
    return 0


if __name__ == "__main__":
    sys.exit(main())
