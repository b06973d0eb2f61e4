"""Seed 000 [CodingImages2020]'s own detection of coded targets (section 2.1.2, Figure 3), as printed.

A selectable alternative to :class:`~indoorpose.markers.coded_detector.CodedTargetDetector` (``DetectorConfig(
coded_detector="seed")``, ``--coded-detector seed``), to measure the seed's method beside ours on the same images.
Written here because it is the seed's invention; each step is the seed's:

1. "automatic binary segmentation": Otsu's threshold of the grey image; black is foreground;
2. contours of the binary image with their nesting (``cv2.findContours``, ``RETR_TREE``);
3. contour matching: the Hu-moment distance (``cv2.matchShapes``, method I1) to the template graphic's
   contour (a circle: the template's black ring) at most 0.05;
4. contour filtering: circularity ``e = 4 pi S / C^2`` (eq. 2) within 0.9-1.1; concentric contours that pass
   (the black ring's outer and inner edge) are one target, its outer contour kept. ``S`` and ``C`` are the area
   and the length of the curve the contour traces (:func:`contour_length`): the length of the pixel chain itself
   (``cv2.arcLength``) is that of a staircase, 5-8 % longer than the circle it digitizes, which gives a perfect
   disc of radius 10-100 px ``e`` = 0.83-0.89 and fails every target of the seed's own bound;
5. "the number of contours that meet the requirements ... no less than four; if not, the calculation is
   terminated": with fewer than four targets in the image, nothing is returned (a resection needs four);
6. the radius ``R = 2 S / C`` (eq. 3) of the kept contour, and the centre from the moments of the binary
   region it encloses (eq. 4): the ellipse's centre, with the eccentricity bias of an oblique view;
7. the baseline: from the centre, the binarized image on a circle at 1 degree steps, where "1" (white) turns
   to "0" (black) scanning counter-clockwise; the seed's search radius is R/2 (R of its template); here it
   is 3/4 of the 3/4 disc's radius (with our layer proportions R/2 of the ring's contour lies in the white
   ring, and half the disc's radius is 3 px on a 100 px target: too few pixels for 1 degree steps). The
   seed does not say how a point between pixels is binarized; here as a pixel is, its grey value (bilinear)
   against Otsu's threshold. Interpolating the binary image instead quantizes the turn to whole pixels of a
   circle 4.5 px across on a 100 px target, and the baseline lands up to 10 degrees off (the code's sectors
   are 15 degrees): 4 of 8 clean frontal 100-120 px targets were read that way, 8 of 8 this way;
8. the code: the 24 sectors read on a circle through the coding ring's middle, counter-clockwise from the
   baseline, and looked up in the code database (no error correction, no rotation search: an exact match).

Circles, not ellipses, are sampled in steps 7-8: the seed assumes near-frontal views (it asks to keep the
optical axis within +-60 degrees of the target normals).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from indoorpose.markers.coded import BLACK_R, CODE_R, CODED_FAMILY, DISC_R, TEMPLATE_R, WHITE1_R
from indoorpose.markers.coded_codes import N_SECTORS, codebook, id_from_bits
from indoorpose.markers.detection import Detection, to_gray

__all__ = ["SeedDetectorConfig", "SeedCodedDetector", "circularity", "contour_length"]

#: the baseline search circle, in units of the 3/4 disc's radius (module docstring, step 7)
BASELINE_RADIUS = 0.75


@dataclass(frozen=True)
class SeedDetectorConfig:
    """The seed's thresholds (section 2.1.2).

    Attributes
    ----------
    max_moment_distance : float
        Hu-moment match to the template contour (seed: 0.05).
    circularity : (float, float)
        Accepted ``4 pi S / C^2`` (seed: 0.9-1.1).
    min_targets : int
        Fewer qualifying contours in the image: nothing is returned (seed: 4).
    min_area_px : float
        Contours smaller than this (pixels^2) are noise.
    """

    max_moment_distance: float = 0.05
    circularity: tuple[float, float] = (0.9, 1.1)
    min_targets: int = 4
    min_area_px: float = 20.0


def circularity(area: float, perimeter: float) -> float:
    """Seed 000 eq. 2: ``e = 4 pi S / C^2`` (1 for a circle)."""
    return 4.0 * math.pi * area / (perimeter * perimeter) if perimeter > 0 else 0.0


def contour_length(contour: ArrayLike) -> float:
    """The length (px) of the curve a closed 8-connected pixel chain digitizes: Vossepoel and Smeulders' corner-count
    estimator [Vossepoel1982], ``0.980 n_e + 1.406 n_o - 0.091 n_c`` over the chain's ``n_e`` axis steps, ``n_o``
    diagonal steps and ``n_c`` changes of direction (within 1 % for a circle of radius 20 px or more, where the
    chain's own length, ``cv2.arcLength``, is 5-8 % long).

    Parameters
    ----------
    contour : ndarray, shape (n, 1, 2)
        ``cv2.findContours``'s points with ``CHAIN_APPROX_NONE`` (each a neighbour of the next, and the last of the
        first).
    """
    p = np.asarray(contour, np.int64).reshape(-1, 2)
    d = np.roll(p, -1, axis=0) - p
    odd = int(np.count_nonzero((d[:, 0] != 0) & (d[:, 1] != 0)))
    code = (d[:, 0] + 1) * 3 + (d[:, 1] + 1)  # the step's direction
    corners = int(np.count_nonzero(code != np.roll(code, 1)))
    return 0.980 * (len(p) - odd) + 1.406 * odd - 0.091 * corners


def _template_contour() -> NDArray[np.int32]:
    """The template graphic's contour: a circle of radius 100 px."""
    img = np.zeros((240, 240), np.uint8)
    cv2.circle(img, (120, 120), 100, 255, -1)
    contours, _ = cv2.findContours(img, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    return np.asarray(contours[0], dtype=np.int32)


class SeedCodedDetector:
    """Seed 000's contour-based detection and decoding of coded targets (module docstring).

    Parameters
    ----------
    codes : array_like of int, optional
        The code database (default: the code book).
    config : SeedDetectorConfig, optional
    """

    def __init__(self, codes: ArrayLike | None = None, config: SeedDetectorConfig | None = None) -> None:
        self.codes = set(int(c) for c in (codebook() if codes is None else np.asarray(codes).ravel()))
        self.config = config or SeedDetectorConfig()
        self._template = _template_contour()

    def _candidates(self, binary: NDArray[np.uint8]) -> list[tuple[NDArray[np.float64], float, float]]:
        """Steps 2-4: ``(centre (2,), R px of the contour, template radius px)`` of each target.

        A contour that passes is the black ring's outer edge when it bounds a black region (even nesting
        depth) and its inner edge when it bounds a hole (odd depth); of concentric passes the outer is kept.
        """
        cfg = self.config
        contours, hierarchy = cv2.findContours(binary, cv2.RETR_TREE, cv2.CHAIN_APPROX_NONE)
        parents = hierarchy[0][:, 3] if hierarchy is not None else np.zeros(0, int)
        passed = []
        for i, c in enumerate(contours):
            S = float(cv2.contourArea(c))  # the polygon through the chain's pixel centres
            if S < cfg.min_area_px:
                continue
            C = contour_length(c)
            if not cfg.circularity[0] <= circularity(S, C) <= cfg.circularity[1]:
                continue
            if cv2.matchShapes(c, self._template, cv2.CONTOURS_MATCH_I1, 0.0) > cfg.max_moment_distance:
                continue
            m = cv2.moments(c)
            if m["m00"] <= 0:
                continue
            depth, j = 0, parents[i]
            while j >= 0:
                depth, j = depth + 1, parents[j]
            R = 2.0 * S / C  # eq. 3
            layer = BLACK_R if depth % 2 == 0 else WHITE1_R
            # eq. 4 on the region the contour encloses
            passed.append((np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]]), R, R * TEMPLATE_R / layer))
        passed.sort(key=lambda p: -p[1])
        kept: list = []
        for p in passed:
            if not any(np.linalg.norm(p[0] - q[0]) < 0.3 * q[1] for q in kept):
                kept.append(p)
        return kept

    @staticmethod
    def _ring(gray: NDArray[np.float32], threshold: float, centre: NDArray[np.float64], radius: float,
              angles_deg: NDArray[np.float64]) -> NDArray[np.uint8]:
        """Binarized values (1 white, 0 black) on a circle, counter-clockwise in the target frame (image y down).

        A point between pixels is binarized as the segmentation binarizes a pixel: its grey value (bilinear) against
        Otsu's threshold (module docstring, step 7).
        """
        a = np.deg2rad(angles_deg)
        u = (centre[0] + radius * np.cos(a)).astype(np.float32).reshape(1, -1)
        v = (centre[1] - radius * np.sin(a)).astype(np.float32).reshape(1, -1)
        vals = cv2.remap(gray, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).ravel()
        return (vals > threshold).astype(np.uint8)

    def detect(self, image: NDArray) -> list[Detection]:
        """Detect and decode the coded targets of ``image`` (grey or BGR) by the seed's steps."""
        gray = to_gray(image)
        # step 1: Otsu; black (at or below the threshold) becomes the 255 foreground
        threshold, otsu = cv2.threshold(gray, 0, 255, cv2.THRESH_BINARY_INV + cv2.THRESH_OTSU)
        binary = np.asarray(otsu, dtype=np.uint8)
        grey = gray.astype(np.float32)
        cands = self._candidates(binary)
        if len(cands) < self.config.min_targets:
            return []  # step 5
        out = []
        deg = np.arange(360, dtype=float)
        for centre, _, R_t in cands:
            disc = self._ring(grey, threshold, centre, BASELINE_RADIUS * DISC_R * R_t, deg)
            # step 7: where 1 (white, the missing quarter) turns to 0 (black), counter-clockwise
            turns = np.flatnonzero((disc == 1) & (np.roll(disc, -1) == 0))
            if len(turns) != 1:
                continue
            baseline = float((turns[0] + 1) % 360)
            # step 8: sector centres on the coding ring's middle circle
            mid = 0.5 * (TEMPLATE_R + CODE_R) * R_t
            bits = self._ring(grey, threshold, centre, mid,
                              baseline + 15.0 * np.arange(N_SECTORS, dtype=np.float64) + 7.5)
            code = id_from_bits(bits)
            if code not in self.codes:
                continue
            r = CODE_R * R_t
            corners = centre + np.array([[-r, -r], [r, -r], [r, r], [-r, r]])
            d_ring = 2 * BLACK_R * R_t
            out.append(Detection(CODED_FAMILY, code, corners, centre.copy(), "coded-seed", float(N_SECTORS),
                                 ellipse=(float(centre[0]), float(centre[1]), d_ring, d_ring, 0.0),
                                 center_uncorrected=centre.copy()))
        return out
