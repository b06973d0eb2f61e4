"""Render synthetic grayscale views of a room whose walls carry the site map's markers.

Each marker (with a white quiet zone of one cell) is warped into the image with
``cv2.warpPerspective`` from the homography of its plane, at ``supersample`` times the
resolution, then the image is area-downsampled, lens distortion is applied with
``cv2.remap`` and blur, illumination gradient, sensor noise and occluders are added.
Ground truth (pose, projected corners of every marker in view) comes with the image.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from indoorpose.camera import Camera
from indoorpose.markers.families import bits_per_side, is_coded, opencv_dictionary_id
from indoorpose.sitemap import Marker, SiteMap

__all__ = ["RenderOptions", "RenderedView", "Renderer", "Room", "look_at", "best_heading"]


@dataclass(frozen=True)
class Room:
    """An axis-aligned box room: walls, floor and ceiling drawn behind the markers.

    Attributes
    ----------
    x_range, y_range, z_range : (float, float)
        Extent in world metres (floor at ``z_range[0]``).
    wall_grey, floor_grey, ceiling_grey : float
        Base grey levels (0-255); each wall gets a slightly different shade.
    """

    x_range: tuple[float, float]
    y_range: tuple[float, float]
    z_range: tuple[float, float] = (0.0, 3.0)
    wall_grey: float = 175.0
    floor_grey: float = 110.0
    ceiling_grey: float = 205.0

    def faces(self) -> list[tuple[NDArray[np.float64], float]]:
        """The six faces as (4 x 3 corner array, grey level)."""
        (x0, x1), (y0, y1), (z0, z1) = self.x_range, self.y_range, self.z_range
        g = self.wall_grey
        return [
            (np.array([[x0, y0, z0], [x0, y1, z0], [x0, y1, z1], [x0, y0, z1]], float), g),
            (np.array([[x1, y0, z0], [x1, y1, z0], [x1, y1, z1], [x1, y0, z1]], float), g - 12),
            (np.array([[x0, y0, z0], [x1, y0, z0], [x1, y0, z1], [x0, y0, z1]], float), g + 8),
            (np.array([[x0, y1, z0], [x1, y1, z0], [x1, y1, z1], [x0, y1, z1]], float), g - 6),
            (np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0]], float), self.floor_grey),
            (np.array([[x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]], float), self.ceiling_grey),
        ]


def _clip_near(poly: NDArray[np.float64], near: float) -> NDArray[np.float64]:
    """Sutherland-Hodgman clipping of a camera-frame polygon (K, 3) to ``z >= near``."""
    out = []
    k = len(poly)
    for i in range(k):
        a, b = poly[i], poly[(i + 1) % k]
        ina, inb = a[2] >= near, b[2] >= near
        if ina:
            out.append(a)
        if ina != inb:
            t = (near - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out).reshape(-1, 3)


@dataclass(frozen=True)
class RenderOptions:
    """Image degradations.

    Attributes
    ----------
    noise_std : float
        Gaussian sensor noise, grey levels (0-255).
    blur_sigma : float
        Gaussian blur, pixels (0 = none).
    gradient : float
        Illumination gradient: brightness varies by +-``gradient`` (fraction) across the image.
    occlusion_probability : float
        Probability that a visible marker is partly covered by an occluder.
    background : float
        Wall grey level.
    texture : float
        Amplitude (grey levels) of the low-frequency wall texture (0 = plain wall).
    supersample : int
        Rendering resolution factor before area downsampling (anti-aliasing).
    quiet_zone_cells : int
        White margin around each marker, in marker cells.
    """

    noise_std: float = 2.0
    blur_sigma: float = 0.0
    gradient: float = 0.0
    occlusion_probability: float = 0.0
    background: float = 170.0
    texture: float = 12.0
    supersample: int = 2
    quiet_zone_cells: int = 1


@dataclass
class RenderedView:
    """A rendered image with its ground truth.

    Attributes
    ----------
    image : ndarray, shape (H, W), uint8
    R_world_to_cam : ndarray, shape (3, 3)
    camera_center : ndarray, shape (3,)
    corners : dict
        ``(family, id) -> ndarray (4, 2)``: true (distorted) pixel corners TL, TR, BR, BL of
        every marker drawn, even if partly outside the image.
    occluded : list of (family, id)
        Markers that got an occluder.
    centers : dict
        ``(family, id) -> ndarray (2,)``: true (distorted) pixel position of each drawn marker's centre.
    """

    image: NDArray[np.uint8]
    R_world_to_cam: NDArray[np.float64]
    camera_center: NDArray[np.float64]
    corners: dict = field(default_factory=dict)
    occluded: list = field(default_factory=list)
    centers: dict = field(default_factory=dict)

    def fully_visible(self, width: int, height: int, margin: float = 2.0) -> list[tuple[str, int]]:
        """Markers whose four corners lie inside the image by ``margin`` px and are not occluded."""
        keys = []
        for key, c in self.corners.items():
            if key in self.occluded:
                continue
            if np.all(c[:, 0] >= margin) and np.all(c[:, 0] <= width - 1 - margin) and \
                    np.all(c[:, 1] >= margin) and np.all(c[:, 1] <= height - 1 - margin):
                keys.append(key)
        return keys


def look_at(
    camera_center: NDArray[np.float64], target: NDArray[np.float64], world_up=(0.0, 0.0, 1.0), roll: float = 0.0
) -> NDArray[np.float64]:
    """Rotation world -> OpenCV camera frame for a camera at ``camera_center`` looking at ``target``.

    Parameters
    ----------
    camera_center, target : array_like, shape (3,)
        Metres, world frame.
    world_up : array_like, shape (3,)
        The world direction that appears up in the image (camera -y).
    roll : float
        Rotation about the optical axis, radians.

    Returns
    -------
    R_world_to_cam : ndarray, shape (3, 3)
    """
    c = np.asarray(camera_center, float)
    z = np.asarray(target, float) - c
    z /= np.linalg.norm(z)
    up = np.asarray(world_up, float)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.vstack([x, y, z])
    if roll:
        cr, sr = np.cos(roll), np.sin(roll)
        R = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1.0]]) @ R
    return R


class Renderer:
    """Renders views of one site through one camera (caches textures and distortion maps).

    Parameters
    ----------
    site : SiteMap
    camera : Camera
        Must have ``width`` and ``height``.
    options : RenderOptions
    room : Room, optional
        Walls, floor and ceiling to draw behind the markers (otherwise a textured backdrop).
    """

    def __init__(self, site: SiteMap, camera: Camera, options: RenderOptions | None = None,
                 room: Room | None = None) -> None:
        self.room = room
        if camera.image_size is None:
            raise ValueError("Renderer: the camera needs width and height")
        self.site = site
        self.camera = camera
        self.options = options or RenderOptions()
        self._textures: dict[tuple[str, int, int], NDArray[np.float32]] = {}
        self._dist_maps: tuple[NDArray[np.float32], NDArray[np.float32]] | None = None

    # ------------------------------------------------------------------ helpers
    def _coded_texture(self, marker: Marker, side: float) -> NDArray[np.float32]:
        n = int(np.clip(2 ** np.ceil(np.log2(max(side, 16.0))), 16, 1024))
        key = (marker.family, marker.id, n)
        tex = self._textures.get(key)
        if tex is None:
            from indoorpose.markers.coded import PRINT_MARGIN, render_target

            tex = render_target(marker.id, n, n / (1 + 2 * PRINT_MARGIN), supersample=2) * np.float32(255)
            self._textures[key] = tex
        return tex

    def _texture(self, marker: Marker, k: int) -> NDArray[np.float32]:
        key = (marker.family, marker.id, k)
        tex = self._textures.get(key)
        if tex is None:
            cells = bits_per_side(marker.family)
            dictionary = cv2.aruco.getPredefinedDictionary(opencv_dictionary_id(marker.family))
            core = cv2.aruco.generateImageMarker(dictionary, marker.id, cells * k, borderBits=1)
            m = self.options.quiet_zone_cells * k
            tex = np.full((cells * k + 2 * m, cells * k + 2 * m), 255, np.float32)
            tex[m:m + cells * k, m:m + cells * k] = core
            self._textures[key] = tex
        return tex

    def _distortion_maps(self):
        if self._dist_maps is None:
            w, h = self.camera.known_size()
            u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
            ideal = self.camera.undistort_points(np.column_stack([u.ravel(), v.ravel()]))
            self._dist_maps = (ideal[:, 0].reshape(h, w).astype(np.float32),
                               ideal[:, 1].reshape(h, w).astype(np.float32))
        return self._dist_maps

    # ------------------------------------------------------------------- render
    def render(
        self,
        R_world_to_cam: NDArray[np.float64],
        camera_center: NDArray[np.float64],
        rng: np.random.Generator | None = None,
    ) -> RenderedView:
        """Render the view from one pose.

        Parameters
        ----------
        R_world_to_cam : array_like, shape (3, 3)
        camera_center : array_like, shape (3,)
            Metres, world frame.
        rng : numpy.random.Generator, optional
            Source of noise and occluders (default: seeded with 0).

        Returns
        -------
        RenderedView
        """
        rng = rng or np.random.default_rng(0)
        opt = self.options
        cam = self.camera
        R = np.asarray(R_world_to_cam, float)
        S = np.asarray(camera_center, float)
        ss = max(1, int(opt.supersample))
        cam_ss = Camera(cam.fx, cam.fy, cam.cx, cam.cy, (), cam.width, cam.height).scaled(ss)
        W, H = cam_ss.known_size()
        width, height = cam.known_size()
        img = self._background(W, H, rng)
        if self.room is not None:
            self._draw_room(img, self.room, cam_ss, R, S)
        view = RenderedView(np.zeros((height, width), np.uint8), R, S)
        # draw far markers first so that near ones cover them
        order = sorted(self.site, key=lambda m: -float(np.linalg.norm(m.center - S)))
        occluders = []
        for marker in order:
            if float(marker.normal @ (S - marker.center)) <= 0:
                continue  # seen from behind
            coded = is_coded(marker.family)
            if coded:
                from indoorpose.markers.coded import PRINT_MARGIN

                scale = 1 + 2 * PRINT_MARGIN
            else:
                cells = bits_per_side(marker.family)
                qz = opt.quiet_zone_cells
                scale = (cells + 2 * qz) / cells
            paper = marker.center + (marker.corners - marker.center) * scale
            Xc = (paper - S) @ R.T
            if np.any(Xc[:, 2] < 0.05):
                continue
            pts = cam_ss.project_camera_points(Xc)
            if not np.all(np.isfinite(pts)):
                continue
            x0, y0 = np.floor(pts.min(axis=0)).astype(int)
            x1, y1 = np.ceil(pts.max(axis=0)).astype(int) + 1
            x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, W), min(y1, H)
            if x1 <= x0 or y1 <= y0:
                continue
            side = float(np.max(np.linalg.norm(np.roll(pts, -1, axis=0) - pts, axis=1)))
            if coded:
                tex = self._coded_texture(marker, side)
            else:
                k = int(np.clip(np.ceil(side / (cells + 2 * qz)), 1, 64))
                tex = self._texture(marker, k)
            n = tex.shape[0]
            src = np.array([[-0.5, -0.5], [n - 0.5, -0.5], [n - 0.5, n - 0.5], [-0.5, n - 0.5]], np.float32)
            Hm = cv2.getPerspectiveTransform(src, (pts - [x0, y0]).astype(np.float32))
            size = (x1 - x0, y1 - y0)
            warped = cv2.warpPerspective(tex, Hm, size, flags=cv2.INTER_LINEAR, borderValue=0)
            mask = cv2.warpPerspective(np.ones_like(tex), Hm, size, flags=cv2.INTER_LINEAR, borderValue=0)
            roi = img[y0:y1, x0:x1]
            roi *= 1.0 - mask
            roi += warped * mask
            view.corners[marker.key] = cam.project(marker.corners, R, S)
            view.centers[marker.key] = cam.project(marker.center[None], R, S)[0]
            if opt.occlusion_probability > 0 and rng.random() < opt.occlusion_probability:
                occluders.append((pts, marker.key))
        for pts, key in occluders:
            self._occlude(img, pts, rng)
            view.occluded.append(key)
        small = cv2.resize(img, (width, height), interpolation=cv2.INTER_AREA) if ss > 1 else img
        if cam.has_distortion:
            mx, my = self._distortion_maps()
            small = cv2.remap(small, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        if opt.blur_sigma > 0:
            small = cv2.GaussianBlur(small, (0, 0), opt.blur_sigma)
        if opt.gradient:
            h, w = small.shape
            ang = rng.uniform(0, 2 * np.pi)
            u, v = np.meshgrid(np.linspace(-1, 1, w, dtype=np.float32), np.linspace(-1, 1, h, dtype=np.float32))
            ramp = 1.0 + opt.gradient * (np.cos(ang) * u + np.sin(ang) * v) / np.sqrt(2)
            small = small * ramp
        if opt.noise_std > 0:
            small = small + rng.normal(0.0, opt.noise_std, small.shape).astype(np.float32)
        view.image = np.clip(np.rint(small), 0, 255).astype(np.uint8)
        return view

    def _draw_room(self, img: NDArray[np.float32], room: Room, cam_ss: Camera, R, S) -> None:
        texture = img - np.float32(self.options.background)  # keep the backdrop's texture as wall texture
        img[:] = 0.0
        for corners, grey in room.faces():
            poly = _clip_near((corners - S) @ R.T, 0.02)
            if len(poly) < 3:
                continue
            pts = cam_ss.project_camera_points(poly)
            pts = np.clip(pts, -1e5, 1e5)
            cv2.fillConvexPoly(img, np.round(pts * 16).astype(np.int32), float(grey), lineType=cv2.LINE_AA,
                               shift=4)
        img += texture

    def _background(self, W: int, H: int, rng: np.random.Generator) -> NDArray[np.float32]:
        low = rng.normal(0.0, 1.0, (max(H // 64, 2), max(W // 64, 2))).astype(np.float32)
        smooth = np.asarray(cv2.resize(low, (W, H), interpolation=cv2.INTER_CUBIC), dtype=np.float32)
        return np.float32(self.options.background) + np.float32(self.options.texture) * smooth

    def _occlude(self, img: NDArray[np.float32], pts: NDArray[np.float64], rng: np.random.Generator) -> None:
        # a grey bar covering 30-60 % of the marker's extent along one side
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        ext = hi - lo
        frac = rng.uniform(0.3, 0.6)
        if rng.random() < 0.5:
            x0, x1 = lo[0] - ext[0] * 0.1, lo[0] + ext[0] * frac
            y0, y1 = lo[1] - ext[1] * 0.1, hi[1] + ext[1] * 0.1
        else:
            x0, x1 = lo[0] - ext[0] * 0.1, hi[0] + ext[0] * 0.1
            y0, y1 = hi[1] - ext[1] * frac, hi[1] + ext[1] * 0.1
        if rng.random() < 0.5:  # mirror to the other side
            cx, cy = (lo + hi) / 2
            if x1 - x0 < ext[0]:
                x0, x1 = 2 * cx - x1, 2 * cx - x0
            else:
                y0, y1 = 2 * cy - y1, 2 * cy - y0
        h, w = img.shape
        xa, xb = int(max(np.floor(x0), 0)), int(min(np.ceil(x1), w))
        ya, yb = int(max(np.floor(y0), 0)), int(min(np.ceil(y1), h))
        if xb > xa and yb > ya:
            img[ya:yb, xa:xb] = float(rng.uniform(60, 140))


def best_heading(site: SiteMap, cam: Camera, S: NDArray[np.float64], prev: float | None = None) -> float:
    """The level heading (rad, from the x axis, 10 degree steps) from ``S`` that sees the most markers whole.

    A marker counts when it faces the camera and all four corners fall 5 px inside the image with at least 14 px
    across; with ``prev`` given, ties go to the heading closest to it (0.02 markers per radian of turn).

    Parameters
    ----------
    site : SiteMap
    cam : Camera
    S : (3,) array
        Camera centre in the map frame, metres.
    prev : float, optional
        The previous heading, radians.

    Returns
    -------
    float
        Heading in radians, in [0, 2 pi).
    """
    best, best_score = 0.0, -np.inf
    width, height = cam.known_size()
    for yaw in np.deg2rad(np.arange(0, 360, 10)):
        R = look_at(S, S + [np.cos(yaw), np.sin(yaw), 0.0])
        count = 0
        for m in site:
            if m.normal @ (S - m.center) <= 0:
                continue
            uv = cam.project(m.corners, R, S)
            if np.all(np.isfinite(uv)) and np.all(uv >= 5) and np.all(uv[:, 0] < width - 5) \
                    and np.all(uv[:, 1] < height - 5) and np.ptp(uv[:, 0]) > 14:
                count += 1
        score = count - (0.0 if prev is None else 0.02 * abs(np.angle(np.exp(1j * (yaw - prev)))))
        if score > best_score:
            best, best_score = float(yaw), score
    return best
