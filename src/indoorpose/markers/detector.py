"""The marker detector (:class:`MarkerDetector`): square fiducials (OpenCV ArUco, every predefined dictionary, and
AprilTag 3) and, through :mod:`indoorpose.markers.coded_detector`, the coded targets of seed 000.

Every detection is returned in OpenCV's pixel convention (centre of the top-left pixel at
(0, 0)) and OpenCV's corner order TL, TR, BR, BL as seen on the printed marker.

The default for the AprilTag families is AprilTag 3 (``pupil-apriltags``, the detector seed 002 [LCAV2017]
used) at full resolution, with its quad-thresholding contrast set per image
(:func:`~indoorpose.markers.apriltag3.auto_min_white_black_diff`) and its corners refined by
fitting lines to the markers' edges (:mod:`indoorpose.markers.corners`): AprilTag 3's recall on
real photos, OpenCV's speed on noisy frames and better corners than either. The candidates
measured before choosing are in ``benchmarks/detection_real.py`` and ``benchmarks/corner_accuracy.py``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Iterable, Literal, Sequence, cast

import cv2
import numpy as np
from numpy.typing import NDArray

from indoorpose.markers.apriltag3 import Apriltag3Detector, apriltag3_to_opencv_corners
from indoorpose.markers.corners import refine_corners_edges, refine_corners_subpix
from indoorpose.markers.detection import Detection, quad_center, to_gray
from indoorpose.markers.families import apriltag3_family, bits_per_side, is_coded, opencv_dictionary_id

if TYPE_CHECKING:
    from indoorpose.markers.coded_detector import CodedTargetDetector
    from indoorpose.markers.coded_seed_detector import SeedCodedDetector

__all__ = [
    "Detection",
    "DetectorConfig",
    "MarkerDetector",
    "detect_markers",
    "apriltag3_to_opencv_corners",
    "quad_center",
    "Region",
    "MIN_IMAGE_SIDE_PX",
]

Backend = Literal["auto", "opencv", "apriltag3"]
CornerRefinement = Literal["edge", "subpix", "none"]
Region = tuple[int, int, int, int]
"""An image rectangle ``(x0, y0, x1, y1)`` in pixels, ``x1``/``y1`` exclusive."""

MIN_IMAGE_SIDE_PX = 16
"""Images (and regions) with a side under this hold no marker: a tag needs its cells and its quiet zone."""


@dataclass(frozen=True)
class DetectorConfig:
    """Detector settings.

    Attributes
    ----------
    backend : {"auto", "opencv", "apriltag3"}
        ``auto`` uses AprilTag 3 for the AprilTag families it knows (16h5, 25h9, 36h11) and
        OpenCV for the rest.
    corner_refinement : {"edge", "subpix", "none"}
        Corners of square markers, after detection: ``edge`` fits lines to the four outer edges
        at full resolution (:func:`~indoorpose.markers.corners.refine_corners_edges`; unbiased
        under blur); ``subpix`` is ``cv2.cornerSubPix`` (OpenCV's own ``CORNER_REFINE_SUBPIX``
        for the OpenCV backend; a cell-scaled window for AprilTag 3); ``none`` keeps the
        detector's corners.
    quad_decimate : float
        AprilTag 3 decimation of the quad search (1 = full resolution; 2 is faster but loses
        small tags: 29 of 47 on the shared real photos).
    quad_sigma : float
        AprilTag 3 Gaussian blur before the quad search, pixels (0 = none; 0.8 loses half the
        small real tags).
    min_white_black_diff : int or None
        AprilTag 3 quad-thresholding contrast, grey levels: neighbourhoods spanning less are not
        segmented. None (default) sets it per image from the image's range and noise
        (:func:`~indoorpose.markers.apriltag3.auto_min_white_black_diff`); 5 is the library's own.
    refine_edges : bool
        AprilTag 3's own edge refinement, before decoding. Off by default: on the shared real
        photos it finds 44 instead of 47 of the 47 reference tags.
    decode_sharpening : float
        AprilTag 3 sharpening of the decoded image.
    nthreads : int
        AprilTag 3 threads.
    min_decision_margin : float
        AprilTag 3 detections with a lower decision margin are dropped as false decodes (true
        tags on the shared real photos have 25.8 or more; a junk decode on a rendered wall had 0.5).
    coded_detector : {"ours", "seed"}
        Coded targets: our perspective-aware detector
        (:class:`~indoorpose.markers.coded_detector.CodedTargetDetector`) or seed 000's contour pipeline as
        printed (:class:`~indoorpose.markers.coded_seed_detector.SeedCodedDetector`).
    """

    backend: Backend = "auto"
    corner_refinement: CornerRefinement = "edge"
    quad_decimate: float = 1.0
    quad_sigma: float = 0.0
    min_white_black_diff: int | None = None
    refine_edges: bool = False
    decode_sharpening: float = 0.25
    nthreads: int = 1
    min_decision_margin: float = 10.0
    coded_detector: Literal["ours", "seed"] = "ours"

    def __post_init__(self) -> None:
        if self.backend not in ("auto", "opencv", "apriltag3"):
            raise ValueError(f"backend must be auto, opencv or apriltag3, got {self.backend!r}")
        if self.corner_refinement not in ("edge", "subpix", "none"):
            raise ValueError(f"corner_refinement must be edge, subpix or none, got {self.corner_refinement!r}")
        if not self.quad_decimate >= 1.0:
            raise ValueError(f"--quad-decimate must be >= 1, got {self.quad_decimate}")
        if not self.quad_sigma >= 0.0:
            raise ValueError(f"quad_sigma must be >= 0, got {self.quad_sigma}")
        if self.min_white_black_diff is not None and not 0 <= self.min_white_black_diff <= 255:
            raise ValueError(f"--min-white-black-diff must be 0-255 grey levels, got {self.min_white_black_diff}")
        if self.coded_detector not in ("ours", "seed"):
            raise ValueError(f"coded_detector must be 'ours' or 'seed', got {self.coded_detector!r}")
        if int(self.nthreads) != self.nthreads or self.nthreads < 1:
            raise ValueError(f"nthreads must be a positive integer, got {self.nthreads}")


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
        families = list(dict.fromkeys(self.families))
        if not families:
            raise ValueError("MarkerDetector: no marker family given")
        self.families = families
        cfg = self.config
        self._opencv: list[tuple[str, Any]] = []  # (family, cv2.aruco.ArucoDetector)
        self._at3: list[tuple[str, Apriltag3Detector]] = []
        self._coded: SeedCodedDetector | CodedTargetDetector | None = None
        self._cells = {f: bits_per_side(f) for f in families if not is_coded(f)}
        for fam in families:
            if is_coded(fam):
                from indoorpose.markers.coded_codes import codebook
                from indoorpose.markers.coded_detector import CodedTargetDetector

                codes = None
                # (sets, not np.setdiff1d: NumPy's set functions load numpy.ma, 16 ms of a one-photo command)
                book = set(codebook().tolist())
                extra = {int(c) for c in self.coded_codes or []} - book
                if extra:  # the map uses codes outside the book: decode against both, sorted
                    codes = np.array(sorted(book | extra), dtype=np.uint32)
                if cfg.coded_detector == "seed":
                    from indoorpose.markers.coded_seed_detector import SeedCodedDetector

                    self._coded = SeedCodedDetector(codes)
                else:
                    self._coded = CodedTargetDetector(codes)
                continue
            dict_id = opencv_dictionary_id(fam)  # raises for unknown families
            at3 = apriltag3_family(fam)
            if cfg.backend == "apriltag3" or (cfg.backend == "auto" and at3):
                if at3 is None:
                    raise ValueError(f"the AprilTag 3 backend has no family {fam!r}; use --detector opencv")
                self._at3.append((fam, Apriltag3Detector(
                    at3, nthreads=cfg.nthreads, quad_decimate=cfg.quad_decimate, quad_sigma=cfg.quad_sigma,
                    refine_edges=cfg.refine_edges, decode_sharpening=cfg.decode_sharpening)))
            else:
                params = cv2.aruco.DetectorParameters()
                if cfg.corner_refinement == "subpix":
                    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
                dictionary = cv2.aruco.getPredefinedDictionary(dict_id)
                self._opencv.append((fam, cv2.aruco.ArucoDetector(dictionary, params)))

    def _detect_raw(self, gray: NDArray[np.uint8], dx: int = 0, dy: int = 0, coded: bool = True) -> list[Detection]:
        """Detections in ``gray`` (a crop whose top-left pixel is at ``(dx, dy)``), corners unrefined;
        coded targets only with ``coded``. An image smaller than any marker can be gives none (the
        AprilTag library crashes the process on a 1 x 1 or 1 x 100 image)."""
        if min(gray.shape[:2]) < MIN_IMAGE_SIDE_PX:
            return []
        out: list[Detection] = []
        shift = np.array([dx, dy], float)
        for fam, det in self._at3:
            for hit in det.detect(gray, self.config.min_white_black_diff):
                if hit.decision_margin < self.config.min_decision_margin:
                    continue
                c = hit.corners + shift
                out.append(Detection(fam, hit.id, c, quad_center(c), "apriltag3", hit.decision_margin))
        for fam, det in self._opencv:
            corners_list, ids, _ = det.detectMarkers(gray)
            if ids is None:
                continue
            for corners, mid in zip(corners_list, np.asarray(ids).ravel()):  # ids: (N,) in 5.x, (N,1) in 4.x
                c = np.asarray(corners, dtype=float).reshape(4, 2) + shift
                out.append(Detection(fam, int(mid), c, quad_center(c), "opencv"))
        if coded and self._coded is not None:
            if self.config.coded_detector == "seed":  # the seed's pipeline as printed: on its own
                coded_found = self._coded.detect(gray)
            else:  # the tags' cells are not looked at again as small targets
                quads = np.array([d.corners - shift for d in out]).reshape(-1, 4, 2)
                coded_found = cast("CodedTargetDetector", self._coded).detect(gray, quads)
            out.extend(_shifted(d, dx, dy) for d in coded_found)
        return out

    def _refine(self, gray: NDArray[np.uint8], dets: list[Detection]) -> list[Detection]:
        mode = self.config.corner_refinement
        idx = [i for i, d in enumerate(dets) if not is_coded(d.family)
               and (mode == "edge" or (mode == "subpix" and d.backend == "apriltag3"))]
        if mode == "none" or not idx:
            return dets
        quads = np.array([dets[i].corners for i in idx])
        cells = np.array([self._cells[dets[i].family] for i in idx], float)
        refine = refine_corners_edges if mode == "edge" else refine_corners_subpix
        new, ok = refine(gray, quads, cells)
        out = list(dets)
        for j, i in enumerate(idx):
            if ok[j]:
                out[i] = replace(dets[i], corners=new[j], center=quad_center(new[j]))
        return out

    def warm_up(self, width: int, height: int) -> None:
        """Detect in a blank ``width`` x ``height`` frame and refine a square's corners in it, so that the first real
        frame does not pay for first use (the detectors' tables built, compiled kernels loaded)."""
        gray = np.zeros((int(height), int(width)), np.uint8)
        self.detect(gray)
        if self._cells:
            side = max(16.0, min(width, height) / 4.0)
            x0, y0 = width / 2.0 - side / 2.0, height / 2.0 - side / 2.0
            quad = np.array([[[x0, y0], [x0 + side, y0], [x0 + side, y0 + side], [x0, y0 + side]]])
            cells = float(next(iter(self._cells.values())))
            refine = refine_corners_edges if self.config.corner_refinement == "edge" else refine_corners_subpix
            if self.config.corner_refinement != "none":
                refine(gray, quad, cells)

    def detect(self, image: NDArray) -> list[Detection]:
        """Detect markers in a whole image.

        Parameters
        ----------
        image : ndarray, shape (H, W) or (H, W, 3)
            uint8 grayscale or BGR.

        Returns
        -------
        list of Detection
            Sorted by family then id.
        """
        gray = to_gray(image)
        out = self._refine(gray, self._detect_raw(gray))
        out.sort(key=lambda d: (d.family, d.id, float(d.center[0])))
        return out

    def detect_regions(self, image: NDArray, regions: Iterable[Region]) -> list[Detection]:
        """Detect markers inside image rectangles only (what tracking looks at).

        Each region is searched at full resolution as an image of its own (a marker must lie
        wholly inside one), and corners are refined on the whole image. A marker found in two
        overlapping regions is reported once. Coded targets are searched once, in the rectangle
        that holds all regions (their detector's fixed cost per image is near that of a whole
        frame, so a search per region would cost more than the whole image).

        Parameters
        ----------
        image : ndarray, shape (H, W) or (H, W, 3)
        regions : iterable of (x0, y0, x1, y1)
            Pixels, clipped to the image; empty ones are skipped.

        Returns
        -------
        list of Detection
            Sorted by family then id.
        """
        gray = to_gray(image)
        h, w = gray.shape
        found: list[Detection] = []
        boxes = []
        for x0, y0, x1, y1 in regions:
            x0, y0, x1, y1 = max(int(x0), 0), max(int(y0), 0), min(int(x1), w), min(int(y1), h)
            if x1 - x0 < 8 or y1 - y0 < 8:
                continue
            boxes.append((x0, y0, x1, y1))
            crop = np.ascontiguousarray(gray[y0:y1, x0:x1])
            for d in self._detect_raw(crop, x0, y0, coded=False):
                if not any(o.family == d.family and o.id == d.id
                           and np.linalg.norm(o.center - d.center) < 2.0 for o in found):
                    found.append(d)
        if self._coded is not None and boxes:
            x0, y0 = min(b[0] for b in boxes), min(b[1] for b in boxes)
            x1, y1 = max(b[2] for b in boxes), max(b[3] for b in boxes)
            found.extend(_shifted(d, x0, y0) for d in self._coded.detect(np.ascontiguousarray(gray[y0:y1, x0:x1])))
        out = self._refine(gray, found)
        out.sort(key=lambda d: (d.family, d.id, float(d.center[0])))
        return out


def _shifted(d: Detection, dx: int, dy: int) -> Detection:
    """A detection made in a crop whose top-left pixel is at ``(dx, dy)``, in whole-image pixels."""
    if not (dx or dy):
        return d
    shift = np.array([dx, dy], float)
    ell = None if d.ellipse is None else (d.ellipse[0] + dx, d.ellipse[1] + dy, *d.ellipse[2:])
    unc = None if d.center_uncorrected is None else d.center_uncorrected + shift
    return replace(d, corners=d.corners + shift, center=d.center + shift, ellipse=ell, center_uncorrected=unc)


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
