"""Pose errors as evo defines them: the rotation part of the absolute pose error, and the relative pose error.

Poses are body to world: a rotation ``R`` (3, 3) and a position ``t`` (3,), ``T = [R | t]``.

- APE rotation (evo's ``rotation_angle_deg``): the angle of ``E_i = P_i^-1 Q_i`` (estimate ``P``, truth ``Q``),
  i.e. of ``R_P^T R_Q``.
- RPE (the TUM RGB-D benchmark's, evo's ``evo_rpe``): for pose pairs ``(i, j)``,
  ``E_ij = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)``; its translation's length and its rotation's angle. The pairs are
  taken on the estimate's poses (evo's default; ``pairs_from_reference`` off): every ``delta`` frames, or each
  time the path travelled reaches ``delta`` metres; with ``all_pairs``, every pose starts a pair (in metres,
  the one whose path length from it is nearest to ``delta``, within 10 %).

Vectorized here (evo loops over 4 x 4 matrices in Python); ``tests/evaluation/test_evaluate.py`` checks both against
evo.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

__all__ = ["rotation_angles_deg", "rpe_pairs", "relative_pose_errors", "error_statistics", "RPE_UNITS"]

RPE_UNITS = ("frames", "m")


def rotation_angles_deg(R_a: ArrayLike, R_b: ArrayLike) -> NDArray[np.float64]:
    """The angle of ``R_a^T R_b`` for each pair, degrees in [0, 180].

    Parameters
    ----------
    R_a, R_b : array_like, shape (N, 3, 3)

    Returns
    -------
    ndarray, shape (N,)
    """
    A, B = np.asarray(R_a, float).reshape(-1, 3, 3), np.asarray(R_b, float).reshape(-1, 3, 3)
    if len(A) == 0:
        return np.zeros(0)
    rel = np.einsum("nji,njk->nik", A, B)
    return np.degrees(Rotation.from_matrix(rel).magnitude())


def rpe_pairs(positions: ArrayLike, delta: float, unit: str = "frames", all_pairs: bool = False,
              rel_tol: float = 0.1) -> NDArray[np.int64]:
    """Index pairs ``(i, j)`` ``delta`` frames or metres of path apart, as ``evo.core.filters`` picks them.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        The poses' positions, metres (the path length in metres is measured on them).
    delta : float
        Frames (a positive integer) or metres.
    unit : {"frames", "m"}
    all_pairs : bool
        A pair from every pose (else consecutive, non-overlapping pairs).
    rel_tol : float
        With ``all_pairs`` in metres: the largest |path - delta| accepted, as a fraction of delta.

    Returns
    -------
    ndarray of int, shape (K, 2)
    """
    P = np.asarray(positions, float).reshape(-1, 3)
    n = len(P)
    if unit not in RPE_UNITS:
        raise ValueError(f"RPE unit must be frames or m, got {unit!r}")
    if not delta > 0:
        raise ValueError(f"RPE delta must be positive, got {delta}")
    if unit == "frames":
        if int(delta) != delta:
            raise ValueError(f"an RPE delta in frames must be a whole number, got {delta}")
        d = int(delta)
        if all_pairs:
            i = np.arange(max(n - d, 0))
            return np.column_stack([i, i + d]).astype(np.int64)
        ids = np.arange(0, n, d)
        return np.column_stack([ids[:-1], ids[1:]]).astype(np.int64)
    step = np.linalg.norm(np.diff(P, axis=0), axis=1)
    if all_pairs:
        dist = np.r_[0.0, np.cumsum(step)]
        out = []
        for start in range(n - 1):  # per start pose, one searchsorted would not reproduce evo's argmin ties
            rest = dist[start + 1:] - dist[start]
            k = int(np.argmin(np.abs(rest - delta)))
            if abs(rest[k] - delta) <= delta * rel_tol:
                out.append((start, start + 1 + k))
        return np.array(out, np.int64).reshape(-1, 2)
    # consecutive: a new pose each time the path since the last one reaches delta (evo accumulates the
    # steps one by one and restarts from 0, so this loop keeps its rounding)
    kept = [0]
    acc = 0.0
    for k, s in enumerate(step, start=1):
        acc += float(s)
        if acc >= delta:
            kept.append(k)
            acc = 0.0
    a = np.array(kept, np.int64)
    return np.column_stack([a[:-1], a[1:]]).astype(np.int64)


def relative_pose_errors(R_ref: ArrayLike, t_ref: ArrayLike, R_est: ArrayLike, t_est: ArrayLike,
                         pairs: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Translation (m) and rotation (deg) of ``E_ij = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)`` for each pair.

    Parameters
    ----------
    R_ref, R_est : array_like, shape (N, 3, 3)
        Body-to-world rotations of the truth ``Q`` and the estimate ``P``.
    t_ref, t_est : array_like, shape (N, 3)
        Positions, metres.
    pairs : array_like of int, shape (K, 2)

    Returns
    -------
    trans_m, rot_deg : ndarray, shape (K,)
    """
    ij = np.asarray(pairs, np.int64).reshape(-1, 2)
    i, j = ij[:, 0], ij[:, 1]

    def rel(R, t):
        R, t = np.asarray(R, float), np.asarray(t, float)
        # T_i^-1 T_j = [R_i^T R_j | R_i^T (t_j - t_i)]
        return np.einsum("nji,njk->nik", R[i], R[j]), np.einsum("nji,nj->ni", R[i], t[j] - t[i])

    RQ, tQ = rel(R_ref, t_ref)
    RP, tP = rel(R_est, t_est)
    # E = Q_rel^-1 P_rel = [RQ^T RP | RQ^T (tP - tQ)]
    t_err = np.einsum("nji,nj->ni", RQ, tP - tQ)
    return np.linalg.norm(t_err, axis=1), rotation_angles_deg(RQ, RP)


def error_statistics(e: ArrayLike, unit: str, prefix: str = "") -> dict[str, float]:
    """rmse, mean, median, std, min, max of ``e`` as ``{prefix}{stat}_{unit}`` (evo's ``get_all_statistics``)."""
    e = np.asarray(e, float)
    if e.size == 0:
        return {}
    return {f"{prefix}rmse_{unit}": float(np.sqrt(np.mean(e ** 2))), f"{prefix}mean_{unit}": float(e.mean()),
            f"{prefix}median_{unit}": float(np.median(e)), f"{prefix}std_{unit}": float(e.std()),
            f"{prefix}min_{unit}": float(e.min()), f"{prefix}max_{unit}": float(e.max())}
