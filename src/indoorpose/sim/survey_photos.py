"""Survey photo stations in a rectangular room: overview photos from near the middle (each sees a wall or
a corner with many markers) and closer photos along the walls, panned left and right."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from indoorpose.camera import Camera
from indoorpose.sim.render import look_at
from indoorpose.sitemap import SiteMap

__all__ = ["survey_camera", "survey_photo_poses", "project_detections"]


def survey_camera() -> Camera:
    """A 12 MP survey camera (4032 x 3024, f 3000 px, mild distortion), as a phone or compact camera."""
    return Camera(3000.0, 3000.0, 2015.5, 1511.5, (0.05, -0.1, 0.0, 0.0, 0.0), 4032, 3024)


def survey_photo_poses(extent: tuple[float, float], n_overview: int = 20, n_close: int = 40,
                       inset_m: float = 1.5, pan_rad: float = 1.1, height_m: float = 1.55, per_corner: int = 2
                       ) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """Camera poses ``(R world -> camera, centre)`` of a walk through the room.

    Parameters
    ----------
    extent : (float, float)
        Room size in x and y, metres (walls at 0 and at the extent).
    n_overview : int
        Photos from a circle of 1 m around the middle, looking outwards.
    n_close : int
        Photos from a loop ``inset_m`` from the walls, facing the nearest wall, panned by up to ``pan_rad``.
    per_corner : int
        Photos of each corner from about 4 m along the diagonal, aimed between its two walls (they tie
        adjacent walls together, which a wall with few markers needs).
    """
    W, H = extent
    out = []
    for k in range(n_overview):
        a = 2 * np.pi * k / max(n_overview, 1)
        S = np.array([W / 2 + np.cos(a), H / 2 + np.sin(a), height_m + 0.1 * np.sin(2 * a)])
        yaw = a + 0.35 * np.sin(3 * k)
        out.append((look_at(S, S + [np.cos(yaw), np.sin(yaw), 0.02]), S))
    a, b = W - 2 * inset_m, H - 2 * inset_m
    L = 2 * (a + b)
    for k in range(n_close):
        s = (k + 0.5) / n_close * L
        if s < a:
            p, nrm = (inset_m + s, inset_m), (0.0, -1.0)
        elif s < a + b:
            p, nrm = (W - inset_m, inset_m + s - a), (1.0, 0.0)
        elif s < 2 * a + b:
            p, nrm = (W - inset_m - (s - a - b), H - inset_m), (0.0, 1.0)
        else:
            p, nrm = (inset_m, H - inset_m - (s - 2 * a - b)), (-1.0, 0.0)
        yaw = np.arctan2(nrm[1], nrm[0]) + pan_rad * np.sin(2.4 * k)
        S = np.array([p[0], p[1], height_m - 0.05 + 0.2 * np.sin(1.7 * k)])
        out.append((look_at(S, S + [np.cos(yaw), np.sin(yaw), 0.05 * np.sin(1.3 * k)]), S))
    for cx, cy in ((0.0, 0.0), (W, 0.0), (W, H), (0.0, H)):
        c = np.array([cx, cy])
        d = np.array([W / 2, H / 2]) - c
        d /= np.linalg.norm(d)
        along = [np.array([np.sign(d[0]), 0.0]), np.array([0.0, np.sign(d[1])])]  # the two walls from the corner
        for j in range(per_corner):
            S2 = c + (3.8 + 0.4 * j) * d
            # look between the two walls, 1.2 m from the corner on each: both walls' markers in one photo
            u = sum((c + 1.2 * a - S2) / np.linalg.norm(c + 1.2 * a - S2) for a in along)
            yaw = np.arctan2(u[1], u[0]) + 0.08 * (j - (per_corner - 1) / 2)
            S = np.array([S2[0], S2[1], height_m + 0.1 * j])
            out.append((look_at(S, S + [np.cos(yaw), np.sin(yaw), 0.0]), S))
    return out


def project_detections(site: SiteMap, camera: Camera, poses, rng: np.random.Generator, noise_px: float = 1.0,
                       min_side_px: float = 15.0):
    """Detections made by projecting each marker's corners (plus Gaussian noise): the markers facing the
    camera, inside the field of view (before distortion, which folds far points back into the image), at
    least ``min_side_px`` wide. Fast stand-in for rendering and detecting."""
    from indoorpose.markers.apriltag import Detection

    lim = np.array([(camera.width - camera.cx) / camera.fx, (camera.height - camera.cy) / camera.fy])
    out = []
    for R, S in poses:
        ds = []
        for m in site:
            if m.normal @ (S - m.center) <= 0:
                continue
            Xc = (m.corners - S) @ R.T
            if np.any(Xc[:, 2] <= 0.1) or np.any(np.abs(Xc[:, :2] / Xc[:, 2:]) > lim):
                continue
            uv = camera.project(m.corners, R, S)
            if not np.all(np.isfinite(uv)) or np.any(uv < 5) or np.any(uv[:, 0] > camera.width - 5) \
                    or np.any(uv[:, 1] > camera.height - 5) or np.ptp(uv[:, 0]) < min_side_px:
                continue
            uv = uv + rng.normal(0.0, noise_px, uv.shape)
            ds.append(Detection(m.family, m.id, uv, uv.mean(axis=0), "projected"))
        out.append(ds)
    return out
