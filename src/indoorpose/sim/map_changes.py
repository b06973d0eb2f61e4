"""A site as found some time after its survey: markers moved, removed and added, and a map with survey noise, for
the map check's tests, benchmark and demo; and a second room (a lab) unlike BC129.

The truth of every change is kept (:class:`SiteChanges`), so that what ``indoorpose map check`` reports can be
scored against it.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field

import numpy as np

from indoorpose.sitemap import Marker, SiteMap

__all__ = ["SiteChanges", "change_site", "survey_noise", "lab_site", "lab_room", "LAB_EXTENT_M", "DEFAULT_MOVES",
           "well_seen"]

#: (centre move m, turn deg) of the moved markers: the issue's 2, 4, 8 and 15 cm, the last also turned 10 deg
DEFAULT_MOVES: tuple[tuple[float, float], ...] = ((0.02, 0.0), (0.04, 0.0), (0.08, 0.0), (0.15, 10.0))
LAB_EXTENT_M = (6.0, 8.5)


@dataclass
class SiteChanges:
    """What changed between the survey and the day of the run.

    Attributes
    ----------
    world : SiteMap
        The markers as they are now (what a renderer draws).
    moved : dict
        ``(family, id) -> Marker`` now, for the markers moved (their map entry holds the surveyed pose).
    removed : list of (family, id)
    added : dict
        ``(family, id) -> Marker`` of markers put up after the survey (not in the map).
    """

    world: SiteMap
    moved: dict = field(default_factory=dict)
    removed: list = field(default_factory=list)
    added: dict = field(default_factory=dict)


def change_site(site: SiteMap, rng: np.random.Generator, moves=DEFAULT_MOVES, n_removed: int = 2, n_added: int = 3,
                candidates=None, first_new_id: int = 200) -> SiteChanges:
    """Move, remove and add markers of ``site``, chosen with ``rng``.

    A moved marker slides along its wall (a direction in its plane, clear of the other markers) by the move's length
    and turns about its normal by the move's angle; an added marker (same family and size as its neighbour) hangs beside
    an existing one,
    clear of every other.

    Parameters
    ----------
    site : SiteMap
        The surveyed markers.
    rng : numpy.random.Generator
    moves : sequence of (float, float)
        Metres and degrees, one per moved marker.
    n_removed, n_added : int
    candidates : sequence of (family, id), optional
        The markers that may be moved or removed, and beside which new ones are put up (default: all).
    first_new_id : int
        The added markers' ids count up from here (skipping ids in use).
    """
    markers = list(site)
    pool = [m for m in markers if candidates is None or m.key in set(candidates)]
    pick = rng.choice(len(pool), size=len(moves) + n_removed, replace=False)
    chosen = [pool[i] for i in pick]
    moved, removed, now = {}, [], {m.key: m for m in markers}
    for mk, (dist, turn) in zip(chosen, moves):
        others = [o.center for o in now.values() if o.key != mk.key]
        for _try in range(100):  # a direction along the wall that keeps it clear of every other marker
            a = rng.uniform(0, 2 * np.pi)
            shift = dist * (math.cos(a) * mk.right + math.sin(a) * mk.up)
            if all(np.linalg.norm(mk.center + shift - o) > 1.5 * mk.size for o in others):
                break
        t = math.radians(turn)
        up = math.cos(t) * mk.up + math.sin(t) * mk.right
        new = Marker.from_geometry(mk.id, mk.family, mk.center + shift, mk.size, mk.normal, up)
        moved[mk.key] = now[mk.key] = new
    for mk in chosen[len(moves):]:
        removed.append(mk.key)
        del now[mk.key]
    added: dict = {}
    used_ids = {m.id for m in markers}
    next_id = first_new_id
    for _ in range(n_added):
        for _try in range(200):
            base = pool[int(rng.integers(len(pool)))]
            off = rng.choice([-1.0, 1.0]) * rng.uniform(0.3, 0.6) * base.right + rng.uniform(-0.3, 0.3) * base.up
            c = base.center + off
            clear = all(np.linalg.norm(c - o.center) > 1.6 * max(o.size, base.size) for o in now.values())
            if clear and 0.3 < c[2] < 2.6:
                break
        while next_id in used_ids:
            next_id += 1
        new = Marker.from_geometry(next_id, base.family, c, base.size, base.normal, base.up)
        used_ids.add(next_id)
        added[new.key] = now[new.key] = new
    return SiteChanges(SiteMap(list(now.values()), name=site.name + " (as found)"), moved, removed, added)


def survey_noise(site: SiteMap, sigma_m: float, seed: int) -> SiteMap:
    """The map as a survey gives it: each marker's four corners measured with ``sigma_m`` per axis, the marker stored
    as the square of its printed size fitted to them (centre, facing and up from the measured corners).

    Each marker's noise is drawn from its own generator (``seed``, its family and id), so that a marker present in
    two versions of a site (before and after changes) carries the same survey error in both.
    """
    out = []
    for mk in site:
        rng = np.random.default_rng([seed, zlib.crc32(mk.family.encode()), mk.id])
        measured = Marker.from_corners(mk.id, mk.family, mk.corners + rng.normal(0.0, sigma_m, (4, 3)))
        out.append(Marker.from_geometry(mk.id, mk.family, measured.center, mk.size, measured.normal, measured.up))
    return SiteMap(out, name=site.name + f" (surveyed, {1000 * sigma_m:g} mm)")


def lab_site(size: float = 0.15, family: str = "apriltag_36h11") -> SiteMap:
    """A second room, a 6 x 8.5 m lab: 38 tags (ids 0-37) on its four walls, alternately at 1.25 and 1.85 m, about
    0.75 m apart."""
    xmax, ymax = LAB_EXTENT_M
    markers, i = [], 0
    walls = (
        (np.array([0.0, 1.0, 0.0]), [1.0, 0.0, 0.0], lambda s: (0.0, s), ymax),
        (np.array([1.0, 0.0, 0.0]), [0.0, -1.0, 0.0], lambda s: (s, ymax), xmax),
        (np.array([0.0, -1.0, 0.0]), [-1.0, 0.0, 0.0], lambda s: (xmax, ymax - s), ymax),
        (np.array([-1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], lambda s: (xmax - s, 0.0), xmax),
    )
    for _, normal, at, length in walls:
        n = int(length // 0.75)
        for k in range(n):
            s = (k + 0.5) * length / n
            x, y = at(s)
            z = 1.25 if (i % 2 == 0) else 1.85
            markers.append(Marker.from_geometry(i, family, [x, y, z], size, normal, [0.0, 0.0, 1.0]))
            i += 1
    return SiteMap(markers, name="lab (second room)")


def lab_room():
    """The lab's walls for rendering (height 3 m)."""
    from indoorpose.sim.render import Room

    return Room((0.0, LAB_EXTENT_M[0]), (0.0, LAB_EXTENT_M[1]), (0.0, 3.0), floor_grey=140.0)


def well_seen(site: SiteMap, camera, R_world_to_cam, camera_centers, min_frames: int = 40) -> list:
    """The markers a trajectory sees well: wholly in the image (10 px in), in front and facing the camera (within
    about 73 deg) in at least ``min_frames`` of its poses.

    Parameters
    ----------
    site : SiteMap
    camera : Camera
        With its image size.
    R_world_to_cam : sequence of ndarray (3, 3)
    camera_centers : ndarray, shape (n, 3)
    min_frames : int

    Returns
    -------
    list of (family, id)
    """
    R = np.asarray(R_world_to_cam, float)
    C = np.asarray(camera_centers, float)
    keys = []
    size = np.array([camera.width - 10, camera.height - 10])
    for mk in site:
        Y = np.einsum("fij,kj->fki", R, mk.corners) - np.einsum("fij,fj->fi", R, C)[:, None]
        to_cam = C - mk.center
        facing = to_cam @ mk.normal > 0.3 * np.linalg.norm(to_cam, axis=1)
        front = np.all(Y[..., 2] > 0.2, axis=1)
        uv = camera.project_camera_points(np.where(Y[..., 2:] > 0.2, Y, 1.0).reshape(-1, 3)).reshape(len(C), 4, 2)
        inside = np.all((uv > 10) & (uv < size), axis=(1, 2))
        if int(np.sum(facing & front & inside)) >= min_frames:
            keys.append(mk.key)
    return keys
