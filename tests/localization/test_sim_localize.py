import cv2
import numpy as np
import pytest

from indoorpose import Camera
from indoorpose.localization.localize import Localizer, LocateConfig, read_image
from indoorpose.sim import Renderer, RenderOptions, bc129_site, corner_room_site, look_at, seed002_camera
from indoorpose.sitemap import SiteMap
from indoorpose.solvers.resection import ResectionConfig


def test_pipeline_recovers_rendered_pose(bc129_view):
    site, cam, view = bc129_view
    for weighting in ("tukey", "unit"):
        res = Localizer(site, cam, LocateConfig(resection=ResectionConfig(weighting=weighting))).locate(view.image, "v")
        assert res.ok, res.reason
        np.testing.assert_allclose(res.camera_center, view.camera_center, atol=0.01)
        assert np.all(res.resection.position_std_m < 0.01)
        assert all(m.used and m.weight > 0.5 for m in res.markers)


def test_centre_observations_need_four_markers(bc129_view):
    site, cam, view = bc129_view
    res = Localizer(site, cam, LocateConfig(observations="center")).locate(view.image)
    assert res.ok
    np.testing.assert_allclose(res.camera_center, view.camera_center, atol=0.05)
    few = Localizer(site, cam, LocateConfig(observations="center")).locate_detections(
        Localizer(site, cam).detector.detect(view.image)[:3])
    assert not few.ok and "need 4" in few.reason


def test_unmapped_marker_is_reported_not_used(bc129_view):
    site, cam, view = bc129_view
    keep = [m for m in site if m.id != 120]
    res = Localizer(SiteMap(keep), cam).locate(view.image)
    notes = {m.id: m for m in res.markers}
    assert not notes[120].used and "not in the site map" in notes[120].note
    assert res.ok


def test_distorted_camera_render_and_locate():
    site = corner_room_site()
    cam = Camera(1100, 1100, 640, 360, (-0.12, 0.05, 0.001, -0.0005), 1280, 720)
    S = np.array([2.5, 1.8, 1.3])
    R = look_at(S, [0.3, 0.4, 0.5])
    view = Renderer(site, cam, RenderOptions(noise_std=1.0)).render(R, S)
    res = Localizer(site, cam).locate(view.image)
    assert res.ok, res.reason
    np.testing.assert_allclose(res.camera_center, S, atol=0.01)
    # ignoring the distortion must do measurably worse
    flat = Camera(1100, 1100, 640, 360, (), 1280, 720)
    bad = Localizer(site, flat).locate(view.image)
    assert not bad.ok or np.linalg.norm(bad.camera_center - S) > 3 * np.linalg.norm(res.camera_center - S)


def test_degradations_change_the_image_deterministically():
    site, cam = bc129_site(), seed002_camera()
    S = np.array([3.0, 3.0, 1.6])
    R = look_at(S, [3.0, 7.1, 1.6])
    opts = RenderOptions(noise_std=4, blur_sigma=1.0, gradient=0.3, occlusion_probability=1.0)
    a = Renderer(site, cam, opts).render(R, S, np.random.default_rng(1))
    b = Renderer(site, cam, opts).render(R, S, np.random.default_rng(1))
    np.testing.assert_array_equal(a.image, b.image)
    assert set(a.occluded) == set(a.corners)
    clean = Renderer(site, cam, RenderOptions(noise_std=0)).render(R, S)
    assert np.abs(a.image.astype(int) - clean.image.astype(int)).mean() > 2


def test_image_size_mismatch_and_no_markers():
    site, cam = bc129_site(), seed002_camera()
    loc = Localizer(site, cam)
    res = loc.locate(np.zeros((100, 100), np.uint8))
    assert not res.ok and "calibrated for 1296x730" in res.reason
    res = loc.locate(np.full((730, 1296), 128, np.uint8))
    assert not res.ok and res.reason.startswith("no markers detected (searched: ")


def test_read_image_errors(tmp_path):
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not a png at all")
    img, err = read_image(bad)
    assert img is None and "bad.png" in err and "corrupt" in err
    img, err = read_image(tmp_path / "missing.jpg")
    assert img is None and "no such file" in err
    good = tmp_path / "g.png"
    cv2.imwrite(str(good), np.zeros((20, 24, 3), np.uint8))
    img, err = read_image(good)
    assert img.shape == (20, 24) and err == ""
    cv2.imwrite(str(good), np.zeros((5, 6, 3), np.uint8))
    img, err = read_image(good)
    assert img is None and "6x5 pixels is too small to hold a marker" in err


@pytest.mark.parametrize("pos", [0, 4, 9])
def test_corner_room_positions_localize(pos):
    from indoorpose.sim.sites import seed_table

    S = seed_table("corner_room_positions").array("gt_x", "gt_y", "gt_z")[pos]
    site, cam = corner_room_site(), seed002_camera()
    target = np.mean([m.center for m in site], axis=0)
    view = Renderer(site, cam).render(look_at(S, target), S)
    res = Localizer(site, cam).locate(view.image)
    assert res.ok and np.linalg.norm(res.camera_center - S) < 0.01


def test_room_walls_rendered_and_markers_still_found():
    from indoorpose.sim import bc129_room

    site, cam = bc129_site(), seed002_camera()
    S = np.array([4.0, 2.0, 1.67])
    R = look_at(S, [0.5, 6.0, 1.4])
    view = Renderer(site, cam, RenderOptions(noise_std=0), room=bc129_room()).render(R, S)
    img = view.image.astype(float)
    # floor (bottom rows) darker than the walls, ceiling (top centre) brighter
    assert img[-5:, 600:700].mean() < img[360, :].mean() < img[:5, 640:700].mean()
    res = Localizer(site, cam).locate(view.image)
    assert res.ok and np.linalg.norm(res.camera_center - S) < 0.01
