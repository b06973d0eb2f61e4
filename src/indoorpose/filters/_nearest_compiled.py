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

__all__ = ["from_grid", "grid_table_rows"]


@numba.njit(cache=True)
def _two_nearest(row, x, y, px, py):
    """The two smallest squared distances ``dx * dx + dy * dy`` from ``(px, py)`` among the candidate nodes ``row``
    and their nodes, in the row's order (the first of equal distances kept): ``(s0, i0, s1, i1)``."""
    b0, b1 = math.inf, math.inf
    i0, i1 = row[0], row[0]
    for k in range(row.shape[0]):
        c = row[k]
        dx = x[c] - px
        dy = y[c] - py
        s = dx * dx + dy * dy
        if s < b0:
            b1, i1 = b0, i0
            b0, i0 = s, c
        elif s < b1:
            b1, i1 = s, c
    return b0, i0, b1, i1


@numba.njit(cache=True)
def from_grid(px, py, cell, table, x, y):
    """Distances (G, 2) and indices (G, 2) of the two nearest of each point's candidates ``table[cell]``; ``x, y``
    the nodes' coordinates with a sentinel at infinity last."""
    g_count = cell.shape[0]
    d = np.empty((g_count, 2))
    idx = np.empty((g_count, 2), np.int64)
    for g in range(g_count):
        b0, i0, b1, i1 = _two_nearest(table[cell[g]], x, y, px[g], py[g])
        d[g, 0], d[g, 1] = math.sqrt(b0), math.sqrt(b1)
        idx[g, 0], idx[g, 1] = i0, i1
    return d, idx


@numba.njit(cache=True)
def grid_table_rows(px, py, phi, lo0, lo1, cell_m, shape0, shape1, usable, table, x, y, node_phi, sector_scale,
                    step_scale, steps):
    """:meth:`~indoorpose.filters.appearance.ReferenceGraph.table_rows` of poses ``(px, py, phi)`` (P,) from the
    grid in one loop: each pose's cell, its two nearest nodes (as :func:`from_grid`), the rows of the rotation
    table at the pose's heading and the nearer node's weight, in the array code's float64 operations and order
    (the same rows and float32 weights). Returns ``(rows (P, 2), w0 (P,), ok)``; ``ok`` is False, and the outputs
    unfinished, when a pose lies outside the grid or in a cell the grid leaves to the tree."""
    m = px.shape[0]
    rows = np.empty((m, 2), np.int64)
    w0 = np.empty(m, np.float32)
    for g in range(m):
        i = np.int64(math.floor((px[g] - lo0) / cell_m))
        j = np.int64(math.floor((py[g] - lo1) / cell_m))
        if i < 0 or i >= shape0 or j < 0 or j >= shape1:
            return rows, w0, False
        cell = i * shape1 + j
        if not usable[cell]:
            return rows, w0, False
        b0, i0, b1, i1 = _two_nearest(table[cell], x, y, px[g], py[g])
        d0, d1 = math.sqrt(b0), math.sqrt(b1)
        # the nearer node's weight: d1 / (d0 + d1), 1 when both are at the pose
        dsum = d0 + d1
        w0[g] = np.float32(d1 / dsum) if dsum > 1e-12 else np.float32(1.0)
        # the pose's heading in each node's sectors, to the nearest tabled heading
        for col, node in ((0, i0), (1, i1)):
            shift = (phi[g] - node_phi[node]) * sector_scale
            k = np.int64(np.rint(shift * step_scale)) % steps
            rows[g, col] = node * steps + k
    return rows, w0, True
