"""Observation errors and models of the omniview filter (seed 003 [Gross2003], sections II-2 and III-B).

Observation errors, all in the units of the features ([0, 1] per channel):

* COC (complete observation comparison): the L1 norm of the whole difference vector divided by its length (mean
  absolute difference), or the L2 norm divided by its root length (RMS).
* SOC (selective observation comparison, section III-B): per-sector errors ``e_j`` (mean absolute difference over
  the channels), sorted ascending, and ``E = min_k (c + (1/k) sum_{j<=k} e_j) sqrt(n/k) - c``. The printed
  formula lost its layout; read with a plain sum, ``(c + sum_{j<=k} e_j) sqrt(n/k)`` grows like ``sqrt(k)`` and
  is minimal at ``k = 1`` for nearly every view, which contradicts the seed ("to compensate a preferring of a
  small number of segments, a penalty function is introduced"). With the mean of the k smallest errors the
  penalty ``sqrt(n/k)`` balances the growing mean: clean views keep all sectors, occluded views drop the occluded
  ones (``tests/filters/test_omniview.py::test_soc_readings_on_clean_and_occluded_views`` shows both readings). With
  this normalization SOC's and COC's errors are on one scale (both equal the mean absolute error for a clean
  view), so the seed's sigma = 0.1 operating point applies to both.

Observation models: Gaussian ``p = exp(-E^2 / (2 sigma^2))`` (seed Table I) or an empirical model learned from
repeated snapshots at reference nodes (seed Fig. 4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from indoorpose.kernels import compiled_kernels
from indoorpose.vocabulary import COMPARISON_ALIASES

__all__ = ["coc_error", "soc_error", "observation_errors", "table_soc_errors", "GaussianModel", "EmpiricalModel",
           "seed_error_scale"]


def coc_error(diff: NDArray[np.float64], norm: Literal["l1", "l2"] = "l1") -> NDArray[np.float64]:
    """COC: the norm of the whole difference vector, per element (shape (..., n, 3) -> (...))."""
    a = np.abs(diff)
    if norm == "l1":
        return a.mean(axis=(-1, -2))
    return np.sqrt(np.mean(a * a, axis=(-1, -2)))


def soc_error(
    sector_errors: NDArray[np.float64], c: float = 0.01, reading: Literal["mean", "sum"] = "mean",
    return_k: bool = False,
):
    """SOC total error from per-sector errors (seed 003 section III-B).

    Parameters
    ----------
    sector_errors : ndarray, shape (..., n)
        ``e_j >= 0``.
    c : float
        Small offset constant.
    reading : {"mean", "sum"}
        ``mean``: ``E = min_k (c + mean of the k smallest) sqrt(n/k) - c`` (used); ``sum``: the
        literal layout-lost reading with the sum of the k smallest (kept to show why not).
    return_k : bool
        Also return the minimizing k (shape (...)).

    Returns
    -------
    E : ndarray, shape (...)
    k : ndarray of int, shape (...), if ``return_k``
    """
    e = np.sort(np.asarray(sector_errors, float), axis=-1)
    n = e.shape[-1]
    k = np.arange(1, n + 1)
    cs = np.cumsum(e, axis=-1)
    part = cs / k if reading == "mean" else cs
    total = (c + part) * np.sqrt(n / k) - c
    j = np.argmin(total, axis=-1)
    E = np.take_along_axis(total, j[..., None], axis=-1)[..., 0]
    return (E, j + 1) if return_k else E


def observation_errors(expected: NDArray, observed: NDArray, method: str = "soc", c: float = 0.01) -> NDArray:
    """Errors between expected (P, n, 3) and one observed (n, 3) view: SOC, COC-L1 or COC-L2 (shape (P,)).

    SOC of float32 views runs as one compiled loop when the process runs compiled kernels (:mod:`indoorpose.kernels`;
    the same errors to the bit).
    """
    if method == "soc" and expected.dtype == np.float32 and expected.ndim == 3 and compiled_kernels():
        obs = np.ascontiguousarray(observed, dtype=np.float32)
        if expected.shape[1:] == (16, 3):
            from indoorpose.filters.omniview._soc16_compiled import soc_errors16

            return soc_errors16(np.ascontiguousarray(expected), obs, float(c))
        from indoorpose.filters.omniview._soc_compiled import soc_errors, sorting_network

        return soc_errors(np.ascontiguousarray(expected), obs, float(c), *sorting_network(expected.shape[1]))
    diff = expected - observed.astype(expected.dtype)[None]
    if method == "soc":
        # per-sector error: mean absolute difference over the channels, e_j = (|d_j0| + |d_j1| + |d_j2|) / 3
        # (the three added as array slices: the same sums as .sum(axis=-1), which reduces an axis of 3 ten times
        # slower)
        a = np.abs(diff)
        return soc_error((a[..., 0] + a[..., 1] + a[..., 2]) * (1.0 / 3.0), c)
    if COMPARISON_ALIASES.get(method, method) == "coc":
        return coc_error(diff, "l1")
    if method == "coc-l2":
        return coc_error(diff, "l2")
    raise ValueError(f"method must be soc, coc (= coc-l1) or coc-l2, got {method!r}")


def table_soc_errors(table: NDArray[np.float32], rows: NDArray[np.int64], w0: NDArray[np.float32],
                     observed: NDArray, c: float = 0.01) -> NDArray[np.float64]:
    """SOC errors (P,) of the expected views ``g1 + w0 (g0 - g1)`` blended from rows (P, 2) of a rotation table
    (R, n * 3) float32 (:meth:`~indoorpose.filters.appearance.ReferenceGraph.table_rows`) against one observed view
    (n, 3), as one compiled loop that never makes the views: the errors of :func:`observation_errors` of
    :meth:`~indoorpose.filters.appearance.ReferenceGraph.expected`, to the bit. Runs compiled kernels
    (:mod:`indoorpose.kernels`): callers ask :func:`~indoorpose.kernels.compiled_kernels` first."""
    obs = np.ascontiguousarray(observed, dtype=np.float32)
    if obs.shape == (16, 3):
        from indoorpose.filters.omniview._soc16_compiled import blended_soc_errors16

        return blended_soc_errors16(np.ascontiguousarray(table), np.ascontiguousarray(rows),
                                    np.ascontiguousarray(w0), obs, float(c))
    from indoorpose.filters.omniview._soc_compiled import blended_soc_errors, sorting_network

    return blended_soc_errors(np.ascontiguousarray(table), np.ascontiguousarray(rows), np.ascontiguousarray(w0),
                              obs, float(c), *sorting_network(obs.shape[0]))


@dataclass(frozen=True)
class GaussianModel:
    """``p = exp(-E^2 / (2 sigma^2))`` (seed 003 III-D.1, sigma = 0.1)."""

    sigma: float = 0.1

    def __post_init__(self) -> None:
        if not self.sigma > 0:
            raise ValueError(f"sigma must be positive, got {self.sigma}")

    def likelihood(self, E: NDArray[np.float64]) -> NDArray[np.float64]:
        """Likelihood of errors (any shape)."""
        return np.exp(-0.5 * (np.asarray(E) / self.sigma) ** 2)


@dataclass(frozen=True)
class EmpiricalModel:
    """An observation model learned from errors of snapshots at their true poses (seed 003 Fig. 4).

    The error density is estimated by a histogram, smoothed, made non-increasing beyond its mode
    (a larger error is never more likely) and scaled to a maximum of 1. Beyond the histogram it
    decays exponentially (e-folding over a quarter of the histogram's range), so that large
    errors - occluded or wrong views - still rank: a flat floor would make every bad sample
    equally likely and blind the filter.

    Attributes
    ----------
    edges : ndarray, shape (B + 1,)
    values : ndarray, shape (B,)
    tail : float
        E-folding length of the decay beyond ``edges[-1]``.
    """

    edges: NDArray[np.float64]
    values: NDArray[np.float64]
    tail: float = 0.01

    @classmethod
    def fit(cls, errors: NDArray[np.float64], bins: int = 40) -> "EmpiricalModel":
        """Learn the model from errors (shape (N,), N >= 20)."""
        e = np.asarray(errors, float).ravel()
        e = e[np.isfinite(e)]
        if len(e) < 20:
            raise ValueError(f"need at least 20 finite errors to learn an observation model, got {len(e)}")
        hi = float(np.quantile(e, 0.995)) * 1.5 + 1e-6
        hist, edges = np.histogram(e, bins=bins, range=(0.0, hi), density=True)
        k = np.array([1.0, 2.0, 3.0, 2.0, 1.0])
        h = np.convolve(np.pad(hist, 2, mode="edge"), k / k.sum(), mode="valid")
        m = int(np.argmax(h))
        h = h / h[m]
        h[m:] = np.minimum.accumulate(np.maximum(h[m:], 1e-3))
        h[:m] = 1.0  # errors below the typical one are as likely as it
        # continue the last bins' decay smoothly below the histogram's floor
        return cls(edges, h, tail=hi / 4.0)

    def likelihood(self, E: NDArray[np.float64]) -> NDArray[np.float64]:
        """Likelihood of errors (any shape), in (0, 1]."""
        E = np.asarray(E, float)
        idx = np.clip(np.searchsorted(self.edges, E, side="right") - 1, 0, len(self.values) - 1)
        inside = self.values[idx]
        beyond = self.values[-1] * np.exp(-(E - self.edges[-1]) / self.tail)
        return np.where(E > self.edges[-1], beyond, inside)


def seed_error_scale(snapshot_errors: NDArray[np.float64], sigma_seed: float = 0.1) -> float:
    """The error scale that makes ``sigma_seed`` the Gaussian fitted to a camera's snapshot errors.

    Seed 003 (Fig. 4) approximated the empirical observation model, learned from snapshots at
    reference nodes, by a Gaussian of sigma 0.1 in its own error units. A Gaussian likelihood halves
    at ``1.177 sigma``; with ``E_half`` the error at which the learned model halves, errors divided by
    ``E_half / 1.177 / sigma_seed`` put that Gaussian at ``sigma_seed``.

    Parameters
    ----------
    snapshot_errors : ndarray, shape (N,)
    sigma_seed : float

    Returns
    -------
    float
    """
    m = EmpiricalModel.fit(snapshot_errors)
    centers = 0.5 * (m.edges[:-1] + m.edges[1:])
    half = float(centers[np.flatnonzero(m.values <= 0.5)[0]]) if np.any(m.values <= 0.5) else float(m.edges[-1])
    return half / math.sqrt(2 * math.log(2)) / sigma_seed
