"""Camera files: our YAML, OpenCV FileStorage and ROS camera_info round trips, and refusals."""

import cv2
import numpy as np
import pytest

from indoorpose._io import FileFormatError
from indoorpose.camera import Camera

CAM5 = Camera(812.5, 810.25, 319.75, 241.5, (-0.21, 0.07, 0.001, -0.0005, -0.012), 640, 480)
CAM8 = Camera(900.0, 901.0, 640.2, 360.1, (0.1, -0.2, 0.001, 0.002, 0.03, 0.05, -0.01, 0.004), 1280, 720)

# as ROS's camera_calibration writes ost.yaml (ROS 1 and 2 alike)
ROS_OST = """image_width: 640
image_height: 480
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [812.5, 0.0, 319.75, 0.0, 810.25, 241.5, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.21, 0.07, 0.001, -0.0005, -0.012]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [790.1, 0.0, 318.2, 0.0, 0.0, 795.3, 240.9, 0.0, 0.0, 0.0, 1.0, 0.0]
"""


@pytest.mark.parametrize("fmt", ["indoorpose", "opencv", "ros"])
@pytest.mark.parametrize("cam", [CAM5, CAM8], ids=["plumb_bob", "rational"])
def test_round_trip(tmp_path, fmt, cam):
    path = tmp_path / f"cam_{fmt}.yaml"
    cam.save(path, format=fmt)
    back = Camera.load(path)
    assert back == cam


def test_opencv_file_is_read_by_opencv(tmp_path):
    path = tmp_path / "cv.yaml"
    CAM8.save(path, format="opencv")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    np.testing.assert_allclose(fs.getNode("camera_matrix").mat(), CAM8.K)
    np.testing.assert_allclose(fs.getNode("distortion_coefficients").mat().ravel(), CAM8.dist)
    assert int(fs.getNode("image_width").real()) == 1280
    fs.release()


def test_ros_file_as_camera_calibration_writes_it(tmp_path):
    path = tmp_path / "ost.yaml"
    path.write_text(ROS_OST)
    assert Camera.load(path) == CAM5


def test_ros_model_names_follow_the_coefficient_count(tmp_path):
    assert CAM5.to_ros_dict()["distortion_model"] == "plumb_bob"
    assert CAM8.to_ros_dict()["distortion_model"] == "rational_polynomial"
    four = Camera(500, 500, 320, 240, (0.1, 0.01, 0.0, 0.0), 640, 480)
    d = four.to_ros_dict()
    assert d["distortion_model"] == "plumb_bob" and d["distortion_coefficients"]["data"] == [0.1, 0.01, 0, 0, 0]


def test_ros_refusals_name_the_field(tmp_path):
    path = tmp_path / "fisheye.yaml"
    path.write_text(ROS_OST.replace("plumb_bob", "equidistant"))  # a fisheye has 4 coefficients, not 5
    with pytest.raises(FileFormatError, match="fisheye.yaml: field distortion_coefficients: distortion_model "
                                              "equidistant has 4 coefficients, got 5"):
        Camera.load(path)
    path.write_text(ROS_OST.replace("plumb_bob", "kannala_brandt"))
    with pytest.raises(FileFormatError, match=r"fisheye.yaml: field distortion_model: 'kannala_brandt'"):
        Camera.load(path)
    path.write_text(ROS_OST.replace("plumb_bob", "rational_polynomial"))
    with pytest.raises(FileFormatError, match="rational_polynomial has 8 coefficients, got 5"):
        Camera.load(path)


def test_unknown_save_format(tmp_path):
    with pytest.raises(ValueError, match="indoorpose, opencv or ros"):
        CAM5.save(tmp_path / "x.yaml", format="matlab")


FISHEYE = Camera(420.0, 421.0, 640.0, 360.0, (0.05, -0.01, 0.002, -0.0005), 1280, 720, "equidistant")


def test_fisheye_projection_equals_opencv_fisheye_and_inverts():
    import cv2

    rng = np.random.default_rng(11)
    X = np.column_stack([rng.uniform(-3, 3, 200), rng.uniform(-2, 2, 200), rng.uniform(0.2, 3, 200)])
    uv = FISHEYE.project_camera_points(X)
    ref, _ = cv2.fisheye.projectPoints(X.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), FISHEYE.K,
                                       np.array(FISHEYE.dist))
    np.testing.assert_allclose(uv, ref.reshape(-1, 2), atol=1e-9)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < 1280) & (uv[:, 1] >= 0) & (uv[:, 1] < 720)  # rays up to ~80 degrees
    assert inside.sum() > 100
    np.testing.assert_allclose(FISHEYE.undistort_points(uv[inside], normalized=True), (X[:, :2] / X[:, 2:])[inside],
                               atol=1e-9)


@pytest.mark.parametrize("fmt", ["indoorpose", "ros"])
def test_fisheye_round_trip(tmp_path, fmt):
    FISHEYE.save(tmp_path / "f.yaml", format=fmt)
    assert Camera.load(tmp_path / "f.yaml") == FISHEYE
    assert FISHEYE.ros_distortion() == ("equidistant", list(FISHEYE.dist))
    with pytest.raises(ValueError, match="no field for a fisheye model"):
        FISHEYE.save(tmp_path / "o.yaml", format="opencv")


@pytest.mark.slow
def test_a_fisheye_view_locates_and_the_pinhole_reading_is_refused():
    from indoorpose.localization.localize import Localizer
    from indoorpose.sim.render import Renderer, RenderOptions
    from indoorpose.sim.sequences import walk_poses
    from indoorpose.sim.sites import bc129_site

    site = bc129_site()
    _, Rs, Cs = walk_poses(2, 30.0, start_angle=np.pi)
    view = Renderer(site, FISHEYE, RenderOptions(noise_std=1.0)).render(Rs[0], Cs[0], np.random.default_rng(3))
    res = Localizer(site, FISHEYE).locate(view.image)
    assert res.ok and np.linalg.norm(res.camera_center - Cs[0]) < 0.01
    # the same image read as a plain pinhole camera (the fisheye's distortion ignored) is no silent wrong pose
    pinhole = Camera(FISHEYE.fx, FISHEYE.fy, FISHEYE.cx, FISHEYE.cy, (), 1280, 720)
    assert not Localizer(site, pinhole).locate(view.image).ok
