import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from indoorpose import Camera
from indoorpose._io import FileFormatError
from indoorpose.geometry import rvec_tvec_from_pose

DIST8 = (0.08, -0.12, 0.001, -0.002, 0.03, 0.01, -0.02, 0.005)


@pytest.mark.parametrize("dist", [(), (0.1, -0.2, 0.003, 0.001), (0.1, -0.2, 0.003, 0.001, 0.05), DIST8])
def test_projection_matches_opencv(dist):
    rng = np.random.default_rng(1)
    cam = Camera(900, 905, 640.3, 361.2, dist, 1280, 720)
    P = rng.uniform([-2, -1.5, 3], [2, 1.5, 9], (50, 3))
    R, _ = cv2.Rodrigues(np.array([0.05, -0.1, 0.02]))
    S = np.array([0.1, 0.2, -0.3])
    ours = cam.project(P, R, S)
    rvec, tvec = rvec_tvec_from_pose(R, S)
    ref, _ = cv2.projectPoints(P, rvec, tvec, cam.K, cam.dist_coeffs)
    np.testing.assert_allclose(ours, ref.reshape(-1, 2), atol=1e-9)


def test_points_behind_camera_are_nan():
    cam = Camera(800, 800, 320, 240)
    uv = cam.project_camera_points([[0, 0, 1], [0, 0, -1], [1, 1, 0]])
    assert np.all(np.isfinite(uv[0])) and np.all(np.isnan(uv[1:]))


@given(st.floats(-0.5, 0.5), st.floats(-0.35, 0.35))
@settings(max_examples=60)
def test_undistort_inverts_distort(x, y):
    cam = Camera(900, 905, 640.3, 361.2, DIST8[:5], 1280, 720)
    uv = cam.project_camera_points([[x, y, 1.0]])
    xn = cam.undistort_points(uv, normalized=True)
    np.testing.assert_allclose(xn[0], [x, y], atol=1e-9)


def test_undistort_without_distortion_is_identity_in_pixels():
    cam = Camera(800, 810, 320, 240)
    uv = np.array([[10.0, 20.0], [300.5, 400.25]])
    np.testing.assert_allclose(cam.undistort_points(uv), uv)


def test_yaml_round_trip(tmp_path):
    cam = Camera(1256.0, 1252.0, 694.0, 373.0, DIST8[:5], 1296, 730)
    path = tmp_path / "cam.yaml"
    cam.save(path)
    assert Camera.load(path) == cam
    assert not list(tmp_path.glob(".*tmp"))  # atomic write leaves no temporary file


def test_scaled_keeps_pixel_centre_convention():
    cam = Camera(100, 100, 49.5, 29.5, (), 100, 60)
    big = cam.scaled(2)
    assert big.cx == pytest.approx(99.5) and big.width == 200
    # a point projecting to pixel centre (0, 0) maps to the 2x image at (0.5, 0.5)
    p = np.array([[(0 - cam.cx) / cam.fx, (0 - cam.cy) / cam.fy, 1.0]])
    np.testing.assert_allclose(big.project_camera_points(p), [[0.5, 0.5]])


def test_opencv_filestorage_written_by_opencv(tmp_path):
    path = str(tmp_path / "calib.yml")
    fs = cv2.FileStorage(path, cv2.FILE_STORAGE_WRITE)
    K = np.array([[700.0, 0, 320.0], [0, 702.0, 240.0], [0, 0, 1]])
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", np.array([[0.1, -0.2, 0.001, 0.002, 0.05]]))
    fs.release()
    cam = Camera.load(path)
    assert (cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height) == (700, 702, 320, 240, 640, 480)
    assert cam.dist == pytest.approx((0.1, -0.2, 0.001, 0.002, 0.05))


def test_opencv_tutorial_camera_file(shared_data):
    cam = Camera.load(shared_data / "real" / "opencv_contrib_aruco_tutorial" / "tutorial_camera_params.yml")
    assert cam.fx == pytest.approx(628.158) and cam.cy == pytest.approx(260.908)
    assert cam.dist[:2] == pytest.approx((0.0995485, -0.206384))


@pytest.mark.parametrize("text, field", [
    ("fx: 1\nfy: 1\ncx: 0\n", "cy"),
    ("fx: -5\nfy: 1\ncx: 0\ncy: 0\n", "fx"),
    ("fx: 1\nfy: 1\ncx: 0\ncy: 0\ndist: [1, 2, 3]\n", "dist"),
    ("fx: .nan\nfy: 1\ncx: 0\ncy: 0\n", "fx"),
    ("fx: [1\n", "line"),
    ("camera_matrix: {rows: 3, cols: 3, data: [1, 2]}\n", "camera_matrix"),
])
def test_bad_camera_files_name_the_field(tmp_path, text, field):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(FileFormatError) as err:
        Camera.load(path)
    assert str(path) in str(err.value) and field in str(err.value)


def test_missing_camera_file(tmp_path):
    with pytest.raises(FileFormatError, match="nope.yaml: no such file"):
        Camera.load(tmp_path / "nope.yaml")
