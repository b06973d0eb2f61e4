"""SOC's error of many expected views against one observed view (:func:`indoorpose.filters.omniview.observation.
observation_errors`) as one loop compiled by Numba (loaded only when the process runs compiled kernels:
:mod:`indoorpose.kernels`).

The array code makes the differences (views x sectors x 3), their per-sector means, sorts every view's sectors and
takes a running sum: five passes over arrays of 6,200 views at each filter step and of 56,000 views (every node at
16 headings) at each lock check. The loop does one view at a time in registers, in the same float32 and float64
operations in the same order, so the errors are the array code's to the last bit (sorting the same values gives
the same sorted values, whatever the algorithm). The sort is Batcher's odd-even merge network (63 compare-exchanges
for 16 sectors, each a min and a max without a branch): an insertion sort's mispredicted branches made it 10x slower
on views whose sectors come in no order. Views of 16 sectors (the default) run the kernels of
:mod:`indoorpose.filters.omniview._soc16_compiled` instead, which keep a view's sectors in registers.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numba
import numpy as np

__all__ = ["soc_errors", "blended_soc_errors", "sorting_network"]


@lru_cache(maxsize=8)
def sorting_network(n: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Batcher's odd-even merge sort for ``n`` values padded to ``size``, the next power of two: the compared
    positions ``(first (C,), second (C,))``, smaller value to ``first``, and ``size`` (made once per ``n``: every
    filter step and lock check asks; the arrays are read, never written)."""
    size = 1 << max(n - 1, 0).bit_length()
    pairs = []
    p = 1
    while p < size:
        k = p
        while k >= 1:
            for j in range(k % p, size - k, 2 * k):
                for i in range(min(k, size - j - k)):
                    if (i + j) // (2 * p) == (i + j + k) // (2 * p):
                        pairs.append((i + j, i + j + k))
            k //= 2
        p *= 2
    a = np.array([q[0] for q in pairs], np.int64)
    b = np.array([q[1] for q in pairs], np.int64)
    return a, b, size


#: views handled together: each step of the network runs over a block's views at once (in SIMD lanes)
BLOCK = 256


@numba.njit(cache=True)
def _buffers(size, n):
    """A block's sector errors (size, BLOCK) float32 (sector x view: a step of the network is a loop over a row pair;
    float32, which the sector errors are - the array code widens them to float64 before sorting: the same values in
    the same order - the padding at infinity), its running sums and minima (BLOCK,), and ``sqrt(n / k)`` (n,)."""
    e = np.full((size, BLOCK), np.inf, dtype=np.float32)
    roots = np.array([math.sqrt(n / (k + 1)) for k in range(n)])
    return e, np.empty(BLOCK), np.empty(BLOCK), roots


@numba.njit(cache=True)
def _finish(e, nb, n, c, first, second, roots, cs, best, out, start):
    """SOC of the block's ``nb`` views from their sector errors ``e`` (size, BLOCK) float32 into
    ``out[start:start + nb]`` (the sums in float64):
    the network sorts each column, then the running mean of the k smallest and its penalty."""
    for q in range(first.shape[0]):
        ra, rb = e[first[q]], e[second[q]]
        for v in range(nb):
            x, y = ra[v], rb[v]
            ra[v] = x if x < y else y
            rb[v] = y if x < y else x
    for v in range(nb):
        cs[v] = 0.0
        best[v] = math.inf
    for k in range(n):
        row = e[k]
        scale = roots[k]
        for v in range(nb):
            cs[v] += np.float64(row[v])
            t = (c + cs[v] / (k + 1)) * scale - c
            best[v] = t if t < best[v] else best[v]
    for v in range(nb):
        out[start + v] = best[v]
    # a NaN sector: the array code's sort puts it last and its argmin takes it (all rows: the network may have
    # moved it among the padding)
    for j in range(e.shape[0]):
        for v in range(nb):
            if e[j, v] != e[j, v]:
                out[start + v] = np.nan
    for j in range(n, e.shape[0]):  # the padding back at infinity for the next block (the sort moved values in)
        for v in range(nb):
            e[j, v] = np.inf


@numba.njit(cache=True)
def soc_errors(expected, observed, c, first, second, size):
    """``E = min_k (c + mean of the k smallest e_j) sqrt(n / k) - c`` (M,) of views ``expected`` (M, n, 3) float32
    against ``observed`` (n, 3) float32, ``e_j`` the mean absolute difference of sector j over its 3 channels;
    ``first, second, size``: :func:`sorting_network` of ``n``."""
    m, n = expected.shape[0], expected.shape[1]
    third = np.float32(1.0 / 3.0)
    out = np.empty(m)
    e, cs, best, roots = _buffers(size, n)
    for start in range(0, m, BLOCK):
        nb = min(BLOCK, m - start)
        for v in range(nb):
            view = expected[start + v]
            for j in range(n):
                # float32, as the array code: (|d0| + |d1|) + |d2|, times 1/3 in float32
                a = abs(view[j, 0] - observed[j, 0]) + abs(view[j, 1] - observed[j, 1])
                a = a + abs(view[j, 2] - observed[j, 2])
                e[j, v] = a * third
        _finish(e, nb, n, c, first, second, roots, cs, best, out, start)
    return out


@numba.njit(cache=True)
def blended_soc_errors(table, rows, w0, observed, c, first, second, size):
    """:func:`soc_errors` of the views ``g1 + w0 (g0 - g1)`` blended from rows ``rows[:, 0]`` (g0) and
    ``rows[:, 1]`` (g1) of ``table`` (R, n * 3) float32 with weights ``w0`` (P,) float32 (the expected views of
    :meth:`indoorpose.filters.appearance.ReferenceGraph.expected`, in its float32 operations), without making
    them."""
    m, n = rows.shape[0], observed.shape[0]
    third = np.float32(1.0 / 3.0)
    out = np.empty(m)
    e, cs, best, roots = _buffers(size, n)
    for start in range(0, m, BLOCK):
        nb = min(BLOCK, m - start)
        for v in range(nb):
            i = start + v
            g0, g1, w = table[rows[i, 0]], table[rows[i, 1]], w0[i]
            for j in range(n):
                a = np.float32(0.0)
                for ch in range(3):
                    q = 3 * j + ch
                    x = g1[q] + w * (g0[q] - g1[q])
                    a = abs(x - observed[j, ch]) if ch == 0 else a + abs(x - observed[j, ch])
                e[j, v] = a * third
        _finish(e, nb, n, c, first, second, roots, cs, best, out, start)
    return out
