"""Global image statistics that detectors scale their thresholds by: dynamic range and noise.

The noise estimate is the robust form of Immerkaer's (1996) method along rows: the second
difference ``a[x-1] - 2 a[x] + a[x+1]`` of white noise of standard deviation sigma has standard
deviation ``sqrt(6) sigma``, while smooth shading contributes almost nothing; the median of its
magnitude (not the mean, so that edges do not count) gives sigma. Both statistics are read from
every ``row_step``-th row, from histograms (no sort), in well under a millisecond at 1280x720.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["range_and_noise"]

# median |N(0, 1)| = 0.6745; the row second difference has variance 6 sigma^2
_MAD_TO_SIGMA = 1.0 / (0.6744897501960817 * np.sqrt(6.0))


def _histogram_quantile(hist: NDArray[np.int64], q: float) -> float:
    """Quantile ``q`` of integer samples given by their histogram, interpolated inside the bin."""
    c = np.cumsum(hist)
    target = q * float(c[-1])
    k = int(np.searchsorted(c, target))
    below = float(c[k - 1]) if k > 0 else 0.0
    inside = float(hist[k]) or 1.0
    # samples of value k spread uniformly over [k - 0.5, k + 0.5)
    return k - 0.5 + (target - below) / inside


def range_and_noise(gray: NDArray[np.uint8], row_step: int = 4) -> tuple[float, float]:
    """Dynamic range and noise of an 8-bit grey image.

    Parameters
    ----------
    gray : ndarray, shape (H, W), uint8
    row_step : int
        Use every ``row_step``-th row.

    Returns
    -------
    range_grey : float
        Distance between the 1st and 99th percentiles of the grey levels.
    noise_sigma : float
        Robust estimate of the standard deviation of white pixel noise, grey levels.
    """
    g = np.asarray(gray)
    rows = g[:: max(int(row_step), 1)]
    if rows.size == 0:
        return 0.0, 0.0
    hist = np.bincount(rows.ravel(), minlength=256)
    p1, p99 = _histogram_quantile(hist, 0.01), _histogram_quantile(hist, 0.99)
    if rows.shape[1] < 3:
        return max(p99 - p1, 0.0), 0.0
    a = rows.astype(np.int16)
    second = np.abs(a[:, :-2] + a[:, 2:] - 2 * a[:, 1:-1])
    dh = np.bincount(np.minimum(second, 1020).ravel(), minlength=1021)
    return max(p99 - p1, 0.0), max(_histogram_quantile(dh, 0.5), 0.0) * _MAD_TO_SIGMA
