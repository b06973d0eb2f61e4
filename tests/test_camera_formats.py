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
    path.write_text(ROS_OST.replace("plumb_bob", "equidistant"))
    with pytest.raises(FileFormatError, match=r"fisheye.yaml: field distortion_model: 'equidistant'"):
        Camera.load(path)
    path.write_text(ROS_OST.replace("plumb_bob", "rational_polynomial"))
    with pytest.raises(FileFormatError, match="rational_polynomial has 8 coefficients, got 5"):
        Camera.load(path)


def test_unknown_save_format(tmp_path):
    with pytest.raises(ValueError, match="indoorpose, opencv or ros"):
        CAM5.save(tmp_path / "x.yaml", format="matlab")
