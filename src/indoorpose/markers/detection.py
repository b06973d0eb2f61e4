"""Detection records shared by every marker detector, in OpenCV's pixel convention.

A pixel's centre is at integer coordinates (the top-left pixel covers [-0.5, 0.5]^2) and square
markers list their corners TL, TR, BR, BL as seen on the printed marker.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = ["Detection", "quad_center", "to_gray"]


def quad_center(corners: NDArray[np.float64]) -> NDArray[np.float64]:
    """Image of the marker centre: intersection of the quadrilateral's diagonals.

    Under perspective the centre of a square maps to the intersection of the images of its
    diagonals (not to the mean of the corners).

    Parameters
    ----------
    corners : array_like, shape (4, 2)
        TL, TR, BR, BL.

    Returns
    -------
    ndarray, shape (2,)
        Falls back to the corner mean for a degenerate quadrilateral.
    """
    c = np.asarray(corners, dtype=float).reshape(4, 2)
    p0, p2, p1, p3 = c[0], c[2], c[1], c[3]
    d1, d2 = p2 - p0, p3 - p1
    den = d1[0] * d2[1] - d1[1] * d2[0]
    if abs(den) < 1e-12:
        return c.mean(axis=0)
    t = ((p1[0] - p0[0]) * d2[1] - (p1[1] - p0[1]) * d2[0]) / den
    return p0 + t * d1


@dataclass(frozen=True)
class Detection:
    """One detected marker.

    Attributes
    ----------
    family : str
    id : int
    corners : ndarray, shape (4, 2)
        Pixels, OpenCV convention, TL, TR, BR, BL.
    center : ndarray, shape (2,)
        Intersection of the diagonals, pixels.
    backend : str
        ``"opencv"``, ``"apriltag3"`` or ``"coded"``.
    decision_margin : float
        AprilTag 3 decision margin (NaN for OpenCV; sectors read cleanly for coded targets).
    ellipse : tuple or None
        Coded targets: outer edge of the black ring, ``(cx, cy, major, minor, angle_deg)`` px.
    center_uncorrected : ndarray (2,) or None
        Coded targets: the ellipse centre, before the eccentricity-bias correction.
    n_corrected, n_erased : int
        Coded targets: sectors corrected and erased by the decoder.
    """

    family: str
    id: int
    corners: NDArray[np.float64]
    center: NDArray[np.float64]
    backend: str
    decision_margin: float = float("nan")
    ellipse: tuple | None = None
    center_uncorrected: NDArray[np.float64] | None = None
    n_corrected: int = 0
    n_erased: int = 0

    def to_dict(self) -> dict:
        """JSON-ready dict: ``family, id, center, corners`` (and ``ellipse`` for coded targets)."""
        out = {
            "family": self.family,
            "id": int(self.id),
            "center": [round(float(v), 3) for v in self.center],
            "corners": [[round(float(x), 3), round(float(y), 3)] for x, y in self.corners],
        }
        if self.ellipse is not None:
            cx, cy, major, minor, angle = self.ellipse
            out["ellipse"] = {"center": [round(cx, 3), round(cy, 3)], "axes": [round(major, 3), round(minor, 3)],
                              "angle_deg": round(angle, 2)}
            out["corrected_sectors"] = int(self.n_corrected)
            out["erased_sectors"] = int(self.n_erased)
        return out


def to_gray(image: NDArray) -> NDArray[np.uint8]:
    """A contiguous uint8 grey image from grey, BGR or BGRA input (floats in [0, 1] are scaled to 0-255).

    Parameters
    ----------
    image : ndarray, shape (H, W), (H, W, 3) or (H, W, 4)

    Returns
    -------
    ndarray, shape (H, W), uint8
    """
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    elif img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY)
    elif img.ndim != 2:
        raise ValueError(f"image must be (H, W) or (H, W, 3), got shape {img.shape}")
    if img.dtype != np.uint8:
        if np.issubdtype(img.dtype, np.floating) and img.max(initial=0) <= 1.0:
            img = img * 255.0
        img = np.clip(img, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(img)
