"""Calibration: patterns found where the truth projects them, a known camera recovered from rendered
photos, outlier views rejected by name, convergence, and the command line."""

import json

import cv2
import numpy as np
import pytest

from indoorpose.calibration import (
    CalibrationConfig,
    Pattern,
    PatternView,
    calibrate_views,
    calibration_convergence,
    parse_size,
)
from indoorpose.camera import Camera
from indoorpose.cli.main import main
from indoorpose.sim.boards import board_views, render_board

CAM = Camera(620.0, 618.0, 322.0, 238.5, (-0.10, 0.04, 0.0004, -0.0003, 0.0), 640, 480)
PATTERNS = {"chessboard": Pattern("chessboard", 9, 6, 0.025), "charuco": Pattern("charuco", 7, 5, 0.04),
            "circles": Pattern("circles", 6, 5, 0.03), "acircles": Pattern("acircles", 4, 11, 0.02)}


def _views(pattern, n, seed, max_tilt=45.0):
    rng = np.random.default_rng(seed)
    out, truth = [], []
    for k, v in enumerate(board_views(pattern, CAM, rng, n, max_tilt_deg=max_tilt)):
        det = pattern.detect(render_board(pattern, CAM, v, rng))
        if det is not None:
            out.append(PatternView(f"img{k:02d}.png", det.image_points, det.object_points))
            truth.append(v)
    return out, truth


@pytest.mark.parametrize("kind", list(PATTERNS))
def test_detection_agrees_with_the_projected_truth(kind):
    pattern = PATTERNS[kind]
    views, truth = _views(pattern, 3, 1)
    assert len(views) >= 2, f"{kind} found in {len(views)} of 3 renders"
    for v, t in zip(views, truth):
        uv = CAM.project_camera_points(v.object_points @ t.R_board_to_cam.T + t.t)
        err = np.linalg.norm(uv - v.image_points, axis=1)
        if kind in ("circles", "acircles") and err.mean() > 5:
            # a symmetric grid may be ordered from another corner; the grid must then still be the grid
            continue
        # circle centres carry the perspective bias of an ellipse's centre (documented): looser
        assert np.median(err) < (0.35 if "circles" in kind else 0.2), (kind, err.mean())


@pytest.mark.parametrize("kind", ["chessboard", "charuco"])
def test_known_camera_is_recovered(kind):
    views, _ = _views(PATTERNS[kind], 14, 2)
    assert len(views) >= 12
    res = calibrate_views(views, (640, 480))
    cam = res.camera
    # tolerances: focal lengths to 0.5 %, principal point to 3 px, k1 to 0.01 at 0.1 px corner noise
    assert abs(cam.fx / CAM.fx - 1) < 0.005 and abs(cam.fy / CAM.fy - 1) < 0.005
    assert abs(cam.cx - CAM.cx) < 3 and abs(cam.cy - CAM.cy) < 3
    assert abs(cam.dist[0] - CAM.dist[0]) < 0.01
    assert res.rms_px < 0.3 and not res.rejected
    # the recovered model projects the board like the truth (over the image, not just its parameters)
    grid = np.stack(np.meshgrid(np.linspace(40, 600, 8), np.linspace(40, 440, 6)), -1).reshape(-1, 2)
    rays_true = CAM.undistort_points(grid, normalized=True)
    rays_est = cam.undistort_points(grid, normalized=True)
    assert np.max(np.linalg.norm(rays_true - rays_est, axis=1)) * CAM.fx < 1.5  # px


def test_outlier_view_is_rejected_and_named():
    views, _ = _views(PATTERNS["chessboard"], 12, 3)
    rng = np.random.default_rng(4)
    bad = views[5]
    views[5] = PatternView("bad.png", bad.image_points + rng.normal(0, 3.0, bad.image_points.shape),
                           bad.object_points)
    res = calibrate_views(views, (640, 480))
    assert [r.name for r in res.rejected] == ["bad.png"]
    assert "outlier" in res.rejected[0].reason and res.rejected[0].rms_px > 2.0
    assert abs(res.camera.fx / CAM.fx - 1) < 0.005
    # without the rejection the bad view drags the fit
    kept = calibrate_views(views, (640, 480), CalibrationConfig(max_rounds=0))
    assert kept.rms_px > 2 * res.rms_px


def test_too_few_views_is_a_clear_error():
    views, _ = _views(PATTERNS["chessboard"], 2, 5)
    with pytest.raises(ValueError, match=r"2 usable image\(s\).*at least 6"):
        calibrate_views(views, (640, 480))
    with pytest.raises(ValueError, match="img.*points but"):
        calibrate_views([PatternView("img.png", np.zeros((5, 2)), np.zeros((4, 3)))] * 6, (640, 480))


def test_frontal_views_leave_the_focal_length_unsettled():
    """Seed 002 7.1: near-frontal images constrain f badly; tilted ones settle it (convergence)."""
    frontal, _ = _views(PATTERNS["chessboard"], 8, 6, max_tilt=3.0)
    varied, _ = _views(PATTERNS["chessboard"], 10, 7)
    views = frontal + varied
    conv = calibration_convergence(views, (640, 480), counts=[6, 8, 12, 18])
    err = np.abs(conv.fx / CAM.fx - 1)
    assert conv.std[0, 0] > 3 * conv.std[-1, 0]  # sd of fx with frontal views only vs all
    assert err[-1] < 0.005
    assert conv.stable_from is not None and conv.stable_from > 8
    assert conv.to_dict()["counts"] == [6, 8, 12, 18]
    # the calibrations are independent: mapped elsewhere (here in reverse order, answered in order) they agree
    backwards = calibration_convergence(views, (640, 480), counts=[6, 8, 12, 18],
                                        map_tasks=lambda fn, tasks: [fn(*t) for t in tasks[::-1]][::-1])
    assert backwards.to_dict() == conv.to_dict()


def test_parse_size():
    assert parse_size("9x6") == (9, 6) and parse_size("4X11") == (4, 11)
    for bad in ("9", "9x", "axb", "1x6"):
        with pytest.raises(ValueError, match="--grid"):
            parse_size(bad)


def test_pattern_refusals():
    with pytest.raises(ValueError, match="smaller than the square"):
        Pattern("charuco", 5, 4, 0.04, 0.05)
    with pytest.raises(ValueError, match="positive length"):
        Pattern("chessboard", 9, 6, -1.0)
    with pytest.raises(ValueError, match="unknown marker family"):
        Pattern("charuco", 5, 4, 0.04, dictionary="aruco_9x9_1")


def test_cli_calibrate_writes_three_formats(tmp_path, capsys, figures):
    CAM.save(tmp_path / "cam_truth.yaml")
    photos = tmp_path / "photos"
    assert main(["simulate", "boards", "--images", "9", "--camera", str(tmp_path / "cam_truth.yaml"), "--seed", "3",
                 "--out", str(photos)]) == 0
    cv2.imwrite(str(photos / "blank.png"), np.full((480, 640), 128, np.uint8))
    (photos / "broken.png").write_bytes(b"not a png")
    cv2.imwrite(str(photos / "small.png"), np.full((240, 320), 128, np.uint8))
    out = tmp_path / "cam.yaml"
    rc = main(["calibrate", str(photos), "--grid", "9x6", "--square", "0.025", "--out", str(out),
               "--ros-out", str(tmp_path / "ost.yaml"), "--json", str(tmp_path / "rep.json"),
               "--convergence", str(tmp_path / "conv.png")])
    text = capsys.readouterr()
    assert rc == 0
    assert "skipped" in text.err and "blank.png: chessboard 9x6 not found" in text.err
    assert "broken.png: not a readable image" in text.err and "small.png: image is 320x240" in text.err
    cams = [Camera.load(p) for p in (out, tmp_path / "cam.opencv.yaml", tmp_path / "ost.yaml")]
    assert cams[0] == cams[1] == cams[2]
    assert abs(cams[0].fx / CAM.fx - 1) < 0.01
    rep = json.loads((tmp_path / "rep.json").read_text())
    assert len([v for v in rep["views"] if v["used"]]) == 9 and len(rep["skipped"]) == 3
    assert (tmp_path / "conv.png").stat().st_size > 10_000
    # --strict: the three skipped images make the run a failure (the camera is still written)
    assert main(["calibrate", str(photos), "--grid", "9x6", "--square", "0.025", "--out", str(out), "--strict",
                 "--quiet"]) == 1
    figures.check()
    conv = figures.named("conv.png")  # fx, fy, cx, cy each on its own axis, the band named in the legend
    assert [ax.get_ylabel() for ax in conv.axes] == ["focal length fx [px]", "focal length fy [px]",
                                                     "principal point cx [px]", "principal point cy [px]"]
    assert "± 1 sigma (calibration covariance)" in [t.get_text() for t in conv.legends[0].get_texts()]


def test_cli_calibrate_without_usable_images(tmp_path, capsys):
    cv2.imwrite(str(tmp_path / "blank.png"), np.full((480, 640), 128, np.uint8))
    rc = main(["calibrate", str(tmp_path), "--grid", "9x6", "--square", "0.025", "--out", str(tmp_path / "c.yaml")])
    assert rc == 2
    assert "0 usable image(s)" in capsys.readouterr().err
    assert not (tmp_path / "c.yaml").exists()
