import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from indoorpose import Camera, ResectionConfig, resect
from indoorpose.geometry import pose_from_rvec_tvec, rvec_tvec_from_pose
from indoorpose.solvers.resection import collinearity_jacobian, project_photogrammetric

CAM = Camera(1000.0, 990.0, 640.0, 360.0, (0.05, -0.02, 0.001, -0.001), 1280, 720)


def _rotation(rng):
    R, _ = cv2.Rodrigues(rng.normal(0, 1.0, 3))
    return R


def _scene(rng, n=20, depth=(2.0, 8.0), planar=False):
    """Random points in front of a random camera; returns world, pixels, R, S."""
    R = _rotation(rng)
    S = rng.uniform(-5, 5, 3)
    z = rng.uniform(*depth, n) if not planar else None
    u = rng.uniform(50, 1230, n)
    v = rng.uniform(50, 670, n)
    if planar:
        # points on a plane 4 m ahead, tilted
        n_pl = np.array([0.3, -0.2, -1.0])
        rays = np.column_stack([(u - CAM.cx) / CAM.fx, (v - CAM.cy) / CAM.fy, np.ones(n)])
        t = -4.0 / (rays @ n_pl)
        Xc = rays * t[:, None]
    else:
        Xc = np.column_stack([(u - CAM.cx) / CAM.fx * z, (v - CAM.cy) / CAM.fy * z, z])
    world = Xc @ R + S
    return world, CAM.project(world, R, S), R, S


@given(st.integers(0, 2**32 - 1), st.integers(4, 40), st.booleans(), st.sampled_from(["unit", "tukey"]))
@settings(max_examples=60, deadline=None)
def test_noise_free_pose_is_recovered(seed, n, planar, weighting):
    rng = np.random.default_rng(seed)
    world, pixels, R, S = _scene(rng, n, planar=planar)
    res = resect(world, pixels, CAM, weighting=weighting)
    assert res.ok, res.reason
    np.testing.assert_allclose(res.camera_center, S, atol=1e-6)
    np.testing.assert_allclose(res.R_world_to_cam, R, atol=1e-8)
    assert res.sigma0 < 1e-5
    np.testing.assert_allclose(res.weights, 1.0, atol=1e-6)


@given(st.integers(0, 2**32 - 1))
@settings(max_examples=40, deadline=None)
def test_jacobian_matches_finite_differences(seed):
    rng = np.random.default_rng(seed)
    P = rng.uniform(-3, 3, (12, 3))
    params = np.array([*rng.uniform(-1, 1, 3) + [0, 0, 10], *rng.uniform(-0.8, 0.8, 3)])
    xy, J, _ = collinearity_jacobian(params, P, 900.0, 880.0)
    np.testing.assert_allclose(xy, project_photogrammetric(params, P, 900.0, 880.0))
    h = 1e-6
    for k in range(6):
        e = np.zeros(6)
        e[k] = h
        fd = (project_photogrammetric(params + e, P, 900.0, 880.0)
              - project_photogrammetric(params - e, P, 900.0, 880.0)) / (2 * h)
        np.testing.assert_allclose(J[:, :, k], fd, rtol=1e-5, atol=1e-5)


def test_unit_weight_equals_opencv_least_squares_without_distortion():
    cam = Camera(1000.0, 990.0, 640.0, 360.0, (), 1280, 720)
    rng = np.random.default_rng(5)
    world, pixels, R, S = _scene(rng, 30)
    pixels = cam.project(world, R, S) + rng.normal(0, 0.5, (30, 2))
    ours = resect(world, pixels, cam, weighting="unit")
    ok, rvec, tvec = cv2.solvePnP(world, pixels, cam.K, None, flags=cv2.SOLVEPNP_SQPNP)
    rvec, tvec = cv2.solvePnPRefineLM(world, pixels, cam.K, None, rvec, tvec,
                                      (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 200, 1e-12))
    _, S_cv = pose_from_rvec_tvec(rvec, tvec)
    np.testing.assert_allclose(ours.camera_center, S_cv, atol=1e-6)
    rv, tv = ours.rvec_tvec
    np.testing.assert_allclose(rv, rvec.ravel(), atol=1e-7)


def test_tukey_rejects_gross_errors_and_unit_does_not():
    rng = np.random.default_rng(11)
    world, pixels, R, S = _scene(rng, 30)
    pixels = pixels + rng.normal(0, 0.3, pixels.shape)
    bad = np.arange(5)
    pixels[bad] += rng.choice([-1, 1], (5, 2)) * rng.uniform(10, 30, (5, 2))
    unit = resect(world, pixels, CAM, weighting="unit")
    tukey = resect(world, pixels, CAM, weighting="tukey")
    e_unit = np.linalg.norm(unit.camera_center - S)
    e_tukey = np.linalg.norm(tukey.camera_center - S)
    assert e_tukey < 0.3 * e_unit
    assert np.all(tukey.weights[bad] == 0.0)
    assert np.all(tukey.weights[5:] > 0.5)
    assert tukey.sigma0 < 0.6 < unit.sigma0


def test_the_config_is_the_source_of_weighting_and_tukey_c_and_keywords_override_it():
    """``config=ResectionConfig(weighting="unit")`` runs unit weights (it once ran Tukey); a keyword given wins."""
    rng = np.random.default_rng(11)
    world, pixels, R, S = _scene(rng, 30)
    pixels = pixels + rng.normal(0, 0.3, pixels.shape)
    pixels[:5] += rng.choice([-1, 1], (5, 2)) * rng.uniform(10, 30, (5, 2))
    by_config = resect(world, pixels, CAM, config=ResectionConfig(weighting="unit"))
    assert by_config.weighting == "unit" and np.all(by_config.weights == 1.0)
    by_keyword = resect(world, pixels, CAM, weighting="unit")
    assert np.array_equal(by_config.camera_center, by_keyword.camera_center)
    overridden = resect(world, pixels, CAM, weighting="tukey", config=ResectionConfig(weighting="unit"))
    assert overridden.weighting == "tukey" and np.all(overridden.weights[:5] == 0.0)
    # tukey_c from the config: a small c rejects more than the default 8
    loose = resect(world, pixels, CAM, config=ResectionConfig(tukey_c=8.0))
    tight = resect(world, pixels, CAM, config=ResectionConfig(tukey_c=2.0))
    assert np.count_nonzero(tight.weights == 0) > np.count_nonzero(loose.weights == 0)
    assert np.array_equal(tight.weights, resect(world, pixels, CAM, tukey_c=2.0).weights)


def test_covariance_matches_monte_carlo_spread():
    rng = np.random.default_rng(2)
    world, clean, R, S = _scene(rng, 25)
    centres, predicted = [], []
    # independent pixel noise: the model's k = 1 and no common scale error (the defaults, k = 0.9 and 5e-5, are
    # calibrated on rendered walks, whose corner errors are partly common to the image)
    cfg = ResectionConfig(covariance_scale=1.0, scale_sigma_rel=0.0)
    for _ in range(300):
        res = resect(world, clean + rng.normal(0, 0.5, clean.shape), CAM, weighting="unit", config=cfg)
        centres.append(res.camera_center)
        predicted.append(np.diag(res.covariance)[:3])
    empirical = np.var(np.array(centres), axis=0)
    ratio = np.mean(predicted, axis=0) / empirical
    assert np.all((ratio > 0.7) & (ratio < 1.4)), ratio


def test_centroid_start_of_eq9_converges_for_a_nadir_view():
    cam = Camera(1000.0, 1000.0, 640.0, 360.0, (), 1280, 720)
    rng = np.random.default_rng(4)
    world = np.column_stack([rng.uniform(-2, 2, 12), rng.uniform(-1.5, 1.5, 12), rng.uniform(0, 0.5, 12)])
    S = np.array([0.3, -0.2, 6.0])
    # photogrammetric camera looking down (-Z): M = I, i.e. OpenCV R = diag(1, -1, -1)
    R = np.diag([1.0, -1.0, -1.0])
    pixels = cam.project(world, R, S)
    res = resect(world, pixels, cam, weighting="unit", config=ResectionConfig(start="centroid", start_height=5.0))
    assert res.ok, res.reason
    np.testing.assert_allclose(res.camera_center, S, atol=1e-6)


def _nadir_view_with_a_blunder():
    """16 points seen from 6 m straight above, 0.3 px noise, point 3 off by 25 px in x only: camera, world (16, 3),
    pixels (16, 2), the true centre (3,)."""
    cam = Camera(1000.0, 1000.0, 640.0, 360.0, (), 1280, 720)
    rng = np.random.default_rng(5)
    world = np.column_stack([rng.uniform(-2, 2, 16), rng.uniform(-1.5, 1.5, 16), rng.uniform(0, 0.5, 16)])
    S = np.array([0.3, -0.2, 6.0])
    R = np.diag([1.0, -1.0, -1.0])
    pixels = cam.project(world, R, S) + rng.normal(0, 0.3, (16, 2))
    pixels[3, 0] += 25.0  # a blunder in x only
    return cam, world, pixels, S


def test_the_seeds_resection_starts_from_eq9_and_weights_each_coordinate():
    cam, world, pixels, S = _nadir_view_with_a_blunder()
    seed = resect(world, pixels, cam, config=ResectionConfig.seed(start_height=5.0))
    ours = resect(world, pixels, cam)
    assert seed.ok and ours.ok, (seed.reason, ours.reason)
    # the seed's coordinate weights reject x of point 3 and keep its y; ours rejects the point
    assert seed.coordinate_weights[3, 0] == 0.0 and seed.coordinate_weights[3, 1] > 0.8
    assert seed.weights[3] == pytest.approx(seed.coordinate_weights[3, 1] / 2)
    assert ours.weights[3] == 0.0 and np.all(ours.coordinate_weights[3] == 0.0)
    np.testing.assert_array_equal(ours.coordinate_weights[:, 0], ours.weights)
    for r in (seed, ours):
        np.testing.assert_allclose(r.camera_center, S, atol=0.02)
    # the seed's (the same adjustment from the closed-form start) agrees with the eq. 9 start
    from dataclasses import replace

    pnp = resect(world, pixels, cam, config=replace(ResectionConfig.seed(), start="pnp"))
    np.testing.assert_allclose(pnp.camera_center, seed.camera_center, atol=1e-7)


def test_the_seeds_iterations_as_printed_take_every_full_step_and_reach_our_solution_on_an_easy_view(monkeypatch):
    # seed 000's loop: weights from the last residuals, the whole step, until the corrections are small; on a clean
    # nadir view with one blunder it does what the seed says (the blunder's coordinate weight 0, the pose right)
    from dataclasses import replace

    import indoorpose.solvers.resection as rs
    from indoorpose.solvers import irls as irls_module

    cam, world, pixels, S = _nadir_view_with_a_blunder()
    printed = resect(world, pixels, cam, config=ResectionConfig.seed(start_height=5.0))
    ours_loop = resect(world, pixels, cam, config=replace(ResectionConfig.seed(start_height=5.0), iterations="ours"))
    assert ResectionConfig.seed().iterations == "printed" and printed.ok and ours_loop.ok
    assert printed.coordinate_weights[3, 0] == 0.0 and printed.coordinate_weights[3, 1] > 0.8
    np.testing.assert_allclose(printed.camera_center, S, atol=0.02)
    np.testing.assert_allclose(printed.camera_center, ours_loop.camera_center, atol=1e-6)
    # every step whole: one model evaluation per iteration and the start's, none for halving
    steps, evaluations = [], []
    real_step, real_jac = irls_module.weighted_step, rs.collinearity_jacobian
    monkeypatch.setattr(irls_module, "weighted_step", lambda *a: steps.append(1) or real_step(*a))
    monkeypatch.setattr(rs, "collinearity_jacobian", lambda *a: evaluations.append(1) or real_jac(*a))
    obs = cam.undistort_points(pixels, normalized=True) * np.array([cam.fx, -cam.fy])
    c = world.mean(axis=0)
    start = np.array([c[0], c[1], c[2] + 5.0, 0.0, 0.0, 0.0])
    out = rs._irls_collinearity(start, world, obs, cam.fx, cam.fy, ResectionConfig.seed(), True)
    assert out.converged and len(steps) == out.iterations and len(evaluations) == out.iterations + 1
    with pytest.raises(ValueError, match="iterations must be"):
        resect(world, pixels, cam, config=replace(ResectionConfig(), iterations="literal"))  # type: ignore[arg-type]


@given(st.integers(0, 2**32 - 1), st.integers(4, 30), st.floats(2.0, 12.0))
@settings(max_examples=60, deadline=None)
def test_tukey_weights_follow_eqs_25_to_27(seed, n, c):
    from indoorpose.solvers.resection import _tukey_weights

    rng = np.random.default_rng(seed)
    r = rng.standard_t(3, (n, 2))
    cfg = ResectionConfig(tukey_c=c, min_scale_px=0.0)
    coord = _tukey_weights(r, ResectionConfig(tukey_c=c, min_scale_px=0.0, weight_per="coordinate"))
    point = _tukey_weights(r, cfg)
    mad_c = np.median(np.abs(r))  # eq. 27 over all 2n coordinates
    mad_p = np.sqrt(np.median(r[:, 0] ** 2 + r[:, 1] ** 2))  # med |v_i| (for even n, of the squares)
    for i in range(n):
        u = np.hypot(*r[i]) / (c * mad_p)
        assert point[i] == pytest.approx((1 - u * u) ** 2 if u <= 1 else 0.0, abs=1e-12)
        for k in range(2):
            u = r[i, k] / (c * mad_c)  # eq. 26
            assert coord[i, k] == pytest.approx((1 - u * u) ** 2 if abs(u) <= 1 else 0.0, abs=1e-12)  # eq. 25


def test_unit_weight_ignores_weight_per():
    rng = np.random.default_rng(6)
    world, pixels, _, _ = _scene(rng, 12)
    pixels = pixels + rng.normal(0, 0.5, pixels.shape)
    a = resect(world, pixels, CAM, config=ResectionConfig(weighting="unit"))
    b = resect(world, pixels, CAM, config=ResectionConfig(weighting="unit", weight_per="coordinate"))
    np.testing.assert_array_equal(a.camera_center, b.camera_center)
    with pytest.raises(ValueError, match="weight_per"):
        resect(world, pixels, CAM, config=ResectionConfig(weight_per="pixel"))  # type: ignore[arg-type]


@pytest.mark.parametrize("world, reason", [
    (np.zeros((3, 3)), "too few points"),
    (np.column_stack([np.linspace(0, 1, 6), np.zeros(6), np.zeros(6)]), "collinear"),
    (np.ones((6, 3)), "coincide"),
])
def test_degenerate_inputs_fail_with_reason(world, reason):
    pixels = np.column_stack([np.linspace(10, 200, len(world)), np.linspace(30, 90, len(world)) ** 1.1])
    res = resect(world, pixels, CAM)
    assert not res.ok and reason in res.reason
    assert res.residuals.shape == (len(world), 2)


def test_non_finite_input_fails():
    rng = np.random.default_rng(0)
    world, pixels, _, _ = _scene(rng, 8)
    pixels[2, 0] = np.nan
    res = resect(world, pixels, CAM)
    assert not res.ok and "non-finite" in res.reason


def test_wrong_shapes_raise_value_error():
    with pytest.raises(ValueError, match="world_points"):
        resect(np.zeros((5, 2)), np.zeros((5, 2)), CAM)
    with pytest.raises(ValueError, match="image_points has 4"):
        resect(np.zeros((5, 3)), np.zeros((4, 2)), CAM)
    with pytest.raises(ValueError, match="weighting"):
        resect(np.zeros((5, 3)), np.zeros((5, 2)), CAM, weighting="huber")


def test_failed_result_for_garbage_observations():
    rng = np.random.default_rng(9)
    world, _, _, _ = _scene(rng, 10)
    pixels = rng.uniform(0, 1280, (10, 2))
    res = resect(world, pixels, CAM)
    # random pixels: either a failure with a reason or a (wrong but) finite pose, never an exception
    assert res.ok or res.reason


def test_residual_sign_convention():
    rng = np.random.default_rng(3)
    world, pixels, R, S = _scene(rng, 12)
    res_ok = resect(world, pixels, CAM, weighting="unit")
    pert = pixels.copy()
    pert[0] += [5.0, -3.0]
    res = resect(world, pert, CAM, weighting="tukey")
    # the Tukey solution ignores the perturbed point: its residual is observed - computed in (u, v)
    np.testing.assert_allclose(res.residuals[0], [5.0, -3.0], atol=0.05)
    assert res_ok.ok and res.weights[0] == 0.0


def test_rvec_tvec_round_trip():
    rng = np.random.default_rng(1)
    R = _rotation(rng)
    S = rng.normal(size=3)
    rvec, tvec = rvec_tvec_from_pose(R, S)
    R2, S2 = pose_from_rvec_tvec(rvec, tvec)
    np.testing.assert_allclose(R2, R, atol=1e-12)
    np.testing.assert_allclose(S2, S, atol=1e-12)


def test_collinear_image_points_fail():
    rng = np.random.default_rng(0)
    world = rng.uniform(-1, 1, (6, 3)) + [0, 0, 5]
    pixels = np.column_stack([np.linspace(100, 600, 6), np.linspace(100, 300, 6)])
    res = resect(world, pixels, CAM)
    assert not res.ok and "image points are (nearly) collinear" in res.reason


def test_no_convergence_is_a_failed_result():
    rng = np.random.default_rng(8)
    world, pixels, _, _ = _scene(rng, 20)
    pixels = pixels + rng.normal(0, 1.0, pixels.shape)
    res = resect(world, pixels, CAM, weighting="unit", config=ResectionConfig(max_iterations=1))
    assert not res.ok and "no convergence" in res.reason


def test_single_far_marker_is_flagged():
    from indoorpose.sim import look_at
    from indoorpose.sitemap import Marker

    cam = Camera(1000.0, 1000.0, 639.5, 359.5, (), 1280, 720)
    m = Marker.from_geometry(1, "apriltag_36h11", [0, 0, 1.5], 0.16, [1, 0, 0], [0, 0, 1])
    S = np.array([4.5, 0.8, 1.3])
    uv = cam.project(m.corners, look_at(S, [0, 0, 1.5]), S) + np.random.default_rng(0).normal(0, 0.3, (4, 2))
    res = resect(m.corners, uv, cam)
    assert res.ok and res.warnings
    assert any("ambiguity" in w or "weak geometry" in w for w in res.warnings)


def test_planar_ambiguity_resolved_without_noise():
    # noise-free: the true pose has zero cost, the IPPE mirror pose does not
    from indoorpose.sim import look_at
    from indoorpose.sitemap import Marker

    cam = Camera(1000.0, 1000.0, 639.5, 359.5, (), 1280, 720)
    m = Marker.from_geometry(1, "apriltag_36h11", [0, 0, 1.5], 0.16, [1, 0, 0], [0, 0, 1])
    rng = np.random.default_rng(1)
    for _ in range(20):
        S = np.array([rng.uniform(1, 3), rng.uniform(-1, 1), rng.uniform(1, 2)])
        res = resect(m.corners, cam.project(m.corners, look_at(S, [0, 0, 1.5]), S), cam, weighting="unit")
        np.testing.assert_allclose(res.camera_center, S, atol=1e-6)


def test_covariance_pools_prior_and_posterior_sigma():
    # noise-free: sigma0 ~ 0, yet the covariance keeps the a-priori sigma in the pool
    # C = (k s)^2 (A^T A)^-1, s^2 = (dof sigma0^2 + nu0 prior^2) / (dof + nu0)
    rng = np.random.default_rng(6)
    world, pixels, R, S = _scene(rng, 10)
    cfg = ResectionConfig(sigma_prior_px=0.3, prior_dof=4, covariance_scale=1.0)
    res = resect(world, pixels, CAM, weighting="unit", config=cfg)
    assert res.sigma0 < 1e-6
    dof = 2 * 10 - 6
    A = res.covariance / (4 * 0.3**2 / (dof + 4))  # (A^T A)^-1
    half = resect(world, pixels, CAM, weighting="unit",
                  config=ResectionConfig(sigma_prior_px=0.15, prior_dof=4, covariance_scale=2.0))
    np.testing.assert_allclose(half.covariance, 4 * (4 * 0.15**2 / (dof + 4)) * A, rtol=1e-6)
    assert np.all(res.position_std_m > 0)
    # with noise, sigma0 dominates a pool of weight 0
    noisy = pixels + rng.normal(0, 0.5, pixels.shape)
    r0 = resect(world, noisy, CAM, weighting="unit", config=ResectionConfig(prior_dof=0, covariance_scale=1.0))
    r1 = resect(world, noisy, CAM, weighting="unit", config=ResectionConfig(prior_dof=0, covariance_scale=1.0,
                                                                             sigma_prior_px=5.0))
    np.testing.assert_allclose(r0.covariance, r1.covariance, rtol=1e-9)


@given(st.integers(0, 2**32 - 1), st.integers(6, 40), st.booleans(), st.sampled_from(["unit", "tukey"]))
@settings(max_examples=60, deadline=None)
def test_compiled_irls_matches_the_numpy_reference(seed, n, planar, weighting):
    from indoorpose.solvers.resection import (
        ResectionConfig,
        _adjust,
        _adjust_compiled,
        _start_pnp,
        collinearity_jacobian,
    )

    rng = np.random.default_rng(seed)
    world, pixels, _, _ = _scene(rng, n, planar=planar)
    pixels = pixels + rng.normal(0, 0.5, pixels.shape)
    bad = rng.random(n) < 0.15
    pixels[bad] += rng.normal(0, 25, (int(bad.sum()), 2))
    xn = CAM.undistort_points(pixels, normalized=True)
    obs = np.column_stack([CAM.fx * xn[:, 0], -CAM.fy * xn[:, 1]])
    start = _start_pnp(world, xn)
    cfg = ResectionConfig(weighting=weighting)
    ref = _adjust(start, world, obs, CAM.fx, CAM.fy, cfg, weighting == "tukey")
    got = _adjust_compiled(start, world, obs, CAM.fx, CAM.fy, cfg, weighting == "tukey")
    assert got[2:5] == ref[2:5]  # iterations, converged, reason
    np.testing.assert_allclose(got[0], ref[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(got[1], ref[1], rtol=0, atol=1e-9)
    xy, J, Zb = collinearity_jacobian(got[0], world, CAM.fx, CAM.fy)
    np.testing.assert_allclose(got[5][0], xy, atol=1e-9)
    np.testing.assert_allclose(got[5][1], J, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(got[5][2], Zb, rtol=1e-12)


@given(st.integers(0, 2**32 - 1), st.booleans())
@settings(max_examples=40, deadline=None)
def test_warm_start_reaches_the_closed_form_solution(seed, planar):
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    world, pixels, R, S = _scene(rng, 30, planar=planar)
    pixels = pixels + rng.normal(0, 0.4, pixels.shape)
    pixels[:3] += 40.0  # gross errors
    cold = resect(world, pixels, CAM)
    near = (Rotation.from_rotvec(rng.normal(0, 0.02, 3)).as_matrix() @ R, S + rng.normal(0, 0.03, 3))
    warm = resect(world, pixels, CAM, initial_pose=near)
    assert cold.ok and warm.ok
    np.testing.assert_allclose(warm.camera_center, cold.camera_center, atol=1e-6)
    # IRLS stops once no weight changes by 1e-5 in an iteration: weights agree to about that
    np.testing.assert_allclose(warm.weights, cold.weights, atol=1e-4)
    # a start from the wrong side of the scene (a stale pose after a jump) falls back to the closed form
    far = (R @ Rotation.from_euler("y", 170, degrees=True).as_matrix(), S + [4.0, -3.0, 2.0])
    lost = resect(world, pixels, CAM, initial_pose=far)
    assert lost.ok
    np.testing.assert_allclose(lost.camera_center, cold.camera_center, atol=1e-6)


def test_initial_pose_must_be_finite():
    rng = np.random.default_rng(3)
    world, pixels, R, S = _scene(rng, 10)
    with pytest.raises(ValueError, match="initial_pose"):
        resect(world, pixels, CAM, initial_pose=(R, [np.nan, 0, 0]))


def test_a_common_image_scale_error_is_in_the_covariance():
    # x -> (1 + e) x about the principal point, e ~ N(0, sigma^2): the Monte Carlo spread of the pose matches the
    # covariance's scale term (no pixel noise, so that only that term is left)
    rng = np.random.default_rng(12)
    world, clean, R, S = _scene(rng, 25)
    sigma = 2e-3
    cfg = ResectionConfig(covariance_scale=1.0, scale_sigma_rel=sigma, sigma_prior_px=0.0, prior_dof=0.0)
    pp = np.array([CAM.cx, CAM.cy])
    centres = []
    for _ in range(300):
        e = rng.normal(0, sigma)
        ideal = CAM.undistort_points(clean)
        scaled = pp + (1 + e) * (ideal - pp)
        res = resect(world, CAM.project_camera_points(np.column_stack([
            (scaled - pp) / [CAM.fx, CAM.fy], np.ones(len(scaled))])), CAM, weighting="unit", config=cfg)
        centres.append(res.camera_center)
    predicted = np.diag(resect(world, clean, CAM, weighting="unit", config=cfg).covariance)[:3]
    ratio = predicted / np.var(np.array(centres), axis=0)
    assert np.all((ratio > 0.75) & (ratio < 1.33)), ratio


@given(st.integers(0, 2**32 - 1), st.integers(6, 40), st.booleans(), st.sampled_from(["unit", "tukey"]))
@settings(max_examples=30, deadline=None)
def test_resect_gives_the_same_pose_with_numpy_or_compiled_kernels(seed, n, planar, weighting):
    from indoorpose import kernels

    rng = np.random.default_rng(seed)
    world, pixels, _, _ = _scene(rng, n, planar=planar)
    pixels = pixels + rng.normal(0, 0.5, pixels.shape)
    bad = rng.random(n) < 0.15
    pixels[bad] += rng.normal(0, 25, (int(bad.sum()), 2))
    got = []
    for compiled in (False, True):
        kernels.use_compiled_kernels(compiled)
        try:
            got.append(resect(world, pixels, CAM, weighting=weighting))
        finally:
            kernels._CHOICE.clear()
    a, b = got
    assert (a.status, a.reason, a.iterations) == (b.status, b.reason, b.iterations)
    if a.ok:
        np.testing.assert_allclose(a.camera_center, b.camera_center, rtol=0, atol=1e-9)
        np.testing.assert_allclose(a.R_world_to_cam, b.R_world_to_cam, rtol=0, atol=1e-9)
        np.testing.assert_allclose(a.covariance, b.covariance, rtol=1e-6, atol=1e-15)
        np.testing.assert_array_equal(a.weights > 0, b.weights > 0)
