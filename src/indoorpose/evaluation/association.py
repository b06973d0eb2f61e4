"""Pairing an estimate's poses with the truth's by time stamp, exactly as evo 1.x does it.

evo (``evo.core.sync.associate_trajectories``) starts from the trajectory with fewer poses (so that none of its
poses is lost; the estimate when both have as many) and gives each of its stamps the nearest stamp of the other
within ``max_diff``; a stamp of the longer one may serve several. When the longer one's stamps are sorted
(repeats allowed) the nearest is found by binary search, ties going to the earlier stamp; when they are not
sorted, by a linear search (the first of equal distances in file order). The pairs come in the shorter one's
order. Written here, vectorized, because evo's is a Python loop per pose; ``tests/evaluation/test_evaluate.py`` checks
it
against evo's on the same stamps.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["matching_time_indices", "associate"]


def matching_time_indices(stamps_1: ArrayLike, stamps_2: ArrayLike, max_diff: float = 0.01,
                          offset_2: float = 0.0) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """For each stamp of ``stamps_1``, the nearest of ``stamps_2 + offset_2`` within ``max_diff`` (evo's rule).

    Parameters
    ----------
    stamps_1 : array_like, shape (N,)
        Seconds, in any order.
    stamps_2 : array_like, shape (M,)
        Seconds; sorted (repeats allowed) or not.
    max_diff : float
        Largest time difference of a pair, seconds.
    offset_2 : float
        Added to ``stamps_2`` first.

    Returns
    -------
    i1, i2 : ndarray of int, shape (K,)
        The matched indices, in the order of ``stamps_1``.
    """
    s1 = np.asarray(stamps_1, float).ravel()
    s2 = np.asarray(stamps_2, float).ravel() + offset_2
    empty = np.zeros(0, np.int64)
    if len(s1) == 0 or len(s2) == 0:
        return empty, empty
    if np.all(np.diff(s2) >= 0):
        inside = (s1 >= s2[0] - max_diff) & (s1 <= s2[-1] + max_diff)
        i2 = np.minimum(np.searchsorted(s2, s1, side="right"), len(s2) - 1)
        ub = s2[i2] - s1
        lb = np.where(i2 > 0, s1 - s2[np.maximum(i2 - 1, 0)], np.inf)
        take_ub = (ub <= max_diff) & (ub < lb)
        take_lb = ~take_ub & (lb <= max_diff) & (lb <= ub)
        ok = inside & (take_ub | take_lb)
        best = np.where(take_ub, i2, i2 - 1)
        i1 = np.flatnonzero(ok)
        return i1.astype(np.int64), best[ok].astype(np.int64)
    # unsorted: the first nearest in file order, by blocks of rows to bound the memory
    best = np.empty(len(s1), np.int64)
    dist = np.empty(len(s1))
    block = max(1, 4_000_000 // len(s2))
    for k in range(0, len(s1), block):
        d = np.abs(s2[None, :] - s1[k:k + block, None])
        j = np.argmin(d, axis=1)
        best[k:k + block] = j
        dist[k:k + block] = d[np.arange(len(j)), j]
    ok = dist <= max_diff
    return np.flatnonzero(ok).astype(np.int64), best[ok]


def associate(stamps_ref: ArrayLike, stamps_est: ArrayLike, max_diff: float = 0.01,
              offset: float = 0.0) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Pair the truth's and the estimate's poses as ``evo_ape ref est --t_max_diff max_diff --t_offset offset``.

    Parameters
    ----------
    stamps_ref, stamps_est : array_like, shape (M,), (N,)
        Seconds, in file order.
    max_diff : float
        Largest time difference of a pair, seconds.
    offset : float
        Added to the estimate's stamps (a known clock offset).

    Returns
    -------
    i_ref, i_est : ndarray of int, shape (K,)
        Matched indices, in the order of the trajectory with fewer poses (the estimate when equal).
    """
    tr, te = np.asarray(stamps_ref, float).ravel(), np.asarray(stamps_est, float).ravel()
    if len(te) > len(tr):  # the truth is the shorter: each truth pose finds its estimate
        i_ref, i_est = matching_time_indices(tr, te, max_diff, offset)
    else:
        i_est, i_ref = matching_time_indices(te, tr, max_diff, -offset)
    return i_ref, i_est
