"""The loop of :func:`indoorpose.imaging.contrast.range_and_noise`, compiled by Numba (loaded only when the process
runs compiled kernels: :mod:`indoorpose.kernels`)."""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["stats"]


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
def stats(g, row_step, tail):
    """``(range, median second difference)`` of every ``row_step``-th row, from histograms (no sort)."""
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
