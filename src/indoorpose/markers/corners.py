"""Sub-pixel corners of square markers: lines fitted to the four outer edges, intersected.

A symmetric blur does not move a straight edge, but it rounds a corner: corner detectors that
work in a window around the corner (``cv2.cornerSubPix``, OpenCV's ``CORNER_REFINE_SUBPIX``) are
pulled inwards, by 0.15 px at a blur of 0.5 px and by 0.7 px at 2 px on our renders, and the
threshold-boundary corners of AprilTag 3 scatter by 0.4 px. Fitting a line to each side's edge,
away from the corners, and intersecting neighbouring lines is unbiased at any blur (0.05-0.07 px
RMS on renders at blur up to 1 px; ``benchmarks/corner_accuracy.py``). Neither OpenCV nor the
AprilTag library refines corners it did not find itself this way, so it is written here.

Along each side, ``samples`` points between the corners each read a grey profile along the outward
normal, spanning at most 0.8 of a marker cell either way (within the black border and the white
quiet zone, so no other edge of the marker is seen). The edge is the centroid of the profile's
dark-to-light derivative; two passes re-centre the profile on it. A side's line is the weighted
total-least-squares fit of its edge points. A marker keeps its input corners when it is too small
(cells under ``min_cell_px``), near the image border, or when the fit is not convincing (too few
edge points, scatter over 0.5 px, a corner moving more than half a cell, a non-convex result).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["refine_corners_edges", "refine_corners_subpix"]


def _bilinear(gray: NDArray[np.uint8], x: NDArray[np.float64], y: NDArray[np.float64]):
    """Grey levels at sub-pixel positions (pixel centres at integers); ``inside`` marks valid samples."""
    h, w = gray.shape
    inside = (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)
    x0 = np.clip(np.floor(x).astype(np.intp), 0, w - 2)
    y0 = np.clip(np.floor(y).astype(np.intp), 0, h - 2)
    fx = np.clip(x - x0, 0.0, 1.0)
    fy = np.clip(y - y0, 0.0, 1.0)
    flat = gray.reshape(-1)
    i00 = y0 * w + x0
    a, b = flat[i00].astype(np.float64), flat[i00 + 1].astype(np.float64)
    c, d = flat[i00 + w].astype(np.float64), flat[i00 + w + 1].astype(np.float64)
    top = a + fx * (b - a)
    bottom = c + fx * (d - c)
    return top + fy * (bottom - top), inside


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
        Edge points per side.
    profile_points : int
        Grey levels read along each profile.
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
    img = np.asarray(gray)
    Q = np.asarray(quads, dtype=float).reshape(-1, 4, 2)
    K = len(Q)
    out = Q.copy()
    if K == 0:
        return out, np.zeros(0, bool)
    cells = np.broadcast_to(np.asarray(cells_across, dtype=float), (K,))
    A, B = Q, np.roll(Q, -1, axis=1)  # side s runs from corner s to corner s + 1
    AB = B - A
    L = np.linalg.norm(AB, axis=2)  # (K, 4)
    Ls = np.maximum(L, 1e-9)
    D = AB / Ls[..., None]
    Nrm = np.stack([D[..., 1], -D[..., 0]], axis=-1)
    centre = Q.mean(axis=1, keepdims=True)
    Nrm *= np.where(np.sum(Nrm * (A - centre), axis=2, keepdims=True) < 0, -1.0, 1.0)  # outward
    cell = L.min(axis=1) / cells
    half = np.clip(0.8 * cell, 1.5, 6.0)  # (K,) profile half-length, px
    t0 = np.minimum(0.45, (half[:, None] + 1.5) / Ls)  # keep away from the rounded corners
    u = np.linspace(0.0, 1.0, samples)
    t = t0[..., None] + (1.0 - 2.0 * t0[..., None]) * u  # (K, 4, m)
    base = A[:, :, None, :] + t[..., None] * AB[:, :, None, :]  # (K, 4, m, 2)
    r = half[:, None] * np.linspace(-1.0, 1.0, profile_points)  # (K, p)
    rm = 0.5 * (r[:, 1:] + r[:, :-1])  # derivative positions
    off = np.zeros(t.shape)
    wsum = np.zeros(t.shape)
    valid = np.zeros(t.shape, bool)
    for _ in range(max(int(passes), 1)):
        along = off[..., None] + r[:, None, None, :]  # (K, 4, m, p)
        P = base[..., None, :] + along[..., None] * Nrm[:, :, None, None, :]
        prof, inside = _bilinear(img, P[..., 0], P[..., 1])
        # dark border inside, white quiet zone outside: the edge is where the grey level rises outward
        g = np.diff(prof, axis=-1)
        # only the edge's own rise counts: shading adds a gentle, roughly constant slope to the
        # whole profile, which its median (the edge covers a minority of the points) measures
        g = np.clip(g - np.median(g, axis=-1, keepdims=True), 0.0, None)
        wsum = g.sum(axis=-1)
        valid = inside.all(axis=-1) & (wsum > 1e-6)
        shift = (g * rm[:, None, None, :]).sum(axis=-1) / np.maximum(wsum, 1e-12)
        off = np.where(valid, off + shift, off)
    pts = base + off[..., None] * Nrm[:, :, None, :]  # (K, 4, m, 2)
    w = np.where(valid, wsum, 0.0)
    wtot = w.sum(axis=2)  # (K, 4)
    mu = np.einsum("ksm,ksmd->ksd", w, pts) / np.maximum(wtot, 1e-12)[..., None]
    dev = pts - mu[:, :, None, :]
    C = np.einsum("ksm,ksmi,ksmj->ksij", w, dev, dev)
    _, evec = np.linalg.eigh(C)
    n_line = evec[..., :, 0]  # (K, 4, 2): the direction of least spread is the line's normal
    c_line = np.sum(n_line * mu, axis=2)
    scatter = np.sqrt(np.einsum("ksm,ksm->ks", w, np.einsum("ksmd,ksd->ksm", dev, n_line) ** 2)
                      / np.maximum(wtot, 1e-12))
    # corner i lies on side i - 1 (from corner i - 1) and side i: n_a . x = c_a, n_b . x = c_b
    na, nb = np.roll(n_line, 1, axis=1), n_line
    ca, cb = np.roll(c_line, 1, axis=1), c_line
    det = na[..., 0] * nb[..., 1] - na[..., 1] * nb[..., 0]
    dsafe = np.where(np.abs(det) > 1e-6, det, 1.0)
    new = np.stack([(ca * nb[..., 1] - cb * na[..., 1]) / dsafe, (na[..., 0] * cb - nb[..., 0] * ca) / dsafe], axis=-1)
    e1 = np.roll(new, -1, axis=1) - new
    e2 = np.roll(new, -2, axis=1) - np.roll(new, -1, axis=1)
    cross = e1[..., 0] * e2[..., 1] - e1[..., 1] * e2[..., 0]
    convex = np.all(cross > 0, axis=1) | np.all(cross < 0, axis=1)
    moved = np.linalg.norm(new - Q, axis=2).max(axis=1)
    ok = ((cell >= min_cell_px) & np.all(valid.sum(axis=2) >= samples // 2, axis=1) & np.all(np.abs(det) > 1e-6, axis=1)
          & np.all(scatter < 0.5, axis=1) & convex & (moved < np.maximum(1.0, 0.5 * cell)))
    out[ok] = new[ok]
    return out, ok


def refine_corners_subpix(gray: NDArray[np.uint8], quads: ArrayLike, cells_across: ArrayLike,
                          *, window_fraction: float = 0.8, min_window_px: int = 2) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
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
