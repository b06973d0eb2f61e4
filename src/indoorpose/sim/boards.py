"""Rendered photos of calibration patterns through a distorted camera (for tests and experiments).

Every image pixel is traced back: its distorted position is undistorted to a ray (``cv2.undistortPoints``,
once per camera), the ray meets the board plane (the plane's homography), and the print texture is
sampled there, with ``supersample`` x ``supersample`` rays per pixel for anti-aliasing.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from indoorpose.calibration.patterns import Pattern
from indoorpose.camera import Camera

__all__ = ["BoardView", "render_board", "board_views", "seed002_webcam"]


@dataclass(frozen=True)
class BoardView:
    """A board pose: ``X_cam = R_board_to_cam @ X_board + t``, metres."""

    R_board_to_cam: NDArray[np.float64]
    t: NDArray[np.float64]


@lru_cache(maxsize=4)
def _rays(camera: Camera, supersample: int) -> NDArray[np.float64]:
    W, H = camera.known_size()
    k = supersample
    off = (np.arange(k) + 0.5) / k - 0.5
    u = (np.arange(W)[:, None] + off[None, :]).ravel()
    v = (np.arange(H)[:, None] + off[None, :]).ravel()
    uu, vv = np.meshgrid(u, v)
    xn = camera.undistort_points(np.column_stack([uu.ravel(), vv.ravel()]), normalized=True)
    return xn.reshape(H * k, W * k, 2)


@lru_cache(maxsize=4)
def _texture(pattern: Pattern, px_per_m: float) -> NDArray[np.float32]:
    return pattern.texture(px_per_m).astype(np.float32)


def render_board(pattern: Pattern, camera: Camera, view: BoardView, rng: np.random.Generator | None = None,
                 noise: float = 2.0, blur_px: float = 0.5, supersample: int = 2,
                 background: float = 110.0, px_per_m: float | None = None) -> NDArray[np.uint8]:
    """A grey photo of ``pattern`` seen by ``camera`` (which must know its image size).

    Parameters
    ----------
    pattern : Pattern
    camera : Camera
    view : BoardView
    rng : numpy.random.Generator, optional
        For the pixel noise (none without it).
    noise : float
        Gaussian pixel noise, grey levels (sd).
    blur_px : float
        Gaussian blur sd, pixels (lens and motion).
    supersample : int
        Rays per pixel and side.
    background : float
        Grey level off the board (a lighting gradient is added).
    px_per_m : float, optional
        Texture resolution (default: 8 texture pixels per square side at the finest sampling needed).

    Returns
    -------
    ndarray, shape (H, W), uint8
    """
    if camera.image_size is None:
        raise ValueError("render_board needs a camera with width and height")
    W, H = camera.image_size
    rays = _rays(camera, supersample)
    R, t = np.asarray(view.R_board_to_cam, float), np.asarray(view.t, float).ravel()
    # normalized (x, y, 1) ~ [r1 r2 t] (bx, by, 1): invert the board's homography
    Hb = np.column_stack([R[:, 0], R[:, 1], t])
    Hi = np.linalg.inv(Hb)
    x, y = rays[..., 0], rays[..., 1]
    q = Hi[:, 0, None, None] * x + Hi[:, 1, None, None] * y + Hi[:, 2, None, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        bx, by = q[0] / q[2], q[1] / q[2]
    # a point of the board is in front of the camera when its depth is positive
    depth = R[2, 0] * bx + R[2, 1] * by + t[2]
    if px_per_m is None:
        px_per_m = 1000.0 / max(pattern.square_m * 1000.0 / 64.0, 0.1)
    tex = _texture(pattern, float(px_per_m))
    x0, y0, _, _ = pattern.extent()
    mx = ((bx - x0) * px_per_m - 0.5).astype(np.float32)
    my = ((by - y0) * px_per_m - 0.5).astype(np.float32)
    bad = ~np.isfinite(mx) | ~np.isfinite(my) | (depth <= 0)
    mx[bad], my[bad] = -1e6, -1e6
    img = cv2.remap(tex, mx, my, cv2.INTER_AREA if supersample == 1 else cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_CONSTANT, borderValue=-1.0)
    gy, gx = np.mgrid[0:img.shape[0], 0:img.shape[1]]
    back = background * (0.8 + 0.4 * gx / img.shape[1]) * (0.9 + 0.2 * gy / img.shape[0])
    img = np.where(img < 0, back, 30.0 + img * (200.0 / 255.0)).astype(np.float32)
    if supersample > 1:
        img = cv2.resize(img, (W, H), interpolation=cv2.INTER_AREA)
    if blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_px)
    if rng is not None and noise > 0:
        img = img + rng.normal(0.0, noise, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def board_views(pattern: Pattern, camera: Camera, rng: np.random.Generator, n: int,
                max_tilt_deg: float = 45.0, fill: tuple[float, float] = (0.35, 0.75),
                margin_px: float = 12.0) -> list[BoardView]:
    """Random board poses that keep every pattern point in the image.

    Parameters
    ----------
    pattern : Pattern
    camera : Camera
    rng : numpy.random.Generator
    n : int
        Number of views.
    max_tilt_deg : float
        Largest tilt of the board about its x and y axes (0 = always frontal).
    fill : (float, float)
        Range of the board's width as a fraction of the image width.
    margin_px : float
        Every point at least this far inside the image.
    """
    W, H = camera.known_size()
    P = pattern.object_points
    x0, y0, x1, y1 = pattern.extent()
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    width_m = x1 - x0
    out: list[BoardView] = []
    tries = 0
    while len(out) < n:
        tries += 1
        if tries > 200 * n:
            raise ValueError("could not place the board in view; smaller fill or tilt")
        tilt = np.radians(rng.uniform(-max_tilt_deg, max_tilt_deg, 2))
        roll = np.radians(rng.uniform(-25, 25))
        R = Rotation.from_euler("zxy", [roll, tilt[0], tilt[1]]).as_matrix()
        f = rng.uniform(*fill)
        depth = camera.fx * width_m / (f * W)
        target = np.array([rng.uniform(0.3, 0.7) * W, rng.uniform(0.3, 0.7) * H])
        ray = camera.undistort_points(target[None], normalized=True)[0]
        t = depth * np.array([ray[0], ray[1], 1.0]) - R @ centre
        Xc = P @ R.T + t
        if np.any(Xc[:, 2] <= 0.05):
            continue
        uv = camera.project_camera_points(Xc)
        if np.all(np.isfinite(uv)) and np.all((uv >= margin_px) & (uv <= [W - 1 - margin_px, H - 1 - margin_px])):
            out.append(BoardView(R, t))
    return out


def seed002_webcam() -> Camera:
    """A 1280 x 720 webcam like seed 002's (fx 1256, fy 1252, cx 694, cy 373 px, section 7.1) with mild
    barrel distortion (the seed found its distortion small enough to ignore)."""
    return Camera(1256.0, 1252.0, 694.0, 373.0, (-0.08, 0.05, 0.0, 0.0, 0.0), 1280, 720)
