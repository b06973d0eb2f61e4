"""The two nearest nodes of many points at once, exactly, from a grid of candidate lists.

An omniview filter step asks for the two nearest graph nodes of every sample (6,000 and more). SciPy's
``cKDTree.query(k=2)`` answers one point at a time in C, about 0.85 us each here: the largest part of a step. A
grid over the nodes' extent lists, per cell, every node that can be one of the two nearest of a point in that cell;
the query then compares each point with its cell's few candidates in a handful of vectorized NumPy operations.
Written here because no library offers a batched exact k-nearest query of this shape: the trees answer point by
point, and the approximate libraries are not exact.

The distances are computed as the tree computes them (``sqrt(dx^2 + dy^2)`` in float64), so the answer is the
tree's to the last bit. Only a tie (two nodes at exactly one distance from a point) may come in the other order.
Points outside the grid, or in a cell whose candidates are too many (far from every node), are given to the tree.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from indoorpose.kernels import compiled_kernels

__all__ = ["NearestTwo"]


class NearestTwo:
    """Exact two nearest nodes of query points.

    Parameters
    ----------
    xy : ndarray, shape (N, 2)
        Node positions, metres; N >= 2.
    tree : cKDTree, optional
        A tree over ``xy`` (built if not given): builds the grid and answers the points the grid does not.
    cell_m : float, optional
        Side of a grid cell, metres (default: half the median node spacing).
    max_candidates : int
        A cell with more candidates than this leaves its points to the tree.
    margin_m : float
        The grid covers the nodes' extent and this much around it.
    max_cells : int, optional
        Cap on the grid's cells, the cell growing to keep under it (default: 32 per node, at least 4,096).
    """

    def __init__(self, xy: NDArray[np.float64], tree: cKDTree | None = None, cell_m: float | None = None,
                 max_candidates: int = 16, margin_m: float = 3.0, max_cells: int | None = None) -> None:
        xy = np.ascontiguousarray(xy, dtype=float)
        if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) < 2:
            raise ValueError(f"xy must have shape (N >= 2, 2), got {xy.shape}")
        self.tree = tree if tree is not None else cKDTree(xy)
        n = len(xy)
        max_cells = max(4096, 32 * n) if max_cells is None else max_cells
        if cell_m is None:
            spacing, _ = self.tree.query(xy, k=2)
            cell_m = 0.5 * float(np.median(spacing[:, 1]))
        lo = xy.min(axis=0) - margin_m
        span = xy.max(axis=0) + margin_m - lo
        cell_m = max(float(cell_m), 1e-6, math.sqrt(float(span[0] * span[1]) / max_cells))
        shape = np.maximum(np.ceil(span / cell_m).astype(int), 1)
        self.lo, self.cell_m, self.shape = lo, cell_m, (int(shape[0]), int(shape[1]))
        # every node that can be one of the two nearest of a point of the cell: within the centre's second-nearest
        # distance plus the cell's diagonal (a point is at most half a diagonal from the centre, both ways)
        ci, cj = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
        centres = lo + (np.column_stack([ci.ravel(), cj.ravel()]) + 0.5) * cell_m
        d2, _ = self.tree.query(centres, k=2)
        radius = d2[:, 1] + math.sqrt(2.0) * cell_m * (1.0 + 1e-9)
        lists = self.tree.query_ball_point(centres, radius, return_sorted=True)
        counts = np.fromiter((len(c) for c in lists), int, len(lists))
        self.K = int(min(max_candidates, counts.max()))
        usable = counts <= self.K
        table = np.full((len(lists), self.K), n, dtype=np.int64)  # n: a sentinel node at infinity
        cells = np.flatnonzero(usable)
        flat = np.concatenate([np.asarray(lists[c], dtype=np.int64) for c in cells])
        # the slot of each candidate in its cell's row: 0, 1, ... counts - 1
        slot = np.arange(len(flat)) - np.repeat(np.cumsum(counts[cells]) - counts[cells], counts[cells])
        table[np.repeat(cells, counts[cells]), slot] = flat
        self.table, self.usable = table, usable
        self.x = np.append(xy[:, 0], np.inf)
        self.y = np.append(xy[:, 1], np.inf)

    def query(self, points: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """Distances and indices of the two nearest nodes, nearest first, as ``cKDTree.query(points, k=2)``.

        Parameters
        ----------
        points : ndarray, shape (P, 2)
            Metres.

        Returns
        -------
        d : ndarray, shape (P, 2)
            Metres.
        idx : ndarray of int, shape (P, 2)
        """
        p = np.asarray(points, dtype=float)
        ij = np.floor((p - self.lo) / self.cell_m).astype(np.int64)
        inside = (ij[:, 0] >= 0) & (ij[:, 0] < self.shape[0]) & (ij[:, 1] >= 0) & (ij[:, 1] < self.shape[1])
        cell = ij[:, 0] * self.shape[1] + ij[:, 1]
        if inside.all():
            grid = self.usable[cell]
        else:
            cell[~inside] = 0
            grid = inside & self.usable[cell]
        if grid.all():  # the usual case: every point answered by the grid
            return self._from_grid(p, cell)
        d = np.empty((len(p), 2))
        idx = np.empty((len(p), 2), dtype=np.int64)
        g = np.flatnonzero(grid)
        if len(g):
            d[g], idx[g] = self._from_grid(p[g], cell[g])
        rest = np.flatnonzero(~grid)
        d[rest], idx[rest] = self.tree.query(p[rest], k=2)
        return d, idx

    def table_rows(self, poses: NDArray[np.float64], node_phi: NDArray[np.float64], n_sectors: int,
                   steps: int) -> tuple[NDArray[np.int64], NDArray[np.float32]] | None:
        """:meth:`~indoorpose.filters.appearance.ReferenceGraph.table_rows` of poses (P, 3) in one compiled loop
        (the rows and float32 weights of its array code, to the bit), or None when a pose lies where the grid
        leaves the answer to the tree. ``node_phi`` (N,): the nodes' headings. Runs compiled kernels: callers ask
        :func:`~indoorpose.kernels.compiled_kernels` first."""
        from indoorpose.filters._nearest_compiled import grid_table_rows

        P = np.asarray(poses, dtype=float)
        rows, w0, ok = grid_table_rows(
            np.ascontiguousarray(P[:, 0]), np.ascontiguousarray(P[:, 1]), np.ascontiguousarray(P[:, 2]),
            float(self.lo[0]), float(self.lo[1]), float(self.cell_m), self.shape[0], self.shape[1], self.usable,
            self.table, self.x, self.y, node_phi, n_sectors / (2 * math.pi), steps / n_sectors, steps)
        return (rows, w0) if ok else None

    def _from_grid(self, p: NDArray[np.float64], cell: NDArray[np.int64]) -> tuple[NDArray, NDArray]:
        """:meth:`query` of points (G, 2) in usable cells (G,); one compiled loop when the process runs compiled
        kernels (:mod:`indoorpose.kernels`; the same answer)."""
        if compiled_kernels():
            from indoorpose.filters._nearest_compiled import from_grid

            return from_grid(np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1]), cell, self.table,
                             self.x, self.y)
        cand = self.table[cell]  # (G, K)
        dx = self.x[cand] - p[:, 0:1]
        dy = self.y[cand] - p[:, 1:2]
        # the tree's distance: s = dx^2 + dy^2 summed in that order, then its square root
        s = dx * dx + dy * dy
        rows = np.arange(len(p))
        first = np.argmin(s, axis=1)
        s0 = s[rows, first]
        s[rows, first] = np.inf
        second = np.argmin(s, axis=1)
        d = np.sqrt(np.column_stack([s0, s[rows, second]]))
        return d, np.column_stack([cand[rows, first], cand[rows, second]])
