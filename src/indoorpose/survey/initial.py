"""Initial camera and marker poses by chaining pairwise relative poses outwards from the control markers.

Each observation gives the marker's pose in the camera frame, two-fold ambiguous (IPPE); a camera is
placed from the markers it sees that are already placed (the candidate - marker x IPPE solution - with the
lowest reprojection error over all of them, then refined by PnP on all their corners), and a marker from
the cameras that see it (the candidate with the lowest error over all of those cameras), which resolves the
ambiguity by consistency across views. Breadth first from the controls: a spanning tree of the view graph
that uses every link already placed.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from indoorpose.camera import Camera
from indoorpose.survey.graph import MarkerKey, Observation, square_corners

__all__ = ["ippe_candidates", "initialize"]

Pose = tuple[NDArray[np.float64], NDArray[np.float64]]  # (R, t)


def ippe_candidates(corners: NDArray[np.float64], size_m: float, camera: Camera) -> list[Pose]:
    """Both IPPE poses of a square marker in the camera frame (``X_c = R X_m + t``), best first."""
    obj = square_corners(size_m)
    n, rvecs, tvecs, errs = cv2.solvePnPGeneric(obj, np.asarray(corners, float).reshape(4, 1, 2), camera.K,
                                                camera.dist_coeffs, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    out = []
    for k in np.argsort(np.ravel(errs))[:n]:
        R, _ = cv2.Rodrigues(rvecs[k])
        out.append((R, tvecs[k].ravel()))
    return out


def _reproj_sq(camera: Camera, Rc, tc, Rm, cm, local, uv, cap_px: float = 20.0) -> float:
    """Capped squared reprojection error (px^2) of one marker in one camera."""
    Xw = local @ Rm.T + cm
    pix = camera.project_camera_points(Xw @ Rc.T + tc)
    if not np.all(np.isfinite(pix)):
        return 4 * cap_px ** 2
    return float(np.sum(np.minimum(np.sum((pix - uv) ** 2, axis=1), cap_px ** 2)))


def _refine_marker(camera: Camera, cameras: dict[int, Pose], seen: list[Observation], local, pose: Pose) -> Pose:
    """A marker's pose minimizing its corners' reprojection error in the given placed cameras."""
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    Rcs = np.array([cameras[p.image][0] for p in seen])
    tcs = np.array([cameras[p.image][1] for p in seen])
    uv = np.array([p.corners for p in seen])

    def f(x):
        Xw = local @ Rotation.from_rotvec(x[:3]).as_matrix().T + x[3:]
        Xc = np.einsum("nij,kj->nki", Rcs, Xw) + tcs[:, None, :]
        pix = camera.project_camera_points(Xc.reshape(-1, 3)).reshape(len(seen), 4, 2)
        r = (pix - uv).ravel()
        return np.where(np.isfinite(r), r, 1e3)

    x0 = np.r_[Rotation.from_matrix(pose[0]).as_rotvec(), pose[1]]
    sol = least_squares(f, x0, loss="huber", f_scale=3.0, max_nfev=50)
    return Rotation.from_rotvec(sol.x[:3]).as_matrix(), sol.x[3:]


def initialize(observations: list[Observation], sizes: dict[MarkerKey, float], camera: Camera,
               known: dict[MarkerKey, Pose], adjust=None) -> tuple[dict[int, Pose], dict[MarkerKey, Pose]]:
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
        ``adjust(cameras, markers) -> (cameras, markers)``: a bundle adjustment of what is placed so far,
        run whenever the number of placed cameras has grown by 30 % (as incremental structure from
        motion does), so that chaining errors do not pile up. None: chaining alone.

    Returns
    -------
    cameras : dict image -> (R, t)
        ``X_c = R X_w + t``.
    markers : dict key -> (R, c)
        ``X_w = R X_m + c``; the controls included.
    """
    by_image: dict[int, list[Observation]] = {}
    by_marker: dict[MarkerKey, list[Observation]] = {}
    for o in observations:
        by_image.setdefault(o.image, []).append(o)
        by_marker.setdefault(o.marker, []).append(o)
    cand = {(o.image, o.marker): ippe_candidates(o.corners, sizes[o.marker], camera) for o in observations}
    local = {k: square_corners(s) for k, s in sizes.items()}
    markers: dict[MarkerKey, Pose] = dict(known)
    cameras: dict[int, Pose] = {}
    K, dist = camera.K, camera.dist_coeffs
    next_adjust = 4
    # greedy, most constrained first (as incremental structure from motion): the camera that sees the most
    # placed markers, then every marker seen by placed cameras, most cameras first
    while True:
        open_imgs = [(sum(o.marker in markers for o in obs), img) for img, obs in by_image.items()
                     if img not in cameras]
        open_imgs = [x for x in open_imgs if x[0] > 0]
        if not open_imgs:
            break
        _, img = max(open_imgs)
        placed = [o for o in by_image[img] if o.marker in markers]
        best, best_e = None, np.inf
        for o in placed:
            Rm, cm = markers[o.marker]
            for Rmc, tmc in cand[(img, o.marker)]:
                # X_c = R_mc R_m^T (X_w - c_m) + t_mc
                Rc = Rmc @ Rm.T
                tc = tmc - Rc @ cm
                e = sum(_reproj_sq(camera, Rc, tc, *markers[p.marker], local[p.marker], p.corners) for p in placed)
                if e < best_e:
                    best, best_e = (Rc, tc), e
        Rc, tc = best
        if len(placed) > 1:  # refine on every placed marker's corners
            W = np.vstack([local[p.marker] @ markers[p.marker][0].T + markers[p.marker][1] for p in placed])
            U = np.vstack([p.corners for p in placed])
            ok, rv, tv = cv2.solvePnP(W, U, K, dist, cv2.Rodrigues(Rc)[0], tc.reshape(3, 1).copy(),
                                      useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE)
            if ok:
                Rc, tc = cv2.Rodrigues(rv)[0], tv.ravel()
        cameras[img] = (Rc, tc)
        # the markers this camera sees (new ones, and placed ones now seen once more): from every candidate of
        # every placed camera that sees them, the most consistent, refined on all of those cameras
        for o in by_image[img]:
            key = o.marker
            if key in known:
                continue
            seen = [p for p in by_marker[key] if p.image in cameras]
            best, best_e = markers.get(key), np.inf
            if best is not None:
                best_e = sum(_reproj_sq(camera, *cameras[q.image], *best, local[key], q.corners) for q in seen)
            for p in seen:
                Rcp, tcp = cameras[p.image]
                for Rmc, tmc in cand[(p.image, key)]:
                    # X_w = R_c^T (R_mc X_m + t_mc - t_c)
                    Rm = Rcp.T @ Rmc
                    cm = Rcp.T @ (tmc - tcp)
                    e = sum(_reproj_sq(camera, *cameras[q.image], Rm, cm, local[key], q.corners) for q in seen)
                    if e < best_e:
                        best, best_e = (Rm, cm), e
            markers[key] = _refine_marker(camera, cameras, seen, local[key], best) if len(seen) > 1 else best
        if adjust is not None and len(cameras) >= next_adjust:
            cameras, markers = adjust(cameras, markers)
            next_adjust = int(np.ceil(len(cameras) * 1.3)) + 1
    return cameras, markers

