"""Initial camera and marker poses by chaining pairwise relative poses outwards from the control markers.

Each observation gives the marker's pose in the camera frame, two-fold ambiguous (IPPE); a camera is
placed from the markers it sees that are already placed (the candidate - marker x IPPE solution - with the
lowest reprojection error over all of them, then refined by PnP on all their corners), and a marker from
the cameras that see it (the candidate with the lowest error over all of those cameras), which resolves the
ambiguity by consistency across views. The order is a spanning tree of the camera-marker graph grown from the
controls one edge at a time, the surest first (Prim's order; :meth:`_Chaining._readiness`): a planar view's one
decision that can go wrong is its IPPE branch, so the edges rank by how surely they settle it. Ranking by the
precision of the camera centre instead was measured and is worse (``docs/architecture.md``).
"""

from __future__ import annotations

import heapq
import math
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from indoorpose.camera import Camera
from indoorpose.geometry import rotation_exp, skew
from indoorpose.survey.graph import MarkerKey, Observation, PointObservation, square_corners

__all__ = ["ippe_candidates", "initialize", "resect", "marker_from_views", "triangulate_points"]

Pose = tuple[NDArray[np.float64], NDArray[np.float64]]  # (R, t)


def ippe_candidates(corners: NDArray[np.float64], size_m: float, camera: Camera,
                    with_errors: bool = False):
    """Both IPPE poses of a square marker in the camera frame (``X_c = R X_m + t``), best first.

    With ``with_errors`` also their RMS reprojection errors (px): the ratio of the second to the first
    says how decisive the view is (oblique views are; frontal views of small markers are not).
    """
    obj = square_corners(size_m)
    pts, K, dist = camera.opencv_inputs(corners)  # a fisheye lens: undistorted first
    n, rvecs, tvecs, errs = cv2.solvePnPGeneric(obj, pts.reshape(4, 1, 2), K, dist, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    out, e = [], []
    for k in np.argsort(np.nan_to_num(np.ravel(errs), nan=np.inf))[:n]:
        if not (np.all(np.isfinite(rvecs[k])) and np.all(np.isfinite(tvecs[k]))):
            continue  # IPPE is undefined for a square seen exactly face-on at the principal point
        R, _ = cv2.Rodrigues(rvecs[k])
        out.append((R, tvecs[k].ravel()))
        e.append(float(np.ravel(errs)[k]))
    if not out:  # that degenerate view has a single, well-defined pose: take it from SQPnP
        ok, rv, tv = cv2.solvePnP(obj, pts.reshape(4, 1, 2), K, dist, flags=cv2.SOLVEPNP_SQPNP)
        if ok and np.all(np.isfinite(rv)) and np.all(np.isfinite(tv)):
            out.append((cv2.Rodrigues(rv)[0], tv.ravel()))
            e.append(0.0)
    return (out, e) if with_errors else out


#: what a (camera, marker) pair that contradicts its observation costs on top of its capped error, px^2: more than
#: any sum of capped errors, so that the candidates compare by how many pairs they contradict first
GROSS_PX2 = 1e9
#: a placed marker is refined on all its views again when they have grown by this factor since its last refinement
#: (2, 3, 5, 8, 12, ... views); between those, a new view only challenges its pose (the other branch)
REFINE_GROWTH = 1.5


def _reproj_sq_pairs(camera: Camera, Rc, tc, Rm, cm, local, uv, cap_px: float = 20.0) -> NDArray[np.float64]:
    """Capped squared reprojection errors (px^2) of N (camera, marker) pairs, shape (N,): per corner the squared
    distance capped at ``cap_px^2``, summed over the 4 corners. A pair that contradicts its observation - a corner
    behind the camera, its projected centre farther than a quarter of the image's diagonal from where it was seen, or
    its side projected at under half or over twice the side seen - costs ``4 cap_px^2 + GROSS_PX2``: the cap forgives
    a marker placed a little wrong, not a pose under which an observed marker cannot be where it was seen (a
    candidate fitting one marker exactly and putting the others behind the camera scored better than one fitting all
    of them to 30 px; a camera 9 m off fitted two far markers' corners within the cap at a third of their size).

    ``Rc`` (N, 3, 3), ``tc`` (N, 3): world -> camera; ``Rm`` (N, 3, 3), ``cm`` (N, 3): marker -> world; ``local``
    (N, 4, 3) the marker's corners, metres; ``uv`` (N, 4, 2) the observed pixels. One projection of all 4N corners
    for all pairs: the placement scores every candidate against every view this way.
    """
    Xw = np.matmul(local, np.swapaxes(Rm, 1, 2)) + cm[:, None, :]
    Xc = np.matmul(Xw, np.swapaxes(Rc, 1, 2)) + tc[:, None, :]
    pix = camera.project_camera_points(Xc.reshape(-1, 3)).reshape(-1, 4, 2)
    d = (pix - uv) ** 2
    e = np.minimum(d[..., 0] + d[..., 1], cap_px ** 2)
    out = ((e[:, 0] + e[:, 1]) + e[:, 2]) + e[:, 3]  # the corners in order, as np.sum over 4 adds them
    width, height = camera.known_size()
    with np.errstate(invalid="ignore", divide="ignore"):
        far = np.linalg.norm(pix.mean(axis=1) - uv.mean(axis=1), axis=1) > 0.25 * np.hypot(width, height)
        # the marker's side in the image, projected over seen: a pose that puts it at twice or half the distance
        scale = _side_px(pix) / _side_px(uv)
        wrong_size = ~((scale > 0.5) & (scale < 2.0))
    gross = ~np.all(np.isfinite(pix), axis=(1, 2)) | far | wrong_size
    return np.where(gross, 4 * cap_px ** 2 + GROSS_PX2, out)


def _side_px(corners: NDArray[np.float64]) -> NDArray[np.float64]:
    """Mean side length (N,), pixels, of N quadrilaterals ``corners`` (N, 4, 2)."""
    return np.mean(np.linalg.norm(np.roll(corners, -1, axis=1) - corners, axis=2), axis=1)


def _grid_errors(camera: Camera, Rc, tc, Rm, cm, local, uv) -> NDArray[np.float64]:
    """Every candidate against every view: the summed capped errors (K,) of :func:`_reproj_sq_pairs` over the N
    views (:func:`_grid_pairs`)."""
    return _summed(_grid_pairs(camera, Rc, tc, Rm, cm, local, uv))


def _grid_pairs(camera: Camera, Rc, tc, Rm, cm, local, uv) -> NDArray[np.float64]:
    """Every candidate against every view: the capped errors (K, N) of :func:`_reproj_sq_pairs`. Each argument is
    broadcast to (K, N, ...): e.g. candidate cameras ``Rc`` (K, 1, 3, 3) against markers ``Rm`` (1, N, 3, 3), or
    candidate markers against cameras."""
    Rc, tc, Rm, cm, local, uv = (np.asarray(a, float) for a in (Rc, tc, Rm, cm, local, uv))
    K = max(a.shape[0] for a in (Rc, tc, Rm, cm, local, uv))
    N = max(a.shape[1] for a in (Rc, tc, Rm, cm, local, uv))

    def flat(a, tail):
        return np.broadcast_to(a, (K, N, *tail)).reshape(K * N, *tail)

    e = _reproj_sq_pairs(camera, flat(Rc, (3, 3)), flat(tc, (3,)), flat(Rm, (3, 3)), flat(cm, (3,)),
                         flat(local, (4, 3)), flat(uv, (4, 2)))
    return e.reshape(K, N)


def _summed(errors: NDArray[np.float64]) -> NDArray[np.float64]:
    """Row sums of (K, N) pair errors, the columns added in order (as ``sum`` over the views does)."""
    total = np.zeros(errors.shape[0])
    for j in range(errors.shape[1]):
        total = total + errors[:, j]
    return total


class _MarkerFit:
    """The reprojection residuals of one marker's corners in fixed cameras, and their derivatives.

    Parameters
    ----------
    camera : Camera
    cameras : list of (R, t)
        World -> camera of the n views, ``X_c = R X_w + t``.
    uv : ndarray, shape (n, 4, 2)
        The observed corners, px.
    local : ndarray, shape (4, 3)
        The marker's corners in its frame, metres.
    """

    def __init__(self, camera: Camera, cameras: list[Pose], uv, local) -> None:
        self.camera, self.local = camera, local
        self.Rcs = np.array([c[0] for c in cameras])  # (n, 3, 3)
        self.tcs = np.array([c[1] for c in cameras])
        self.uv = np.asarray(uv, float).reshape(-1, 2)
        self.Rn = np.repeat(self.Rcs, 4, axis=0)  # (4n, 3, 3), one per corner

    def residuals(self, R, c):
        """``(R L (4, 3), camera points (4n, 3), residuals (8n,) px)`` of the marker pose ``X_w = R X_m + c``;
        a corner behind a camera has residuals of 1000 px."""
        ML = self.local @ R.T
        Xc = (np.einsum("nij,kj->nki", self.Rcs, ML + c) + self.tcs[:, None, :]).reshape(-1, 3)
        r = (self.camera.project_camera_points(Xc) - self.uv).ravel()
        return ML, Xc, np.where(np.isfinite(r), r, 1e3)

    def jacobian(self, ML, Xc) -> NDArray[np.float64]:
        """Derivatives (8n, 6) of the residuals with respect to ``(d, dc)`` of the pose ``(exp(d) R, c + dc)`` at 0."""
        # X_c = R_c (exp(d) R L + c) + t_c: dX_c/dd = -R_c [R L]x, dX_c/dc = R_c
        Pj = self.camera.projection_jacobian(Xc)  # (4n, 2, 3)
        Pj = np.where(np.isfinite(Pj), Pj, 0.0)  # behind the camera the residual is a constant
        PR = Pj @ self.Rn
        n = len(self.Rcs)
        return np.concatenate([-PR @ np.tile(skew(ML), (n, 1, 1)), PR], axis=2).reshape(-1, 6)


def _huber(r: NDArray[np.float64], h: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The Huber loss of each residual and its IRLS weight: ``rho = r^2`` within ``h``, ``2 h |r| - h^2`` outside;
    ``w = rho'(r) / (2 r) = min(1, h / |r|)``."""
    a = np.abs(r)
    return np.where(a <= h, r * r, 2 * h * a - h * h), np.minimum(1.0, h / np.maximum(a, 1e-300))


def _refine_marker(camera: Camera, cameras: dict[int, Pose], seen: list[Observation], local, pose: Pose,
                   huber_px: float = 3.0, max_iterations: int = 30) -> Pose:
    """A marker's pose minimizing its corners' Huber reprojection error (per pixel coordinate) in placed cameras.

    Levenberg-Marquardt on the 6 parameters of :class:`_MarkerFit`, the Huber weights recomputed at each
    iteration (IRLS): the minimum SciPy's ``least_squares(loss="huber", f_scale=huber_px)`` finds (a test compares
    them), without its set-up, which cost 5 ms a call here; this runs once per marker per new view.
    """
    fit = _MarkerFit(camera, [cameras[p.image] for p in seen], [p.corners for p in seen], local)
    R, c = np.asarray(pose[0], float), np.asarray(pose[1], float)
    ML, Xc, r = fit.residuals(R, c)
    rho, w = _huber(r, huber_px)
    cost, lam = float(rho.sum()), 1e-3
    for _ in range(max_iterations):
        J = fit.jacobian(ML, Xc)
        Jw = J * w[:, None]
        H, g = Jw.T @ J, Jw.T @ r
        for _ in range(12):  # (J^T W J + lam diag(J^T W J)) delta = -J^T W r, lam raised until the cost drops
            delta = np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-12), -g)
            R_new, c_new = rotation_exp(delta[:3]) @ R, c + delta[3:]
            ML_new, Xc_new, r_new = fit.residuals(R_new, c_new)
            rho, w_new = _huber(r_new, huber_px)
            if float(rho.sum()) <= cost:
                break
            lam *= 10.0
        else:
            break  # no step lowers the cost: a minimum
        converged = cost - float(rho.sum()) <= 1e-10 * cost or np.linalg.norm(delta) <= 1e-10 * (1 + np.linalg.norm(c))
        R, c, ML, Xc, r, w, cost = R_new, c_new, ML_new, Xc_new, r_new, w_new, float(rho.sum())
        lam = max(lam / 10.0, 1e-9)
        if converged:
            break
    return R, c


def _refine_camera(camera: Camera, placed: list[Observation], markers: dict[MarkerKey, Pose], local,
                   start: Pose, ransac_px: float) -> Pose:
    """A camera's pose from all its placed markers' corners, robust to a badly placed marker.

    Two starts: ``start`` (the best single-marker IPPE candidate) refined by RANSAC-PnP, and a global one,
    SQPnP on all corners with RANSAC (needs no start: single-marker poses of small, far markers can all be
    degrees off, and a refinement from them then settles on one marker's corners), each polished on its inliers.
    The pose that fits all placed markers best (capped reprojection error) is kept, ``start`` included. (SQPnP on
    all the corners without RANSAC was tried as a third: it found mirrored poses on one wall's markers and broke
    the 1,000-photo corridor.)
    """
    W = np.vstack([local[p.marker] @ markers[p.marker][0].T + markers[p.marker][1] for p in placed])
    U, K, dist = camera.opencv_inputs(np.vstack([p.corners for p in placed]))  # a fisheye: undistorted first

    n = len(placed)
    Rm_placed = np.array([markers[p.marker][0] for p in placed])
    cm_placed = np.array([markers[p.marker][1] for p in placed])
    local_placed = np.array([local[p.marker] for p in placed])
    uv_placed = np.array([p.corners for p in placed], float)

    def fit(pose: Pose) -> float:
        """Summed capped squared reprojection error (px^2) of the placed markers in camera ``pose``."""
        e = _reproj_sq_pairs(camera, np.broadcast_to(pose[0], (n, 3, 3)), np.broadcast_to(pose[1], (n, 3)),
                             Rm_placed, cm_placed, local_placed, uv_placed)
        return float(_summed(e[None])[0])

    best, best_e = start, fit(start)
    tries: list[dict[str, Any]] = [
        dict(rvec=cv2.Rodrigues(start[0])[0], tvec=start[1].reshape(3, 1).copy(), useExtrinsicGuess=True,
             flags=cv2.SOLVEPNP_ITERATIVE),
        dict(flags=cv2.SOLVEPNP_SQPNP)]
    for kw in tries:
        try:
            ok, rv, tv, inl = cv2.solvePnPRansac(W, U, K, dist, reprojectionError=ransac_px, iterationsCount=200,
                                                 **kw)
        except cv2.error:
            continue
        if not (ok and inl is not None and len(inl) >= 4):
            continue
        ok, rv, tv = cv2.solvePnP(W[inl.ravel()], U[inl.ravel()], K, dist, rv, tv, useExtrinsicGuess=True,
                                  flags=cv2.SOLVEPNP_ITERATIVE)
        if ok and np.all(np.isfinite(rv)) and np.all(np.isfinite(tv)):
            pose = (np.asarray(cv2.Rodrigues(rv)[0], dtype=float), np.asarray(tv, dtype=float).ravel())
            e = fit(pose)
            if e < best_e:
                best, best_e = pose, e
    return best


def resect(observations: list[Observation], markers: dict[MarkerKey, Pose], sizes: dict[MarkerKey, float],
           camera: Camera) -> Pose | None:
    """One camera's pose from the placed markers it sees, from nothing: every IPPE candidate of every marker scored
    by the capped reprojection error over all of them, the best refined on all corners (RANSAC-PnP, as the chaining
    places a camera).

    Parameters
    ----------
    observations : list of Observation
        The camera's (one image); markers not in ``markers`` are ignored.
    markers : dict key -> (R, c)
        Marker -> world.
    sizes : dict
        Black-square side per marker, metres.
    camera : Camera

    Returns
    -------
    (R, t) or None
        World -> camera; None when it sees no placed marker.
    """
    placed = [o for o in observations if o.marker in markers]
    if not placed:
        return None
    local = {o.marker: square_corners(sizes[o.marker]) for o in placed}
    poses = []
    for o in placed:
        Rm, cm = markers[o.marker]
        for Rmc, tmc in ippe_candidates(o.corners, sizes[o.marker], camera):
            Rc = Rmc @ Rm.T  # X_c = R_mc R_m^T (X_w - c_m) + t_mc
            poses.append((Rc, tmc - Rc @ cm))
    if not poses:
        return None
    e = _grid_errors(camera, np.array([p[0] for p in poses])[:, None], np.array([p[1] for p in poses])[:, None],
                     np.array([markers[o.marker][0] for o in placed])[None],
                     np.array([markers[o.marker][1] for o in placed])[None],
                     np.array([local[o.marker] for o in placed])[None], np.array([o.corners for o in placed])[None])
    best = poses[int(np.argmin(e))]
    if len(placed) == 1:
        return best
    side = np.median([_Chaining.apparent(o) for o in placed])
    return _refine_camera(camera, placed, markers, local, best, max(4.0, 0.05 * side))


def marker_from_views(observations: list[Observation], cameras: dict[int, Pose], size_m: float,
                      camera: Camera) -> Pose | None:
    """One marker's pose from the placed cameras that see it, from nothing: every IPPE candidate of every view scored
    by the capped reprojection error over all the views, the best refined on all of them (as the chaining places a
    marker).

    Parameters
    ----------
    observations : list of Observation
        The marker's (one marker); images not in ``cameras`` are ignored.
    cameras : dict image -> (R, t)
        World -> camera.
    size_m : float
        The marker's black-square side, metres.
    camera : Camera

    Returns
    -------
    (R, c) or None
        Marker -> world; None when no placed camera sees it.
    """
    seen = [o for o in observations if o.image in cameras]
    if not seen:
        return None
    local = square_corners(size_m)
    cands = []
    for o in seen:
        Rc, tc = cameras[o.image]
        for Rmc, tmc in ippe_candidates(o.corners, size_m, camera):
            cands.append((Rc.T @ Rmc, Rc.T @ (tmc - tc)))  # X_w = R_c^T (R_mc X_m + t_mc - t_c)
    if not cands:
        return None
    e = _marker_grid(camera, cands, [cameras[o.image] for o in seen], local, [o.corners for o in seen])
    best = cands[int(np.argmin(e))]
    return _refine_marker(camera, cameras, seen, local, best) if len(seen) > 1 else best


def _marker_grid(camera: Camera, cands: list[Pose], views: list[Pose], local, uv) -> NDArray[np.float64]:
    """Summed capped errors (K,) of K candidate marker poses against the N cameras ``views`` that see it (corners
    ``uv`` (N, 4, 2), ``local`` (4, 3))."""
    return _grid_errors(camera, np.array([v[0] for v in views])[None], np.array([v[1] for v in views])[None],
                        np.array([c[0] for c in cands])[:, None], np.array([c[1] for c in cands])[:, None],
                        np.asarray(local)[None, None], np.array(uv, float)[None])


def initialize(observations: list[Observation], sizes: dict[MarkerKey, float], camera: Camera,
               known: dict[MarkerKey, Pose], adjust=None, decisive_ratio: float = 2.0, sigma_px: float = 1.0,
               forced_out: list[int] | None = None,
               adjust_growth: float = 1.1, adjust_window: int | None = None, parents_out: dict | None = None,
               ) -> tuple[dict[int, Pose], dict[MarkerKey, Pose]]:
    """Place cameras (world -> camera) and markers (marker -> world) reachable from ``known``.

    Parameters
    ----------
    observations : list of Observation
    sizes : dict
        Side of each marker's black square, metres.
    camera : Camera
    known : dict
        The control markers' poses ``(R marker -> world, centre)``.
    adjust : callable, optional
        ``adjust(cameras, markers, recent) -> (cameras, markers)``: a bundle adjustment of what is placed so far,
        run whenever the number of placed cameras has grown by ``adjust_growth`` (as incremental
        structure from motion does), so that chaining errors do not pile up; ``recent`` holds the cameras placed
        since the last call (a local adjustment frees those and holds the rest). None: chaining alone.
    decisive_ratio : float
        A view settles a marker's two-fold IPPE ambiguity when the other solution's RMS reprojection
        error is this many times the larger of the best solution's and ``sigma_px``.
    sigma_px : float
        Corner noise, pixels.
    forced_out : list, optional
        Receives the images placed on an ambiguous view (the best guess), in order: the decisions
        :func:`indoorpose.survey.repair.flip_branch` can try the other way.
    parents_out : dict, optional
        Receives the placement tree: ``("image", j) -> ("marker", key)`` the marker whose candidate placed camera
        ``j``, ``("marker", key) -> ("image", j)`` the camera whose candidate first placed the marker (the controls
        have none).
    adjust_window : int, optional
        At most this many cameras placed between two runs of ``adjust`` (None: no bound).
    adjust_growth : float
        Factor by which the placed cameras grow between two runs of ``adjust``. 1.1 rather than
        structure from motion's usual 1.3: a weakly linked wall joins through a few cameras, and the
        ones placed from its first, poorly fixed marker must be adjusted before more are chained on.

    Returns
    -------
    cameras : dict image -> (R, t)
        ``X_c = R X_w + t``.
    markers : dict key -> (R, c)
        ``X_w = R X_m + c``; the controls included.
    """
    chain = _Chaining(observations, sizes, camera, known, decisive_ratio, sigma_px)
    cameras, markers = chain.run(adjust, adjust_growth, adjust_window)
    if forced_out is not None:
        forced_out.extend(chain.forced)
    if parents_out is not None:
        parents_out.update(chain.parent)
    return cameras, markers


class _Chaining:
    """The state of :func:`initialize`: the observations by image and by marker, each view's IPPE candidates and how
    decisive it is, and what is placed so far.

    Greedy, most constrained first (as incremental structure from motion). A camera is placed with confidence when
    it sees two placed markers, or one in a decisive view (its IPPE ambiguity settled by the view itself), or shares a
    not yet placed marker with placed cameras; a marker once two placed cameras see it. Otherwise a marker from one
    camera's decisive view; only when nothing else can move on, an ambiguous camera or view (the best guess).
    """

    def __init__(self, observations, sizes, camera: Camera, known, decisive_ratio: float, sigma_px: float) -> None:
        self.observations = observations
        self.camera = camera
        self.known = known
        self.decisive_ratio = decisive_ratio
        self.by_image: dict[int, list[Observation]] = {}
        self.by_marker: dict[MarkerKey, list[Observation]] = {}
        for o in observations:
            self.by_image.setdefault(o.image, []).append(o)
            self.by_marker.setdefault(o.marker, []).append(o)
        self.cand, self.decisive = {}, {}
        for o in observations:
            poses, errs = ippe_candidates(o.corners, sizes[o.marker], camera, with_errors=True)
            self.cand[(o.image, o.marker)] = poses
            # how much worse the other solution fits, against the noise: large = the two-fold ambiguity is settled
            # by this view alone (two sub-noise fits settle nothing, whatever their ratio)
            self.decisive[(o.image, o.marker)] = errs[1] / max(errs[0], sigma_px) if len(errs) > 1 else np.inf
        self.local = {k: square_corners(s) for k, s in sizes.items()}
        self.markers: dict[MarkerKey, Pose] = dict(known)
        self.cameras: dict[int, Pose] = {}
        self.forced: list[int] = []  # cameras placed on an ambiguous view (the best guess), in order
        # what each camera and marker was placed from: ("image", j) -> ("marker", key), ("marker", key) -> ("image", j)
        self.parent: dict[tuple, tuple] = {}
        # kept as things are placed, so that a step looks only at what it can change (not at every image):
        # the images not placed that see a placed marker, and the observations of placed images' unplaced markers
        self.index = {id(o): i for i, o in enumerate(observations)}
        self.frontier: set[int] = {o.image for o in observations if o.marker in self.markers}
        self.single: dict[int, Observation] = {}
        self.refined_views: dict[MarkerKey, int] = {}  # each marker's views at its last refinement
        self.readiness: dict[int, tuple | None] = {}  # of frontier cameras, dropped when what it depends on changes
        # the frontier cameras whose readiness is to be computed again, and heaps of the frontier's readiness and of
        # the single views (the best on top; an entry no longer current is dropped when it comes to the top)
        self.stale: set[int] = set(self.frontier)
        self.ready_heap: list[tuple[tuple, int]] = []
        self.single_heap: list[tuple[float, float, int]] = []
        self.apparent_px = {id(o): self.apparent(o) for o in observations}

    @staticmethod
    def apparent(o: Observation) -> float:
        """Side of the marker in the image, pixels: the larger, the better its single-view pose."""
        return float(np.mean(np.linalg.norm(np.roll(o.corners, -1, axis=0) - o.corners, axis=1)))

    def marker_candidates(self, key: MarkerKey, among: set[int] | None = None) -> tuple[list[Pose], list[int]]:
        """The marker's pose from every IPPE candidate of every placed camera (in ``among``) that sees it, and the
        camera each comes from."""
        out, owners = [], []
        for p in self.by_marker[key]:
            if p.image in self.cameras and (among is None or p.image in among):
                Rcp, tcp = self.cameras[p.image]
                for Rmc, tmc in self.cand[(p.image, key)]:
                    # X_w = R_c^T (R_mc X_m + t_mc - t_c)
                    out.append((Rcp.T @ Rmc, Rcp.T @ (tmc - tcp)))
                    owners.append(p.image)
        return out, owners

    def _camera_candidates(self, img: int, placed: list[Observation]) -> list:
        """Every candidate pose of camera ``img`` from its placed markers, scored by :meth:`_camera_scores`: best
        first, as ``(error, index, pose, marker it comes from)``."""
        markers = self.markers
        poses, owners = [], []
        for o in placed:
            Rm, cm = markers[o.marker]
            for Rmc, tmc in self.cand[(img, o.marker)]:
                # X_c = R_mc R_m^T (X_w - c_m) + t_mc
                Rc = Rmc @ Rm.T
                poses.append((Rc, tmc - Rc @ cm))
                owners.append(o.marker)
        if not poses:
            return []
        e = self._camera_scores(img, placed, poses)
        scored = [(float(e[i]), i, poses[i], owners[i]) for i in range(len(poses))]
        scored.sort(key=lambda x: x[:2])
        return scored

    def _camera_scores(self, img: int, placed: list[Observation], poses: list[Pose]) -> NDArray[np.float64]:
        """Summed capped squared reprojection errors (px^2), shape (len(poses),), of camera ``img`` at each of
        ``poses`` over its placed markers and over the markers it shares with placed cameras that are not placed
        yet (each by its best candidate from those cameras), which settle a camera seen to one marker only."""
        camera, markers, local = self.camera, self.markers, self.local
        tentative = [(o, self.marker_candidates(o.marker)[0]) for o in self.by_image[img]
                     if o.marker not in markers and any(p.image in self.cameras for p in self.by_marker[o.marker])]
        Rcs, tcs = np.array([p[0] for p in poses]), np.array([p[1] for p in poses])

        def errors(views: list[tuple[Pose, NDArray, NDArray]]) -> NDArray[np.float64]:
            """(poses, views) errors of every pose against views ``(marker pose, local, uv)``."""
            return _grid_pairs(camera, Rcs[:, None], tcs[:, None], np.array([v[0][0] for v in views])[None],
                               np.array([v[0][1] for v in views])[None], np.array([v[1] for v in views])[None],
                               np.array([v[2] for v in views], float)[None])

        e = _summed(errors([(markers[p.marker], local[p.marker], p.corners) for p in placed])) if placed \
            else np.zeros(len(poses))
        for q, cs in tentative:  # each shared marker by its best candidate
            if cs:
                e = e + errors([(c, local[q.marker], q.corners) for c in cs]).min(axis=1)
        return e

    def place_camera(self, img: int, sure: bool = True) -> None:
        placed = [o for o in self.by_image[img] if o.marker in self.markers]
        scored = self._camera_candidates(img, placed)
        if not sure:
            self.forced.append(img)
        Rc, tc = scored[0][2]
        self.parent[("image", img)] = ("marker", scored[0][3])
        if len(placed) > 1:
            refined = _refine_camera(self.camera, placed, self.markers, self.local, (Rc, tc),
                                     max(4.0, 0.05 * np.median([self.apparent(p) for p in placed])))
            # kept only if it fits what scored the candidates as well: the placed markers alone (eight corners of
            # two small, far markers) can fit a pose metres off better than the right one
            if self._camera_scores(img, placed, [refined])[0] <= scored[0][0]:
                Rc, tc = refined
        self.cameras[img] = (Rc, tc)
        self.frontier.discard(img)
        for o in self.by_image[img]:
            if o.marker not in self.markers:
                i = self.index[id(o)]
                self.single[i] = o
                # the most decisive, largest single view on top (the first such in input order)
                heapq.heappush(self.single_heap, (-self.decisive[(o.image, o.marker)], -self.apparent_px[id(o)], i))
                for p in self.by_marker[o.marker]:  # their "shares a marker with a placed camera" may change
                    self._forget(p.image)

    def place_marker(self, key: MarkerKey, new: int | None = None) -> None:
        """Place marker ``key`` from the placed cameras that see it, or check it against camera ``new``'s view.

        Placed the first time from every IPPE candidate of every placed camera that sees it: the most consistent
        over all of them, refined on all of them: placed once. After that a new view ``new`` only challenges the
        pose: every placed camera's candidates are scored against every view beside the current pose, and when one
        of them fits better (the other IPPE branch) the marker is placed again from it. It is refined on all its
        views when it is placed again or its views have grown by ``REFINE_GROWTH`` since the last refinement;
        otherwise the chaining's adjustments move it. (Only the new view's candidates challenging took the room
        test with refined intrinsics to a worse minimum, 10.6 mm against 6.6; refining at every new view costs a
        fifth more on the building of ``benchmarks/survey_scale.py``; never refining after the first placement
        left gross errors behind at 5,000 photos that the adjustment then had to repair, 2x slower in all.)
        """
        camera, cameras, local = self.camera, self.cameras, self.local
        seen = self._marker_views(key, new)
        if not seen:
            return
        challenge = key in self.markers and new is not None
        best, owner, moved, best_e = self._best_candidate(key, seen)
        if best is None:  # no pose to start from: the marker stays unplaced
            return
        first = key not in self.markers
        if first:
            self.parent[("marker", key)] = ("image", owner)
        grown = len(seen) >= REFINE_GROWTH * self.refined_views.get(key, 0)
        if len(seen) > 1 and (not challenge or moved or grown):
            refined = _refine_marker(camera, cameras, seen, local[key], best)
            self.refined_views[key] = len(seen)
            # kept only if it fits the views as well by the capped score: two views that disagree (a camera placed
            # a metre off) are fitted best by a marker far beyond both, where their rays meet
            if _marker_grid(camera, [refined], [cameras[q.image] for q in seen], local[key],
                            [q.corners for q in seen])[0] <= best_e:
                best = refined
        self.markers[key] = best
        if first:
            self._placed_marker(key)

    def _marker_views(self, key: MarkerKey, new: int | None) -> list[Observation]:
        """The views of ``key`` that place or challenge it (empty: nothing to do): the placed cameras' views, the
        guessed cameras' left out when two sure ones see it; empty when the challenging camera ``new`` is not among
        them (a guessed camera does not move a marker sure ones fix)."""
        seen = [p for p in self.by_marker[key] if p.image in self.cameras]
        sure_seen = [p for p in seen if p.image not in self.forced]
        if len(sure_seen) >= 2:  # a camera placed on a guess does not move a marker that sure ones fix
            seen = sure_seen
        if key in self.markers and new is not None and new not in {p.image for p in seen}:
            return []
        return seen

    def _best_candidate(self, key: MarkerKey, seen: list[Observation]) -> tuple[Pose | None, int, bool, float]:
        """``(pose, camera it comes from (-1: the current pose), moved, its capped score)``: the current pose of
        ``key`` (if placed) against every placed camera's candidates, each scored over every view in ``seen``; the
        first candidate strictly better than the current pose wins."""
        best = self.markers.get(key)
        from_cams, owners = self.marker_candidates(key, {p.image for p in seen})
        cands = ([best] if best is not None else []) + from_cams
        owners = ([-1] if best is not None else []) + owners
        if not cands:
            return best, -1, False, math.inf
        # every candidate against every view at once: (candidates, views) capped squared errors
        e = _marker_grid(self.camera, cands, [self.cameras[q.image] for q in seen], self.local[key],
                         [q.corners for q in seen])
        i = int(np.argmin(e))
        if best is None or (i > 0 and e[i] < e[0]):
            return cands[i], owners[i], True, float(e[i])
        return best, -1, False, float(e[0])

    def _placed_marker(self, key: MarkerKey) -> None:
        """Bookkeeping of a marker placed the first time: its single views are no longer needed, and the cameras
        that see it join the frontier (their readiness to be computed again)."""
        for p in self.by_marker[key]:
            self.single.pop(self.index[id(p)], None)
            self._forget(p.image)
            if p.image not in self.cameras:
                self.frontier.add(p.image)

    def shared(self, img: int) -> bool:
        return any(o.marker not in self.markers and any(p.image in self.cameras for p in self.by_marker[o.marker])
                   for o in self.by_image[img])

    def _readiness(self, img: int) -> tuple | None:
        """``(sure, leads on, placed markers seen, decisiveness, image)`` of a frontier camera (None: nothing placed
        that it sees)."""
        obs = self.by_image[img]
        placed = [o for o in obs if o.marker in self.markers]
        if not placed:
            return None
        d = max(self.decisive[(img, o.marker)] for o in placed)
        sure = len(placed) >= 2 or d >= self.decisive_ratio or self.shared(img)
        # a guess is only worth making where it leads on: a camera that sees no unplaced marker
        # (a leaf) waits until everything else is placed
        leads = any(o.marker not in self.markers for o in obs)
        return (sure, sure or leads, len(placed), d, img)

    def _forget(self, img: int) -> None:
        """Camera ``img``'s readiness is to be computed again (a marker it sees was placed or gained a camera)."""
        self.readiness.pop(img, None)
        self.stale.add(img)

    def _best_ready(self) -> tuple | None:
        """The frontier camera to place next: the largest :meth:`_readiness` (None: none can be placed). Each camera's
        is kept until what it depends on changes, and the best comes from a heap, so a step costs what it changed,
        not the size of the frontier."""
        for img in self.stale & self.frontier:
            r = self.readiness[img] = self._readiness(img)
            if r is not None:
                heapq.heappush(self.ready_heap, (_negated(r), img))
        self.stale.clear()
        while self.ready_heap:
            key, img = self.ready_heap[0]
            r = self.readiness.get(img) if img in self.frontier else None
            if r is not None and _negated(r) == key:
                return r
            heapq.heappop(self.ready_heap)  # placed, or its readiness changed since
        return None

    def _best_single(self) -> Observation | None:
        """The most decisive, largest single view of a marker not placed (the first such in input order)."""
        while self.single_heap and self.single_heap[0][2] not in self.single:
            heapq.heappop(self.single_heap)
        return self.single[self.single_heap[0][2]] if self.single_heap else None

    def run(self, adjust, adjust_growth: float, adjust_window: int | None = None):
        """Place everything reachable; ``adjust`` (or None) runs as the placed cameras grow by ``adjust_growth``, or
        by ``adjust_window`` cameras when that is fewer."""
        next_adjust = 4
        recent: set[int] = set()
        while True:
            ready = self._best_ready()
            best_single = self._best_single()
            if ready is not None and (ready[0] or best_single is None
                                      or self.decisive[(best_single.image, best_single.marker)] < self.decisive_ratio):
                sure, _, _, _, img = ready
                self.place_camera(img, sure)
                recent.add(img)
                for o in self.by_image[img]:
                    # each new view places its markers not yet placed, and challenges the others' poses
                    if o.marker not in self.known and sum(p.image in self.cameras
                                                          for p in self.by_marker[o.marker]) >= 2:
                        self.place_marker(o.marker, new=img)
                if adjust is not None and len(self.cameras) >= next_adjust:
                    # the cameras placed on a guess stay out (leaves: the final adjustment settles them)
                    sure_cams = {j: v for j, v in self.cameras.items() if j not in self.forced}
                    adj_c, self.markers = adjust(sure_cams, self.markers, recent & sure_cams.keys())
                    self.cameras = {**self.cameras, **adj_c}
                    recent = set()
                    next_adjust = int(np.ceil(len(self.cameras) * adjust_growth)) + 1
                    if adjust_window is not None:
                        next_adjust = min(next_adjust, len(self.cameras) + adjust_window)
                continue
            if best_single is None:
                break
            self.place_marker(best_single.marker)
        return self.cameras, self.markers


def _negated(r: tuple) -> tuple:
    """A readiness tuple ``(sure, leads on, placed seen, decisiveness, image)`` negated, so that a min-heap gives the
    largest first (as ``max`` over the tuples would)."""
    return tuple(-float(v) for v in r)


def triangulate_points(points: list[PointObservation], cameras: dict[int, Pose], camera: Camera,
                       min_angle_deg: float = 2.0) -> tuple[dict[MarkerKey, NDArray[np.float64]], dict[MarkerKey, str]]:
    """Coded-target centres from the placed cameras that see them (linear multi-view triangulation).

    Each observation's ray ``X = C + s d`` (``d`` from the undistorted pixel); the point minimizing
    the summed squared distances to the rays solves ``sum(I - d d^T) X = sum(I - d d^T) C``.

    Parameters
    ----------
    points : list of PointObservation
    cameras : dict image -> (R, t)
        World -> camera, ``X_c = R X_w + t``.
    camera : Camera
    min_angle_deg : float
        The widest angle between two rays to a target must reach this, or the depth is not fixed.

    Returns
    -------
    centres : dict key -> ndarray (3,)
        World, metres.
    failed : dict key -> str
        Targets not triangulated, with the reason.
    """
    by_key: dict[MarkerKey, list[PointObservation]] = {}
    for p in points:
        if p.image in cameras:
            by_key.setdefault(p.marker, []).append(p)
    for p in points:
        by_key.setdefault(p.marker, [])
    out, failed = {}, {}
    for key, seen in by_key.items():
        if len(seen) < 2:
            failed[key] = f"seen in {len(seen)} placed image(s); a centre needs two"
            continue
        xn = camera.undistort_points(np.array([p.uv for p in seen], float), normalized=True)
        Rs = np.array([cameras[p.image][0] for p in seen])
        C = np.array([-cameras[p.image][0].T @ cameras[p.image][1] for p in seen])
        d = np.einsum("nji,nj->ni", Rs, np.column_stack([xn, np.ones(len(xn))]))  # R^T [x, y, 1]
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        cosines = np.clip(d @ d.T, -1.0, 1.0)
        if np.degrees(np.arccos(cosines.min())) < min_angle_deg:
            failed[key] = f"rays from {len(seen)} images within {min_angle_deg:g} deg: depth not fixed"
            continue
        P = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
        X = np.linalg.solve(P.sum(axis=0), np.einsum("nij,nj->i", P, C))
        if np.any(np.einsum("ni,ni->n", X - C, d) <= 0):
            failed[key] = "triangulated behind a camera that sees it"
            continue
        out[key] = X
    return out, failed
