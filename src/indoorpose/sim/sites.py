"""Built-in sites of seed 002 [LCAV2017]: room BC129 (Table 5) and the small corner room (Table 2).

The seed gives tag centres only; family and size are not stated. We use AprilTag 36h11
(the family of the AprilTag library's examples) and sizes that fit the layouts: 0.10 m in
BC129 (tags 74 and 78 are 0.125 m apart, so larger squares would overlap) and 0.15 m in the
corner room. Normals follow from the walls (x=0, y=0, y=7.102, x=7.355 in BC129; x=0, y=0
and the floor z=0 in the corner room).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from importlib import resources
from typing import TYPE_CHECKING

import numpy as np

from indoorpose.camera import Camera
from indoorpose.sitemap import Marker, SiteMap

if TYPE_CHECKING:  # the renderer imports this module's neighbours; import it only for the types
    from indoorpose.camera_rig import CameraRig
    from indoorpose.sim.render import Room

__all__ = [
    "BC129_SIZE_M", "CORNER_ROOM_SIZE_M", "BC129_EXTENT_M", "BC129_CODED_D_M", "bc129_mixed_site",
    "bc129_site", "corner_room_site", "seed_table", "seed002_camera", "SeedTable", "bc129_room", "corner_room",
    "seed002_rig", "bc129_rig_poses", "SEED002_RIG_RADIUS_M", "SEED002_RIG_YAWS_DEG",
]

BC129_SIZE_M = 0.10
CORNER_ROOM_SIZE_M = 0.15
BC129_EXTENT_M = (7.355, 7.102)


@dataclass(frozen=True)
class SeedTable:
    """A seed table shipped with the package: column names and rows of floats/strings."""

    columns: list[str]
    rows: list[dict]

    def array(self, *names: str) -> np.ndarray:
        """Columns as a float array, shape (n_rows, len(names))."""
        return np.array([[float(r[n]) for n in names] for r in self.rows])


def seed_table(name: str) -> SeedTable:
    """Load a seed table shipped in ``indoorpose/data`` (``#`` comment lines skipped).

    Parameters
    ----------
    name : str
        File name without ``.csv``, e.g. ``bc129_positions``.
    """
    text = resources.files("indoorpose.data").joinpath(f"{name}.csv").read_text(encoding="utf-8")
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
    reader = csv.DictReader(lines)
    rows = list(reader)
    return SeedTable(list(reader.fieldnames or []), rows)


def bc129_site(size: float = BC129_SIZE_M, family: str = "apriltag_36h11") -> SiteMap:
    """Room BC129 of seed 002 (Table 5): 44 tags on walls x=0, y=0, y=7.102, x=7.355."""
    xmax, ymax = BC129_EXTENT_M
    markers = []
    for r in seed_table("bc129_apriltags").rows:
        c = np.array([float(r["x"]), float(r["y"]), float(r["z"])])
        if abs(c[0]) < 1e-9:
            n = [1.0, 0.0, 0.0]
        elif abs(c[1]) < 1e-9:
            n = [0.0, 1.0, 0.0]
        elif abs(c[1] - ymax) < 1e-9:
            n = [0.0, -1.0, 0.0]
        elif abs(c[0] - xmax) < 1e-9:
            n = [-1.0, 0.0, 0.0]
        else:  # pragma: no cover - the table has none
            raise ValueError(f"BC129 tag {r['tag_id']} is on no wall")
        markers.append(Marker.from_geometry(int(r["tag_id"]), family, c, size, n, [0.0, 0.0, 1.0]))
    return SiteMap(markers, name="BC129 (seed 002)")


BC129_CODED_D_M = 0.18


def bc129_mixed_site(coded_diameter: float = BC129_CODED_D_M) -> SiteMap:
    """BC129 with every third tag replaced by a coded24 target (seed 000) of ``coded_diameter``.

    A tag is replaced only where the coded target's printed square (1.4 D) keeps clear of its
    neighbours on the wall; codes are taken from the recommended code book in order.
    """
    from indoorpose.markers.coded import PRINT_MARGIN
    from indoorpose.markers.coded_codes import codebook

    tags = bc129_site()
    half_coded = coded_diameter * (1 + 2 * PRINT_MARGIN) / 2
    half_tag = BC129_SIZE_M * 1.2 / 2
    book = codebook()
    markers, k = [], 0
    order = list(tags)
    for i, m in enumerate(order):
        if i % 3 == 0:
            clear = all(
                not np.allclose(o.normal, m.normal) or np.max(np.abs(o.center - m.center)) >= half_coded + half_tag
                for o in order if o is not m
            )
            if clear:
                markers.append(Marker.from_geometry(int(book[17 * k]), "coded24", m.center, coded_diameter,
                                                    m.normal, m.up))
                k += 1
                continue
        markers.append(m)
    return SiteMap(markers, name="BC129 (seed 002) with coded targets (seed 000)")


def corner_room_site(size: float = CORNER_ROOM_SIZE_M, family: str = "apriltag_36h11") -> SiteMap:
    """The small corner room of seed 002 (Table 2): 16 tags on x=0, y=0 and the floor z=0."""
    markers = []
    for r in seed_table("corner_room_apriltags").rows:
        c = np.array([float(r["x"]), float(r["y"]), float(r["z"])])
        if abs(c[2]) < 1e-9:
            n, up = [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]
        elif abs(c[0]) < 1e-9:
            n, up = [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]
        else:
            n, up = [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]
        markers.append(Marker.from_geometry(int(r["tag_id"]), family, c, size, n, up))
    return SiteMap(markers, name="corner room (seed 002)")


def bc129_room() -> "Room":
    """BC129's walls for rendering (x 0-7.355 m, y 0-7.102 m, height 3 m assumed)."""
    from indoorpose.sim.render import Room

    return Room((0.0, BC129_EXTENT_M[0]), (0.0, BC129_EXTENT_M[1]), (0.0, 3.0))


def corner_room() -> "Room":
    """The corner room for rendering: walls x=0, y=0 and the floor; the far walls 8 m away (assumed)."""
    from indoorpose.sim.render import Room

    return Room((0.0, 8.0), (0.0, 8.0), (0.0, 3.0), floor_grey=150.0)


def seed002_camera() -> Camera:
    """Seed 002's calibrated camera (section 7.1: fx=1256, fy=1252, cx=694, cy=373), no distortion.

    The Raspberry Pi camera's 1296 x 730 video mode is assumed for the image size.
    """
    return Camera(1256.0, 1252.0, 694.0, 373.0, (), 1296, 730)


SEED002_RIG_RADIUS_M = 0.04
SEED002_RIG_YAWS_DEG = {"cam139": 0.0, "cam145": 120.0, "cam141": 240.0}


def seed002_rig() -> "CameraRig":
    """Seed 002's three-camera rig (section 7.4, Figures 22-23, Table 7).

    Table 7 puts the three cameras 0.03-0.05 m from the rig centre (the seed's 0.04 m
    lens-to-centre), about 120 degrees apart in the order 139, 145, 141 counter-clockwise; we take
    them at exactly 0.04 m and 120 degrees, looking outward and level, each with the seed's
    calibration (:func:`seed002_camera`). The rig frame: x towards cam139, z up, origin the centre.
    """
    from indoorpose.camera_rig import CameraRig, R_rig_to_cam_from_angles, RigCamera

    cams = []
    for name, yaw in SEED002_RIG_YAWS_DEG.items():
        a = np.radians(yaw)
        cams.append(RigCamera(name, seed002_camera(), R_rig_to_cam_from_angles(yaw),
                              SEED002_RIG_RADIUS_M * np.array([np.cos(a), np.sin(a), 0.0])))
    return CameraRig(tuple(cams), "seed 002 three-camera rig")


def bc129_rig_poses() -> list[dict]:
    """The rig's seven BC129 poses from seed 002 Table 7.

    The centre is the table's "new ground truth"; the yaw is fitted to the cameras' offsets from it
    (least squares over the cameras; camera 141 at position 3 is left out: its row repeats the MDS
    result of Table 8, z = 1.857, a copying slip in the seed).

    Returns
    -------
    list of dict
        ``position`` (1-7), ``center`` (3,), ``yaw_rad``, ``n_tags`` (seed Table 8), the seed's
        ``ls``, ``mds``, ``srls`` results, ``ls_gt`` (Table 6's ground truth), ``cameras`` (name ->
        Table 7's position (3,)) and ``ls_camera``: the camera whose Table 7 position Table 6's truth is
        ("the ground truth positions are those cameras which are able to apply LS"), the one nearest
        in x, where every row agrees (y differs by 0.24, 0.03 and 0.03 m at positions 2, 3 and 6:
        slips in one of the two tables).
    """
    t = seed_table("bc129_positions")
    out = []
    for row in t.rows:
        gt = np.array([float(row[f"gt_{a}"]) for a in "xyz"])
        num = den = 0.0
        for name, yaw in SEED002_RIG_YAWS_DEG.items():
            if row["position"] == "3" and name == "cam141":
                continue
            off = np.array([float(row[f"{name}_{a}"]) for a in "xy"]) - gt[:2]
            ideal = np.array([np.cos(np.radians(yaw)), np.sin(np.radians(yaw))])
            num += ideal[0] * off[1] - ideal[1] * off[0]
            den += ideal @ off
        cams = {name: np.array([float(row[f"{name}_{a}"]) for a in "xyz"]) for name in SEED002_RIG_YAWS_DEG}
        ls_gt = np.array([float(row[f"ls_gt_{a}"]) for a in "xyz"])
        out.append({
            "position": int(row["position"]), "center": gt, "yaw_rad": float(np.arctan2(num, den)),
            "n_tags": int(row["n_tags"]), "cameras": cams,
            "ls_camera": min(cams, key=lambda k: abs(cams[k][0] - ls_gt[0])),
            **{k: np.array([float(row[f"{k}_{a}"]) for a in "xyz"]) for k in ("ls", "mds", "srls", "ls_gt")},
        })
    return out
