"""The grid answer of :class:`indoorpose.filters.nearest_nodes.NearestTwo` as one loop compiled by Numba (loaded only
when the process runs compiled kernels: :mod:`indoorpose.kernels`). The array code makes the candidates' distance
matrix (points x candidates) and two argmins over it; the loop keeps the two smallest as it reads each point's
candidates in their order, with the same distance (``dx * dx + dy * dy``, then its square root) and the same
choice among equal distances (the first in the cell's list), so the answer is the array code's to the bit.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["from_grid"]


@numba.njit(cache=True)
def from_grid(px, py, cell, table, x, y):
    """Distances (G, 2) and indices (G, 2) of the two nearest of each point's candidates ``table[cell]``; ``x, y``
    the nodes' coordinates with a sentinel at infinity last."""
    g_count, k_count = cell.shape[0], table.shape[1]
    d = np.empty((g_count, 2))
    idx = np.empty((g_count, 2), np.int64)
    for g in range(g_count):
        row = table[cell[g]]
        b0, b1 = math.inf, math.inf
        i0, i1 = row[0], row[0]
        for k in range(k_count):
            c = row[k]
            dx = x[c] - px[g]
            dy = y[c] - py[g]
            s = dx * dx + dy * dy
            if s < b0:
                b1, i1 = b0, i0
                b0, i0 = s, c
            elif s < b1:
                b1, i1 = s, c
        d[g, 0], d[g, 1] = math.sqrt(b0), math.sqrt(b1)
        idx[g, 0], idx[g, 1] = i0, i1
    return d, idx
