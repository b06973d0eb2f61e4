"""Pinhole camera with OpenCV's distortion model (seed 002 [LCAV2017], section 5), and its files.

Pixel coordinates follow OpenCV: the centre of the top-left pixel is (0, 0), u right, v down.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray

from indoorpose._io import FileFormatError, atomic_write_text, excerpt, load_yaml_file

__all__ = ["Camera", "MAX_IMAGE_SIDE_PX"]

_VALID_DIST_LENGTHS = (0, 4, 5, 8)
#: largest image width or height a camera file may give, pixels
MAX_IMAGE_SIDE_PX = 100_000


#: the fields of our camera YAML
_OUR_KEYS = ("fx", "fy", "cx", "cy", "dist", "width", "height", "distortion_model")


@dataclass(frozen=True)
class Camera:
    """A calibrated camera: pinhole with OpenCV's radial-tangential distortion, or a fisheye (equidistant) lens.

    Parameters
    ----------
    fx, fy : float
        Focal lengths in pixels.
    cx, cy : float
        Principal point in pixels (OpenCV convention, top-left pixel centre at (0, 0)).
    dist : sequence of float
        Distortion in OpenCV's order ``k1, k2, p1, p2[, k3[, k4, k5, k6]]``: 0, 4, 5 or 8 values.
        The model (seed 002 section 5) is
        ``x'' = x' (1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 + k5 r^4 + k6 r^6)
        + 2 p1 x'y' + p2 (r^2 + 2 x'^2)`` and the same for ``y''`` with p1, p2 swapped.
    width, height : int, optional
        Image size in pixels.
    model : {"pinhole", "equidistant"}
        ``pinhole``: ``dist`` as above (ROS plumb_bob / rational_polynomial). ``equidistant``: OpenCV's fisheye
        model (ROS ``equidistant``), ``dist = k1, k2, k3, k4``: a ray at angle ``theta = atan(r)`` from the axis
        lands at ``theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)``,
        ``x'' = x' theta_d / r``.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple[float, ...] = field(default=())
    width: int | None = None
    height: int | None = None
    model: str = "pinhole"

    def __post_init__(self) -> None:
        if self.model not in ("pinhole", "equidistant"):
            raise ValueError(f"Camera.model: pinhole or equidistant, got {excerpt(self.model)}")
        for name in ("fx", "fy", "cx", "cy"):
            value = getattr(self, name)
            if isinstance(value, (bool, np.bool_, str)):
                raise ValueError(f"Camera.{name}: expected a number, got {excerpt(value)}")
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"Camera.{name}: expected a number, got {excerpt(value)}") from None
            if not math.isfinite(value):
                raise ValueError(f"Camera.{name}: must be finite, got {value}")
            object.__setattr__(self, name, value)
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"Camera.fx/fy: focal lengths must be positive, got {self.fx}, {self.fy}")
        try:
            dist = tuple(float(d) for d in np.asarray(self.dist, dtype=float).ravel())
        except (TypeError, ValueError):
            raise ValueError(f"Camera.dist: expected numbers, got {excerpt(self.dist)}") from None
        if self.model == "equidistant" and len(dist) not in (0, 4):
            raise ValueError(f"Camera.dist: the equidistant (fisheye) model has 4 coefficients (k1 k2 k3 k4), got "
                             f"{len(dist)}")
        if len(dist) not in _VALID_DIST_LENGTHS:
            raise ValueError(
                f"Camera.dist: expected 0, 4, 5 or 8 coefficients (k1 k2 p1 p2 [k3 [k4 k5 k6]]), got {len(dist)}"
            )
        if not all(math.isfinite(d) for d in dist):
            raise ValueError(f"Camera.dist: coefficients must be finite, got {dist}")
        object.__setattr__(self, "dist", dist)
        for name in ("width", "height"):
            value = getattr(self, name)
            if value is not None:
                number = isinstance(value, (int, float, np.integer, np.floating))
                ok = (number and not isinstance(value, (bool, np.bool_)) and math.isfinite(value)
                      and int(value) == value and 0 < int(value) <= MAX_IMAGE_SIDE_PX)
                if not ok:
                    raise ValueError(f"Camera.{name}: must be a whole number of pixels from 1 to {MAX_IMAGE_SIDE_PX}, "
                                     f"got {excerpt(value)}")
                object.__setattr__(self, name, int(value))

    def check_distortion(self) -> None:
        """Refuse a distortion model that is not monotonic and invertible over the image, or that bends the image's
        corners by more than 4x (a lens model, not a typo such as ``k1: 1e6``). Run on every camera file read and
        every calibration; not on construction, which solvers do per iteration with trial values.

        Along the radius of the farthest image corner (from the principal point, in normalized coordinates ``R``),
        ``r_d(r) = r (1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 + k5 r^4 + k6 r^6)`` must rise monotonically
        from 0 until it reaches ``R``, at an undistorted radius ``r*`` with ``1/4 <= R / r* <= 4``. Tangential
        terms are bounded by ``|p1|, |p2| <= 0.1``.
        """
        if not any(self.dist):
            return
        d = list(self.dist) + [0.0] * (8 - len(self.dist))
        k1, k2, p1, p2, k3, k4, k5, k6 = d
        w = self.width if self.width is not None else 2.0 * self.cx
        h = self.height if self.height is not None else 2.0 * self.cy
        du = max(abs(self.cx), abs(w - self.cx)) / self.fx
        dv = max(abs(self.cy), abs(h - self.cy)) / self.fy
        R = math.hypot(du, dv)
        if not R > 0:
            return
        if self.model == "equidistant":  # theta_d(theta) must rise from 0 until it reaches the image corner
            theta = np.linspace(0.0, np.pi / 2, 2001)[1:]
            t2 = theta * theta
            e1, e2, e3, e4 = self.dist
            td = theta * (1 + t2 * (e1 + t2 * (e2 + t2 * (e3 + t2 * e4))))
            reach = np.flatnonzero(td >= R)
            end = reach[0] + 1 if reach.size else len(td)  # a lens wider than 180 degrees leaves the corners dark
            if not np.all(np.diff(td[:end]) > 0) or not 0.5 <= td[end - 1] / theta[end - 1] <= 2.0:
                raise ValueError(f"Camera.dist {tuple(round(v, 6) for v in self.dist)} (equidistant): the distorted "
                                 "angle theta_d does not rise monotonically with the ray's angle, within 0.5-2x of "
                                 f"it, out to the image corner (normalized radius {R:.3f}) or 90 degrees - a wrong "
                                 "coefficient?")
            return
        if max(abs(p1), abs(p2)) > 0.1:
            raise ValueError(f"Camera.dist: tangential coefficients p1 = {p1:g}, p2 = {p2:g} are over 0.1; no lens "
                             "bends this much (a misplaced coefficient?)")
        r = np.linspace(0.0, 4.0 * R, 1001)[1:]
        r2 = r * r
        num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
        rd = np.where(den > 0, r * num / np.where(den > 0, den, 1.0), -np.inf)
        reach = np.flatnonzero(rd >= R)
        rising = np.all(np.diff(rd[: reach[0] + 1]) > 0) if reach.size else False
        why = None
        if not reach.size or not rising:
            why = (f"not monotonic over the image: the distorted radius turns back before it reaches the image corner "
                   f"(normalized radius {R:.3f})" if reach.size or np.any(np.diff(rd) <= 0) else
                   f"compresses the image corner (normalized radius {R:.3f}) to beyond 4x the pinhole field of view")
        else:
            ratio = R / r[reach[0]]
            if not 0.25 <= ratio <= 4.0:
                why = (f"bends the image corner by {ratio:.3g}x (from an undistorted radius of {r[reach[0]]:.3g} to "
                       f"{R:.3f}); lens models of this camera type stay within 4x")
        if why:
            raise ValueError(f"Camera.dist {tuple(round(v, 6) for v in self.dist)}: {why} - a wrong coefficient "
                             "(k1, k2, ... in the wrong order or scale?)")

    # ------------------------------------------------------------------ matrices
    @property
    def K(self) -> NDArray[np.float64]:
        """Intrinsic matrix, shape (3, 3)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> NDArray[np.float64]:
        """Distortion coefficients as OpenCV expects them, shape (k,) (zeros(4) if none)."""
        return np.array(self.dist if self.dist else (0.0, 0.0, 0.0, 0.0), dtype=float)

    @property
    def has_distortion(self) -> bool:
        """True when any distortion coefficient is non-zero."""
        return any(d != 0.0 for d in self.dist)

    @property
    def image_size(self) -> tuple[int, int] | None:
        """``(width, height)`` in pixels, or None if unknown."""
        if self.width is None or self.height is None:
            return None
        return (self.width, self.height)

    def known_size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels; ValueError when the camera file gives none."""
        if self.width is None or self.height is None:
            raise ValueError("the camera has no image size (width and height): this needs one")
        return (self.width, self.height)

    def size_mismatch(self, image: NDArray, name: str = "the camera") -> str:
        """Why ``image`` (H, W[, C]) does not fit this camera's calibrated size ("" when it does or the size is
        unknown); ``name`` is how the message calls the camera."""
        size = self.image_size
        if size is not None and (image.shape[1], image.shape[0]) != size:
            return f"image is {image.shape[1]}x{image.shape[0]} but {name} is calibrated for {size[0]}x{size[1]}"
        return ""

    def scaled(self, factor: float) -> "Camera":
        """The same camera for an image resized by ``factor`` (pixel-centre convention kept).

        Parameters
        ----------
        factor : float
            Resize factor (2 = twice as many pixels per side).
        """
        return Camera(
            self.fx * factor,
            self.fy * factor,
            (self.cx + 0.5) * factor - 0.5,
            (self.cy + 0.5) * factor - 0.5,
            self.dist,
            None if self.width is None else int(round(self.width * factor)),
            None if self.height is None else int(round(self.height * factor)),
            self.model,
        )

    # --------------------------------------------------------------- projection
    def project(
        self,
        world_points: ArrayLike,
        R_world_to_cam: ArrayLike,
        camera_center: ArrayLike,
    ) -> NDArray[np.float64]:
        """Project world points to (distorted) pixels.

        Parameters
        ----------
        world_points : array_like, shape (N, 3)
            Metres, world frame.
        R_world_to_cam : array_like, shape (3, 3)
            Rotation world -> OpenCV camera frame (x right, y down, z forward).
        camera_center : array_like, shape (3,)
            Camera centre in world metres.

        Returns
        -------
        pixels : ndarray, shape (N, 2)
            ``(u, v)``; points at or behind the camera plane are NaN.
        """
        P = np.asarray(world_points, dtype=float).reshape(-1, 3)
        R = np.asarray(R_world_to_cam, dtype=float).reshape(3, 3)
        S = np.asarray(camera_center, dtype=float).reshape(3)
        Xc = (P - S) @ R.T
        return self.project_camera_points(Xc)

    def project_camera_points(self, camera_points: ArrayLike) -> NDArray[np.float64]:
        """Project points given in the OpenCV camera frame.

        Parameters
        ----------
        camera_points : array_like, shape (N, 3)
            Metres, camera frame.

        Returns
        -------
        pixels : ndarray, shape (N, 2)
            NaN where ``z <= 0``.
        """
        Xc = np.asarray(camera_points, dtype=float).reshape(-1, 3)
        z = Xc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xn = Xc[:, 0] / z
            yn = Xc[:, 1] / z
        xd, yd = self._distort_normalized(xn, yn)
        uv = np.column_stack([self.fx * xd + self.cx, self.fy * yd + self.cy])
        uv[z <= 0] = np.nan
        return uv

    def projection_jacobian(self, camera_points: ArrayLike) -> NDArray[np.float64]:
        """Derivatives of :meth:`project_camera_points` with respect to the points, shape (N, 2, 3), px/m.

        Analytic, distortion included (the rational radial-tangential model and the equidistant fisheye); NaN where
        ``z <= 0``.
        """
        Xc = np.asarray(camera_points, dtype=float).reshape(-1, 3)
        z = Xc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            x, y, iz = Xc[:, 0] / z, Xc[:, 1] / z, 1.0 / z
        # d(x, y)/dX for x = X/Z, y = Y/Z
        dn = np.zeros((len(Xc), 2, 3))
        dn[:, 0, 0], dn[:, 0, 2] = iz, -x * iz
        dn[:, 1, 1], dn[:, 1, 2] = iz, -y * iz
        D = self._distortion_jacobian(x, y)  # (N, 2, 2): d(xd, yd)/d(x, y)
        out = np.array([self.fx, self.fy])[None, :, None] * np.einsum("nij,njk->nik", D, dn)
        out[z <= 0] = np.nan
        return out

    def _distortion_jacobian(self, x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
        """d(xd, yd)/d(x, y) of :meth:`_distort_normalized`, shape (N, 2, 2)."""
        J = np.zeros((len(x), 2, 2))
        if not self.has_distortion or (self.model != "equidistant" and not any(self.dist)):
            J[:, 0, 0] = J[:, 1, 1] = 1.0
            return J
        if self.model == "equidistant":
            k1, k2, k3, k4 = self.dist
            r = np.hypot(x, y)
            theta = np.arctan(r)
            t2 = theta * theta
            poly = 1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))
            theta_d = theta * poly
            # d theta_d / d theta = 1 + 3 k1 t^2 + 5 k2 t^4 + 7 k3 t^6 + 9 k4 t^8; d theta / dr = 1 / (1 + r^2)
            dtd = (1 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))) / (1 + r * r)
            safe = r > 1e-9
            rs = np.where(safe, r, 1.0)
            s = np.where(safe, theta_d / rs, 1.0)  # xd = s x, s = theta_d / r
            ds_dr = np.where(safe, (dtd - s) / rs, 0.0)
            ux, uy = np.where(safe, x / rs, 0.0), np.where(safe, y / rs, 0.0)  # dr/dx, dr/dy
            J[:, 0, 0] = s + x * ds_dr * ux
            J[:, 0, 1] = x * ds_dr * uy
            J[:, 1, 0] = y * ds_dr * ux
            J[:, 1, 1] = s + y * ds_dr * uy
            return J
        d = list(self.dist) + [0.0] * (8 - len(self.dist))
        k1, k2, p1, p2, k3, k4, k5, k6 = d
        r2 = x * x + y * y
        num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
        radial = num / den
        # d radial / d r2 = (num' den - num den') / den^2
        dnum = k1 + r2 * (2 * k2 + r2 * 3 * k3)
        dden = k4 + r2 * (2 * k5 + r2 * 3 * k6)
        drad = (dnum * den - num * dden) / (den * den)
        # xd = x radial + 2 p1 x y + p2 (r2 + 2 x^2); yd = y radial + p1 (r2 + 2 y^2) + 2 p2 x y; d r2 = 2x dx + 2y dy
        J[:, 0, 0] = radial + x * drad * 2 * x + 2 * p1 * y + p2 * 6 * x
        J[:, 0, 1] = x * drad * 2 * y + 2 * p1 * x + p2 * 2 * y
        J[:, 1, 0] = y * drad * 2 * x + p1 * 2 * x + 2 * p2 * y
        J[:, 1, 1] = radial + y * drad * 2 * y + p1 * 6 * y + 2 * p2 * x
        return J

    def _distort_normalized(self, x: NDArray[np.float64], y: NDArray[np.float64]):
        if not self.has_distortion:
            return x, y
        if self.model == "equidistant":
            k1, k2, k3, k4 = self.dist
            r = np.hypot(x, y)
            theta = np.arctan(r)
            t2 = theta * theta
            # theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8); x'' = x' theta_d / r
            theta_d = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
            with np.errstate(divide="ignore", invalid="ignore"):
                scale = np.where(r > 1e-12, theta_d / r, 1.0)
            return x * scale, y * scale
        if not any(self.dist):
            return
        d = list(self.dist) + [0.0] * (8 - len(self.dist))
        k1, k2, p1, p2, k3, k4, k5, k6 = d
        r2 = x * x + y * y
        radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return xd, yd

    def undistort_points(self, pixels: ArrayLike, *, normalized: bool = False) -> NDArray[np.float64]:
        """Remove lens distortion from pixel coordinates.

        Parameters
        ----------
        pixels : array_like, shape (N, 2)
            Distorted pixels as detected.
        normalized : bool
            If True return normalized image coordinates ``(X/Z, Y/Z)``; otherwise ideal
            (distortion-free) pixels of the same camera matrix.

        Returns
        -------
        points : ndarray, shape (N, 2)
        """
        uv = np.asarray(pixels, dtype=float).reshape(-1, 2)
        if uv.shape[0] == 0:
            return np.zeros((0, 2))
        if self.has_distortion and self.model == "equidistant":
            xn = self._undistort_equidistant(uv)
        elif self.has_distortion:
            xn = np.asarray(cv2.undistortPoints(
                uv.reshape(-1, 1, 2),
                self.K,
                self.dist_coeffs,
                R=None,
                P=None,
                # stop once the points reproject within 1e-10 px (at 1e-14 it ran all 100 iterations)
                criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10),
            ), dtype=float).reshape(-1, 2)
        else:
            xn = np.column_stack([(uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy])
        if normalized:
            return xn
        return np.column_stack([xn[:, 0] * self.fx + self.cx, xn[:, 1] * self.fy + self.cy])

    def _undistort_equidistant(self, uv: NDArray[np.float64]) -> NDArray[np.float64]:
        """Normalized coordinates of fisheye pixels: ``theta`` from ``theta_d`` by Newton's method (``theta_d`` rises
        monotonically, :meth:`check_distortion`). By hand because ``cv2.fisheye.undistortPoints`` clamps ``theta_d``
        at 90 degrees, which moves the rays of a wide lens's image corners by degrees."""
        k1, k2, k3, k4 = self.dist
        xd = (uv[:, 0] - self.cx) / self.fx
        yd = (uv[:, 1] - self.cy) / self.fy
        theta_d = np.hypot(xd, yd)
        theta = theta_d.copy()
        for _ in range(30):
            t2 = theta * theta
            f = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - theta_d
            df = 1 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))
            step = f / df
            theta = np.clip(theta - step, 0.0, np.pi / 2 - 1e-9)
            if np.all(np.abs(step) < 1e-14):
                break
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(theta_d > 1e-12, np.tan(theta) / theta_d, 1.0)
        return np.column_stack([xd * scale, yd * scale])

    def rectified_projection(self, width: int | None = None, height: int | None = None) -> NDArray[np.float64]:
        """CameraInfo's ``P`` (3, 4): the projection of the rectified image, as ROS's camera_calibration writes it:
        ``[K | 0]`` without distortion, else OpenCV's optimal new camera matrix with alpha 0 (only valid pixels;
        ``cv2.fisheye``'s with balance 0 for a fisheye) for the image size (default: the camera's)."""
        size = (int(width or self.width or 2 * self.cx + 1), int(height or self.height or 2 * self.cy + 1))
        Kp: object = self.K
        if self.has_distortion and self.model == "equidistant":
            Kp = cv2.fisheye.estimateNewCameraMatrixForUndistortRectify(self.K, np.asarray(self.dist, float), size,
                                                                        np.eye(3), balance=0.0)
        elif self.has_distortion:
            Kp, _ = cv2.getOptimalNewCameraMatrix(self.K, self.dist_coeffs, size, 0.0)
        return np.hstack([np.asarray(Kp, float), np.zeros((3, 1))])

    def opencv_inputs(self, pixels: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``(points, K, dist)`` to give OpenCV's pinhole functions (``solvePnP``, ``undistortPoints``) for detected
        ``pixels`` (N, 2): the pixels and this camera's K and coefficients; for a fisheye lens, which those functions
        do not model, the undistorted pixels with the same K and no distortion."""
        uv = np.asarray(pixels, dtype=float).reshape(-1, 2)
        if self.model == "equidistant" and self.has_distortion:
            return self.undistort_points(uv), self.K, np.zeros(4)
        return uv, self.K, self.dist_coeffs

    # ----------------------------------------------------------------- file I/O
    def to_dict(self) -> dict:
        """Our YAML schema as a dict: ``fx, fy, cx, cy, dist, width, height`` (and ``distortion_model:
        equidistant`` for a fisheye lens)."""
        out = {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy, "dist": list(self.dist)}
        if self.model == "equidistant":
            out["distortion_model"] = "equidistant"
        if self.width is not None:
            out["width"] = self.width
        if self.height is not None:
            out["height"] = self.height
        return out

    def save(self, path: str | os.PathLike, format: str = "indoorpose", name: str = "camera") -> None:
        """Write the camera file, atomically.

        Parameters
        ----------
        path : path-like
            Destination ``.yaml`` file.
        format : {"indoorpose", "opencv", "ros"}
            ``indoorpose``: our schema (``fx, fy, cx, cy, dist, width, height``); ``opencv``: OpenCV
            FileStorage YAML (``camera_matrix``, ``distortion_coefficients``, ``image_width``,
            ``image_height``), as ``cv2.FileStorage`` reads it; ``ros``: the ``camera_info`` YAML of ROS's
            camera_calibration (``distortion_model`` plumb_bob for up to 5 coefficients,
            rational_polynomial for 8, equidistant for a fisheye; ``projection_matrix`` is the rectified image's,
            :meth:`rectified_projection`).
        name : str
            ``camera_name`` in the ROS file.
        """
        if format == "indoorpose":
            text = yaml.safe_dump(self.to_dict(), sort_keys=False)
        elif format == "opencv" and self.model == "equidistant":
            raise ValueError("OpenCV's FileStorage calibration file has no field for a fisheye model; write it as "
                             "indoorpose or ros (distortion_model: equidistant)")
        elif format == "opencv":
            text = self._opencv_text()
        elif format == "ros":
            text = yaml.safe_dump(self.to_ros_dict(name), sort_keys=False, default_flow_style=None)
        else:
            raise ValueError(f"camera file format must be indoorpose, opencv or ros, got {excerpt(format)}")
        atomic_write_text(path, text)

    def _opencv_text(self) -> str:
        fs = cv2.FileStorage(".yaml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
        if self.width is not None and self.height is not None:
            fs.write("image_width", int(self.width))
            fs.write("image_height", int(self.height))
        fs.write("camera_matrix", self.K)
        fs.write("distortion_coefficients", self.dist_coeffs.reshape(1, -1))
        return fs.releaseAndGetString()

    def ros_distortion(self) -> tuple[str, list[float]]:
        """ROS's ``distortion_model`` and ``D`` of this camera: plumb_bob (5, zero-padded), rational_polynomial (8)
        or equidistant (4)."""
        if self.model == "equidistant":
            return "equidistant", [float(v) for v in (list(self.dist) or [0.0] * 4)]
        d = list(self.dist) + [0.0] * (5 - len(self.dist)) if len(self.dist) <= 5 else list(self.dist)
        return ("plumb_bob" if len(d) == 5 else "rational_polynomial"), [float(v) for v in d]

    def to_ros_dict(self, name: str = "camera") -> dict:
        """The ROS ``camera_info`` calibration file as a dict (see :meth:`save`)."""
        model, d = self.ros_distortion()
        P = self.rectified_projection()
        out: dict = {}
        if self.width is not None and self.height is not None:
            out.update(image_width=self.width, image_height=self.height)
        out.update(camera_name=name,
                   camera_matrix={"rows": 3, "cols": 3, "data": [float(v) for v in self.K.ravel()]},
                   distortion_model=model,
                   distortion_coefficients={"rows": 1, "cols": len(d), "data": [float(v) for v in d]},
                   rectification_matrix={"rows": 3, "cols": 3, "data": [float(v) for v in np.eye(3).ravel()]},
                   projection_matrix={"rows": 3, "cols": 4, "data": [float(v) for v in P.ravel()]})
        return out

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Camera":
        """Read a camera file: our YAML schema, OpenCV FileStorage YAML or a ROS ``camera_info`` YAML.

        Parameters
        ----------
        path : path-like
            Our schema has keys ``fx, fy, cx, cy`` and optional ``dist, width, height``;
            OpenCV calibration files have ``camera_matrix`` and ``distortion_coefficients``
            (plus optional ``image_width``/``image_height``); ROS files (camera_calibration's
            ``ost.yaml``) also have ``distortion_model``: ``plumb_bob`` (5 coefficients),
            ``rational_polynomial`` (8) or ``equidistant`` (a fisheye lens, 4); other models are refused.

        Raises
        ------
        FileFormatError
            Naming the file and the missing or bad field.
        """
        path = Path(path)
        data = load_yaml_file(path)
        if not isinstance(data, dict):
            raise FileFormatError(f"{path}: expected a mapping of camera fields")
        try:
            if "camera_matrix" in data:
                return cls._from_opencv(data, path)
            unknown = [str(k) for k in data if k not in _OUR_KEYS]
            if unknown:
                raise FileFormatError(
                    f"{path}: unknown field(s) {', '.join(excerpt(k, 30, quote=False) for k in unknown[:5])}; "
                    f"a camera file of this kind has {', '.join(_OUR_KEYS)} (or OpenCV's camera_matrix / "
                    "distortion_coefficients)")
            model = data.get("distortion_model")
            if model is not None and model not in ("plumb_bob", "rational_polynomial", "equidistant"):
                raise FileFormatError(
                    f"{path}: field distortion_model: {excerpt(model)} is not supported (plumb_bob, "
                    "rational_polynomial or equidistant)")
            missing = [k for k in ("fx", "fy", "cx", "cy") if k not in data]
            if missing:
                raise FileFormatError(
                    f"{path}: missing field(s) {', '.join(missing)} (expected fx, fy, cx, cy[, dist, width, height] "
                    "or OpenCV's camera_matrix/distortion_coefficients)"
                )
            cam = cls(
                data["fx"], data["fy"], data["cx"], data["cy"],
                tuple(data.get("dist") or ()), data.get("width"), data.get("height"),
                "equidistant" if model == "equidistant" else "pinhole",
            )
            cam.check_distortion()
            return cam
        except FileFormatError:
            raise
        except (ValueError, TypeError) as exc:
            raise FileFormatError(f"{path}: {exc}") from exc

    @classmethod
    def from_camera_info(cls, K, D, distortion_model: str, width: int | None, height: int | None,
                         source: str = "camera_info") -> "Camera":
        """A camera from the fields of a ROS ``sensor_msgs/CameraInfo`` message (``k`` / ``K``, ``d`` / ``D``).

        Parameters
        ----------
        K : array_like, shape (9,)
            The camera matrix, row by row.
        D : array_like
            Distortion coefficients (plumb_bob: 5, rational_polynomial: 8).
        distortion_model : str
        width, height : int, optional
            0 or None when unknown.
        source : str
            Named in the errors (the bag and topic).

        Raises
        ------
        FileFormatError
            An unsupported distortion model or a matrix this camera model cannot hold, naming ``source``.
        """
        data = {"camera_matrix": [float(v) for v in np.ravel(K)],
                "distortion_coefficients": [float(v) for v in np.ravel(D)],
                "distortion_model": distortion_model, "image_width": int(width) or None if width else None,
                "image_height": int(height) or None if height else None}
        if not data["distortion_coefficients"]:
            del data["distortion_coefficients"]
        try:
            return cls._from_opencv(data, source)
        except (ValueError, TypeError) as exc:
            raise FileFormatError(f"{source}: {exc}") from exc

    @classmethod
    def _from_opencv(cls, data: dict, path: Path | str) -> "Camera":
        def matrix(key: str) -> NDArray[np.float64]:
            node = data[key]
            if isinstance(node, dict):
                if "data" not in node:
                    raise FileFormatError(f"{path}: field {key}: no 'data' entry")
                return np.asarray(node["data"], dtype=float)
            return np.asarray(node, dtype=float).ravel()

        model = data.get("distortion_model")
        expected = {"plumb_bob": (5, 4), "rational_polynomial": (8,), "equidistant": (4,)}
        if model is not None and model not in expected:
            raise FileFormatError(f"{path}: field distortion_model: {excerpt(model)} is not supported (plumb_bob, "
                                  "rational_polynomial or equidistant)")
        K = matrix("camera_matrix")
        if K.size != 9:
            raise FileFormatError(f"{path}: field camera_matrix: expected 9 values, got {K.size}")
        K = K.reshape(3, 3)
        if not np.all(np.isfinite(K)):
            raise FileFormatError(f"{path}: field camera_matrix: values must be finite, got {excerpt(K.tolist())}")
        if K[2, 2] != 1.0 or K[2, 0] != 0.0 or K[2, 1] != 0.0 or K[1, 0] != 0.0:
            raise FileFormatError(f"{path}: field camera_matrix: expected [fx 0 cx; 0 fy cy; 0 0 1], got "
                                  f"{excerpt(K.tolist(), 120)} (a matrix scaled by a factor, or transposed, would give "
                                  "a wrong pose)")
        if K[0, 1] != 0.0:
            raise FileFormatError(f"{path}: field camera_matrix: skew K[0][1] = {K[0, 1]:g}; this camera model has "
                                  "none (calibrate without skew: OpenCV's default)")
        dist: tuple[float, ...] = ()
        if "distortion_coefficients" in data:
            d = matrix("distortion_coefficients")
            if d.size not in _VALID_DIST_LENGTHS:
                raise FileFormatError(
                    f"{path}: field distortion_coefficients: expected 4, 5 or 8 values, got {d.size}"
                )
            if model is not None and d.size not in expected[model]:
                raise FileFormatError(f"{path}: field distortion_coefficients: distortion_model {model} has "
                                      f"{expected[model][0]} coefficients, got {d.size}")
            dist = tuple(d.tolist())
        width = data.get("image_width")
        height = data.get("image_height")
        cam = cls(K[0, 0], K[1, 1], K[0, 2], K[1, 2], dist, width, height,
                  "equidistant" if model == "equidistant" else "pinhole")
        cam.check_distortion()
        return cam
