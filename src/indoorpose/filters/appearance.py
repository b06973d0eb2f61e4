"""Omniview appearance features and the reference graph of seed 003 (section II).

* An omnidirectional image is unwrapped to a panorama (``cv2.remap`` over the mirror annulus) and
  split into ``n`` non-overlapping sectors; the feature is the mean RGB of each sector in [0, 1].
  Sector ``j`` covers the bearings ``[j, j + 1) 2 pi / n`` counter-clockwise from the robot's heading.
* The reference graph is taught from a tour of (odometry pose, features): a node is inserted when
  no node lies within ``position_threshold_m`` of the current pose, or when the current view
  differs from the expected view of the nearest nodes by more than ``feature_threshold``.
* Expected observation of a pose: the two nearest nodes' features (KD-tree), each rotated to the
  pose's heading with linear interpolation between adjacent sectors, blended linearly by distance.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from indoorpose._io import FileFormatError, OutputFile, atomic_write_text, load_yaml_file

__all__ = [
    "OmniCamera", "Unwrapper", "sector_features", "feature_distance", "TeachConfig", "ReferenceGraph",
    "rotate_features",
]


@dataclass(frozen=True)
class OmniCamera:
    """Geometry of an omnidirectional (catadioptric) image.

    Attributes
    ----------
    width, height : int
        Image size, pixels.
    cx, cy : float
        Mirror centre, pixels.
    r_inner, r_outer : float
        The panorama's annulus: inner radius = the panorama's bottom row, outer = its top row.
    ring_inner, ring_outer : float
        The white reference ring (seed 003 Fig. 2); 0 when there is none.
    clockwise : bool
        True if bearings counter-clockwise in the world appear clockwise in the image (a mirror
        seen from below does that); the default matches :func:`indoorpose.sim.store.omni_image_from_panorama`.
    """

    width: int = 640
    height: int = 480
    cx: float = 320.0
    cy: float = 240.0
    r_inner: float = 60.0
    r_outer: float = 200.0
    ring_inner: float = 205.0
    ring_outer: float = 225.0
    clockwise: bool = False

    def __post_init__(self) -> None:
        if not (self.width > 0 and self.height > 0):
            raise ValueError(f"width and height must be positive, got {self.width} x {self.height}")
        if not 0 <= self.r_inner < self.r_outer:
            raise ValueError(f"need 0 <= r_inner < r_outer, got {self.r_inner}, {self.r_outer}")

    def save(self, path: str | os.PathLike) -> None:
        """Write the omni camera file (YAML, key ``omni``), atomically."""
        atomic_write_text(path, yaml.safe_dump({"omni": asdict(self)}, sort_keys=False))

    @classmethod
    def load(cls, path: str | os.PathLike) -> "OmniCamera":
        """Read an omni camera file: a mapping ``omni: {width, height, cx, cy, r_inner, r_outer, ...}``.

        Raises
        ------
        FileFormatError
            Naming the file and the field.
        """
        path = Path(path)
        data = load_yaml_file(path)
        node = data.get("omni") if isinstance(data, dict) else None
        if not isinstance(node, dict):
            raise FileFormatError(f"{path}: expected a mapping 'omni: {{cx, cy, r_inner, r_outer, ...}}'")
        known = set(cls.__dataclass_fields__)
        bad = set(node) - known
        if bad:
            raise FileFormatError(f"{path}: unknown field(s) {', '.join(sorted(bad))} under 'omni'")
        for k in ("cx", "cy", "r_inner", "r_outer"):
            if k not in node:
                raise FileFormatError(f"{path}: field omni.{k} is missing")
        try:
            return cls(**node)
        except (TypeError, ValueError) as exc:
            raise FileFormatError(f"{path}: {exc}") from exc


class Unwrapper:
    """Unwraps omnidirectional images of one camera to panoramas (maps computed once).

    Parameters
    ----------
    omni : OmniCamera
    cols, rows : int
        Panorama size; column ``k`` is the bearing ``(k + 0.5) 2 pi / cols`` counter-clockwise from the heading.
    """

    def __init__(self, omni: OmniCamera, cols: int = 128, rows: int = 24) -> None:
        self.omni, self.cols, self.rows = omni, int(cols), int(rows)
        theta = (np.arange(cols) + 0.5) * 2 * np.pi / cols
        if omni.clockwise:
            theta = -theta
        r = omni.r_outer - (np.arange(rows) + 0.5) / rows * (omni.r_outer - omni.r_inner)
        self.map_x = (omni.cx + r[:, None] * np.cos(theta)[None, :]).astype(np.float32)
        self.map_y = (omni.cy - r[:, None] * np.sin(theta)[None, :]).astype(np.float32)
        yy, xx = np.mgrid[0:omni.height, 0:omni.width]
        rr = np.hypot(xx - omni.cx, yy - omni.cy)
        self.ring_mask = (rr >= omni.ring_inner) & (rr <= omni.ring_outer) if omni.ring_outer > 0 else None
        self.outside_mask = rr > max(omni.r_outer, omni.ring_outer) + 4
        # every 7th pixel of the ring and of the outside: enough for a mean, cheap per image
        self._ring_idx = np.flatnonzero(self.ring_mask)[::7] if self.ring_mask is not None else None
        self._out_idx = np.flatnonzero(self.outside_mask)[::7]

    def check(self, image: NDArray, name: str = "image") -> None:
        """Raise ``ValueError`` naming ``name`` for a wrong size or a missing mirror circle / reference ring."""
        o = self.omni
        if image.ndim != 3 or image.shape[2] != 3:
            raise ValueError(f"{name}: expected a colour image (H, W, 3), got shape {image.shape}")
        if image.shape[:2] != (o.height, o.width):
            raise ValueError(f"{name}: image is {image.shape[1]}x{image.shape[0]} but the omni camera is "
                             f"{o.width}x{o.height}")
        if self._ring_idx is not None and len(self._ring_idx):
            flat = image.reshape(-1, 3)
            ring = float(flat[self._ring_idx].mean())
            outside = float(flat[self._out_idx].mean()) if len(self._out_idx) else 0.0
            if ring < 0.25 * 255 or ring < outside + 0.15 * 255:
                raise ValueError(f"{name}: no white reference ring at r = {o.ring_inner:g}-{o.ring_outer:g} px "
                                 f"around ({o.cx:g}, {o.cy:g}) (ring mean {ring:.0f}, outside {outside:.0f}): "
                                 "wrong omni camera file or not an omni image")

    def __call__(self, image: NDArray[np.uint8], *, check: bool = True, name: str = "image") -> NDArray[np.float32]:
        """Panorama of a BGR uint8 omni image: ``(rows, cols, 3)`` RGB float32 in [0, 1]."""
        if check:
            self.check(image, name)
        pano = cv2.remap(image, self.map_x, self.map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return pano[:, :, ::-1].astype(np.float32) / 255.0

    def ring_mean_rgb(self, image: NDArray[np.uint8]) -> NDArray[np.float64]:
        """Mean RGB of the reference ring, [0, 1] (NaN without a ring)."""
        if self.ring_mask is None:
            return np.full(3, np.nan)
        return image[self.ring_mask][:, ::-1].mean(axis=0) / 255.0


def sector_features(panoramas: NDArray, n_sectors: int) -> NDArray[np.float64]:
    """Mean RGB of ``n_sectors`` equal column ranges (seed 003 II-1).

    Parameters
    ----------
    panoramas : ndarray, shape (T, rows, cols, 3) or (rows, cols, 3)
        ``cols`` must be a multiple of ``n_sectors``.
    n_sectors : int

    Returns
    -------
    ndarray, shape (T, n_sectors, 3) (or (n_sectors, 3))
    """
    P = np.asarray(panoramas, float)
    single = P.ndim == 3
    if single:
        P = P[None]
    T, Hr, C, _ = P.shape
    if n_sectors < 1 or C % n_sectors:
        raise ValueError(f"panorama width {C} is not a multiple of n_sectors={n_sectors}")
    F = P.reshape(T, Hr, n_sectors, C // n_sectors, 3).mean(axis=(1, 3))
    return F[0] if single else F


def rotate_features(F: NDArray[np.float64], shift_sectors: NDArray[np.float64]) -> NDArray[np.float64]:
    """Features seen from a heading turned by ``shift_sectors`` sectors (linear interpolation).

    Parameters
    ----------
    F : ndarray, shape (..., n, 3)
    shift_sectors : ndarray, shape (...)
        ``(phi_new - phi_old) / (2 pi / n)``: the new view's sector ``j`` is the old view's
        fractional sector ``j + shift``.

    Returns
    -------
    ndarray, shape (..., n, 3)
    """
    n = F.shape[-2]
    s = np.asarray(shift_sectors, float)
    base = np.floor(s).astype(int)
    frac = (s - base)[..., None, None]
    i0 = (base[..., None] + np.arange(n)) % n
    i1 = (i0 + 1) % n
    g0 = np.take_along_axis(F, i0[..., None], axis=-2)
    g1 = np.take_along_axis(F, i1[..., None], axis=-2)
    return (1.0 - frac) * g0 + frac * g1


def feature_distance(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Mean absolute difference over sectors and channels, in [0, 1]; shapes (..., n, 3)."""
    return np.mean(np.abs(a - b), axis=(-1, -2))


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
        n = features.shape[1]
        doubled = np.concatenate([features, features], axis=1)  # (N, 2n, 3)
        self._flat = doubled.reshape(-1, 3).astype(np.float32)
        self._arange = np.arange(n)
        self._table: NDArray[np.float32] | None = None

    def __len__(self) -> int:
        return len(self.poses)

    @property
    def n_sectors(self) -> int:
        """Sectors per view."""
        return self.features.shape[1]

    def expected(self, particles: NDArray[np.float64], *, exact: bool = False) -> NDArray[np.float64]:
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
        d, idx = self.tree.query(P[:, :2], k=2)
        n = self.n_sectors
        # the particle's sector j sees the world bearing phi_p + (j + 1/2) 2pi/n, which is the
        # node's fractional sector (phi_p - phi_node) / (2pi/n) + j
        shift = (P[:, None, 2] - self.poses[idx, 2]) * (n / (2 * math.pi))
        dsum = d[:, 0] + d[:, 1]
        w0 = np.where(dsum > 1e-12, d[:, 1] / np.maximum(dsum, 1e-12), 1.0).astype(np.float32)[:, None]
        if exact:
            R = self._rotate_exact(idx, shift)
            return R[:, 1] + w0[..., None] * (R[:, 0] - R[:, 1])
        table = self._rotation_table()
        steps = self.ROTATION_STEPS
        k = np.rint(shift * (steps / n)).astype(np.int64) % steps
        rows = idx * steps + k  # (P, 2)
        g0 = np.take(table, rows[:, 0], axis=0)
        g1 = np.take(table, rows[:, 1], axis=0)
        return (g1 + w0 * (g0 - g1)).reshape(len(P), n, 3)

    ROTATION_STEPS = 64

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

    def _rotation_table(self) -> NDArray[np.float32]:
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
