import cv2
import numpy as np
import pytest

from indoorpose.markers.detector import (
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


def _real_photos(shared_data):
    from indoorpose.evaluation.detection import read_apriltag_reference

    folder = shared_data / "real" / "apriltag_test_data"
    return [(cv2.imread(str(j), cv2.IMREAD_GRAYSCALE), [c for _, c in read_apriltag_reference(j.with_suffix(".txt"))])
            for j in sorted(folder.glob("*.jpg"))]


def _match_real(photos, config):
    from indoorpose.evaluation.detection import match_to_reference

    det = MarkerDetector(["apriltag_36h11"], config)
    found = extras = 0
    diffs = []
    for img, refs in photos:
        dets = det.detect(img)
        # converted corners + 0.5 px are in the reference's AprilTag convention, matched by geometry
        m = match_to_reference([d.corners for d in dets if d.id == 0], refs)
        found += m.matched
        extras += m.extras + sum(d.id != 0 for d in dets)
        diffs.extend(m.corner_diffs_px)
    return found, extras, np.array(diffs)


def test_real_apriltag_photos_unrefined_corners_are_the_reference(shared_data):
    # the reference is the AprilTag library's own output (decimate 1, no edge refinement): without
    # our refinement we reproduce it, which checks the corner convention and order
    found, extras, diffs = _match_real(_real_photos(shared_data), DetectorConfig(corner_refinement="none"))
    assert found == 47 and extras == 0
    assert diffs.max() < 0.15


def test_real_apriltag_photos_default_recall_and_corners(shared_data):
    found, extras, diffs = _match_real(_real_photos(shared_data), DetectorConfig())
    assert found == 47 and extras == 0
    # edge-fitted corners move off the library's threshold corners by 0.18 px (median); the largest
    # move, 1.04 px, is on a tag whose white margin is shaded (benchmarks/detection_real.py)
    assert np.median(diffs) < 0.3 and diffs.max() < 1.1


def test_real_apriltag_photos_automatic_contrast_finds_what_the_library_finds(shared_data):
    photos = _real_photos(shared_data)
    auto = MarkerDetector(["apriltag_36h11"], DetectorConfig(corner_refinement="none"))
    library = MarkerDetector(["apriltag_36h11"], DetectorConfig(corner_refinement="none", min_white_black_diff=5))
    for img, _ in photos:
        a, b = auto.detect(img), library.detect(img)
        assert len(a) == len(b) > 0
        np.testing.assert_allclose([d.corners for d in a], [d.corners for d in b], atol=1e-9)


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


def test_apriltag3_settings_reach_the_library():
    from indoorpose.markers.apriltag3 import Apriltag3Detector

    det = Apriltag3Detector("tag36h11", decode_sharpening=0.25)
    # pupil_apriltags writes decode_sharpening through int(): 0.25 would become 0
    assert det.tunable and det.decode_sharpening == 0.25
    img, _ = _tag_image(15.0)
    det.detect(img, min_white_black_diff=17)
    assert det.min_white_black_diff == 17
    det.detect(img)
    assert 5 <= det.min_white_black_diff <= 40


@pytest.mark.parametrize("noise,dim", [(0.0, 1.0), (2.0, 1.0), (4.0, 1.0), (2.0, 0.15), (4.0, 0.25)])
def test_automatic_contrast_keeps_every_tag_on_noisy_and_dim_renders(bc129_view, noise, dim):
    from indoorpose.sim import Renderer, RenderOptions

    site, cam, view = bc129_view
    clean = Renderer(site, cam, RenderOptions(noise_std=0.0, blur_sigma=0.5)).render(
        view.R_world_to_cam, view.camera_center, np.random.default_rng(1)).image
    rng = np.random.default_rng(2)
    img = np.clip(np.rint(clean * dim + 10 + rng.normal(0, noise, clean.shape)), 0, 255).astype(np.uint8)
    cfg = DetectorConfig(corner_refinement="none")
    auto = MarkerDetector(site.families, cfg).detect(img)
    library = MarkerDetector(site.families, DetectorConfig(corner_refinement="none",
                                                           min_white_black_diff=5)).detect(img)
    visible = set(view.fully_visible(cam.width, cam.height))
    assert {(d.family, d.id) for d in auto} == {(d.family, d.id) for d in library} >= visible


def test_range_and_noise_reads_rendered_noise():
    from indoorpose.imaging.contrast import range_and_noise

    rng = np.random.default_rng(0)
    y, x = np.mgrid[0:480, 0:640]
    shading = 60 + 120 * x / 640 + 20 * np.sin(y / 50.0)
    for sigma in (1.0, 2.0, 4.0):
        img = np.clip(np.rint(shading + rng.normal(0, sigma, shading.shape)), 0, 255).astype(np.uint8)
        r, s = range_and_noise(img, tail=0.01)
        assert abs(s - sigma) < 0.1 * sigma + 0.1
        # the 1st-99th percentile span of the noise-free shading
        assert abs(r - (np.percentile(shading[::4], 99) - np.percentile(shading[::4], 1))) < 3.0
        # the default leaves out only 0.05 % at each end: nearer the extremes
        r_default, _ = range_and_noise(img)
        assert r < r_default <= np.ptp(img)


@pytest.mark.parametrize("blur", [0.5, 1.0, 1.5])
def test_edge_refinement_is_accurate_and_unbiased_under_blur(bc129_view, blur):
    from indoorpose.sim import Renderer, RenderOptions

    site, cam, view = bc129_view
    img = Renderer(site, cam, RenderOptions(noise_std=2.0, blur_sigma=blur)).render(
        view.R_world_to_cam, view.camera_center, np.random.default_rng(4)).image
    stats = {}
    for mode in ("edge", "subpix", "none"):
        err, radial = [], []
        for d in MarkerDetector(site.families, DetectorConfig(corner_refinement=mode)).detect(img):
            t = view.corners[(d.family, d.id)]
            c = t.mean(axis=0)
            err.extend(np.linalg.norm(d.corners - t, axis=1))
            radial.extend(np.sum((d.corners - t) * (t - c) / np.linalg.norm(t - c, axis=1)[:, None], axis=1))
        stats[mode] = (float(np.sqrt(np.mean(np.square(err)))), float(np.mean(radial)))
    # blur pulls window-based corners (cornerSubPix) inwards; lines fitted to the edges are not moved
    assert stats["edge"][0] < 0.2 and abs(stats["edge"][1]) < 0.05
    assert stats["edge"][0] < 0.6 * stats["none"][0]
    assert stats["subpix"][1] < -0.1


@pytest.mark.slow
def test_edge_refinement_leaves_tiny_and_border_markers_alone():
    from indoorpose.markers.corners import refine_corners_edges

    img, truth = _tag_image(0.0)
    tiny = truth * 0.04  # 8 px across: cells of 1 px
    out, ok = refine_corners_edges(img, np.stack([tiny, truth - 150.0]), 8)
    assert not ok.any()
    np.testing.assert_array_equal(out, np.stack([tiny, truth - 150.0]))


def test_detect_regions_finds_what_the_whole_image_gives(bc129_view):
    site, cam, view = bc129_view
    det = MarkerDetector(site.families)
    full = det.detect(view.image)
    regions = []
    for d in full:
        lo, hi = d.corners.min(axis=0), d.corners.max(axis=0)
        pad = 0.5 * (hi - lo).max()
        regions.append((int(lo[0] - pad), int(lo[1] - pad), int(hi[0] + pad) + 1, int(hi[1] + pad) + 1))
    part = det.detect_regions(view.image, regions + regions[:2])  # overlapping regions: still once each
    assert [(d.family, d.id) for d in part] == [(d.family, d.id) for d in full]
    np.testing.assert_allclose([d.corners for d in part], [d.corners for d in full], atol=0.05)
    assert det.detect_regions(view.image, [(0, 0, 5, 5)]) == []


@pytest.mark.parametrize("blur", [0.5, 1.5])
def test_edge_refinement_numpy_and_compiled_give_the_same_corners(bc129_view, blur, monkeypatch):
    from indoorpose import kernels
    from indoorpose.markers.corners import refine_corners_edges
    from indoorpose.sim import Renderer, RenderOptions

    site, cam, view = bc129_view
    img = Renderer(site, cam, RenderOptions(noise_std=3.0, blur_sigma=blur)).render(
        view.R_world_to_cam, view.camera_center, np.random.default_rng(5)).image
    truth = np.array(list(view.corners.values()))
    rng = np.random.default_rng(6)
    # the true quads moved up to a pixel, some shrunk to cells under a pixel, some pushed over the image's edge
    quads = np.concatenate([truth + rng.uniform(-1.0, 1.0, truth.shape), truth[:3] * 0.05,
                            truth[:3] - truth[:3].min(axis=1, keepdims=True) - 2.0])
    got = {}
    for compiled in (False, True):
        monkeypatch.setitem(kernels._CHOICE, "compiled", compiled)
        got[compiled] = refine_corners_edges(img, quads, 8)
    np.testing.assert_array_equal(got[False][1], got[True][1])
    np.testing.assert_allclose(got[False][0], got[True][0], rtol=0, atol=1e-9)
    assert got[False][1][:len(truth)].mean() > 0.5 and not got[False][1][len(truth):].any()


def test_range_and_noise_numpy_and_compiled_agree_exactly(monkeypatch):
    from indoorpose import kernels
    from indoorpose.imaging.contrast import range_and_noise

    rng = np.random.default_rng(7)
    images = [rng.integers(0, 256, (730, 1296)).astype(np.uint8), np.full((60, 80), 128, np.uint8),
              np.clip(rng.normal(120, 3, (101, 37)), 0, 255).astype(np.uint8), np.zeros((5, 2), np.uint8),
              rng.integers(0, 256, (3, 3)).astype(np.uint8)]
    for img in images:
        got = []
        for compiled in (False, True):
            monkeypatch.setitem(kernels._CHOICE, "compiled", compiled)
            got.append([range_and_noise(img, step, tail) for step in (1, 4) for tail in (0.0005, 0.01, 0.5)])
        assert got[0] == got[1]
