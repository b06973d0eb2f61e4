"""Detection and decoding of the coded targets of seed 000 [CodingImages2020] (section 2.1.2, Figure 3),
perspective-aware.

The seed's pipeline (binarize, at least four nested contours, Hu-moment match 0.05, circularity 0.9-1.1,
R = 2S/C, centre from the contour moments, baseline where 1 turns to 0 at R/2) assumes near-frontal views.
This detector keeps the seed's binarization, its Hu-moment and circularity tests and its 1-degree baseline
search, but not its nested-contour count, R = 2S/C or moment centre. The steps it runs:

0. adaptive threshold (local mean minus a noise-derived offset, and a relative darkness); contours with a
   two-level hierarchy: a hole (the black ring's inner edge) inside a black component;
1. the hole's ellipse rectifies the candidate; a grey-level check of the template (white, black, white rings
   and the quiet zone); the seed's circularity and Hu-moment tests in the rectified frame (wider for holes a
   few pixels across); then sub-pixel edges of the black ring (inner and outer) along 32 rays;
2. a conic is fitted to each edge; for two concentric circles with image conics C1, C2 the
   image of the centre is the eigenvector of ``inv(C1) C2`` with the distinct eigenvalue
   (``inv(C1) C2 = H diag(1, 1, r2^2/r1^2) H^-1``): the projected centre, free of the
   eccentricity bias of an ellipse centre (seed 000: largest at 40-60 degrees);
3. the vanishing line (polar of the centre) and the outer conic give a homography from the
   target plane to the image, up to a rotation that the baseline search fixes (correlation
   of the 3/4 disc's angular profile at 1 degree steps);
4. the 24 sectors are sampled through that homography (perspective-correct) with a local
   black/white reference at each angle; a sector whose reference is not clean (occluder,
   image border) or whose value is ambiguous is *erased*;
5. bounded-distance decoding against a dictionary (the code book plus the site map's codes)
   over turns of -1, 0, +1 sector, keeping a safety margin: accepted only if
   ``2 errors + erasures <= d - 3`` for the dictionary's minimum distance d (d = 5 for the
   code book: one misread or two erased sectors are corrected), so a partly hidden or
   misread ring yields a wrong id only if four or more sectors are misread *confidently*;
6. steps 1-2 are repeated once along rays of the homography (perspective-correct) for oblique or large
   targets; small dark blobs where nothing was decoded are looked at again on a 3x (then 4x) upsampled crop.

The radii sampled below are derived from the design's layer radii in :mod:`indoorpose.markers.coded`.
Candidates that pass the shape tests but do not decode are returned by :meth:`CodedTargetDetector.detect_all`
with their reason (no state is kept between calls: one detector may serve several threads).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from indoorpose.markers.coded import BLACK_R, CODE_R, CODED_FAMILY, DISC_R, TEMPLATE_R, WHITE1_R
from indoorpose.markers.coded_codes import N_SECTORS
from indoorpose.markers.coded_conics import (
    affine_from_ellipse,
    apply_h,
    centre_from_concentric_conics,
    conic_from_ellipse,
    homography_from_conic,
    rotation_h,
)
from indoorpose.markers.coded_decoder import CodeDictionary, DecodeResult
from indoorpose.markers.detection import Detection, to_gray

__all__ = ["CodedDetectorConfig", "CodedTargetDetector", "CodeDictionary", "DecodeResult", "RejectedTarget",
           "CodedDetections", "conic_from_ellipse", "centre_from_concentric_conics"]

# ---- where the detector samples, from the design's layer radii (units of the template radius R)
#: width of each template band (disc to white ring, white, black, white ring): R / 4
RING_W = WHITE1_R - DISC_R
#: the bands' values are averaged inside each band, this far from its edges
_BAND_INSET = 0.24 * RING_W
_WHITE1_BAND = (DISC_R + _BAND_INSET, WHITE1_R - _BAND_INSET)
_BLACK_BAND = (WHITE1_R + _BAND_INSET, BLACK_R - _BAND_INSET)
_WHITE2_BAND = (BLACK_R + _BAND_INSET, TEMPLATE_R - _BAND_INSET)
#: the black ring's edges are searched this far on either side (the inner edge 0.4 ring widths inwards)
_EDGE_REACH = 0.48 * RING_W
_INNER_EDGE_WINDOW = (WHITE1_R - 0.4 * RING_W, WHITE1_R + _EDGE_REACH)
_OUTER_EDGE_WINDOW = (BLACK_R - _EDGE_REACH, BLACK_R + _EDGE_REACH)
#: the rays' radial samples: from inside the inner white ring to inside the outer one
_RAY_RANGE = (DISC_R + 0.2 * RING_W, TEMPLATE_R - 0.2 * RING_W)
#: the template check: the middle of each band, and the quiet zone one band width beyond the coding ring
_TEMPLATE_CHECK_R = ((DISC_R + WHITE1_R) / 2, (WHITE1_R + BLACK_R) / 2, (BLACK_R + TEMPLATE_R) / 2, CODE_R + RING_W)
#: the code is read across the middle of the coding ring, 0.8 band widths either side
_CODE_READ_R = tuple((TEMPLATE_R + CODE_R) / 2 + k * 0.8 * RING_W for k in (-1, 0, 1))
#: the black reference at each sector's angle: around the middle of the black ring
_BLACK_READ_R = tuple((WHITE1_R + BLACK_R) / 2 + k * 0.1 * RING_W for k in (-1, 1))
#: the white reference at each sector's angle: the quiet zone, 0.6-1.8 band widths beyond the coding ring
_QUIET_READ_R = tuple(CODE_R + k * RING_W for k in (0.6, 1.2, 1.8))
#: a decoded target covers this far, with its quiet zone: other candidates inside are skipped
_TARGET_REACH_R = CODE_R + 0.8 * RING_W


@dataclass(frozen=True)
class RejectedTarget:
    """A candidate that looked like a target but did not decode.

    Attributes
    ----------
    center : ndarray, shape (2,)
        Its projected centre, pixels.
    reason : str
    """

    center: NDArray[np.float64]
    reason: str


@dataclass
class CodedDetections:
    """What :meth:`CodedTargetDetector.detect_all` found.

    Attributes
    ----------
    found : list of Detection
    rejected : list of RejectedTarget
    """

    found: list
    rejected: list


@dataclass(frozen=True)
class CodedDetectorConfig:
    """Settings of :class:`CodedTargetDetector`.

    Attributes
    ----------
    block_size : int
        Adaptive-threshold block (odd, pixels); 0 = image size / 8.
    pre_blur : float
        Gaussian sigma (px) applied before the adaptive threshold only.
    threshold_offset : float
        A pixel is black when darker than its local mean minus this (grey levels); 0 = 3.5 x
        the image noise, estimated from pixel differences (at least 8).
    min_hole_radius_px : float
        Smallest inner-edge radius of the black ring (``WHITE1_R``) in pixels.
    max_hu_distance : float
        ``cv2.matchShapes`` threshold against a circle, in the rectified frame (seed: 0.05).
    circularity : (float, float)
        Range of 4 pi S / C^2 in the rectified frame (seed: [0.9, 1.1]).
    relative_darkness : float
        A black pixel must also be this fraction darker than its local mean.
    rescue_small : bool
        Look again, on a 3x upsampled crop, at small dark blobs where nothing was decoded.
    small_hole_radius_px : float
        Holes with a smaller minor radius get circularity [0.75, 1.25] and 3x the Hu threshold.
    n_rays : int
        Rays for the sub-pixel edges.
    erasure_margin : float
        A sector closer than this fraction of the local contrast to the threshold is erased.
    correct_bias : bool
        Report the projected centre from the concentric conics (True) or the centre of the
        outer-edge ellipse (False, the biased estimate).
    min_block_size : int
        Smallest adaptive-threshold block (odd, pixels) when ``block_size`` is 0.
    duplicate_radius_px : float
        Two detections (or a rejection and a detection) closer than this are one target.
    hole_length_slack : float
        A hole's contour must be at least this fraction of the perimeter of a ``min_hole_radius_px`` circle,
        and its compactness ``4 pi S / C^2`` at least half this (the pixel chain's staircase lengthens C).
    rescue_blob_px : (int, int)
        Smallest and largest bounding-box side (pixels) of a dark blob looked at again with ``rescue_small``.
    """

    block_size: int = 0
    pre_blur: float = 0.0
    threshold_offset: float = 0.0
    min_hole_radius_px: float = 1.8
    max_hu_distance: float = 0.05
    circularity: tuple[float, float] = (0.9, 1.1)
    relative_darkness: float = 0.2
    rescue_small: bool = True
    small_hole_radius_px: float = 8.0
    n_rays: int = 32
    erasure_margin: float = 0.1
    correct_bias: bool = True
    min_block_size: int = 11
    duplicate_radius_px: float = 2.0
    hole_length_slack: float = 0.8
    rescue_blob_px: tuple[int, int] = (10, 60)


def _inside_any(points: NDArray[np.float64], quads: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Whether each point (n, 2) lies inside one of the convex quads (k, 4, 2), either winding."""
    q = np.asarray(quads, float)
    edge = np.roll(q, -1, axis=1) - q  # (k, 4, 2)
    rel = points[:, None, None, :] - q[None]  # (n, k, 4, 2)
    # cross(edge, p - corner): one sign on all four sides inside a convex quad
    cross = edge[None, ..., 0] * rel[..., 1] - edge[None, ..., 1] * rel[..., 0]
    return ((cross > 0).all(axis=2) | (cross < 0).all(axis=2)).any(axis=1)


class CodedTargetDetector:
    """Finds and decodes coded targets in grayscale images.

    Parameters
    ----------
    codes : array_like of int, optional
        The dictionary to decode against (default: the recommended code book).
    config : CodedDetectorConfig, optional
    """

    def __init__(self, codes: ArrayLike | None = None, config: CodedDetectorConfig | None = None) -> None:
        self.config = config or CodedDetectorConfig()
        self.dictionary = CodeDictionary(codes)
        self._circle = np.asarray(cv2.ellipse2Poly((500, 500), (400, 400), 0, 0, 360, 2)).reshape(-1, 1, 2)

    # ------------------------------------------------------------------ sampling
    @staticmethod
    def _sample(img: NDArray[np.float32], u: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float32]:
        mx = np.ascontiguousarray(u, dtype=np.float32)
        my = np.ascontiguousarray(v, dtype=np.float32)
        return np.asarray(cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=-1.0),
                          dtype=np.float32)

    def _edges(self, img, H):
        """Sub-pixel inner (``WHITE1_R``) and outer (``BLACK_R``) edges of the black ring along rays."""
        n = self.config.n_rays
        phi = np.arange(n) * (2 * np.pi / n)
        rho = np.linspace(*_RAY_RANGE, 30)
        x = rho[None, :] * np.cos(phi)[:, None]
        y = rho[None, :] * np.sin(phi)[:, None]
        u, v = apply_h(H, x, y)
        prof = self._sample(img, u, v).astype(np.float64)
        ok = np.all(prof >= 0, axis=1)
        i_w1 = (rho > _WHITE1_BAND[0]) & (rho < _WHITE1_BAND[1])
        i_b = (rho > _BLACK_BAND[0]) & (rho < _BLACK_BAND[1])
        i_w2 = (rho > _WHITE2_BAND[0]) & (rho < _WHITE2_BAND[1])
        w1 = prof[:, i_w1].mean(axis=1)
        b = prof[:, i_b].mean(axis=1)
        w2 = prof[:, i_w2].mean(axis=1)
        contrast = np.minimum(w1, w2) - b
        good = ok & (contrast > 0.35 * _fast_median(contrast[ok])) if np.any(ok) else ok
        ks = np.flatnonzero(good)
        r_in = _crossings(rho, prof[ks], 0.5 * (w1[ks] + b[ks]), *_INNER_EDGE_WINDOW, falling=True)
        r_out = _crossings(rho, prof[ks], 0.5 * (w2[ks] + b[ks]), *_OUTER_EDGE_WINDOW, falling=False)
        c, s_ = np.cos(phi[ks]), np.sin(phi[ks])
        fi, fo = np.isfinite(r_in), np.isfinite(r_out)
        ui, vi = apply_h(H, r_in[fi] * c[fi], r_in[fi] * s_[fi])
        uo, vo = apply_h(H, r_out[fo] * c[fo], r_out[fo] * s_[fo])
        return np.column_stack([ui, vi]), np.column_stack([uo, vo])

    # ------------------------------------------------------------------ detection
    def detect(self, image: NDArray, known_quads: NDArray[np.float64] | None = None) -> list[Detection]:
        """Detect and decode coded targets.

        Parameters
        ----------
        image : ndarray, shape (H, W) or (H, W, 3), uint8
        known_quads : ndarray, shape (K, 4, 2), optional
            Square markers found in the image (pixels): their dark cells are not looked at again as small coded
            targets (a coded target cannot lie inside a tag).

        Returns
        -------
        list of Detection
            ``family = "coded24"``, ``center`` the (bias-corrected) projected centre,
            ``corners`` the images of the target's bounding square (+-2 R), ``ellipse`` the
            outer edge of the black ring as ``(cx, cy, major, minor, angle_deg)``.
        """
        return self.detect_all(image, known_quads).found

    def detect_all(self, image: NDArray, known_quads: NDArray[np.float64] | None = None) -> CodedDetections:
        """Detect and decode coded targets, and name the candidates that did not decode.

        Parameters
        ----------
        image : ndarray, shape (H, W) or (H, W, 3), uint8
        known_quads : ndarray, shape (K, 4, 2), optional
            As :meth:`detect`.

        Returns
        -------
        CodedDetections
            ``found`` as :meth:`detect` returns it; ``rejected``: the candidates that passed the shape tests but
            not the decoder, with the decoder's reason.
        """
        gray = to_gray(image)
        rejected: list[RejectedTarget] = []
        block = self._block(gray)
        offset = self.config.threshold_offset
        if offset <= 0:
            offset = _noise_offset(gray)
        found, blobs = self._detect_core(gray, rejected, block=block, offset=offset)
        if self.config.rescue_small:
            if known_quads is not None and len(known_quads) and blobs:
                centres = np.array([(x + bw / 2, y + bh / 2) for x, y, bw, bh in blobs])
                blobs = [b for b, inside in zip(blobs, _inside_any(centres, known_quads)) if not inside]
            found += self._rescue(gray, found, blobs, block, offset, rejected)
        found.sort(key=lambda d: (d.id, float(d.center[0])))
        # a target may be tried more than once (its hole, then the hull of its fragments): name it once, and
        # not at all when another try decoded it
        named: list[RejectedTarget] = []
        for r in rejected:
            if not any(np.linalg.norm(r.center - o.center) < self.config.duplicate_radius_px for o in [*found, *named]):
                named.append(r)
        return CodedDetections(found, named)

    def _rescue(self, gray, found, blobs, block: int, offset: float,
                rejected: list[RejectedTarget]) -> list[Detection]:
        """Second look at small dark blobs where no target was decoded, on a 3x upsampled crop.

        A target 30-45 px across seen obliquely has template bands of about one pixel: the
        binary image breaks its rings, but the grey image still holds them. Cubic upsampling
        of a crop lets the same pipeline find the rings' contours.
        """
        factors = (3, 4)
        out: list[Detection] = []
        h, w = gray.shape
        for x, y, bw, bh in blobs:
            cx, cy = x + bw / 2, y + bh / 2
            if any(np.hypot(cx - d.center[0],
                            cy - d.center[1]) < 0.6 * d.ellipse[2] / BLACK_R * 2 for d in found + out):
                continue
            half = int(max(bw, bh) * 1.6) + 6
            x0, y0 = max(int(cx) - half, 0), max(int(cy) - half, 0)
            x1, y1 = min(int(cx) + half, w), min(int(cy) + half, h)
            crop = gray[y0:y1, x0:x1]
            if crop.shape[0] < 8 or crop.shape[1] < 8:
                continue
            for f in factors:
                up = cv2.resize(crop, None, fx=f, fy=f, interpolation=cv2.INTER_CUBIC)
                # the same threshold block in original pixels; upsampling lowers the noise by ~f
                crop_rejected: list[RejectedTarget] = []
                dets, _ = self._detect_core(up, crop_rejected, scale=f, block=(block * f) | 1,
                                            offset=max(8.0, offset / 1.5))
                if dets:
                    break
            # upsampled pixel u maps back to (u + 0.5) / f - 0.5 (pixel-centre convention)
            back = lambda p: (np.asarray(p, float) + 0.5) / f - 0.5 + np.array([x0, y0])  # noqa: E731
            rejected += [RejectedTarget(back(r.center), r.reason) for r in crop_rejected]
            for d in dets:
                e = d.ellipse
                ec = back([e[0], e[1]])
                det = Detection(d.family, d.id, back(d.corners), back(d.center), d.backend, d.decision_margin,
                                ellipse=(float(ec[0]), float(ec[1]), e[2] / f, e[3] / f, e[4]),
                                center_uncorrected=back(d.center_uncorrected), n_corrected=d.n_corrected,
                                n_erased=d.n_erased)
                radius = self.config.duplicate_radius_px
                if not any(np.linalg.norm(det.center - o.center) < radius for o in found + out):
                    out.append(det)
        return out

    def _block(self, gray) -> int:
        h, w = gray.shape
        block = self.config.block_size or (2 * (min(h, w) // 16) + 1)
        return max(block | 1, self.config.min_block_size | 1)

    def _detect_core(self, gray, rejected: list[RejectedTarget], scale: int = 1, block: int | None = None,
                     offset: float | None = None, relative_darkness: float | None = None):
        """One pass: threshold, contours, candidates. Returns (detections, small dark blobs); appends the
        candidates that did not decode to ``rejected``."""
        cfg = self.config
        binary = self._binary(gray, block, offset, relative_darkness)
        contours, hier = cv2.findContours(binary, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
        if hier is None:
            return [], []
        hier = hier[0]
        img = gray.astype(np.float32)
        lengths = np.array([len(c) for c in contours])
        found, taken = self._holes(img, contours, hier, lengths, scale, rejected)
        if scale > 1 and not found:
            det = self._fragmented_hole(img, contours, hier, lengths, rejected)
            if det is not None:
                found.append(det)
        blobs = self._small_blobs(contours, hier, lengths, taken) if scale == 1 and cfg.rescue_small else []
        return found, blobs

    def _binary(self, gray, block: int | None, offset: float | None, relative_darkness: float | None):
        """The black pixels (255): darker than the local mean by the offset and by a fraction of it."""
        cfg = self.config
        block = block or self._block(gray)
        # a light blur before thresholding keeps sensor noise from shattering the binary image
        # into thousands of specks (the sub-pixel edges use the unblurred image)
        smooth = cv2.GaussianBlur(gray, (0, 0), cfg.pre_blur) if cfg.pre_blur > 0 else gray
        offset = cfg.threshold_offset if offset is None else offset
        if offset <= 0:
            offset = _noise_offset(smooth)
        # the second rule removes the halo of a mid-grey wall next to white paper, which falls below the
        # local mean and would shatter into thousands of noise contours; ink stays far below.
        mean = cv2.boxFilter(smooth, cv2.CV_16U, (block, block), normalize=True)
        g16 = smooth.astype(np.uint16)
        rel = cfg.relative_darkness if relative_darkness is None else relative_darkness
        black = (g16 + np.uint16(round(offset)) < mean) & (g16 * 100 < mean * np.uint16(round(100 * (1 - rel))))
        return black.astype(np.uint8) * 255

    def _holes(self, img, contours, hier, lengths, scale: int, rejected: list[RejectedTarget]):
        """Targets decoded from the holes (the ring's inner edge) inside black components, largest first:
        ``(detections, taken)`` with ``taken`` the (u, v, radius) each target covers."""
        cfg = self.config
        min_len = 2 * math.pi * cfg.min_hole_radius_px * cfg.hole_length_slack * scale
        # a hole inside a black component (two-level hierarchy: the 3/4 disc is not tied to it, and is often lost in
        # small blurred targets anyway, so the template is verified on the grey values instead)
        cand = np.flatnonzero((hier[:, 3] >= 0) & (lengths >= min_len))
        found: list[Detection] = []
        taken: list[tuple[float, float, float]] = []
        # largest holes first: once a target is decoded, the specks inside its coding ring are skipped
        for i in cand[np.argsort(-lengths[cand], kind="stable")]:
            u0, v0 = contours[i][0, 0]
            if any((u0 - tu) ** 2 + (v0 - tv) ** 2 < tr * tr for tu, tv, tr in taken):
                continue
            # cheap pre-filters: enough area, roughly compact (staircase-tolerant)
            area = cv2.contourArea(contours[i])
            if (area < math.pi * cfg.min_hole_radius_px**2
                    or 4 * math.pi * area < 0.5 * lengths[i] ** 2 * cfg.hole_length_slack):
                continue
            det = self._candidate(img, contours[i], rejected)
            if det is None or any(np.linalg.norm(det.center - f.center) < cfg.duplicate_radius_px for f in found):
                continue
            found.append(det)
            # the ellipse is the black ring's outer edge (BLACK_R): the target and its quiet zone reach further
            if det.ellipse is not None:  # (always set by this detector)
                reach = _TARGET_REACH_R / BLACK_R * det.ellipse[2] / 2
                taken.append((float(det.center[0]), float(det.center[1]), reach))
        return found, taken

    def _fragmented_hole(self, img, contours, hier, lengths, rejected: list[RejectedTarget]) -> Detection | None:
        """A rescue crop's target whose hole broke into fragments (the disc merged with the ring in places): the
        convex hull of the hole fragments near the crop centre follows the hole's outer edge (0.5 R), so it stands
        in for the hole contour."""
        h_, w_ = img.shape
        near = [i for i in np.flatnonzero(hier[:, 3] >= 0)
                if lengths[i] >= 4 and np.hypot(*(contours[i][:, 0, :].mean(axis=0) - [w_ / 2, h_ / 2]))
                < 0.25 * min(h_, w_)]
        if len(near) < 2:
            return None
        parents = [hier[i, 3] for i in near]
        main = max(set(parents), key=parents.count)
        pts = np.vstack([contours[i].reshape(-1, 2) for i in near if hier[i, 3] == main])
        hull = cv2.convexHull(pts.astype(np.int32))
        if len(hull) < 5:
            return None
        dense = _densify(hull.reshape(-1, 2).astype(np.float64))
        return self._candidate(img, dense.reshape(-1, 1, 2).astype(np.int32), rejected)

    def _small_blobs(self, contours, hier, lengths, taken) -> list[tuple[int, int, int, int]]:
        """Dark blobs the size of a small target (its black ring, disc and black sectors) with a hole inside
        (fragments of the ring's hole; texture blotches rarely have one), away from the targets found."""
        lo_px, hi_px = self.config.rescue_blob_px
        blobs = []
        for i in np.flatnonzero((hier[:, 3] < 0) & (hier[:, 2] >= 0) & (lengths >= 24)):
            x, y, bw, bh = cv2.boundingRect(contours[i])
            if lo_px <= max(bw, bh) <= hi_px and max(bw, bh) <= 4 * min(bw, bh) and \
                    not any((x + bw / 2 - tu) ** 2 + (y + bh / 2 - tv) ** 2 < tr * tr for tu, tv, tr in taken):
                blobs.append((x, y, bw, bh))
        return blobs

    def _candidate(self, img, hole, rejected: list[RejectedTarget]) -> Detection | None:
        cfg = self.config
        if len(hole) < 8:
            return None
        (cx, cy), (a, b), ang = cv2.fitEllipse(hole)
        if not (a > 0 and b > 0) or min(a, b) / 2 < cfg.min_hole_radius_px or max(a, b) / min(a, b) > 4.0:
            return None
        A0 = affine_from_ellipse((cx, cy), (a, b), ang, WHITE1_R)
        if not self._template_ok(img, A0):
            return None
        if not self._hole_shape_ok(hole, A0, a, b):
            return None
        frame = self._conic_frame(img, A0, a, b)
        if frame is None:
            return None
        H, centre, e_out = frame
        beta = self._baseline(img, H)
        if beta is None:
            return None
        H = H @ rotation_h(beta)
        ellipse_centre = np.array(e_out[0], float)
        bits, known = self._read_code(img, H)
        res = self.dictionary.decode(bits, known)
        if res.code_id is None:
            rejected.append(RejectedTarget(centre.copy(), res.reason))
            return None
        if res.shift:
            H = H @ rotation_h(res.shift * 2 * math.pi / N_SECTORS)
        sq = np.array([[-CODE_R, CODE_R], [CODE_R, CODE_R], [CODE_R, -CODE_R], [-CODE_R, -CODE_R]])
        cu, cv_ = apply_h(H, sq[:, 0], sq[:, 1])
        center = centre if cfg.correct_bias else ellipse_centre
        return Detection(
            CODED_FAMILY, res.code_id, np.column_stack([cu, cv_]), np.asarray(center, float), "coded",
            float(N_SECTORS - res.errors - res.erasures),
            ellipse=(float(e_out[0][0]), float(e_out[0][1]), float(max(e_out[1])), float(min(e_out[1])),
                     float(e_out[2])),
            center_uncorrected=ellipse_centre, n_corrected=res.errors, n_erased=res.erasures,
        )

    def _hole_shape_ok(self, hole, A0, a: float, b: float) -> bool:
        """The seed's tests of the hole's contour in the frame rectified by its ellipse ``A0`` (axes ``a``, ``b``
        px): circularity and Hu-moment match, wider for a small hole."""
        cfg = self.config
        Ainv = np.linalg.inv(A0[:2, :2])
        q = (hole.reshape(-1, 2).astype(np.float64) - A0[:2, 2]) @ Ainv.T  # units of R; radius WHITE1_R ideally
        qs = ((np.roll(q, 1, axis=0) + q + np.roll(q, -1, axis=0)) / 3.0).astype(np.float32)  # damp the staircase
        area = abs(cv2.contourArea(qs))
        perim = cv2.arcLength(qs, True)
        e = 4 * math.pi * area / perim**2 if perim > 0 else 0.0
        # the seed's thresholds hold for contours of many pixels; a hole a few pixels across is a
        # coarse staircase even after rectification, so small ones get a wider tolerance (the
        # grey-level template check and the decoder guard against false positives)
        small = min(a, b) / 2 < cfg.small_hole_radius_px
        lo, hi = (0.75, 1.25) if small else cfg.circularity
        if not (lo <= e <= hi):
            return False
        qc = np.round(q * 800 + 1000).astype(np.int32).reshape(-1, 1, 2)
        hu_max = 3 * cfg.max_hu_distance if small else cfg.max_hu_distance
        return not cv2.matchShapes(qc, self._circle, cv2.CONTOURS_MATCH_I1, 0.0) > hu_max

    def _conic_frame(self, img, A0, a: float, b: float):
        """``(H, centre, outer ellipse)`` from the ring's edges, or None: iteration 1 finds the edges along rays of
        the affine frame ``A0``; iteration 2 (oblique or large targets only) along rays of the homography,
        perspective-correct. ``H`` maps the target's plane (units of R) to the image; the centre is the concentric
        conics' (the outer ellipse's when they disagree)."""
        H = A0
        centre = None
        e_out = None
        n_iter = 2 if (min(a, b) / max(a, b) < 0.9 or max(a, b) > 60) else 1
        for _ in range(n_iter):
            p_in, p_out = self._edges(img, H)
            if len(p_in) < 12 or len(p_out) < 12:
                return None
            e_in = cv2.fitEllipse(p_in.astype(np.float32))
            e_out = cv2.fitEllipse(p_out.astype(np.float32))
            C_in = conic_from_ellipse(*e_in)
            C_out = conic_from_ellipse(*e_out)
            centre = centre_from_concentric_conics(C_in, C_out)
            if centre is None or np.linalg.norm(centre - np.array(e_out[0])) > 0.25 * min(e_out[1]):
                centre = np.array(e_out[0], float)
            try:
                H = homography_from_conic(C_out, centre, BLACK_R)
            except np.linalg.LinAlgError:
                return None
            if not np.all(np.isfinite(H)):
                return None
        if e_out is None or centre is None:  # (the loop above runs at least once)
            return None
        return H, centre, e_out

    def _template_ok(self, img, H) -> bool:
        """Grey-level check of the template: white ring, black ring, white ring, white quiet zone."""
        ang = np.arange(36) * (2 * np.pi / 36)
        radii = np.array(_TEMPLATE_CHECK_R)
        x = radii[:, None] * np.cos(ang)[None, :]
        y = radii[:, None] * np.sin(ang)[None, :]
        u, v = apply_h(H, x, y)
        prof = self._sample(img, u, v).astype(np.float64)
        inside = prof[:3]
        if np.any(inside < 0):
            return False
        w1, b, w2 = inside.mean(axis=1)
        q = prof[3][prof[3] >= 0]
        wq = float(q.mean()) if q.size else w2
        tau = max(12.0, 0.25 * (max(wq, w1, w2) - b))
        return bool(w1 - b > tau and w2 - b > tau and wq - b > tau)

    def _baseline(self, img, H) -> float | None:
        """Angle (rad) of the baseline in the current plane frame: correlation at 1 degree steps."""
        ang = np.deg2rad(np.arange(360))
        rad = np.linspace(0.35, 0.75, 3) * DISC_R
        x = rad[:, None] * np.cos(ang)[None, :]
        y = rad[:, None] * np.sin(ang)[None, :]
        u, v = apply_h(H, x, y)
        prof = self._sample(img, u, v).astype(np.float64)
        if np.any(prof < 0):
            return None
        p = prof.mean(axis=0)
        p = p - p.mean()
        # template: white (+1) on the missing quarter [-90, 0) deg, black (-1) elsewhere
        t = -np.ones(360)
        t[270:] = 1.0
        t -= t.mean()
        score = np.real(np.fft.ifft(np.fft.fft(p) * np.conj(np.fft.fft(t))))
        k = int(np.argmax(score))
        # normalized correlation with the ideal 3/4-disc profile must be clear
        if score[k] <= 0.5 * np.linalg.norm(p) * np.linalg.norm(t):
            return None
        # parabolic refinement
        left, c, right = score[k - 1], score[k], score[(k + 1) % 360]
        den = left - 2 * c + right
        off = 0.5 * (left - right) / den if den < 0 else 0.0
        return math.radians(k + off)

    @staticmethod
    def _radius_px(H) -> float:
        """Approximate image size of the template radius R (pixels), from the homography."""
        u, v = apply_h(H, np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]))
        return float(min(math.hypot(u[1] - u[0], v[1] - v[0]), math.hypot(u[2] - u[0], v[2] - v[0])))

    def _read_code(self, img, H):
        """Sector values (reading order) and which are known.

        Threshold: midway between the black ring and the white quiet zone of this target (the
        illumination varies little across one target). A sector is erased when any sample
        falls outside the image, when the quiet zone or the black ring at its angle does not
        show its expected level (an occluder), or when its value is ambiguous.
        """
        cfg = self.config
        step = 2 * np.pi / N_SECTORS
        fr = np.array([0.35, 0.5, 0.65])
        ang = (np.arange(N_SECTORS)[:, None] + fr[None, :]) * step  # (24, 3)

        def samp(radii):
            x = radii[None, None, :] * np.cos(ang)[:, :, None]
            y = radii[None, None, :] * np.sin(ang)[:, :, None]
            u, v = apply_h(H, x, y)
            return self._sample(img, u.reshape(N_SECTORS, -1), v.reshape(N_SECTORS, -1)).astype(np.float64)

        code = samp(np.array(_CODE_READ_R))
        black = samp(np.array(_BLACK_READ_R))
        quiet = samp(np.array(_QUIET_READ_R))
        outside = (code < 0).any(axis=1) | (black < 0).any(axis=1) | (quiet < 0).any(axis=1)
        if np.all(outside):
            return np.zeros(N_SECTORS, np.uint8), np.zeros(N_SECTORS, bool)
        B = _fast_median(black[~outside].ravel())
        W = _fast_median(quiet[~outside].ravel())
        contrast = W - B
        if contrast <= 0:
            return np.zeros(N_SECTORS, np.uint8), np.zeros(N_SECTORS, bool)
        thr = 0.5 * (B + W)
        val = code.mean(axis=1)
        if self._radius_px(H) < 12:
            # small targets: blur greys the thin black ring, so split the sector values themselves
            # into two classes (every code has both colours), starting from the ring's threshold
            for _ in range(5):
                lo, hi = val[(val <= thr) & ~outside], val[(val > thr) & ~outside]
                if lo.size == 0 or hi.size == 0:
                    break
                thr = 0.5 * (lo.mean() + hi.mean())
            if lo.size and hi.size:
                contrast = min(contrast, float(hi.mean() - lo.mean()))
        # an occluder shows as a quiet zone far below white or a black ring far above black
        occluded = (quiet.min(axis=1) < W - 0.6 * contrast) | (black.max(axis=1) > B + 0.6 * contrast)
        ambiguous = np.abs(val - thr) < cfg.erasure_margin * contrast
        # a sector straddling an occluder's edge reads mixed; in small blurred targets every
        # sector mixes with its neighbours, so the test only applies to larger ones
        mixed = code.std(axis=1) > 0.45 * contrast if self._radius_px(H) > 10 else np.zeros(N_SECTORS, bool)
        known = ~(outside | occluded | ambiguous | mixed)
        return (val > thr).astype(np.uint8), known


def _densify(poly: NDArray[np.float64], step: float = 1.0) -> NDArray[np.float64]:
    """Points every ``step`` pixels along a closed polygon (so a hull behaves like a traced contour)."""
    out = []
    for a, b in zip(poly, np.roll(poly, -1, axis=0)):
        n = max(int(np.ceil(np.linalg.norm(b - a) / step)), 1)
        t = np.arange(n)[:, None] / n
        out.append(a + t * (b - a))
    return np.vstack(out)


def _noise_offset(gray: NDArray[np.uint8]) -> float:
    """Threshold offset: 3.5 x the sensor noise, estimated from horizontal pixel differences (>= 8)."""
    d = np.abs(np.diff(gray[::8, ::2].astype(np.int16), axis=1)).ravel()
    return max(8.0, 3.5 * _fast_median(d.astype(np.float32)) / (0.6745 * math.sqrt(2)))


def _fast_median(x: NDArray[np.float64]) -> float:
    """Median of a 1-D array (lower middle for even sizes): np.partition without np.median's overhead."""
    k = (x.size - 1) // 2
    return float(np.partition(x, k)[k])


def _crossings(rho, prof, level, lo, hi, falling: bool) -> NDArray[np.float64]:
    """Per profile, the crossing of ``level`` within [lo, hi] (linear interpolation); NaN if none.

    ``falling``: white -> black going outward (first such crossing, the ring's inner edge);
    otherwise black -> white (last such crossing, the outer edge).
    """
    sel = np.flatnonzero((rho >= lo) & (rho <= hi))
    out = np.full(len(prof), np.nan)
    if sel.size < 2 or len(prof) == 0:
        return out
    seg = prof[:, sel] - np.asarray(level)[:, None]
    a, b = seg[:, :-1], seg[:, 1:]
    hit = (a > 0) & (b <= 0) if falling else (a <= 0) & (b > 0)
    any_hit = hit.any(axis=1)
    if falling:
        j = np.argmax(hit, axis=1)
    else:
        j = hit.shape[1] - 1 - np.argmax(hit[:, ::-1], axis=1)
    rows = np.arange(len(prof))
    aj, bj = a[rows, j], b[rows, j]
    t = aj / np.where(aj - bj == 0, 1.0, aj - bj)
    r = rho[sel[j]] + t * (rho[sel[j + 1]] - rho[sel[j]])
    out[any_hit] = r[any_hit]
    return out
