"""ROS 2 over DDS: wire bytes against rosbags' encoder, rmw names, QoS against what ROS 2 tools request, the REP 105
frames, and the node end to end on loopback (ros2 play -> ros2 node -> a subscriber)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

pytest.importorskip("cyclonedds")

# DDS participants find each other on the machine: these tests run one after another in one test process
# (ONE_PROCESS in tests/conftest.py)

from indoorpose.dds.messages import MessageTypes  # noqa: E402
from indoorpose.dds.names import check_topic, dds_topic, dds_type, ros_type  # noqa: E402
from indoorpose.dds.qos import DEFAULT, LATCHED, ROS_TOOL_REQUESTS, SENSOR_DATA, TF, TF_STATIC, QosProfile, compatible  # noqa: E402
from indoorpose.robot_frames import (  # noqa: E402
    Pose,
    RobotFrames,
    base_pose,
    compose,
    fix_output,
    invert,
    map_to_odom,
)

MOUNT = Pose.from_quaternion([0.25, 0.0, 1.2], [0.5, -0.5, 0.5, -0.5])


def _node_messages():
    from indoorpose._io.bags import MessageBuilder
    from indoorpose.ros2_node import NodeConfig, NodeStats, diagnostics_message
    from indoorpose.ros_messages import marker_array, pose_message, tf_message
    from indoorpose.sim.sites import bc129_site

    types = MessageTypes()
    b = MessageBuilder(types.typestore)
    cam = Pose(np.array([1.0, 2.0, 1.5]), Rotation.from_euler("xyz", [0.1, -0.2, 0.3]).as_matrix())
    out = fix_output(cam, np.diag([1e-4, 2e-4, 3e-4, 1e-5, 2e-5, 3e-5]), RobotFrames(base_to_camera=MOUNT),
                     "camera_optical_frame", "map-base")
    stats = NodeStats(received=10, tracked=9, located=8)
    return types, {
        "geometry_msgs/msg/PoseWithCovarianceStamped": pose_message(b, out, 1700000000.25, "map"),
        "tf2_msgs/msg/TFMessage": tf_message(b, 1700000000.25, out.transforms + [("base_link", "cam", MOUNT)]),
        "visualization_msgs/msg/MarkerArray": marker_array(b, bc129_site(), 1700000000.0, "map"),
        "diagnostic_msgs/msg/DiagnosticArray": diagnostics_message(b, stats, True, [0.0, 1.0], NodeConfig(),
                                                                   1700000001.0),
    }


@pytest.mark.parametrize("msgtype", ["geometry_msgs/msg/PoseWithCovarianceStamped", "tf2_msgs/msg/TFMessage",
                                     "visualization_msgs/msg/MarkerArray", "diagnostic_msgs/msg/DiagnosticArray"])
def test_wire_bytes_equal_cyclone_codec_of_the_announced_type(msgtype):
    types, msgs = _node_messages()
    msg = msgs[msgtype]
    wire = types.serialize(msg, msgtype)  # rosbags' CDR: what the node writes
    assert wire[:4] == b"\x00\x01\x00\x00"  # CDR little endian, XCDR1
    assert wire == types.cyclone_bytes(msg, msgtype)  # Cyclone DDS's own encoder of the announced IDL struct
    back = types.cyclone_decode(wire, msgtype)
    assert types.serialize(back, msgtype) == wire


def test_image_bytes_and_round_trip():
    types = MessageTypes()
    ts = types.typestore.types
    img = ts["sensor_msgs/msg/Image"](
        header=ts["std_msgs/msg/Header"](stamp=ts["builtin_interfaces/msg/Time"](sec=5, nanosec=7), frame_id="cam"),
        height=4, width=6, encoding="mono8", is_bigendian=0, step=6, data=np.arange(24, dtype=np.uint8))
    wire = types.serialize(img, "sensor_msgs/msg/Image")
    assert wire == types.cyclone_bytes(img, "sensor_msgs/msg/Image")
    np.testing.assert_array_equal(types.cyclone_decode(wire, "sensor_msgs/msg/Image").data, np.arange(24))


def test_rmw_names():
    assert dds_topic("/camera/image_raw") == "rt/camera/image_raw"
    assert dds_topic("tf") == "rt/tf"
    assert dds_type("sensor_msgs/msg/Image") == "sensor_msgs::msg::dds_::Image_"
    assert ros_type("geometry_msgs::msg::dds_::PoseWithCovarianceStamped_") == \
        "geometry_msgs/msg/PoseWithCovarianceStamped"
    assert ros_type("not_a_ros_type") is None
    for bad in ("/a//b", "/1abc", "/a b", "/a/"):
        with pytest.raises(ValueError, match="not a ROS 2 topic name"):
            check_topic(bad)
    with pytest.raises(ValueError, match="package/msg/Name"):
        dds_type("Image")


def test_offered_qos_matches_what_ros_tools_request():
    from indoorpose.ros2_node import NODE_TOPICS

    offered = {NODE_TOPICS["pose"]: DEFAULT, NODE_TOPICS["tf"]: TF, NODE_TOPICS["tf_static"]: TF_STATIC,
               NODE_TOPICS["markers"]: LATCHED, NODE_TOPICS["diagnostics"]: DEFAULT,
               NODE_TOPICS["initialpose"]: LATCHED}
    for topic, requests in ROS_TOOL_REQUESTS.items():
        for tool, req in requests:
            assert compatible(offered[topic], req), (topic, tool)
    # the rule itself: a best-effort offer never reaches a reliable request, volatile never a transient local one
    assert not compatible(SENSOR_DATA, DEFAULT)
    assert not compatible(DEFAULT, QosProfile("reliable", "transient_local", 1))
    assert compatible(DEFAULT, SENSOR_DATA)  # the node's image subscription takes reliable cameras too


def test_base_pose_covariance_by_monte_carlo():
    rng = np.random.default_rng(3)
    cam = Pose(rng.normal(size=3), Rotation.random(random_state=4).as_matrix())
    C = np.diag([1e-4, 2e-4, 3e-4, 1e-5, 2e-5, 3e-5])
    base, Cb = base_pose(cam, C, MOUNT)
    np.testing.assert_allclose(compose(base, MOUNT).t, cam.t, atol=1e-12)
    L = np.linalg.cholesky(C)
    draws = []
    for e in (L @ rng.normal(size=(6, 4000))).T:
        moved = Pose(cam.t + e[:3], Rotation.from_rotvec(e[3:]).as_matrix() @ cam.R)
        b2, _ = base_pose(moved, C, MOUNT)
        draws.append(np.r_[b2.t - base.t, Rotation.from_matrix(b2.R @ base.R.T).as_rotvec()])
    emp = np.cov(np.array(draws).T)
    np.testing.assert_allclose(np.diag(emp), np.diag(Cb), rtol=0.08)


def test_map_odom_composes_to_the_fix():
    rng = np.random.default_rng(5)
    fix = Pose(rng.normal(size=3), Rotation.random(random_state=6).as_matrix())
    odom_base = Pose(rng.normal(size=3), Rotation.random(random_state=7).as_matrix())
    m_o = map_to_odom(fix, odom_base)
    got = compose(m_o, odom_base)
    np.testing.assert_allclose(got.t, fix.t, atol=1e-12)
    np.testing.assert_allclose(got.R, fix.R, atol=1e-12)
    out = fix_output(compose(fix, MOUNT), np.eye(6) * 1e-4, RobotFrames(base_to_camera=MOUNT), "cam", "map-odom",
                     odom_base)
    assert [(p, c) for p, c, _ in out.transforms] == [("map", "odom")]
    np.testing.assert_allclose(compose(out.transforms[0][2], odom_base).t, fix.t, atol=1e-9)
    with pytest.raises(ValueError, match="map-odom needs"):
        fix_output(fix, np.eye(6), RobotFrames(), "cam", "map-odom")
    np.testing.assert_allclose(invert(invert(fix)).t, fix.t)


def test_robot_file_errors_name_the_field(tmp_path):
    p = tmp_path / "robot.yaml"
    p.write_text("base_to_camera: {translation: [0.25, 0, 1.2], rotation: [0.5, -0.5, 0.5, -0.5]}\n")
    frames = RobotFrames.load(p)
    assert frames.base_frame == "base_link" and frames.camera("cam_hdr") == "cam_hdr"
    np.testing.assert_allclose(frames.base_to_camera.t, [0.25, 0, 1.2])
    for text, msg in (("base_to_camera: {translation: [1, 2]}\n", "base_to_camera.translation"),
                      ("base_to_camera: {translation: [1, 2, 3], rotation: [0, 0, 0, 2]}\n", "norm 1"),
                      ("camera: x\n", "unknown field"),
                      ("map_frame: /map\n", "not a tf2 frame id"),
                      ("base_frame: map\n", "must differ")):
        p.write_text(text)
        with pytest.raises(Exception, match=msg):
            RobotFrames.load(p)


def test_rectified_topic_uses_p_without_distortion():
    from indoorpose.readers.sources import camera_from_info, is_rectified_topic

    types = MessageTypes()
    ts = types.typestore.types
    K = [800.0, 0, 640, 0, 800, 360, 0, 0, 1]
    P = [700.0, 0, 630, 0, 0, 700, 350, 0, 0, 0, 1, 0]
    info = ts["sensor_msgs/msg/CameraInfo"](
        header=ts["std_msgs/msg/Header"](stamp=ts["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="c"),
        height=720, width=1280, distortion_model="plumb_bob", d=np.array([-0.3, 0.1, 0, 0, 0.0]), k=np.array(K),
        r=np.eye(3).ravel(), p=np.array(P), binning_x=0, binning_y=0,
        roi=ts["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
    assert is_rectified_topic("/cam/image_rect") and is_rectified_topic("/cam/image_rect_color/compressed")
    assert not is_rectified_topic("/cam/image_raw")
    cam, warn = camera_from_info(info, "/cam/image_rect", "test")
    assert cam.fx == 700 and cam.cy == 350 and not np.any(cam.dist) and "not applied again" in warn
    raw, warn = camera_from_info(info, "/cam/image_raw", "test")
    assert raw.fx == 800 and raw.dist[0] == -0.3 and warn == ""
    info.distortion_model, info.d = "equidistant", np.array([0.05, -0.01, 0.002, -0.0005])
    fish, _ = camera_from_info(info, "/cam/image_raw", "test")  # a fisheye camera driver's CameraInfo
    assert fish.model == "equidistant" and fish.dist == (0.05, -0.01, 0.002, -0.0005)


# --- end to end on loopback -------------------------------------------------------------------------------------

def _wait_listening(node, timeout_s: float = 90.0) -> list[str]:
    """The node's stderr lines up to the one saying it listens (it is then ready: warmed up, subscribed), however
    long a loaded machine takes to get there; the lines read are returned to be joined with the rest."""
    lines, deadline = [], time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = node.stderr.readline()
        if not line:
            break
        lines.append(line)
        if "listening to" in line:
            return lines
    raise AssertionError("the node never said it listens: " + "".join(lines))


def _cli(*args, **kw):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env.pop("CYCLONEDDS_URI", None)
    return subprocess.Popen([sys.executable, "-m", "indoorpose", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, **kw)


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    d = tmp_path_factory.mktemp("walk")
    subprocess.run([sys.executable, "-m", "indoorpose", "simulate", "walk", "--out", str(d), "--frames", "40",
                    "--bag", "--quiet"], check=True, capture_output=True)
    (d / "robot.yaml").write_text("base_to_camera: {translation: [0.25, 0.0, 1.2], rotation: [0.5, -0.5, 0.5, -0.5]}\n")
    return d


@pytest.mark.slow
def test_track_bag_frames_follow_rep_105(walk, tmp_path):
    from rosbags.highlevel import AnyReader

    def topics(out, *extra):
        subprocess.run([sys.executable, "-m", "indoorpose", "track", str(walk / "bag"), "--topic", "/camera/image_raw",
                        "--map", str(walk / "site.yaml"), "--out", str(out), "--end", "0.3", "--quiet", *extra],
                       check=True, capture_output=True)
        seen = {}
        with AnyReader([out]) as r:
            for c, _, raw in r.messages():
                m = r.deserialize(raw, c.msgtype)
                if c.msgtype == "tf2_msgs/msg/TFMessage":
                    seen.setdefault(c.topic, set()).update((t.header.frame_id, t.child_frame_id) for t in m.transforms)
                elif c.topic == "/indoorpose/pose":
                    seen.setdefault(c.topic, set()).add(m.header.frame_id)
        return seen

    with_robot = topics(tmp_path / "a.mcap", "--robot", str(walk / "robot.yaml"))
    assert with_robot == {"/indoorpose/pose": {"map"}, "/tf": {("map", "base_link")},
                          "/tf_static": {("base_link", "camera_optical_frame")}}
    bare = topics(tmp_path / "b.mcap")  # no robot file: the optical frame's pose, named as the images name it
    assert bare == {"/indoorpose/pose": {"map"}, "/tf": {("map", "camera_optical_frame")}}
    none = topics(tmp_path / "c.mcap", "--robot", str(walk / "robot.yaml"), "--tf", "none")
    assert "/tf" not in none and none["/tf_static"] == {("base_link", "camera_optical_frame")}


@pytest.mark.slow
def test_play_node_subscriber_end_to_end(walk, tmp_path):
    from indoorpose.dds.bus import Bus
    from indoorpose.trajectories import read_tum

    domain = "37"
    bus = Bus(domain, loopback=True)
    poses = bus.subscription("/indoorpose/pose", "geometry_msgs/msg/PoseWithCovarianceStamped", DEFAULT)
    tfs = bus.subscription("/tf", "tf2_msgs/msg/TFMessage", TF)
    static = bus.subscription("/tf_static", "tf2_msgs/msg/TFMessage", QosProfile("reliable", "transient_local", 10))
    init = bus.subscription("/initialpose", "geometry_msgs/msg/PoseWithCovarianceStamped",
                            QosProfile("reliable", "transient_local", 1))
    diag = bus.subscription("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", DEFAULT)
    node = _cli("ros2", "node", "--map", str(walk / "site.yaml"), "--robot", str(walk / "robot.yaml"),
                "--camera", str(walk / "camera.yaml"), "--initialpose", "--frames", "40", "--duration", "60",
                    "--loopback", "--domain", domain)
    time.sleep(2.5)
    play = _cli("ros2", "play", str(walk / "bag"), "--topic", "/camera/image_raw", "--topic", "/camera/camera_info",
                "--rate", "0.25", "--loopback", "--domain", domain)
    got = {"pose": [], "tf": [], "static": [], "init": [], "diag": []}
    end = time.monotonic() + 60
    while node.poll() is None and time.monotonic() < end:
        for key, sub in (("pose", poses), ("tf", tfs), ("static", static), ("init", init), ("diag", diag)):
            got[key] += [r.msg for r in sub.take(timeout_s=0.02)]
    play.wait(30)
    out, err = node.communicate(timeout=30)
    for key, sub in (("pose", poses), ("tf", tfs), ("static", static), ("init", init), ("diag", diag)):
        got[key] += [r.msg for r in sub.take(timeout_s=0.3)]
    assert node.returncode == 0, err
    assert len(got["pose"]) >= 30, err  # the first frames may be dropped while the first one is tracked
    # the same code path as track: the poses equal track's on the same bag (within 1 mm: a frame dropped at the start
    # changes which frames are keyframes)
    track_out = tmp_path / "t.mcap"
    subprocess.run([sys.executable, "-m", "indoorpose", "track", str(walk / "bag"), "--topic", "/camera/image_raw",
                    "--map", str(walk / "site.yaml"), "--robot", str(walk / "robot.yaml"), "--out", str(track_out),
                    "--quiet"], check=True, capture_output=True)
    from rosbags.highlevel import AnyReader

    tracked = {}
    with AnyReader([track_out]) as r:
        for c, _, raw in r.messages([c for c in r.connections if c.topic == "/indoorpose/pose"]):
            m = r.deserialize(raw, c.msgtype)
            tracked[(m.header.stamp.sec, m.header.stamp.nanosec)] = m.pose.pose.position
    truth = read_tum(walk / "groundtruth.tum")
    for m in got["pose"]:
        key = (m.header.stamp.sec, m.header.stamp.nanosec)
        p = m.pose.pose.position
        q = tracked[key]
        assert abs(p.x - q.x) + abs(p.y - q.y) + abs(p.z - q.z) < 1e-3
        # base_link from the truth's camera pose through the mounting: within 1 cm
        k = int(np.argmin(abs(truth.stamps - (key[0] + key[1] * 1e-9))))
        cam = Pose(truth.positions[k], truth.R_world_to_cam()[k].T)
        base = compose(cam, invert(MOUNT))
        assert np.linalg.norm(np.array([p.x, p.y, p.z]) - base.t) < 0.01
    # REP 105: one parent per frame; map -> base_link equals the published pose
    parents = {}
    for msg in got["tf"] + got["static"]:
        for t in msg.transforms:
            parents.setdefault(t.child_frame_id, set()).add(t.header.frame_id)
    assert parents == {"base_link": {"map"}, "camera_optical_frame": {"base_link"}}
    last_tf = got["tf"][-1].transforms[0]
    last_pose = [m for m in got["pose"] if m.header.stamp == last_tf.header.stamp][0]
    assert abs(last_tf.transform.translation.x - last_pose.pose.pose.position.x) < 1e-12
    assert len(got["init"]) == 1
    assert got["diag"] and got["diag"][-1].status[0].name == "indoorpose: localization"


def test_node_without_camera_info_says_so_and_stops(walk):
    node = _cli("ros2", "node", "--map", str(walk / "site.yaml"), "--duration", "3.5", "--loopback", "--domain", "38")
    out, err = node.communicate(timeout=60)
    assert node.returncode == 1
    assert "no CameraInfo on /camera/camera_info after 2 s" in err


def test_node_sigint_exits_130_and_unknown_encoding_is_counted(walk):
    from indoorpose.dds.bus import Bus

    domain = "39"
    node = _cli("ros2", "node", "--map", str(walk / "site.yaml"), "--camera", str(walk / "camera.yaml"),
                "--duration", "60", "--loopback", "--domain", domain)
    bus = Bus(domain, loopback=True)
    ts = bus.types.typestore.types
    pub = bus.publisher("/camera/image_raw", "sensor_msgs/msg/Image", SENSOR_DATA)
    head = _wait_listening(node)
    time.sleep(1.0)  # discovery of the publisher by the node's subscription
    for k in range(5):
        pub.publish(ts["sensor_msgs/msg/Image"](
            header=ts["std_msgs/msg/Header"](stamp=ts["builtin_interfaces/msg/Time"](sec=k + 1, nanosec=0),
                                             frame_id="c"),
            height=16, width=16, encoding="yuv422", is_bigendian=0, step=32, data=np.zeros(512, np.uint8)))
        time.sleep(0.2)
    time.sleep(1.0)
    node.send_signal(signal.SIGINT)
    out, err = node.communicate(timeout=30)
    err = "".join(head) + err
    assert node.returncode == 130, err
    assert "rejected" in err and " 0 rejected" not in err


def test_latched_site_map_reaches_a_late_subscriber(walk):
    from indoorpose.dds.bus import Bus

    domain = "40"
    node = _cli("ros2", "node", "--map", str(walk / "site.yaml"), "--camera", str(walk / "camera.yaml"),
                "--duration", "8", "--loopback", "--domain", domain)
    time.sleep(3.0)  # the map was published before this subscriber existed
    bus = Bus(domain, loopback=True)
    sub = bus.subscription("/indoorpose/markers", "visualization_msgs/msg/MarkerArray", LATCHED)
    got = []
    end = time.monotonic() + 4
    while not got and time.monotonic() < end:
        got = sub.take(timeout_s=0.2)
    node.send_signal(signal.SIGTERM)
    node.communicate(timeout=30)
    assert got and len(got[0].msg.markers) == 2 * 44


def test_foxglove_recording_uses_the_bag_types_and_evaluate_reads_it(walk, tmp_path):
    from indoorpose.trajectories import read_tum
    from indoorpose.trajectories.bags import bag_topics, read_bag_poses

    rec = tmp_path / "fox.mcap"
    subprocess.run([sys.executable, "-m", "indoorpose", "track", str(walk / "frames"), "--map", str(walk / "site.yaml"),
                    "--camera", str(walk / "camera.yaml"), "--foxglove-mcap", str(rec), "--quiet"],
                   check=True, capture_output=True)
    assert bag_topics(rec) == {"/tf": "tf2_msgs/msg/TFMessage",
                               "/indoorpose/pose": "geometry_msgs/msg/PoseWithCovarianceStamped"}
    est = read_bag_poses(rec, "/indoorpose/pose")
    truth = read_tum(walk / "groundtruth.tum")
    for t, p in zip(est.stamps, est.positions):
        k = int(np.argmin(abs(truth.stamps - t)))
        assert abs(truth.stamps[k] - t) < 1e-6 and np.linalg.norm(p - truth.positions[k]) < 0.01
    tf_track = read_bag_poses(rec, "/tf:map.camera_optical_frame")
    np.testing.assert_allclose(tf_track.positions, est.positions, atol=1e-9)


def _walk_images(walk):
    from indoorpose._io.images import read_image

    paths = sorted((walk / "frames").iterdir())
    return [(float(p.stem), read_image(p)[0]) for p in paths]


def _publish(pub, ts, images, fps):
    for stamp, img in images:
        ns = int(round(stamp * 1e9))
        pub.publish(ts["sensor_msgs/msg/Image"](
            header=ts["std_msgs/msg/Header"](stamp=ts["builtin_interfaces/msg/Time"](sec=ns // 10**9,
                                                                                     nanosec=ns % 10**9),
                                             frame_id="camera_optical_frame"),
            height=img.shape[0], width=img.shape[1], encoding="mono8", is_bigendian=0, step=img.shape[1],
            data=img.ravel()))
        time.sleep(1 / fps)


def _final_counts(err: str) -> dict:
    import re

    line = [x for x in err.splitlines() if "frames received" in x][-1]
    return {k: int(v) for v, k in re.findall(r"(\d+) (?:frames )?(received|tracked|located|dropped|rejected)", line)}


@pytest.mark.parametrize("case", ["burst at 60 fps", "camera stops and restarts"])
@pytest.mark.slow
def test_node_faults_newest_first_and_restart(walk, case):
    from indoorpose.dds.bus import Bus

    domain = "41" if case.startswith("burst") else "42"
    node = _cli("ros2", "node", "--map", str(walk / "site.yaml"), "--camera", str(walk / "camera.yaml"),
                "--duration", "12" if case.startswith("burst") else "14", "--loopback", "--domain", domain)
    bus = Bus(domain, loopback=True)
    ts = bus.types.typestore.types
    pub = bus.publisher("/camera/image_raw", "sensor_msgs/msg/Image", SENSOR_DATA)
    # a deep history: the poses pile up while this thread publishes
    poses = bus.subscription("/indoorpose/pose", "geometry_msgs/msg/PoseWithCovarianceStamped",
                             QosProfile("reliable", "volatile", 1000))
    images = _walk_images(walk)
    end = time.monotonic() + 8
    while not pub.matched() and time.monotonic() < end:
        time.sleep(0.1)
    time.sleep(0.5)
    if case.startswith("burst"):
        _publish(pub, ts, images, fps=60)  # faster than frames are tracked: the newest is taken
    else:
        _publish(pub, ts, images[:20], fps=8)
        time.sleep(3.0)  # the camera stops
        _publish(pub, ts, images[20:], fps=8)  # and restarts
    got = []
    t_end = time.monotonic() + 20
    while node.poll() is None and time.monotonic() < t_end:
        got += [r.msg for r in poses.take(timeout_s=0.1)]
    _, err = node.communicate(timeout=30)
    got += [r.msg for r in poses.take(timeout_s=0.3)]
    counts = _final_counts(err)
    assert node.returncode == 0, err
    assert counts["received"] == len(images) and counts["rejected"] == 0, err
    assert counts["tracked"] + counts["dropped"] == counts["received"], err
    assert counts["located"] == counts["tracked"] == len(got), err
    stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in got]
    assert stamps == sorted(stamps) and abs(stamps[-1] - images[-1][0]) < 1e-6  # the last frame is never dropped
    if case.startswith("burst"):
        assert counts["dropped"] > 0, err
    else:
        assert counts["dropped"] == 0 and counts["tracked"] == len(images), err


@given(st.integers(0, 2**32 - 1))
@settings(max_examples=200, deadline=None)
def test_quaternion_from_matrix_matches_scipy(seed):
    from indoorpose.geometry import matrix_from_quaternion, quaternion_from_matrix

    R = Rotation.random(random_state=seed).as_matrix()
    if seed % 4 == 0:  # near the half turns, where the trace is near -1
        R = Rotation.from_rotvec(np.pi * np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
                                 * (1 - 1e-9 * (seed % 7))).as_matrix()
    q = quaternion_from_matrix(R)
    ref = Rotation.from_matrix(R).as_quat()
    ref = -ref if ref[3] < 0 else ref
    assert q[3] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-12
    np.testing.assert_allclose(q if np.dot(q, ref) >= 0 else -q, ref, atol=1e-9)
    np.testing.assert_allclose(matrix_from_quaternion(q), R, atol=1e-12)


def test_camera_info_p_is_the_rectified_projection():
    import cv2

    from indoorpose._io.bags import MessageBuilder
    from indoorpose.camera import Camera
    from indoorpose.ros_messages import camera_info

    cam = Camera(1256.0, 1252.0, 694.0, 373.0, (-0.18, 0.09, 0.0008, -0.0006, -0.015), 1296, 730)
    types = MessageTypes()
    b = MessageBuilder(types.typestore)
    info = camera_info(b, cam, b.header(1.0, "camera_optical_frame"), 1296, 730)
    P = np.asarray(info.p).reshape(3, 4)
    Kp, _ = cv2.getOptimalNewCameraMatrix(cam.K, cam.dist_coeffs, (1296, 730), 0.0)
    np.testing.assert_allclose(P[:, :3], Kp)
    assert not np.allclose(P[:, :3], cam.K)  # a distorted camera's P is not [K | 0]
    pin = Camera(1256.0, 1252.0, 694.0, 373.0, (), 1296, 730)
    np.testing.assert_allclose(pin.rectified_projection(), np.hstack([pin.K, np.zeros((3, 1))]))
    # the rectified topic then reads that P back as its camera, without distortion
    from indoorpose.readers.sources import camera_from_info

    rect, warn = camera_from_info(info, "/camera/image_rect", "test")
    assert rect.fx == P[0, 0] and not rect.has_distortion and warn
