"""Joint resection of a rigid multi-camera rig: one pose for all cameras' observations.

Unknowns: the rig's rotation ``R_world_to_rig`` and its centre ``C`` in the world. Camera ``k`` has
fixed extrinsics (``R_rig_to_cam_k``, centre ``c_k`` in the rig frame), so a world point ``X``
is seen at ``x_k = R_rig_to_cam_k (R_world_to_rig (X - C) - c_k)`` and projects to
``(fx x/z, fy y/z)`` (ideal pixels, undistorted first). Gauss-Newton on the rotation's left
perturbation ``R <- exp([d]x) R`` with the Jacobian

    dq/dd = -[q]x,  dq/dC = -R_world_to_rig     (q = R_world_to_rig (X - C))
    dx_k = R_rig_to_cam_k dq

and unit weights or Tukey IRLS (seed 000 [CodingImages2020] eqs. 23-27), run by the same loop as
:func:`indoorpose.solvers.resect` for one camera (:func:`indoorpose.solvers.irls.irls`) with the same settings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from indoorpose.geometry import rotation_exp, skew
from indoorpose.solvers.irls import IRLSSettings, irls
from indoorpose.solvers.resection import (
    ResectionConfig,
    covariance_sigma,
    image_scale_covariance,
    weak_geometry_warnings,
)
from indoorpose.solvers.result import CovarianceResult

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
class RigResection(CovarianceResult):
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
        Per point (with ``weight_per="coordinate"``, the mean of its two coordinates' weights, as
        :class:`~indoorpose.solvers.Resection` gives them).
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
    config: ResectionConfig | None = None,
) -> RigResection:
    """Gauss-Newton / Tukey IRLS from a start pose, by :func:`indoorpose.solvers.irls.irls` as for one camera.

    Parameters
    ----------
    views : list of RigView
        Cameras with at least one observation between them; at least 4 points in total.
    R0 : ndarray, shape (3, 3)
        Start ``R_world_to_rig``.
    C0 : ndarray, shape (3,)
        Start rig centre, world metres.
    config : ResectionConfig, optional
        The adjustment's settings, as for one camera: ``weighting``, ``tukey_c``, ``weight_per``, ``min_scale_px``,
        ``max_iterations``, ``max_reweightings``, ``tol_position_m`` (on the centre's step) and ``tol_angle_rad``
        (on the rotation's), and the covariance model (``sigma_prior_px``, ``prior_dof``, ``covariance_scale``,
        ``scale_sigma_rel``; :func:`~indoorpose.solvers.resection.covariance_sigma`,
        :func:`~indoorpose.solvers.resection.image_scale_covariance`, each camera's scale error taken as one).
        Its start settings are the single-camera resections' that give the start (``indoorpose.localization.rig``).

    Returns
    -------
    RigResection
    """
    cfg = config or ResectionConfig()
    n = sum(len(v.world_points) for v in views)
    if n < 4:
        return RigResection(status="failed", reason=f"too few points: {n} over all cameras (need at least 4)")

    def model(pose):
        r, J, z = _residuals_jacobian(pose[0], pose[1], views)
        return r, J, (r, J, z)

    def retract(pose, step):
        # the rotation's left perturbation R <- exp([d]x) R, the centre C <- C + dC
        return rotation_exp(step[:3]) @ pose[0], pose[1] + step[3:]

    settings = IRLSSettings.from_config(cfg, cfg.weighting == "tukey",
                                        (cfg.tol_angle_rad,) * 3 + (cfg.tol_position_m,) * 3)
    out = irls(model, retract, (np.asarray(R0, float).copy(), np.asarray(C0, float).copy()), settings)
    it = out.iterations
    if not out.converged:
        return RigResection(status="failed", reason=out.reason, iterations=it)
    (R, C), (r, J, z) = out.params, out.model
    # Pw (2n,) the weight of each coordinate; w (n,) each point's (the mean of its coordinates', as resect gives)
    if out.weights.ndim == 1:
        w, Pw = out.weights, np.repeat(out.weights, 2)
    else:
        w, Pw = out.weights.mean(axis=1), out.weights.reshape(-1)
    n_used = int(np.count_nonzero(w > 0))
    if int(np.count_nonzero(z[w > 0] > 0)) < max(4, (n_used + 1) // 2):
        return RigResection(status="failed", reason="solution puts the points behind the cameras", iterations=it)
    A = J.reshape(-1, 6)
    N = A.T @ (A * Pw[:, None])
    if not np.isfinite(np.linalg.cond(N)) or np.linalg.cond(N) > 1e15:
        return RigResection(status="failed", reason="degenerate geometry: the normal matrix is singular",
                            iterations=it)
    dof = int(np.count_nonzero(Pw)) - 6
    sigma0 = math.sqrt(float(Pw @ r.reshape(-1) ** 2) / dof) if dof > 0 else float("nan")
    k_s = covariance_sigma(sigma0, dof, cfg.sigma_prior_px, cfg.prior_dof, cfg.covariance_scale)
    if dof > 0:
        Ni = np.linalg.inv(N)
        obs = np.concatenate([(v.normalized_points * [v.fx, v.fy]).reshape(-1) for v in views])
        cov = k_s**2 * Ni + image_scale_covariance(Ni, A, Pw, obs, cfg.scale_sigma_rel)
    else:
        cov = np.full((6, 6), np.nan)
    # the parameters are (rotation, position); results give the position first
    order = [3, 4, 5, 0, 1, 2]
    cov = cov[np.ix_(order, order)]
    splits = np.cumsum([len(v.world_points) for v in views])[:-1]
    res = [x.copy() for x in np.split(r, splits)]
    ws = [x.copy() for x in np.split(w, splits)]
    points = np.concatenate([v.world_points for v in views])
    warn = weak_geometry_warnings(cov[:3, :3], C, points, cfg.weak_geometry_ratio) if dof > 0 else []
    return RigResection(status="ok", rig_center=C, R_world_to_rig=R, covariance=cov, sigma0=sigma0, residuals=res,
                        weights=ws, iterations=it, warnings=warn)
