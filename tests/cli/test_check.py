"""``indoorpose check`` and the hints of ``locate`` and ``track``: each of a user's usual mistakes in their own map
or camera file gets a sentence naming it and its fix, and the photo located after the fix."""

import json
from dataclasses import replace

import cv2
import numpy as np
import pytest

from indoorpose.cli.main import main
from indoorpose.localization.photo_check import _flipped, _turned
from indoorpose.sim.sequences import bc129_walk
from indoorpose.sitemap import Marker, SiteMap


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    """A photo of 6 AprilTags 36h11 (0.10 m) of BC129, its camera and map, and the maps with a mistake each."""
    d = tmp_path_factory.mktemp("check")
    site, cam, frames = bc129_walk(1, np.random.default_rng(21))
    f = frames[0]
    cv2.imwrite(str(d / "photo.png"), f.image)
    cam.save(d / "camera.yaml")
    cam.scaled(0.5).save(d / "camera_half.yaml")
    a, b = f.visible[1], f.visible[2]
    maps = {
        "right": site,
        "family": SiteMap([replace(m, family="aruco_4x4_250") for m in site]),
        "size": SiteMap([Marker.from_geometry(m.id, m.family, m.center, 0.16, m.normal, m.up) for m in site]),
        "zero": SiteMap([Marker.from_geometry(m.id, m.family, [0, 0, 0], m.size, m.normal, m.up) for m in site]),
        "normal": SiteMap([_flipped(m) if m.key == a else m for m in site]),
        "turned": SiteMap([_turned(m, 1) if m.key == b else m for m in site]),
    }
    for k, m in maps.items():
        m.save(d / f"{k}.yaml")
    return d, f, (a, b)


def _check(room, capsys, site="right", camera="camera.yaml", *extra):
    d = room[0]
    rc = main(["check", str(d / "photo.png"), "--map", str(d / f"{site}.yaml"), "--camera", str(d / camera),
               *extra])
    return rc, capsys.readouterr()


def test_a_right_map_checks_ok_and_lists_what_is_in_the_photo_and_the_map(room, capsys):
    rc, cap = _check(room, capsys)
    assert rc == 0
    assert "in the photo: apriltag_36h11 64, 116, 118, 120, 122, 141 (6)" in cap.out
    assert "in the map:   apriltag_36h11" in cap.out and "(44)" in cap.out
    assert "locate: ok at" in cap.out and "nothing looks wrong" in cap.out


@pytest.mark.parametrize("mistake, says", [
    ("family", "lists aruco_4x4_250 only: the map's family is wrong — set 'family: apriltag_36h11'"),
    ("size", "are 0.625 times the size"),
    ("zero", "are at (0, 0, 0), a template's placeholder: measure each centre"),
    ("normal", "normal in"),
    ("turned", "is turned on its wall"),
])
def test_each_mistake_gets_its_sentence_and_exit_1(room, capsys, mistake, says):
    rc, cap = _check(room, capsys, mistake)
    assert rc == 1 and says in cap.out, cap.out
    d, f, (a, b) = room
    if mistake == "size":
        assert "they fit at 0.100 m" in cap.out  # the printed size, from the photo
    if mistake == "normal":
        assert f"{a[0]} {a[1]}'s normal in" in cap.out and "points into its wall: flip it to" in cap.out
    if mistake == "turned":
        assert f"{b[0]} {b[1]} is turned on its wall" in cap.out


def test_a_camera_file_of_another_size_is_named_with_the_factor(room, capsys):
    rc, cap = _check(room, capsys, "right", "camera_half.yaml")
    assert rc == 1
    assert "photo.png is 1296x730 px but" in cap.out and "is calibrated at 648x365" in cap.out
    assert "the photo is 2 times the calibrated size" in cap.out


def test_check_json_and_annotate_draw_the_other_family(room, capsys, tmp_path):
    rc, cap = _check(room, capsys, "family", "camera.yaml", "--format", "json", "--annotate", str(tmp_path / "drawn"))
    out = tmp_path / "drawn" / "photo.png"
    assert f"check: drawn in {out}" in cap.err
    rec = json.loads(cap.out)
    assert rc == 1 and rec["ok"] is False and rec["found"] == {"apriltag_36h11": [64, 116, 118, 120, 122, 141]}
    assert [f["kind"] for f in rec["findings"]] == ["family"] and rec["locate"]["status"] == "failed"
    img = cv2.imread(str(out))
    d, f, _ = room
    assert img.shape[:2] == f.image.shape[:2]
    # the tags of the other family drawn in magenta at their corners
    u, v = np.round(f.corners[f.visible[0]][0]).astype(int)
    patch = img[v - 3:v + 4, u - 3:u + 4].astype(int)
    assert np.any(np.all(np.abs(patch - [230, 60, 230]) <= 40, axis=-1))


def test_locate_and_track_give_the_same_hint_when_nothing_locates(room, capsys, tmp_path):
    d = room[0]
    common = ["--map", str(d / "size.yaml"), "--camera", str(d / "camera.yaml")]
    assert main(["locate", str(d / "photo.png"), *common, "--format", "json"]) == 1
    err = capsys.readouterr().err
    assert "locate: hint (photo.png): the tags in the photo are 0.625 times the size" in err
    frames = tmp_path / "frames"
    frames.mkdir()
    for k in range(6):
        (frames / f"f{k}.png").write_bytes((d / "photo.png").read_bytes())
    family = ["--map", str(d / "family.yaml"), "--camera", str(d / "camera.yaml")]
    assert main(["track", str(frames), *family, "--out", str(tmp_path / "t.tum"), "--quiet"]) == 1
    err = capsys.readouterr().err
    # one line for the first failure, one for the five after it, and the hint; no header-only file
    assert err.count("failed: no markers detected (searched: aruco_4x4_250)") == 1
    assert "frames 1-5 (to " in err and "failed alike (5 frames)" in err
    assert "track: hint (frame 0, " in err and "set 'family: apriltag_36h11'" in err
    assert not (tmp_path / "t.tum").exists()


def test_track_hints_when_half_the_frames_fail_and_checks_the_failed_frame_that_saw_most(tmp_path, capsys):
    """A map whose mistake touches only some markers: the frames that see them fail, the others locate. Two of
    three failed: the hint comes from a failed frame (frame 0 here; frame 2, which located, is not the one
    checked), and a second failure alike is one line."""
    from indoorpose.sim import bc129_site
    from indoorpose.sim.sequences import bc129_room, render_sequence, walk_camera, walk_poses

    site, cam = bc129_site(), walk_camera(1.0)
    stamps, Rs, Cs = walk_poses(180, 30.0, start_angle=np.pi)
    a, b = render_sequence(site, cam, [stamps[0], stamps[60]], [Rs[0], Rs[60]], [Cs[0], Cs[60]],
                           np.random.default_rng(21), noise_range=(2.0, 4.0), room=bc129_room())
    seen_first = {key for key in a.visible}
    assert seen_first.isdisjoint(b.visible)
    SiteMap([replace(m, family="aruco_4x4_250") if m.key in seen_first else m for m in site]).save(tmp_path / "m.yaml")
    cam.save(tmp_path / "camera.yaml")
    (tmp_path / "frames").mkdir()
    for k, f in enumerate([a, a, b]):
        cv2.imwrite(str(tmp_path / "frames" / f"{k}.png"), f.image)
    args = ["track", str(tmp_path / "frames"), "--map", str(tmp_path / "m.yaml"), "--camera",
            str(tmp_path / "camera.yaml"), "--out", str(tmp_path / "t.tum"), "--quiet"]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "track: 3 frames, 1 located, 2 failed" in err
    assert "frame 1 (" in err and "): failed alike\n" in err  # one frame more: no "frames 1-1"
    hints = [line for line in err.splitlines() if line.startswith("track: hint")]
    assert hints and all(line.startswith("track: hint (frame 0, ") for line in hints)
    assert any("set 'family: apriltag_36h11'" in line for line in hints)
    # one frame in three failing (markers out of view now and then) gets no hint
    for k, f in enumerate([a, b, b]):
        cv2.imwrite(str(tmp_path / "frames" / f"{k}.png"), f.image)
    assert main(args) == 0
    assert "track: hint" not in capsys.readouterr().err
