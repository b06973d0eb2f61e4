"""SOC's error of views of 16 sectors (the seed's and the default sector count) as compiled loops that sort in
registers (loaded only when the process runs compiled kernels: :mod:`indoorpose.kernels`).

:mod:`indoorpose.filters.omniview._soc_compiled` sorts a block of views with one pass over memory per
compare-exchange of the network (63 passes for 16 sectors). Here the 16 sector errors of a view are 16 local
variables and the network is written out, one line per compare-exchange (Batcher's odd-even merge network of
:func:`~indoorpose.filters.omniview._soc_compiled.sorting_network` ``(16)``, in its order: a test reads the lines
back and compares them with it), then the running sum and its penalty follow in the same variables. The loop over a
block's ``W`` views has no branch and reads the sector errors with unit stride, so LLVM runs it in SIMD lanes
(8 views per AVX2 instruction): the lock check's 56,000 views take a quarter of the time of the block code.

The errors are the array code's to the bit: the same float32 sector errors in the same operations, the same sorted
values (sorting the same values gives the same sorted values, whatever the algorithm), summed in float64 in the
same order. A compare-exchange keeps both values when they do not compare (a NaN), so a view with a NaN sector
has a NaN sum and gets NaN, as the array code's sort and argmin give it. Hand-unrolled because Numba has no
vector type and no loop unrolling of its own over array indices that would keep 16 values in registers.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["W", "lane_table", "lane_soc_errors16", "soc_errors16", "blended_soc_errors16"]

#: views sorted together, one per SIMD lane position of the unrolled loop
W = 32


def lane_table(views: np.ndarray) -> np.ndarray:
    """Views (M, 16, 3) float32 as blocks of ``W`` (ceil(M / W), 16, 3, W), one view per last index (the padding
    views are zero): the layout :func:`lane_soc_errors16` reads with unit stride."""
    m = len(views)
    b = -(-m // W)
    pad = np.zeros((b * W, 16, 3), np.float32)
    pad[:m] = views
    return np.ascontiguousarray(pad.reshape(b, W, 16, 3).transpose(0, 2, 3, 1))


@numba.njit(cache=True)
def _sorted_soc16(e, c, roots, res):
    """SOC ``res`` (W,) float64 of the block's sector errors ``e`` (16, W) float32: sorted by the network, then
    ``min_k (c + mean of the k smallest) * roots[k - 1] - c`` (the sums in float64), NaN where a sector is NaN."""
    for v in range(W):
        x0 = e[0, v]
        x1 = e[1, v]
        x2 = e[2, v]
        x3 = e[3, v]
        x4 = e[4, v]
        x5 = e[5, v]
        x6 = e[6, v]
        x7 = e[7, v]
        x8 = e[8, v]
        x9 = e[9, v]
        x10 = e[10, v]
        x11 = e[11, v]
        x12 = e[12, v]
        x13 = e[13, v]
        x14 = e[14, v]
        x15 = e[15, v]
        x0, x1 = (x0, x1) if x0 < x1 else (x1, x0)
        x2, x3 = (x2, x3) if x2 < x3 else (x3, x2)
        x4, x5 = (x4, x5) if x4 < x5 else (x5, x4)
        x6, x7 = (x6, x7) if x6 < x7 else (x7, x6)
        x8, x9 = (x8, x9) if x8 < x9 else (x9, x8)
        x10, x11 = (x10, x11) if x10 < x11 else (x11, x10)
        x12, x13 = (x12, x13) if x12 < x13 else (x13, x12)
        x14, x15 = (x14, x15) if x14 < x15 else (x15, x14)
        x0, x2 = (x0, x2) if x0 < x2 else (x2, x0)
        x1, x3 = (x1, x3) if x1 < x3 else (x3, x1)
        x4, x6 = (x4, x6) if x4 < x6 else (x6, x4)
        x5, x7 = (x5, x7) if x5 < x7 else (x7, x5)
        x8, x10 = (x8, x10) if x8 < x10 else (x10, x8)
        x9, x11 = (x9, x11) if x9 < x11 else (x11, x9)
        x12, x14 = (x12, x14) if x12 < x14 else (x14, x12)
        x13, x15 = (x13, x15) if x13 < x15 else (x15, x13)
        x1, x2 = (x1, x2) if x1 < x2 else (x2, x1)
        x5, x6 = (x5, x6) if x5 < x6 else (x6, x5)
        x9, x10 = (x9, x10) if x9 < x10 else (x10, x9)
        x13, x14 = (x13, x14) if x13 < x14 else (x14, x13)
        x0, x4 = (x0, x4) if x0 < x4 else (x4, x0)
        x1, x5 = (x1, x5) if x1 < x5 else (x5, x1)
        x2, x6 = (x2, x6) if x2 < x6 else (x6, x2)
        x3, x7 = (x3, x7) if x3 < x7 else (x7, x3)
        x8, x12 = (x8, x12) if x8 < x12 else (x12, x8)
        x9, x13 = (x9, x13) if x9 < x13 else (x13, x9)
        x10, x14 = (x10, x14) if x10 < x14 else (x14, x10)
        x11, x15 = (x11, x15) if x11 < x15 else (x15, x11)
        x2, x4 = (x2, x4) if x2 < x4 else (x4, x2)
        x3, x5 = (x3, x5) if x3 < x5 else (x5, x3)
        x10, x12 = (x10, x12) if x10 < x12 else (x12, x10)
        x11, x13 = (x11, x13) if x11 < x13 else (x13, x11)
        x1, x2 = (x1, x2) if x1 < x2 else (x2, x1)
        x3, x4 = (x3, x4) if x3 < x4 else (x4, x3)
        x5, x6 = (x5, x6) if x5 < x6 else (x6, x5)
        x9, x10 = (x9, x10) if x9 < x10 else (x10, x9)
        x11, x12 = (x11, x12) if x11 < x12 else (x12, x11)
        x13, x14 = (x13, x14) if x13 < x14 else (x14, x13)
        x0, x8 = (x0, x8) if x0 < x8 else (x8, x0)
        x1, x9 = (x1, x9) if x1 < x9 else (x9, x1)
        x2, x10 = (x2, x10) if x2 < x10 else (x10, x2)
        x3, x11 = (x3, x11) if x3 < x11 else (x11, x3)
        x4, x12 = (x4, x12) if x4 < x12 else (x12, x4)
        x5, x13 = (x5, x13) if x5 < x13 else (x13, x5)
        x6, x14 = (x6, x14) if x6 < x14 else (x14, x6)
        x7, x15 = (x7, x15) if x7 < x15 else (x15, x7)
        x4, x8 = (x4, x8) if x4 < x8 else (x8, x4)
        x5, x9 = (x5, x9) if x5 < x9 else (x9, x5)
        x6, x10 = (x6, x10) if x6 < x10 else (x10, x6)
        x7, x11 = (x7, x11) if x7 < x11 else (x11, x7)
        x2, x4 = (x2, x4) if x2 < x4 else (x4, x2)
        x3, x5 = (x3, x5) if x3 < x5 else (x5, x3)
        x6, x8 = (x6, x8) if x6 < x8 else (x8, x6)
        x7, x9 = (x7, x9) if x7 < x9 else (x9, x7)
        x10, x12 = (x10, x12) if x10 < x12 else (x12, x10)
        x11, x13 = (x11, x13) if x11 < x13 else (x13, x11)
        x1, x2 = (x1, x2) if x1 < x2 else (x2, x1)
        x3, x4 = (x3, x4) if x3 < x4 else (x4, x3)
        x5, x6 = (x5, x6) if x5 < x6 else (x6, x5)
        x7, x8 = (x7, x8) if x7 < x8 else (x8, x7)
        x9, x10 = (x9, x10) if x9 < x10 else (x10, x9)
        x11, x12 = (x11, x12) if x11 < x12 else (x12, x11)
        x13, x14 = (x13, x14) if x13 < x14 else (x14, x13)
        s = np.float64(x0)
        best = (c + s) * roots[0] - c
        s += np.float64(x1)
        t = (c + s / 2) * roots[1] - c
        best = t if t < best else best
        s += np.float64(x2)
        t = (c + s / 3) * roots[2] - c
        best = t if t < best else best
        s += np.float64(x3)
        t = (c + s / 4) * roots[3] - c
        best = t if t < best else best
        s += np.float64(x4)
        t = (c + s / 5) * roots[4] - c
        best = t if t < best else best
        s += np.float64(x5)
        t = (c + s / 6) * roots[5] - c
        best = t if t < best else best
        s += np.float64(x6)
        t = (c + s / 7) * roots[6] - c
        best = t if t < best else best
        s += np.float64(x7)
        t = (c + s / 8) * roots[7] - c
        best = t if t < best else best
        s += np.float64(x8)
        t = (c + s / 9) * roots[8] - c
        best = t if t < best else best
        s += np.float64(x9)
        t = (c + s / 10) * roots[9] - c
        best = t if t < best else best
        s += np.float64(x10)
        t = (c + s / 11) * roots[10] - c
        best = t if t < best else best
        s += np.float64(x11)
        t = (c + s / 12) * roots[11] - c
        best = t if t < best else best
        s += np.float64(x12)
        t = (c + s / 13) * roots[12] - c
        best = t if t < best else best
        s += np.float64(x13)
        t = (c + s / 14) * roots[13] - c
        best = t if t < best else best
        s += np.float64(x14)
        t = (c + s / 15) * roots[14] - c
        best = t if t < best else best
        s += np.float64(x15)
        t = (c + s / 16) * roots[15] - c
        best = t if t < best else best
        res[v] = best if s == s else np.nan


@numba.njit(cache=True)
def _roots():
    """``sqrt(16 / k)`` for k = 1..16 (16,), as the array code computes them."""
    return np.array([math.sqrt(16 / (k + 1)) for k in range(16)])


@numba.njit(cache=True)
def _view_buffers(m):
    """The buffers of a kernel over ``m`` views one at a time: ``sqrt(16 / k)`` (16,), a block's sector errors
    (16, W) float32 (zeros: a last partial block sorts the previous block's leftovers too, unread), its SOC (W,),
    the output (m,) and a view's 48 channel differences float32."""
    return _roots(), np.zeros((16, W), np.float32), np.empty(W), np.empty(m), np.empty(48, np.float32)


@numba.njit(cache=True)
def _sector_errors(a, e, v):
    """Column ``v`` of the block's sector errors ``e`` from a view's 48 channel differences ``a``: in float32, as
    the array code, ``((|d0| + |d1|) + |d2|) * (1/3)``."""
    third = np.float32(1.0 / 3.0)
    for j in range(16):
        e[j, v] = ((a[3 * j] + a[3 * j + 1]) + a[3 * j + 2]) * third


@numba.njit(cache=True)
def lane_soc_errors16(lanes, observed, c, m):
    """SOC errors (m,) of the first ``m`` views of a :func:`lane_table` ``lanes`` (B, 16, 3, W) float32 against
    ``observed`` (16, 3) float32 (``E = min_k (c + mean of the k smallest e_j) sqrt(16 / k) - c``, ``e_j`` the mean
    absolute difference of sector j over its 3 channels)."""
    third = np.float32(1.0 / 3.0)
    roots = _roots()
    e = np.empty((16, W), np.float32)
    res = np.empty(W)
    out = np.empty(lanes.shape[0] * W)
    for b in range(lanes.shape[0]):
        block = lanes[b]
        for j in range(16):
            t0, t1, t2 = block[j, 0], block[j, 1], block[j, 2]
            o0, o1, o2 = observed[j, 0], observed[j, 1], observed[j, 2]
            ej = e[j]
            for v in range(W):
                # float32, as the array code: (|d0| + |d1|) + |d2|, times 1/3 in float32
                ej[v] = ((abs(t0[v] - o0) + abs(t1[v] - o1)) + abs(t2[v] - o2)) * third
        _sorted_soc16(e, c, roots, res)
        out[b * W:(b + 1) * W] = res
    return out[:m]


@numba.njit(cache=True)
def soc_errors16(expected, observed, c):
    """SOC errors (M,) of views ``expected`` (M, 16, 3) float32 against ``observed`` (16, 3) float32 (as
    :func:`lane_soc_errors16`)."""
    m = expected.shape[0]
    roots, e, res, out, a = _view_buffers(m)
    obs = observed.reshape(48)
    for start in range(0, m, W):
        nb = min(W, m - start)
        for v in range(nb):
            view = expected[start + v].reshape(48)
            for q in range(48):  # the view's 48 channels at once (SIMD)
                a[q] = abs(view[q] - obs[q])
            _sector_errors(a, e, v)
        _sorted_soc16(e, c, roots, res)
        out[start:start + nb] = res[:nb]
    return out


@numba.njit(cache=True)
def blended_soc_errors16(table, rows, w0, observed, c):
    """SOC errors (P,) of the views ``g1 + w0 (g0 - g1)`` blended from rows ``rows[:, 0]`` (g0) and ``rows[:, 1]``
    (g1) of ``table`` (R, 48) float32 with weights ``w0`` (P,) float32 against ``observed`` (16, 3) float32
    (:func:`~indoorpose.filters.omniview._soc_compiled.blended_soc_errors` for 16 sectors)."""
    m = rows.shape[0]
    roots, e, res, out, a = _view_buffers(m)
    obs = observed.reshape(48)
    for start in range(0, m, W):
        nb = min(W, m - start)
        for v in range(nb):
            i = start + v
            g0, g1, w = table[rows[i, 0]], table[rows[i, 1]], w0[i]
            for q in range(48):  # the view's 48 channels at once (SIMD)
                a[q] = abs((g1[q] + w * (g0[q] - g1[q])) - obs[q])
            _sector_errors(a, e, v)
        _sorted_soc16(e, c, roots, res)
        out[start:start + nb] = res[:nb]
    return out
