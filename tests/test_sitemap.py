import numpy as np
import pytest

from indoorpose import Marker, SiteMap, SiteMapError
from indoorpose.markers.families import known_families, opencv_dictionary_id
from indoorpose.sim import bc129_site, corner_room_site


def test_corner_convention():
    m = Marker.from_geometry(1, "apriltag_36h11", [0, 1, 1.5], 0.2, [1, 0, 0], [0, 0, 1])
    # right = up x normal = (0,0,1) x (1,0,0) = (0,1,0); TL = c + s/2 (up - right)
    np.testing.assert_allclose(m.right, [0, 1, 0])
    np.testing.assert_allclose(m.corners[0], [0, 0.9, 1.6])
    np.testing.assert_allclose(m.corners, [[0, 0.9, 1.6], [0, 1.1, 1.6], [0, 1.1, 1.4], [0, 0.9, 1.4]])
    again = Marker.from_corners(1, "apriltag_36h11", m.corners)
    np.testing.assert_allclose(again.center, m.center)
    np.testing.assert_allclose(again.normal, m.normal)
    assert again.size == pytest.approx(0.2)


def test_family_names_cover_opencv_dictionaries():
    fams = known_families()
    for name in ("apriltag_36h11", "apriltag_25h9", "apriltag_16h5", "aruco_6x6_250", "aruco_original",
                 "aruco_mip_36h12", "aruco_4x4_50"):
        assert name in fams
        opencv_dictionary_id(name)
    with pytest.raises(ValueError, match="unknown marker family"):
        opencv_dictionary_id("tag36h11")


@pytest.mark.parametrize("suffix", [".yaml", ".csv"])
def test_round_trip(tmp_path, suffix):
    site = bc129_site()
    path = tmp_path / f"site{suffix}"
    site.save(path)
    back = SiteMap.load(path)
    assert len(back) == len(site) == 44
    for m in site:
        b = back.get(m.family, m.id)
        np.testing.assert_allclose(b.corners, m.corners, atol=1e-12)


def test_yaml_with_corners(tmp_path):
    path = tmp_path / "site.yaml"
    path.write_text(
        "markers:\n"
        "  - id: 3\n    family: aruco_6x6_250\n"
        "    corners: [[0, 0, 1], [0, 0.1, 1], [0, 0.1, 0.9], [0, 0, 0.9]]\n"
    )
    m = SiteMap.load(path).get("aruco_6x6_250", 3)
    np.testing.assert_allclose(m.center, [0, 0.05, 0.95])
    np.testing.assert_allclose(m.normal, [1, 0, 0], atol=1e-12)


ROW = "  - id: {id}\n    family: {fam}\n    center: {c}\n    size: {s}\n    normal: {n}\n    up: [0, 0, 1]\n"


def _write(tmp_path, rows):
    path = tmp_path / "site.yaml"
    path.write_text("markers:\n" + "".join(ROW.format(**r) for r in rows))
    return path


GOOD = dict(id=1, fam="apriltag_36h11", c="[0, 1, 1]", s=0.1, n="[1, 0, 0]")


@pytest.mark.parametrize("bad, message", [
    (dict(GOOD, id=1), "duplicate"),
    (dict(GOOD, id=2, c="[0, .nan, 1]"), "non-finite"),
    (dict(GOOD, id=2, n="[0, 0, 0]"), "zero length"),
    (dict(GOOD, id=2, n="[0.7, 0, 0.7]"), "not orthogonal"),
    (dict(GOOD, id=2, fam="qr_code"), "unknown family"),
    (dict(GOOD, id=2, s=-0.1), "size"),
])
def test_bad_rows_are_named(tmp_path, bad, message):
    path = _write(tmp_path, [GOOD, bad])
    with pytest.raises(SiteMapError) as err:
        SiteMap.load(path)
    text = str(err.value)
    assert str(path) in text and "marker 2" in text and message in text


def test_bad_csv_row_names_line(tmp_path):
    path = tmp_path / "site.csv"
    path.write_text("id,family,x,y,z,size,nx,ny,nz,ux,uy,uz\n"
                    "1,apriltag_36h11,0,1,1,0.1,1,0,0,0,0,1\n"
                    "2,apriltag_36h11,0,2,abc,0.1,1,0,0,0,0,1\n")
    with pytest.raises(SiteMapError, match=r"line 3 \(id 2\): z: not a number"):
        SiteMap.load(path)
    path.write_text("id,family,x,y,z,size,nx,ny,nz,ux,uy,uz\n"
                    "1,apriltag_36h11,0,1,1,0.1,1,0,0,0,0,1\n"
                    "1,apriltag_36h11,0,2,1,0.1,1,0,0,0,0,1\n")
    with pytest.raises(SiteMapError, match="line 3: duplicate .* first on line 2"):
        SiteMap.load(path)


def test_not_a_map(tmp_path):
    path = tmp_path / "x.yaml"
    path.write_text("- 1\n- 2\n")
    with pytest.raises(SiteMapError, match="markers"):
        SiteMap.load(path)


def test_builtin_sites_match_seed_tables():
    site = bc129_site()
    assert len(site) == 44
    np.testing.assert_allclose(site.get("apriltag_36h11", 122).center, [0, 0.933, 1.75])
    np.testing.assert_allclose(site.get("apriltag_36h11", 132).normal, [-1, 0, 0])
    room = corner_room_site()
    assert len(room) == 16
    np.testing.assert_allclose(room.get("apriltag_36h11", 18).normal, [0, 0, 1])
    # no two tags of BC129 overlap on their wall
    for a in site:
        for b in site:
            if a.id < b.id and np.allclose(a.normal, b.normal):
                d = np.abs(a.center - b.center)
                assert np.max(d) >= a.size, (a.id, b.id)
