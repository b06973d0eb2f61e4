"""The reference graph of seed 003 [Gross2003] (section II): appearance features taught along a tour, expected
observations.

* The features are those of :mod:`indoorpose.imaging.omni` (mean RGB of ``n`` panorama sectors).
* The reference graph is taught from a tour of (odometry pose, features): a node is inserted when
  no node lies within ``position_threshold_m`` of the current pose, or when the current view
  differs from the expected view of the nearest nodes by more than ``feature_threshold``.
* Expected observation of a pose: the two nearest nodes' features (KD-tree, or its exact grid for many poses), each
  rotated to the pose's heading with linear interpolation between adjacent sectors, blended linearly by distance.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from indoorpose._io import FileFormatError, OutputFile, atomic_write_text
from indoorpose.filters.nearest_nodes import NearestTwo
from indoorpose.imaging.omni import OmniCamera, Unwrapper, feature_distance, rotate_features, sector_features
from indoorpose.kernels import compiled_kernels

# the camera model and the features live in indoorpose.imaging.omni; named here too for the library's users
__all__ = [
    "OmniCamera", "Unwrapper", "sector_features", "feature_distance", "TeachConfig", "ReferenceGraph",
    "rotate_features",
]


@dataclass(frozen=True)
class TeachConfig:
    """Node insertion thresholds (seed 003 II: position distance or feature distance).

    Attributes
    ----------
    position_threshold_m : float
        Insert when no node is within this distance.
    feature_threshold : float
        Or when the view differs from the expected view by more than this (mean absolute
        difference in [0, 1]).
    min_spacing_m : float
        Never insert closer than this to an existing node.
    """

    position_threshold_m: float = 0.5
    feature_threshold: float = 0.04
    min_spacing_m: float = 0.15


class ReferenceGraph:
    """Nodes with poses (x, y, phi) and reference features; expected observations of any pose.

    Parameters
    ----------
    poses : ndarray, shape (N, 3)
        Metres, radians.
    features : ndarray, shape (N, n_sectors, 3)
        In [0, 1].
    metadata : dict, optional
    """

    def __init__(self, poses: NDArray, features: NDArray, metadata: dict | None = None) -> None:
        poses = np.asarray(poses, float)
        features = np.asarray(features, float)
        if poses.ndim != 2 or poses.shape[1] != 3:
            raise ValueError(f"poses must have shape (N, 3), got {poses.shape}")
        if features.ndim != 3 or features.shape[0] != len(poses) or features.shape[2] != 3:
            raise ValueError(f"features must have shape ({len(poses)}, n_sectors, 3), got {features.shape}")
        if len(poses) < 2:
            raise ValueError(f"a reference graph needs at least 2 nodes, got {len(poses)}")
        if not (np.all(np.isfinite(poses)) and np.all(np.isfinite(features))):
            raise ValueError("poses and features must be finite")
        self.poses = poses
        self.features = features
        self.metadata = dict(metadata or {})
        self.tree = cKDTree(poses[:, :2])
        self._node_phi = np.ascontiguousarray(self.poses[:, 2], dtype=float)  # the nodes' headings (N,)
        n = features.shape[1]
        doubled = np.concatenate([features, features], axis=1)  # (N, 2n, 3)
        self._flat = doubled.reshape(-1, 3).astype(np.float32)
        self._arange = np.arange(n)
        self._table: NDArray[np.float32] | None = None
        self._nearest: NearestTwo | None = None

    def __len__(self) -> int:
        return len(self.poses)

    def __getstate__(self) -> dict:
        """Pickled without the nearest-node grid (a task's graph goes to a worker as it was before the grid; the
        worker builds its own on first use, in milliseconds)."""
        state = dict(self.__dict__)
        state["_nearest"] = None
        return state

    @property
    def n_sectors(self) -> int:
        """Sectors per view."""
        return self.features.shape[1]

    def expected(self, particles: NDArray[np.float64], *, exact: bool = False) -> NDArray[np.float32]:
        """Expected observations of poses.

        Each of the two nearest nodes' features is rotated to the pose's heading (linear
        interpolation between adjacent sectors) and the two are blended by distance. By default
        the rotation uses a table of every node's features rotated by ``ROTATION_STEPS`` equal
        steps per full turn (heading resolution 360/64 = 5.6 degrees, a quarter sector for 16
        sectors; built on first use, 64 x the graph's size); ``exact=True`` interpolates at the
        exact heading.

        Parameters
        ----------
        particles : ndarray, shape (P, 3)
        exact : bool

        Returns
        -------
        ndarray, shape (P, n_sectors, 3), float32
        """
        P = np.asarray(particles, float)
        n = self.n_sectors
        if exact:
            idx, shift, w0 = self._blend(P)
            R = self._rotate_exact(idx, shift)
            return R[:, 1] + w0[:, None, None] * (R[:, 0] - R[:, 1])
        rows, w0 = self.table_rows(P)
        table = self.rotation_table()
        w0 = w0[:, None]
        g0 = np.take(table, rows[:, 0], axis=0)
        g1 = np.take(table, rows[:, 1], axis=0)
        return (g1 + w0 * (g0 - g1)).reshape(len(P), n, 3)

    def _blend(self, P: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float32]]:
        """The two nearest nodes (P, 2) of poses (P, 3), the heading of each pose in each node's sectors (P, 2) and
        the nearer node's weight (P,) float32."""
        d, idx = self.nearest_two(P[:, :2])
        # the particle's sector j sees the world bearing phi_p + (j + 1/2) 2pi/n, which is the
        # node's fractional sector (phi_p - phi_node) / (2pi/n) + j
        shift = (P[:, None, 2] - self.poses[idx, 2]) * (self.n_sectors / (2 * math.pi))
        dsum = d[:, 0] + d[:, 1]
        w0 = np.where(dsum > 1e-12, d[:, 1] / np.maximum(dsum, 1e-12), 1.0).astype(np.float32)
        return idx, shift, w0

    def table_rows(self, particles: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.float32]]:
        """The rows of :meth:`rotation_table` that :meth:`expected` blends, and the weights it blends them by.

        Returns
        -------
        rows : ndarray of int, shape (P, 2)
            The nearest and the second nearest node's views at the pose's heading (the nearest tabled one).
        w0 : ndarray of float32, shape (P,)
            The nearest node's weight: ``expected = g1 + w0 (g0 - g1)``.
        """
        P = np.asarray(particles, float)
        steps = self.ROTATION_STEPS
        if len(P) >= self.GRID_FROM and compiled_kernels():  # one compiled loop (the same rows and weights)
            found = self._grid().table_rows(P, self._node_phi, self.n_sectors, steps)
            if found is not None:
                return found
        idx, shift, w0 = self._blend(P)
        k = np.rint(shift * (steps / self.n_sectors)).astype(np.int64) % steps
        return idx * steps + k, w0

    ROTATION_STEPS = 64

    #: from this many poses on, :meth:`nearest_two` answers from the grid of :class:`NearestTwo` (built on first use)
    GRID_FROM = 64

    def nearest_two(self, xy: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """Distances (m) and indices of the two nearest nodes of points (P, 2), nearest first (shapes (P, 2)): the
        KD-tree's answer, from :class:`~indoorpose.filters.nearest_nodes.NearestTwo` for many points."""
        if len(xy) < self.GRID_FROM:
            return self.tree.query(xy, k=2)
        return self._grid().query(xy)

    def _grid(self) -> NearestTwo:
        """The nearest-node grid, built on first use (milliseconds)."""
        if self._nearest is None:
            self._nearest = NearestTwo(self.poses[:, :2], self.tree)
        return self._nearest

    def _rotate_exact(self, idx: NDArray[np.int64], shift: NDArray[np.float64]) -> NDArray[np.float32]:
        n = self.n_sectors
        base = np.floor(shift)
        frac = (shift - base).astype(np.float32)[..., None, None]  # (P, 2, 1, 1)
        # rows of a flattened table holding each node's sectors twice over, so that
        # (base mod n) + j and the next sector need no wrap-around
        b = (base.astype(np.int64) % n)[..., None] + self._arange  # (P, 2, n), in [0, 2n - 1)
        i0 = b + (idx * (2 * n))[..., None]
        g0 = np.take(self._flat, i0, axis=0)
        g1 = np.take(self._flat, i0 + 1, axis=0)
        return g0 + frac * (g1 - g0)  # (P, 2, n, 3)

    def rotation_table(self) -> NDArray[np.float32]:
        """Every node's features rotated to each of ``ROTATION_STEPS`` headings, computed once.

        Returns
        -------
        ndarray of float32, shape (N * ROTATION_STEPS, n_sectors * 3)
            Row ``i * ROTATION_STEPS + k``: node i's view at heading ``phi_i + k 2 pi / ROTATION_STEPS``.
        """
        if self._table is None:
            n, steps = self.n_sectors, self.ROTATION_STEPS
            N = len(self)
            idx = np.repeat(np.arange(N), steps)[:, None]
            shift = np.tile(np.arange(steps) * (n / steps), N)[:, None]
            R = self._rotate_exact(idx, shift)[:, 0]  # (N * steps, n, 3)
            self._table = np.ascontiguousarray(R.reshape(N * steps, n * 3), dtype=np.float32)
        return self._table

    @classmethod
    def teach(cls, odometry: NDArray, features: NDArray, config: TeachConfig | None = None,
              metadata: dict | None = None) -> "ReferenceGraph":
        """Build a graph from a teaching tour.

        Parameters
        ----------
        odometry : ndarray, shape (T, 3)
            The (corrected) odometry poses labelling the views.
        features : ndarray, shape (T, n_sectors, 3)
        config : TeachConfig, optional
        metadata : dict, optional

        Returns
        -------
        ReferenceGraph
        """
        cfg = config or TeachConfig()
        odo = np.asarray(odometry, float)
        F = np.asarray(features, float)
        if odo.ndim != 2 or odo.shape[1] != 3 or F.shape[0] != len(odo):
            raise ValueError(f"odometry (T, 3) and features (T, n, 3) must match, got {odo.shape}, {F.shape}")
        if not np.all(np.isfinite(odo)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(odo), axis=1))[0])
            raise ValueError(f"odometry: non-finite pose at step {bad}")
        n = F.shape[1]
        nodes = [0]
        # a dynamic set of nodes: a simple grid hash for the vicinity search while teaching
        cell = max(cfg.position_threshold_m, 0.5)
        grid: dict[tuple[int, int], list[int]] = {}

        def add(i: int) -> None:
            key = (int(odo[i, 0] // cell), int(odo[i, 1] // cell))
            grid.setdefault(key, []).append(i)

        add(0)
        for t in range(1, len(odo)):
            x, y = odo[t, :2]
            cx, cy = int(x // cell), int(y // cell)
            near = [i for dx in (-1, 0, 1) for dy in (-1, 0, 1) for i in grid.get((cx + dx, cy + dy), [])]
            if not near:
                nodes.append(t)
                add(t)
                continue
            pts = odo[near, :2]
            dist = np.hypot(pts[:, 0] - x, pts[:, 1] - y)
            order = np.argsort(dist)
            if dist[order[0]] < cfg.min_spacing_m:
                continue
            if dist[order[0]] > cfg.position_threshold_m:
                nodes.append(t)
                add(t)
                continue
            k = near[order[0]]
            shift = (odo[t, 2] - odo[k, 2]) * (n / (2 * math.pi))
            exp = rotate_features(F[k], np.array(shift))
            if float(feature_distance(exp, F[t])) > cfg.feature_threshold:
                nodes.append(t)
                add(t)
        meta = {"teach": asdict(cfg), "tour_steps": int(len(odo)), **(metadata or {})}
        return cls(odo[nodes], F[nodes], meta)

    def save(self, path: str | os.PathLike) -> None:
        """Write ``path`` (``.npz``: poses, features) and ``path + .json`` (metadata), atomically."""
        path = Path(path)
        with OutputFile(path, binary=True) as fh:
            np.savez_compressed(fh, poses=self.poses, features=self.features)
        atomic_write_text(str(path) + ".json", json.dumps(
            {"nodes": len(self), "n_sectors": self.n_sectors, **self.metadata}, indent=1) + "\n")

    @classmethod
    def load(cls, path: str | os.PathLike) -> "ReferenceGraph":
        """Read a graph written by :meth:`save`.

        Raises
        ------
        FileFormatError
            Naming the file and what is wrong.
        """
        from indoorpose._io.json_files import load_json_file
        from indoorpose._io.npz_files import load_npz

        path = Path(path)
        z = load_npz(path, "reference graph", {"poses": 2, "features": 3})
        poses, feats = z["poses"].astype(float), z["features"].astype(float)
        side = Path(str(path) + ".json")
        meta = load_json_file(side, "reference graph's metadata") if side.exists() else {}
        try:
            return cls(poses, feats, meta)
        except ValueError as exc:
            raise FileFormatError(f"{path}: {exc}") from exc
