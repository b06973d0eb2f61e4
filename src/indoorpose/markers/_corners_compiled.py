"""The edge-fitted corners of :func:`indoorpose.markers.corners.refine_corners_edges` as scalar loops compiled by Numba
(loaded only when the process runs compiled kernels: :mod:`indoorpose.kernels`; as NumPy array code they spent
3 ms per frame in call overhead, one marker at a time). The algorithm is described in :mod:`indoorpose.markers.corners`.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["refine"]


@numba.njit(cache=True)
def _sample(gray, x, y):
    """Bilinear grey level at ``(x, y)`` (pixel centres at integers); NaN outside the image."""
    h, w = gray.shape
    if not (0.0 <= x <= w - 1 and 0.0 <= y <= h - 1):
        return np.nan
    x0 = min(int(x), w - 2)
    y0 = min(int(y), h - 2)
    fx, fy = x - x0, y - y0
    a, b = float(gray[y0, x0]), float(gray[y0, x0 + 1])
    c, d = float(gray[y0 + 1, x0]), float(gray[y0 + 1, x0 + 1])
    top = a + fx * (b - a)
    return top + fy * (c + fx * (d - c) - top)


@numba.njit(cache=True)
def _edge_offset(gray, px, py, nx, ny, half, passes, prof, g):
    """The edge's offset along the outward normal (nx, ny) from (px, py): the gradient-weighted mean position of the
    rising grey levels across a profile of ``len(prof)`` samples over +-``half`` px, re-centred ``passes`` times.
    Returns ``(offset px, weight, valid)``; invalid when the profile leaves the image or has no rising edge."""
    p = prof.shape[0]
    off = 0.0
    wsum = 0.0
    for _ in range(passes):
        for i in range(p):
            r = off - half + 2.0 * half * i / (p - 1)
            v = _sample(gray, px + r * nx, py + r * ny)
            if v != v:
                return off, 0.0, False
            prof[i] = v
        # dark border inside, white quiet zone outside: the grey level rises outward
        for i in range(p - 1):
            g[i] = prof[i + 1] - prof[i]
        base = np.median(g)
        wsum = 0.0
        acc = 0.0
        for i in range(p - 1):
            gi = g[i] - base
            if gi > 0.0:
                rm = off - half + 2.0 * half * (i + 0.5) / (p - 1)
                wsum += gi
                acc += gi * rm
        if not wsum > 1e-6:
            return off, 0.0, False
        off = acc / wsum
    return off, wsum, True


@numba.njit(cache=True)
def _fit_line(pts, wts):
    """Weighted total least squares of the edge points (m, 2): ``(nx, ny, c, scatter)`` with nx x + ny y = c and the
    weighted RMS distance of the points from the line (the normal is the direction of least spread)."""
    W = wts.sum()
    mx, my = (wts * pts[:, 0]).sum() / W, (wts * pts[:, 1]).sum() / W
    sxx = sxy = syy = 0.0
    for j in range(pts.shape[0]):
        ex, ey = pts[j, 0] - mx, pts[j, 1] - my
        sxx += wts[j] * ex * ex
        sxy += wts[j] * ex * ey
        syy += wts[j] * ey * ey
    ang = 0.5 * math.atan2(2.0 * sxy, sxx - syy)  # direction of largest spread
    lx, ly = -math.sin(ang), math.cos(ang)
    scatter = math.sqrt(max(sxx * lx * lx + 2.0 * sxy * lx * ly + syy * ly * ly, 0.0) / W)
    return lx, ly, lx * mx + ly * my, scatter


@numba.njit(cache=True)
def _corners_of(lines, Qk, new):
    """The quad's corners (into ``new`` (4, 2)) where its sides' lines meet (corner i on sides i - 1 and i):
    ``(ok, largest move from Qk (4, 2) in px)``; not ok for parallel sides."""
    moved = 0.0
    for i in range(4):
        a1, b1, c1 = lines[(i + 3) % 4, 0], lines[(i + 3) % 4, 1], lines[(i + 3) % 4, 2]
        a2, b2, c2 = lines[i, 0], lines[i, 1], lines[i, 2]
        det = a1 * b2 - b1 * a2
        if abs(det) < 1e-6:
            return False, moved
        new[i, 0] = (c1 * b2 - c2 * b1) / det
        new[i, 1] = (a1 * c2 - a2 * c1) / det
        moved = max(moved, math.hypot(new[i, 0] - Qk[i, 0], new[i, 1] - Qk[i, 1]))
    return True, moved


@numba.njit(cache=True)
def _convex(quad):
    """Whether the quad (4, 2) is convex and turns one way (no zero or reversed cross products)."""
    sign = 0.0
    for i in range(4):
        e1x, e1y = quad[(i + 1) % 4, 0] - quad[i, 0], quad[(i + 1) % 4, 1] - quad[i, 1]
        e2x, e2y = quad[(i + 2) % 4, 0] - quad[(i + 1) % 4, 0], quad[(i + 2) % 4, 1] - quad[(i + 1) % 4, 1]
        cr = e1x * e2y - e1y * e2x
        if cr == 0.0 or (sign != 0.0 and cr * sign < 0):
            return False
        sign = cr
    return True


@numba.njit(cache=True)
def _side_line(gray, Qk, s, L, half, cx, cy, m, passes, prof, g, pts, wts, lines):
    """Fit side ``s`` of the quad Qk (4, 2) to its edge into ``lines[s]``; False when fewer than half its
    ``m`` profiles found the edge or the points scatter by 0.5 px or more."""
    ax, ay = Qk[s, 0], Qk[s, 1]
    bx, by = Qk[(s + 1) % 4, 0], Qk[(s + 1) % 4, 1]
    dx, dy = (bx - ax) / L, (by - ay) / L
    nx, ny = dy, -dx
    if nx * (ax - cx) + ny * (ay - cy) < 0:  # outward
        nx, ny = -nx, -ny
    t0 = min(0.45, (half + 1.5) / L)  # keep away from the rounded corners
    n_valid = 0
    for j in range(m):
        t = t0 + (1.0 - 2.0 * t0) * j / (m - 1)
        px, py = ax + t * (bx - ax), ay + t * (by - ay)
        off, wsum, valid = _edge_offset(gray, px, py, nx, ny, half, passes, prof, g)
        pts[j, 0], pts[j, 1] = px + off * nx, py + off * ny
        wts[j] = wsum if valid else 0.0
        n_valid += valid
    if n_valid < m // 2:
        return False
    lx, ly, c, scatter = _fit_line(pts, wts)
    if not scatter < 0.5:
        return False
    lines[s, 0], lines[s, 1], lines[s, 2] = lx, ly, c
    return True


@numba.njit(cache=True)
def refine(gray, Q, cells, samples, profile_points, passes, min_cell_px):
    """``(corners (K, 4, 2), refined (K,))``: see :func:`indoorpose.markers.corners.refine_corners_edges`."""
    K = Q.shape[0]
    out = Q.copy()
    ok = np.zeros(K, np.bool_)
    m, p = samples, profile_points
    prof = np.empty(p)
    g = np.empty(p - 1)
    pts = np.empty((m, 2))
    wts = np.empty(m)
    lines = np.empty((4, 3))  # (nx, ny, c): nx x + ny y = c
    new = np.empty((4, 2))
    for k in range(K):
        L = np.empty(4)
        for s in range(4):
            L[s] = math.hypot(Q[k, (s + 1) % 4, 0] - Q[k, s, 0], Q[k, (s + 1) % 4, 1] - Q[k, s, 1])
        cell = L.min() / cells[k]
        if not cell >= min_cell_px:
            continue
        half = min(max(0.8 * cell, 1.5), 6.0)
        cx = 0.25 * (Q[k, 0, 0] + Q[k, 1, 0] + Q[k, 2, 0] + Q[k, 3, 0])
        cy = 0.25 * (Q[k, 0, 1] + Q[k, 1, 1] + Q[k, 2, 1] + Q[k, 3, 1])
        good = True
        for s in range(4):
            if not _side_line(gray, Q[k], s, L[s], half, cx, cy, m, passes, prof, g, pts, wts, lines):
                good = False
                break
        if not good:
            continue
        good, moved = _corners_of(lines, Q[k], new)
        if good and moved < max(1.0, 0.5 * cell) and _convex(new):
            out[k] = new
            ok[k] = True
    return out, ok
