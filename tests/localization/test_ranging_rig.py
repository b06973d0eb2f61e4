"""Marker poses in the camera frame, ranging localization, camera rigs and their joint resection."""

from __future__ import annotations

import json

import numpy as np
import pytest

from indoorpose._io import FileFormatError
from indoorpose.experiments.ranging_experiments import render_rig
from indoorpose.geometry import world_to_body_from_yaw
from indoorpose.localization.localize import Localizer, LocateConfig
from indoorpose.localization.rig import CameraRig, R_rig_to_cam_from_angles, RigLocalizer, RigLocateConfig
from indoorpose.localization.tag_ranging import RangeNoiseModel, locate_from_tags, tag_poses_in_camera
from indoorpose.markers.detector import Detection, MarkerDetector
from indoorpose.sim import Renderer, RenderOptions, bc129_rig_poses, bc129_room, bc129_site, seed002_rig


def _exact_detections(view, families=None):
    """Detections at the rendered truth (noise-free corners)."""
    out = []
    for (fam, mid), c in view.corners.items():
        if np.all(c >= 0) and np.all(c[:, 0] < 1296) and np.all(c[:, 1] < 730):
            out.append(Detection(fam, mid, c.copy(), c.mean(axis=0), "truth"))
    return out


def test_tag_poses_exact_on_true_corners(bc129_view):
    site, cam, view = bc129_view
    tags, notes = tag_poses_in_camera(_exact_detections(view), site, cam)
    assert len(tags) >= 5 and not notes
    for t in tags:
        true_cam = view.R_world_to_cam @ (t.marker.center - view.camera_center)
        np.testing.assert_allclose(t.position_cam, true_cam, atol=1e-6)
        # the chosen solution implies the true camera rotation
        np.testing.assert_allclose(t.R_world_to_cam, view.R_world_to_cam, atol=1e-5)
        assert not t.ambiguous


def test_ambiguous_marker_resolved_by_others(bc129_view):
    site, cam, view = bc129_view
    tags, _ = tag_poses_in_camera(_exact_detections(view), site, cam)
    # force marker 0 to the wrong IPPE solution and mark it ambiguous: consensus must flip it back
    from indoorpose.localization.tag_ranging import _resolve_by_consensus

    tags[0].swap()
    tags[0].ambiguous = True
    _resolve_by_consensus(tags, 10.0)
    assert not tags[0].ambiguous and tags[0].resolved_by == "other markers"
    np.testing.assert_allclose(tags[0].R_world_to_cam, view.R_world_to_cam, atol=1e-5)


@pytest.mark.parametrize("method", ["ls", "srls", "mds"])
def test_locate_from_true_tags_exact(bc129_view, method):
    site, cam, view = bc129_view
    tags, _ = tag_poses_in_camera(_exact_detections(view), site, cam)
    r = locate_from_tags(tags, method)
    assert r.ok, r.reason
    # all tags of this view are on the wall x = 0: SRLS/MDS see two mirror positions and the
    # markers' facing direction picks the one in the room
    np.testing.assert_allclose(r.camera_center, view.camera_center, atol=1e-5)
    if method != "ls":
        assert len(r.candidates) == 2 and any("resolved by the markers' facing" in w for w in r.warnings)


def test_affine12_fails_on_one_wall_rigid_does_not(bc129_view):
    site, cam, view = bc129_view
    tags, _ = tag_poses_in_camera(_exact_detections(view), site, cam)
    assert not locate_from_tags(tags, "ls", ls_model="affine12").ok
    assert locate_from_tags(tags, "ls", ls_model="rigid").ok


def test_localizer_methods_on_rendered_view(bc129_view):
    site, cam, view = bc129_view
    for method, tol in (("resection", 0.01), ("ls", 0.15), ("srls", 0.15), ("mds", 0.2)):
        res = Localizer(site, cam, LocateConfig(method=method)).locate(view.image)
        assert res.ok, (method, res.reason)
        assert np.linalg.norm(res.camera_center - view.camera_center) < tol, method
        d = res.to_dict()
        assert d["method"] == method
        json.dumps(d)


def test_known_height_removes_vertical_dilution(bc129_view):
    site, cam, view = bc129_view
    dets = MarkerDetector(site.families).detect(view.image)
    tags, _ = tag_poses_in_camera(dets, site, cam)
    r3 = locate_from_tags(tags, "srls")
    r2 = locate_from_tags(tags, "srls", known_height_m=float(view.camera_center[2]))
    assert r2.camera_center[2] == view.camera_center[2]
    C = view.camera_center
    assert np.linalg.norm(r2.camera_center - C) <= np.linalg.norm(r3.camera_center - C)


def test_too_few_markers_for_ranging_fail_cleanly(bc129_view):
    site, cam, view = bc129_view
    tags, _ = tag_poses_in_camera(_exact_detections(view)[:3], site, cam)
    r = locate_from_tags(tags, "srls")
    assert not r.ok and "too few markers" in r.reason
    with pytest.raises(ValueError, match="method"):
        locate_from_tags(tags, "trilateration")


def test_range_noise_model_fit_recovers_parameters():
    rng = np.random.default_rng(0)
    truth = RangeNoiseModel(0.003, 0.3)
    d = rng.uniform(1, 7, 4000)
    e = rng.normal(0, truth.sigma(d, 1256.0, 0.1))
    e[:40] += 1.0  # blunders must not inflate the floor
    fit = RangeNoiseModel.fit(d, e, 1256.0, 0.1)
    assert fit.c_px == pytest.approx(0.3, rel=0.05)
    assert fit.a_m == pytest.approx(0.003, abs=0.002)


# ------------------------------------------------------------------------------------------------ rig

def test_rig_angles_forward_camera():
    R = R_rig_to_cam_from_angles(0.0)
    # the camera looks along rig +x, image right is rig -y, image down is rig -z
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(R @ [0, -1, 0], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(R @ [0, 0, -1], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(R_rig_to_cam_from_angles(90.0) @ [0, 1, 0], [0, 0, 1], atol=1e-12)


def test_rig_file_round_trip(tmp_path):
    rig = seed002_rig()
    rig.save(tmp_path / "rig.yaml")
    back = CameraRig.load(tmp_path / "rig.yaml")
    assert back.names == rig.names
    for a, b in zip(rig, back):
        np.testing.assert_allclose(a.R_rig_to_cam, b.R_rig_to_cam, atol=1e-12)
        np.testing.assert_allclose(a.center_rig, b.center_rig, atol=1e-12)
        assert a.camera == b.camera


def test_rig_file_with_camera_path_and_angles(tmp_path):
    seed002_rig().cameras[0].camera.save(tmp_path / "cam.yaml")
    (tmp_path / "rig.yaml").write_text(
        "name: two\ncameras:\n  - {name: front, camera: cam.yaml, position: [0.1, 0, 0], yaw_deg: 0}\n"
        "  - {name: left, camera: cam.yaml, position: [0, 0.1, 0], yaw_deg: 90}\n")
    rig = CameraRig.load(tmp_path / "rig.yaml")
    np.testing.assert_allclose(rig.cameras[1].R_rig_to_cam, R_rig_to_cam_from_angles(90.0), atol=1e-12)


@pytest.mark.parametrize(
    "text, match",
    [
        ("cameras: []\n", "non-empty 'cameras'"),
        ("cameras:\n  - {name: a, position: [0, 0, 0]}\n", r"cameras\[0\] \(a\): field camera"),
        ("cameras:\n  - {name: a, camera: missing.yaml}\n", r"cameras\[0\] \(a\): field camera"),
        ("cameras:\n  - {name: a, camera: {fx: 1, fy: 1, cx: 0}}\n", "missing cy"),
        ("cameras:\n  - {name: a, camera: {fx: 1, fy: 1, cx: 0, cy: 0}, position: [0, 0]}\n", "field position"),
        ("cameras:\n  - {name: a, camera: {fx: 1, fy: 1, cx: 0, cy: 0}, R_rig_to_cam: [[2, 0, 0], [0, 1, 0], [0, 0, "
         "1]]}\n",
         "not a rotation"),
        ("cameras:\n  - {name: a, camera: {fx: 1, fy: 1, cx: 0, cy: 0}}\n  - {name: a, camera: {fx: 1, fy: 1, cx: 0, "
         "cy: 0}}\n",
         "repeated: a"),
        ("cameras:\n  - {name: a, camera: {fx: 1, fy: 1, cx: 0, cy: 0}, yaw_deg: east}\n", "must be numbers"),
    ],
)
def test_rig_file_errors_name_the_field(tmp_path, text, match):
    p = tmp_path / "rig.yaml"
    p.write_text(text)
    with pytest.raises(FileFormatError, match=match):
        CameraRig.load(p)


@pytest.fixture(scope="module")
def rig_frames():
    site = bc129_site()
    rig = seed002_rig()
    ren = Renderer(site, rig.cameras[0].camera, RenderOptions(noise_std=2.0, blur_sigma=0.5), room=bc129_room())
    det = MarkerDetector(site.families)
    rng = np.random.default_rng(11)
    frames = []
    for pose in bc129_rig_poses()[:4]:
        Rw2r = world_to_body_from_yaw(pose["yaw_rad"])
        frames.append((pose["center"], Rw2r, render_rig(ren, rig, Rw2r, pose["center"], rng, det)))
    return site, rig, frames


def test_rig_joint_resection_recovers_pose_and_beats_average(rig_frames):
    site, rig, frames = rig_frames
    joint = RigLocalizer(site, rig, RigLocateConfig(method="resection"))
    avg = RigLocalizer(site, rig, RigLocateConfig(method="average"))
    e_joint, e_avg = [], []
    for C, Rw2r, dets in frames:
        rj = joint.locate_detections(dets)
        ra = avg.locate_detections(dets)
        assert rj.ok and ra.ok
        e_joint.append(np.linalg.norm(rj.rig_center - C))
        e_avg.append(np.linalg.norm(ra.rig_center - C))
        # rotation within 0.05 degrees
        from indoorpose.localization.tag_ranging import rotation_angle_deg

        assert rotation_angle_deg(rj.R_world_to_rig, Rw2r) < 0.05
        # the stated standard deviation is honest: error within 4 sigma per axis (plus 0.1 mm)
        assert np.all(np.abs(rj.rig_center - C) <= 4 * rj.position_std_m + 1e-4)
    assert max(e_joint) < 0.002
    assert np.mean(e_joint) < np.mean(e_avg)



@pytest.mark.parametrize("method", ["resection", "average"])
def test_rig_resections_take_tukey_c_and_observations(rig_frames, method):
    """The joint and the averaged resection both use ``resection.tukey_c`` and ``observations`` (the averaged
    one once dropped c, and ``locate --rig`` dropped both)."""
    from indoorpose.solvers.resection import ResectionConfig

    site, rig, frames = rig_frames
    C, _, dets = frames[0]
    base = RigLocalizer(site, rig, RigLocateConfig(method=method)).locate_detections(dets)
    tight = RigLocalizer(site, rig, RigLocateConfig(method=method, resection=ResectionConfig(tukey_c=1.0)))
    centre = RigLocalizer(site, rig, RigLocateConfig(method=method, observations="center"))
    r_tight, r_centre = tight.locate_detections(dets), centre.locate_detections(dets)
    assert base.ok and r_tight.ok and r_centre.ok
    assert not np.array_equal(base.rig_center, r_tight.rig_center)
    assert not np.array_equal(base.rig_center, r_centre.rig_center)
    if method == "resection":  # one adjustment of all cameras: corners carry more information than centres
        assert np.linalg.norm(r_centre.position_std_m) > np.linalg.norm(base.position_std_m)
    else:  # a camera seeing 3 markers has 12 corners but only 3 centres: it drops out of the average
        assert r_centre.warnings and not base.warnings
    assert np.linalg.norm(r_centre.rig_center - C) < 0.05

def test_rig_joint_resection_honours_the_whole_resection_config(rig_frames):
    """The joint adjustment takes every setting of the resection config it can act on (it once dropped 11 of them:
    an iteration limit of 1, per-coordinate weights and a 1 m tolerance gave identical results)."""
    from indoorpose.solvers.resection import ResectionConfig

    site, rig, frames = rig_frames
    C, _, dets = frames[0]

    def run(**kw):
        return RigLocalizer(site, rig, RigLocateConfig(method="resection",
                                                       resection=ResectionConfig(**kw))).locate_detections(dets)

    base = run()
    assert base.ok
    # a limit of one iteration cannot converge (the single-camera starts fail the same way)
    one = run(max_reweightings=1, max_iterations=1)
    assert not one.ok and "no convergence" in one.reason
    per_coordinate = run(weight_per="coordinate")
    assert per_coordinate.ok and not np.array_equal(per_coordinate.rig_center, base.rig_center)
    coarse = run(weighting="unit", tol_position_m=1.0, tol_angle_rad=1.0)
    fine = run(weighting="unit")
    assert coarse.ok and fine.ok and coarse.joint.iterations < fine.joint.iterations
    # the weak-geometry warning follows its ratio
    assert not base.warnings
    weak = run(weak_geometry_ratio=1e-9)
    assert any("weak geometry" in w for w in weak.warnings)
    np.testing.assert_array_equal(weak.rig_center, base.rig_center)


def test_rig_ranging_methods(rig_frames):
    site, rig, frames = rig_frames
    C, _, dets = frames[0]
    for method, tol in (("ls", 0.05), ("srls", 0.15), ("mds", 0.3)):
        r = RigLocalizer(site, rig, RigLocateConfig(method=method)).locate_detections(dets)
        assert r.ok and np.linalg.norm(r.rig_center - C) < tol, (method, r.reason)
    seed_way = RigLocalizer(site, rig, RigLocateConfig(method="srls", range_model="seed")).locate_detections(dets)
    assert seed_way.ok


def test_rig_bad_input(rig_frames):
    site, rig, frames = rig_frames
    loc = RigLocalizer(site, rig)
    with pytest.raises(ValueError, match="3 cameras"):
        loc.locate_detections([[]])
    r = loc.locate_detections([[], [], []])
    assert not r.ok and "no mapped markers" in r.reason
    with pytest.raises(ValueError, match="method"):
        RigLocalizer(site, rig, RigLocateConfig(method="magic"))
