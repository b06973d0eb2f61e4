"""Bundle adjustment of camera stations and marker poses on corner reprojection errors.

Unknowns: each camera's pose (rotation vector and translation, world -> camera), each free marker's pose
(rotation vector and centre, marker -> world), and optionally the intrinsics (fx, fy, cx, cy and the
distortion coefficients). Residuals, in units of their sigma: every corner's reprojection error over
``sigma_px``, and for weighted control markers their centre offset over ``control_sigma_m`` and their
rotation (as the displacement of a corner, half the size times the rotation angle) over the same sigma.
Levenberg-Marquardt (:func:`levenberg_marquardt`, written here: SciPy's ``least_squares`` solves sparse steps by
LSMR, which converges slowly on bundle adjustments; this one solves each damped step exactly by a sparse LU) with the
analytic sparse Jacobian (:meth:`_Problem.jacobian`: each corner depends on its camera's 6, its marker's 6 and the
intrinsics), and a robust loss by reweighting. The tests check it against ``least_squares`` on the same problem.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import csr_matrix, lil_matrix
from scipy.spatial.transform import Rotation

from indoorpose.camera import Camera
from indoorpose.geometry import skew, so3_left_jacobian, so3_left_jacobian_inverse
from indoorpose.survey.graph import MarkerKey, Observation, PointObservation, square_corners

__all__ = ["BundleConfig", "BundleResult", "bundle_adjust", "levenberg_marquardt", "LMResult"]


@dataclass(frozen=True)
class BundleConfig:
    """Settings of :func:`bundle_adjust`.

    Parameters
    ----------
    loss : {"huber", "tukey", "soft_l1", "cauchy", "linear"}
        Robust loss on each corner's residual length in sigma units, by iteratively reweighted least
        squares (Tukey's biweight as seed 000's estimator); the control priors are never down-weighted.
    loss_scale : float
        The loss's scale in sigmas (Huber's corner, Tukey's c).
    sigma_px : float
        A-priori sigma of a corner coordinate, pixels.
    control_sigma_m : float
        Sigma of a control marker's surveyed centre (and corner displacement by its rotation); 0 fixes the
        controls exactly.
    refine_intrinsics : bool
        Adjust fx, fy, cx, cy and the distortion coefficients too.
    max_nfev : int
        Function evaluations per least-squares solve at most.
    irls_rounds : int
        Reweighting rounds of the robust loss at most.
    reject_behind : bool
        Refuse a Levenberg-Marquardt step that puts more observed corners behind their cameras than before (a
        pose flipped through the camera plane can fit as well as the true one). False: plain LM, to measure what
        the guard does.
    """

    loss: str = "huber"
    loss_scale: float = 3.0
    sigma_px: float = 1.0
    control_sigma_m: float = 0.001
    refine_intrinsics: bool = False
    max_nfev: int = 200
    irls_rounds: int = 6
    reject_behind: bool = True

    def __post_init__(self) -> None:
        if self.loss not in ("huber", "tukey", "soft_l1", "cauchy", "linear"):
            raise ValueError(f"loss must be huber, tukey, soft_l1, cauchy or linear, got {self.loss!r}")
        if not self.loss_scale > 0 or not self.sigma_px > 0:
            raise ValueError("loss_scale and sigma_px must be positive")
        if not self.control_sigma_m >= 0:
            raise ValueError(f"control_sigma_m must be >= 0, got {self.control_sigma_m}")


@dataclass
class BundleResult:
    """Adjusted poses and their uncertainty.

    Attributes
    ----------
    cameras : dict image -> (R, t)
        World -> camera.
    markers : dict key -> (R, c)
        Marker -> world (controls included).
    marker_covariance : dict key -> ndarray (6, 6)
        Covariance of (centre, rotation vector) of each free marker, the position first as in every result;
        centre in m, rotation in rad (controls fixed exactly have none).
    camera : Camera
        The intrinsics (adjusted with ``refine_intrinsics``).
    residuals_px : ndarray, shape (M, 4, 2)
        Reprojection residuals of every observation, pixels.
    points : dict key -> ndarray (3,)
        Adjusted coded-target centres, world, metres (empty without point observations).
    point_covariance : dict key -> ndarray (3, 3)
        Their covariance, m^2.
    point_residuals_px : ndarray, shape (P, 2)
        Reprojection residuals of every point observation, pixels.
    sigma0 : float
        A-posteriori sigma of unit weight (1 = the corners are as good as ``sigma_px``).
    cost, nfev, status
        From the solver (:func:`levenberg_marquardt`; status 2 or 3 converged, 0 stopped at ``max_nfev``).
    """

    cameras: dict[int, tuple[NDArray, NDArray]]
    markers: dict[MarkerKey, tuple[NDArray, NDArray]]
    marker_covariance: dict[MarkerKey, NDArray[np.float64]]
    camera: Camera
    residuals_px: NDArray[np.float64]
    sigma0: float
    cost: float
    nfev: int
    status: int
    message: str
    points: dict = field(default_factory=dict)
    point_covariance: dict = field(default_factory=dict)
    point_residuals_px: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))


def _camera(intr: NDArray, n_dist: int, like: Camera) -> Camera:
    """The camera of an intrinsics vector ``fx, fy, cx, cy, d1..d_n``."""
    return Camera(intr[0], intr[1], intr[2], intr[3], tuple(intr[4:4 + n_dist]), like.width, like.height, like.model)


def bundle_adjust(observations: list[Observation], sizes: dict[MarkerKey, float], camera: Camera,
                  cameras0: dict[int, tuple[NDArray, NDArray]], markers0: dict[MarkerKey, tuple[NDArray, NDArray]],
                  controls: dict[MarkerKey, tuple[NDArray, NDArray]], config: BundleConfig | None = None,
                  points: list[PointObservation] | None = None, points0: dict[MarkerKey, NDArray] | None = None,
                  with_covariance: bool = True, fixed_cameras: frozenset[int] | set[int] = frozenset()) -> BundleResult:
    """Adjust every camera and marker seen in ``observations`` (all must be initialized).

    Parameters
    ----------
    observations : list of Observation
    sizes : dict
        Black-square side of each marker, metres.
    camera : Camera
        Intrinsics (the start, with ``refine_intrinsics``).
    cameras0, markers0 : dict
        Initial poses (see :func:`indoorpose.survey.initial.initialize`).
    controls : dict
        Surveyed poses of the control markers ``(R, centre)``.
    config : BundleConfig, optional
    points : list of PointObservation, optional
        Coded-target centres seen in images of ``observations``: 3 parameters per target, 2 residuals
        per observation (its projected centre), weighted and down-weighted as the corners.
    points0 : dict, optional
        Initial centres of the targets in ``points``, world, metres.
    with_covariance : bool
        Compute the markers' and targets' covariances (False: empty, for an intermediate adjustment).
    fixed_cameras : set of int
        Images whose poses are held (a local adjustment: their observations tie the free markers to what is
        adjusted already). They are in the result as given.

    Returns
    -------
    BundleResult
    """
    cfg = config or BundleConfig()
    problem = _Problem.build(observations, sizes, camera, cameras0, markers0, controls, cfg,
                             [p for p in (points or []) if p.image in cameras0], points0, fixed_cameras)
    sol, sqrt_w, sqrt_wp = _irls(problem)
    result = _result(problem, sol, sqrt_w, sqrt_wp, with_covariance)
    result.cameras.update({j: cameras0[j] for j in fixed_cameras if j in result.cameras})  # as given, bit for bit
    return result


def _intrinsics(camera: Camera) -> tuple[int, NDArray[np.float64]]:
    """The number of distortion terms adjusted (the camera's, else 5) and the intrinsics vector
    ``(fx, fy, cx, cy, k1, ...)`` they start from."""
    n_dist = len(camera.dist) if camera.dist else 5
    return n_dist, np.r_[camera.fx, camera.fy, camera.cx, camera.cy,
                         list(camera.dist) + [0.0] * (n_dist - len(camera.dist))]


def _rotvecs(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation vectors (N, 3), rad, of rotation matrices (N, 3, 3), in one call."""
    return Rotation.from_matrix(R).as_rotvec() if len(R) else np.zeros((0, 3))


def _control_priors(weighted: list, mi: dict, controls: dict, sizes: dict):
    """The weighted controls' marker indices, surveyed rotations, centres (m) and half sizes (m)."""
    return (np.array([mi[k] for k in weighted], int),
            Rotation.from_matrix(np.array([controls[k][0] for k in weighted])) if weighted else None,
            np.array([controls[k][1] for k in weighted]).reshape(-1, 3),
            np.array([sizes[k] / 2 for k in weighted]))


def _pose_parameters(img_ids: list, mk_ids: list, cameras0: dict, markers0: dict
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(rotation vector, centre S = -R^T t)`` per camera (C, 6) and ``(rotation vector, centre)`` per marker (K, 6)
    of the starting poses (cameras world -> camera, markers marker -> world)."""
    Rc0 = np.array([cameras0[k][0] for k in img_ids], float).reshape(-1, 3, 3)
    tc0 = np.array([cameras0[k][1] for k in img_ids], float).reshape(-1, 3)
    cam_p = np.c_[_rotvecs(Rc0), -np.einsum("nji,nj->ni", Rc0, tc0)]
    mk_p = np.c_[_rotvecs(np.array([markers0[k][0] for k in mk_ids], float).reshape(-1, 3, 3)),
                 np.array([markers0[k][1] for k in mk_ids], float).reshape(-1, 3)]
    return cam_p, mk_p


def _observation_arrays(observations, points, sizes, ci: dict, mi: dict, pi: dict) -> dict[str, NDArray]:
    """The observations as arrays: camera and marker index (M,), corners (M, 4, 2) px, the marker's corners in its
    own frame (M, 4, 3) m; the coded-target observations' camera and target index (P,) and centres (P, 2) px."""
    return {"obs_c": np.array([ci[o.image] for o in observations]),
            "obs_m": np.array([mi[o.marker] for o in observations]),
            "uv": np.array([o.corners for o in observations], float),
            "local": np.array([square_corners(sizes[o.marker]) for o in observations]),
            "pobs_c": np.array([ci[p.image] for p in points], int),
            "pobs_p": np.array([pi[p.marker] for p in points], int),
            "puv": np.array([p.uv for p in points], float).reshape(-1, 2)}


@dataclass
class _Problem:
    """The adjustment's parameters and observations as index arrays, and its residual function.

    Parameters ``x``: per free camera (rotation vector, centre S) (``X_c = R (X_w - S)`` decouples rotation and
    position), per free marker (rotation vector, centre), per coded target its centre, then the intrinsics when
    refined. Residuals (in sigmas): 8 per marker observation (4 corners), 6 per weighted control (centre and
    rotation, the rotation scaled by half the marker's side), 2 per coded-target observation.
    """

    camera: Camera
    cfg: BundleConfig
    img_ids: list
    free_cam: NDArray[np.int64]
    cam_p: NDArray[np.float64]
    mk_ids: list
    pt_ids: list
    free_mk: NDArray[np.int64]
    mk_p: NDArray[np.float64]
    intr0: NDArray[np.float64]
    n_dist: int
    n_int: int
    x0: NDArray[np.float64]
    obs_c: NDArray[np.int64]
    obs_m: NDArray[np.int64]
    uv: NDArray[np.float64]
    local: NDArray[np.float64]
    ctrl_idx: NDArray[np.int64]
    ctrl_rot: Rotation | None
    ctrl_c: NDArray[np.float64]
    ctrl_half: NDArray[np.float64]
    pobs_c: NDArray[np.int64]
    pobs_p: NDArray[np.int64]
    puv: NDArray[np.float64]

    @classmethod
    def build(cls, observations, sizes, camera, cameras0, markers0, controls, cfg, points, points0,
              fixed_cameras=frozenset()) -> "_Problem":
        pt_ids = sorted({p.marker for p in points})
        pi = {k: i for i, k in enumerate(pt_ids)}
        pt0 = np.array([points0[k] for k in pt_ids], float).reshape(-1, 3)
        img_ids = sorted({o.image for o in observations})
        mk_ids = sorted({o.marker for o in observations})
        ci = {k: i for i, k in enumerate(img_ids)}
        mi = {k: i for i, k in enumerate(mk_ids)}
        fixed = np.array([cfg.control_sigma_m == 0 and k in controls for k in mk_ids])
        free_mk = np.flatnonzero(~fixed)
        n_dist, intr0 = _intrinsics(camera)
        n_int = len(intr0) if cfg.refine_intrinsics else 0
        cam_p, mk_p = _pose_parameters(img_ids, mk_ids, cameras0, markers0)
        free_cam = np.array([i for i, k in enumerate(img_ids) if k not in fixed_cameras], int)
        x0 = np.r_[cam_p[free_cam].ravel(), mk_p[free_mk].ravel(), pt0.ravel(), intr0 if n_int else []]
        weighted_ctrl = [k for k in mk_ids if k in controls and cfg.control_sigma_m > 0]
        ctrl_idx, ctrl_rot, ctrl_c, ctrl_half = _control_priors(weighted_ctrl, mi, controls, sizes)
        return cls(
            camera=camera, cfg=cfg, img_ids=img_ids, free_cam=free_cam, cam_p=cam_p.reshape(-1, 6), mk_ids=mk_ids,
            pt_ids=pt_ids, free_mk=free_mk, mk_p=mk_p,
            intr0=intr0, n_dist=n_dist, n_int=n_int, x0=x0,
            ctrl_idx=ctrl_idx, ctrl_rot=ctrl_rot, ctrl_c=ctrl_c, ctrl_half=ctrl_half,
            **_observation_arrays(observations, points, sizes, ci, mi, pi),
        )

    @property
    def n_c(self) -> int:
        """Free cameras (their parameters come first)."""
        return len(self.free_cam)

    @property
    def n_p(self) -> int:
        return len(self.pt_ids)

    @property
    def M(self) -> int:
        """Marker observations."""
        return len(self.obs_c)

    @property
    def P(self) -> int:
        """Coded-target observations."""
        return len(self.pobs_c)

    @property
    def p_off(self) -> int:
        """Index of the first coded-target parameter."""
        return 6 * self.n_c + 6 * len(self.free_mk)

    @property
    def n_ctrl_res(self) -> int:
        return 6 * len(self.ctrl_idx)

    def camera_position(self) -> NDArray[np.int64]:
        """Per camera, its index among the free cameras (-1 when held)."""
        pos = -np.ones(len(self.img_ids), int)
        pos[self.free_cam] = np.arange(len(self.free_cam))
        return pos

    def free_position(self) -> NDArray[np.int64]:
        """Per marker, its index among the free markers (-1 when fixed)."""
        free_pos = -np.ones(len(self.mk_ids), int)
        free_pos[self.free_mk] = np.arange(len(self.free_mk))
        return free_pos

    def unpack(self, x):
        """(cameras (C, 6), markers (K, 6), targets (T, 3), intrinsics) of a parameter vector."""
        n_c = self.n_c
        cams = self.cam_p.copy()
        cams[self.free_cam] = x[:6 * n_c].reshape(n_c, 6)
        mks = self.mk_p.copy()
        mks[self.free_mk] = x[6 * n_c:6 * n_c + 6 * len(self.free_mk)].reshape(-1, 6)
        pts = x[self.p_off:self.p_off + 3 * self.n_p].reshape(self.n_p, 3)
        intr = x[self.p_off + 3 * self.n_p:] if self.n_int else self.intr0
        return cams, mks, pts, intr

    def residuals(self, x, sqrt_w=None, sqrt_wp=None):
        """All residuals in sigmas (robust weights ``sqrt_w`` (M, 4), ``sqrt_wp`` (P,) applied when given)."""
        cfg = self.cfg
        cams, mks, pts, intr = self.unpack(x)
        Rm = Rotation.from_rotvec(mks[:, :3]).as_matrix()
        Rc = Rotation.from_rotvec(cams[:, :3]).as_matrix()
        obs_c, obs_m = self.obs_c, self.obs_m
        Xw = self.local @ Rm[obs_m].transpose(0, 2, 1) + mks[obs_m, None, 3:]  # (M, 4, 3)
        Xc = (Xw - cams[obs_c, None, 3:]) @ Rc[obs_c].transpose(0, 2, 1)
        cam = _camera(intr, self.n_dist, self.camera) if self.n_int else self.camera
        r = _reprojection(cam, Xc, self.uv, cfg.sigma_px)
        if sqrt_w is not None:
            r = r * sqrt_w[:, :, None]
        r = r.ravel()
        if len(self.ctrl_idx) and self.ctrl_rot is not None:
            dc = (mks[self.ctrl_idx, 3:] - self.ctrl_c) / cfg.control_sigma_m
            drot = (self.ctrl_rot.inv() * Rotation.from_rotvec(mks[self.ctrl_idx, :3])).as_rotvec()
            dr = drot * self.ctrl_half[:, None] / cfg.control_sigma_m
            r = np.r_[r, dc.ravel(), dr.ravel()]
        if self.P:
            Xp = np.einsum("pij,pj->pi", Rc[self.pobs_c], pts[self.pobs_p] - cams[self.pobs_c, 3:])
            rp = _reprojection(cam, Xp, self.puv, cfg.sigma_px)
            if sqrt_wp is not None:
                rp = rp * sqrt_wp[:, None]
            r = np.r_[r, rp.ravel()]
        return r

    def behind(self, x) -> int:
        """How many observed corners and targets are behind (or within 5 cm of the plane of) the camera that sees
        them, at ``x``."""
        cams, mks, pts, _ = self.unpack(x)
        Rc = Rotation.from_rotvec(cams[:, :3]).as_matrix()
        n = 0
        if self.M:
            Rm = Rotation.from_rotvec(mks[:, :3]).as_matrix()
            Xw = self.local @ Rm[self.obs_m].transpose(0, 2, 1) + mks[self.obs_m, None, 3:]
            # the camera-frame depth: the third row of R_c times (X_w - S)
            z = np.einsum("mj,mkj->mk", Rc[self.obs_c, 2], Xw - cams[self.obs_c, None, 3:])
            n += int(np.sum(z < 0.05))
        if self.P:
            zp = np.einsum("pj,pj->p", Rc[self.pobs_c, 2], pts[self.pobs_p] - cams[self.pobs_c, 3:])
            n += int(np.sum(zp < 0.05))
        return n

    def jacobian(self, x, sqrt_w=None, sqrt_wp=None) -> csr_matrix:
        """The Jacobian of :meth:`residuals` at ``x``, analytic and sparse (the same rows and columns).

        A corner ``X_c = R_c (R_m L + c_m - S)`` (rotations by rotation vectors) gives ``dX_c/dw_c = -[X_c]x J_l(w_c)``,
        ``dX_c/dS = -R_c``, ``dX_c/dw_m = -R_c [R_m L]x J_l(w_m)``, ``dX_c/dc_m = R_c``, through the projection's
        derivative (:meth:`~indoorpose.camera.Camera.projection_jacobian`, distortion included); a control's rotation
        residual ``log(R_ctrl^T R_m)`` gives ``J_r^-1(phi) J_r(w_m)``. The intrinsics' columns: ``u = fx xd + cx``,
        ``v = fy yd + cy`` exactly, the distortion coefficients by central differences of the projection.
        """
        cfg, M, P, n_c = self.cfg, self.M, self.P, self.n_c
        cams, mks, pts, intr = self.unpack(x)
        n_par = len(self.x0)
        cam = _camera(intr, self.n_dist, self.camera) if self.n_int else self.camera
        Rm = Rotation.from_rotvec(mks[:, :3]).as_matrix()
        Rc = Rotation.from_rotvec(cams[:, :3]).as_matrix()
        Jlc, Jlm = so3_left_jacobian(cams[:, :3]), so3_left_jacobian(mks[:, :3])
        free_pos, cam_pos = self.free_position(), self.camera_position()
        rows, cols, vals = [], [], []

        def add(r, c, v):  # r (N, R), c (N, K), v (N, R, K): N blocks of R residuals by K parameters
            rows.append(np.broadcast_to(r[:, :, None], v.shape).ravel())
            cols.append(np.broadcast_to(c[:, None, :], v.shape).ravel())
            vals.append(v.ravel())

        def points_block(Xc, Rc_of, c_of, scale, r, point_cols, dXc_dpoint):
            """Rows ``r`` (N, 2) of points ``Xc`` (N, 3) seen by cameras ``c_of`` (N,)."""
            behind = Xc[:, 2] < 0.05  # a constant residual there (see _reprojection)
            Pj = cam.projection_jacobian(np.where(behind[:, None], [0.0, 0.0, 1.0], Xc))
            Pj = np.where(behind[:, None, None], 0.0, Pj) * scale[:, None, None] / cfg.sigma_px
            cp = cam_pos[c_of]
            fc = cp >= 0  # a held camera has no columns
            dwc = -(skew(Xc[fc]) @ Jlc[c_of[fc]])
            add(r[fc], 6 * cp[fc, None] + np.arange(6), np.concatenate([Pj[fc] @ dwc, -Pj[fc] @ Rc_of[fc]], axis=2))
            for c, d in zip(point_cols, dXc_dpoint):
                add(r, c, Pj @ d)
            return behind, Pj

        if M:
            oc, om = self.obs_c, self.obs_m
            ML = self.local @ Rm[om].transpose(0, 2, 1)  # (M, 4, 3) R_m L
            Xw = ML + mks[om, None, 3:]
            Xc = ((Xw - cams[oc, None, 3:]) @ Rc[oc].transpose(0, 2, 1)).reshape(-1, 3)
            c_of, m_of = np.repeat(oc, 4), np.repeat(om, 4)
            Rc_of = Rc[c_of]
            sw = np.ones(4 * M) if sqrt_w is None else np.asarray(sqrt_w, float).ravel()
            r = np.arange(8 * M).reshape(-1, 2)
            fp = free_pos[m_of]
            free = fp >= 0
            dwm = -(Rc_of @ skew(ML.reshape(-1, 3)) @ Jlm[m_of])
            mcols = 6 * n_c + 6 * fp[:, None] + np.arange(6)
            behind, Pj = points_block(Xc, Rc_of, c_of, sw, r, [], [])
            Pf = Pj[free]  # the free markers' blocks (a fixed control has no columns)
            add(r[free], mcols[free], np.concatenate([Pf @ dwm[free], Pf @ Rc_of[free]], axis=2))
            if self.n_int:
                add(r, np.broadcast_to(np.arange(n_par - self.n_int, n_par), (4 * M, self.n_int)),
                    self._intrinsic_block(cam, Xc, behind, sw))
        n_ctrl = len(self.ctrl_idx)
        if n_ctrl and self.ctrl_rot is not None:
            base = 8 * M
            m0 = 6 * n_c + 6 * free_pos[self.ctrl_idx]
            # the centre: (c_m - c_ctrl) / sigma
            add(base + 3 * np.arange(n_ctrl)[:, None] + np.arange(3), m0[:, None] + 3 + np.arange(3),
                np.broadcast_to(np.eye(3) / cfg.control_sigma_m, (n_ctrl, 3, 3)))
            phi = (self.ctrl_rot.inv() * Rotation.from_rotvec(mks[self.ctrl_idx, :3])).as_rotvec()
            # d phi / d w_m = J_r^-1(phi) J_r(w_m), J_r(w) = J_l(w)^T
            D = np.einsum("nji,nkj->nik", so3_left_jacobian_inverse(phi), so3_left_jacobian(mks[self.ctrl_idx, :3]))
            D = D * (self.ctrl_half / cfg.control_sigma_m)[:, None, None]
            add(base + 3 * n_ctrl + 3 * np.arange(n_ctrl)[:, None] + np.arange(3), m0[:, None] + np.arange(3), D)
        if P:
            pc, pp = self.pobs_c, self.pobs_p
            Rc_of = Rc[pc]
            Xc = np.einsum("pij,pj->pi", Rc_of, pts[pp] - cams[pc, 3:])
            swp = np.ones(P) if sqrt_wp is None else np.asarray(sqrt_wp, float)
            r = 8 * M + self.n_ctrl_res + np.arange(2 * P).reshape(-1, 2)
            behind, _ = points_block(Xc, Rc_of, pc, swp, r, [self.p_off + 3 * pp[:, None] + np.arange(3)], [Rc_of])
            if self.n_int:
                add(r, np.broadcast_to(np.arange(n_par - self.n_int, n_par), (P, self.n_int)),
                    self._intrinsic_block(cam, Xc, behind, swp))
        n_res = 8 * M + self.n_ctrl_res + 2 * P
        return csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n_res, n_par))

    def _intrinsic_block(self, cam: Camera, Xc, behind, scale) -> NDArray[np.float64]:
        """d(residuals)/d(fx, fy, cx, cy, d1..dn) of points ``Xc`` (N, 3), shape (N, 2, 4 + n_dist)."""
        cfg, n = self.cfg, len(Xc)
        Xs = np.where(behind[:, None], [0.0, 0.0, 1.0], Xc)
        with np.errstate(divide="ignore", invalid="ignore"):
            xn, yn = Xs[:, 0] / Xs[:, 2], Xs[:, 1] / Xs[:, 2]
        xd, yd = cam._distort_normalized(xn, yn) if cam.has_distortion and any(cam.dist) else (xn, yn)
        out = np.zeros((n, 2, 4 + self.n_dist))
        out[:, 0, 0], out[:, 1, 1], out[:, 0, 2], out[:, 1, 3] = xd, yd, 1.0, 1.0
        intr = np.r_[cam.fx, cam.fy, cam.cx, cam.cy, list(cam.dist) + [0.0] * (self.n_dist - len(cam.dist))]
        for k in range(self.n_dist):
            h = 1e-7 * max(1.0, abs(intr[4 + k]))
            hi, lo = intr.copy(), intr.copy()
            hi[4 + k] += h
            lo[4 + k] -= h
            ch, cl = _camera(hi, self.n_dist, cam), _camera(lo, self.n_dist, cam)
            out[:, :, 4 + k] = (ch.project_camera_points(Xs) - cl.project_camera_points(Xs)) / (2 * h)
        out = np.where(behind[:, None, None], 0.0, out)
        return out * scale[:, None, None] / cfg.sigma_px

    def sparsity(self) -> lil_matrix:
        """Which parameters each residual depends on (``least_squares``'s ``jac_sparsity``)."""
        M, P, n_c, n_int = self.M, self.P, self.n_c, self.n_int
        n_res = 8 * M + self.n_ctrl_res + 2 * P
        n_par = len(self.x0)
        A = lil_matrix((n_res, n_par), dtype=int)
        free_pos, cam_pos = self.free_position(), self.camera_position()
        rows = np.arange(8 * M).reshape(M, 8)
        for k in range(M):
            r = rows[k]
            if cam_pos[self.obs_c[k]] >= 0:
                c0 = 6 * cam_pos[self.obs_c[k]]
                A[r[:, None], np.arange(c0, c0 + 6)[None, :]] = 1
            fp = free_pos[self.obs_m[k]]
            if fp >= 0:
                m0 = 6 * n_c + 6 * fp
                A[r[:, None], np.arange(m0, m0 + 6)[None, :]] = 1
            if n_int:
                A[r[:, None], np.arange(n_par - n_int, n_par)[None, :]] = 1
        n_ctrl = len(self.ctrl_idx)
        for j, m in enumerate(self.ctrl_idx):
            fp = free_pos[m]
            r = 8 * M + np.r_[3 * j:3 * j + 3, 3 * n_ctrl + 3 * j:3 * n_ctrl + 3 * j + 3]
            m0 = 6 * n_c + 6 * fp
            A[r[:, None], np.arange(m0, m0 + 6)[None, :]] = 1
        for k in range(P):
            r = 8 * M + self.n_ctrl_res + np.array([2 * k, 2 * k + 1])
            if cam_pos[self.pobs_c[k]] >= 0:
                c0 = 6 * cam_pos[self.pobs_c[k]]
                A[r[:, None], np.arange(c0, c0 + 6)[None, :]] = 1
            q0 = self.p_off + 3 * self.pobs_p[k]
            A[r[:, None], np.arange(q0, q0 + 3)[None, :]] = 1
            if n_int:
                A[r[:, None], np.arange(n_par - n_int, n_par)[None, :]] = 1
        return A


@dataclass
class LMResult:
    """What :func:`levenberg_marquardt` reached (the fields of ``scipy.optimize.least_squares``'s result it uses)."""

    x: NDArray[np.float64]
    cost: float
    jac: csr_matrix
    nfev: int
    status: int
    message: str


def levenberg_marquardt(fun, jac, x0: NDArray[np.float64], args: tuple = (), max_nfev: int = 200,
                        xtol: float = 1e-8, ftol: float = 1e-6, eliminate: int = 0,
                        infeasible=None) -> LMResult:
    """Levenberg-Marquardt on a sparse Jacobian, each step solved exactly by a sparse LU of the damped normal
    equations (as Ceres' sparse Schur or g2o solve bundle adjustments), not by an iterative LSMR.

    Minimizes ``0.5 |fun(x)|^2``. Marquardt's scaling ``D = diag(J^T J)``; the damping falls with the gain ratio of
    an accepted step (Nielsen's rule) and doubles, then quadruples, on a rejected one. Stops when the cost falls by
    less than ``ftol`` of itself or the step is under ``xtol`` of ``|x|`` (status 2 or 3, as ``least_squares``), or
    after ``max_nfev`` evaluations (status 0).

    ``eliminate`` (a multiple of 6): the first parameters form 6-blocks that no residual couples to each other (a
    bundle adjustment's cameras); each step then eliminates them by the Schur complement (:class:`_SchurStep`) and
    factorizes only the rest, as Ceres' ``SPARSE_SCHUR`` does. 0: the whole damped matrix is factorized.

    ``infeasible(x) -> int`` (optional): a count that no accepted step may raise (a bundle adjustment's points behind
    the cameras that see them, whose bounded residual would otherwise let a step trade a gross error in front of a
    camera for a smaller constant one behind it, and leave the point where nothing pulls it back).
    """
    from scipy.sparse import diags
    from scipy.sparse.linalg import splu

    x = np.array(x0, dtype=float)
    r = fun(x, *args)
    cost = 0.5 * float(r @ r)
    J = jac(x, *args)
    bad = infeasible(x) if infeasible is not None else 0
    nfev, nu, lam = 1, 2.0, 1e-3
    status, message = 0, "the maximum number of function evaluations is exceeded"
    normal = None  # (J^T J, J^T r, diag): formed once per Jacobian (a rejected step only changes the damping)
    while nfev < max_nfev:
        if normal is None:
            JTJ = (J.T @ J).tocsc()
            normal = (JTJ, J.T @ r, np.maximum(JTJ.diagonal(), 1e-12))
            schur = _SchurStep(JTJ, eliminate) if eliminate else None
        A, g, d = normal
        try:
            # (J^T J + lam D) dx = -J^T r
            dx = schur.solve(g, lam * d) if schur is not None else splu((A + diags(lam * d)).tocsc()).solve(-g)
        except (RuntimeError, np.linalg.LinAlgError):  # exactly singular: more damping
            lam, nu = lam * nu, 2 * nu
            continue
        x_new = x + dx
        r_new = fun(x_new, *args)
        nfev += 1
        cost_new = 0.5 * float(r_new @ r_new)
        predicted = 0.5 * float(dx @ (lam * d * dx - g))  # the model's decrease
        bad_new = infeasible(x_new) if infeasible is not None and np.isfinite(cost_new) and cost_new < cost else bad
        if np.isfinite(cost_new) and cost_new < cost and bad_new <= bad:
            bad = bad_new
            rho = (cost - cost_new) / max(predicted, 1e-300)
            lam *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            nu = 2.0
            small_step = np.linalg.norm(dx) < xtol * (xtol + np.linalg.norm(x))
            small_gain = cost - cost_new < ftol * cost
            x, r, cost = x_new, r_new, cost_new
            J = jac(x, *args)
            normal = None
            if small_gain or small_step:
                status, message = (2, "ftol: the cost falls no more") if small_gain else (3, "xtol: the step is tiny")
                break
        else:
            lam, nu = lam * nu, 2 * nu
            if lam > 1e16:
                status, message = 3, "no step lowers the cost"
                break
    return LMResult(x, cost, J, nfev, status, message)


class _SchurStep:
    """Damped normal equations ``(A + diag(damping)) dx = -g`` solved by eliminating the first ``e`` parameters.

    With ``A = [[U, W], [W^T, V]]`` and ``U`` block diagonal in 6 x 6 blocks (cameras, which no residual couples to
    each other), the rest solves the Schur complement and the first part follows by back-substitution::

        S = V_d - W^T U_d^-1 W,   S dx_2 = -(g_2 - W^T U_d^-1 g_1),   dx_1 = U_d^-1 (-g_1 - W dx_2)

    (``_d``: damped). ``S`` is as large as the markers' parameters (and the targets' and intrinsics'), a sixth of the
    whole at five photos per marker, and its sparse LU is what a step costs.
    """

    def __init__(self, A, e: int) -> None:
        from scipy.sparse import coo_matrix

        self.e = e
        U = coo_matrix(A[:e, :e])
        if not np.all(U.row // 6 == U.col // 6):
            raise ValueError("the eliminated parameters are coupled: not 6 x 6 block diagonal")
        self.U = np.zeros((e // 6, 6, 6))
        self.U[U.row // 6, U.row % 6, U.col % 6] = U.data
        self.W = A[:e, e:].tocsr()
        self.WT = self.W.T.tocsr()
        self.V = A[e:, e:].tocsc()
        idx = np.arange(e).reshape(-1, 6)
        self.rows, self.cols = np.repeat(idx, 6, axis=1).ravel(), np.tile(idx, (1, 6)).ravel()

    def reduced(self, damping: NDArray[np.float64]):
        """``(U_d^-1 blocks (n, 6, 6), U_d^-1 sparse, S)`` with ``damping`` (one per parameter) on the diagonal.
        Raises ``LinAlgError`` when a damped block is singular."""
        from scipy.sparse import diags

        e = self.e
        Ud = self.U + damping[:e].reshape(-1, 6)[:, :, None] * np.eye(6)
        Ui = np.linalg.inv(Ud)  # (n, 6, 6)
        Uinv = csr_matrix((Ui.ravel(), (self.rows, self.cols)), shape=(e, e))
        # S = V_d - W^T U_d^-1 W
        S = (self.V + diags(damping[e:]) - self.WT @ (Uinv @ self.W)).tocsc()
        return Ui, Uinv, S

    def solve(self, g: NDArray[np.float64], damping: NDArray[np.float64]) -> NDArray[np.float64]:
        from scipy.sparse.linalg import splu

        e = self.e
        Ui, Uinv, S = self.reduced(damping)
        g1, g2 = g[:e], g[e:]
        dx2 = splu(S).solve(-(g2 - self.WT @ (Uinv @ g1)))
        # dx_1 = U_d^-1 (-g_1 - W dx_2)
        dx1 = np.einsum("nij,nj->ni", Ui, (-g1 - self.W @ dx2).reshape(-1, 6)).ravel()
        return np.r_[dx1, dx2]


def _irls(problem: _Problem):
    """``least_squares`` with robust weights by iteratively reweighted least squares on the corner residuals only
    (the control priors are not down-weighted): ``w = psi(u) / u`` of a corner's residual length u in sigmas.

    Returns (the last solution, sqrt_w (M, 4), sqrt_wp (P,)).
    """
    cfg, M, P = problem.cfg, problem.M, problem.P
    sqrt_w, sqrt_wp = np.ones((M, 4)), np.ones(P)
    x = problem.x0
    for _ in range(cfg.irls_rounds if cfg.loss != "linear" else 1):
        sol = levenberg_marquardt(problem.residuals, problem.jacobian, x, args=(sqrt_w, sqrt_wp),
                                  max_nfev=cfg.max_nfev, xtol=1e-8, ftol=1e-6, eliminate=6 * problem.n_c,
                                  infeasible=problem.behind if cfg.reject_behind else None)
        x = sol.x
        r0 = problem.residuals(x)
        u = np.linalg.norm(r0[:8 * M].reshape(M, 4, 2), axis=2) / cfg.loss_scale
        up = np.linalg.norm(r0[8 * M + problem.n_ctrl_res:].reshape(P, 2), axis=1) / cfg.loss_scale
        new_sqrt_w, new_sqrt_wp = np.sqrt(_robust_weight(cfg.loss, u)), np.sqrt(_robust_weight(cfg.loss, up))
        change = max(np.max(np.abs(new_sqrt_w - sqrt_w), initial=0.0),
                     np.max(np.abs(new_sqrt_wp - sqrt_wp), initial=0.0))
        if cfg.loss == "linear" or change < 1e-3:
            break
        sqrt_w, sqrt_wp = new_sqrt_w, new_sqrt_wp
    return sol, sqrt_w, sqrt_wp


def _diagonal_blocks(J, blocks: list[tuple[int, int]], chunk: int = 600, eliminate: int = 0,
                     ) -> list[NDArray[np.float64]]:
    """The diagonal blocks ``(start, size)`` of ``(J^T J)^-1``.

    With ``eliminate`` (a multiple of 6: the first columns, the cameras', whose 6 x 6 diagonal blocks of ``J^T J``
    couple to nothing else of their kind) the blocks, all past those columns, come from the Schur complement
    ``S = V - W^T U^-1 W`` of ``J^T J = [[U, W], [W^T, V]]``, whose inverse is that corner of ``(J^T J)^-1``: S is
    as large as the markers' and targets' parameters, not the cameras'. A sparse LU of the matrix (S, or all of
    ``J^T J``) is solved ``chunk`` columns at a time, so memory stays bounded. A singular one (a marker nothing fixes,
    e.g. seen only from behind a camera) is factorized with ``1e-12`` of its largest diagonal added: the directions
    nothing fixes get a variance of ``1e12 / max diag``, unbounded for any use, where a pseudo-inverse would say 0.
    """
    from scipy.sparse import csc_matrix
    from scipy.sparse.linalg import splu

    N = csc_matrix(J.T @ J)
    cols = np.concatenate([np.arange(s, s + n) for s, n in blocks]) if blocks else np.zeros(0, int)
    offset, A = 0, N
    if eliminate and len(cols) and cols.min() >= eliminate:
        try:  # the cameras' blocks, block diagonal as they are (else the whole matrix)
            Ui, _, S = _SchurStep(N, eliminate).reduced(np.zeros(N.shape[0]))
            if np.all(np.isfinite(Ui)):
                A, offset = S, eliminate
        except (ValueError, np.linalg.LinAlgError):
            pass
    want = cols - offset
    try:
        lu = splu(A)
    except RuntimeError:  # exactly singular: the directions nothing fixes get an unbounded variance
        from scipy.sparse import identity

        lu = splu(csc_matrix(A + 1e-12 * max(float(A.diagonal().max()), 1e-300) * identity(A.shape[0])))
    solved = []
    for a in range(0, len(want), chunk):
        E = np.zeros((A.shape[0], len(want[a:a + chunk])))
        E[want[a:a + chunk], np.arange(E.shape[1])] = 1.0
        solved.append(lu.solve(E))
    X = np.concatenate(solved, axis=1) if solved else np.zeros((A.shape[0], 0))
    res, k = [], 0
    for s, n in blocks:
        B = X[s - offset:s - offset + n, k:k + n]
        res.append(0.5 * (B + B.T))
        k += n
    return res


def _result(problem: _Problem, sol, sqrt_w, sqrt_wp, with_covariance: bool = True) -> BundleResult:
    """Poses, residuals (px), sigma0 and the covariances ``sigma0^2 (J^T J)^-1`` of the solution."""
    cfg, M, P, n_c = problem.cfg, problem.M, problem.P, problem.n_c
    cams, mks, pts, intr = problem.unpack(sol.x)
    r_all = problem.residuals(sol.x, sqrt_w, sqrt_wp)
    r_px = r_all[:8 * M].reshape(M, 4, 2) * cfg.sigma_px
    rp_px = (problem.residuals(sol.x)[8 * M + problem.n_ctrl_res:].reshape(P, 2) * cfg.sigma_px) if P \
        else np.zeros((0, 2))
    redundancy = max(len(r_all) - len(problem.x0), 1)
    sigma0 = float(np.sqrt(np.sum(r_all ** 2) / redundancy))
    cov, pt_cov = {}, {}
    if with_covariance:
        # covariance of the parameters: sigma0^2 (J^T J)^-1 (J of the residuals in sigma units at the solution); only
        # the markers' and the targets' diagonal blocks are needed, solved from a sparse factorization of J^T J
        free_pos = problem.free_position()
        p_off = problem.p_off
        starts = [6 * n_c + 6 * free_pos[m] for m in problem.free_mk]
        blocks = [(s, 6) for s in starts] + [(p_off + 3 * i, 3) for i in range(problem.n_p)]
        Q = _diagonal_blocks(sol.jac, blocks, eliminate=6 * n_c)
        s2 = sigma0 ** 2  # a-posteriori variance factor (the redundancy of a survey is large)
        position_first = [3, 4, 5, 0, 1, 2]  # the parameters are (rotation vector, centre)
        for j, m in enumerate(problem.free_mk):
            cov[problem.mk_ids[m]] = (s2 * Q[j])[np.ix_(position_first, position_first)]
        pt_cov = {k: s2 * Q[len(starts) + i] for i, k in enumerate(problem.pt_ids)}
    Rc = Rotation.from_rotvec(cams[:, :3]).as_matrix().reshape(-1, 3, 3)
    tc = -np.einsum("nij,nj->ni", Rc, cams[:, 3:])  # t = -R S
    cam_out = {k: (Rc[i], tc[i]) for i, k in enumerate(problem.img_ids)}
    Rm = Rotation.from_rotvec(mks[:, :3]).as_matrix().reshape(-1, 3, 3)
    mk_out = {k: (Rm[i], mks[i, 3:].copy()) for i, k in enumerate(problem.mk_ids)}
    cam_adj = _camera(intr, problem.n_dist, problem.camera) if problem.n_int else problem.camera
    return BundleResult(cam_out, mk_out, cov, cam_adj, r_px, sigma0, float(sol.cost), int(sol.nfev),
                        int(sol.status), str(sol.message), {k: pts[i].copy() for i, k in enumerate(problem.pt_ids)},
                        pt_cov, rp_px)


def _reprojection(cam: Camera, Xc: NDArray[np.float64], uv: NDArray[np.float64], sigma_px: float) -> NDArray:
    """Projected minus observed pixels of camera-frame points ``Xc`` (..., 3) against ``uv`` (..., 2), in sigmas.

    A point at or behind the camera gets a large, bounded residual (1e3 sigmas) instead of a mirrored projection.
    """
    behind = Xc[..., 2] < 0.05
    Xc = np.where(behind[..., None], np.array([0.0, 0.0, 1.0]), Xc)
    r = (cam.project_camera_points(Xc.reshape(-1, 3)).reshape(uv.shape) - uv) / sigma_px
    return np.where(behind[..., None], 1e3, r)


def _robust_weight(loss: str, u: NDArray[np.float64]) -> NDArray[np.float64]:
    """IRLS weight ``psi(u) / u`` of residual lengths ``u`` in units of the loss scale."""
    if loss in ("huber", "linear"):
        return np.where(u <= 1.0, 1.0, 1.0 / np.maximum(u, 1e-12)) if loss == "huber" else np.ones_like(u)
    if loss == "tukey":
        return np.where(u < 1.0, (1.0 - u ** 2) ** 2, 0.0)
    if loss == "cauchy":
        return 1.0 / (1.0 + u ** 2)
    return 1.0 / np.sqrt(1.0 + u ** 2)  # soft_l1
