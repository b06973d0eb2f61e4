"""The likelihood-field score of :func:`indoorpose.filters.lidar.beam_log_likelihood` as one loop compiled by Numba
(loaded only when the process runs compiled kernels: :mod:`indoorpose.kernels`). The NumPy code makes four
float32 arrays of particles x beams (1.8 million values at 5,000 x 360) and gathers from the table through them;
the loop computes each end point's cell in registers, in the same float32 operations in the same order (the same
cells), and adds the table's values as it goes.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["scores"]


@numba.njit(cache=True)
def scores(table, width, ox, oy, c, s, bx, by):
    """``log(1 + sum_beams table[cell])`` (P,) of particles at cell offsets ``ox, oy`` (P,) heading ``c, s`` (P,)
    (cos, sin) for beam end points ``bx, by`` (B,) in the robot frame, cells; all float32, ``table`` flat."""
    n, m = ox.shape[0], bx.shape[0]
    out = np.empty(n)
    w = np.int32(width)
    for i in range(n):
        ci, si, oxi, oyi = c[i], s[i], ox[i], oy[i]
        acc = 0.0
        for j in range(m):
            # x = ox + c bx - s by, y = oy + s bx + c by, in float32 as the array code computes them
            x = ci * bx[j]
            x = x - si * by[j]
            x = x + oxi
            y = si * bx[j]
            y = y + ci * by[j]
            y = y + oyi
            acc += table[np.int32(y) * w + np.int32(x)]
        out[i] = math.log1p(acc)
    return out
