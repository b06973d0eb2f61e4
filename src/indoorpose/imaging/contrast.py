"""Global image statistics that detectors scale their thresholds by: dynamic range and noise.

The noise estimate is the robust form of Immerkaer's (1996) method along rows: the second
difference ``a[x-1] - 2 a[x] + a[x+1]`` of white noise of standard deviation sigma has standard
deviation ``sqrt(6) sigma``, while smooth shading contributes almost nothing; the median of its
magnitude (not the mean, so that edges do not count) gives sigma. Both statistics are read from
every ``row_step``-th row, from histograms (no sort): in one pass compiled by Numba when the process runs compiled
kernels (:mod:`indoorpose.kernels`; as NumPy calls it costs 0.13 ms even on a 100 x 100 px crop, and tracking reads
several crops a frame), else by ``np.bincount`` (the same histograms, the same quantiles).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from indoorpose.kernels import compiled_kernels

__all__ = ["range_and_noise"]

# median |N(0, 1)| = 0.6745; the row second difference has variance 6 sigma^2
_MAD_TO_SIGMA = 1.0 / (0.6744897501960817 * np.sqrt(6.0))


def _histogram_quantile(hist: NDArray[np.float64], q: float) -> float:
    """Quantile ``q`` of integer samples given by their histogram, interpolated inside the bin (samples of value k
    spread uniformly over [k - 0.5, k + 0.5)). The counts are whole numbers, so the sums are exact."""
    upto = np.cumsum(hist)
    target = q * upto[-1]
    hit = np.flatnonzero((upto >= target) & (hist > 0))
    if not len(hit):
        return len(hist) - 0.5
    k = int(hit[0])
    return k - 0.5 + (target - (upto[k] - hist[k])) / hist[k]


def _stats(g: NDArray[np.uint8], row_step: int, tail: float) -> tuple[float, float]:
    """``(range, median |second difference|)`` of every ``row_step``-th row of ``g``, from histograms."""
    if compiled_kernels():
        from indoorpose.imaging._contrast_compiled import stats

        return stats(g, row_step, tail)
    rows = g[::row_step]
    levels = np.bincount(rows.ravel(), minlength=256).astype(float)
    rng = max(_histogram_quantile(levels, 1.0 - tail) - _histogram_quantile(levels, tail), 0.0)
    if g.shape[1] < 3:
        return rng, 0.0
    r = rows.astype(np.int16)
    d = np.abs(r[:, :-2] + r[:, 2:] - 2 * r[:, 1:-1])
    second = np.bincount(np.minimum(d, 1020).ravel(), minlength=1021).astype(float)
    return rng, max(_histogram_quantile(second, 0.5), 0.0)


def range_and_noise(gray: NDArray[np.uint8], row_step: int = 4, tail: float = 0.0005) -> tuple[float, float]:
    """Dynamic range and noise of an 8-bit grey image.

    Parameters
    ----------
    gray : ndarray, shape (H, W), uint8
    row_step : int
        Use every ``row_step``-th row.
    tail : float
        Fraction of the pixels left out at each end of the range (0.05 %: markers can be under 1 % of
        a frame, and their ink and paper must count).

    Returns
    -------
    range_grey : float
        Distance between the ``tail`` and ``1 - tail`` quantiles of the grey levels.
    noise_sigma : float
        Robust estimate of the standard deviation of white pixel noise, grey levels.
    """
    g = np.asarray(gray)
    if g.size == 0:
        return 0.0, 0.0
    rng, mad = _stats(np.ascontiguousarray(g, dtype=np.uint8), max(int(row_step), 1), float(tail))
    return float(rng), float(mad) * _MAD_TO_SIGMA
