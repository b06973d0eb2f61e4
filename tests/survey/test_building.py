"""The generated building of the survey benchmark: its counts per bay, walls that hide, doors that tie each room to
the corridor."""

import numpy as np
import pytest

from indoorpose.sim.building import BAY_M, CORRIDOR_M, ROOM_DEPTH_M, building, visible_through_walls
from indoorpose.sim.survey_photos import project_detections, survey_camera
from indoorpose.survey import Observation, components


def test_visible_through_walls_known_answers():
    walls = np.array([[[0.0, 0.0], [2.0, 0.0]], [[3.0, 0.0], [5.0, 0.0]]])  # a wall along y = 0, a door at 2-3 m
    S = np.array([2.5, 2.0])
    pts = np.array([[2.5, -2.0], [0.5, -2.0], [4.5, -1.0], [1.0, 0.0], [2.5, 1.0]])
    # through the door; behind the wall; behind the wall; on the wall (a marker on it); this side
    np.testing.assert_array_equal(visible_through_walls(walls, S, pts), [True, False, False, True, True])


@pytest.mark.parametrize("n_bays", [1, 3])
def test_a_bay_is_100_photos_and_20_markers_and_every_room_joins_the_corridor(n_bays):
    b = building(n_bays)
    assert len(b.poses) == 100 * n_bays and len(b.site.markers) == 20 * n_bays
    assert len({m.id for m in b.site}) == 20 * n_bays and b.family == "apriltag_36h11"
    ends = {0, 1, 20 * (n_bays - 1) + 2, 20 * (n_bays - 1) + 3}
    assert ends <= set(b.controls)
    for m in b.control_site:  # the controls are on the corridor's walls
        assert m.center[1] in (0.0, CORRIDOR_M)
    cam = survey_camera()
    dets = project_detections(b.site, cam, b.poses, np.random.default_rng(0), 0.5, walls=b.walls)
    seen = [d for ds in dets for d in ds]
    assert {d.id for d in seen} == {m.id for m in b.site}  # every marker in some photo
    # nothing seen through a solid wall: from a room, only its own markers, the corridor's and (through both doors,
    # which face each other) the room across the corridor's; never a neighbouring room's
    def room_of(c, normal=None):
        for bay in range(n_bays):
            for south, y0 in ((True, -ROOM_DEPTH_M), (False, CORRIDOR_M)):
                mid = np.array([BAY_M * (bay + 0.5), y0 + ROOM_DEPTH_M / 2])
                d = mid - c[:2]
                inside = abs(d[0]) <= BAY_M / 2 + 1e-9 and abs(d[1]) <= ROOM_DEPTH_M / 2 + 1e-9
                if inside and (normal is None or normal[:2] @ d > 0):
                    return bay, south
        return None  # the corridor

    for (_, S), ds in zip(b.poses, dets):
        here = room_of(S)
        if here is None:
            continue
        for d in ds:
            m = b.site.marker(d.family, d.id)
            there = room_of(m.center, m.normal)
            assert there in (here, None, (here[0], not here[1])), (S, d.id)
    # one view graph: each room is tied to the corridor through its door
    obs = [Observation(i, (d.family, d.id), d.corners) for i, ds in enumerate(dets) for d in ds]
    assert len(components(obs)) == 1


def test_past_587_markers_the_family_is_36h10():
    b = building(30)
    assert b.family == "apriltag_36h10" and len(b.site.markers) == 600
    assert {m.family for m in b.control_site} == {"apriltag_36h10"}


def test_no_bays_is_refused():
    with pytest.raises(ValueError, match="at least 1 bay"):
        building(0)
