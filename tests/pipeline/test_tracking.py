"""Marker tracking on rendered walks with a known trajectory: it finds what full-frame detection finds,
and recovers by itself from a jump, frames without markers, a corrupt frame and an occluded marker;
the frame readers (read-ahead, newest frame for live cameras)."""

import importlib.util
import json
import threading
import time

import cv2
import numpy as np
import pytest

from indoorpose.cli.main import main
from indoorpose.localization.localize import Localizer, LocateConfig
from indoorpose.markers.detector import DetectorConfig
from indoorpose.pipeline.marker_tracker import MarkerTracker, TrackerConfig
from indoorpose.readers.frame_readers import LatestFrame, ReadAhead
from indoorpose.readers.sources import Frame, FrameSource
from indoorpose.sim import bc129_room
from indoorpose.sim.sequences import bc129_walk, render_sequence, walk_poses

FPS = 30.0


@pytest.fixture(scope="module")
def walk():
    """50 frames of a walk around BC129 (lens distortion, noise 2-4) with their truth."""
    return bc129_walk(50, np.random.default_rng(21))


def _scene_files(walk, tmp_path, frames, name):
    """The walk's site and camera files and a folder of ``frames`` named by ``name(frame)``."""
    site, cam, _ = walk
    site.save(tmp_path / "site.yaml")
    cam.save(tmp_path / "cam.yaml")
    folder = tmp_path / "frames"
    folder.mkdir()
    for f in frames:
        cv2.imwrite(str(folder / name(f)), f.image)
    return folder, ["--map", str(tmp_path / "site.yaml"), "--camera", str(tmp_path / "cam.yaml")]


def _mapped(result, site):
    return {(d.family, d.id) for d in result.detections if site.get(d.family, d.id) is not None}


def _run(tracker, images, stamps):
    return [tracker.step(img, t, str(k)) for k, (img, t) in enumerate(zip(images, stamps))]


@pytest.mark.slow
def test_tracking_finds_what_full_frame_detection_finds(walk):
    site, cam, frames = walk
    loc = Localizer(site, cam)
    library = Localizer(site, cam, LocateConfig(detector=DetectorConfig(
        min_white_black_diff=5, decode_sharpening=0.0, corner_refinement="none")))
    steps = _run(MarkerTracker(loc), [f.image for f in frames], [f.stamp_s for f in frames])
    assert sum(s.detection == "tracked" for s in steps) >= 0.8 * len(frames)
    found = reference = 0
    for s, f in zip(steps, frames):
        full = loc.locate(f.image)
        at3 = library.locate(f.image)
        found += len(_mapped(s.result, site) & _mapped(at3, site))
        reference += len(_mapped(at3, site))
        # the same markers as the full-frame default, the same corners, so the same pose
        assert _mapped(s.result, site) >= _mapped(full, site)
        assert s.result.ok == full.ok
        if full.ok:
            np.testing.assert_allclose(s.result.camera_center, full.camera_center, atol=1e-3)
            assert np.linalg.norm(s.result.camera_center - f.camera_center) < 0.05
    assert found >= 0.99 * reference and reference > 150


def _jump_frames(walk):
    """20 frames of the walk, then 20 from the other side of the room (a jump of 3 m) at the next stamps."""
    site, cam, frames = walk
    t, Rs, Cs = walk_poses(20, FPS, start_angle=0.0)  # east side, facing the east and north walls
    other = render_sequence(site, cam, t + frames[19].stamp_s + 1 / FPS, Rs, Cs, np.random.default_rng(5),
                            room=bc129_room())
    return frames[:20] + other


def test_a_jump_is_recovered_on_the_same_frame(walk):
    site, cam, _ = walk
    frames = _jump_frames(walk)
    assert np.linalg.norm(frames[20].camera_center - frames[19].camera_center) > 2.0
    steps = _run(MarkerTracker(Localizer(site, cam)), [f.image for f in frames], [f.stamp_s for f in frames])
    jump = steps[20]
    assert jump.detection == "full" and "predicted markers found" in jump.why_full
    for s, f in zip(steps, frames):
        if len(f.visible) >= 3:
            assert s.result.ok, (s.result.image, s.result.reason)
            assert np.linalg.norm(s.result.camera_center - f.camera_center) < 0.05
    # after the jump, tracking resumes from the new place (the velocity across the jump is not used)
    assert all(s.detection == "tracked" for s in steps[22:30])


def test_frames_without_markers_then_markers_again(walk):
    site, cam, frames = walk
    rng = np.random.default_rng(3)
    blank = [np.clip(170 + rng.normal(0, 3, frames[0].image.shape), 0, 255).astype(np.uint8) for _ in range(6)]
    images = [f.image for f in frames[:15]] + blank + [f.image for f in frames[21:35]]
    stamps = [k / FPS for k in range(len(images))]
    steps = _run(MarkerTracker(Localizer(site, cam)), images, stamps)
    for s in steps[15:21]:
        assert not s.result.ok and s.result.reason.startswith("no markers detected (searched: ")
    back = steps[21]
    assert back.detection == "full" and back.why_full == "after a failed frame" and back.result.ok
    np.testing.assert_allclose(back.result.camera_center, frames[21].camera_center, atol=0.05)
    assert steps[22].detection == "tracked"
    assert all(s.result.ok for s in steps[:15] + steps[21:])


def test_a_corrupt_frame_in_the_middle_through_the_cli(walk, tmp_path, capsys):
    _, _, frames = walk
    folder, files = _scene_files(walk, tmp_path, frames[:24], lambda f: f"{1700000000 + f.stamp_s:.6f}.png")
    bad = sorted(folder.iterdir())[12]
    bad.write_bytes(b"\x89PNG broken")
    out = tmp_path / "t.jsonl"
    assert main(["track", str(folder), *files, "--out", str(out), "--strict"]) == 1  # --strict: a failed frame fails
    err = capsys.readouterr().err
    assert f"{bad.name}): failed:" in err and "not a readable image" in err and "23 located, 1 failed" in err
    assert "frames/s over" in err and "markers tracked in" in err
    recs = [json.loads(x) for x in out.read_text().splitlines()]
    assert [r["status"] for r in recs].count("failed") == 1 and recs[12]["status"] == "failed"
    assert recs[12]["detection"] == "none" and recs[13]["detection"] == "full" and recs[14]["detection"] == "tracked"
    assert recs[13]["detection_note"] == "after a frame without an image"
    for r, f in zip(recs, frames):
        if r["status"] == "ok":
            assert np.linalg.norm(np.array(r["camera_center"]) - f.camera_center) < 0.05


def test_quaternions_keep_one_hemisphere_along_the_walk_in_every_output(walk, tmp_path, capsys):
    """Frames 40-49 turn through w = 0 (the w >= 0 convention flips the sign between 47 and 48): the TUM file, the
    JSON lines, ``locate``'s JSON and CSV give each pose's quaternion in the hemisphere of the one before, each
    the same rotation; ``planar_x_y_yaw`` and ``yaw_rad`` give the viewing direction's heading."""
    from indoorpose.geometry import quaternion_from_matrix
    from indoorpose.trajectories import read_poses

    _, _, frames = walk
    part = frames[40:50]
    raw = np.array([quaternion_from_matrix(f.R_world_to_cam.T) for f in part])
    assert np.sum(np.sum(raw[1:] * raw[:-1], axis=1) < 0) == 1  # what the outputs had before
    folder, files = _scene_files(walk, tmp_path, part, lambda f: f"{1700000000 + f.stamp_s:.6f}.png")

    def unflipped(Q, R_world_to_cam):
        Q = np.asarray(Q, float)
        assert np.all(np.sum(Q[1:] * Q[:-1], axis=1) > 0)
        for q, R in zip(Q, R_world_to_cam):  # the same rotation as the record's matrix
            np.testing.assert_allclose(np.abs(q @ quaternion_from_matrix(np.asarray(R).T)), 1.0, atol=1e-6)

    assert main(["track", str(folder), *files, "--out", str(tmp_path / "t.tum"), "--quiet"]) == 0
    assert main(["track", str(folder), *files, "--out", str(tmp_path / "t.jsonl"), "--quiet"]) == 0
    recs = [json.loads(x) for x in (tmp_path / "t.jsonl").read_text().splitlines()]
    assert len(recs) == 10 and all(r["status"] == "ok" for r in recs)
    unflipped([r["quaternion_xyzw"] for r in recs], [r["R_world_to_cam"] for r in recs])
    unflipped(read_poses(tmp_path / "t.tum").quaternions_xyzw, [r["R_world_to_cam"] for r in recs])
    if importlib.util.find_spec("rosbags") is not None:  # the bag's pose topic and its map -> camera transform
        assert main(["track", str(folder), *files, "--out", str(tmp_path / "t.mcap"), "--quiet"]) == 0
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        got: dict = {"pose": [], "tf": []}
        with AnyReader([tmp_path / "t.mcap"], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
            for conn, _, raw in reader.messages():
                m = reader.deserialize(raw, conn.msgtype)
                if conn.topic == "/indoorpose/pose":
                    got["pose"].append(m.pose.pose.orientation)
                elif conn.topic == "/tf":
                    got["tf"].append(m.transforms[0].transform.rotation)
        for key in ("pose", "tf"):
            assert len(got[key]) == 10
            Q = [[q.x, q.y, q.z, q.w] for q in got[key]]
            assert np.all(np.sum(np.multiply(Q[1:], Q[:-1]), axis=1) > 0), key
    capsys.readouterr()
    images = [str(p) for p in sorted(folder.iterdir())]
    assert main(["locate", *images, *files, "--format", "json"]) == 0
    located = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    unflipped([r["quaternion_xyzw"] for r in located], [r["R_world_to_cam"] for r in located])
    for r, f in zip(located, part):
        x, y, yaw = r["planar_x_y_yaw"]
        assert (x, y) == tuple(r["camera_center"][:2])
        axis = f.R_world_to_cam[2]  # the optical axis in the map
        assert abs(np.angle(np.exp(1j * (yaw - np.arctan2(axis[1], axis[0]))))) < 0.01
    assert main(["locate", *images, *files, "--format", "csv"]) == 0
    rows = capsys.readouterr().out.splitlines()
    head = rows[0].split(",")
    cells = [dict(zip(head, row.split(","))) for row in rows[1:]]
    unflipped([[float(c[k]) for k in ("qx", "qy", "qz", "qw")] for c in cells], [r["R_world_to_cam"] for r in located])
    np.testing.assert_allclose([float(c["yaw_rad"]) for c in cells], [r["planar_x_y_yaw"][2] for r in located])


def test_an_occluded_marker_comes_back(walk):
    site, cam, frames = walk
    # the marker seen longest in the first 40 frames is covered from frame 10 to 24
    counts = {}
    for f in frames[:40]:
        for k in f.visible:
            counts[k] = counts.get(k, 0) + 1
    key = max(counts, key=counts.get)
    assert all(key in f.visible for f in frames[8:28])
    images = []
    for k, f in enumerate(frames[:40]):
        img = f.image.copy()
        if 10 <= k < 25:
            lo = np.floor(f.corners[key].min(axis=0)).astype(int) - 3
            hi = np.ceil(f.corners[key].max(axis=0)).astype(int) + 3
            img[lo[1]:hi[1], lo[0]:hi[0]] = 120
        images.append(img)
    loc = Localizer(site, cam)
    steps = _run(MarkerTracker(loc), images, [f.stamp_s for f in frames[:40]])
    for k, s in enumerate(steps):
        assert s.result.ok
        # found wherever full-frame detection finds it in the uncovered frames, and not while covered
        expected = key in _mapped(loc.locate(frames[k].image), site) and not 10 <= k < 25
        assert (key in _mapped(s.result, site)) == expected, k
        assert np.linalg.norm(s.result.camera_center - frames[k].camera_center) < 0.05
    # it came back while tracking (searched where the map predicts it), not by a full-frame search
    assert steps[25].detection == "tracked"


def test_stamps_in_any_unit_still_track(walk):
    site, cam, frames = walk
    # frame numbers as stamps (a folder of 00001.png, 00002.png ...): one "second" per frame
    steps = _run(MarkerTracker(Localizer(site, cam)), [f.image for f in frames[:20]], list(range(20)))
    assert sum(s.detection == "tracked" for s in steps) >= 17
    # a gap of several frame intervals (frames dropped) is searched in full
    gap = MarkerTracker(Localizer(site, cam))
    _run(gap, [f.image for f in frames[:10]], [k / FPS for k in range(10)])
    step = gap.step(frames[14].image, 14 / FPS)
    assert step.detection == "full" and step.why_full == "a gap of 5.0 frame intervals" and step.result.ok


def test_a_camera_without_image_size_takes_the_first_frames(walk):
    from indoorpose.camera import Camera

    site, cam, frames = walk
    bare = Camera(cam.fx, cam.fy, cam.cx, cam.cy, cam.dist)
    tr = MarkerTracker(Localizer(site, bare))
    steps = _run(tr, [f.image for f in frames[:5]], [f.stamp_s for f in frames[:5]])
    assert all(s.result.ok for s in steps) and steps[-1].detection == "tracked"
    wrong = tr.step(cv2.resize(frames[5].image, (640, 360)), frames[5].stamp_s)
    assert not wrong.result.ok and "sequence's first frame was 1296x730" in wrong.result.reason


def test_unpredictable_motion_pauses_the_region_search(walk):
    site, cam, frames = walk
    # the walk's frames in a random order: the constant-velocity model cannot follow
    order = np.random.default_rng(2).permutation(len(frames))
    steps = _run(MarkerTracker(Localizer(site, cam)), [frames[k].image for k in order],
                 [k / FPS for k in range(len(frames))])
    assert all(s.result.ok for s in steps)
    failed = sum("predicted markers found" in s.why_full for s in steps)
    paused = sum(s.why_full.startswith("tracking paused") for s in steps)
    keyframes = sum(s.why_full in ("start", "every 15 frames") for s in steps)
    assert keyframes == -(-len(frames) // 15)
    # pauses of 1, 3, 7 frames after failures in a row, started again at each keyframe: at most 3 region
    # searches per 15 frames (frames 1, 3 and 7 after the keyframe), not one per frame
    assert failed <= 3 * keyframes and paused >= len(frames) - failed - keyframes - 2


@pytest.mark.parametrize("bad", [dict(full_every=0), dict(margin_px=-1.0), dict(min_found_fraction=1.5),
                                 dict(min_markers=0), dict(max_gap_frames=float("nan")), dict(max_pause=-1)])
def test_tracker_config_is_validated(bad):
    with pytest.raises(ValueError):
        TrackerConfig(**bad)


class _Numbers(FrameSource):
    """Frames 0..n-1 with stamps k / fps (tiny images); optionally fails at frame ``fail_at``."""

    def __init__(self, n, fps=100.0, fail_at=None):
        self.n, self.fps, self.fail_at = n, fps, fail_at

    def __len__(self):
        return self.n

    def __iter__(self):
        for k in range(self.n):
            if k == self.fail_at:
                raise OSError("the camera went away")
            yield Frame(k, k / self.fps, np.full((4, 4), k % 256, np.uint8), f"f{k}")


def test_read_ahead_keeps_every_frame_in_order_and_passes_errors_on():
    assert [f.index for f in ReadAhead(_Numbers(50), depth=3)] == list(range(50))
    seen = []
    with pytest.raises(OSError, match="went away"):
        for f in ReadAhead(_Numbers(50, fail_at=20)):
            seen.append(f.index)
    assert seen == list(range(20))
    # a consumer that stops early leaves no reader behind
    it = iter(ReadAhead(_Numbers(1000)))
    next(it)
    it.close()
    time.sleep(0.2)
    assert not any(t.name == "indoorpose-frame-reader" for t in threading.enumerate())


def test_read_ahead_decodes_image_files_on_several_threads_and_keeps_them_in_order(tmp_path):
    """Image files are decoded several at once: the same frames, images and errors as reading them one by one (a
    corrupt file named in its place), in order; a consumer that stops early leaves no decoder behind."""
    import cv2

    from indoorpose.readers.sources import FolderSource

    rng = np.random.default_rng(0)
    paths = []
    for k in range(40):
        p = tmp_path / f"{k:03d}.png"
        if k == 17:
            p.write_bytes(b"not a png")
        else:
            cv2.imwrite(str(p), rng.integers(0, 256, (48 + k, 64), dtype=np.uint8))
        paths.append(str(p))
    serial = list(FolderSource(paths))
    for decoders in (1, 2, 4):
        got = list(ReadAhead(FolderSource(paths), depth=3, decoders=decoders))
        assert [f.index for f in got] == list(range(40))
        assert [f.error for f in got] == [f.error for f in serial] and "017.png" in got[17].error
        assert got[17].image is None and got[17].error
        assert all(np.array_equal(a.image, b.image) for a, b in zip(got, serial) if a.image is not None)
    it = iter(ReadAhead(FolderSource(paths), decoders=2))
    next(it)
    it.close()
    time.sleep(0.2)
    assert not any(t.name.startswith("indoorpose-frame-decoder") for t in threading.enumerate())


def test_latest_frame_drops_old_frames_and_never_lags():
    src = LatestFrame(_Numbers(60, fps=100.0), pace=True)  # a 100 fps camera, 0.6 s
    taken = []
    t0 = time.monotonic()
    for f in src:
        taken.append((f.index, time.monotonic() - t0))
        time.sleep(0.03)  # a consumer at about 30 fps
    idx = [k for k, _ in taken]
    assert idx == sorted(set(idx)) and idx[-1] == 59
    assert src.delivered == 60 and src.dropped == 60 - len(idx) and src.dropped >= 25
    # each frame taken is the newest at that moment: never more than ~2 camera frames behind the clock
    assert all(k >= 100.0 * t - 3 for k, t in taken)
    # without pacing nothing is dropped by a fast consumer reading a recorded source at its pace
    fast = LatestFrame(_Numbers(20, fps=100.0), pace=True)
    assert [f.index for f in fast] == list(range(20)) and fast.dropped == 0


def test_track_realtime_reports_drops(walk, tmp_path, capsys):
    _, _, frames = walk
    folder, files = _scene_files(walk, tmp_path, frames[:30], lambda f: f"frame{f.index:03d}.png")  # stamped by --fps
    # replayed at 300 fps: whether frames are dropped depends on how fast they are read and located
    # (the dropping itself is tested above with a timed consumer); every frame is accounted for
    argv = ["track", str(folder), *files, "--out", str(tmp_path / "t.tum"), "--realtime", "--fps", "300"]
    assert main(argv) in (0, 1)
    err = capsys.readouterr().err
    line = next(x for x in err.splitlines() if "realtime:" in x)
    dropped, delivered = (int(v) for v in line.split("realtime: ")[1].split(" frames dropped")[0].split(" of "))
    assert delivered == 30
    n = int(next(x for x in err.splitlines() if " frames, " in x and "located" in x).split("track: ")[1].split()[0])
    assert n + dropped == 30 and n > 0


@pytest.mark.slow
def test_the_readme_walk_commands_run_as_written(tmp_path, monkeypatch, capsys):
    from indoorpose.trajectories import read_tum

    monkeypatch.chdir(tmp_path)
    assert main("simulate walk --out walk".split()) == 0
    assert "wrote 180 frames (1296x730, 30 fps, noise 2-4)" in capsys.readouterr().out
    # frame 123 looks into a corner with no tag wholly in view: reported; the run did its job (exit 0)
    assert main("track walk/frames --map walk/site.yaml --camera walk/camera.yaml --out walk/track.tum".split()) == 0
    err = capsys.readouterr().err
    assert "track: 180 frames, 179 located, 1 failed -> walk/track.tum (tum, 179 poses)" in err
    tracked = int(err.split("markers tracked in ")[1].split()[0])
    assert tracked >= 150
    est, truth = read_tum("walk/track.tum"), read_tum("walk/groundtruth.tum")
    idx = np.abs(est.stamps[:, None] - truth.stamps[None]).argmin(axis=1)  # nearest stamps
    assert np.median(np.linalg.norm(est.positions - truth.positions[idx], axis=1)) < 0.005
    assert main("track walk/frames --map walk/site.yaml --camera walk/camera.yaml --realtime "
                "--out walk/live.tum".split()) in (0, 1)
    err = capsys.readouterr().err
    assert "(replayed at its stamps' rate)" in err and "frames dropped (the newest frame was always taken)" in err
