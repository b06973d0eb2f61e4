"""AprilTag 3 through ``pupil-apriltags``, with the settings its Python wrapper leaves out.

``pupil_apriltags.Detector`` exposes the detector's first five fields only, and writes
``decode_sharpening`` through ``int()``, so the documented 0.25 silently becomes 0. The quad
thresholding parameters (``apriltag_quad_thresh_params``: ``min_white_black_diff``,
``max_line_fit_mse``, ...) are not exposed at all. This module declares the C layout of the head
of ``apriltag_detector`` (AprilTag 3.1 and later: ``int nthreads; float quad_decimate; float
quad_sigma; bool refine_edges; double decode_sharpening; bool debug; struct
apriltag_quad_thresh_params qtp;``), checks it against the library's own defaults on every new
detector, and only then writes ``decode_sharpening`` and, per image, ``min_white_black_diff``.
When the check fails (another library build), nothing is written and a warning says what is
lost: detections stay correct, only slower on noisy images.

``min_white_black_diff`` is what makes AprilTag 3 slow on noisy or textured frames: a 12 x 12 px
neighbourhood whose grey levels span less than it is left out of the segmentation. At the
library's default of 5 grey levels, sensor noise and wall texture pass, and their thousands of
tiny components are clustered and fitted as quads (150-230 ms per 1280x720 frame at noise 2-4;
``benchmarks/detection_real.py``). :func:`auto_min_white_black_diff` sets it from the image's
dynamic range and noise (:func:`indoorpose.imaging.contrast.range_and_noise`), capped so that
a marker spanning 40 % of the image's range is never left out. Tracking searches small regions
around mapped markers, where a marker sets the region's range itself: a marker dimmer than the
frame-wide threshold is still found there.

The AprilTag library reports corners with the top-left pixel covering [0, 1] x [0, 1], i.e.
+0.5 px off OpenCV, and in the order TR, TL, BL, BR of the upright marker;
:func:`apriltag3_to_opencv_corners` converts.
"""

from __future__ import annotations

import ctypes
import math
import sys
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from indoorpose.imaging.contrast import range_and_noise

__all__ = ["Apriltag3Detector", "Apriltag3Hit", "apriltag3_to_opencv_corners", "auto_min_white_black_diff"]

# AprilTag 3 corner k -> OpenCV corner index: AT order (TR, TL, BL, BR) -> (TL, TR, BR, BL)
_AT3_TO_CV = np.array([1, 0, 3, 2])

# auto_min_white_black_diff: a neighbourhood spanning less than 15 % of the image's range plus 6
# noise sigmas (texture and noise add up) is flat; never above 40 grey levels nor 40 % of the
# range; the library's 5 below
_CONTRAST_FRACTION = 0.15
_NOISE_FACTOR = 6.0
_MAX_DIFF = 40
_MAX_RANGE_FRACTION = 0.4
_LIBRARY_DIFF = 5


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


def auto_min_white_black_diff(gray: NDArray[np.uint8]) -> int:
    """The quad-thresholding contrast for one image: ``clip(0.15 R + 6 sigma, 5, min(40, 0.4 R))``.

    ``R`` is the distance between the 0.05 % and 99.95 % grey-level quantiles and ``sigma`` the
    pixel noise (:func:`~indoorpose.imaging.contrast.range_and_noise`). Printed markers are black
    ink on white paper and span a large part of the image's range, so they pass; flat wall,
    texture and noise do not. A well-exposed frame gets 40; a dim or low-contrast one less.

    Parameters
    ----------
    gray : ndarray, shape (H, W), uint8

    Returns
    -------
    int
        Grey levels.
    """
    rng, sigma = range_and_noise(gray)
    want = _CONTRAST_FRACTION * rng + _NOISE_FACTOR * sigma
    cap = max(float(_LIBRARY_DIFF), min(float(_MAX_DIFF), _MAX_RANGE_FRACTION * rng))
    return int(round(min(max(want, _LIBRARY_DIFF), cap)))


class _QuadThreshParams(ctypes.Structure):
    _fields_ = [
        ("min_cluster_pixels", ctypes.c_int),
        ("max_nmaxima", ctypes.c_int),
        ("critical_rad", ctypes.c_float),
        ("cos_critical_rad", ctypes.c_float),
        ("max_line_fit_mse", ctypes.c_float),
        ("min_white_black_diff", ctypes.c_int),
        ("deglitch", ctypes.c_int),
    ]


class _DetectorHead(ctypes.Structure):
    _fields_ = [
        ("nthreads", ctypes.c_int),
        ("quad_decimate", ctypes.c_float),
        ("quad_sigma", ctypes.c_float),
        ("refine_edges", ctypes.c_bool),
        ("decode_sharpening", ctypes.c_double),
        ("debug", ctypes.c_bool),
        ("qtp", _QuadThreshParams),
    ]


def _layout_matches(head: _DetectorHead, nthreads: int, quad_decimate: float, quad_sigma: float) -> bool:
    """True when the struct read through our layout holds what the library set at creation."""
    q = head.qtp
    return (head.nthreads == nthreads and math.isclose(head.quad_decimate, quad_decimate, rel_tol=1e-6)
            and math.isclose(head.quad_sigma, quad_sigma, rel_tol=1e-6, abs_tol=1e-7)
            and q.min_cluster_pixels == 5 and q.max_nmaxima == 10
            and math.isclose(q.cos_critical_rad, math.cos(math.radians(10.0)), rel_tol=1e-5)
            and math.isclose(q.max_line_fit_mse, 10.0) and q.min_white_black_diff == _LIBRARY_DIFF
            and q.deglitch == 0)


def _detector_class():
    """``pupil_apriltags.Detector`` with a destructor that frees in the right order.

    pupil-apriltags 1.0.4 destroys the tag families before the detector, and
    ``apriltag_detector_destroy`` then reads the freed families: intermittent segfaults
    (seen here; the same bug was fixed in duckietown/lib-dt-apriltags PR 26). This subclass
    destroys the detector first, then the families, and does nothing during interpreter
    shutdown, when ctypes may already be torn down (the OS frees the memory then).
    """
    import pupil_apriltags

    class _Detector(pupil_apriltags.Detector):
        def __del__(self) -> None:
            ptr = getattr(self, "tag_detector_ptr", None)  # set by pupil_apriltags.Detector.__init__
            if sys.is_finalizing() or ptr is None:
                return
            libc = self.libc
            libc.apriltag_detector_destroy.restype = None
            libc.apriltag_detector_destroy(ptr)
            self.tag_detector_ptr = None
            for family, tf in self.tag_families.items():
                destroy = getattr(libc, f"{family}_destroy", None)
                if destroy is not None:
                    destroy.restype = None
                    destroy(tf)
            self.tag_families: dict = {}

    return _Detector


@dataclass(frozen=True)
class Apriltag3Hit:
    """One AprilTag 3 detection: ``id``, ``corners`` (4, 2) in OpenCV's convention and order,
    ``decision_margin`` and ``hamming`` (bits corrected)."""

    id: int
    corners: NDArray[np.float64]
    decision_margin: float
    hamming: int


class Apriltag3Detector:
    """One AprilTag 3 family detector with every setting applied.

    Parameters
    ----------
    family : str
        AprilTag 3 family name (``tag36h11``, ``tag25h9``, ``tag16h5``).
    nthreads : int
    quad_decimate, quad_sigma : float
    refine_edges : bool
        The library's own edge refinement (before decoding).
    decode_sharpening : float
    """

    _warned = False

    def __init__(self, family: str, *, nthreads: int = 1, quad_decimate: float = 1.0, quad_sigma: float = 0.0,
                 refine_edges: bool = False, decode_sharpening: float = 0.25) -> None:
        self._settings: dict[str, Any] = dict(
            families=family, nthreads=int(nthreads), quad_decimate=float(quad_decimate), quad_sigma=float(quad_sigma),
            refine_edges=int(refine_edges), decode_sharpening=float(decode_sharpening))
        self._det: Any = None

    def _library(self) -> Any:
        """The library's detector, made at the first use (its tag36h11 tables take 35 ms to build, which a command
        that checks its settings before any work should not pay twice)."""
        if self._det is not None:
            return self._det
        s = self._settings
        self._det = _detector_class()(**s)
        self._head = ctypes.cast(self._det.tag_detector_ptr, ctypes.POINTER(_DetectorHead)).contents
        self._tunable = _layout_matches(self._head, s["nthreads"], s["quad_decimate"], s["quad_sigma"])
        if self._tunable:
            self._head.decode_sharpening = s["decode_sharpening"]
        elif not Apriltag3Detector._warned:
            Apriltag3Detector._warned = True
            import pupil_apriltags

            warnings.warn(
                f"pupil_apriltags {getattr(pupil_apriltags, '__version__', '?')}: its detector is not laid out as "
                "indoorpose expects; decode_sharpening and the automatic contrast threshold are not applied "
                "(detections are unchanged, but slower on noisy images)", RuntimeWarning, stacklevel=3)
        return self._det

    @property
    def tunable(self) -> bool:
        """Whether the library's detector is laid out as this module reads it (its settings can be tuned)."""
        self._library()
        return self._tunable

    @property
    def decode_sharpening(self) -> float:
        """The sharpening the library uses (read back from the detector)."""
        self._library()
        return float(self._head.decode_sharpening)

    @property
    def min_white_black_diff(self) -> int:
        """The contrast threshold of the last detection (read back from the detector)."""
        self._library()
        return int(self._head.qtp.min_white_black_diff) if self._tunable else _LIBRARY_DIFF

    def detect(self, gray: NDArray[np.uint8], min_white_black_diff: int | None = None) -> list[Apriltag3Hit]:
        """Detect tags.

        Parameters
        ----------
        gray : ndarray, shape (H, W), uint8, C-contiguous
        min_white_black_diff : int, optional
            Grey levels; default :func:`auto_min_white_black_diff` of ``gray``.

        Returns
        -------
        list of Apriltag3Hit
        """
        det = self._library()
        if self._tunable:
            diff = auto_min_white_black_diff(gray) if min_white_black_diff is None else int(min_white_black_diff)
            self._head.qtp.min_white_black_diff = max(diff, 0)
        return [Apriltag3Hit(int(d.tag_id), apriltag3_to_opencv_corners(d.corners), float(d.decision_margin),
                             int(d.hamming)) for d in det.detect(gray)]
