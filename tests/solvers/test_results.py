"""Every result has one shape: keyword construction, status/reason/warnings, the position first in the covariance."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from indoorpose import Camera, resect
from indoorpose.localization.rig import RigLocateResult
from indoorpose.localization.tag_ranging import RangingLocate
from indoorpose.solvers.ranging import RangingFix
from indoorpose.solvers.resection import Resection, ResectionConfig
from indoorpose.solvers.result import Result, json_array, json_number
from indoorpose.solvers.rig_resection import RigResection, RigView, resect_rig_normalized
from indoorpose.solvers.rigid import RigidFit

RESULTS = [Resection, RigResection, RigidFit, RangingFix, RangingLocate, RigLocateResult]


@pytest.mark.parametrize("cls", RESULTS)
def test_results_share_the_base_and_are_built_with_keywords(cls):
    assert issubclass(cls, Result)
    with pytest.raises(TypeError):
        cls("failed", "a reason")  # positional construction is refused
    r = cls(status="failed", reason="why")
    assert not r.ok and r.reason == "why" and r.warnings == []
    assert np.all(np.isnan(r.position_std_m)) or r.position_std_m.size == 0
    with pytest.raises(ValueError, match="status"):
        cls(status="maybe")


def test_json_helpers_round_and_turn_non_finite_into_null():
    assert json_number(1.23456789, 3) == 1.235 and json_number(float("nan"), 3) is None
    assert json_array([[1.0, math.inf], [2.5, -0.0001]], 2) == [[1.0, None], [2.5, -0.0]]


@pytest.mark.parametrize(("weighting", "weight_per"), [("unit", "point"), ("tukey", "point"), ("tukey", "coordinate")])
def test_a_one_camera_rig_is_the_resection_with_the_same_settings(weighting, weight_per):
    """One IRLS loop serves both: a rig of one camera at its origin, started 2 cm and 10 mrad off, reaches the
    single-camera resection's pose, weights and sigma0 with gross errors among the points, for every weighting."""
    rng = np.random.default_rng(11)
    cam = Camera(900.0, 900.0, 640.0, 360.0, (), 1280, 720)
    world = rng.uniform([-2, -1, 4], [2, 1, 8], (40, 3))
    uv = cam.project(world, np.eye(3), np.array([0.1, -0.2, 0.3])) + rng.normal(0, 0.5, (40, 2))
    uv[:5] += rng.normal(0, 30.0, (5, 2))
    cfg = ResectionConfig(weighting=weighting, weight_per=weight_per)
    single = resect(world, uv, cam, config=cfg)
    view = RigView(np.eye(3), np.zeros(3), cam.fx, cam.fy, world, cam.undistort_points(uv, normalized=True))
    R0 = Rotation.from_rotvec([0.01, -0.005, 0.004]).as_matrix() @ single.R_world_to_cam
    joint = resect_rig_normalized([view], R0, single.camera_center + [0.02, -0.01, 0.015], cfg)
    assert single.ok and joint.ok, (single.reason, joint.reason)
    np.testing.assert_allclose(joint.rig_center, single.camera_center, atol=1e-7)
    np.testing.assert_allclose(joint.R_world_to_rig, single.R_world_to_cam, atol=1e-8)
    np.testing.assert_allclose(joint.weights[0], single.weights, atol=1e-6)
    assert joint.sigma0 == pytest.approx(single.sigma0, rel=1e-6)
    if weighting == "tukey":
        assert np.all(joint.weights[0][:5] < 0.2)  # the gross errors are rejected


def test_rig_resection_honours_iteration_limits_and_tolerances():
    """The rig's adjustment takes its limits from the config: one iteration does not converge from a start 5 cm
    off; a coarse tolerance stops it earlier than the default does."""
    rng = np.random.default_rng(5)
    cam = Camera(900.0, 900.0, 640.0, 360.0, (), 1280, 720)
    world = rng.uniform([-2, -1, 4], [2, 1, 8], (30, 3))
    uv = cam.project(world, np.eye(3), np.zeros(3)) + rng.normal(0, 0.5, (30, 2))
    view = RigView(np.eye(3), np.zeros(3), cam.fx, cam.fy, world, cam.undistort_points(uv, normalized=True))
    start = (Rotation.from_rotvec([0.03, 0.02, -0.01]).as_matrix(), np.array([0.05, -0.04, 0.03]))
    base = resect_rig_normalized([view], *start, ResectionConfig())
    one = resect_rig_normalized([view], *start, ResectionConfig(max_reweightings=1))
    coarse = resect_rig_normalized([view], *start, ResectionConfig(weighting="unit", tol_position_m=1.0,
                                                                    tol_angle_rad=1.0))
    fine = resect_rig_normalized([view], *start, ResectionConfig(weighting="unit"))
    assert base.ok and not one.ok and "no convergence after 1 iterations" in one.reason
    assert coarse.ok and fine.ok and coarse.iterations < fine.iterations


def test_a_one_camera_rig_and_a_resection_agree_on_the_covariance_order():
    """A rig of one camera at its origin is a plain resection: the same position block, in the same place."""
    rng = np.random.default_rng(4)
    cam = Camera(900.0, 900.0, 640.0, 360.0, (), 1280, 720)
    world = rng.uniform([-2, -1, 4], [2, 1, 8], (30, 3))
    C = np.array([0.1, -0.2, 0.3])
    R = np.eye(3)
    uv = cam.project(world, R, C) + rng.normal(0, 0.5, (30, 2))
    single = resect(world, uv, cam, weighting="unit")
    view = RigView(np.eye(3), np.zeros(3), cam.fx, cam.fy, world, cam.undistort_points(uv, normalized=True))
    joint = resect_rig_normalized([view], single.R_world_to_cam, single.camera_center,
                                  ResectionConfig(weighting="unit"))
    assert single.ok and joint.ok
    np.testing.assert_allclose(joint.rig_center, single.camera_center, atol=1e-6)
    np.testing.assert_allclose(joint.position_covariance, single.position_covariance, rtol=1e-3, atol=1e-12)
    np.testing.assert_allclose(joint.covariance[:3, :3], single.covariance[:3, :3], rtol=1e-3, atol=1e-12)
    np.testing.assert_allclose(joint.position_std_m, single.position_std_m, rtol=1e-3)


def _projected_detections(site, cam, R, S, rng):
    """Detections of every marker whose corners project inside the image in front of the camera (0.3 px noise)."""
    from indoorpose.markers.detector import Detection

    dets = []
    for m in site:
        zc = (m.corners - S) @ R.T
        px = cam.project(m.corners, R, S)
        if np.all(zc[:, 2] > 0.1) and np.all((px >= 0) & (px < [cam.image_size[0] - 1, cam.image_size[1] - 1])):
            px = px + rng.normal(0, 0.3, px.shape)
            dets.append(Detection(m.family, m.id, px, px.mean(axis=0), "test"))
    return dets


@pytest.mark.parametrize("method", ["resection", "ls", "srls", "mds", "mds-smacof"])
def test_every_method_writes_the_one_locate_record(method, locate_record):
    """Each method's record holds every schema key (null where it estimates nothing), the pose keys agree with
    each other (quaternion = R_world_to_cam^T, position block of the ROS covariance), and a failure nulls them."""
    from indoorpose.localization.localize import Localizer, LocateConfig
    from indoorpose.markers.detector import Detection
    from indoorpose.sim import bc129_site, look_at, seed002_camera

    site, cam = bc129_site(), seed002_camera()
    S = np.array([2.6, 3.3, 1.67])
    R = look_at(S, [0.0, 3.3, 1.6])
    dets = _projected_detections(site, cam, R, S, np.random.default_rng(2))
    loc = Localizer(site, cam, LocateConfig(method=method))
    rec = locate_record(loc.locate_detections(dets, "a.png").to_dict())
    assert rec["status"] == "ok" and rec["method"] == method
    np.testing.assert_allclose(rec["camera_center"], S, atol=0.2)
    P = np.array(rec["pose_covariance"], dtype=float)
    np.testing.assert_allclose(np.array(rec["position_covariance"], dtype=float), P[:3, :3])
    np.testing.assert_allclose(np.array(rec["camera_center_std_m"], dtype=float), np.sqrt(np.diag(P[:3, :3])),
                               atol=1e-6)
    if rec["R_world_to_cam"] is not None:
        q = rec["quaternion_xyzw"]
        assert q[3] >= 0
        np.testing.assert_allclose(Rotation.from_quat(q).as_matrix(), np.array(rec["R_world_to_cam"]).T, atol=1e-8)
    if method == "resection":
        assert rec["sigma0_px"] > 0 and rec["observations"] and rec["candidates"] is None
        assert np.all(np.isfinite(P))
    else:
        assert rec["covariance"] is None and rec["observations"] is None and rec["candidates"]
        assert np.all(np.isnan(P[3:]))  # no orientation covariance from ranges
    for failed in (loc.locate_detections([], "b.png"),
                   loc.locate_detections([Detection("apriltag_36h11", 999, dets[0].corners, dets[0].center, "x")])):
        rec = locate_record(failed.to_dict())
        assert rec["status"] == "failed" and rec["reason"] and rec["pose_covariance"] is None


@pytest.mark.parametrize("method", ["resection", "average", "srls"])
def test_rig_records_follow_the_same_schema(method, locate_record):
    """A rig frame's record is a locate record (the rig's origin and rotation in the pose keys), with the joint
    resection's ROS covariance turned from its left perturbation of R_world_to_rig into map-axis rotations."""
    from indoorpose.geometry import world_to_body_from_yaw
    from indoorpose.localization.rig import RigLocalizer, RigLocateConfig
    from indoorpose.sim import bc129_site, seed002_rig

    site, rig = bc129_site(), seed002_rig()
    C = np.array([2.6, 3.3, 1.67])
    Rw2r = world_to_body_from_yaw(0.4)
    rng = np.random.default_rng(3)
    dets = []
    for cam in rig:
        R = cam.R_rig_to_cam @ Rw2r
        dets.append(_projected_detections(site, cam.camera, R, C + Rw2r.T @ cam.center_rig, rng))
    res = RigLocalizer(site, rig, RigLocateConfig(method=method)).locate_detections(dets)
    rec = locate_record(res.to_dict(image="f0"))
    assert rec["status"] == "ok", rec["reason"]
    np.testing.assert_allclose(rec["camera_center"], C, atol=0.2)
    assert rec["n_markers"] == [len(d) for d in dets]
    if method == "resection":
        # the ROS block against a numerical check: perturb R_world_to_rig by d, read the map-axis rotation
        d = np.array([1e-6, -2e-6, 3e-6])
        R2 = Rotation.from_rotvec(d).as_matrix() @ res.R_world_to_rig
        theta = Rotation.from_matrix(R2.T @ res.R_world_to_rig).as_rotvec()  # R_b2w' = exp([theta]) R_b2w
        np.testing.assert_allclose(theta, -res.R_world_to_rig.T @ d, atol=1e-12)
        P = np.array(rec["pose_covariance"], dtype=float)
        T = -res.R_world_to_rig.T
        np.testing.assert_allclose(P[3:, 3:], T @ res.joint.covariance[3:, 3:] @ T.T, rtol=0, atol=1e-12)  # 12 decimals
        assert rec["sigma0_px"] is not None
