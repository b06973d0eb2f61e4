"""Sub-pixel corners of square markers: lines fitted to the four outer edges, intersected.

A symmetric blur does not move a straight edge, but it rounds a corner: corner detectors that
work in a window around the corner (``cv2.cornerSubPix``, OpenCV's ``CORNER_REFINE_SUBPIX``) are
pulled inwards, by 0.2 px at a blur of 0.5 px and by 0.9 px at 2 px on our renders, and the
threshold-boundary corners of AprilTag 3 scatter by 0.4 px. Fitting a line to each side's edge,
away from the corners, and intersecting neighbouring lines is unbiased at any blur (0.08-0.12 px
RMS on renders at blur up to 1 px; ``benchmarks/corner_accuracy.py``). Neither OpenCV nor the
AprilTag library refines corners it did not find itself this way, so it is written here, as a
loop compiled by Numba (as NumPy array code it spent 3 ms per frame in call overhead).

Along each side, ``samples`` points between the corners each read a grey profile of
``profile_points`` values along the outward normal, spanning at most 0.8 of a marker cell either
way (within the black border and the white quiet zone, so no other edge of the marker is seen).
The edge is the centroid of the profile's dark-to-light derivative above its median (the median
is the slope that shading adds to the whole profile); two passes re-centre the profile on it. A
side's line is the weighted total-least-squares fit of its edge points. A marker keeps its input
corners when it is too small (cells under ``min_cell_px``), its profiles leave the image, or the
fit is not convincing (too few edge points, scatter over 0.5 px, a corner moving more than half a
cell, a non-convex result).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["refine_corners_edges", "refine_corners_subpix"]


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
def _refine(gray, Q, cells, samples, profile_points, passes, min_cell_px):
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


def refine_corners_edges(
    gray: NDArray[np.uint8],
    quads: ArrayLike,
    cells_across: ArrayLike,
    *,
    samples: int = 16,
    profile_points: int = 31,
    passes: int = 2,
    min_cell_px: float = 1.5,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Refine marker corners by fitting lines to the outer edges of their black borders.

    Parameters
    ----------
    gray : ndarray, shape (H, W), uint8
    quads : array_like, shape (K, 4, 2)
        Corners in pixels (OpenCV convention), in order around each marker (TL, TR, BR, BL).
    cells_across : array_like, shape (K,) or scalar
        Cells across each marker's black square, border included (8 for tag36h11, 6 for 4x4 ArUco).
    samples : int
        Edge points per side (at least 4).
    profile_points : int
        Grey levels read along each profile (at least 5).
    passes : int
        Profile re-centring passes.
    min_cell_px : float
        Markers with smaller cells are returned unchanged.

    Returns
    -------
    corners : ndarray, shape (K, 4, 2)
        Refined corners (the input corners where ``refined`` is False).
    refined : ndarray, shape (K,), bool
    """
    Q = np.ascontiguousarray(np.asarray(quads, dtype=float).reshape(-1, 4, 2))
    if len(Q) == 0:
        return Q.copy(), np.zeros(0, bool)
    if samples < 4 or profile_points < 5 or passes < 1:
        raise ValueError("samples >= 4, profile_points >= 5 and passes >= 1 are needed")
    cells = np.ascontiguousarray(np.broadcast_to(np.asarray(cells_across, dtype=float), (len(Q),)))
    img = np.ascontiguousarray(gray, dtype=np.uint8)
    return _refine(img, Q, cells, int(samples), int(profile_points), int(passes), float(min_cell_px))


def refine_corners_subpix(gray: NDArray[np.uint8], quads: ArrayLike, cells_across: ArrayLike,
                          *, window_fraction: float = 0.8, min_window_px: int = 2) -> tuple[NDArray[np.float64],
                                                                                            NDArray[np.bool_]]:
    """``cv2.cornerSubPix`` with a window scaled to each marker's cell (the alternative measured in the benchmarks).

    The half-window is ``floor(window_fraction * cell)`` (at most 5 px), so it stays inside the
    black border and the quiet zone; markers needing a window under ``min_window_px`` are left as
    they are, and so is a corner that moves more than half a cell.

    Parameters
    ----------
    gray : ndarray, shape (H, W), uint8
    quads : array_like, shape (K, 4, 2)
    cells_across : array_like, shape (K,) or scalar

    Returns
    -------
    corners : ndarray, shape (K, 4, 2)
    refined : ndarray, shape (K,), bool
    """
    import cv2

    Q = np.asarray(quads, dtype=float).reshape(-1, 4, 2)
    out = Q.copy()
    cells = np.broadcast_to(np.asarray(cells_across, dtype=float), (len(Q),))
    ok = np.zeros(len(Q), bool)
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 40, 0.001)
    for k, (c, n) in enumerate(zip(Q, cells)):
        cell = float(np.linalg.norm(np.roll(c, -1, axis=0) - c, axis=1).min()) / n
        win = int(min(5, np.floor(window_fraction * cell)))
        if win < min_window_px:
            continue
        cc = cv2.cornerSubPix(gray, c.astype(np.float32).reshape(-1, 1, 2), (win, win), (-1, -1), crit)
        cc = cc.reshape(4, 2).astype(float)
        if np.max(np.linalg.norm(cc - c, axis=1)) < 0.5 * cell:
            out[k], ok[k] = cc, True
    return out, ok
