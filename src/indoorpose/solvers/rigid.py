"""The camera pose from 3D-3D correspondences: marker positions in the camera and world frames.

Seed 002 section 6.3 solves the 4 x 4 extrinsic matrix by linear least squares,
``y = A x`` with ``x`` the markers in the camera frame and ``y`` in the world frame (12
unknowns, no orthogonality constraint), and takes the camera position as ``(t_x, t_y, t_z)``.
That model is affine: when all markers lie in one plane the homogeneous 4 x N matrix of camera
points has rank 3 and the 12 parameters are not determined (the seed's conclusion: "when the
locations of Apriltags are in a same plane, it is nearly impossible to compute the 3d transfer
matrix correctly"). The proper rigid transform (Kabsch/Umeyama: SVD of the cross-covariance,
``det R = +1``) needs only three non-collinear points and is what :func:`rigid_ls` returns by
default.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from indoorpose.solvers.result import Result

__all__ = ["RigidFit", "rigid_ls", "kabsch", "affine_extrinsic_ls"]

Model = Literal["rigid", "affine12"]


@dataclass(kw_only=True)
class RigidFit(Result):
    """A camera -> world transform fitted to point pairs (status, reason and warnings as every :class:`Result`).

    Attributes
    ----------
    model : {"rigid", "affine12"}
    R_cam_to_world : ndarray, shape (3, 3)
        Rotation (``rigid``) or the general 3 x 3 block of the extrinsic matrix (``affine12``).
    camera_center : ndarray, shape (3,)
        ``t``: the camera-frame origin in world metres.
    residuals : ndarray, shape (N, 3)
        ``world - (R cam + t)``, metres.
    rms_m : float
        Root mean square residual length, metres.
    rank : int
        Rank of the centred camera-point matrix (3 for a proper 3D spread, 2 coplanar, 1 collinear).
    """

    model: str = "rigid"
    R_cam_to_world: NDArray[np.float64] = field(default_factory=lambda: np.full((3, 3), np.nan))
    camera_center: NDArray[np.float64] = field(default_factory=lambda: np.full(3, np.nan))
    residuals: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    rms_m: float = float("nan")
    rank: int = 0

    @property
    def position_covariance(self) -> NDArray[np.float64]:
        """Not estimated by the fit: NaN (3, 3) (callers derive one from the residuals)."""
        return np.full((3, 3), np.nan)

    @property
    def R_world_to_cam(self) -> NDArray[np.float64]:
        """Inverse rotation, shape (3, 3) (the transpose; meaningful for ``rigid`` only)."""
        return self.R_cam_to_world.T


def _validate_pairs(points_cam: ArrayLike, points_world: ArrayLike, weights: ArrayLike | None):
    A = np.asarray(points_cam, dtype=float)
    B = np.asarray(points_world, dtype=float)
    if A.ndim != 2 or A.shape[1] != 3:
        raise ValueError(f"points_cam must have shape (N, 3), got {A.shape}")
    if B.shape != A.shape:
        raise ValueError(f"points_world must have the shape of points_cam {A.shape}, got {B.shape}")
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise ValueError("points_cam and points_world must be finite")
    if weights is None:
        w = np.ones(len(A))
    else:
        w = np.asarray(weights, dtype=float)
        if w.shape != (len(A),):
            raise ValueError(f"weights must have shape ({len(A)},), got {w.shape}")
        if not np.all(np.isfinite(w)) or np.any(w < 0) or not np.any(w > 0):
            raise ValueError("weights must be finite, non-negative and not all zero")
    return A, B, w


def _affine_rank(P: NDArray[np.float64], tol: float = 1e-6) -> int:
    """Affine rank of a point set: 0 one point, 1 collinear, 2 coplanar, 3 spread in 3D."""
    if len(P) < 2:
        return 0
    s = np.linalg.svd(P - P.mean(axis=0), compute_uv=False)
    scale = max(float(np.max(np.abs(P - P.mean(axis=0)))), 1e-300)
    return int(np.count_nonzero(s > tol * scale * np.sqrt(len(P))))


def kabsch(
    points_cam: ArrayLike, points_world: ArrayLike, weights: ArrayLike | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Least-squares rotation and translation, ``world ~ R cam + t`` with ``det R = +1``.

    Parameters
    ----------
    points_cam, points_world : array_like, shape (N, 3)
        N >= 3 non-collinear pairs (not checked here; see :func:`rigid_ls`).
    weights : array_like, shape (N,), optional

    Returns
    -------
    R : ndarray, shape (3, 3)
    t : ndarray, shape (3,)
    """
    A, B, w = _validate_pairs(points_cam, points_world, weights)
    w = w / w.sum()
    ca, cb = w @ A, w @ B
    # cross-covariance H = sum_i w_i (a_i - ca)(b_i - cb)^T = U S V^T; R = V diag(1, 1, det(V U^T)) U^T
    H = (A - ca).T @ ((B - cb) * w[:, None])
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return R, cb - R @ ca


def affine_extrinsic_ls(
    points_cam: ArrayLike, points_world: ArrayLike, weights: ArrayLike | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
    """Seed 002 section 6.3: the 12-parameter extrinsic matrix by linear least squares.

    ``min_A |y^T - x^T A^T|^2`` with ``x`` = (X, Y, Z, 1) camera points and ``y`` = (x, y, z) world points.

    Parameters
    ----------
    points_cam, points_world : array_like, shape (N, 3)
    weights : array_like, shape (N,), optional

    Returns
    -------
    M : ndarray, shape (3, 3)
        The (unconstrained) 3 x 3 block.
    t : ndarray, shape (3,)
        ``(t_x, t_y, t_z)``: the seed's camera position.
    rank : int
        Rank of the N x 4 design matrix (4 needed; 3 when the points are coplanar).
    """
    A, B, w = _validate_pairs(points_cam, points_world, weights)
    X = np.column_stack([A, np.ones(len(A))])
    sw = np.sqrt(w)[:, None]
    sol, _, rank, _ = np.linalg.lstsq(X * sw, B * sw, rcond=None)
    return sol[:3].T, sol[3], int(rank)


def rigid_ls(
    points_cam: ArrayLike,
    points_world: ArrayLike,
    *,
    model: Model = "rigid",
    weights: ArrayLike | None = None,
    max_affine_distortion: float = 1.5,
) -> RigidFit:
    """The camera position from marker positions in the camera frame and their surveyed positions.

    Parameters
    ----------
    points_cam : array_like, shape (N, 3)
        Marker positions in the camera frame, metres (e.g. from
        :func:`indoorpose.localization.tag_ranging.tag_positions_in_camera`).
    points_world : array_like, shape (N, 3)
        The same markers' surveyed world positions, metres.
    model : {"rigid", "affine12"}
        ``rigid``: rotation + translation (Kabsch), needs 3 non-collinear points. ``affine12``:
        the seed's 12-parameter linear LS, needs 4 points not in one plane; coplanar points
        give a failed result saying so.
    weights : array_like, shape (N,), optional
        Relative weights (e.g. inverse range variances).
    max_affine_distortion : float
        ``affine12`` fails when the ratio of the fitted 3 x 3 block's largest to smallest singular
        value exceeds this (a rotation has 1): the points are too flat for their noise.

    Returns
    -------
    RigidFit
        ``status == "failed"`` with a reason for too few points or degenerate geometry.
        Raises ``ValueError`` only for malformed arrays or an unknown ``model``.
    """
    if model not in ("rigid", "affine12"):
        raise ValueError(f"model must be 'rigid' or 'affine12', got {model!r}")
    A, B, w = _validate_pairs(points_cam, points_world, weights)
    n = len(A)
    rank = _affine_rank(A[w > 0])

    def fail(reason: str) -> RigidFit:
        return RigidFit(status="failed", reason=reason, model=model, rank=rank, residuals=np.full((n, 3), np.nan))

    if model == "rigid":
        if n < 3:
            return fail(f"too few points: {n} (the rigid model needs 3 non-collinear)")
        if rank < 2:
            return fail("degenerate geometry: the points are collinear (rotation about their line is free)")
        R, t = kabsch(A, B, w)
    else:
        if n < 4:
            return fail(f"too few points: {n} (the 12-parameter model needs 4 not in one plane)")
        if rank < 3:
            return fail(
                "degenerate geometry: the points are coplanar, so the 12-parameter extrinsic matrix "
                "is not determined (rank 3 of 4); use model='rigid'"
            )
        R, t, _ = affine_extrinsic_ls(A, B, w)
    if model == "affine12":
        sv = np.linalg.svd(R, compute_uv=False)
        if sv[0] / max(sv[-1], 1e-300) > max_affine_distortion or np.linalg.det(R) <= 0:
            thick = np.linalg.svd(A - A.mean(axis=0), compute_uv=False)[-1] / np.sqrt(n)
            return fail(
                f"12-parameter fit is not a rotation (singular values {sv[0]:.3f}..{sv[-1]:.3f}): the "
                f"points are nearly coplanar (RMS {thick:.3f} m off their plane) for their noise; use model='rigid'"
            )
    res = B - (A @ R.T + t)
    warnings: list[str] = []
    exact = 4 if model == "affine12" else 3
    if n == exact:
        warnings.append(f"only {n} points for the {'12-parameter' if model == 'affine12' else 'rigid'} fit: it is "
                        "exactly determined, an error in any point goes undetected into the pose")
    return RigidFit(status="ok", model=model, R_cam_to_world=R, camera_center=t, residuals=res,
                    rms_m=float(np.sqrt(np.mean(np.sum(res**2, axis=1)))), rank=rank, warnings=warnings)
