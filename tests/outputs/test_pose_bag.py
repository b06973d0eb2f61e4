"""``track --out run.mcap|.db3|.bag``: the bag's topics, read back by rosbags and by evo; the pose covariance in
ROS order; the camera from a bag's CameraInfo; partial bags on interruption."""

import json

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from indoorpose.cli.main import main

pytest.importorskip("rosbags", reason="the bags extra")


@pytest.fixture(scope="module")
def walk_bag(tmp_path_factory):
    out = tmp_path_factory.mktemp("walkbag")
    assert main(["simulate", "walk", "--out", str(out), "--frames", "8", "--bag", "--quiet"]) == 0
    return out


def _messages(path):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out = {}
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for conn, ns, raw in reader.messages():
            out.setdefault(conn.topic, []).append((ns, reader.deserialize(raw, conn.msgtype)))
    return types, out


@pytest.mark.parametrize("name", ["run.mcap", "run.db3", "run.bag"])
def test_track_writes_a_bag_that_rosbags_and_evo_read(walk_bag, tmp_path, name, capsys):
    from evo.tools import file_interface
    from rosbags.rosbag1 import Reader as Ros1Reader
    from rosbags.rosbag2 import Reader as Ros2Reader

    from indoorpose.camera import Camera
    from indoorpose.outputs.pose_bag import UNKNOWN_VARIANCE
    from indoorpose.sitemap import SiteMap
    from indoorpose.trajectories import read_poses

    out = tmp_path / name
    common = [str(walk_bag / "bag"), "--topic", "/camera/image_raw", "--map", str(walk_bag / "site.yaml")]
    assert main(["track", *common, "--out", str(out), "--bag-images"]) == 0  # no --camera: the bag's CameraInfo
    err = capsys.readouterr().err
    assert "camera from the bag's CameraInfo: fx 1256.0" in err
    assert "topics: /indoorpose/pose 8, /tf 8, /indoorpose/markers 1, /indoorpose/image/compressed 8" in err
    assert main(["track", *common, "--camera", str(walk_bag / "camera.yaml"), "--out", str(tmp_path / "t.jsonl")]) == 0
    recs = [json.loads(line) for line in (tmp_path / "t.jsonl").read_text().splitlines()]
    types, msgs = _messages(out)
    assert types == {"/indoorpose/pose": "geometry_msgs/msg/PoseWithCovarianceStamped",
                     "/tf": "tf2_msgs/msg/TFMessage", "/indoorpose/markers": "visualization_msgs/msg/MarkerArray",
                     "/indoorpose/image/compressed": "sensor_msgs/msg/CompressedImage",
                     "/indoorpose/camera_info": "sensor_msgs/msg/CameraInfo"}
    site = SiteMap.load(walk_bag / "site.yaml")
    (_, arr), = msgs["/indoorpose/markers"]
    assert len(arr.markers) == 2 * len(site) and {m.header.frame_id for m in arr.markers} == {"map"}
    np.testing.assert_allclose([arr.markers[0].pose.position.x, arr.markers[0].pose.position.y,
                                arr.markers[0].pose.position.z], list(site)[0].center)
    # the poses: the same as the JSON lines of the same run, stamped with the frames' stamps
    poses = msgs["/indoorpose/pose"]
    assert len(poses) == len(recs) == 8
    for (ns, m), rec in zip(poses, recs):
        st = m.header.stamp
        assert m.header.frame_id == "map" and abs(st.sec + st.nanosec * 1e-9 - rec["t"]) < 1e-6
        assert abs(ns * 1e-9 - rec["t"]) < 1e-6
        p = m.pose.pose.position
        np.testing.assert_allclose([p.x, p.y, p.z], rec["camera_center"], atol=1e-6)
        q = m.pose.pose.orientation
        R = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
        np.testing.assert_allclose(R.T, rec["R_world_to_cam"], atol=1e-6)
        C = np.asarray(m.pose.covariance).reshape(6, 6)
        np.testing.assert_allclose(C[:3, :3], np.asarray(rec["covariance"])[:3, :3], rtol=1e-5,
                                   atol=1e-12)  # (JSON: 12 decimals)
        np.testing.assert_allclose(C, C.T, atol=1e-15)
        assert np.all(np.diag(C) > 0) and np.all(np.diag(C) < UNKNOWN_VARIANCE)
    # TF map -> camera is the same pose
    (_, tfm) = msgs["/tf"][3]
    (tr,) = tfm.transforms
    assert (tr.header.frame_id, tr.child_frame_id) == ("map", "camera_optical_frame")  # the images' frame_id
    np.testing.assert_allclose([tr.transform.translation.x, tr.transform.translation.y, tr.transform.translation.z],
                               recs[3]["camera_center"], atol=1e-6)
    tf_track = read_poses(out, topic="/tf:map.camera_optical_frame")
    np.testing.assert_allclose(tf_track.positions, [r["camera_center"] for r in recs], atol=1e-6)
    # the images: JPEGs of the frame size, with the camera beside them
    (_, img), (_, info) = msgs["/indoorpose/image/compressed"][0], msgs["/indoorpose/camera_info"][0]
    im = cv2.imdecode(np.asarray(img.data, np.uint8), cv2.IMREAD_COLOR)
    cam = Camera.load(walk_bag / "camera.yaml")
    assert img.format == "jpeg" and im.shape == (cam.height, cam.width,
                                                 3) and img.header.frame_id == "camera_optical_frame"
    K = info.k if hasattr(info, "k") else info.K
    np.testing.assert_allclose(np.asarray(K).reshape(3, 3), cam.K)
    # evo reads the pose topic
    with (Ros1Reader if name.endswith(".bag") else Ros2Reader)(out) as reader:
        theirs = file_interface.read_bag_trajectory(reader, "/indoorpose/pose")
    np.testing.assert_allclose(theirs.positions_xyz, [r["camera_center"] for r in recs], atol=1e-6)


def test_pose_covariance_in_ros_order_is_the_angles_carried_to_world_rotations(bc129_view):
    """Monte Carlo: angles drawn from the resection's covariance turn the camera by world rotation vectors whose
    covariance is the ROS block."""
    from indoorpose.geometry import matrix_from_angles_pok, world_rotation_jacobian_pok
    from indoorpose.localization.localize import Localizer

    site, cam, view = bc129_view
    res = Localizer(site, cam).locate(view.image)
    assert res.ok
    C = res.pose_covariance()
    a = res.resection.angles_phi_omega_kappa
    Ca = res.resection.covariance[3:, 3:]
    rng = np.random.default_rng(0)
    da = rng.multivariate_normal(np.zeros(3), Ca, 20000)
    M0 = matrix_from_angles_pok(a)
    rv = np.array([Rotation.from_matrix(matrix_from_angles_pok(a + d) @ M0.T).as_rotvec() for d in da])
    np.testing.assert_allclose(np.cov(rv.T), C[3:, 3:], rtol=0.05, atol=1e-3 * np.abs(C[3:, 3:]).max())
    np.testing.assert_allclose(C[:3, :3], res.resection.covariance[:3, :3])
    # the cross terms carry over too: position-rotation covariance = C_pa J^T
    J = world_rotation_jacobian_pok(a)
    np.testing.assert_allclose(C[:3, 3:], res.resection.covariance[:3, 3:] @ J.T)


def test_ros_covariance_marks_unknown_variances():
    from indoorpose.outputs.pose_bag import UNKNOWN_VARIANCE, ros_covariance

    c = np.full((6, 6), np.nan)
    c[:3, :3] = np.diag([0.01, 0.02, 0.03])
    out = ros_covariance(c).reshape(6, 6)
    np.testing.assert_allclose(np.diag(out), [0.01, 0.02, 0.03, UNKNOWN_VARIANCE, UNKNOWN_VARIANCE, UNKNOWN_VARIANCE])
    assert np.count_nonzero(out - np.diag(np.diag(out))) == 0


def test_bag_output_errors_and_partial_bags(walk_bag, tmp_path, capsys, monkeypatch):
    from indoorpose._io.bags import BagWriter

    common = [str(walk_bag / "bag"), "--topic", "/camera/image_raw", "--map", str(walk_bag / "site.yaml")]
    assert main(["track", *common, "--out", str(tmp_path / "t.tum"), "--bag-images"]) == 2
    assert "--bag-images needs a bag --out" in capsys.readouterr().err
    assert main(["track", str(walk_bag / "frames"), "--map", str(walk_bag / "site.yaml"), "--out",
                 str(tmp_path / "t.mcap")]) == 2
    assert "--camera CAMERA.yaml is needed" in capsys.readouterr().err
    # a ROS 2 bag folder: --out-format bag and a name without a suffix
    assert main(["track", *common, "--out", str(tmp_path / "runbag"), "--out-format", "bag", "--every", "4"]) == 0
    types, msgs = _messages(tmp_path / "runbag")
    assert (tmp_path / "runbag" / "metadata.yaml").exists() and len(msgs["/indoorpose/pose"]) == 2
    # an interrupted bag: the old file stays, what was written is kept as STEM.partial.SUFFIX
    (tmp_path / "old.mcap").write_bytes(b"previous run")
    w = BagWriter(tmp_path / "old.mcap")
    w.add_topic("/x", "std_msgs/msg/String")
    w.write("/x", 1, w.message("std_msgs/msg/String", data="hello"))
    partial = w.abort()
    assert (tmp_path / "old.mcap").read_bytes() == b"previous run" and partial.name == "old.partial.mcap"
    _, msgs = _messages(partial)
    assert msgs["/x"][0][1].data == "hello"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".old.mcap")]  # no temporaries left
    # a ROS 2 bag folder (no suffix) replaces an older one whole
    with BagWriter(tmp_path / "folderbag") as w:
        w.add_topic("/x", "std_msgs/msg/String")
        w.write("/x", 1, w.message("std_msgs/msg/String", data="a"))
    assert (tmp_path / "folderbag" / "metadata.yaml").exists()
    with pytest.raises(ValueError, match="a bag is .bag"):
        BagWriter(tmp_path / "x.zip")
