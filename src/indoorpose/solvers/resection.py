"""Space resection from the collinearity equations (seed 000 [CodingImages2020], section 2.2).

Unknowns are the six exterior-orientation parameters ``(X_S, Y_S, Z_S, phi, omega, kappa)``
(eq. 17). Observations are image coordinates in the photogrammetric frame (x right, y up,
relative to the principal point, in pixels of the ideal undistorted camera), so that the
model is eq. 8 with separate focal lengths: ``x = -fx Xbar/Zbar``, ``y = -fy Ybar/Zbar``.

Gauss-Newton (eqs. 11-22) with unit weight (eq. 21) or Tukey-biweight IRLS (eqs. 23-27).

Two Tukey weightings:

- ``weight_per="coordinate"`` is the seed's as printed: every image coordinate (x and y of each
  point) is one observation with its own weight, ``u = v / (c MAD)`` with ``MAD`` the median of
  ``|v|`` over all 2N coordinates (eqs. 25-27).
- ``weight_per="point"`` (the default) is ours: one weight per point from the length of its
  residual vector, ``MAD`` the median length. A target's two coordinates come from one centre
  and fail together (a mis-read or occluded target moves both), so they are kept or rejected
  together; with 5-8 points the coordinate-wise median is also more easily pulled.

With the default ``start="pnp"`` and Tukey on at most ``lmeds_max_points`` points whose closed-form
start shows a suspect point, the adjustment starts from a least-median-of-squares pose over
subsets (ours, not the seed's: with few points one blunder can pull IRLS into a wrong minimum).
``ResectionConfig.seed()`` is the seed's method: coordinate weights, the eq. 9 start, no subsets, its
iterations as printed.
The seed's printed partial derivatives (eq. 12) have typos; the Jacobian here is derived
by the chain rule from ``q = M^T (P - S)``:

    dq/dS = -M^T,   dq/d(angle_k) = (dM/d angle_k)^T (P - S)
    dx/dq = -fx [1/Zbar, 0, -Xbar/Zbar^2],   dy/dq = -fy [0, 1/Zbar, -Ybar/Zbar^2]

and tested against finite differences.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from indoorpose.camera import Camera
from indoorpose.geometry import (
    R_CV_FROM_PHOTO,
    angles_from_matrix_pok,
    matrix_and_derivatives_pok,
    matrix_from_angles_pok,
    rvec_tvec_from_pose,
)
from indoorpose.kernels import compiled_kernels
from indoorpose.solvers.irls import IRLSOutcome, IRLSSettings, irls, median, sq_norms, tukey_weights
from indoorpose.solvers.result import CovarianceResult
from indoorpose.vocabulary import TUKEY_C

__all__ = ["Resection", "ResectionConfig", "resect", "collinearity_jacobian", "project_photogrammetric",
           "covariance_sigma",
           "image_scale_covariance"]

Weighting = Literal["unit", "tukey"]
Start = Literal["pnp", "centroid"]
Iterations = Literal["ours", "printed"]
WeightPer = Literal["point", "coordinate"]


@dataclass(frozen=True)
class ResectionConfig:
    """Settings of :func:`resect`.

    Attributes
    ----------
    weighting : {"tukey", "unit"}
        Tukey biweight IRLS (seed 000 eqs. 23-27) or unit weight (eq. 21).
    tukey_c : float
        Regression factor c of eq. 26 (seed: 6-12, 8 used).
    weight_per : {"point", "coordinate"}
        Tukey weights per point from its residual length (ours) or per image coordinate
        (seed 000 eqs. 25-27 as printed); see the module docstring.
    start : {"pnp", "centroid"}
        Start values: closed-form ``cv2.solvePnP`` SQPNP on the undistorted points, or seed 000
        eq. 9 (centroid of the points plus ``start_height`` along +Z, zero angles; only
        converges for roughly nadir/fronto-parallel views).
    start_height : float
        H of eq. 9, metres above the points' mean Z.
    max_iterations : int
        Gauss-Newton iterations per (re)weighting.
    max_reweightings : int
        IRLS iterations (one re-weighting and one Gauss-Newton step each; Tukey only).
    tol_position_m, tol_angle_rad : float
        Convergence thresholds on the parameter update.
    min_scale_px : float
        Floor of ``c * MAD`` in pixels, so that noise-free data keep unit weights.
    sigma_prior_px : float
        A-priori precision of one image coordinate (px), pooled with the a-posteriori sigma0 as
        ``s^2 = (dof sigma0^2 + prior_dof sigma_prior_px^2) / (dof + prior_dof)`` so that a tiny sigma0 from few
        redundant observations does not claim millimetres (0.03 px: the median sigma0 of our tracked corners on
        rendered walks).
    prior_dof : float
        The weight of ``sigma_prior_px`` in that pool, in degrees of freedom (0: sigma0 alone).
    covariance_scale : float
        ``k`` in ``covariance = (k s)^2 (A^T P A)^-1 + sigma_scale^2 q q^T``.
    scale_sigma_rel : float
        ``sigma_scale``: the relative standard deviation of the image scale, an error common to every point of the
        image (``x -> (1 + e) x`` about the principal point): the focal length's calibration uncertainty, and the
        coherent part of the corner errors, which the residuals cannot show (the fit absorbs it into the camera's
        distance, so that it does not shrink as markers are added). ``q = (A^T P A)^-1 A^T P x``, ``x`` the
        observations. With ``k`` = 0.9 and 5e-5 (0.05 px at 1000 px from the principal point) the covariance
        matches the error of rendered walks against their truth on every axis
        (``benchmarks/covariance_consistency.py``); give your calibration's fx standard deviation / fx here when
        it is larger.
    ambiguity_ratio : float
        For coplanar points both IPPE poses are adjusted; if the worse one's cost per degree
        of freedom is within this factor of the better one's, the result carries a warning.
    lmeds_max_points : int
        Tukey with at most this many points starts from the least-median-of-squares pose over
        subsets (ours; a blunder among few points can otherwise pull IRLS into a wrong minimum).
        0 turns it off.
    weak_geometry_ratio : float
        Warn when the camera centre's standard deviation (root of the covariance trace) exceeds
        this fraction of the distance to the points.
    warm_start_accept_px : float
        With ``initial_pose``: a result from it whose median residual is at most this (pixels)
        is taken without trying the closed-form start.
    iterations : {"ours", "printed"}
        ``ours``: the loop of :mod:`indoorpose.solvers.irls` (a step that raises the weighted cost halved, weights
        frozen after half the reweightings, a statistically negligible step taken as convergence). ``printed``: seed
        000's iterations as it prints them, reweighting at every iteration and taking every full step until all
        corrections are below the tolerances (eqs. 19-27; :meth:`seed`).
    """

    weighting: Weighting = "tukey"
    tukey_c: float = TUKEY_C
    weight_per: WeightPer = "point"
    start: Start = "pnp"
    start_height: float = 3.0
    max_iterations: int = 30
    max_reweightings: int = 100
    tol_position_m: float = 1e-8
    tol_angle_rad: float = 1e-10
    min_scale_px: float = 1e-3
    sigma_prior_px: float = 0.03
    prior_dof: float = 4.0
    covariance_scale: float = 0.9
    scale_sigma_rel: float = 5e-5
    ambiguity_ratio: float = 4.0
    lmeds_max_points: int = 15
    weak_geometry_ratio: float = 0.02
    warm_start_accept_px: float = 1.0
    iterations: Iterations = "ours"

    @classmethod
    def seed(cls, start_height: float = 3.0) -> "ResectionConfig":
        """Seed 000's resection as printed: Tukey weights per image coordinate (c = 8), the eq. 9
        start (``start_height`` is its H, metres), no least-median-of-squares subsets, the seed's iterations
        (``iterations="printed"``: reweighted at every iteration, full steps, until the corrections are small)."""
        return cls(weighting="tukey", tukey_c=TUKEY_C, weight_per="coordinate", start="centroid",
                   start_height=start_height, lmeds_max_points=0, iterations="printed")


_DEFAULT_CONFIG = ResectionConfig()


@dataclass(kw_only=True)
class Resection(CovarianceResult):
    """Result of a space resection (status, reason and warnings as every :class:`Result`).

    Attributes
    ----------
    camera_center : ndarray, shape (3,)
        Projection centre, world metres (NaN when failed).
    R_world_to_cam : ndarray, shape (3, 3)
        Rotation world -> OpenCV camera frame.
    angles_phi_omega_kappa : ndarray, shape (3,)
        Radians, seed 000 eq. 6.
    sigma0 : float
        A-posteriori standard deviation of unit weight, pixels.
    residuals : ndarray, shape (N, 2)
        Observed minus computed, ``(du, dv)`` in ideal pixels (image orientation, v down).
    weights : ndarray, shape (N,)
        Final weight of each point (1 for unit weight; with ``weight_per="coordinate"`` the mean
        of its two coordinates' weights).
    coordinate_weights : ndarray, shape (N, 2)
        Final weight of each observation (x, y); with ``weight_per="point"`` each point's weight twice.
    iterations : int
        Gauss-Newton iterations in total.
    converged : bool
    covariance : ndarray, shape (6, 6)
        ``max(sigma0, sigma_prior_px)^2 (A^T P A)^-1`` over ``(X_S, Y_S, Z_S, phi, omega, kappa)``
        (m, rad).
    weighting : str
    warnings : list of str
        Non-fatal doubts, e.g. the two-fold pose ambiguity of a single planar target.
    """

    camera_center: NDArray[np.float64] = field(default_factory=lambda: np.full(3, np.nan))
    R_world_to_cam: NDArray[np.float64] = field(default_factory=lambda: np.full((3, 3), np.nan))
    angles_phi_omega_kappa: NDArray[np.float64] = field(default_factory=lambda: np.full(3, np.nan))
    sigma0: float = float("nan")
    residuals: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))
    weights: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    coordinate_weights: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))
    iterations: int = 0
    converged: bool = False
    covariance: NDArray[np.float64] = field(default_factory=lambda: np.full((6, 6), np.nan))
    weighting: str = "tukey"

    @property
    def n_points(self) -> int:
        """Number of points given."""
        return int(self.weights.shape[0])

    @property
    def rvec_tvec(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """OpenCV ``(rvec, tvec)``, each shape (3,)."""
        return rvec_tvec_from_pose(self.R_world_to_cam, self.camera_center)

    @classmethod
    def failed(cls, reason: str, n_points: int = 0, weighting: str = "tukey") -> "Resection":
        """A failed result carrying ``reason``."""
        return cls(
            status="failed", reason=reason, residuals=np.full((n_points, 2), np.nan),
            weights=np.zeros(n_points), coordinate_weights=np.zeros((n_points, 2)), weighting=weighting,
        )


def project_photogrammetric(
    params: NDArray[np.float64], world_points: NDArray[np.float64], fx: float, fy: float
) -> NDArray[np.float64]:
    """Collinearity equations (seed 000 eqs. 7-8) with focal lengths in pixels.

    Parameters
    ----------
    params : ndarray, shape (6,)
        ``(X_S, Y_S, Z_S, phi, omega, kappa)``, metres and radians.
    world_points : ndarray, shape (N, 3)
    fx, fy : float
        Pixels.

    Returns
    -------
    xy : ndarray, shape (N, 2)
        Photogrammetric image coordinates in pixels (x right, y up, from the principal point).
    """
    M = matrix_from_angles_pok(params[3:])
    q = (world_points - params[:3]) @ M
    return np.column_stack([-fx * q[:, 0] / q[:, 2], -fy * q[:, 1] / q[:, 2]])


def collinearity_jacobian(
    params: NDArray[np.float64], world_points: NDArray[np.float64], fx: float, fy: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Computed image coordinates and their Jacobian (seed 000 eqs. 10-12, derived anew).

    Parameters
    ----------
    params : ndarray, shape (6,)
    world_points : ndarray, shape (N, 3)
    fx, fy : float

    Returns
    -------
    xy : ndarray, shape (N, 2)
        Computed image coordinates (pixels, photogrammetric frame).
    J : ndarray, shape (N, 2, 6)
        ``d xy / d params``.
    Zbar : ndarray, shape (N,)
        Depth coordinate; negative for points in front of the camera.
    """
    MdM = matrix_and_derivatives_pok(params[3:])  # [M, dM/dphi, dM/domega, dM/dkappa]
    d = world_points - params[:3]
    n = len(d)
    # Q[:, 3 m + c] = sum_j d_j MdM[m][j, c]: q = M^T (P - S) (m = 0) and dq/d angle_k (m = k + 1)
    Q = d @ MdM.transpose(1, 0, 2).reshape(3, 12)
    M = MdM[0]
    Zb = Q[:, 2]
    inv_z = 1.0 / Zb
    u0 = Q[:, 0] * inv_z  # Xbar / Zbar
    u1 = Q[:, 1] * inv_z  # Ybar / Zbar
    xy = np.empty((n, 2))
    xy[:, 0] = -fx * u0
    xy[:, 1] = -fy * u1
    # x = -fx Xbar/Zbar: dx = -fx / Zbar (dXbar - (Xbar/Zbar) dZbar); dq/dS = -M^T, dq/d angle_k = Q_k
    gx = (-fx * inv_z)[:, None]
    gy = (-fy * inv_z)[:, None]
    J = np.empty((n, 2, 6))
    J[:, 0, :3] = gx * (u0[:, None] * M[:, 2] - M[:, 0])
    J[:, 1, :3] = gy * (u1[:, None] * M[:, 2] - M[:, 1])
    dZ = Q[:, 5::3]
    J[:, 0, 3:] = gx * (Q[:, 3::3] - u0[:, None] * dZ)
    J[:, 1, 3:] = gy * (Q[:, 4::3] - u1[:, None] * dZ)
    return xy, J, Zb


def _validate(world_points: ArrayLike, image_points: ArrayLike):
    P = np.asarray(world_points, dtype=float)
    uv = np.asarray(image_points, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"world_points must have shape (N, 3), got {P.shape}")
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise ValueError(f"image_points must have shape (N, 2), got {uv.shape}")
    if P.shape[0] != uv.shape[0]:
        raise ValueError(f"world_points has {P.shape[0]} points but image_points has {uv.shape[0]}")
    return P, uv


def _spread(points: NDArray[np.float64]) -> NDArray[np.float64]:
    """Singular values of the centred points (N, 2) or (N, 3), descending."""
    if compiled_kernels():
        from indoorpose.solvers._resection_core import spread

        return spread(np.ascontiguousarray(points, dtype=float))
    d = np.asarray(points, float) - np.mean(points, axis=0)
    return np.sqrt(np.maximum(np.linalg.eigvalsh(d.T @ d)[::-1], 0.0))


def _degenerate_reason(P: NDArray[np.float64], xn: NDArray[np.float64], s: NDArray[np.float64] | None = None) -> str:
    """Why these points cannot fix a pose ("" when they can); ``s``: :func:`_spread` of ``P`` if known."""
    n = P.shape[0]
    if n < 4:
        return f"too few points: {n} (need at least 4)"
    if not (np.isfinite(P).all() and np.isfinite(xn).all()):
        return "non-finite coordinates in the input"
    s = _spread(P) if s is None else s
    if s[0] < 1e-9:
        return "degenerate geometry: all world points coincide"
    if s[1] < 1e-6 * s[0]:
        return "degenerate geometry: world points are collinear"
    si = _spread(xn)
    # spread across the best-fit line below 1e-3 of the spread along it (1 px over 1000 px)
    if si[0] < 1e-12 or si[1] < 1e-3 * si[0]:
        return "degenerate geometry: image points are (nearly) collinear"
    return ""


def _start_pnp(P: NDArray[np.float64], xn: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Closed-form start values: SQPNP, checked against EPnP (and AP3P for 4 points).

    SQPNP alone occasionally returns a wrong minimum for 4-6 points (seen in the property
    tests); there, and whenever SQPNP puts points behind the camera, the candidate with the
    smallest reprojection error that keeps the points in front of the camera is used.
    """
    obj = np.ascontiguousarray(P.reshape(-1, 1, 3))
    img = np.ascontiguousarray(xn.reshape(-1, 1, 2))
    flags = [cv2.SOLVEPNP_SQPNP, cv2.SOLVEPNP_EPNP]
    if len(P) == 4:
        flags.append(cv2.SOLVEPNP_AP3P)
    best, best_err = None, np.inf
    for flag in flags:
        try:
            ok, rvec, tvec = cv2.solvePnP(obj, img, _EYE3, None, flags=flag)
        except cv2.error:
            continue
        if not ok or not (np.isfinite(rvec).all() and np.isfinite(tvec).all()):
            continue
        R, _ = cv2.Rodrigues(rvec)
        Xc = P @ R.T + tvec.reshape(3)
        if np.count_nonzero(Xc[:, 2] > 0) < (len(P) + 1) // 2:
            continue
        err = float(np.sum((Xc[:, :2] / Xc[:, 2:3] - xn) ** 2))
        if flag == cv2.SOLVEPNP_SQPNP and len(P) > 6:
            best_err = err
            S = -R.T @ tvec.reshape(3)
            best = np.concatenate([S, angles_from_matrix_pok((R_CV_FROM_PHOTO @ R).T)])
            break
        if err < best_err:
            S = -R.T @ tvec.reshape(3)
            M = (R_CV_FROM_PHOTO @ R).T
            best, best_err = np.concatenate([S, angles_from_matrix_pok(M)]), err
    return best


def _weak(solution: "_Solution", P: NDArray[np.float64], cfg: ResectionConfig) -> bool:
    """True when the solution's position spread exceeds ``cfg.weak_geometry_ratio`` of its distance."""
    cost, params, w, J = solution.cost, solution.params, solution.weights, solution.jacobian
    A = J.reshape(-1, 6)
    N = A.T @ (A * w.reshape(-1)[:, None])
    try:
        cov = cost * np.linalg.inv(N)  # a-posteriori only: this decides extra work, not what is reported
    except np.linalg.LinAlgError:
        return True
    spread = float(np.sqrt(max(np.trace(cov[:3, :3]), 0.0)))
    return spread > cfg.weak_geometry_ratio * float(np.linalg.norm(P.mean(axis=0) - params[:3]))


def _lmeds_start(P, xn, obs, fx, fy, params0, n_subsets: int = 24):
    """Least-median-of-squares start: SQPNP on subsets, keep the pose with the smallest median residual.

    Subsets are drawn with a fixed seed, so results stay reproducible.
    """
    n = len(P)
    k = min(max(6, n // 2), n - 1)
    if k < 4:
        return params0

    def med(params):
        r = obs - project_photogrammetric(params, P, fx, fy)
        return float(np.median(sq_norms(r)))

    best, best_med = params0, med(params0)
    rng = np.random.default_rng(12345)
    for _ in range(n_subsets):
        sel = rng.choice(n, k, replace=False)
        if _degenerate_reason(P[sel], xn[sel]):
            continue
        cand = _start_pnp(P[sel], xn[sel])
        if cand is None:
            continue
        q = (P - cand[:3]) @ matrix_from_angles_pok(cand[3:])
        if np.count_nonzero(q[:, 2] < 0) < (n + 1) // 2:
            continue
        m = med(cand)
        if m < best_med:
            best, best_med = cand, m
    return best


def _coplanar(P: NDArray[np.float64], s: NDArray[np.float64] | None = None) -> bool:
    s = _spread(P) if s is None else s
    return bool(s[2] < 1e-6 * s[0])


def _ippe_starts(P: NDArray[np.float64], xn: NDArray[np.float64], first: NDArray[np.float64]) -> list:
    """The poses of IPPE (Collins and Bartoli) for coplanar points, as start parameters.

    A pose whose reprojection error is over 10x the best one's is dropped (no real
    ambiguity), and so is a pose within 1 % of the distance from ``first`` (the same minimum).
    """
    try:
        n, rvecs, tvecs, errs = cv2.solvePnPGeneric(
            np.ascontiguousarray(P.reshape(-1, 1, 3)), np.ascontiguousarray(xn.reshape(-1, 1, 2)),
            np.eye(3), None, flags=cv2.SOLVEPNP_IPPE)
    except cv2.error:
        return []
    errs = np.asarray(errs, float).ravel()[:n] if errs is not None else np.zeros(n)
    best = float(np.min(errs)) if n else 0.0
    dist = float(np.linalg.norm(P.mean(axis=0) - first[:3]))
    out = []
    for rvec, tvec, err in zip(rvecs[:n], tvecs[:n], errs):
        if err > 10.0 * best + 1e-12:
            continue
        R, _ = cv2.Rodrigues(rvec)
        S = -R.T @ np.asarray(tvec).reshape(3)
        if np.linalg.norm(S - first[:3]) < 0.01 * dist:
            continue
        out.append(np.concatenate([S, angles_from_matrix_pok((R_CV_FROM_PHOTO @ R).T)]))
    return out


def _tukey_weights(r: NDArray[np.float64], cfg: ResectionConfig) -> NDArray[np.float64]:
    """:func:`indoorpose.solvers.irls.tukey_weights` with the settings of ``cfg``."""
    return tukey_weights(r, cfg.tukey_c, cfg.weight_per, cfg.min_scale_px)


def _irls_settings(cfg: ResectionConfig, tukey: bool) -> IRLSSettings:
    """The IRLS settings of ``cfg`` for the parameters ``(X_S, Y_S, Z_S, phi, omega, kappa)``."""
    return IRLSSettings.from_config(cfg, tukey, (cfg.tol_position_m,) * 3 + (cfg.tol_angle_rad,) * 3)


def _adjust(params, P, obs, fx, fy, cfg: ResectionConfig, tukey: bool):
    """Gauss-Newton (unit weight) or Tukey IRLS with step halving: :func:`indoorpose.solvers.irls.irls` on the
    collinearity model (the reference the compiled loop is checked against).

    Returns ``(params, weights, iterations, converged, reason)``; weights (n,) per point, or
    (n, 2) with ``cfg.weight_per == "coordinate"``.
    """
    out = _irls_collinearity(params, P, obs, fx, fy, cfg, tukey)
    return out.params, out.weights, out.iterations, out.converged, out.reason


def _irls_collinearity(params, P, obs, fx, fy, cfg: ResectionConfig, tukey: bool) -> IRLSOutcome:
    """:func:`indoorpose.solvers.irls.irls` on the collinearity model; its ``model`` is ``(xy, J, Zbar)``."""

    def model(p):
        xy, J, Zb = collinearity_jacobian(p, P, fx, fy)
        return obs - xy, J, (xy, J, Zb)

    return irls(model, lambda p, step: p + step, np.asarray(params, float), _irls_settings(cfg, tukey))


def _run_adjust(params, P, obs, fx, fy, cfg: ResectionConfig, tukey: bool):
    """The adjustment the settings call for: compiled with per-point weights when the process runs compiled kernels
    (:mod:`indoorpose.kernels`), else (and per coordinate) the NumPy loop of :func:`_adjust`.

    Returns ``(params, weights (n, 2), iterations, converged, reason, (xy, J, Zbar))``.
    """
    if (tukey and cfg.weight_per == "coordinate") or cfg.iterations == "printed" or not compiled_kernels():
        out = _irls_collinearity(params, P, obs, fx, fy, cfg, tukey)
        w = out.weights if out.weights.ndim == 2 else np.repeat(out.weights[:, None], 2, axis=1)
        return out.params, w, out.iterations, out.converged, out.reason, out.model
    sol, w, its, converged, reason, model = _adjust_compiled(params, P, obs, fx, fy, cfg, tukey)
    return sol, np.repeat(w[:, None], 2, axis=1), its, converged, reason, model


def _adjust_compiled(params, P, obs, fx, fy, cfg: ResectionConfig, tukey: bool):
    """:func:`_adjust`, run by the compiled loop of :mod:`indoorpose.solvers._resection_core`.

    Returns what :func:`_adjust` returns and ``(xy, J, Zbar)`` of :func:`collinearity_jacobian`
    at the returned parameters.
    """
    from indoorpose.solvers import _resection_core as core

    sol, w, its, status, xy, J, Zb = core.irls(
        np.asarray(params, float), P, obs, float(fx), float(fy), bool(tukey), float(cfg.tukey_c),
        float(cfg.min_scale_px), float(cfg.tol_position_m), float(cfg.tol_angle_rad), int(cfg.max_iterations),
        int(cfg.max_reweightings))
    model = (xy, J, Zb)
    if status == core.CONVERGED:
        return sol, w, its, True, "", model
    if status == core.TOO_FEW_INLIERS:
        reason = f"too few inliers: {int(np.count_nonzero(w))} points keep a non-zero Tukey weight"
    elif status == core.HALVING_FAILED:
        reason = "step halving failed"
    else:
        reason = f"no convergence after {its} iterations"
    return sol, w, its, False, reason, model


def _params_from_pose(R_world_to_cam: ArrayLike, camera_center: ArrayLike) -> NDArray[np.float64]:
    """``(X_S, Y_S, Z_S, phi, omega, kappa)`` of an OpenCV pose."""
    R = np.asarray(R_world_to_cam, dtype=float).reshape(3, 3)
    S = np.asarray(camera_center, dtype=float).reshape(3)
    return np.concatenate([S, angles_from_matrix_pok((R_CV_FROM_PHOTO @ R).T)])


#: photogrammetric image coordinates (y up) to OpenCV's (y down), and back
_FLIP_Y = np.array([1.0, -1.0])
_FLIP_Y.flags.writeable = False

#: the camera matrix of normalized image coordinates (the closed-form starts)
_EYE3 = np.eye(3)
_EYE3.flags.writeable = False

#: points farther than this from the world origin are solved in a frame centred on them, metres
LOCAL_FRAME_BEYOND_M = 1e4


def _local_origin(P: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """A whole-metre origin near the points when they are far from the world origin, else None."""
    if P.size == 0 or not np.abs(P).max() > LOCAL_FRAME_BEYOND_M or not np.isfinite(P).all():
        return None
    return np.round(np.median(P, axis=0))


def resect(
    world_points: ArrayLike,
    image_points: ArrayLike,
    camera: Camera,
    *,
    weighting: Weighting | None = None,
    tukey_c: float | None = None,
    config: ResectionConfig | None = None,
    initial_pose: tuple[ArrayLike, ArrayLike] | None = None,
) -> Resection:
    """Space resection: the camera pose from points with known world coordinates.

    Parameters
    ----------
    world_points : array_like, shape (N, 3)
        Metres, world frame.
    image_points : array_like, shape (N, 2)
        Pixels as detected (distorted; OpenCV convention). They are undistorted with
        ``camera`` before the adjustment.
    camera : Camera
    weighting : {"tukey", "unit"}, optional
        When given, overrides ``config.weighting`` (default: the config's, Tukey).
    tukey_c : float, optional
        When given, overrides ``config.tukey_c`` (default: the config's, 8).
    config : ResectionConfig, optional
        The settings; the single source of ``weighting`` and ``tukey_c`` when the keywords are not given.
    initial_pose : (R_world_to_cam, camera_center), optional
        Start values, shapes (3, 3) and (3,) (e.g. the pose predicted from the last frames).
        The adjustment starts there; the closed-form start (``config.start``) is used as well
        only when the result from it does not converge in front of the camera with a median
        residual under ``config.warm_start_accept_px``. The better of the two is kept.

    Returns
    -------
    Resection
        ``status == "failed"`` with a reason for fewer than 4 points, collinear points,
        non-convergence, points behind the camera or too few inliers. Never raises for bad
        geometry; raises ``ValueError`` only for arrays of the wrong shape or bad settings.
    """
    cfg = _settings(config, weighting, tukey_c)
    P, uv = _validate(world_points, image_points)
    origin = _local_origin(P)
    if origin is not None:
        # far from the origin (UTM, a building's survey grid) the adjustment's position tolerance is
        # below double precision: solve in a frame centred on the points, then shift back
        if initial_pose is not None:
            initial_pose = (initial_pose[0], np.asarray(initial_pose[1], float) - origin)
        res = resect(P - origin, uv, camera, config=cfg, initial_pose=initial_pose)
        return replace(res, camera_center=res.camera_center + origin) if res.ok else res
    n = P.shape[0]
    fail = lambda reason: Resection.failed(reason, n, cfg.weighting)  # noqa: E731
    if n < 4:
        return fail(f"too few points: {n} (need at least 4)")
    if not (np.isfinite(P).all() and np.isfinite(uv).all()):
        return fail("non-finite coordinates in the input")
    warm = None
    if initial_pose is not None:
        warm = _params_from_pose(*initial_pose)
        if not np.all(np.isfinite(warm)):
            raise ValueError("initial_pose must be finite")
    xn = camera.undistort_points(uv, normalized=True)
    spread = _spread(P)
    reason = _degenerate_reason(P, xn, spread)
    if reason:
        return fail(reason)
    fx, fy = camera.fx, camera.fy
    # photogrammetric observations: x = fx * X/Z, y = -fy * Y/Z (OpenCV camera frame)
    obs = xn * np.array([fx, -fy])
    solutions, iterations, why = _solutions(P, xn, obs, fx, fy, cfg, warm, spread)
    if not solutions:
        return fail(why or f"no convergence after {iterations} iterations")
    solutions.sort(key=lambda s: s.cost)
    best = solutions[0]
    warnings = _ambiguity_warnings(solutions, cfg)
    precision = _precision(P, obs, best, cfg)
    if isinstance(precision, str):
        return fail(precision)
    sigma0, covariance, weak = precision
    v = obs - best.model_xy
    R = R_CV_FROM_PHOTO @ matrix_from_angles_pok(best.params[3:]).T
    return Resection(
        status="ok", camera_center=best.params[:3].copy(), R_world_to_cam=R,
        angles_phi_omega_kappa=best.params[3:].copy(), sigma0=sigma0,
        residuals=v * _FLIP_Y, weights=best.weights.mean(axis=1),
        coordinate_weights=best.weights, iterations=iterations,
        converged=True, covariance=covariance, weighting=cfg.weighting, warnings=warnings + weak,
    )


def _settings(config: ResectionConfig | None, weighting: Weighting | None, tukey_c: float | None) -> ResectionConfig:
    """The config with the keywords given to :func:`resect` applied, validated."""
    cfg = config or _DEFAULT_CONFIG
    if weighting is not None and weighting != cfg.weighting:
        cfg = replace(cfg, weighting=weighting)
    if tukey_c is not None and tukey_c != cfg.tukey_c:
        cfg = replace(cfg, tukey_c=float(tukey_c))
    if cfg.weighting not in ("unit", "tukey"):
        raise ValueError(f"weighting must be 'unit' or 'tukey', got {cfg.weighting!r}")
    if not cfg.tukey_c > 0:
        raise ValueError(f"tukey_c must be positive, got {cfg.tukey_c}")
    if cfg.weight_per not in ("point", "coordinate"):
        raise ValueError(f"weight_per must be 'point' or 'coordinate', got {cfg.weight_per!r}")
    if cfg.start not in ("pnp", "centroid"):
        raise ValueError(f"start must be 'pnp' or 'centroid', got {cfg.start!r}")
    if cfg.iterations not in ("ours", "printed"):
        raise ValueError(f"iterations must be 'ours' or 'printed', got {cfg.iterations!r}")
    return cfg


@dataclass
class _Solution:
    """One converged adjustment: cost per degree of freedom, parameters (X, Y, Z, phi, omega, kappa), weights (N, 2),
    median residual (px), Jacobian and model observations at the solution."""

    cost: float
    params: NDArray[np.float64]
    weights: NDArray[np.float64]
    median_px: float
    jacobian: NDArray[np.float64]
    model_xy: NDArray[np.float64]


def _solutions(P, xn, obs, fx: float, fy: float, cfg: ResectionConfig, warm, spread):
    """Adjust from every start the settings call for: the warm start, the closed form (or eq. 9), IPPE's two.

    Returns
    -------
    solutions : list of _Solution
        The distinct converged solutions in front of the camera (none when no start can be made).
    iterations : int
    why : str
        Why there is no solution: no start could be made, or the first reason a start failed.
    """
    n = len(P)
    tukey = cfg.weighting == "tukey"
    solutions: list[_Solution] = []
    iterations, why = 0, ""

    def attempt(start) -> None:
        nonlocal iterations, why
        sol, w, its, converged, reason, (xy_s, J_s, Zb_s) = _run_adjust(start, P, obs, fx, fy, cfg, tukey)
        iterations += its
        if not converged:
            why = why or reason
            return
        if np.count_nonzero(Zb_s < 0) < max(4, (n + 1) // 2):
            why = why or "solution puts the points behind the camera"
            return
        dof = int(np.count_nonzero(w > 0)) - 6
        r_s = obs - xy_s
        rn2 = sq_norms(r_s)
        cost = float(np.sum(w * r_s * r_s)) / max(dof, 1)
        if not any(np.linalg.norm(sol[:3] - o.params[:3]) < 1e-6 * (1 + np.linalg.norm(sol[:3])) for o in solutions):
            solutions.append(_Solution(cost, sol, w, math.sqrt(median(rn2)), J_s, xy_s))

    params = warm
    if warm is not None:
        attempt(warm)
    if not solutions or solutions[0].median_px > cfg.warm_start_accept_px:
        if cfg.start == "pnp":
            params = _start_pnp(P, xn)
            if params is None:
                if not solutions:
                    return [], iterations, "no closed-form start: solvePnP failed on these points"
                params = warm
            elif tukey and n <= cfg.lmeds_max_points:
                # only when the closed-form start shows a suspect point (a residual over 5x the median)
                r0 = np.sqrt(sq_norms(obs - project_photogrammetric(params, P, fx, fy)))
                if r0.max() > 5.0 * max(median(r0), 1e-9):
                    params = _lmeds_start(P, xn, obs, fx, fy, params)
        else:
            c = P.mean(axis=0)
            # seed 000 eq. 9: X_S0, Y_S0 = centroid, Z_S0 = H, angles 0
            params = np.array([c[0], c[1], c[2] + cfg.start_height, 0.0, 0.0, 0.0])
        if params is not warm:
            attempt(params)
    if (cfg.start == "pnp" or warm is not None) and _coplanar(P, spread) and (
            n <= 8 or not solutions or _weak(min(solutions, key=lambda s: s.cost), P, cfg)):
        # a planar target has a two-fold pose ambiguity (IPPE gives both poses); where the
        # geometry is weak or the target small, adjust from each and keep the better
        for start in _ippe_starts(P, xn, params):
            attempt(start)
    return solutions, iterations, why


def _ambiguity_warnings(solutions: list[_Solution], cfg: ResectionConfig) -> list[str]:
    """A warning when the second-best pose (sorted) fits nearly as well as the best and lies elsewhere."""
    if len(solutions) < 2:
        return []
    c0, c1 = solutions[0].cost, solutions[1].cost
    gap = float(np.linalg.norm(solutions[1].params[:3] - solutions[0].params[:3]))
    ratio = c1 / c0 if c0 > 0 else np.inf
    if ratio < cfg.ambiguity_ratio and gap > 1e-3:
        return [f"planar pose ambiguity: a second pose {gap:.3f} m away fits nearly as well "
                f"(cost ratio {ratio:.2f} < {cfg.ambiguity_ratio:g}); add markers off this plane or nearer"]
    return []


def covariance_sigma(sigma0: float, dof: int, sigma_prior_px: float, prior_dof: float,
                     covariance_scale: float) -> float:
    """``k s`` (px), the factor of ``(A^T P A)^-1`` in a pose covariance (resection and rig resection alike).

    The a-posteriori ``sigma0`` is pooled with the a-priori ``sigma_prior_px``: with few redundant observations (a
    single marker leaves 2 degrees of freedom) the residuals say little about the errors; ``k`` =
    ``covariance_scale`` (see :class:`ResectionConfig`). NaN without redundancy (``dof <= 0``).
    """
    if dof <= 0:
        return float("nan")
    # s^2 = (dof sigma0^2 + nu0 sigma_prior^2) / (dof + nu0)
    s2 = (dof * sigma0**2 + prior_dof * sigma_prior_px**2) / (dof + prior_dof)
    return float(covariance_scale * np.sqrt(s2))


def image_scale_covariance(N_inv: NDArray[np.float64], A: NDArray[np.float64], weights: NDArray[np.float64],
                           obs: NDArray[np.float64], sigma_rel: float) -> NDArray[np.float64]:
    """The pose covariance (6, 6) of an error common to the whole image scale, ``obs -> (1 + e) obs`` with
    ``e ~ N(0, sigma_rel^2)`` (see :class:`ResectionConfig`): ``sigma_rel^2 q q^T``, ``q = N^-1 A^T P obs``.

    Parameters
    ----------
    N_inv : ndarray, shape (6, 6)
        ``(A^T P A)^-1``.
    A : ndarray, shape (2 n, 6)
    weights : ndarray, shape (2 n,)
        ``P``'s diagonal.
    obs : ndarray, shape (2 n,)
        The observations, pixels from the principal point.
    sigma_rel : float
    """
    if not sigma_rel:
        return np.zeros((6, 6))
    # q = N^-1 A^T P x: the parameters' response to a unit change of the image scale
    q = N_inv @ (A.T @ (weights * obs))
    return sigma_rel**2 * np.outer(q, q)


def _precision(P, obs, best: _Solution, cfg: ResectionConfig):
    """sigma0 (px), the covariance (6, 6) and a weak-geometry warning of a solution; a reason string when singular.

    ``covariance = (k s)^2 (A^T P A)^-1 + sigma_scale^2 q q^T``, ``s^2 = (dof sigma0^2 + nu0 sigma_prior^2) /
    (dof + nu0)``.
    """
    params, w = best.params, best.weights
    v = obs - best.model_xy
    Pw = w.reshape(-1)
    J = best.jacobian
    if compiled_kernels() and np.array_equal(w[:, 0], w[:, 1]):
        from indoorpose.solvers._resection_core import normal_matrix

        N = normal_matrix(J, w[:, 0])
    else:
        N = (J.reshape(-1, 6).T * Pw) @ J.reshape(-1, 6)
    ev = np.linalg.eigvalsh(N)
    if not (np.isfinite(ev).all() and ev[0] > 1e-15 * ev[-1]):
        return "degenerate geometry: normal matrix is singular"
    dof = int(np.count_nonzero(w > 0)) - 6
    sigma0 = float(np.sqrt(np.sum(Pw * v.reshape(-1) ** 2) / dof)) if dof > 0 else float("nan")
    k_s = covariance_sigma(sigma0, dof, cfg.sigma_prior_px, cfg.prior_dof, cfg.covariance_scale)
    if dof > 0:
        Ni = np.linalg.inv(N)
        # C = (k s)^2 (A^T P A)^-1 + sigma_scale^2 q q^T
        covariance = k_s**2 * Ni + image_scale_covariance(Ni, J.reshape(-1, 6), Pw, obs.reshape(-1),
                                                          cfg.scale_sigma_rel)
    else:
        covariance = np.full((6, 6), np.nan)
    warnings = weak_geometry_warnings(covariance[:3, :3], params[:3], P, cfg.weak_geometry_ratio) if dof > 0 else []
    return sigma0, covariance, warnings


def weak_geometry_warnings(position_covariance: NDArray[np.float64], center: NDArray[np.float64],
                           points: NDArray[np.float64], ratio: float) -> list[str]:
    """A warning when the position's standard deviation (root of the covariance's trace, metres) exceeds
    ``ratio`` of the distance from ``center`` (3,) to the mean of ``points`` (n, 3); else none."""
    spread = float(np.sqrt(max(float(np.trace(position_covariance)), 0.0)))
    distance = float(np.linalg.norm(points.mean(axis=0) - center))
    if spread > ratio * distance:
        return [f"weak geometry: position standard deviation {spread:.3f} m is over "
                f"{100 * ratio:g}% of the {distance:.2f} m distance to the points"]
    return []
