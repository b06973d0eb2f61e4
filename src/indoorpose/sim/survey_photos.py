"""Survey photo stations in a rectangular room: overview photos from near the middle (each sees a wall or
a corner with many markers), closer photos along the walls, panned left and right, and corner photos
that tie adjacent walls together (planned around the markers when the site is given)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from indoorpose.camera import Camera
from indoorpose.sim.render import look_at
from indoorpose.sitemap import SiteMap

__all__ = ["survey_camera", "survey_photo_poses", "project_detections", "CONTROL_IDS", "FAMILY"]

#: the BC129 tags whose poses a survey of the room takes as control (``simulate photos``, ``survey-bc129``)
CONTROL_IDS = (122, 44, 80)
#: the family of BC129's tags
FAMILY = "apriltag_36h11"


def survey_camera() -> Camera:
    """A 12 MP survey camera (4032 x 3024, f 3000 px, mild distortion), as a phone or compact camera."""
    return Camera(3000.0, 3000.0, 2015.5, 1511.5, (0.05, -0.1, 0.0, 0.0, 0.0), 4032, 3024)


def survey_photo_poses(extent: tuple[float, float], n_overview: int = 20, n_close: int = 40,
                       inset_m: float = 1.5, pan_rad: float = 1.1, height_m: float = 1.55, per_corner: int = 2,
                       site: SiteMap | None = None, camera: Camera | None = None, link_markers: int = 3,
                       corner_spread_deg: float = 25.0) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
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
        Photos of each corner, aimed between its two walls (they tie adjacent walls together, which a
        wall with few markers needs): aimed to take in the ``link_markers`` markers nearest to the
        corner on each wall (without ``site``: the points 1.2 m from the corner), from as close as
        keeps them within 70 % of the field of view (often from across the room: many markers on two
        walls in one photo fix the link), the photos spread over +-``corner_spread_deg`` about the
        diagonal (converging rays fix the link's depth).
    site : SiteMap, optional
        The markers (a surveyor plans the photos around them).
    camera : Camera, optional
        For the field of view (default :func:`survey_camera`).
    link_markers : int
        Markers per wall that a corner photo takes in (with ``site``).
    corner_spread_deg : float
        Half-range of the corner photos' directions about the corner's diagonal.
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
    return out + _link_photos(extent, site, camera or survey_camera(), per_corner, link_markers, corner_spread_deg,
                              height_m)


def _nearest_on_wall(site: SiteMap | None, corner, along, inward, k: int = 1,
                     default_m: float = 1.2) -> NDArray[np.float64]:
    """The point (x, y) on the wall through ``corner`` along ``along`` (markers facing ``inward``) that the
    ``k`` markers nearest to the corner reach (fewer if the wall has fewer); ``default_m`` along the wall
    when it has none."""
    d = sorted(float((m.center[:2] - corner) @ along) for m in (site or [])
               if m.normal[:2] @ inward >= 0.9 and abs((m.center[:2] - corner) @ inward) <= 0.1)
    d = [x for x in d if x > 0]
    return corner + (d[min(k, len(d)) - 1] if d else default_m) * along


def _aimed(S: NDArray[np.float64], targets, z: float):
    """Pose at ``S`` looking at the bisector of the bearings to ``targets`` (x, y), at height ``z``."""
    b = sum(np.exp(1j * np.arctan2(t[1] - S[1], t[0] - S[0])) for t in targets)
    yaw = float(np.angle(b))
    return look_at(S, S + [np.cos(yaw), np.sin(yaw), z - S[2]]), S


def _link_photos(extent, site: SiteMap | None, camera: Camera, per_corner: int, k: int, spread_deg: float,
                 height_m: float):
    """Corner photos aimed to take in the ``k`` markers nearest the corner on both walls (1.2 m without a site)."""
    W, H = extent
    hfov = 2 * np.arctan(camera.known_size()[0] / 2 / camera.fx)
    out = []
    for cx, cy in ((0.0, 0.0), (W, 0.0), (W, H), (0.0, H)):
        c = np.array([cx, cy])
        a1 = np.array([1.0 if cx == 0 else -1.0, 0.0])  # along the wall y = cy, into the room
        a2 = np.array([0.0, 1.0 if cy == 0 else -1.0])  # along the wall x = cx
        P1, P2 = _nearest_on_wall(site, c, a1, a2, k), _nearest_on_wall(site, c, a2, a1, k)
        base = np.arctan2(*(a1 + a2)[::-1])
        for j in range(per_corner):
            off = np.deg2rad(spread_deg) * (2 * j / (per_corner - 1) - 1) if per_corner > 1 else 0.0
            d = np.array([np.cos(base + off), np.sin(base + off)])
            S2 = c + 2.5 * d
            # back off along the direction until both targets fit in 70 % of the view (or the room ends)
            for D in np.arange(2.5, np.hypot(W, H), 0.25):
                trial = c + D * d
                if not (0.8 < trial[0] < W - 0.8 and 0.8 < trial[1] < H - 0.8):
                    break
                S2 = trial
                u1, u2 = P1 - S2, P2 - S2
                if np.arccos(np.clip(u1 @ u2 / np.linalg.norm(u1) / np.linalg.norm(u2), -1, 1)) <= 0.7 * hfov:
                    break
            S = np.array([S2[0], S2[1], height_m + 0.1 * (j % 2)])
            out.append(_aimed(S, (P1, P2), height_m - 0.1))
    return out


def project_detections(site: SiteMap, camera: Camera, poses, rng: np.random.Generator, noise_px: float = 1.0,
                       min_side_px: float = 15.0, walls: NDArray[np.float64] | None = None):
    """Detections made by projecting each marker's corners (plus Gaussian noise): the markers facing the
    camera, inside the field of view (before distortion, which folds far points back into the image), at
    least ``min_side_px`` wide, and with ``walls`` (floor-plan segments (W, 2, 2), metres) not hidden behind
    one. Fast stand-in for rendering and detecting."""
    from indoorpose.markers.detector import Detection
    from indoorpose.sim.building import visible_through_walls

    width, height = camera.known_size()
    lim = np.array([(width - camera.cx) / camera.fx, (height - camera.cy) / camera.fy])
    markers = list(site)
    centres = np.array([m.center for m in markers], float).reshape(-1, 3)
    normals = np.array([m.normal for m in markers], float).reshape(-1, 3)
    corners = np.array([m.corners for m in markers], float).reshape(-1, 4, 3)
    out = []
    for R, S in poses:  # every marker at once, then the few in view one by one (in the map's order, as the noise)
        Xc = (corners - S) @ np.asarray(R).T  # (M, 4, 3)
        with np.errstate(divide="ignore", invalid="ignore"):
            in_view = (np.einsum("mi,mi->m", normals, S - centres) > 0) & np.all(Xc[..., 2] > 0.1, axis=1) \
                & np.all(np.abs(Xc[..., :2] / Xc[..., 2:]) <= lim, axis=(1, 2))
        ds = []
        for k in np.flatnonzero(in_view):
            m = markers[k]
            uv = camera.project(m.corners, R, S)
            if not np.all(np.isfinite(uv)) or np.any(uv < 5) or np.any(uv[:, 0] > width - 5) \
                    or np.any(uv[:, 1] > height - 5) or np.ptp(uv[:, 0]) < min_side_px:
                continue
            if walls is not None and not np.all(visible_through_walls(walls, S, m.corners)):
                continue
            uv = uv + rng.normal(0.0, noise_px, uv.shape)
            ds.append(Detection(m.family, m.id, uv, uv.mean(axis=0), "projected"))
        out.append(ds)
    return out
