"""Joint resection of a rigid multi-camera rig: one pose for all cameras' observations.

Unknowns: the rig's rotation ``R_world_to_rig`` and its centre ``C`` in the world. Camera ``k`` has
fixed extrinsics (``R_rig_to_cam_k``, centre ``c_k`` in the rig frame), so a world point ``X``
is seen at ``x_k = R_rig_to_cam_k (R_world_to_rig (X - C) - c_k)`` and projects to
``(fx x/z, fy y/z)`` (ideal pixels, undistorted first). Gauss-Newton on the rotation's left
perturbation ``R <- exp([d]x) R`` with the Jacobian

    dq/dd = -[q]x,  dq/dC = -R_world_to_rig     (q = R_world_to_rig (X - C))
    dx_k = R_rig_to_cam_k dq

and unit weights or Tukey IRLS (seed 000 [CodingImages2020] eqs. 23-27: ``c x MAD`` over point residual lengths),
as :func:`indoorpose.solvers.resect` does for one camera.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from indoorpose.geometry import skew
from indoorpose.solvers.resection import covariance_sigma, image_scale_covariance
from indoorpose.solvers.result import Result
from indoorpose.solvers.robust import tukey_weight

__all__ = ["RigView", "RigResection", "resect_rig_normalized"]


@dataclass(frozen=True)
class RigView:
    """One camera's observations for the joint resection.

    Attributes
    ----------
    R_rig_to_cam : ndarray, shape (3, 3)
    center_rig : ndarray, shape (3,)
        Camera centre in the rig frame, metres.
    fx, fy : float
        Focal lengths, pixels (residuals are scaled by them).
    world_points : ndarray, shape (N, 3)
    normalized_points : ndarray, shape (N, 2)
        Undistorted normalized image coordinates ``(x/z, y/z)``.
    """

    R_rig_to_cam: NDArray[np.float64]
    center_rig: NDArray[np.float64]
    fx: float
    fy: float
    world_points: NDArray[np.float64]
    normalized_points: NDArray[np.float64]


@dataclass(kw_only=True)
class RigResection(Result):
    """Result of a joint rig resection (status, reason and warnings as every :class:`Result`).

    Attributes
    ----------
    rig_center : ndarray, shape (3,)
        World metres.
    R_world_to_rig : ndarray, shape (3, 3)
    covariance : ndarray, shape (6, 6)
        Over ``(rig_center (m), d_rotation (rad, left perturbation))``: the position first, as every result.
    sigma0 : float
        Pixels.
    residuals : list of ndarray, shape (N_k, 2)
        Per camera, ideal pixels.
    weights : list of ndarray, shape (N_k,)
    iterations : int
    warnings : list of str
    """

    rig_center: NDArray[np.float64] = field(default_factory=lambda: np.full(3, np.nan))
    R_world_to_rig: NDArray[np.float64] = field(default_factory=lambda: np.full((3, 3), np.nan))
    covariance: NDArray[np.float64] = field(default_factory=lambda: np.full((6, 6), np.nan))
    sigma0: float = float("nan")
    residuals: list = field(default_factory=list)
    weights: list = field(default_factory=list)
    iterations: int = 0


def _residuals_jacobian(R: NDArray[np.float64], C: NDArray[np.float64], views: list[RigView]):
    """Stacked residuals (observed - computed, pixels) (M, 2), Jacobian (M, 2, 6), depths (M,)."""
    rs, Js, zs = [], [], []
    for v in views:
        q = (v.world_points - C) @ R.T
        xc = (q - v.center_rig) @ v.R_rig_to_cam.T
        z = xc[:, 2]
        u = xc[:, :2] / z[:, None]
        f = np.array([v.fx, v.fy])
        rs.append((v.normalized_points - u) * f)
        # d q / d(d, C) = [-[q]x, -R]
        G = np.concatenate([-skew(q), np.broadcast_to(-R, (len(q), 3, 3))], axis=2)
        Gc = v.R_rig_to_cam @ G  # (N, 3, 6)
        D = np.zeros((len(q), 2, 3))
        D[:, 0, 0] = D[:, 1, 1] = 1.0 / z
        D[:, :, 2] = -u / z[:, None]
        Js.append((D @ Gc) * f[None, :, None])
        zs.append(z)
    return np.concatenate(rs), np.concatenate(Js), np.concatenate(zs)


def resect_rig_normalized(
    views: list[RigView],
    R0: NDArray[np.float64],
    C0: NDArray[np.float64],
    *,
    weighting: Literal["unit", "tukey"] = "tukey",
    tukey_c: float = 8.0,
    min_scale_px: float = 0.5,
    sigma_prior_px: float = 0.03,
    prior_dof: float = 4.0,
    covariance_scale: float = 0.9,
    scale_sigma_rel: float = 5e-5,
    max_iterations: int = 60,
) -> RigResection:
    """Gauss-Newton / Tukey IRLS from a start pose.

    Parameters
    ----------
    views : list of RigView
        Cameras with at least one observation between them; at least 4 points in total.
    R0 : ndarray, shape (3, 3)
        Start ``R_world_to_rig``.
    C0 : ndarray, shape (3,)
        Start rig centre, world metres.
    weighting : {"unit", "tukey"}
    tukey_c : float
        Seed 000's c (6-12).
    min_scale_px : float
        Floor of ``c x MAD``.
    sigma_prior_px, prior_dof, covariance_scale, scale_sigma_rel : float
        The covariance model, as :class:`indoorpose.solvers.ResectionConfig`'s
        (:func:`~indoorpose.solvers.resection.covariance_sigma`,
        :func:`~indoorpose.solvers.resection.image_scale_covariance`, each camera's scale error taken as one).
    max_iterations : int

    Returns
    -------
    RigResection
    """
    n = sum(len(v.world_points) for v in views)
    if n < 4:
        return RigResection(status="failed", reason=f"too few points: {n} over all cameras (need at least 4)")
    R, C = R0.copy(), np.asarray(C0, float).copy()
    w = np.ones(n)
    r, J, z = _residuals_jacobian(R, C, views)
    it = 0
    converged = False
    for it in range(1, max_iterations + 1):
        rn = np.linalg.norm(r, axis=1)
        if weighting == "tukey" and it > 1:
            scale = max(tukey_c * float(np.median(rn)), min_scale_px)
            w = tukey_weight(rn / scale) if it < max_iterations // 2 else w
            if np.count_nonzero(w) < 4:
                return RigResection(status="failed",
                                    reason=f"too few inliers: {np.count_nonzero(w)} points keep a weight")
        A = J.reshape(-1, 6)
        Pw = np.repeat(w, 2)
        N = A.T @ (A * Pw[:, None])
        g = A.T @ (Pw * r.reshape(-1))
        try:
            step = np.linalg.solve(N, g)
        except np.linalg.LinAlgError:
            return RigResection(status="failed", reason="degenerate geometry: the normal matrix is singular")
        cost = float(w @ (rn * rn))
        t = 1.0
        while True:
            Rt = Rotation.from_rotvec(t * step[:3]).as_matrix() @ R
            Ct = C + t * step[3:]
            rt, Jt, zt = _residuals_jacobian(Rt, Ct, views)
            ct = float(w @ np.sum(rt * rt, axis=1))
            if np.isfinite(ct) and ct <= cost * (1 + 1e-12) + 1e-300:
                break
            t *= 0.5
            if t < 1e-6:
                break
        if t < 1e-6:
            converged = True
            break
        R, C, r, J, z = Rt, Ct, rt, Jt, zt
        if np.linalg.norm(t * step[3:]) < 1e-9 and np.linalg.norm(t * step[:3]) < 1e-10 and (
                weighting == "unit" or it > 3):
            converged = True
            break
    if not converged:
        return RigResection(status="failed", reason=f"no convergence after {it} iterations", iterations=it)
    if np.count_nonzero(z[w > 0] > 0) < max(4, (np.count_nonzero(w > 0) + 1) // 2):
        return RigResection(status="failed", reason="solution puts the points behind the cameras", iterations=it)
    A = J.reshape(-1, 6)
    Pw = np.repeat(w, 2)
    N = A.T @ (A * Pw[:, None])
    if not np.isfinite(np.linalg.cond(N)) or np.linalg.cond(N) > 1e15:
        return RigResection(status="failed", reason="degenerate geometry: the normal matrix is singular",
                            iterations=it)
    n_used = int(np.count_nonzero(w > 0))
    dof = 2 * n_used - 6
    sigma0 = math.sqrt(float(Pw @ r.reshape(-1) ** 2) / dof) if dof > 0 else float("nan")
    k_s = covariance_sigma(sigma0, dof, sigma_prior_px, prior_dof, covariance_scale)
    if dof > 0:
        Ni = np.linalg.inv(N)
        obs = np.concatenate([(v.normalized_points * [v.fx, v.fy]).reshape(-1) for v in views])
        cov = k_s**2 * Ni + image_scale_covariance(Ni, A, Pw, obs, scale_sigma_rel)
    else:
        cov = np.full((6, 6), np.nan)
    # the parameters are (rotation, position); results give the position first
    order = [3, 4, 5, 0, 1, 2]
    cov = cov[np.ix_(order, order)]
    splits = np.cumsum([len(v.world_points) for v in views])[:-1]
    res = [x.copy() for x in np.split(r, splits)]
    ws = [x.copy() for x in np.split(w, splits)]
    return RigResection(status="ok", rig_center=C, R_world_to_rig=R, covariance=cov, sigma0=sigma0, residuals=res,
                        weights=ws, iterations=it)
