"""A generated building for surveys at scale: a corridor with a room on each side every 5 m (a *bay*), markers on
every wall, a photo walk through the corridor, into each room through its door and around each room, and the walls
hiding what is behind them.

One bay holds 20 markers (2 on each corridor wall beside the doors, 8 in each room: 2 per wall, the door's wall
included) and 100 photos (20 along the corridor, 5 through each door, from the corridor and from the room, 35 in
each room, most of them from a corner at the opposite one), so ``n`` bays make ``100 n`` photos x
``20 n`` markers. The photos through a door see the markers beside it and, through it, the far wall: they tie
each room to the corridor, as a surveyor's photos through a doorway do.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from indoorpose.markers.families import family_size
from indoorpose.sim.render import look_at
from indoorpose.sitemap import Marker, SiteMap

__all__ = ["Building", "building", "visible_through_walls", "BAY_M", "CORRIDOR_M", "ROOM_DEPTH_M"]

#: length of a bay along the corridor, the width of its rooms, metres
BAY_M = 5.0
#: width of the corridor (y from 0 to this), metres
CORRIDOR_M = 2.4
#: depth of a room from the corridor wall to its back wall, metres
ROOM_DEPTH_M = 4.0
_DOOR = (2.0, 3.0)  # the door's span along the bay, metres from the bay's start


@dataclass(frozen=True)
class Building:
    """A generated building.

    Attributes
    ----------
    site : SiteMap
        Every marker (ids 0 ...), 0.15 m squares.
    walls : ndarray, shape (W, 2, 2)
        The walls as floor-plan segments ``(start xy, end xy)``, metres; doors are gaps between segments.
    poses : list of (R, S)
        The photos: ``R`` world -> camera (OpenCV), ``S`` the centre, metres.
    controls : list of int
        Ids of the markers taken as control: the two at each end of the corridor, and one corridor marker
        every other bay between (alternate walls).
    family : str
        Of every marker: ``apriltag_36h11``, or ``apriltag_36h10`` past its 587 ids.
    """

    site: SiteMap
    walls: NDArray[np.float64]
    poses: list[tuple[NDArray[np.float64], NDArray[np.float64]]]
    controls: list[int]
    family: str

    @property
    def control_site(self) -> SiteMap:
        """The control markers with their true poses."""
        return SiteMap([self.site.marker(self.family, i) for i in self.controls])


def _walls(n_bays: int) -> NDArray[np.float64]:
    """The floor plan: corridor walls with a door per room, the rooms' side and back walls, the corridor's ends."""
    L, C, D = BAY_M * n_bays, CORRIDOR_M, ROOM_DEPTH_M
    segs = [((0.0, 0.0), (0.0, C)), ((L, 0.0), (L, C)), ((0.0, -D), (L, -D)), ((0.0, C + D), (L, C + D))]
    for b in range(n_bays):
        x0 = BAY_M * b
        for y in (0.0, C):  # the corridor's walls, a door into each room
            segs += [((x0, y), (x0 + _DOOR[0], y)), ((x0 + _DOOR[1], y), (x0 + BAY_M, y))]
    for b in range(n_bays + 1):  # the walls between rooms
        x = BAY_M * b
        segs += [((x, -D), (x, 0.0)), ((x, C), (x, C + D))]
    return np.array(segs, float)


def _markers(n_bays: int, family: str) -> list[Marker]:
    """20 markers per bay: on the corridor's walls beside the doors, and 2 on each of a room's 4 walls."""
    C, D = CORRIDOR_M, ROOM_DEPTH_M
    out: list[Marker] = []

    def add(x: float, y: float, normal) -> None:
        k = len(out)
        z = 1.2 + 0.15 * ((k * 7) % 4)
        out.append(Marker.from_geometry(k, family, [x, y, z], 0.15, list(normal) + [0.0], [0, 0, 1]))

    for b in range(n_bays):
        x0 = BAY_M * b
        for dx in (1.4, 3.6):  # the corridor's walls, beside the doors
            add(x0 + dx, 0.0, (0, 1))
            add(x0 + dx, C, (0, -1))
        for y_door, y_back, inward in ((0.0, -D, -1.0), (C, C + D, 1.0)):  # the room south, then north
            mid = 0.5 * (y_door + y_back)
            for dx in (1.5, 3.5):
                add(x0 + dx, y_back, (0, -inward))  # the back wall, facing the door
            for dy in (-0.7, 0.7):
                add(x0, mid + dy, (1, 0))  # the side walls, facing in
                add(x0 + BAY_M, mid + dy, (-1, 0))
            for dx in (1.2, 3.8):
                add(x0 + dx, y_door, (0, inward))  # the door's wall, inside the room
    return out


def _corridor_photos(n_bays: int, per_bay: int = 20):
    """Along the corridor's centre line: at one wall, the other, then along the corridor, obliquely ahead or
    behind."""
    L, C = BAY_M * n_bays, CORRIDOR_M
    n = per_bay * n_bays
    out = []
    for k in range(n):
        x = 0.3 + (L - 0.6) * k / max(n - 1, 1)
        ahead = 1.0 if (k // 3) % 2 == 0 else -1.0
        S = np.array([x, C / 2 + 0.15 * np.sin(k), 1.5])
        if k % 3 == 2:
            target = np.array([x + 4.0 * ahead, C / 2, 1.35])
        else:
            target = np.array([x + 1.4 * ahead, 0.0 if k % 3 == 0 else C, 1.35])
        out.append((look_at(S, target), S))
    return out


def _door_photos(n_bays: int):
    """5 per door: 3 from the corridor's far side (the markers beside the door and, through it, the room's back
    wall), 2 from inside the room looking out (the room's markers beside the door and, through it, the far
    corridor wall)."""
    C, D = CORRIDOR_M, ROOM_DEPTH_M
    out = []
    for b in range(n_bays):
        xd = BAY_M * b + 0.5 * (_DOOR[0] + _DOOR[1])
        for y_door, y_back in ((0.0, -D), (C, C + D)):
            into = -1.0 if y_door == 0.0 else 1.0  # from the corridor into the room, along y
            y_from = y_door - into * (C - 0.3)
            for dx, z in ((-0.6, 1.45), (0.0, 1.55), (0.6, 1.5)):
                S = np.array([xd + dx, y_from, z])
                out.append((look_at(S, np.array([xd - 0.3 * dx, 0.5 * (y_door + y_back), 1.35])), S))
            for dx, z in ((-0.4, 1.5), (0.4, 1.6)):
                S = np.array([xd + dx, y_door + into * 2.0, z])
                out.append((look_at(S, np.array([xd, y_door - into * C, 1.35])), S))
    return out


def _room_photos(n_bays: int):
    """35 per room: 7 from near each corner, aimed at the opposite corner (two walls, 4 markers, in one photo, from
    4 directions: they tie the room's walls together), and 7 from the middle looking around."""
    C, D, W = CORRIDOR_M, ROOM_DEPTH_M, BAY_M
    out = []
    for b in range(n_bays):
        x0 = BAY_M * b
        for y0 in (-D, C):
            corners = np.array([[x0, y0], [x0 + W, y0], [x0 + W, y0 + D], [x0, y0 + D]])
            mid = corners.mean(axis=0)
            for k, c in enumerate(corners):
                opposite = corners[(k + 2) % 4]
                u = (mid - c) / np.linalg.norm(mid - c)
                for j in range(7):
                    inset = 0.6 + 0.15 * (j % 3)
                    yaw_off = np.deg2rad(-15.0 + 5.0 * j)
                    S2 = c + inset * np.sqrt(2) * u + 0.25 * (j - 3) * np.array([-u[1], u[0]])
                    d = opposite - S2
                    yaw = np.arctan2(d[1], d[0]) + yaw_off
                    S = np.array([S2[0], S2[1], 1.45 + 0.05 * (j % 4)])
                    out.append((look_at(S, S + [np.cos(yaw), np.sin(yaw), -0.05]), S))
            for j in range(7):
                yaw = 2 * np.pi * j / 7 + 0.3
                S = np.array([mid[0] - 0.4 * np.cos(yaw), mid[1] - 0.4 * np.sin(yaw), 1.5])
                out.append((look_at(S, S + [np.cos(yaw), np.sin(yaw), -0.05]), S))
    return out


def building(n_bays: int) -> Building:
    """A corridor of ``n_bays`` bays: ``100 n`` photos, ``20 n`` markers.

    Raises
    ------
    ValueError
        ``n_bays`` under 1.
    """
    if n_bays < 1:
        raise ValueError(f"a building needs at least 1 bay, got {n_bays}")
    family = "apriltag_36h11" if 20 * n_bays <= family_size("apriltag_36h11") else "apriltag_36h10"
    markers = _markers(n_bays, family)
    site = SiteMap(markers, name=f"building of {n_bays} bays")
    poses = _corridor_photos(n_bays) + _door_photos(n_bays) + _room_photos(n_bays)
    # the corridor's markers are 4 per bay (ids 20 b .. 20 b + 3): both ends, and one every other bay between
    ends = [0, 1, 20 * (n_bays - 1) + 2, 20 * (n_bays - 1) + 3]
    between = [20 * b + (b // 2) % 2 for b in range(2, n_bays - 1, 2)]
    return Building(site, _walls(n_bays), poses, sorted(set(ends + between)), family)


def visible_through_walls(walls: NDArray[np.float64], S: NDArray[np.float64], points: NDArray[np.float64],
                          ) -> NDArray[np.bool_]:
    """Whether each point is seen from ``S`` with no wall between, on the floor plan.

    Parameters
    ----------
    walls : ndarray, shape (W, 2, 2)
        Floor-plan segments, metres.
    S : ndarray, shape (2,) or (3,)
        The camera centre (x, y used).
    points : ndarray, shape (N, 2) or (N, 3)

    Returns
    -------
    ndarray of bool, shape (N,)
        False where the segment from ``S`` to the point crosses a wall strictly inside both (a point on a wall,
        as a marker is, is not hidden by its own wall).
    """
    p, q = np.asarray(S, float)[:2], np.asarray(points, float)[:, :2]
    a, b = walls[:, 0], walls[:, 1]  # (W, 2)
    d, e = q - p, b - a  # (N, 2), (W, 2)

    def cross(u, v):
        return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]

    den = cross(d[:, None, :], e[None, :, :])  # (N, W)
    ap = a[None, :, :] - p  # (1, W, 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        # p + s d = a + u e: s = (a - p) x e / (d x e), u = (a - p) x d / (d x e)
        s = cross(ap, e[None, :, :]) / den
        u = cross(ap, d[:, None, :]) / den
    eps = 1e-6
    hit = (np.abs(den) > 1e-12) & (s > eps) & (s < 1 - 1e-3) & (u >= 0) & (u <= 1)
    return ~np.any(hit, axis=1)
