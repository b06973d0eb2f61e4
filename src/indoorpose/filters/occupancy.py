"""Occupancy grid maps in the ROS ``map_server`` format (PGM/PNG image + YAML), and a 2-D LIDAR.

YAML fields (as map_server): ``image`` (path relative to the YAML), ``resolution`` (m/cell),
``origin`` ([x, y, yaw] of the lower-left pixel, yaw must be 0 here), ``negate`` (0/1),
``occupied_thresh``, ``free_thresh`` (``0 <= free < occupied <= 1``), optional ``mode: trinary``.
A pixel of value v (0-255) has occupancy probability ``p = (255 - v) / 255`` (``v / 255`` when
negated); ``p > occupied_thresh`` is occupied, ``p < free_thresh`` free, the rest unknown. Image
row 0 is the top of the map (largest y).

:class:`OccupancyGrid` also holds the likelihood field's distance transform (metres from each cell
centre to the nearest occupied cell, ``scipy.ndimage.distance_transform_edt``) and ray casts for the
simulated LIDAR (:class:`Lidar2D`, RPLIDAR A1-like: 360 beams, 0.15-12 m, 1 cm noise).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import distance_transform_edt

from indoorpose._io import FileFormatError, atomic_write_text, excerpt, load_yaml_file, output_group, write_image
from indoorpose._io.images import read_image

__all__ = ["OccupancyGrid", "Lidar2D", "office_map"]

FREE, UNKNOWN, OCCUPIED = 0, 1, 2


class OccupancyGrid:
    """A grid of FREE / UNKNOWN / OCCUPIED cells.

    Parameters
    ----------
    cells : ndarray of uint8, shape (H, W)
        Row 0 at the bottom (smallest y) - the image is flipped on load.
    resolution : float
        Metres per cell.
    origin : (x, y)
        World position of the lower-left corner of cell (0, 0).
    """

    def __init__(self, cells: NDArray, resolution: float, origin: tuple[float, float] = (0.0, 0.0)) -> None:
        cells = np.asarray(cells, np.uint8)
        if cells.ndim != 2 or cells.size == 0:
            raise ValueError(f"cells must be a non-empty 2-D array, got shape {cells.shape}")
        if not (resolution > 0 and math.isfinite(resolution)):
            raise ValueError(f"resolution must be positive, got {resolution}")
        self.cells = cells
        self.resolution = float(resolution)
        self.origin = (float(origin[0]), float(origin[1]))
        occ = cells == OCCUPIED
        if not occ.any():
            raise ValueError("the map has no occupied cell (nothing for a LIDAR to see)")
        self.distance = (distance_transform_edt(~occ) * self.resolution).astype(np.float32)

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols)."""
        return self.cells.shape

    def cell_of(self, xy: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        """Row, column and inside-mask of points (..., 2)."""
        p = np.asarray(xy, float)
        c = np.floor((p[..., 0] - self.origin[0]) / self.resolution).astype(np.int64)
        r = np.floor((p[..., 1] - self.origin[1]) / self.resolution).astype(np.int64)
        inside = (r >= 0) & (r < self.shape[0]) & (c >= 0) & (c < self.shape[1])
        return r, c, inside

    def is_free(self, xy: NDArray) -> NDArray[np.bool_]:
        """Whether points (..., 2) are in free cells."""
        r, c, ok = self.cell_of(xy)
        out = np.zeros(ok.shape, bool)
        out[ok] = self.cells[r[ok], c[ok]] == FREE
        return out

    def free_points(self) -> NDArray[np.float64]:
        """Centres of the free cells (F, 2)."""
        r, c = np.nonzero(self.cells == FREE)
        return np.column_stack([self.origin[0] + (c + 0.5) * self.resolution,
                                self.origin[1] + (r + 0.5) * self.resolution])

    @classmethod
    def load(cls, yaml_path: str | os.PathLike) -> "OccupancyGrid":
        """Read a map_server YAML and its image; errors name the file and the field."""

        src = os.fspath(yaml_path)
        meta = load_yaml_file(src)
        if not isinstance(meta, dict):
            raise FileFormatError(f"{src}: expected a mapping with image, resolution, origin, ...")
        for key in ("image", "resolution", "origin", "occupied_thresh", "free_thresh"):
            if key not in meta:
                raise FileFormatError(f"{src}: missing field {key}")
        try:
            res = float(meta["resolution"])
            origin = [float(v) for v in meta["origin"]]
            occ_t, free_t = float(meta["occupied_thresh"]), float(meta["free_thresh"])
            negate = int(meta.get("negate", 0))
        except (TypeError, ValueError) as e:
            raise FileFormatError(f"{src}: a numeric field is not a number ({e})") from None
        if not res > 0:
            raise FileFormatError(f"{src}: field resolution: must be positive, got {meta['resolution']}")
        if len(origin) != 3:
            raise FileFormatError(f"{src}: field origin: expected [x, y, yaw], got {meta['origin']}")
        if abs(origin[2]) > 1e-9:
            raise FileFormatError(f"{src}: field origin: a rotated map (yaw {origin[2]}) is not supported")
        if not (0 <= free_t < occ_t <= 1):
            raise FileFormatError(f"{src}: fields free_thresh/occupied_thresh: need 0 <= free < occupied <= 1, "
                                  f"got {free_t}, {occ_t}")
        if meta.get("mode", "trinary") != "trinary":
            raise FileFormatError(f"{src}: field mode: only 'trinary' is supported, got {excerpt(meta['mode'])}")
        img_path = os.path.join(os.path.dirname(src), str(meta["image"]))
        img, err = read_image(img_path)
        if img is None:
            raise FileFormatError(f"{src}: field image: {err}")
        p = img.astype(np.float64) / 255.0 if negate else (255.0 - img) / 255.0
        cells = np.full(img.shape, UNKNOWN, np.uint8)
        cells[p > occ_t] = OCCUPIED
        cells[p < free_t] = FREE
        return cls(cells[::-1].copy(), res, (origin[0], origin[1]))

    def save(self, yaml_path: str | os.PathLike, image_name: str | None = None) -> None:
        """Write the YAML and a PGM (free 254, occupied 0, unknown 205, as map_saver)."""
        src = os.fspath(yaml_path)
        name = image_name or os.path.splitext(os.path.basename(src))[0] + ".pgm"
        img = np.full(self.shape, 205, np.uint8)
        img[self.cells == FREE] = 254
        img[self.cells == OCCUPIED] = 0
        path = os.path.join(os.path.dirname(src), name)
        with output_group():  # the image and its YAML land together
            write_image(path, np.ascontiguousarray(img[::-1]))
            atomic_write_text(src, f"image: {name}\nresolution: {self.resolution}\norigin: [{self.origin[0]}, "
                                   f"{self.origin[1]}, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")

    def raycast(self, origins: NDArray, angles: NDArray, max_range: float) -> NDArray[np.float64]:
        """Distance along rays to the first occupied (or off-map) cell, capped at ``max_range``.

        Each ray is sampled every half cell, at ``d_k = k * resolution / 2`` (k = 1, 2, ...); its range is the first
        ``d_k`` whose cell is occupied or off the map, ``max_range`` when none is. The samples are taken a block of
        :data:`_RAY_BLOCK` steps at a time for all rays at once (at most ``_RAY_POINTS`` points in memory), and the
        march stops after the block in which the last ray hit.

        Parameters
        ----------
        origins : ndarray, shape (P, 2)
            Ray origins in the map frame, metres.
        angles : ndarray, shape (P, B)
            World angles, radians counter-clockwise from x.
        max_range : float
            Metres.

        Returns
        -------
        ndarray, shape (P, B)
            Metres.
        """
        o = np.asarray(origins, float)
        a = np.asarray(angles, float)
        step = 0.5 * self.resolution
        n = int(math.ceil(max_range / step))
        out = np.full(a.shape, max_range)
        if a.size == 0:
            return out
        rows = max(1, _RAY_POINTS // (a.shape[1] * _RAY_BLOCK))  # origins per chunk
        for p0 in range(0, a.shape[0], rows):
            out[p0:p0 + rows] = self._march(o[p0:p0 + rows], a[p0:p0 + rows], step, n, max_range)
        return np.minimum(out, max_range)

    def _march(self, o: NDArray, a: NDArray, step: float, n: int, max_range: float) -> NDArray[np.float64]:
        """:meth:`raycast` of origins (P, 2) and angles (P, B), steps 1..n, in blocks of steps."""
        out = np.full(a.shape, max_range)
        todo = np.ones(a.shape, bool)
        dx, dy = np.cos(a)[..., None], np.sin(a)[..., None]
        for k0 in range(1, n + 1, _RAY_BLOCK):
            # d_k = k * step for the block's steps; the sample point o + d_k (cos a, sin a)
            d = np.arange(k0, min(k0 + _RAY_BLOCK, n + 1), dtype=np.float64) * step
            pts = np.stack([o[:, None, None, 0] + d * dx, o[:, None, None, 1] + d * dy], axis=-1)  # (P, B, K, 2)
            r, c, ok = self.cell_of(pts)
            blocked = ~ok
            blocked[ok] = self.cells[r[ok], c[ok]] == OCCUPIED
            hit = blocked.any(axis=-1) & todo
            out[hit] = d[blocked.argmax(axis=-1)[hit]]
            todo &= ~hit
            if not todo.any():
                break
        return out


#: steps per block of :meth:`OccupancyGrid.raycast` (a block's rays past their hit cost a little; blocks cost a loop)
_RAY_BLOCK = 32
#: sample points held at once by :meth:`OccupancyGrid.raycast` (with their row, column and mask: about 40 MB)
_RAY_POINTS = 1 << 20


@dataclass(frozen=True)
class Lidar2D:
    """A planar scanning LIDAR (defaults: RPLIDAR A1 - 360 beams, 0.15-12 m, 1 cm noise).

    Attributes
    ----------
    n_beams : int
    min_range_m, max_range_m : float
    noise_m : float
        Gaussian range noise.
    dropout : float
        Probability that a beam returns nothing (reported as max range).
    """

    n_beams: int = 360
    min_range_m: float = 0.15
    max_range_m: float = 12.0
    noise_m: float = 0.01
    dropout: float = 0.02

    @property
    def bearings(self) -> NDArray[np.float64]:
        """Beam bearings relative to the robot's heading (rad)."""
        return np.arange(self.n_beams, dtype=np.float64) * (2 * math.pi / self.n_beams)

    def scan(self, grid: OccupancyGrid, pose: NDArray, rng: np.random.Generator) -> NDArray[np.float64]:
        """One scan (n_beams,) from pose (x, y, phi)."""
        pose = np.asarray(pose, float)
        r = grid.raycast(pose[None, :2], (pose[2] + self.bearings)[None], self.max_range_m)[0]
        r = r + rng.normal(0, self.noise_m, r.shape)
        r[rng.random(r.shape) < self.dropout] = self.max_range_m
        return np.clip(r, self.min_range_m, self.max_range_m)


def office_map(rng: np.random.Generator, width_m: float = 30.0, height_m: float = 20.0,
               resolution: float = 0.05) -> OccupancyGrid:
    """A simulated office floor: outer walls, an off-centre corridor, rooms of random widths with doors
    at random places, furniture (cells of ``resolution`` m; the layout follows ``rng``)."""
    W, H = int(round(width_m / resolution)), int(round(height_m / resolution))
    cells = np.full((H, W), FREE, np.uint8)

    def box(x0, y0, x1, y1):
        c0, c1 = int(x0 / resolution), int(math.ceil(x1 / resolution))
        r0, r1 = int(y0 / resolution), int(math.ceil(y1 / resolution))
        cells[max(r0, 0):min(r1, H), max(c0, 0):min(c1, W)] = OCCUPIED

    t = 0.15
    box(0, 0, width_m, t)
    box(0, height_m - t, width_m, height_m)
    box(0, 0, t, height_m)
    box(width_m - t, 0, width_m, height_m)
    yc0 = rng.uniform(0.38, 0.5) * height_m  # corridor, 2 m wide, off-centre
    yc1 = yc0 + 2.0
    for side, (y0, y1) in (("s", (0.0, yc0)), ("n", (yc1, height_m))):
        yw = yc0 - t if side == "s" else yc1
        box(0, yw, width_m, yw + t)
        # rooms of random widths on each side (offices are not symmetric)
        edges = [0.0]
        while edges[-1] < width_m - 4.0:
            edges.append(edges[-1] + rng.uniform(3.5, 8.0))
        edges[-1] = width_m
        for x0, x1 in zip(edges[:-1], edges[1:]):
            if x0 > 0:
                box(x0, y0, x0 + t, y1)
            door = rng.uniform(x0 + 0.4, x1 - 1.4)
            cells[int(yw / resolution):int((yw + t) / resolution) + 1,
                  int(door / resolution):int((door + 1.0) / resolution)] = FREE
            for _ in range(int(rng.integers(1, 4))):  # furniture
                fx, fy = rng.uniform(x0 + 0.6, x1 - 1.6), rng.uniform(y0 + 0.6, y1 - 1.6)
                box(fx, fy, fx + rng.uniform(0.4, 1.2), fy + rng.uniform(0.4, 1.0))
    return OccupancyGrid(cells, resolution, (0.0, 0.0))
