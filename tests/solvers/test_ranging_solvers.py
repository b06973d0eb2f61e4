"""SRLS, classical MDS and the 3D-3D fits (seed 002 section 6.3): known answers, brute force, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

import indoorpose
from indoorpose.solvers import classical_mds, mds_locate, procrustes, range_weights, rigid_ls, smacof, srls, srls_cost


def _brute_srls(X, r, w, rng, starts=40):
    """Multi-start BFGS on the SRLS cost itself: the reference minimum."""
    lo, hi = X.min(axis=0) - r.max(), X.max(axis=0) + r.max()
    best = np.inf
    for _ in range(starts):
        o = minimize(lambda p: srls_cost(p, X, r, w), rng.uniform(lo, hi), method="BFGS", options={"gtol": 1e-12})
        best = min(best, float(o.fun))
    return best


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("weighted", [False, True])
def test_srls_noise_free_exact(d, weighted):
    rng = np.random.default_rng(10 + d)
    for _ in range(20):
        X = rng.uniform(-6, 6, (rng.integers(d + 1, 12), d))
        s = rng.uniform(-6, 6, d)
        r = np.linalg.norm(X - s, axis=1)
        w = rng.uniform(0.2, 5.0, len(X)) if weighted else None
        fix = srls(X, r, w)
        assert fix.ok and not fix.ambiguous
        np.testing.assert_allclose(fix.position, s, atol=1e-9)
        np.testing.assert_allclose(np.asarray(fix), s, atol=1e-9)  # the result behaves as its position
        assert fix.cost < 1e-12


def test_top_level_export():
    assert indoorpose.srls is srls


@settings(max_examples=60)
@given(
    seed=st.integers(0, 2**32 - 1),
    d=st.sampled_from([2, 3]),
    extra=st.integers(0, 6),
    flat=st.sampled_from([1.0, 1e-1, 1e-3, 1e-5, 1e-8]),
    noise=st.sampled_from([0.0, 0.01, 0.3, 2.0]),
    weighted=st.booleans(),
)
@pytest.mark.slow
def test_srls_is_the_global_minimum(seed, d, extra, flat, noise, weighted):
    """No start of a local optimizer finds a lower SRLS cost, also for nearly flat anchor sets."""
    rng = np.random.default_rng(seed)
    n = d + 1 + extra
    X = rng.uniform(-5, 5, (n, d))
    X[:, -1] *= flat
    s = rng.uniform(-5, 5, d)
    r = np.abs(np.linalg.norm(X - s, axis=1) + rng.normal(0, noise, n)) if noise else np.linalg.norm(X - s, axis=1)
    w = rng.uniform(0.1, 3.0, n) if weighted else None
    fix = srls(X, r, w)
    assert fix.ok
    best = _brute_srls(X, r, w, rng, starts=20)
    # tolerance: relative 1e-9 of the cost plus rounding of the quartic near zero
    assert fix.cost <= best * (1 + 1e-9) + 1e-10


def test_srls_coplanar_anchors_give_both_mirror_positions():
    rng = np.random.default_rng(4)
    X = np.c_[rng.uniform(0, 6, (8, 2)), np.zeros(8)]  # all tags on the floor
    s = np.array([2.0, 3.0, 1.6])
    r = np.linalg.norm(X - s, axis=1) + rng.normal(0, 0.01, 8)
    fix = srls(X, r)
    assert fix.ok and fix.ambiguous and fix.candidates.shape == (2, 3)
    np.testing.assert_allclose(np.sort(fix.candidates[:, 2]), [-s[2], s[2]], atol=0.05)
    np.testing.assert_allclose(fix.candidates[0, :2], fix.candidates[1, :2], atol=1e-9)
    assert any("mirror ambiguity" in w for w in fix.warnings)
    m = mds_locate(X, r)
    assert m.ambiguous and m.candidates.shape == (2, 3)


def test_srls_symmetric_anchors_hard_case_reports_both():
    """Anchors and ranges symmetric about z = 0: the exact problem's hard case, two equal minima."""
    rng = np.random.default_rng(3)
    xy = rng.uniform(-3, 3, (4, 2))
    X = np.vstack([np.c_[xy, np.full(4, 0.2)], np.c_[xy, np.full(4, -0.2)]])
    r = np.linalg.norm(X - [0.3, 0.2, 1.0], axis=1)[:4] + rng.normal(0, 0.05, 4)
    fix = srls(X, np.r_[r, r])
    assert fix.ambiguous
    np.testing.assert_allclose(fix.candidates[0, 2], -fix.candidates[1, 2], atol=1e-9)
    assert fix.cost <= _brute_srls(X, np.r_[r, r], None, rng) * (1 + 1e-9) + 1e-10


def test_srls_collinear_2d_mirror_and_3d_failure():
    X2 = np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0], [4.0, 0.0]])
    s = np.array([2.0, 1.5])
    fix = srls(X2, np.linalg.norm(X2 - s, axis=1))
    assert fix.ambiguous
    np.testing.assert_allclose(sorted(fix.candidates[:, 1]), [-1.5, 1.5], atol=1e-9)
    X3 = np.c_[np.arange(5.0), np.zeros(5), np.zeros(5)]
    bad = srls(X3, np.linalg.norm(X3 - [1, 1, 1], axis=1))
    assert not bad.ok and "collinear" in bad.reason


def test_srls_coplanar_constraint_active_is_in_plane():
    """Ranges shorter than the distance to the plane's best point: the convex problem puts s in the plane."""
    X = np.array([[0.0, 0, 0], [4, 0, 0], [0, 4, 0], [4, 4, 0], [2, 2, 0]])
    r = np.full(5, 0.5)  # inconsistent: too short for any point
    fix = srls(X, r)
    assert fix.ok and not fix.ambiguous and abs(fix.position[2]) < 1e-12
    rng = np.random.default_rng(0)
    assert fix.cost <= _brute_srls(X, r, None, rng) * (1 + 1e-9) + 1e-10


def test_srls_covariance_matches_monte_carlo():
    rng = np.random.default_rng(7)
    X = rng.uniform(0, 7, (15, 3))
    s = np.array([3.0, 3.5, 1.5])
    sigma = 0.02
    d = np.linalg.norm(X - s, axis=1)
    est, covs = [], []
    for _ in range(400):
        fix = srls(X, d + rng.normal(0, sigma, len(d)))
        est.append(fix.position)
        covs.append(fix.covariance)
    emp = np.cov(np.array(est).T)
    mean_cov = np.mean(covs, axis=0)
    # the predicted standard deviations agree with the scatter to 20 %
    np.testing.assert_allclose(np.sqrt(np.diag(mean_cov)), np.sqrt(np.diag(emp)), rtol=0.2)


@pytest.mark.parametrize("d", [2, 3])
def test_classical_mds_recovers_configuration_up_to_rigid_motion(d):
    rng = np.random.default_rng(d)
    P = rng.uniform(-4, 4, (9, d))
    D = np.sum((P[:, None] - P[None]) ** 2, axis=-1)
    Y = classical_mds(D, d)
    Q, t = procrustes(Y, P)
    np.testing.assert_allclose(Y @ Q.T + t, P, atol=1e-9)
    np.testing.assert_allclose(abs(np.linalg.det(Q)), 1.0, atol=1e-12)
    # the embedding's own distances are the input's
    np.testing.assert_allclose(np.sum((Y[:, None] - Y[None]) ** 2, axis=-1), D, atol=1e-9)


@pytest.mark.parametrize("d", [2, 3])
def test_mds_locate_noise_free(d):
    rng = np.random.default_rng(20 + d)
    X = rng.uniform(0, 6, (8, d))
    s = rng.uniform(0, 6, d)
    fix = mds_locate(X, np.linalg.norm(X - s, axis=1))
    assert fix.ok and fix.method == "mds"
    np.testing.assert_allclose(fix.position, s, atol=1e-9)


@given(st.integers(0, 2**32 - 1), st.sampled_from([2, 3]), st.floats(0.0, 0.3))
@settings(max_examples=40, deadline=None)
def test_smacof_lowers_the_stress_of_the_classical_start(seed, d, noise):
    rng = np.random.default_rng(seed)
    P = rng.uniform(-4, 4, (9, d))
    delta = np.sqrt(np.sum((P[:, None] - P[None]) ** 2, axis=-1))
    E = rng.normal(0, noise, delta.shape)
    delta = np.abs(delta + np.triu(E, 1) + np.triu(E, 1).T)
    start = classical_mds(delta**2, d)

    def raw_stress(Y, W=None):
        dd = np.sqrt(np.sum((Y[:, None] - Y[None]) ** 2, axis=-1))
        return 0.5 * float(np.sum((1.0 if W is None else W) * (dd - delta) ** 2))

    Y, s = smacof(delta, start)
    assert s == pytest.approx(raw_stress(Y), rel=1e-9, abs=1e-12)
    assert s <= raw_stress(start) * (1 + 1e-12) + 1e-12
    if noise == 0:
        assert s < 1e-12  # exact distances: the configuration itself
    # weights: pairs with weight 0 do not count
    W = np.ones_like(delta)
    W[0, 1:] = W[1:, 0] = 0.0
    Yw, sw = smacof(delta, start, W)
    assert sw == pytest.approx(raw_stress(Yw, W * (1 - np.eye(9))), rel=1e-9, abs=1e-12)


def test_mds_with_stress_minimisation_places_the_sensor():
    rng = np.random.default_rng(9)
    e_c, e_s = [], []
    for _ in range(100):
        X = rng.uniform(0, 7, (10, 3))
        s = rng.uniform(1, 6, 3)
        r = np.linalg.norm(X - s, axis=1) + rng.normal(0, 0.03, 10)
        a, b = mds_locate(X, r), mds_locate(X, r, stress=True)
        assert b.ok and b.method == "mds-smacof"
        e_c.append(np.linalg.norm(a.position - s))
        e_s.append(np.linalg.norm(b.position - s))
    # both noise-free exact; with noise the stress refinement is no worse than classical MDS here
    X = rng.uniform(0, 7, (8, 3))
    s = rng.uniform(1, 6, 3)
    np.testing.assert_allclose(mds_locate(X, np.linalg.norm(X - s, axis=1), stress=True).position, s, atol=1e-6)
    assert np.median(e_s) <= 1.05 * np.median(e_c)


def test_srls_beats_mds_with_noise_on_average():
    """The seed's finding (section 7.3): SRLS is more accurate than c-MDS."""
    rng = np.random.default_rng(5)
    e_s, e_m = [], []
    for _ in range(200):
        X = rng.uniform(0, 7, (10, 3))
        s = rng.uniform(1, 6, 3)
        r = np.linalg.norm(X - s, axis=1) + rng.normal(0, 0.03, 10)
        e_s.append(np.linalg.norm(srls(X, r).position - s))
        e_m.append(np.linalg.norm(mds_locate(X, r).position - s))
    assert np.median(e_s) < np.median(e_m)


@pytest.mark.parametrize(
    "anchors, ranges, weights, match",
    [
        (np.zeros((3, 3)), np.ones(3), None, "anchors: 3 given, at least 4"),
        (np.eye(4, 3), np.ones(3), None, "ranges must have shape"),
        (np.eye(4, 3), [1, 1, -1, 1], None, "non-negative"),
        (np.eye(4, 3), [1, 1, np.nan, 1], None, "finite"),
        (np.eye(4, 3), np.ones(4), np.ones(3), "weights must have shape"),
        (np.eye(4, 3), np.ones(4), [1, 1, -1, 1], "weights must be finite and non-negative"),
        (np.eye(4, 3), np.ones(4), [1, 0, 0, 0], "positive weight"),
        (np.ones((4, 4)), np.ones(4), None, r"shape \(n, 2\) or \(n, 3\)"),
        (np.full((4, 3), np.inf), np.ones(4), None, "anchors must be finite"),
    ],
)
def test_srls_bad_input(anchors, ranges, weights, match):
    with pytest.raises(ValueError, match=match):
        srls(anchors, ranges, weights)


def test_classical_mds_bad_input():
    D = np.array([[0.0, 1.0], [1.0, 0.0]])
    with pytest.raises(ValueError, match="dim"):
        classical_mds(D, 2)
    with pytest.raises(ValueError, match="symmetric"):
        classical_mds(np.array([[0.0, 1.0, 2.0], [1.5, 0, 1], [2, 1, 0]]), 1)
    with pytest.raises(ValueError, match="non-negative"):
        classical_mds(-np.ones((3, 3)) + np.eye(3), 1)
    with pytest.raises(ValueError, match="square"):
        classical_mds(np.zeros((2, 3)), 1)


def test_range_weights():
    w = range_weights([1.0, 2.0], 0.01)
    np.testing.assert_allclose(w / w[1], [4.0, 1.0])
    with pytest.raises(ValueError, match="range_sigma_m"):
        range_weights([1.0], 0.0)


# ---------------------------------------------------------------------------------- 3D-3D fits

def _pose(rng):
    R = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
    return R, rng.uniform(-5, 5, 3)


@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 20))
def test_rigid_ls_recovers_pose_and_is_a_rotation(seed, n):
    rng = np.random.default_rng(seed)
    R, t = _pose(rng)
    cam = rng.uniform(-3, 3, (n, 3)) + [0, 0, 5]
    world = cam @ R.T + t
    fit = rigid_ls(cam, world)
    assert fit.ok
    np.testing.assert_allclose(fit.R_cam_to_world, R, atol=1e-9)
    np.testing.assert_allclose(fit.camera_center, t, atol=1e-9)
    # with noise the result is still a proper rotation (never a reflection)
    noisy = rigid_ls(cam + rng.normal(0, 0.5, cam.shape), world)
    np.testing.assert_allclose(noisy.R_cam_to_world @ noisy.R_cam_to_world.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(noisy.R_cam_to_world) == pytest.approx(1.0, abs=1e-12)


def test_affine12_exact_when_spread_and_fails_when_coplanar():
    """Seed 002's conclusion: the 12-parameter LS cannot handle tags in one plane; the rigid fit can."""
    rng = np.random.default_rng(1)
    R, t = _pose(rng)
    cam = rng.uniform(-2, 2, (8, 3)) + [0, 0, 4]
    world = cam @ R.T + t
    fit = rigid_ls(cam, world, model="affine12")
    assert fit.ok and fit.rank == 3
    np.testing.assert_allclose(fit.camera_center, t, atol=1e-9)
    # all tags on one wall (x = 0 in the world)
    wall = np.c_[np.zeros(8), rng.uniform(0, 5, (8, 2))]
    cam_w = (wall - t) @ R
    bad = rigid_ls(cam_w, wall, model="affine12")
    assert not bad.ok and "coplanar" in bad.reason
    good = rigid_ls(cam_w, wall)
    assert good.ok
    np.testing.assert_allclose(good.camera_center, t, atol=1e-9)
    # with a little noise the 12-parameter LS is far off while the rigid fit is not
    noisy = cam_w + rng.normal(0, 0.003, cam_w.shape)
    nearly = np.c_[rng.normal(0, 0.002, 8), wall[:, 1:]]
    aff = rigid_ls(noisy, nearly, model="affine12")
    rig = rigid_ls(noisy, nearly)
    assert np.linalg.norm(rig.camera_center - t) < 0.05
    assert not aff.ok or np.linalg.norm(aff.camera_center - t) > 3 * np.linalg.norm(rig.camera_center - t)


def test_rigid_ls_bad_input():
    with pytest.raises(ValueError, match="points_cam must have shape"):
        rigid_ls(np.zeros((4, 2)), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="points_world must have the shape"):
        rigid_ls(np.zeros((4, 3)), np.zeros((5, 3)))
    with pytest.raises(ValueError, match="model"):
        rigid_ls(np.zeros((4, 3)), np.zeros((4, 3)), model="similarity")
    two = rigid_ls(np.eye(3)[:2], np.eye(3)[:2])
    assert not two.ok and "too few" in two.reason
    line = rigid_ls(np.c_[np.arange(4.0), np.zeros(4), np.zeros(4)], np.c_[np.arange(4.0), np.zeros(4), np.zeros(4)])
    assert not line.ok and "collinear" in line.reason


def test_exactly_determined_fits_warn():
    rng = np.random.default_rng(3)
    cam = rng.uniform(-2, 2, (4, 3)) + [0, 0, 4]
    fit = rigid_ls(cam, cam + 1.0, model="affine12")
    assert fit.ok and any("exactly determined" in w for w in fit.warnings)
    assert not rigid_ls(np.vstack([cam, cam[:1] + 0.5]), np.vstack([cam, cam[:1] + 0.5]) + 1.0,
                        model="affine12").warnings
    assert any("exactly determined" in w for w in rigid_ls(cam[:3], cam[:3]).warnings)


@given(st.integers(0, 2**32 - 1), st.integers(4, 40), st.sampled_from([2, 3]), st.booleans())
@settings(max_examples=80, deadline=None)
def test_compiled_regular_srls_matches_the_general_code(seed, n, d, weighted):
    from indoorpose.solvers._ranging_core import srls_regular
    from indoorpose.solvers.ranging import _NEAR_FLAT, _RANK_TOL, _srls_general

    rng = np.random.default_rng(seed)
    X = rng.uniform(0, 7, (n, d))
    s = rng.uniform(1, 6, d)
    r = np.abs(np.linalg.norm(X - s, axis=1) + rng.normal(0, 0.05, n))
    r[0] += rng.choice([0.0, 1.0])
    w = rng.uniform(0.2, 2.0, n) if weighted else np.ones(n)
    ok, pos, lam, cost, res = srls_regular(X, r, w, _RANK_TOL, _NEAR_FLAT)
    ref = _srls_general(X, r, w, [], weighted)
    if not ok:  # a case the compiled code leaves to the general code
        return
    np.testing.assert_allclose(pos, ref.position, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(lam, ref.multiplier, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(cost, ref.cost, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(res, ref.range_residuals_m, atol=1e-9)
    assert not ref.ambiguous


def test_compiled_srls_hands_flat_anchors_to_the_general_code():
    from indoorpose.solvers._ranging_core import srls_regular
    from indoorpose.solvers.ranging import _NEAR_FLAT, _RANK_TOL

    rng = np.random.default_rng(5)
    X = np.column_stack([rng.uniform(0, 7, 12), rng.uniform(0, 7, 12), np.full(12, 1.7)])
    r = np.linalg.norm(X - [3.0, 2.0, 0.5], axis=1)
    assert not srls_regular(X, r, np.ones(12), _RANK_TOL, _NEAR_FLAT)[0]
    fix = srls(X, r)
    assert fix.ambiguous and min(np.linalg.norm(c - [3.0, 2.0, 0.5]) for c in fix.candidates) < 1e-6
