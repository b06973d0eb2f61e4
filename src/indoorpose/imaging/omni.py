"""Omnidirectional (catadioptric) camera images: the camera file, unwrapping to a panorama, sector features.

* An omnidirectional image is unwrapped to a panorama (``cv2.remap`` over the mirror annulus) and split into
  ``n`` non-overlapping sectors; the feature is the mean RGB of each sector in [0, 1]. Sector ``j`` covers the
  bearings ``[j, j + 1) 2 pi / n`` counter-clockwise from the robot's heading (seed 003 [Gross2003], section II).
* Features are rotated to another heading with linear interpolation between adjacent sectors.

Both the simulator (:mod:`indoorpose.sim.store`) and the appearance filter (:mod:`indoorpose.filters.appearance`)
use these; neither depends on the other.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml
from numpy.typing import NDArray

from indoorpose._io import FileFormatError, atomic_write_text, load_yaml_file

__all__ = ["OmniCamera", "Unwrapper", "sector_features", "rotate_features", "feature_distance"]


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
        for name in ("width", "height", "cx", "cy", "r_inner", "r_outer", "ring_inner", "ring_outer"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not np.isfinite(v):
                raise ValueError(f"field omni.{name}: expected a finite number, got {v!r}")
        if not (self.width > 0 and self.height > 0 and self.width <= 100_000 and self.height <= 100_000
                and int(self.width) == self.width and int(self.height) == self.height):
            raise ValueError(f"width and height must be whole numbers of pixels from 1 to 100000, got {self.width} x "
                             f"{self.height}")
        if not (0 <= self.cx <= self.width and 0 <= self.cy <= self.height):
            raise ValueError(f"the mirror centre ({self.cx:g}, {self.cy:g}) must lie in the {self.width} x "
                             f"{self.height} image")
        if not 0 <= self.r_inner < self.r_outer:
            raise ValueError(f"need 0 <= r_inner < r_outer, got {self.r_inner}, {self.r_outer}")
        reach = float(np.hypot(self.width, self.height))
        if self.r_outer > reach or self.ring_outer > reach:
            raise ValueError(f"r_outer {self.r_outer:g} / ring_outer {self.ring_outer:g} px is beyond the image's "
                             f"diagonal ({reach:.0f} px): the annulus would be outside the image")
        if not 0 <= self.ring_inner <= self.ring_outer:
            raise ValueError(f"need 0 <= ring_inner <= ring_outer, got {self.ring_inner}, {self.ring_outer}")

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
