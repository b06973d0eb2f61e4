"""The regular case of :func:`indoorpose.solvers.ranging.srls`, compiled.

With 20 anchors the arithmetic of SRLS takes a few microseconds; written with NumPy, the ~40
small array calls of the normalization, the scatter decomposition, the secular equation and the
residuals take 230 us. This module runs the same steps as ``ranging.srls`` and
``ranging._secular_solve`` (the readable reference; the tests check that both agree) compiled by
Numba, for anchors that span their space and are not nearly flat, when the root of the secular
equation lies away from the pole. Every other case (degenerate or nearly flat anchors, the hard
case, a near hard case with two candidates) returns ``ok = False`` and is solved by the general
code. Compiled on first use and cached on disk.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["srls_regular"]

_EPS4 = 4 * float(np.finfo(float).eps)


@numba.njit(cache=True)
def _phi(lam, a_q, b_q, mu_s, a_s):
    # phi = y^T D y + 2 f^T y = sum mu c^2 + 2 beta c;  phi' = -2 sum (beta + mu alpha)^2 / (1 + lambda mu)^3
    c_q = a_q - lam * b_q
    p = 2.0 * b_q * c_q
    dp = -2.0 * b_q * b_q
    for j in range(mu_s.shape[0]):
        den = 1.0 + lam * mu_s[j]
        c = a_s[j] / den
        p += mu_s[j] * c * c
        g = mu_s[j] * a_s[j]
        dp -= 2.0 * g * g / (den * den * den)
    return p, dp


@numba.njit(cache=True)
def _normalized(X, w):
    """The weighted centroid, the RMS spread about it, the anchors centred and scaled by it, and their weighted
    scatter: ``(sum w, c0 (d,), scale, Xs (n, d), S (d, d))``."""
    n, d = X.shape
    wsum = 0.0
    c0 = np.zeros(d)
    for i in range(n):
        wsum += w[i]
        for a in range(d):
            c0[a] += w[i] * X[i, a]
    c0 /= wsum
    Xc = X - c0
    spread = 0.0
    for i in range(n):
        for a in range(d):
            spread += w[i] * Xc[i, a] * Xc[i, a]
    scale = math.sqrt(spread / wsum)
    if scale == 0.0:
        scale = 1.0
    Xs = Xc / scale
    S = np.zeros((d, d))
    for i in range(n):
        for a in range(d):
            for c in range(d):
                S[a, c] += w[i] * Xs[i, a] * Xs[i, c]
    return wsum, c0, scale, Xs, S


@numba.njit(cache=True)
def _left_bracket(a_q, b_q, mu_s, a_s, lo_edge):
    """A point left of the secular equation's root (phi > 0) inside the interval, or phi = 0 at 0:
    ``(found, x, phi, phi', right_at_zero)``; not found is the hard case; ``right_at_zero``: 0 is right of the
    root (phi(0) < 0), a bracket for the Newton iteration."""
    x = 0.0
    p, dp = _phi(0.0, a_q, b_q, mu_s, a_s)
    right_at_zero = p < 0
    have_lo = p > 0
    if p < 0 and dp < 0:
        # one Newton step from the right overshoots to the left of the root (convexity)
        xn = -p / dp
        if xn > lo_edge:
            pn, dn = _phi(xn, a_q, b_q, mu_s, a_s)
            if pn > 0:
                have_lo, x, p, dp = True, xn, pn, dn
    if not have_lo and p < 0:
        for j in range(1, 17):
            lam = lo_edge * (1.0 - 10.0 ** (-j))
            pj, dj = _phi(lam, a_q, b_q, mu_s, a_s)
            if pj > 0:
                have_lo, x, p, dp = True, lam, pj, dj
                break
    return have_lo or p == 0.0, x, p, dp, right_at_zero


@numba.njit(cache=True)
def _newton_from_left(x, p, dp, a_q, b_q, mu_s, a_s, have_hi):
    """The root of the secular equation by Newton from the left (phi is convex there), bisection against the right
    bracket (0 when ``have_hi``, else the first point found right of the root) when a step overshoots it."""
    hi = 0.0
    for _ in range(300):
        if p == 0.0 or not dp < 0:
            break
        xn = x - p / dp
        if have_hi and not xn < hi:
            xn = 0.5 * (x + hi)
        if abs(xn - x) <= _EPS4 * (1.0 + abs(x)):
            return xn
        pn, dn = _phi(xn, a_q, b_q, mu_s, a_s)
        if pn > 0:
            x, p, dp = xn, pn, dn
        elif pn < 0:
            hi = xn
            have_hi = True
        else:
            return xn
    return x


@numba.njit(cache=True)
def _range_residuals(pos, X, r, w):
    """The SRLS cost ``sum w (|s - x|^2 - r^2)^2`` and the range residuals ``|s - x| - r`` (n,) at ``pos``."""
    n, d = X.shape
    res = np.empty(n)
    cost = 0.0
    for i in range(n):
        d2 = 0.0
        for a in range(d):
            t = pos[a] - X[i, a]
            d2 += t * t
        e = d2 - r[i] * r[i]
        cost += w[i] * e * e
        res[i] = math.sqrt(d2) - r[i]
    return cost, res


@numba.njit(cache=True)
def srls_regular(X, r, w, rank_tol, near_flat):
    """SRLS for anchors ``X`` (n, d), ranges ``r`` (n,), weights ``w`` (n,) in the regular case.

    Returns ``(ok, position (d,), multiplier, cost, range_residuals (n,))``; ``ok`` is False when
    the general code must solve the problem (see the module docstring).
    """
    n, d = X.shape
    wsum, c0, scale, Xs, S = _normalized(X, w)
    rs = r / scale
    lam_c, E = np.linalg.eigh(S)
    sv_max = math.sqrt(max(lam_c[d - 1], 0.0))
    sv_min = math.sqrt(max(lam_c[0], 0.0))
    if not (sv_min > rank_tol * max(sv_max, 1e-300)) or sv_min < near_flat * sv_max:
        return False, np.full(d, np.nan), np.nan, np.nan, np.zeros(n)
    # _secular_solve: alpha = V^T A^T W b, beta = V^T f with f = (0, ..., 0, -1/2)
    wb = np.empty(n)
    for i in range(n):
        pp = 0.0
        for a in range(d):
            pp += Xs[i, a] * Xs[i, a]
        wb[i] = w[i] * (rs[i] * rs[i] - pp)
    sq = np.sqrt(lam_c)
    Ptwb = Xs.T @ wb
    a_s = -(E.T @ Ptwb) / sq
    a_q = wb.sum() / math.sqrt(wsum)
    b_q = -0.5 / math.sqrt(wsum)
    mu_s = 0.25 / lam_c
    mmax = mu_s.max()
    lo_edge = -1.0 / mmax
    found, x, p, dp, right_at_zero = _left_bracket(a_q, b_q, mu_s, a_s, lo_edge)
    if not found:
        return False, np.full(d, np.nan), np.nan, np.nan, np.zeros(n)  # the hard case
    x = _newton_from_left(x, p, dp, a_q, b_q, mu_s, a_s, right_at_zero)
    if 1.0 + x * mmax < 1e-6:
        return False, np.full(d, np.nan), np.nan, np.nan, np.zeros(n)  # near hard case: two candidates
    # y = V c: s = E l^(-1/2) c_s / 2 with c_s = alpha_s / (1 + lambda mu_s)
    c_s = a_s / (1.0 + x * mu_s)
    pos = (E @ (c_s / (2.0 * sq))) * scale + c0
    cost, res = _range_residuals(pos, X, r, w)
    return True, pos, x / (scale * scale), cost, res
