"""Particle-filter building blocks shared by the omniview filter and LIDAR AMCL.

* :func:`sample_motion_odometry`: the odometry motion model with noise (Thrun et al., Probabilistic Robotics
  5.4; ROS AMCL's alpha1-4);
* :func:`odometry_move`: the same increment without noise (to carry poses along the odometry);
* :func:`systematic_resample`: low-variance resampling, vectorized;
* :func:`largest_cluster`: the pose of the heaviest cluster of a weighted cloud.

Poses are (x, y, phi): metres and radians counter-clockwise from the x axis.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = ["systematic_resample", "sample_motion_odometry", "odometry_move", "largest_cluster"]


def systematic_resample(weights: NDArray[np.float64], n: int, rng: np.random.Generator) -> NDArray[np.int64]:
    """Indices of ``n`` draws by systematic resampling (weights need not be normalized)."""
    w = np.asarray(weights, float)
    top = float(w.max(initial=0.0))
    if top > 0.0:
        w = w / top  # subnormal weights would put the draws on a coarse grid (c[-1] / n underflows)
    c = np.cumsum(w)
    u = (rng.random() + np.arange(n)) * (c[-1] / n)
    return np.minimum(np.searchsorted(c, u, side="right"), len(w) - 1)


def sample_motion_odometry(
    particles: NDArray[np.float64], odo_prev: NDArray[np.float64], odo_now: NDArray[np.float64],
    alphas: tuple, rng: np.random.Generator,
) -> NDArray[np.float64]:
    """Move particles (P, 3) by an odometry increment with noise (Thrun et al., AMCL's odometry model)."""
    dx, dy = odo_now[0] - odo_prev[0], odo_now[1] - odo_prev[1]
    trans = math.hypot(dx, dy)
    rot1 = math.atan2(dy, dx) - odo_prev[2] if trans > 1e-6 else 0.0
    rot2 = (odo_now[2] - odo_prev[2]) - rot1
    rot1 = math.atan2(math.sin(rot1), math.cos(rot1))
    rot2 = math.atan2(math.sin(rot2), math.cos(rot2))
    a1, a2, a3, a4 = alphas
    P = len(particles)
    r1 = rot1 - rng.normal(0, 1, P) * math.sqrt(a1 * rot1 * rot1 + a2 * trans * trans)
    tr = trans - rng.normal(0, 1, P) * math.sqrt(a3 * trans * trans + a4 * (rot1 * rot1 + rot2 * rot2))
    r2 = rot2 - rng.normal(0, 1, P) * math.sqrt(a1 * rot2 * rot2 + a2 * trans * trans)
    out = particles.copy()
    h = particles[:, 2] + r1
    out[:, 0] += tr * np.cos(h)
    out[:, 1] += tr * np.sin(h)
    out[:, 2] = particles[:, 2] + r1 + r2
    return out


def odometry_move(poses: NDArray[np.float64], odo_from: NDArray[np.float64],
                  odo_to: NDArray[np.float64]) -> NDArray[np.float64]:
    """Poses (P, 3) moved by the exact odometry increment from ``odo_from`` to ``odo_to`` (no noise).

    The increment is taken in ``odo_from``'s frame and applied in each pose's frame:
    ``x' = x (+) (odo_from^-1 (+) odo_to)``. Moving by ``odo_now -> odo_then`` takes poses back in time.

    Parameters
    ----------
    poses : ndarray, shape (P, 3)
        x, y (m), phi (rad).
    odo_from, odo_to : ndarray, shape (3,)
        Odometry poses at the two times.

    Returns
    -------
    ndarray, shape (P, 3)
        The moved poses, headings wrapped to (-pi, pi].
    """
    c, s = math.cos(odo_from[2]), math.sin(odo_from[2])
    dx, dy = odo_to[0] - odo_from[0], odo_to[1] - odo_from[1]
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    out = np.array(poses, float, copy=True)
    cp, sp = np.cos(out[:, 2]), np.sin(out[:, 2])
    out[:, 0] += cp * lx - sp * ly
    out[:, 1] += sp * lx + cp * ly
    out[:, 2] = np.angle(np.exp(1j * (out[:, 2] + odo_to[2] - odo_from[2])))
    return out


def largest_cluster(particles: NDArray[np.float64], weights: NDArray[np.float64], cell_m: float):
    """Pose and spread of the heaviest cluster of a weighted cloud (not the mean of a multi-modal one).

    Weights are summed on a grid of ``cell_m`` cells; the heaviest 3 x 3 block of cells holds the
    cluster; its weighted mean (circular for phi), refined once over the samples within 1.5 cells.

    Returns
    -------
    pose : ndarray (3,), spread_m : float, cluster_weight : float
    """
    total = float(weights.sum())
    w = weights / total if total > 0 and math.isfinite(total) else np.full(len(weights), 1.0 / len(weights))
    # the coordinates as contiguous columns: a reduction or comparison along axis 0 of the (P, 2) view of a (P, 3)
    # array is several times slower than on a column (the results are the same: min, max and comparisons are exact)
    x, y = np.ascontiguousarray(particles[:, 0]), np.ascontiguousarray(particles[:, 1])
    lo = np.array([x.min(), y.min()])
    i, j = np.floor((x - lo[0]) / cell_m).astype(int), np.floor((y - lo[1]) / cell_m).astype(int)
    shape = np.array([i.max(), j.max()]) + 3
    grid = np.bincount((i + 1) * shape[1] + j + 1, weights=w,
                       minlength=int(shape[0] * shape[1])).reshape(shape[0], shape[1])
    # 3 x 3 box sums, over the grid padded with a ring of zeros
    g = np.zeros((grid.shape[0] + 2, grid.shape[1] + 2))
    g[1:-1, 1:-1] = grid
    box = np.zeros(grid.shape)
    for a in (-1, 0, 1):
        for b in (-1, 0, 1):
            box += g[1 + a:1 + a + grid.shape[0], 1 + b:1 + b + grid.shape[1]]
    bi, bj = np.unravel_index(int(np.argmax(box)), box.shape)
    center = lo + (np.array([bi, bj]) - 1 + 0.5) * cell_m
    # the heaviest 3 x 3 block itself (it carries the box's weight, which is the largest, so > 0)
    sel = (np.abs(x - center[0]) <= 1.5 * cell_m) & (np.abs(y - center[1]) <= 1.5 * cell_m)
    if not float(w[sel].sum()) > 0:  # pragma: no cover - only if every weight underflowed to 0
        sel = np.zeros(len(w), bool)
        sel[int(np.argmax(w))] = True
        w = np.where(sel, 1.0, w)

    def mean_xy(sel, ws):
        # the weighted mean as the sum along axis 0 of the (n, 2) products gives it, column by column: that sum
        # adds the rows in order, as a cumulative sum does (a column's .sum() would add pairwise: other bits), at a
        # tenth of the time (NumPy's reduction over axis 0 calls its inner loop once per row of two)
        return np.array([np.cumsum(x[sel] * ws)[-1], np.cumsum(y[sel] * ws)[-1]]) / ws.sum()

    for _ in range(2):
        ws = w[sel]
        m = mean_xy(sel, ws)
        new = np.hypot(x - m[0], y - m[1]) <= 1.5 * cell_m
        if float(w[new].sum()) > 0:  # keep the previous selection if the refined one carries no weight
            sel = new
    ws = w[sel]
    m = mean_xy(sel, ws)
    h = particles[sel, 2]
    ph = math.atan2(float(ws @ np.sin(h)), float(ws @ np.cos(h)))
    dx, dy = x[sel] - m[0], y[sel] - m[1]
    spread = math.sqrt(float(ws @ (dx * dx + dy * dy)) / float(ws.sum()))
    return np.array([m[0], m[1], ph]), spread, float(ws.sum())
