"""Square fiducial detection: OpenCV ArUco (every predefined dictionary) and AprilTag 3.

Every detection is returned in OpenCV's pixel convention (centre of the top-left pixel at
(0, 0)) and OpenCV's corner order TL, TR, BR, BL as seen on the printed marker.

The AprilTag 3 library (``pupil-apriltags``, the detector seed 002 used) reports corners with
the top-left pixel covering [0, 1] x [0, 1], i.e. +0.5 px off OpenCV, and in the order
TR, TL, BL, BR of the upright marker; :func:`apriltag3_to_opencv_corners` converts.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Literal, Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

from indoorpose.markers.families import apriltag3_family, is_coded, opencv_dictionary_id

__all__ = [
    "Detection",
    "DetectorConfig",
    "MarkerDetector",
    "detect_markers",
    "apriltag3_to_opencv_corners",
    "quad_center",
]

Backend = Literal["auto", "opencv", "apriltag3"]

# AprilTag 3 corner k -> OpenCV corner index: AT order (TR, TL, BL, BR) -> (TL, TR, BR, BL)
_AT3_TO_CV = np.array([1, 0, 3, 2])


def apriltag3_to_opencv_corners(corners: NDArray[np.float64]) -> NDArray[np.float64]:
    """Convert AprilTag 3 corners to OpenCV's convention and order.

    Parameters
    ----------
    corners : array_like, shape (4, 2)
        As returned by ``pupil_apriltags.Detection.corners``.

    Returns
    -------
    ndarray, shape (4, 2)
        TL, TR, BR, BL, shifted by -0.5 px to OpenCV's pixel-centre convention.
    """
    c = np.asarray(corners, dtype=float).reshape(4, 2)
    return c[_AT3_TO_CV] - 0.5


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


@dataclass(frozen=True)
class DetectorConfig:
    """Detector settings.

    Attributes
    ----------
    backend : {"auto", "opencv", "apriltag3"}
        ``auto`` uses AprilTag 3 for the AprilTag families it knows (16h5, 25h9, 36h11) and
        OpenCV for the rest.
    quad_decimate : float
        AprilTag 3 decimation (1 = full resolution; 2 is about 3x faster but loses small tags).
    refine_edges : bool
        AprilTag 3 edge refinement. Off by default: on the shared real photos it finds 44
        instead of 46 of the 47 reference tags and moves corners up to 2.3 px from the
        reference; on our rendered scenes (ideal straight edges) it cuts the corner error from
        0.39 to 0.15 px RMS (``benchmarks/detection_real.py``, ``benchmarks/corner_accuracy.py``).
    decode_sharpening : float
        AprilTag 3 sharpening of the decoded image.
    nthreads : int
        AprilTag 3 threads.
    min_decision_margin : float
        AprilTag 3 detections with a lower decision margin are dropped as false decodes (true
        tags on the shared real photos have 25.8 or more; a junk decode on a rendered wall had 0.5).
    opencv_subpixel : bool
        OpenCV sub-pixel corner refinement (``CORNER_REFINE_SUBPIX``).
    """

    backend: Backend = "auto"
    quad_decimate: float = 1.0
    refine_edges: bool = False
    decode_sharpening: float = 0.25
    nthreads: int = 1
    min_decision_margin: float = 10.0
    opencv_subpixel: bool = True


@dataclass
class MarkerDetector:
    """A reusable detector for a set of families (the backends are built once).

    Parameters
    ----------
    families : sequence of str
        Family names such as ``apriltag_36h11``, ``aruco_6x6_250``, ``coded24``.
    config : DetectorConfig
    coded_codes : sequence of int, optional
        Extra valid ``coded24`` codes (a site map's); decoding uses the code book plus these.
    """

    families: Sequence[str]
    config: DetectorConfig = field(default_factory=DetectorConfig)
    coded_codes: Sequence[int] | None = None

    def __post_init__(self) -> None:
        if self.config.backend not in ("auto", "opencv", "apriltag3"):
            raise ValueError(f"backend must be auto, opencv or apriltag3, got {self.config.backend!r}")
        families = list(dict.fromkeys(self.families))
        if not families:
            raise ValueError("MarkerDetector: no marker family given")
        self.families = families
        self._opencv: list[tuple[str, object]] = []
        self._at3: list[tuple[str, object]] = []
        self._coded = None
        for fam in families:
            if is_coded(fam):
                from indoorpose.markers.coded_codes import codebook
                from indoorpose.markers.coded_detector import CodedTargetDetector

                codes = None
                extra = np.setdiff1d(np.asarray(list(self.coded_codes or []), dtype=np.uint32), codebook())
                if extra.size:  # the map uses codes outside the book: decode against both
                    codes = np.union1d(codebook(), extra)
                self._coded = CodedTargetDetector(codes)
                continue
            dict_id = opencv_dictionary_id(fam)  # raises for unknown families
            at3 = apriltag3_family(fam)
            use_at3 = self.config.backend == "apriltag3" or (self.config.backend == "auto" and at3)
            if use_at3:
                if at3 is None:
                    raise ValueError(f"the AprilTag 3 backend has no family {fam!r}; use --detector opencv")
                det = _apriltag3_detector_class()(
                    families=at3,
                    nthreads=self.config.nthreads,
                    quad_decimate=self.config.quad_decimate,
                    refine_edges=int(self.config.refine_edges),
                    decode_sharpening=self.config.decode_sharpening,
                )
                self._at3.append((fam, det))
            else:
                params = cv2.aruco.DetectorParameters()
                if self.config.opencv_subpixel:
                    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
                dictionary = cv2.aruco.getPredefinedDictionary(dict_id)
                self._opencv.append((fam, cv2.aruco.ArucoDetector(dictionary, params)))

    def detect(self, image: NDArray) -> list[Detection]:
        """Detect markers in an image.

        Parameters
        ----------
        image : ndarray, shape (H, W) or (H, W, 3)
            uint8 grayscale or BGR.

        Returns
        -------
        list of Detection
            Sorted by family then id.
        """
        gray = _to_gray(image)
        out: list[Detection] = []
        for fam, det in self._at3:
            for d in det.detect(gray):
                if d.decision_margin < self.config.min_decision_margin:
                    continue
                corners = apriltag3_to_opencv_corners(d.corners)
                out.append(Detection(fam, int(d.tag_id), corners, quad_center(corners), "apriltag3",
                                     float(d.decision_margin)))
        for fam, det in self._opencv:
            corners_list, ids, _ = det.detectMarkers(gray)
            if ids is None:
                continue
            for corners, mid in zip(corners_list, np.asarray(ids).ravel()):  # ids: (N,) in 5.x, (N,1) in 4.x
                c = np.asarray(corners, dtype=float).reshape(4, 2)
                out.append(Detection(fam, int(mid), c, quad_center(c), "opencv"))
        if self._coded is not None:
            out.extend(self._coded.detect(gray))
        out.sort(key=lambda d: (d.family, d.id, float(d.center[0])))
        return out


def detect_markers(
    image: NDArray, families: Iterable[str] = ("apriltag_36h11",), config: DetectorConfig | None = None
) -> list[Detection]:
    """Detect markers of the given families (builds a :class:`MarkerDetector` each call).

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, 3)
    families : iterable of str
    config : DetectorConfig, optional

    Returns
    -------
    list of Detection
    """
    return MarkerDetector(list(families), config or DetectorConfig()).detect(image)


def _apriltag3_detector_class():
    """``pupil_apriltags.Detector`` with a destructor that frees in the right order.

    pupil-apriltags 1.0.4 destroys the tag families before the detector, and
    ``apriltag_detector_destroy`` then reads the freed families: intermittent segfaults
    (seen here; the same bug was fixed in duckietown/lib-dt-apriltags PR 26). This subclass
    destroys the detector first, then the families, and does nothing during interpreter
    shutdown, when ctypes may already be torn down (the OS frees the memory then).
    """
    import sys

    import pupil_apriltags

    class _Detector(pupil_apriltags.Detector):
        def __del__(self) -> None:
            if sys.is_finalizing() or getattr(self, "tag_detector_ptr", None) is None:
                return
            libc = self.libc
            libc.apriltag_detector_destroy.restype = None
            libc.apriltag_detector_destroy(self.tag_detector_ptr)
            self.tag_detector_ptr = None
            for family, tf in self.tag_families.items():
                destroy = getattr(libc, f"{family}_destroy", None)
                if destroy is not None:
                    destroy.restype = None
                    destroy(tf)
            self.tag_families = {}

    return _Detector


def _to_gray(image: NDArray) -> NDArray[np.uint8]:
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
