"""indoorpose track: the same rendered frames through a folder, a video, ROS 1 and ROS 2 bags (written
here with rosbags), stamps carried through, selection, output formats, and bad sources."""

import json

import cv2
import numpy as np
import pytest

from indoorpose.cli.main import main
from indoorpose.localization.localize import Localizer
from indoorpose.readers.sources import decode_ros_image, open_source
from indoorpose.sim import Renderer, RenderOptions, bc129_site, look_at, seed002_camera
from indoorpose.trajectories import read_tum

N = 5
STAMPS = 1700000000.0 + 0.5 * np.arange(N)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    site, cam = bc129_site(), seed002_camera()
    d = tmp_path_factory.mktemp("scene")
    site.save(d / "site.yaml")
    cam.save(d / "cam.yaml")
    rng = np.random.default_rng(11)
    frames, truth, direct = [], [], []
    loc = Localizer(site, cam)
    ren = Renderer(site, cam, RenderOptions(noise_std=1.5, blur_sigma=0.4))
    for k in range(N):
        S = np.array([2.4 + 0.25 * k, 3.3, 1.6])
        view = ren.render(look_at(S, [0.0, 3.3 + 0.1 * k, 1.6]), S, rng)
        frames.append(view.image)
        truth.append(S)
        direct.append(loc.locate(view.image).camera_center)
    # the direct results: every lossless source must give exactly these
    return d, frames, np.array(truth), np.array(direct)


def _typestores():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC), get_typestore(Stores.ROS2_HUMBLE)


def _messages(ts, frames, compressed):
    Header, Time = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    for k, img in enumerate(frames):
        sec = int(STAMPS[k])
        stamp = Time(sec=sec, nanosec=int(round((STAMPS[k] - sec) * 1e9)))
        kw = {"seq": k} if "seq" in Header.__dataclass_fields__ else {}
        header = Header(stamp=stamp, frame_id="cam", **kw)
        if compressed:
            ok, buf = cv2.imencode(".png", img)
            yield "sensor_msgs/msg/CompressedImage", ts.types["sensor_msgs/msg/CompressedImage"](
                header=header, format="png", data=buf.ravel())
        else:
            rgb = np.ascontiguousarray(np.repeat(img[..., None], 3, axis=2))
            yield "sensor_msgs/msg/Image", ts.types["sensor_msgs/msg/Image"](
                header=header, height=img.shape[0], width=img.shape[1], encoding="rgb8", is_bigendian=0,
                step=3 * img.shape[1], data=rgb.ravel())


def _write_bag(path, frames, kind, compressed=False, extra_topic=True):
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2

    ts1, ts2 = _typestores()
    ts = ts1 if kind == "ros1" else ts2
    writer = Writer1(path) if kind == "ros1" else Writer2(
        path, version=9, storage_plugin=StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3)
    with writer as w:
        msgs = list(_messages(ts, frames, compressed))
        conn = w.add_connection("/camera/image_raw" + ("/compressed" if compressed else ""), msgs[0][0], typestore=ts)
        other = w.add_connection("/odom_status", "std_msgs/msg/String", typestore=ts) if extra_topic else None
        ser = ts.serialize_ros1 if kind == "ros1" else ts.serialize_cdr
        for k, (mt, m) in enumerate(msgs):
            w.write(conn, int(STAMPS[k] * 1e9) + 1000, ser(m, mt))
            if other is not None:
                w.write(other, int(STAMPS[k] * 1e9) + 2000,
                        ser(ts.types["std_msgs/msg/String"](data="ok"), "std_msgs/msg/String"))


def _track(d, source, out, *extra):
    return main(["track", str(source), "--map", str(d / "site.yaml"), "--camera", str(d / "cam.yaml"),
                 "--out", str(out), *extra])


def _check_tum(path, truth, direct, stamps):
    traj = read_tum(path)
    np.testing.assert_allclose(traj.stamps, stamps, atol=1e-6)
    # lossless sources give the pose of the image located directly; and that is within 2 cm of the truth
    np.testing.assert_allclose(traj.positions, direct, atol=1e-6)
    np.testing.assert_allclose(traj.positions, truth, atol=0.02)


@pytest.mark.parametrize("kind,compressed", [("ros1", False), ("ros1", True), ("ros2", False), ("mcap", True)])
def test_bag_frames_give_the_rendered_poses(scene, tmp_path, kind, compressed):
    d, frames, truth, direct = scene
    bag = tmp_path / ("run.bag" if kind == "ros1" else "run")
    _write_bag(bag, frames, kind, compressed)
    topic = "/camera/image_raw" + ("/compressed" if compressed else "")
    src = bag
    if kind == "ros2":
        src = next(bag.glob("*.db3"))  # the .db3 file itself is accepted
    # every frame detected in full, as the direct results were: the bag must give them exactly
    assert _track(d, src, tmp_path / "t.tum", "--topic", topic, "--full-every", "1") == 0
    _check_tum(tmp_path / "t.tum", truth, direct, STAMPS)


def test_folder_with_stamp_names_and_selection(scene, tmp_path, capsys):
    d, frames, truth, direct = scene
    folder = tmp_path / "frames"
    folder.mkdir()
    for t, img in zip(STAMPS, frames):
        cv2.imwrite(str(folder / f"{t:.6f}.png"), img)
    assert _track(d, folder, tmp_path / "t.tum", "--full-every", "1") == 0
    _check_tum(tmp_path / "t.tum", truth, direct, STAMPS)
    # with marker tracking (the default), the markers are found in regions around the predictions:
    # corners refined from other starting corners move the poses by well under a millimetre
    assert _track(d, folder, tmp_path / "tracked.tum") == 0
    np.testing.assert_allclose(read_tum(tmp_path / "tracked.tum").positions, direct, atol=1e-3)
    # every 2nd frame from 0.4 s to 1.6 s after the first: frames 2 (1.0 s) only of 0, 2, 4
    assert _track(d, folder, tmp_path / "s.csv", "--every", "2", "--start", "0.4", "--end", "1.6") == 0
    rows = (tmp_path / "s.csv").read_text().splitlines()
    assert rows[0].startswith("t,frame,name,status") and len(rows) == 2 and rows[1].split(",")[1] == "2"


def test_video_file_and_jsonl(scene, tmp_path, locate_record):
    d, frames, truth, direct = scene
    path = tmp_path / "run.avi"
    h, w = frames[0].shape
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (w, h))
    for img in frames:
        vw.write(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
    vw.release()
    assert _track(d, path, tmp_path / "t.jsonl") == 0
    recs = [locate_record(json.loads(x)) for x in (tmp_path / "t.jsonl").read_text().splitlines()]
    assert [r["frame"] for r in recs] == list(range(N))
    np.testing.assert_allclose([r["t"] for r in recs], np.arange(N) / 10.0, atol=1e-6)
    # MJPG compression costs a little: 3 cm
    np.testing.assert_allclose([r["camera_center"] for r in recs], truth, atol=0.03)
    assert all(len(r["quaternion_xyzw"]) == 4 for r in recs)


def test_corrupt_frame_in_a_folder_is_reported_and_the_rest_kept(scene, tmp_path, capsys):
    d, frames, truth, direct = scene
    folder = tmp_path / "frames"
    folder.mkdir()
    for k, img in enumerate(frames):
        cv2.imwrite(str(folder / f"f{k}.png"), img)
    (folder / "f2.png").write_bytes(b"broken")
    assert _track(d, folder, tmp_path / "t.csv") == 0  # reported, not a failure of the run
    err = capsys.readouterr().err
    assert "f2.png): failed:" in err and "not a readable image" in err and "4 located, 1 failed" in err
    rows = (tmp_path / "t.csv").read_text().splitlines()[1:]
    assert len(rows) == N and sum(",ok," in r for r in rows) == N - 1


def test_bag_without_the_topic_lists_what_it_has(scene, tmp_path, capsys):
    d, frames, _, _ = scene
    bag = tmp_path / "run.bag"
    _write_bag(bag, frames[:1], "ros1")
    assert _track(d, bag, tmp_path / "t.tum", "--topic", "/cam/left") == 2
    err = capsys.readouterr().err
    assert "no topic /cam/left; the bag has /camera/image_raw (sensor_msgs/msg/Image), /odom_status" in err
    assert _track(d, bag, tmp_path / "t.tum", "--topic", "/odom_status") == 2
    assert "is std_msgs/msg/String, not sensor_msgs/Image" in capsys.readouterr().err
    assert not (tmp_path / "t.tum").exists()


def test_bad_sources_and_options(scene, tmp_path, capsys):
    d, _, _, _ = scene
    assert _track(d, tmp_path / "missing.mp4", tmp_path / "t.tum") == 2
    assert "no such file or folder" in capsys.readouterr().err
    (tmp_path / "notes.docx").write_text("x")
    assert _track(d, tmp_path / "notes.docx", tmp_path / "t.tum") == 2
    assert "not a folder, image, video" in capsys.readouterr().err
    (tmp_path / "fake.bag").write_bytes(b"not a bag at all")
    assert _track(d, tmp_path / "fake.bag", tmp_path / "t.tum") == 2
    assert "cannot read the bag" in capsys.readouterr().err
    assert _track(d, tmp_path, tmp_path / "t.xyz") == 2
    assert "cannot tell the format" in capsys.readouterr().err
    assert _track(d, tmp_path, tmp_path / "t.tum", "--every", "0") == 2
    assert "argument --every: must be from 1 to 1000000, got 0" in capsys.readouterr().err


def test_decode_ros_image_encodings():
    class Msg:
        def __init__(self, enc, data, h=2, w=3, step=None, big=0):
            self.encoding, self.data, self.height, self.width = enc, data, h, w
            self.step, self.is_bigendian = step if step is not None else len(data) // h, big

    g = np.arange(6, dtype=np.uint8).reshape(2, 3) * 40
    img, _ = decode_ros_image(Msg("mono8", g.ravel()), "sensor_msgs/msg/Image")
    np.testing.assert_array_equal(img, g)
    bgr = np.stack([g, g, g], -1)
    img, _ = decode_ros_image(Msg("bgr8", bgr.ravel()), "sensor_msgs/msg/Image")
    np.testing.assert_array_equal(img, g)
    m16 = (g.astype(np.uint16) << 8).astype(">u2")
    img, _ = decode_ros_image(Msg("mono16", np.frombuffer(m16.tobytes(), np.uint8), big=1), "sensor_msgs/msg/Image")
    np.testing.assert_array_equal(img, g)
    padded = np.zeros((2, 8), np.uint8)
    padded[:, :3] = g
    img, _ = decode_ros_image(Msg("mono8", padded.ravel(), step=8), "sensor_msgs/msg/Image")
    np.testing.assert_array_equal(img, g)
    img, why = decode_ros_image(Msg("yuv422", g.ravel()), "sensor_msgs/msg/Image")
    assert img is None and "yuv422" in why
    img, why = decode_ros_image(Msg("mono8", g.ravel()[:4]), "sensor_msgs/msg/Image")
    assert img is None and "does not match" in why


def test_viz_recording(scene, tmp_path):
    pytest.importorskip("rerun", reason="rerun-sdk not installed (optional extra indoorpose[viz])")
    d, frames, _, _ = scene
    folder = tmp_path / "frames"
    folder.mkdir()
    for k, img in enumerate(frames[:2]):
        cv2.imwrite(str(folder / f"f{k}.png"), img)
    rrd = tmp_path / "run.rrd"
    assert _track(d, folder, tmp_path / "t.tum", "--viz-save", str(rrd)) == 0
    assert rrd.stat().st_size > 1000


def test_open_source_kinds(scene, tmp_path):
    d, frames, _, _ = scene
    cv2.imwrite(str(tmp_path / "a.png"), frames[0])
    src = open_source(str(tmp_path))
    assert len(src) == 1 and "frame index / 30 fps" in src.description


def test_missing_camera_index_is_a_clear_error():
    with pytest.raises(ValueError, match="97: cannot open the camera"):
        open_source("97")


def test_memory_source_yields_its_frames_in_order_and_refuses_mismatched_lengths():
    from indoorpose.readers.sources import MemorySource

    images = [np.full((4, 4), k, np.uint8) for k in range(3)]
    src = MemorySource(images, [0.0, 0.5, 1.0])
    got = list(src)
    assert len(src) == 3 and [f.index for f in got] == [0, 1, 2] and [f.stamp_s for f in got] == [0.0, 0.5, 1.0]
    assert [f.name for f in got] == ["#0", "#1", "#2"] and all(f.image[0, 0] == k for k, f in enumerate(got))
    with pytest.raises(ValueError, match="3 images, 2 stamps"):
        MemorySource(images, [0.0, 1.0])
