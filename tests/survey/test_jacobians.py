"""The survey's analytic derivatives against central differences: the projection (each distortion model), the
SO(3) left Jacobian and its inverse, the bundle adjustment's sparse Jacobian (corners, control priors, coded-target
points, intrinsics; robust weights applied) and the marker refinement's."""

import numpy as np
import pytest

from indoorpose.camera import Camera
from indoorpose.geometry import rotation_exp, skew, so3_left_jacobian, so3_left_jacobian_inverse

CAMERAS = {
    "pinhole": Camera(900.0, 910.0, 640.0, 360.0, (), 1280, 720),
    "radtan": Camera(900.0, 910.0, 640.0, 360.0, (0.1, -0.2, 0.001, -0.002, 0.05), 1280, 720),
    "rational": Camera(900.0, 910.0, 640.0, 360.0, (0.1, -0.2, 0.001, -0.002, 0.05, 0.01, 0.02, -0.01), 1280, 720),
    "equidistant": Camera(500.0, 500.0, 640.0, 360.0, (0.1, -0.05, 0.01, -0.003), 1280, 720, "equidistant"),
}


def _central(f, x, h=1e-6):
    x = np.asarray(x, float)
    cols = []
    for k in range(x.size):
        e = np.zeros_like(x)
        e.flat[k] = h
        cols.append((f(x + e) - f(x - e)) / (2 * h))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("name", sorted(CAMERAS))
def test_the_projection_jacobian_is_the_derivative_of_the_projection(name):
    cam = CAMERAS[name]
    X = np.random.default_rng(0).uniform([-1.0, -0.6, 0.8], [1.0, 0.6, 4.0], (40, 3))
    J = cam.projection_jacobian(X)
    for i in range(len(X)):
        Jn = _central(lambda p: cam.project_camera_points(p[None])[0], X[i])
        np.testing.assert_allclose(J[i], Jn, rtol=1e-6, atol=1e-4)  # px/m, against differences of 1e-6 m
    assert np.all(np.isnan(cam.projection_jacobian([[0.1, 0.2, -1.0]])))  # behind the camera: NaN, as the pixels


def test_the_so3_left_jacobian_moves_rotated_vectors_and_its_inverse_inverts_it():
    rng = np.random.default_rng(1)
    w = np.vstack([rng.normal(0, 1, (20, 3)), [[1e-9, 0, 0], [0, 0, 0]]])
    v = rng.normal(0, 1, 3)
    Jl = so3_left_jacobian(w)
    for i in range(len(w)):
        Jn = _central(lambda x: rotation_exp(x) @ v, w[i])
        np.testing.assert_allclose(-skew(rotation_exp(w[i]) @ v) @ Jl[i], Jn, atol=1e-8)
    np.testing.assert_allclose(so3_left_jacobian_inverse(w) @ Jl, np.broadcast_to(np.eye(3), Jl.shape), atol=1e-12)


@pytest.fixture(scope="module")
def corridor_problem():
    from indoorpose.sim.render import look_at
    from indoorpose.sim.survey_photos import project_detections
    from indoorpose.sitemap import Marker, SiteMap
    from indoorpose.survey import Observation, marker_pose
    from indoorpose.survey.graph import PointObservation

    ms = [Marker.from_geometry(k, "apriltag_36h11", [0.5 + 0.5 * k, 0.0 if k % 2 == 0 else 2.4, 1.3],
                               0.15, [0, 1, 0] if k % 2 == 0 else [0, -1, 0], [0, 0, 1]) for k in range(10)]
    site = SiteMap(ms)
    cam = CAMERAS["radtan"]
    poses = []
    for k in range(24):
        S = np.array([0.3 + 0.2 * k, 1.2, 1.5])
        poses.append((look_at(S, [S[0] + (1.2 if k % 4 < 2 else -1.2), 0.0 if k % 2 == 0 else 2.4, 1.3]), S))
    dets = project_detections(site, cam, poses, np.random.default_rng(2), 0.5)
    obs = [Observation(i, (d.family, d.id), d.corners) for i, ds in enumerate(dets) for d in ds]
    assert len(obs) > 40
    cams0 = {i: (poses[i][0], -poses[i][0] @ poses[i][1]) for i in {o.image for o in obs}}
    mks0 = {m.key: marker_pose(m) for m in site}
    pts = [PointObservation(o.image, ("coded24", o.marker[1]), o.corners.mean(axis=0)) for o in obs[::3]]
    views = {k: sum(p.marker == k for p in pts) for k in {p.marker for p in pts}}
    pts = [p for p in pts if views[p.marker] >= 2]  # a target is in the adjustment once two photos see it
    pts0 = {p.marker: site.get("apriltag_36h11", p.marker[1]).center for p in pts}
    return obs, {m.key: m.size for m in site}, cam, cams0, mks0, pts, pts0


@pytest.mark.parametrize("refine, control_sigma, held", [(False, 0.001, False), (False, 0.0, False),
                                                         (True, 0.001, False), (False, 0.001, True)])
def test_the_bundle_adjustment_jacobian_is_the_derivative_of_its_residuals(corridor_problem, refine, control_sigma,
                                                                            held):
    from indoorpose.survey.bundle import BundleConfig, _Problem

    obs, sizes, cam, cams0, mks0, pts, pts0 = corridor_problem
    controls = {k: mks0[k] for k in sorted(mks0)[:2]}
    fixed = frozenset(sorted(cams0)[::3]) if held else frozenset()  # a third of the cameras held
    pr = _Problem.build(obs, sizes, cam, cams0, mks0, controls,
                        BundleConfig(refine_intrinsics=refine, control_sigma_m=control_sigma), pts, pts0, fixed)
    assert len(pr.x0) == 6 * (len(cams0) - len(fixed) + len(mks0) - (control_sigma == 0) * len(controls)) \
        + 3 * len(pts0) + (9 if refine else 0)
    rng = np.random.default_rng(3)
    x = pr.x0 + rng.normal(0, 1e-3, len(pr.x0))
    sw, swp = rng.uniform(0.5, 1.0, (pr.M, 4)), rng.uniform(0.5, 1.0, pr.P)
    J = pr.jacobian(x, sw, swp).toarray()
    Jn = _central(lambda p: pr.residuals(p, sw, swp), x)
    assert np.abs(J - Jn).max() <= 1e-7 * np.abs(Jn).max()
    assert not np.any(J[pr.sparsity().toarray() == 0])  # within the declared pattern


def test_the_marker_refinement_jacobian_is_the_derivative_of_its_residuals(corridor_problem):
    from indoorpose.survey.graph import square_corners
    from indoorpose.survey.initial import _MarkerFit

    obs, sizes, cam, cams0, mks0, _, _ = corridor_problem
    key = obs[4].marker
    seen = [o for o in obs if o.marker == key]
    fit = _MarkerFit(cam, [cams0[o.image] for o in seen], [o.corners for o in seen], square_corners(sizes[key]))
    R, c = mks0[key]
    R = R @ rotation_exp(np.array([0.05, -0.03, 0.02]))
    ML, Xc, _ = fit.residuals(R, c)
    J = fit.jacobian(ML, Xc)
    Jn = _central(lambda p: fit.residuals(rotation_exp(p[:3]) @ R, c + p[3:])[2], np.zeros(6))
    np.testing.assert_allclose(J, Jn, rtol=1e-6, atol=1e-4)


def test_the_marker_refinement_finds_scipys_huber_minimum(corridor_problem):
    from scipy.optimize import least_squares

    from indoorpose.survey.graph import square_corners
    from indoorpose.survey.initial import _MarkerFit, _refine_marker

    obs, sizes, cam, cams0, mks0, _, _ = corridor_problem
    for key in sorted({o.marker for o in obs})[:6]:
        seen = [o for o in obs if o.marker == key]
        if len(seen) < 2:
            continue
        local = square_corners(sizes[key])
        R, c = mks0[key]
        R0, c0 = R @ rotation_exp(np.array([0.05, -0.03, 0.02])), c + 0.01
        R_out, c_out = _refine_marker(cam, cams0, seen, local, (R0, c0))
        assert np.linalg.norm(c_out - c) < 0.002  # back to the true centre within 2 mm (0.5 px noise)
        fit = _MarkerFit(cam, [cams0[o.image] for o in seen], [o.corners for o in seen], local)
        ref = least_squares(lambda p: fit.residuals(rotation_exp(p[:3]) @ R0, c0 + p[3:])[2], np.zeros(6),
                            loss="huber", f_scale=3.0, xtol=1e-12, ftol=1e-12, gtol=1e-12)
        np.testing.assert_allclose(c_out, c0 + ref.x[3:], atol=1e-7)
        np.testing.assert_allclose(R_out, rotation_exp(ref.x[:3]) @ R0, atol=1e-7)


def test_the_covariance_blocks_from_the_sparse_factorization_are_the_dense_inverse_s():
    import scipy.sparse as sp

    from indoorpose.survey.bundle import _diagonal_blocks

    J = sp.random(300, 60, density=0.1, random_state=1, format="csr") + sp.eye(300, 60)
    Q = np.linalg.inv((J.T @ J).toarray())
    blocks = [(0, 6), (10, 6), (40, 3), (57, 3)]
    for (s, n), B in zip(blocks, _diagonal_blocks(J, blocks, chunk=4)):  # chunks smaller than the blocks
        np.testing.assert_allclose(B, Q[s:s + n, s:s + n], atol=1e-12)
    # the cameras' columns eliminated first (Schur complement): the same blocks
    rng = np.random.default_rng(4)
    cams = sp.block_diag([sp.csr_matrix(rng.normal(0, 1, (12, 6))) for _ in range(5)])  # 5 cameras, 12 rows each
    rest = sp.random(60, 20, density=0.3, random_state=2, format="csr")
    Jc = sp.vstack([sp.hstack([cams, rest]), sp.hstack([sp.csr_matrix((20, 30)), sp.eye(20)])]).tocsr()
    Qc = np.linalg.inv((Jc.T @ Jc).toarray())
    wanted = [(30, 6), (36, 6), (48, 2)]
    for (s, n), B in zip(wanted, _diagonal_blocks(Jc, wanted, chunk=5, eliminate=30)):
        np.testing.assert_allclose(B, Qc[s:s + n, s:s + n], rtol=1e-9, atol=1e-12)
    # a column repeated: the direction e1 - e6 is fixed by nothing, and its variance is unbounded (not the 0 of a
    # pseudo-inverse); the columns the data fix keep their variance
    singular = sp.csr_matrix(np.c_[np.eye(5), np.eye(5)[:, :1]])
    (B,) = _diagonal_blocks(singular, [(0, 6)])
    np.testing.assert_allclose(np.diag(B)[1:5], 1.0, rtol=1e-6)
    d = np.r_[1.0, 0, 0, 0, 0, -1.0] / np.sqrt(2)
    assert d @ B @ d > 1e10


def test_the_sparse_levenberg_marquardt_reaches_the_minimum_scipy_least_squares_reaches(corridor_problem):
    """The bundle adjustment's own solver against SciPy's trf (exact steps, dense) on the same residuals and
    Jacobian, from the same start 5 mm / 10 mrad off: the same cost and the same poses."""
    from scipy.optimize import least_squares

    from indoorpose.survey.bundle import BundleConfig, _Problem, levenberg_marquardt

    obs, sizes, cam, cams0, mks0, pts, pts0 = corridor_problem
    controls = {k: mks0[k] for k in sorted(mks0)[:2]}
    pr = _Problem.build(obs, sizes, cam, cams0, mks0, controls, BundleConfig(), pts, pts0)
    x0 = pr.x0 + np.random.default_rng(4).normal(0, [0.01, 0.01, 0.01, 0.005, 0.005, 0.005] * (len(pr.x0) // 6)
                                                  + [0.005] * (len(pr.x0) % 6))
    ours = levenberg_marquardt(pr.residuals, pr.jacobian, x0, max_nfev=100, xtol=1e-12, ftol=1e-12)
    ref = least_squares(pr.residuals, x0, jac=lambda x: pr.jacobian(x).toarray(), method="trf", x_scale="jac",
                        tr_solver="exact", xtol=1e-12, ftol=1e-12,
                        gtol=1e-12, max_nfev=500)
    assert ours.status in (2, 3) and ours.nfev < 100
    # as low as SciPy's (trf with exact steps), within 1e-9 of it
    assert ours.cost == pytest.approx(ref.cost, rel=1e-9)
    assert 0.5 * np.sum(pr.residuals(x0) ** 2) > 100 * ours.cost  # it did move from a poor start
    np.testing.assert_allclose(ours.x, ref.x, atol=1e-6)  # rad and m: a micrometre


def test_the_schur_step_is_the_full_step_and_the_solver_reaches_the_same_minimum(corridor_problem):
    """Eliminating the cameras (the Schur complement) solves the same damped system as the whole sparse LU, and the
    solver reaches the same minimum either way."""
    from scipy.sparse import diags
    from scipy.sparse.linalg import spsolve

    from indoorpose.survey.bundle import BundleConfig, _Problem, _SchurStep, levenberg_marquardt

    obs, sizes, cam, cams0, mks0, pts, pts0 = corridor_problem
    controls = {k: mks0[k] for k in sorted(mks0)[:2]}
    pr = _Problem.build(obs, sizes, cam, cams0, mks0, controls, BundleConfig(), pts, pts0)
    x0 = pr.x0 + np.random.default_rng(5).normal(0, 0.005, len(pr.x0))
    J, r = pr.jacobian(x0), pr.residuals(x0)
    A, g = (J.T @ J).tocsc(), J.T @ r
    damping = 1e-3 * np.maximum(A.diagonal(), 1e-12)
    full = spsolve((A + diags(damping)).tocsc(), -g)
    np.testing.assert_allclose(_SchurStep(A, 6 * pr.n_c).solve(g, damping), full, rtol=1e-7, atol=1e-10)
    a = levenberg_marquardt(pr.residuals, pr.jacobian, x0, max_nfev=100, xtol=1e-12, ftol=1e-12)
    b = levenberg_marquardt(pr.residuals, pr.jacobian, x0, max_nfev=100, xtol=1e-12, ftol=1e-12, eliminate=6 * pr.n_c)
    assert b.cost == pytest.approx(a.cost, rel=1e-9)
    with pytest.raises(ValueError, match="coupled"):  # the markers' block is not block diagonal
        _SchurStep(A, len(pr.x0) - 6)


def test_no_accepted_step_raises_what_infeasible_counts():
    """A step that lowers the cost but crosses the bound (a point pushed behind a camera) is refused: the solver
    stops at the bound, where unconstrained it would go on to the minimum beyond it."""
    from scipy.sparse import csr_matrix

    from indoorpose.survey.bundle import levenberg_marquardt

    def fun(x):  # (x + 1)^2: the minimum at -1, past the bound at 0
        return np.array([x[0] + 1.0])

    def jac(x):
        return csr_matrix(np.array([[1.0]]))

    free = levenberg_marquardt(fun, jac, np.array([2.0]), max_nfev=50)
    bounded = levenberg_marquardt(fun, jac, np.array([2.0]), max_nfev=50, infeasible=lambda x: int(x[0] < 0))
    assert free.x[0] == pytest.approx(-1.0, abs=1e-6)
    assert 0.0 <= bounded.x[0] < 0.05 and bounded.cost > free.cost


def test_the_problem_counts_corners_behind_the_cameras(corridor_problem):
    from indoorpose.survey.bundle import BundleConfig, _Problem

    obs, sizes, cam, cams0, mks0, pts, pts0 = corridor_problem
    pr = _Problem.build(obs, sizes, cam, cams0, mks0, {}, BundleConfig(), pts, pts0)
    assert pr.behind(pr.x0) == 0
    x = pr.x0.copy()
    m0 = 6 * pr.n_c + 6 * pr.free_position()[pr.obs_m[0]]
    S = pr.cam_p[pr.obs_c[0], 3:]
    x[m0 + 3:m0 + 6] = S + (S - x[m0 + 3:m0 + 6])  # the first observation's marker mirrored through its camera
    n_obs = int(np.sum(pr.obs_m == pr.obs_m[0]))
    assert 4 <= pr.behind(x) <= 4 * n_obs + 2 * pr.P


def test_a_local_adjustment_holds_its_fixed_cameras_and_moves_the_others_to_the_full_optimum(corridor_problem):
    from indoorpose.survey.bundle import BundleConfig, bundle_adjust

    obs, sizes, cam, cams0, mks0, _, _ = corridor_problem
    controls = {k: mks0[k] for k in sorted(mks0)[:2]}
    full = bundle_adjust(obs, sizes, cam, cams0, mks0, controls, BundleConfig(sigma_px=0.5))
    rng = np.random.default_rng(5)
    held = frozenset(sorted(cams0)[:12])
    # the held cameras at the full optimum, the others and the markers disturbed by 1 cm and 10 mrad
    start_c = {j: full.cameras[j] if j in held else
               (rotation_exp(rng.normal(0, 0.01, 3)) @ full.cameras[j][0], full.cameras[j][1] + rng.normal(0, 0.01, 3))
               for j in cams0}
    start_m = {k: v if k in controls else (rotation_exp(rng.normal(0, 0.01, 3)) @ v[0], v[1] + rng.normal(0, 0.01, 3))
               for k, v in full.markers.items()}
    local = bundle_adjust(obs, sizes, cam, start_c, start_m, controls, BundleConfig(sigma_px=0.5),
                          with_covariance=False, fixed_cameras=held)
    for j in held:
        assert local.cameras[j] is start_c[j]
    for j in set(cams0) - held:  # the free ones back to the full optimum (the held ones are at theirs)
        np.testing.assert_allclose(local.cameras[j][1], full.cameras[j][1], atol=2e-5)
    for k in mks0:
        np.testing.assert_allclose(local.markers[k][1], full.markers[k][1], atol=2e-5)
