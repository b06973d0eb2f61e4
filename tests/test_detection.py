import cv2
import numpy as np
import pytest

from indoorpose.markers.apriltag import (
    DetectorConfig,
    MarkerDetector,
    apriltag3_to_opencv_corners,
    detect_markers,
    quad_center,
)


def _tag_image(angle_deg: float, family_dict=cv2.aruco.DICT_APRILTAG_36h11, mid=5):
    d = cv2.aruco.getPredefinedDictionary(family_dict)
    tag = cv2.aruco.generateImageMarker(d, mid, 200, borderBits=1)
    img = np.full((400, 400), 255, np.uint8)
    img[100:300, 100:300] = tag
    # true corners (pixel-centre convention): the black square spans 99.5 .. 299.5
    c = np.array([[99.5, 99.5], [299.5, 99.5], [299.5, 299.5], [99.5, 299.5]])
    H = cv2.getRotationMatrix2D((199.5, 199.5), angle_deg, 1.0)
    img = cv2.warpAffine(img, H, (400, 400), flags=cv2.INTER_LINEAR, borderValue=255)
    return img, c @ H[:, :2].T + H[:, 2]


@pytest.mark.parametrize("angle", [0.0, 30.0, 90.0, 145.0, 200.0, 300.0])
@pytest.mark.parametrize("backend", ["apriltag3", "opencv"])
def test_both_backends_give_opencv_order_and_convention(angle, backend):
    img, truth = _tag_image(angle)
    dets = detect_markers(img, ["apriltag_36h11"], DetectorConfig(backend=backend))
    assert [(d.family, d.id) for d in dets] == [("apriltag_36h11", 5)]
    # within half a pixel of the true corners, in TL, TR, BR, BL order of the printed tag
    np.testing.assert_allclose(dets[0].corners, truth, atol=0.6)


def test_apriltag3_conversion_is_permutation_and_half_pixel():
    at = np.array([[10.5, 0.5], [0.5, 0.5], [0.5, 10.5], [10.5, 10.5]])  # TR, TL, BL, BR, AprilTag pixels
    np.testing.assert_allclose(apriltag3_to_opencv_corners(at), [[0, 0], [10, 0], [10, 10], [0, 10]])


def test_quad_center_is_diagonal_intersection():
    c = np.array([[0.0, 0.0], [4.0, 0.0], [3.0, 2.0], [1.0, 2.0]])
    # diagonals (0,0)-(3,2) and (4,0)-(1,2) meet at (2, 4/3)
    np.testing.assert_allclose(quad_center(c), [2.0, 4.0 / 3.0])


def test_aruco_family_and_unknown_family():
    img, _ = _tag_image(20.0, cv2.aruco.DICT_6X6_250, 42)
    dets = detect_markers(img, ["aruco_6x6_250"])
    assert [(d.id, d.backend) for d in dets] == [(42, "opencv")]
    with pytest.raises(ValueError, match="unknown marker family"):
        MarkerDetector(["tag36h11"])
    with pytest.raises(ValueError, match="AprilTag 3 backend has no family"):
        MarkerDetector(["aruco_6x6_250"], DetectorConfig(backend="apriltag3"))


def test_rendered_view_detected_with_subpixel_corners(bc129_view):
    site, cam, view = bc129_view
    dets = MarkerDetector(site.families).detect(view.image)
    visible = set(view.fully_visible(cam.width, cam.height))
    found = {(d.family, d.id) for d in dets}
    assert visible <= found and len(visible) >= 5
    err = np.concatenate([np.linalg.norm(d.corners - view.corners[(d.family, d.id)], axis=1) for d in dets])
    # AprilTag 3 without edge refinement: 0.37 px RMS on rendered views (benchmarks/corner_accuracy.py)
    assert np.sqrt(np.mean(err**2)) < 0.5 and err.max() < 1.0


def test_real_apriltag_photos_recall_and_corners(shared_data):
    from indoorpose.evaluation.detection import match_to_reference, read_apriltag_reference

    folder = shared_data / "real" / "apriltag_test_data"
    det = MarkerDetector(["apriltag_36h11"], DetectorConfig())
    total = found = extras = 0
    worst = 0.0
    for jpg in sorted(folder.glob("*.jpg")):
        img = cv2.imread(str(jpg), cv2.IMREAD_GRAYSCALE)
        refs = [c for _, c in read_apriltag_reference(jpg.with_suffix(".txt"))]
        # converted corners + 0.5 px are in the reference's AprilTag convention, matched by geometry
        m = match_to_reference([d.corners for d in det.detect(img) if d.id == 0], refs)
        total += len(refs)
        found += m.matched
        extras += m.extras
        worst = max(worst, float(m.corner_diffs_px.max()))
    assert total == 47
    assert found >= 44 and extras <= 1
    assert worst < 1.0


def test_reference_reader_names_bad_line(tmp_path):
    from indoorpose._io import FileFormatError
    from indoorpose.evaluation.detection import read_apriltag_reference

    path = tmp_path / "ref.txt"
    path.write_text("0, (1 2), (3 4), (5 6), (7 8)\n0, (1 2), (3 4)\n")
    with pytest.raises(FileFormatError, match="line 2"):
        read_apriltag_reference(path)


def test_real_aruco_tutorial_photo(shared_data):
    img = cv2.imread(str(shared_data / "real" / "opencv_contrib_aruco_tutorial" / "singlemarkersoriginal.jpg"))
    dets = detect_markers(img, ["aruco_6x6_250"])
    assert {d.id for d in dets} >= {23, 40, 62, 98, 124, 203}
    for d in dets:
        assert d.corners.shape == (4, 2) and np.all(np.isfinite(d.corners))


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@given(st.integers(0, 586), st.floats(0, 360), st.floats(0.4, 1.2),
       st.sampled_from(["apriltag3", "opencv"]))
@settings(max_examples=25, deadline=None)
def test_decoder_property_any_id_rotation_scale(mid, angle, scale, backend):
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    tag = cv2.aruco.generateImageMarker(d, mid, 200, borderBits=1)
    img = np.full((400, 400), 255, np.uint8)
    img[100:300, 100:300] = tag
    truth = np.array([[99.5, 99.5], [299.5, 99.5], [299.5, 299.5], [99.5, 299.5]])
    H = cv2.getRotationMatrix2D((199.5, 199.5), angle, scale)
    img = cv2.warpAffine(img, H, (400, 400), flags=cv2.INTER_LINEAR, borderValue=255)
    truth = truth @ H[:, :2].T + H[:, 2]
    dets = detect_markers(img, ["apriltag_36h11"], DetectorConfig(backend=backend))
    assert [x.id for x in dets] == [mid]
    np.testing.assert_allclose(dets[0].corners, truth, atol=0.8)


def test_low_decision_margin_detections_are_dropped():
    img, _ = _tag_image(10.0)
    assert len(detect_markers(img, ["apriltag_36h11"], DetectorConfig(backend="apriltag3"))) == 1
    assert detect_markers(img, ["apriltag_36h11"], DetectorConfig(backend="apriltag3", min_decision_margin=1e6)) == []
