"""Detection and decoding of the coded targets (seed 000 section 2.1.2, Figure 3), perspective-aware.

The seed's pipeline (binarize, contours, Hu-moment template match with threshold 0.05,
circularity e = 4 pi S / C^2 in [0.9, 1.1], nested contours, R = 2S/C, centre from central
moments, baseline search at 1 degree steps, code from the coding ring) assumes near-frontal
views. Here each candidate is first rectified by the ellipse of the black ring's inner edge and
the seed's shape tests are applied in the rectified frame, so oblique views pass. Then:

1. sub-pixel edges of the black ring (inner, 0.5 R, and outer, 0.75 R) along 32 rays;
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
6. steps 1-2 are repeated once along rays of the homography (perspective-correct).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from indoorpose.markers.detection import Detection, to_gray
from indoorpose.markers.coded import BLACK_R, CODE_R, CODED_FAMILY, DISC_R, TEMPLATE_R, WHITE1_R
from indoorpose.markers.coded_codes import N_SECTORS, codebook, min_distance, popcount, rotate

__all__ = ["CodedDetectorConfig", "CodedTargetDetector", "CodeDictionary", "DecodeResult",
           "conic_from_ellipse", "centre_from_concentric_conics"]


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
        Smallest inner-edge radius of the black ring (0.5 R) in pixels; 3.5 px is a target of
        about 28 px outer diameter.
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


@dataclass(frozen=True)
class DecodeResult:
    """Outcome of decoding one ring.

    Attributes
    ----------
    code_id : int or None
        Decoded id, None when rejected.
    errors : int
        Sectors corrected.
    erasures : int
        Sectors that could not be read.
    shift : int
        Sectors by which the baseline estimate was off (-1, 0, +1).
    reason : str
    """

    code_id: int | None
    errors: int
    erasures: int
    shift: int = 0
    reason: str = ""


class CodeDictionary:
    """The set of valid codes and its bounded-distance decoder.

    Parameters
    ----------
    codes : array_like of int, optional
        Default: the recommended code book. A site map's codes may be given instead; its own
        minimum distance (over -1, 0, +1 turns) then sets how much can be corrected.
    safety : int
        Reading errors that must remain detectable after a correction: a read is accepted
        only if ``2 errors + erasures <= d - 1 - safety``. With the code book (d = 5) and the
        default 2, one misread sector (or two erased) is corrected, and a wrong id needs at
        least four sectors misread confidently.
    """

    SHIFTS = (-1, 0, 1)

    def __init__(self, codes: ArrayLike | None = None, safety: int = 2) -> None:
        self.safety = int(safety)
        c = codebook() if codes is None else np.unique(np.asarray(codes, dtype=np.uint32))
        if c.size == 0:
            raise ValueError("CodeDictionary: no codes")
        self.codes = c
        self.distance = codebook_distance_cached(c) if codes is not None else 5
        self._rotated = np.stack([rotate(c, s) for s in self.SHIFTS])  # (3, n)
        self._place = np.array([1 << (N_SECTORS - 1 - k) for k in range(N_SECTORS)], np.int64)

    def decode(self, bits: NDArray[np.uint8], known: NDArray[np.bool_]) -> DecodeResult:
        """Decode read sector values.

        Parameters
        ----------
        bits : ndarray, shape (24,)
            Sector values in reading order (0/1); ignored where ``known`` is False.
        known : ndarray of bool, shape (24,)
            False for erased sectors.

        Returns
        -------
        DecodeResult
        """
        n_er = int(np.count_nonzero(~known))
        budget = self.distance - 1 - self.safety
        if n_er > max(budget, self.distance - 2, 0):
            return DecodeResult(None, 0, n_er, 0, f"{n_er} sectors unreadable")
        weights = self._place
        word = np.uint32(int(weights[(bits.astype(bool)) & known].sum()))
        mask = np.uint32(int(weights[known].sum()))
        dist = popcount((self._rotated ^ word) & mask)  # (3, n)
        best_per_code = dist.min(axis=0)
        i = int(np.argmin(best_per_code))
        e = int(best_per_code[i])
        if len(best_per_code) > 1:
            best_per_code[i] = N_SECTORS + 1
            second = int(best_per_code.min())
        else:
            second = N_SECTORS + 1
        shift = self.SHIFTS[int(np.argmin(dist[:, i]))]
        # erasures alone may use one more of the distance than a correction: with no sector in
        # disagreement, a wrong id would need two confident misreads among the known sectors
        pure_erasures = e == 0 and n_er <= self.distance - 2
        if 2 * e + n_er > max(budget, 0) and not pure_erasures:
            return DecodeResult(None, e, n_er, shift, f"no code within reach ({e} errors, {n_er} erasures)")
        if second <= e:
            return DecodeResult(None, e, n_er, shift, "ambiguous between two codes")
        return DecodeResult(int(self.codes[i]), e, n_er, shift)


def codebook_distance_cached(codes: NDArray[np.uint32]) -> int:
    """Minimum distance of a code set over turns of up to two sectors (memoized per set)."""
    return _distance_of(np.sort(np.asarray(codes, dtype=np.uint32)).tobytes())


@lru_cache(maxsize=32)
def _distance_of(key: bytes) -> int:
    return min(min_distance(np.frombuffer(key, dtype=np.uint32)), N_SECTORS)


# ----------------------------------------------------------------------------- geometry helpers
def conic_from_ellipse(center: ArrayLike, axes: ArrayLike, angle_deg: float) -> NDArray[np.float64]:
    """3x3 conic matrix of an ellipse given as ``cv2.fitEllipse`` returns it (full axis lengths)."""
    cx, cy = center
    a, b = axes[0] / 2.0, axes[1] / 2.0
    t = math.radians(angle_deg)
    c, s = math.cos(t), math.sin(t)
    Rm = np.array([[c, -s], [s, c]])
    Q = Rm @ np.diag([1 / a**2, 1 / b**2]) @ Rm.T
    x0 = np.array([cx, cy])
    C = np.zeros((3, 3))
    C[:2, :2] = Q
    C[:2, 2] = C[2, :2] = -Q @ x0
    C[2, 2] = x0 @ Q @ x0 - 1.0
    return C


def centre_from_concentric_conics(C_inner: NDArray[np.float64], C_outer: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Image of the common centre of two concentric circles from their image conics.

    ``inv(C1) C2 = H diag(1, 1, k) H^-1``; the eigenvector of the distinct eigenvalue k is
    ``H e3``, the projected centre.

    Returns
    -------
    ndarray, shape (2,), or None if the pair is degenerate.
    """
    try:
        M = np.linalg.solve(C_inner, C_outer)
        w, V = np.linalg.eig(M)
    except np.linalg.LinAlgError:
        return None
    w = np.real(w)
    d = [abs(w[i] - np.mean(np.delete(w, i))) for i in range(3)]
    k = int(np.argmax(d))
    v = np.real(V[:, k])
    if abs(v[2]) < 1e-12:
        return None
    return v[:2] / v[2]


def _ellipse_from_conic(C: NDArray[np.float64]):
    Q = C[:2, :2]
    dvec = C[:2, 2]
    x0 = -np.linalg.solve(Q, dvec)
    k = x0 @ Q @ x0 - C[2, 2]
    return x0, Q / k


def _sqrtm_inv(Q: NDArray[np.float64]) -> NDArray[np.float64]:
    w, V = np.linalg.eigh(Q)
    return V @ np.diag(1.0 / np.sqrt(w)) @ V.T


def _homography_from_conic(C_outer: NDArray[np.float64], centre: NDArray[np.float64], radius: float):
    """Plane (units of R, y up, unknown rotation) -> image homography from the outer conic and centre."""
    ch = np.array([centre[0], centre[1], 1.0])
    line = C_outer @ ch  # vanishing line: polar of the centre
    line = line / (line @ ch)
    P = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], line])
    Pinv = np.linalg.inv(P)
    Ca = Pinv.T @ C_outer @ Pinv
    x0, Qn = _ellipse_from_conic(Ca)
    # points p with |p| = radius land on (x - x0)^T Qn (x - x0) = 1 for x = x0 + L p,
    # L = Qn^(-1/2) F / radius; F = diag(1, -1) turns the plane's y-up into the image's y-down
    A = np.eye(3)
    A[:2, :2] = _sqrtm_inv(Qn) @ np.diag([1.0, -1.0]) / radius
    A[:2, 2] = x0
    H = Pinv @ A
    # seen from the front, plane (y up) -> image (y down) reverses orientation: keep det J < 0
    if _jacobian_det(H) > 0:
        H = H @ np.diag([1.0, -1.0, 1.0])
    return H


def _jacobian_det(H: NDArray[np.float64]) -> float:
    """Determinant of the 2x2 Jacobian of the homography at the plane origin."""
    w = H[2, 2]
    J = (H[:2, :2] * w - np.outer(H[:2, 2], H[2, :2])) / w**2
    return float(np.linalg.det(J))


def _affine_from_ellipse(center, axes, angle_deg, radius: float):
    t = math.radians(angle_deg)
    c, s = math.cos(t), math.sin(t)
    Rm = np.array([[c, -s], [s, c]])
    A = np.eye(3)
    A[:2, :2] = Rm @ np.diag([axes[0] / 2.0 / radius, axes[1] / 2.0 / radius]) @ np.diag([1.0, -1.0])
    A[:2, 2] = center
    return A


def _rot(beta: float) -> NDArray[np.float64]:
    c, s = math.cos(beta), math.sin(beta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _apply(H: NDArray[np.float64], x: NDArray[np.float64], y: NDArray[np.float64]):
    w = H[2, 0] * x + H[2, 1] * y + H[2, 2]
    return (H[0, 0] * x + H[0, 1] * y + H[0, 2]) / w, (H[1, 0] * x + H[1, 1] * y + H[1, 2]) / w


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
        self._circle = cv2.ellipse2Poly((500, 500), (400, 400), 0, 0, 360, 2).reshape(-1, 1, 2)
        self.rejected: list[tuple[NDArray[np.float64], str]] = []

    # ------------------------------------------------------------------ sampling
    @staticmethod
    def _sample(img: NDArray[np.float32], u: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float32]:
        mx = np.ascontiguousarray(u, dtype=np.float32)
        my = np.ascontiguousarray(v, dtype=np.float32)
        return cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=-1.0)

    def _edges(self, img, H):
        """Sub-pixel inner (0.5 R) and outer (0.75 R) edges of the black ring along rays."""
        n = self.config.n_rays
        phi = np.arange(n) * (2 * np.pi / n)
        rho = np.linspace(0.3, 0.95, 30)
        x = rho[None, :] * np.cos(phi)[:, None]
        y = rho[None, :] * np.sin(phi)[:, None]
        u, v = _apply(H, x, y)
        prof = self._sample(img, u, v).astype(np.float64)
        ok = np.all(prof >= 0, axis=1)
        i_w1 = (rho > 0.32) & (rho < 0.44)
        i_b = (rho > 0.56) & (rho < 0.69)
        i_w2 = (rho > 0.81) & (rho < 0.93)
        w1 = prof[:, i_w1].mean(axis=1)
        b = prof[:, i_b].mean(axis=1)
        w2 = prof[:, i_w2].mean(axis=1)
        contrast = np.minimum(w1, w2) - b
        good = ok & (contrast > 0.35 * _fast_median(contrast[ok])) if np.any(ok) else ok
        ks = np.flatnonzero(good)
        r_in = _crossings(rho, prof[ks], 0.5 * (w1[ks] + b[ks]), 0.40, 0.62, falling=True)
        r_out = _crossings(rho, prof[ks], 0.5 * (w2[ks] + b[ks]), 0.63, 0.87, falling=False)
        c, s_ = np.cos(phi[ks]), np.sin(phi[ks])
        fi, fo = np.isfinite(r_in), np.isfinite(r_out)
        ui, vi = _apply(H, r_in[fi] * c[fi], r_in[fi] * s_[fi])
        uo, vo = _apply(H, r_out[fo] * c[fo], r_out[fo] * s_[fo])
        return np.column_stack([ui, vi]), np.column_stack([uo, vo])

    # ------------------------------------------------------------------ detection
    def detect(self, image: NDArray) -> list[Detection]:
        """Detect and decode coded targets.

        Parameters
        ----------
        image : ndarray, shape (H, W) or (H, W, 3), uint8

        Returns
        -------
        list of Detection
            ``family = "coded24"``, ``center`` the (bias-corrected) projected centre,
            ``corners`` the images of the target's bounding square (+-2 R), ``ellipse`` the
            outer edge of the black ring as ``(cx, cy, major, minor, angle_deg)``.
            Rejected candidates are kept in ``self.rejected`` with their reason.
        """
        gray = to_gray(image)
        self.rejected = []
        block = self._block(gray)
        offset = self.config.threshold_offset
        if offset <= 0:
            offset = _noise_offset(gray)
        found, blobs = self._detect_core(gray, block=block, offset=offset)
        if self.config.rescue_small:
            found += self._rescue(gray, found, blobs, block, offset)
        found.sort(key=lambda d: (d.id, float(d.center[0])))
        return found

    def _rescue(self, gray, found, blobs, block: int, offset: float) -> list[Detection]:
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
            if any(np.hypot(cx - d.center[0], cy - d.center[1]) < 0.6 * d.ellipse[2] / BLACK_R * 2 for d in found + out):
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
                dets, _ = self._detect_core(up, scale=f, block=(block * f) | 1, offset=max(8.0, offset / 1.5))
                if dets:
                    break
            for d in dets:
                # upsampled pixel u maps back to (u + 0.5) / f - 0.5 (pixel-centre convention)
                back = lambda p: (np.asarray(p, float) + 0.5) / f - 0.5 + np.array([x0, y0])  # noqa: E731
                e = d.ellipse
                ec = back([e[0], e[1]])
                det = Detection(d.family, d.id, back(d.corners), back(d.center), d.backend, d.decision_margin,
                                ellipse=(float(ec[0]), float(ec[1]), e[2] / f, e[3] / f, e[4]),
                                center_uncorrected=back(d.center_uncorrected), n_corrected=d.n_corrected,
                                n_erased=d.n_erased)
                if not any(np.linalg.norm(det.center - o.center) < 2.0 for o in found + out):
                    out.append(det)
        return out

    def _block(self, gray) -> int:
        h, w = gray.shape
        block = self.config.block_size or (2 * (min(h, w) // 16) + 1)
        return max(block | 1, 11)

    def _detect_core(self, gray, scale: int = 1, block: int | None = None, offset: float | None = None,
                     relative_darkness: float | None = None):
        """One pass: threshold, contours, candidates. Returns (detections, small dark blobs)."""
        cfg = self.config
        block = block or self._block(gray)
        # a light blur before thresholding keeps sensor noise from shattering the binary image
        # into thousands of specks (the sub-pixel edges below use the unblurred image)
        smooth = cv2.GaussianBlur(gray, (0, 0), cfg.pre_blur) if cfg.pre_blur > 0 else gray
        offset = cfg.threshold_offset if offset is None else offset
        if offset <= 0:
            offset = _noise_offset(smooth)
        # black: darker than the local mean by the offset AND by a fraction of it. The second
        # rule removes the halo of a mid-grey wall next to white paper, which falls below the
        # local mean and would shatter into thousands of noise contours; ink stays far below.
        mean = cv2.boxFilter(smooth, cv2.CV_16U, (block, block), normalize=True)
        g16 = smooth.astype(np.uint16)
        rel = cfg.relative_darkness if relative_darkness is None else relative_darkness
        black = (g16 + np.uint16(round(offset)) < mean) & (g16 * 100 < mean * np.uint16(round(100 * (1 - rel))))
        binary = black.astype(np.uint8) * 255
        contours, hier = cv2.findContours(binary, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
        if hier is None:
            return [], []
        hier = hier[0]
        img = gray.astype(np.float32)
        lengths = np.array([len(c) for c in contours])
        min_len = 2 * math.pi * cfg.min_hole_radius_px * 0.8 * scale
        # a hole (the ring's inner edge) inside a black component (two-level hierarchy: the
        # 3/4 disc is not tied to it, and is often lost in small blurred targets anyway, so the
        # template is verified on the grey values instead)
        cand = np.flatnonzero((hier[:, 3] >= 0) & (lengths >= min_len))
        found: list[Detection] = []
        taken: list[tuple[float, float, float]] = []  # (u, v, radius) of targets found so far
        # largest holes first: once a target is decoded, the specks inside its coding ring are skipped
        cand = cand[np.argsort(-lengths[cand], kind="stable")]
        for i in cand:
            u0, v0 = contours[i][0, 0]
            if any((u0 - tu) ** 2 + (v0 - tv) ** 2 < tr * tr for tu, tv, tr in taken):
                continue
            # cheap pre-filters: enough area, roughly compact (staircase-tolerant)
            area = cv2.contourArea(contours[i])
            if area < math.pi * cfg.min_hole_radius_px**2 or 4 * math.pi * area < 0.5 * lengths[i] ** 2 * 0.8:
                continue
            det = self._candidate(img, contours[i])
            if det is None:
                continue
            if any(np.linalg.norm(det.center - f.center) < 2.0 for f in found):
                continue
            found.append(det)
            # the black ring's outer edge is at 0.75 R: the target reaches 2 R (+ quiet zone)
            taken.append((float(det.center[0]), float(det.center[1]), 2.2 / BLACK_R * det.ellipse[2] / 2))
        if scale > 1 and not found:
            # rescue crop: the ring's hole may be broken into fragments (the disc merged with the
            # ring in places); the convex hull of the hole fragments near the crop centre follows
            # the hole's outer edge (0.5 R), so it stands in for the hole contour
            h_, w_ = gray.shape
            near = [i for i in np.flatnonzero(hier[:, 3] >= 0)
                    if lengths[i] >= 4 and np.hypot(*(contours[i][:, 0, :].mean(axis=0) - [w_ / 2, h_ / 2]))
                    < 0.25 * min(h_, w_)]
            if len(near) >= 2:
                parents = [hier[i, 3] for i in near]
                main = max(set(parents), key=parents.count)
                pts = np.vstack([contours[i].reshape(-1, 2) for i in near if hier[i, 3] == main])
                hull = cv2.convexHull(pts.astype(np.int32))
                if len(hull) >= 5:
                    dense = _densify(hull.reshape(-1, 2).astype(np.float64))
                    det = self._candidate(img, dense.reshape(-1, 1, 2).astype(np.int32))
                    if det is not None:
                        found.append(det)
        blobs = []
        if scale == 1 and cfg.rescue_small:
            # dark blobs the size of a small target (its black ring, disc and black sectors)
            # with a hole inside (fragments of the ring's hole): texture blotches rarely have one
            outer = np.flatnonzero((hier[:, 3] < 0) & (hier[:, 2] >= 0) & (lengths >= 24))
            for i in outer:
                x, y, bw, bh = cv2.boundingRect(contours[i])
                if 10 <= max(bw, bh) <= 60 and max(bw, bh) <= 4 * min(bw, bh) and \
                        not any((x + bw / 2 - tu) ** 2 + (y + bh / 2 - tv) ** 2 < tr * tr for tu, tv, tr in taken):
                    blobs.append((x, y, bw, bh))
        return found, blobs

    def _candidate(self, img, hole) -> Detection | None:
        cfg = self.config
        if len(hole) < 8:
            return None
        (cx, cy), (a, b), ang = cv2.fitEllipse(hole)
        if not (a > 0 and b > 0) or min(a, b) / 2 < cfg.min_hole_radius_px or max(a, b) / min(a, b) > 4.0:
            return None
        A0 = _affine_from_ellipse((cx, cy), (a, b), ang, WHITE1_R)
        if not self._template_ok(img, A0):
            return None
        # seed tests in the frame rectified by the hole's ellipse: circularity and Hu-moment match
        Ainv = np.linalg.inv(A0[:2, :2])
        q = (hole.reshape(-1, 2).astype(np.float64) - A0[:2, 2]) @ Ainv.T  # units of R; radius 0.5 ideally
        qs = ((np.roll(q, 1, axis=0) + q + np.roll(q, -1, axis=0)) / 3.0).astype(np.float32)  # damp the staircase
        area = abs(cv2.contourArea(qs))
        perim = cv2.arcLength(qs, True)
        e = 4 * math.pi * area / perim**2 if perim > 0 else 0.0
        # the seed's thresholds hold for contours of many pixels; a hole a few pixels across is a
        # coarse staircase even after rectification, so small ones get a wider tolerance (the
        # grey-level template check above and the decoder guard against false positives)
        small = min(a, b) / 2 < cfg.small_hole_radius_px
        lo, hi = (0.75, 1.25) if small else cfg.circularity
        if not (lo <= e <= hi):
            return None
        qc = np.round(q * 800 + 1000).astype(np.int32).reshape(-1, 1, 2)
        hu_max = 3 * cfg.max_hu_distance if small else cfg.max_hu_distance
        if cv2.matchShapes(qc, self._circle, cv2.CONTOURS_MATCH_I1, 0.0) > hu_max:
            return None
        # iteration 1: edges along rays of the affine frame; iteration 2 (oblique or large
        # targets only): along rays of the homography, perspective-correct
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
                H = _homography_from_conic(C_out, centre, BLACK_R)
            except np.linalg.LinAlgError:
                return None
            if not np.all(np.isfinite(H)):
                return None
        beta = self._baseline(img, H)
        if beta is None:
            return None
        H = H @ _rot(beta)
        ellipse_centre = np.array(e_out[0], float)
        bits, known = self._read_code(img, H)
        res = self.dictionary.decode(bits, known)
        if res.code_id is None:
            self.rejected.append((centre.copy(), res.reason))
            return None
        if res.shift:
            H = H @ _rot(res.shift * 2 * math.pi / N_SECTORS)
        sq = np.array([[-CODE_R, CODE_R], [CODE_R, CODE_R], [CODE_R, -CODE_R], [-CODE_R, -CODE_R]])
        cu, cv_ = _apply(H, sq[:, 0], sq[:, 1])
        center = centre if cfg.correct_bias else ellipse_centre
        return Detection(
            CODED_FAMILY, res.code_id, np.column_stack([cu, cv_]), np.asarray(center, float), "coded",
            float(N_SECTORS - res.errors - res.erasures),
            ellipse=(float(e_out[0][0]), float(e_out[0][1]), float(max(e_out[1])), float(min(e_out[1])),
                     float(e_out[2])),
            center_uncorrected=ellipse_centre, n_corrected=res.errors, n_erased=res.erasures,
        )

    def _template_ok(self, img, H) -> bool:
        """Grey-level check of the template: white ring, black ring, white ring, white quiet zone."""
        ang = np.arange(36) * (2 * np.pi / 36)
        radii = np.array([0.375, 0.625, 0.875, 2.25])
        x = radii[:, None] * np.cos(ang)[None, :]
        y = radii[:, None] * np.sin(ang)[None, :]
        u, v = _apply(H, x, y)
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
        u, v = _apply(H, x, y)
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
        l, c, r = score[k - 1], score[k], score[(k + 1) % 360]
        den = l - 2 * c + r
        off = 0.5 * (l - r) / den if den < 0 else 0.0
        return math.radians(k + off)

    @staticmethod
    def _radius_px(H) -> float:
        """Approximate image size of the template radius R (pixels), from the homography."""
        u, v = _apply(H, np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]))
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
            u, v = _apply(H, x, y)
            return self._sample(img, u.reshape(N_SECTORS, -1), v.reshape(N_SECTORS, -1)).astype(np.float64)

        code = samp(np.array([1.3, 1.5, 1.7]) * TEMPLATE_R)
        black = samp(np.array([0.6, 0.65]) * TEMPLATE_R)
        quiet = samp(np.array([2.15, 2.3, 2.45]) * TEMPLATE_R)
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
