"""Calibration patterns: chessboard, ChArUco board, symmetric and asymmetric circle grids.

Each pattern knows its object points (board frame, metres: x to the right and y down the printed
sheet, z = 0 on the board, so the board's z axis points away from a camera that sees its front, as
OpenCV's calibration expects), finds itself in an image, and draws its own print texture (used by
the simulator and for printing).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from indoorpose._io.errors import excerpt

__all__ = ["Pattern", "PatternDetection", "parse_size", "MIN_PATTERN_SIDE", "MAX_PATTERN_SIDE"]

#: fewest and most points (chessboard: inner corners; charuco: squares; circles) along a side
MIN_PATTERN_SIDE = 3
MAX_PATTERN_SIDE = 200

PatternKind = Literal["chessboard", "charuco", "circles", "acircles"]


def parse_size(text: str) -> tuple[int, int]:
    """``"9x6"`` -> ``(9, 6)``; a clear error otherwise."""
    parts = str(text).lower().replace("*", "x").split("x")
    try:
        cols, rows = (int(p) for p in parts)
    except ValueError:
        raise ValueError(f"--grid must be COLSxROWS such as 9x6, got {excerpt(text)}") from None
    if not (MIN_PATTERN_SIDE <= cols <= MAX_PATTERN_SIDE and MIN_PATTERN_SIDE <= rows <= MAX_PATTERN_SIDE):
        raise ValueError(f"--grid: each side from {MIN_PATTERN_SIDE} to {MAX_PATTERN_SIDE}, got {excerpt(text)}")
    return cols, rows


@dataclass(frozen=True)
class PatternDetection:
    """A pattern found in one image.

    Attributes
    ----------
    image_points : ndarray, shape (N, 2)
        Pixels (OpenCV convention), float32-exact values as detected.
    object_points : ndarray, shape (N, 3)
        The same points on the board, metres (z = 0).
    """

    image_points: NDArray[np.float64]
    object_points: NDArray[np.float64]


@dataclass(frozen=True)
class Pattern:
    """A calibration target.

    Parameters
    ----------
    kind : {"chessboard", "charuco", "circles", "acircles"}
    cols, rows : int
        chessboard: inner corners per row and per column (OpenCV's pattern size, e.g. 9 x 6);
        charuco: squares per row and per column; circles/acircles: circles per row and per column
        (acircles as OpenCV's asymmetric grid: row r is shifted by half a period when r is odd).
    square_m : float
        Square side (chessboard, charuco) or grid spacing (circles; for acircles the distance
        between neighbouring circles of one row is 2 x spacing), metres.
    marker_m : float, optional
        charuco: the ArUco marker side, metres (default 0.75 x square).
    dictionary : str
        charuco: marker family, e.g. ``aruco_5x5_100`` (as in site maps).
    """

    kind: PatternKind
    cols: int
    rows: int
    square_m: float
    marker_m: float | None = None
    dictionary: str = "aruco_5x5_100"

    def __post_init__(self) -> None:
        if self.kind not in ("chessboard", "charuco", "circles", "acircles"):
            raise ValueError(f"pattern must be chessboard, charuco, circles or acircles, got {self.kind!r}")
        for name in ("cols", "rows"):
            n = getattr(self, name)
            if not (isinstance(n, (int, np.integer)) and MIN_PATTERN_SIDE <= n <= MAX_PATTERN_SIDE):
                raise ValueError(f"pattern {name} must be an integer from {MIN_PATTERN_SIDE} to {MAX_PATTERN_SIDE} "
                                 f"(OpenCV finds no smaller chessboard), got {excerpt(n)}")
        if not (np.isfinite(self.square_m) and self.square_m > 0):
            raise ValueError(f"square size must be a positive length in metres, got {self.square_m}")
        if self.kind == "charuco":
            m = self.marker_m if self.marker_m is not None else 0.75 * self.square_m
            if not 0 < m < self.square_m:
                raise ValueError(f"charuco marker side ({m}) must be positive and smaller than the square "
                                 f"({self.square_m})")
            object.__setattr__(self, "marker_m", float(m))
            self._board()  # the dictionary is checked here

    # ------------------------------------------------------------------ geometry
    def _board(self):
        from indoorpose.markers.families import opencv_dictionary_id

        d = cv2.aruco.getPredefinedDictionary(opencv_dictionary_id(self.dictionary))
        n_markers = (self.cols * self.rows) // 2
        if n_markers > d.bytesList.shape[0]:
            raise ValueError(f"a {self.cols} x {self.rows} ChArUco board needs {n_markers} markers; "
                             f"{self.dictionary} has {d.bytesList.shape[0]}")
        marker_m = self.marker_m if self.marker_m is not None else 0.75 * self.square_m  # (set in __post_init__)
        return cv2.aruco.CharucoBoard((self.cols, self.rows), self.square_m, marker_m, d)

    @property
    def object_points(self) -> NDArray[np.float64]:
        """All points of the pattern in detection order, shape (N, 3), metres."""
        s = self.square_m
        if self.kind == "charuco":
            return np.asarray(self._board().getChessboardCorners(), float).reshape(-1, 3)
        r, c = np.mgrid[0:self.rows, 0:self.cols]
        if self.kind == "acircles":
            x = (2 * c + r % 2) * s
        else:
            x = c * s
        return np.column_stack([x.ravel(), (r * s).ravel(), np.zeros(r.size)]).astype(float)

    def extent(self) -> tuple[float, float, float, float]:
        """Printed area ``(x0, y0, x1, y1)`` in board metres, with a white border."""
        s = self.square_m
        if self.kind == "chessboard":
            return (-2 * s, -2 * s, (self.cols + 1) * s, (self.rows + 1) * s)
        if self.kind == "charuco":
            return (-0.5 * s, -0.5 * s, (self.cols + 0.5) * s, (self.rows + 0.5) * s)
        P = self.object_points
        return (P[:, 0].min() - s, P[:, 1].min() - s, P[:, 0].max() + s, P[:, 1].max() + s)

    @property
    def circle_radius_m(self) -> float:
        """Radius of the printed circles (circle grids), metres."""
        return 0.3 * self.square_m

    def texture(self, px_per_m: float) -> NDArray[np.uint8]:
        """The printed pattern over :meth:`extent`, one grey channel (0 black, 255 white).

        Pixel ``(row, col)`` covers board ``x0 + col / px_per_m`` to ``x0 + (col + 1) / px_per_m``.
        """
        x0, y0, x1, y1 = self.extent()
        W, H = int(round((x1 - x0) * px_per_m)), int(round((y1 - y0) * px_per_m))
        s = self.square_m
        if self.kind == "charuco":
            img = np.full((H, W), 255, np.uint8)
            inner = self._board().generateImage((int(round(self.cols * s * px_per_m)),
                                                 int(round(self.rows * s * px_per_m))), marginSize=0, borderBits=1)
            oy, ox = int(round(-y0 * px_per_m)), int(round(-x0 * px_per_m))
            img[oy:oy + inner.shape[0], ox:ox + inner.shape[1]] = inner
            return img
        yy, xx = np.mgrid[0:H, 0:W]
        bx = x0 + (xx + 0.5) / px_per_m
        by = y0 + (yy + 0.5) / px_per_m
        if self.kind == "chessboard":
            i, j = np.floor(bx / s).astype(int), np.floor(by / s).astype(int)
            inside = (i >= -1) & (i <= self.cols - 1) & (j >= -1) & (j <= self.rows - 1)
            black = inside & ((i + j) % 2 == 1)
            return np.where(black, 0, 255).astype(np.uint8)
        img = np.full((H, W), 255, np.uint8)
        for x, y, _ in self.object_points:
            # texture pixel index p has its centre at board x0 + (p + 0.5) / px_per_m
            cv2.circle(img, (int(round(((x - x0) * px_per_m - 0.5) * 16)),
                             int(round(((y - y0) * px_per_m - 0.5) * 16))),
                       int(round(self.circle_radius_m * px_per_m * 16)), 0, -1, cv2.LINE_AA, shift=4)
        return img

    # ----------------------------------------------------------------- detection
    def detect(self, gray: NDArray[np.uint8]) -> PatternDetection | None:
        """Find the pattern in a grey image.

        Chessboards use ``cv2.findChessboardCornersSB`` (sub-pixel by construction); ChArUco boards
        ``cv2.aruco.CharucoDetector`` (partial views allowed); circle grids ``cv2.findCirclesGrid`` with
        blob areas up to 2 % of the image. A circle's image centre is not the image of its centre under
        perspective, so circle grids carry a small bias (about 0.1-0.2 px at 40 degrees of tilt here).

        Returns
        -------
        PatternDetection or None
            None when the pattern is not found (for ChArUco: fewer than 6 corners, or all on one line).
        """
        if gray.ndim == 3:
            gray = np.asarray(cv2.cvtColor(gray, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
        if self.kind == "chessboard":
            found, corners = cv2.findChessboardCornersSB(gray, (self.cols, self.rows),
                                                         flags=cv2.CALIB_CB_NORMALIZE_IMAGE)
            if not found:
                return None
            return PatternDetection(corners.reshape(-1, 2).astype(float), self.object_points)
        if self.kind == "charuco":
            det = cv2.aruco.CharucoDetector(self._board())
            corners, ids, _, _ = det.detectBoard(gray)
            if ids is None or len(ids) < 6:
                return None
            obj = self.object_points[ids.ravel()]
            centred = obj[:, :2] - obj[:, :2].mean(axis=0)
            if np.linalg.svd(centred, compute_uv=False)[1] < 0.5 * self.square_m:
                return None  # all corners on (nearly) one line: no homography
            return PatternDetection(corners.reshape(-1, 2).astype(float), obj)
        flags = cv2.CALIB_CB_ASYMMETRIC_GRID if self.kind == "acircles" else cv2.CALIB_CB_SYMMETRIC_GRID
        params = cv2.SimpleBlobDetector.Params()
        params.minArea = 12.0
        params.maxArea = 0.02 * gray.shape[0] * gray.shape[1]  # OpenCV's default (5000 px) misses near boards
        params.minDistBetweenBlobs = 3.0
        blobs = cv2.SimpleBlobDetector.create(params)
        for extra in (0, cv2.CALIB_CB_CLUSTERING):  # clustering orders strongly tilted grids
            found, centers = cv2.findCirclesGrid(gray, (self.cols, self.rows), flags=flags | extra,
                                                 blobDetector=blobs)
            if found:
                break
        else:
            return None
        return PatternDetection(centers.reshape(-1, 2).astype(float), self.object_points)
