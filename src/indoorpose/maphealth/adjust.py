"""The numerical core of the map check: camera poses without one marker, and one marker's pose adjusted from many
frames with those camera poses as uncertain priors. No I/O.

Written here because no library does this small, specific adjustment: a full bundle adjustment (GTSAM, our
``survey.bundle``) would re-estimate every camera and marker, where the question is one marker against the rest.
With the camera poses as priors that are independent per frame, marginalizing each camera pose out of its frame's
residuals is exact for the linearized model, so the adjustment has the marker's 6 parameters only and runs
vectorized over the frames.

Conventions
-----------
Pixels are *ideal* pixels (lens distortion removed, the camera matrix kept): ``u = fx X/Z + cx``, ``v = fy Y/Z + cy``
in the OpenCV camera frame, ``Y_cam = R (X - C)`` with ``R`` world -> camera. A camera pose's perturbation is
``(dC, dtheta)`` in the world frame, ROS ``PoseWithCovariance`` order: ``C' = C + dC`` and the camera-to-world
rotation turned on the left, ``R' = R exp(-[dtheta]x)``. A marker's perturbation is ``(t, w)``: ``c' = c + t``,
its marker-to-world rotation ``Q' = exp([w]x) Q``, so a point of it moves by ``t + w x (X - c)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from indoorpose.geometry import rotation_exp, skew

__all__ = ["project_ideal", "camera_jacobian", "marker_jacobian", "leave_one_out",
           "MarkerFit", "adjust_marker", "displacement_test"]


def project_ideal(K4: NDArray[np.float64], R: NDArray[np.float64], C: NDArray[np.float64],
                  X: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Ideal pixels of world points.

    Parameters
    ----------
    K4 : ndarray, shape (4,)
        ``fx, fy, cx, cy``.
    R : ndarray, shape (..., 3, 3)
        World -> camera rotations (broadcast against the points).
    C : ndarray, shape (..., 3)
        Camera centres, world metres.
    X : ndarray, shape (..., 3)
        World points, metres.

    Returns
    -------
    uv : ndarray, shape (..., 2)
    Y : ndarray, shape (..., 3)
        The points in the camera frame.
    D : ndarray, shape (..., 2, 3)
        ``d uv / d Y``.
    """
    fx, fy, cx, cy = K4
    Y = np.einsum("...ij,...j->...i", R, X - C)
    iz = 1.0 / Y[..., 2]
    x, y = Y[..., 0] * iz, Y[..., 1] * iz
    uv = np.stack([fx * x + cx, fy * y + cy], -1)
    D = np.zeros(Y.shape[:-1] + (2, 3))
    D[..., 0, 0], D[..., 0, 2] = fx * iz, -fx * x * iz
    D[..., 1, 1], D[..., 1, 2] = fy * iz, -fy * y * iz
    return uv, Y, D


def camera_jacobian(R, C, X, D) -> NDArray[np.float64]:
    """``d uv / d (dC, dtheta)``, shape (..., 2, 6), from :func:`project_ideal`'s ``D``.

    ``Y = R exp(-[dtheta]x) (X - C - dC)``: ``dY/dC = -R``, ``dY/dtheta = R [X - C]x``.
    """
    DR = D @ R
    return np.concatenate([-DR, DR @ skew(X - C)], -1)


def marker_jacobian(R, X, c, D) -> NDArray[np.float64]:
    """``d uv / d (t, w)`` of a marker's points, shape (..., 2, 6).

    ``X' = X + t + w x (X - c)``: ``dY/dt = R``, ``dY/dw = -R [X - c]x``.
    """
    DR = D @ R
    return np.concatenate([DR, -DR @ skew(X - c)], -1)


def leave_one_out(N_frame: NDArray[np.float64], g_frame: NDArray[np.float64], N_own: NDArray[np.float64],
                  g_own: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """One Gauss-Newton step from a frame's pose to the pose without one marker's observations.

    With ``J`` the camera Jacobian, ``w`` the resection's weights and ``r`` observed minus computed:

    Parameters
    ----------
    N_frame, N_own : ndarray, shape (K, 6, 6)
        ``sum w J^T J`` over all the frame's observations, and over the marker's.
    g_frame, g_own : ndarray, shape (K, 6)
        ``sum w J^T r`` over the same.

    Returns
    -------
    step : ndarray, shape (K, 6)
        ``(dC, dtheta)`` to add to the frame's pose.
    N_without : ndarray, shape (K, 6, 6)
        The information left without the marker.
    ok : ndarray of bool, shape (K,)
        The pose is determined without the marker (``N_without`` well conditioned).
    """
    N = N_frame - N_own
    # the step of the problem without the marker: (J'^T W J') delta = J'^T W r', the sums of the others
    scale = np.sqrt(np.einsum("kii->ki", N).clip(1e-300))
    Ns = N / scale[:, :, None] / scale[:, None, :]
    cond = np.linalg.cond(Ns)
    ok = np.isfinite(cond) & (cond < 1e10)
    step = np.zeros(g_frame.shape)
    if np.any(ok):
        step[ok] = np.linalg.solve(N[ok], (g_frame - g_own)[ok][..., None])[..., 0]
    return step, N, ok


@dataclass
class MarkerFit:
    """One marker's pose adjusted from many frames.

    Attributes
    ----------
    delta : ndarray, shape (6,)
        ``(t, w)``: translation (m) and rotation vector (rad) from the start pose (see the module docstring).
    covariance : ndarray, shape (6, 6)
        Of ``delta``, from the frames taken as independent (the corner noise and each camera pose's own error), plus
        a corner bias common to every frame (``corner_bias_px``: what the detector's corners are off by the same
        way in every view; a small marker's tilt hangs on fractions of a pixel of it).
    sensitivity : ndarray, shape (F_used, 6, 6)
        ``A_f = d delta / d e_f``: how an error ``e_f`` of frame f's camera pose (ROS order) moves the fit, for the
        errors that frames share (their poses come from the same other markers and the same survey errors).
    used : ndarray of bool, shape (F,)
        The frames kept (the rest disagreed with the fit beyond chance: a bad detection).
    chi2 : float
        Of the kept frames' residuals at the fit.
    dof : int
        Degrees of freedom of ``chi2``.
    """

    delta: NDArray[np.float64]
    covariance: NDArray[np.float64]
    sensitivity: NDArray[np.float64]
    used: NDArray[np.bool_]
    chi2: float
    dof: int


def adjust_marker(K4: NDArray[np.float64], R: NDArray[np.float64], C: NDArray[np.float64],
                  cam_cov: NDArray[np.float64], obs: NDArray[np.float64], center: NDArray[np.float64],
                  Q: NDArray[np.float64], model: NDArray[np.float64], sigma_px: float, *, n_params: int = 6,
                  corner_bias_px: float = 0.0, iterations: int = 6, frame_gate: float = 30.0) -> MarkerFit:
    """Adjust one marker's pose to its observations in F frames, the camera poses as uncertain priors.

    Each camera pose is marginalized out of its frame: the frame's residuals have covariance
    ``S_f = sigma_px^2 I + J_f C_f J_f^T``. Gauss-Newton over the marker's ``(t, w)``; after the first solution,
    frames whose residuals' chi-square is over ``frame_gate`` per observation pair and over 25 times the frames'
    median are dropped once (a wrong detection or corner), then the adjustment is repeated.

    Parameters
    ----------
    K4 : ndarray, shape (4,)
        ``fx, fy, cx, cy``.
    R, C : ndarray, shapes (F, 3, 3), (F, 3)
        The frames' camera poses (world -> camera, centres), computed without this marker.
    cam_cov : ndarray, shape (F, 6, 6)
        Their covariances, ROS order (world position, world rotation).
    obs : ndarray, shape (F, n, 2)
        The marker's observed ideal pixels in each frame (``n`` = 4 corners or 1 centre).
    center : ndarray, shape (3,)
        The marker's start centre, world metres.
    Q : ndarray, shape (3, 3)
        Its start marker-to-world rotation (columns right, up, normal).
    model : ndarray, shape (n, 3)
        The observed points in the marker's frame, metres.
    sigma_px : float
        Standard deviation of one observed coordinate, pixels.
    n_params : {6, 3}
        6: position and rotation; 3: position only (a centre observation).
    corner_bias_px : float
        Standard deviation of a bias of each observed coordinate common to every frame, pixels.

    Returns
    -------
    MarkerFit
    """
    F, n = obs.shape[:2]
    used = np.ones(F, bool)
    delta = np.zeros(6)
    for attempt in range(2):
        delta = np.zeros(6)
        for _ in range(iterations):
            r, G, S_inv, _, _ = _linearize(K4, R[used], C[used], cam_cov[used], obs[used], center, Q, model,
                                           sigma_px, delta)
            G = G[..., :n_params]
            GtS = G.transpose(0, 2, 1) @ S_inv
            M = (GtS @ G).sum(axis=0)
            b = (GtS @ r[..., None]).sum(axis=0)[:, 0]
            step = np.linalg.solve(M, b)
            delta[:n_params] += step
            if np.linalg.norm(step[:3]) < 1e-6 and np.linalg.norm(step[3:]) < 1e-6:  # a micrometre, a microradian
                break
        r, G, S_inv, Jc, _ = _linearize(K4, R, C, cam_cov, obs, center, Q, model, sigma_px, delta)
        chi_f = (r[:, None, :] @ S_inv @ r[..., None])[:, 0, 0]
        # a frame far beyond chance and beyond the other frames (whose misfit the outlier itself may have raised)
        keep = chi_f <= max(frame_gate * 2 * n, 25.0 * float(np.median(chi_f)))
        if attempt or keep.all() or keep.sum() < max(3, F // 2):
            break
        used = keep
    Gu, Su, Ju = G[used][..., :n_params], S_inv[used], Jc[used]
    GtS = Gu.transpose(0, 2, 1) @ Su
    Minv = np.linalg.inv((GtS @ Gu).sum(axis=0))
    # delta = M^-1 sum_f G_f^T S_f^-1 r_f: a bias b common to every frame moves it by (sum_f M^-1 G_f^T S_f^-1) b
    Bb = Minv @ GtS.sum(axis=0)
    cov = np.zeros((6, 6))
    cov[:n_params, :n_params] = Minv + corner_bias_px ** 2 * Bb @ Bb.T
    # a camera pose error e_f changes r_f by -J_f e_f
    A = np.zeros((int(used.sum()), 6, 6))
    A[:, :n_params] = Minv @ (GtS @ Ju)
    return MarkerFit(delta, cov, A, used, float(chi_f[used].sum()), int(2 * n * used.sum() - n_params))


def _points(center, Q, model, delta):
    """World points of the marker moved by ``delta``."""
    Q1 = rotation_exp(delta[3:]) @ Q
    return center + delta[:3] + model @ Q1.T, center + delta[:3]


def _linearize(K4, R, C, cam_cov, obs, center, Q, model, sigma_px, delta):
    """Residuals (F, 2n), marker Jacobians (F, 2n, 6), the inverse residual covariances (F, 2n, 2n), the camera
    Jacobians (F, 2n, 6) and ``duv/dX`` of each point (F, n, 2, 3)."""
    X, c = _points(center, Q, model, delta)
    Rb = R[:, None]
    uv, _, D = project_ideal(K4, Rb, C[:, None], X[None])
    F, n = obs.shape[:2]
    r = (obs - uv).reshape(F, 2 * n)
    G = marker_jacobian(Rb, X[None], c, D).reshape(F, 2 * n, 6)
    Jc = camera_jacobian(Rb, C[:, None], X[None], D).reshape(F, 2 * n, 6)
    # S_f = sigma^2 I + J_f C_f J_f^T: the frame's camera pose marginalized out
    S = sigma_px ** 2 * np.eye(2 * n) + Jc @ cam_cov @ Jc.transpose(0, 2, 1)
    E = D @ Rb  # duv / dX of each point, (F, n, 2, 3)
    return r, G, np.linalg.inv(S), Jc, E


def displacement_test(fit: MarkerFit, shared: NDArray[np.float64], prior: NDArray[np.float64],
                      n_params: int = 6) -> tuple[float, float]:
    """Chi-square test of "the marker is where the map says, within the map's own uncertainty".

    ``T = d^T (C_fit + C_shared + C_map)^-1 d`` with ``d`` the fitted displacement: chi-square with ``n_params``
    degrees of freedom when the marker did not move.

    Parameters
    ----------
    fit : MarkerFit
    shared : ndarray, shape (6, 6)
        What the frames' shared camera-pose errors add to the fit's covariance (the other markers' survey errors).
    prior : ndarray, shape (6, 6)
        The map's uncertainty of the marker's pose (its survey), in ``(t, w)``.
    n_params : int

    Returns
    -------
    statistic, p_value : float
    """
    from scipy.special import gammaincc  # scipy.stats costs a second to import

    k = n_params
    S = (fit.covariance + shared + prior)[:k, :k]
    d = fit.delta[:k]
    T = float(d @ np.linalg.solve(S, d))
    # the chi-square survival function: Q(k/2, T/2)
    return T, float(gammaincc(k / 2, T / 2))
