"""Sub-pixel corners of square markers: lines fitted to the four outer edges, intersected.

A symmetric blur does not move a straight edge, but it rounds a corner: corner detectors that
work in a window around the corner (``cv2.cornerSubPix``, OpenCV's ``CORNER_REFINE_SUBPIX``) are
pulled inwards, by 0.2 px at a blur of 0.5 px and by 0.9 px at 2 px on our renders, and the
threshold-boundary corners of AprilTag 3 scatter by 0.4 px. Fitting a line to each side's edge,
away from the corners, and intersecting neighbouring lines is unbiased at any blur (0.08-0.12 px
RMS on renders at blur up to 1 px; ``benchmarks/corner_accuracy.py``). Neither OpenCV nor the
AprilTag library refines corners it did not find itself this way, so it is written here: as NumPy array code over
every side of every marker at once, and as loops compiled by Numba that a process running compiled kernels uses
(:mod:`indoorpose.kernels`; the tests hold the two to the same corners).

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

import numpy as np
from numpy.typing import ArrayLike, NDArray

from indoorpose.kernels import compiled_kernels

__all__ = ["refine_corners_edges", "refine_corners_subpix"]


def _bilinear(gray: NDArray[np.uint8], x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
    """Bilinear grey levels at ``(x, y)`` (pixel centres at integers), any shape; NaN outside the image."""
    h, w = gray.shape
    inside = (x >= 0.0) & (x <= w - 1) & (y >= 0.0) & (y <= h - 1)
    xs, ys = np.where(inside, x, 0.0), np.where(inside, y, 0.0)
    x0 = np.minimum(xs.astype(np.int64), w - 2)
    y0 = np.minimum(ys.astype(np.int64), h - 2)
    fx, fy = xs - x0, ys - y0
    a, b = gray[y0, x0].astype(float), gray[y0, x0 + 1].astype(float)
    c, d = gray[y0 + 1, x0].astype(float), gray[y0 + 1, x0 + 1].astype(float)
    top = a + fx * (b - a)
    return np.where(inside, top + fy * (c + fx * (d - c) - top), np.nan)


def _median_last(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """``np.median(x, axis=-1, keepdims=True)`` (the mean of the two middle values of an even count), by
    ``np.partition``: ``np.median`` imports ``numpy.ma`` on its first call, 20-50 ms of a one-photo command."""
    n = x.shape[-1]
    k = n // 2
    if n % 2:
        return np.partition(x, k, axis=-1)[..., k:k + 1]
    part = np.partition(x, (k - 1, k), axis=-1)
    return (part[..., k - 1:k] + part[..., k:k + 1]) / 2.0


def _edge_points(gray, Q, L, half, centre, m: int, p: int, passes: int):
    """The edge points ``(K, 4, m, 2)``, their weights ``(K, 4, m)`` (0: no edge found) of every side of every quad:
    the gradient-weighted mean position of the rising grey levels across a profile of ``p`` samples over +-``half``
    px along the outward normal, re-centred ``passes`` times."""
    a, b = Q, np.roll(Q, -1, axis=1)  # side s runs from corner s to corner s + 1
    d = (b - a) / L[..., None]
    nrm = np.stack([d[..., 1], -d[..., 0]], axis=-1)
    outward = np.einsum("ksi,ksi->ks", nrm, a - centre[:, None, :]) >= 0
    nrm = np.where(outward[..., None], nrm, -nrm)
    t0 = np.minimum(0.45, (half[:, None] + 1.5) / L)  # keep away from the rounded corners
    t = t0[..., None] + (1.0 - 2.0 * t0[..., None]) * (np.arange(m) / (m - 1))  # (K, 4, m)
    base = a[:, :, None, :] + t[..., None] * (b - a)[:, :, None, :]  # (K, 4, m, 2)
    hh = half[:, None, None, None]
    off = np.zeros(t.shape)
    wsum = np.zeros(t.shape)
    valid = np.ones(t.shape, bool)
    steps = 2.0 * np.arange(p) / (p - 1)
    mids = 2.0 * (np.arange(p - 1) + 0.5) / (p - 1)
    for _ in range(passes):
        r = off[..., None] - hh + hh * steps  # (K, 4, m, p)
        prof = _bilinear(gray, base[..., 0, None] + r * nrm[:, :, None, None, 0],
                         base[..., 1, None] + r * nrm[:, :, None, None, 1])
        valid &= ~np.any(np.isnan(prof), axis=-1)
        # dark border inside, white quiet zone outside: the grey level rises outward; the median is the shading's slope
        g = np.diff(prof, axis=-1)
        gi = g - _median_last(g)
        rising = np.where(gi > 0.0, gi, 0.0)
        rm = off[..., None] - hh + hh * mids
        ws = rising.sum(axis=-1)
        found = valid & (ws > 1e-6)
        with np.errstate(invalid="ignore", divide="ignore"):
            off = np.where(found, (rising * rm).sum(axis=-1) / ws, off)
        wsum = np.where(found, ws, 0.0)
        valid = found
    pts = base + off[..., None] * nrm[:, :, None, :]
    return pts, np.where(valid, wsum, 0.0)


def _fit_lines(pts, wts):
    """Weighted total least squares of each side's edge points ``(..., m, 2)``: ``(lines (..., 3), scatter (...))``
    with ``nx x + ny y = c`` and the weighted RMS distance of the points from the line."""
    W = wts.sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mx, my = (wts * pts[..., 0]).sum(axis=-1) / W, (wts * pts[..., 1]).sum(axis=-1) / W
        ex, ey = pts[..., 0] - mx[..., None], pts[..., 1] - my[..., None]
        sxx, sxy, syy = (wts * ex * ex).sum(-1), (wts * ex * ey).sum(-1), (wts * ey * ey).sum(-1)
        ang = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)  # direction of largest spread
        lx, ly = -np.sin(ang), np.cos(ang)
        scatter = np.sqrt(np.maximum(sxx * lx * lx + 2.0 * sxy * lx * ly + syy * ly * ly, 0.0) / W)
    return np.stack([lx, ly, lx * mx + ly * my], axis=-1), scatter


def _refine(gray, Q, cells, samples, profile_points, passes, min_cell_px):
    """:func:`refine_corners_edges` on checked arrays, as NumPy array code over every side of every quad at once
    (the compiled loops of :mod:`indoorpose.markers._corners_compiled` when the process runs compiled kernels)."""
    if compiled_kernels():
        from indoorpose.markers._corners_compiled import refine

        return refine(gray, Q, cells, samples, profile_points, passes, min_cell_px)
    L = np.hypot(*np.moveaxis(np.roll(Q, -1, axis=1) - Q, -1, 0))  # (K, 4)
    cell = L.min(axis=1) / cells
    todo = np.flatnonzero(cell >= min_cell_px)
    out, ok = Q.copy(), np.zeros(len(Q), bool)
    if not len(todo):
        return out, ok
    Qk, Lk, ck = Q[todo], L[todo], cell[todo]
    half = np.clip(0.8 * ck, 1.5, 6.0)
    pts, wts = _edge_points(gray, Qk, Lk, half, Qk.mean(axis=1), samples, profile_points, passes)
    lines, scatter = _fit_lines(pts, wts)
    sides_ok = ((wts > 0).sum(axis=-1) >= samples // 2) & (scatter < 0.5)  # (K, 4)
    # corner i where sides i - 1 and i meet
    l1, l2 = np.roll(lines, 1, axis=1), lines
    det = l1[..., 0] * l2[..., 1] - l1[..., 1] * l2[..., 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        new = np.stack([(l1[..., 2] * l2[..., 1] - l2[..., 2] * l1[..., 1]) / det,
                        (l1[..., 0] * l2[..., 2] - l2[..., 0] * l1[..., 2]) / det], axis=-1)
    moved = np.max(np.hypot(*np.moveaxis(new - Qk, -1, 0)), axis=1)
    e1 = np.roll(new, -1, axis=1) - new
    e2 = np.roll(new, -2, axis=1) - np.roll(new, -1, axis=1)
    cross = e1[..., 0] * e2[..., 1] - e1[..., 1] * e2[..., 0]
    convex = np.all(cross > 0, axis=1) | np.all(cross < 0, axis=1)
    good = np.all(sides_ok, axis=1) & np.all(np.abs(det) >= 1e-6, axis=1) & (moved < np.maximum(1.0, 0.5 * ck)) \
        & convex
    out[todo[good]] = new[good]
    ok[todo[good]] = True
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
    # a writable copy always (one compiled signature: a view of one marker would be read-only)
    cells = np.array(np.broadcast_to(np.asarray(cells_across, dtype=float), (len(Q),)))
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
