"""Global image statistics that detectors scale their thresholds by: dynamic range and noise.

The noise estimate is the robust form of Immerkaer's (1996) method along rows: the second
difference ``a[x-1] - 2 a[x] + a[x+1]`` of white noise of standard deviation sigma has standard
deviation ``sqrt(6) sigma``, while smooth shading contributes almost nothing; the median of its
magnitude (not the mean, so that edges do not count) gives sigma. Both statistics are read from
every ``row_step``-th row, from histograms (no sort), in one pass compiled by Numba (as NumPy
calls it cost 0.13 ms even on a 100 x 100 px crop, and tracking reads several crops a frame).
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = ["range_and_noise"]

# median |N(0, 1)| = 0.6745; the row second difference has variance 6 sigma^2
_MAD_TO_SIGMA = 1.0 / (0.6744897501960817 * np.sqrt(6.0))


@numba.njit(cache=True)
def _histogram_quantile(hist, q):
    """Quantile ``q`` of integer samples given by their histogram, interpolated inside the bin."""
    total = 0.0
    for v in hist:
        total += v
    target = q * total
    below = 0.0
    for k in range(hist.shape[0]):
        if below + hist[k] >= target and hist[k] > 0:
            # samples of value k spread uniformly over [k - 0.5, k + 0.5)
            return k - 0.5 + (target - below) / hist[k]
        below += hist[k]
    return hist.shape[0] - 0.5


@numba.njit(cache=True)
def _stats(g, row_step, tail):
    levels = np.zeros(256)
    second = np.zeros(1021)
    h, w = g.shape
    for y in range(0, h, row_step):
        for x in range(w):
            levels[g[y, x]] += 1.0
        for x in range(1, w - 1):
            d = abs(int(g[y, x - 1]) + int(g[y, x + 1]) - 2 * int(g[y, x]))
            second[min(d, 1020)] += 1.0
    rng = max(_histogram_quantile(levels, 1.0 - tail) - _histogram_quantile(levels, tail), 0.0)
    if w < 3:
        return rng, 0.0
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
