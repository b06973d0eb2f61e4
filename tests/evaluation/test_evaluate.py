"""indoorpose evaluate: known errors, association, alignment, rotation error and RPE, every input format, each
cross-checked against evo's Python API on the same files."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from indoorpose._io import FileFormatError
from indoorpose.cli.main import main
from indoorpose.evaluation.association import associate, matching_time_indices
from indoorpose.evaluation.evaluate import EvaluationConfig, evaluate_poses, umeyama
from indoorpose.trajectories import PoseTrack, read_poses, write_tum

evo = pytest.importorskip("evo", reason="evo is a test dependency")


def _path(t):
    return np.column_stack([2 + 1.5 * np.cos(0.3 * t), 3 + np.sin(0.2 * t), 1.2 + 0.1 * np.sin(t)])


def _rot(t):
    """A smooth camera-to-world rotation along the path."""
    return Rotation.from_euler("zyx", np.column_stack([0.3 * t, 0.2 * np.sin(0.5 * t), 0.1 * np.cos(0.7 * t)]))


def _files(tmp_path, rng, noise=0.04, n_truth=300, every=3, rot_noise=0.01):
    t_ref = 100.0 + np.arange(n_truth) / 30.0
    P = _path(t_ref)
    write_tum(tmp_path / "truth.tum", t_ref, P, _rot(t_ref).inv().as_matrix())
    t_est = t_ref[::every] + rng.uniform(-0.003, 0.003, len(t_ref[::every]))
    E = _path(t_est) + rng.normal(0, noise, (len(t_est), 3))
    Re = Rotation.from_rotvec(rng.normal(0, rot_noise, (len(t_est), 3))) * _rot(t_est)
    write_tum(tmp_path / "est.tum", t_est, E, Re.inv().as_matrix())
    return t_ref, P, t_est, E, Re


def _evo_errors(ref, est, align="none", rpe=None, max_diff=0.01, offset=0.0):
    """evo_ape (translation and rotation angle) and evo_rpe on two evo trajectories."""
    from evo.core import metrics, sync

    ref, est = sync.associate_trajectories(ref, est, max_diff=max_diff, offset_2=offset)
    if align in ("se3", "sim3"):
        est.align(ref, correct_scale=align == "sim3")
    elif align == "origin":
        est.align_origin(ref)
    out = {"n": ref.num_poses}
    for key, rel in (("t", metrics.PoseRelation.translation_part), ("r", metrics.PoseRelation.rotation_angle_deg)):
        ape = metrics.APE(rel)
        ape.process_data((ref, est))
        out[key] = ape.get_all_statistics()
        if rpe is not None:
            delta, unit, all_pairs = rpe
            m = metrics.RPE(rel, delta, metrics.Unit.frames if unit == "frames" else metrics.Unit.meters,
                            all_pairs=all_pairs)
            m.process_data((ref, est))
            out["rpe_" + key] = m.get_all_statistics()
            out["rpe_n"] = len(m.error)
    return out


def _assert_like_evo(ev, theirs, rel=1e-9):
    stats = ("rmse", "mean", "median", "std", "min", "max")
    assert ev.n_matched - ev.n_failed == theirs["n"]
    for k in stats:
        assert ev.stats[f"{k}_m"] == pytest.approx(theirs["t"][k], rel=rel, abs=1e-12), k
        assert ev.stats[f"rot_{k}_deg"] == pytest.approx(theirs["r"][k], rel=rel, abs=1e-9), k
    if "rpe_t" in theirs:
        assert ev.rpe["n_pairs"] == theirs["rpe_n"]
        for k in stats:
            assert ev.rpe[f"trans_{k}_m"] == pytest.approx(theirs["rpe_t"][k], rel=rel, abs=1e-12), k
            assert ev.rpe[f"rot_{k}_deg"] == pytest.approx(theirs["rpe_r"][k], rel=rel, abs=1e-9), k


def _tum(path):
    from evo.tools import file_interface

    return file_interface.read_tum_trajectory_file(str(path))


@pytest.mark.parametrize("align", ["none", "se3", "sim3", "origin"])
def test_ape_translation_and_rotation_match_evo(tmp_path, align):
    rng = np.random.default_rng(2)
    t_ref, P, t_est, E, Re = _files(tmp_path, rng)
    if align != "none":  # put the estimate in another frame (and scale) so the alignment has work to do
        G = Rotation.from_euler("z", 0.4)
        s = 1.3 if align == "sim3" else 1.0
        write_tum(tmp_path / "est.tum", t_est, s * G.apply(E) + [1.0, -2.0, 0.5], (G * Re).inv().as_matrix())
    ours = evaluate_poses(read_poses(tmp_path / "est.tum"), read_poses(tmp_path / "truth.tum"),
                          EvaluationConfig(align=align))
    theirs = _evo_errors(_tum(tmp_path / "truth.tum"), _tum(tmp_path / "est.tum"), align)
    assert ours.n_matched == len(t_est)
    _assert_like_evo(ours, theirs)
    # the frame was undone (--align origin carries the first pose's own error to every pose)
    assert ours.stats["rmse_m"] < (0.2 if align == "origin" else 0.08)
    assert 0.8 < ours.stats["rot_rmse_deg"] < (2.0 if align == "origin" else 1.2)  # 0.01 rad an axis: 0.99 deg


@pytest.mark.parametrize("delta, unit, all_pairs", [(1, "frames", False), (7, "frames", False), (3, "frames", True),
                                                    (0.5, "m", False), (0.5, "m", True)])
def test_rpe_matches_evo(tmp_path, delta, unit, all_pairs):
    rng = np.random.default_rng(4)
    _files(tmp_path, rng, noise=0.01, every=2)
    ours = evaluate_poses(read_poses(tmp_path / "est.tum"), read_poses(tmp_path / "truth.tum"),
                          EvaluationConfig(rpe_delta=delta, rpe_unit=unit, rpe_all_pairs=all_pairs))
    theirs = _evo_errors(_tum(tmp_path / "truth.tum"), _tum(tmp_path / "est.tum"), rpe=(delta, unit, all_pairs))
    _assert_like_evo(ours, theirs)
    assert ours.rpe["n_pairs"] >= 8


def test_rpe_of_a_known_drift():
    """An estimate whose heading drifts 1 degree per frame: every 1-frame RPE is exactly 1 degree."""
    n = 50
    t = np.arange(n, dtype=float)
    yaw = np.radians(np.arange(n))
    truth = PoseTrack("truth", t, np.column_stack([t, np.zeros(n), np.zeros(n)]), Rotation.identity(n).as_quat())
    est = PoseTrack("est", t, truth.positions.copy(), Rotation.from_euler("z", yaw[:, None]).as_quat())
    ev = evaluate_poses(est, truth, EvaluationConfig(rpe_delta=1))
    assert ev.rpe["n_pairs"] == n - 1
    assert ev.rpe["rot_min_deg"] == pytest.approx(1.0) and ev.rpe["rot_max_deg"] == pytest.approx(1.0)
    assert ev.stats["rot_max_deg"] == pytest.approx(n - 1)
    # the estimate's frame turns, so its 1 m step is seen sideways by the truth's: |E_t| = |R_i^T d - d|
    assert ev.rpe["trans_max_m"] == pytest.approx(2 * np.sin(np.radians(n - 2) / 2), rel=1e-9)
    with pytest.raises(ValueError, match="gives no pose pair"):
        evaluate_poses(est, truth, EvaluationConfig(rpe_delta=100, rpe_unit="m"))


@settings(max_examples=80, deadline=None)
@given(st.lists(st.integers(0, 60), min_size=1, max_size=30),
       st.lists(st.integers(0, 60), min_size=1, max_size=30),
       st.booleans(), st.booleans(), st.integers(0, 6), st.integers(-3, 3))
def test_association_is_evos(a, b, sort_a, sort_b, k, off):
    """The same pairs as evo's matching_time_indices and associate_trajectories, for sorted, unsorted and repeated
    stamps (on a 0.25 s grid, so ties stay ties)."""
    from evo.core import sync
    from evo.core.trajectory import PoseTrajectory3D

    ta = np.array(sorted(a) if sort_a else a, float) * 0.25
    tb = np.array(sorted(b) if sort_b else b, float) * 0.25
    max_diff, offset = k * 0.25 + 0.125, off * 0.25
    i1, i2 = matching_time_indices(ta, tb, max_diff, offset)
    e1, e2 = sync.matching_time_indices(ta, tb, max_diff, offset)
    assert i1.tolist() == list(e1) and i2.tolist() == list(e2)
    # associate(ref, est) pairs the poses associate_trajectories(ref, est) keeps: the positions carry the indices
    def traj(t):
        return PoseTrajectory3D(np.column_stack([np.arange(len(t)), np.zeros((len(t), 2))]).astype(float),
                                np.tile([1.0, 0, 0, 0], (len(t), 1)), t)

    i_ref, i_est = associate(ta, tb, max_diff, offset)
    try:
        r, e = sync.associate_trajectories(traj(ta), traj(tb), max_diff=max_diff, offset_2=offset)
    except sync.SyncException:
        assert len(i_ref) == 0
        return
    assert i_ref.tolist() == r.positions_xyz[:, 0].astype(int).tolist()
    assert i_est.tolist() == e.positions_xyz[:, 0].astype(int).tolist()


def test_tum_with_repeated_and_unsorted_stamps_as_evo(tmp_path, capsys):
    """The TUM benchmark's own ground truth repeats stamps: evaluated as evo does, with a warning saying how many."""
    rng = np.random.default_rng(6)
    _files(tmp_path, rng)
    rows = (tmp_path / "truth.tum").read_text().splitlines()
    body = rows[1:]
    body.insert(40, body[39])  # a repeated stamp
    body.insert(120, body[119])
    body[200], body[201] = body[201], body[200]  # two rows out of order
    (tmp_path / "truth.tum").write_text("\n".join([rows[0], *body]) + "\n")
    truth = read_poses(tmp_path / "truth.tum")
    assert any("2 of 302 poses repeat the stamp before them (the first at line 42)" in n for n in truth.notes)
    assert any("1 of 302 poses go back in time" in n for n in truth.notes)
    ours = evaluate_poses(read_poses(tmp_path / "est.tum"), truth, EvaluationConfig(rpe_delta=2))
    _assert_like_evo(ours, _evo_errors(_tum(tmp_path / "truth.tum"), _tum(tmp_path / "est.tum"),
                                       rpe=(2, "frames", False)))
    assert main(["evaluate", str(tmp_path / "est.tum"), "--truth", str(tmp_path / "truth.tum")]) == 0
    err = capsys.readouterr().err
    assert "warning:" in err and "repeat the stamp before them" in err and "associated as evo does" in err


EUROC_HEADER = ("#timestamp [ns], p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], "
                "q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], "
                "b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], "
                "b_a_RS_S_z [m s^-2]")


def _write_euroc(path, t, P, R):
    q = R.as_quat()
    rows = [EUROC_HEADER] + [",".join([str(int(round(ti * 1e9))), *(f"{v:.9f}" for v in p),
                                       *(f"{v:.9f}" for v in (qi[3], qi[0], qi[1], qi[2])), *["0.1"] * 9])
                             for ti, p, qi in zip(t, P, q)]
    path.write_text("\n".join(rows) + "\n")


def test_euroc_ground_truth_as_evo(tmp_path):
    from evo.tools import file_interface

    rng = np.random.default_rng(7)
    t_ref, P, *_ = _files(tmp_path, rng)
    _write_euroc(tmp_path / "data.csv", t_ref, P, _rot(t_ref))
    truth = read_poses(tmp_path / "data.csv")
    assert truth.source.endswith("data.csv") and len(truth.stamps) == len(t_ref)
    np.testing.assert_allclose(truth.stamps, t_ref, atol=1e-9)
    ours = evaluate_poses(read_poses(tmp_path / "est.tum"), truth, EvaluationConfig(rpe_delta=1))
    ref = file_interface.read_euroc_csv_trajectory(str(tmp_path / "data.csv"))
    _assert_like_evo(ours, _evo_errors(ref, _tum(tmp_path / "est.tum"), rpe=(1, "frames", False)))


def test_kitti_poses_with_a_stamps_file_and_row_by_row(tmp_path):
    from evo.core.trajectory import PosePath3D
    from evo.tools import file_interface

    rng = np.random.default_rng(8)
    t_ref, P, t_est, E, Re = _files(tmp_path, rng, every=1)

    def kitti(path, pos, R):
        M = np.concatenate([R.as_matrix(), pos[:, :, None]], axis=2).reshape(len(pos), 12)
        path.write_text("\n".join(" ".join(f"{v:.12e}" for v in row) for row in M) + "\n")

    kitti(tmp_path / "est.txt", E, Re)
    kitti(tmp_path / "gt.txt", P, _rot(t_ref))
    (tmp_path / "times.txt").write_text("\n".join(f"{t:.6f}" for t in t_est) + "\n")
    with_stamps = evaluate_poses(read_poses(tmp_path / "est.txt", stamps_file=tmp_path / "times.txt"),
                                 read_poses(tmp_path / "truth.tum"))
    tum = evaluate_poses(read_poses(tmp_path / "est.tum"), read_poses(tmp_path / "truth.tum"))
    assert with_stamps.stats["rmse_m"] == pytest.approx(tum.stats["rmse_m"], rel=1e-9)
    assert with_stamps.stats["rot_rmse_deg"] == pytest.approx(tum.stats["rot_rmse_deg"], rel=1e-6)
    # without stamps: row by row, as evo_ape kitti
    est = read_poses(tmp_path / "est.txt")
    assert "row numbers 0-299 are the stamps" in est.notes[0]
    ours = evaluate_poses(est, read_poses(tmp_path / "gt.txt"), EvaluationConfig(rpe_delta=1))
    ref, e = (file_interface.read_kitti_poses_file(str(tmp_path / n)) for n in ("gt.txt", "est.txt"))
    assert isinstance(ref, PosePath3D)
    from evo.core import metrics

    for key, rel in (("rmse_m", metrics.PoseRelation.translation_part),
                     ("rot_rmse_deg", metrics.PoseRelation.rotation_angle_deg)):
        ape = metrics.APE(rel)
        ape.process_data((ref, e))
        assert ours.stats[key] == pytest.approx(ape.get_statistic(metrics.StatisticsType.rmse), rel=1e-6)
    with pytest.raises(FileFormatError, match="times.txt: 300 stamps for the 299 poses"):
        (tmp_path / "short.txt").write_text("\n".join((tmp_path / "est.txt").read_text().splitlines()[:-1]) + "\n")
        read_poses(tmp_path / "short.txt", stamps_file=tmp_path / "times.txt")
    with pytest.raises(FileFormatError, match="only KITTI poses take one"):
        read_poses(tmp_path / "est.tum", stamps_file=tmp_path / "times.txt")


def _write_pose_bag(path, msgtype, t, P, R, topic="/pose", frame="map"):
    from indoorpose._io.bags import BagWriter

    q = R.as_quat()
    with BagWriter(path) as w:
        w.add_topic(topic, msgtype)
        T = w.types
        for k, (ti, p, qi) in enumerate(zip(t, P, q)):
            h = w.header(ti, frame, seq=k)
            pose = w.pose(p, qi)
            if msgtype == "geometry_msgs/msg/PoseStamped":
                msg = T[msgtype](header=h, pose=pose)
            elif msgtype == "geometry_msgs/msg/PoseWithCovarianceStamped":
                msg = T[msgtype](header=h, pose=T["geometry_msgs/msg/PoseWithCovariance"](
                    pose=pose, covariance=np.eye(6).ravel() * 0.01))
            elif msgtype == "nav_msgs/msg/Odometry":
                twist = T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](linear=T["geometry_msgs/msg/Vector3"](x=0, y=0, z=0),
                                                      angular=T["geometry_msgs/msg/Vector3"](x=0, y=0, z=0)),
                    covariance=np.zeros(36))
                msg = T[msgtype](header=h, child_frame_id="base", pose=T["geometry_msgs/msg/PoseWithCovariance"](
                    pose=pose, covariance=np.zeros(36)), twist=twist)
            else:
                msg = T[msgtype](header=h, child_frame_id="camera", transform=w.transform(p, qi))
            w.write(topic, int(round(ti * 1e9)) + 1000, msg)
    return path


@pytest.mark.parametrize("msgtype, name", [("geometry_msgs/msg/PoseStamped", "est.mcap"),
                                           ("geometry_msgs/msg/PoseWithCovarianceStamped", "est.db3"),
                                           ("nav_msgs/msg/Odometry", "est.bag"),
                                           ("geometry_msgs/msg/TransformStamped", "estbag")])
def test_bag_pose_topics_as_evo(tmp_path, msgtype, name):
    pytest.importorskip("rosbags")
    from evo.tools import file_interface
    from rosbags.rosbag1 import Reader as Ros1Reader
    from rosbags.rosbag2 import Reader as Ros2Reader

    rng = np.random.default_rng(9)
    t_ref, P, t_est, E, Re = _files(tmp_path, rng)
    bag = _write_pose_bag(tmp_path / name, msgtype, t_est, E, Re)
    est = read_poses(bag, topic="/pose")
    assert est.name == f"{bag.stem}/pose" and len(est.stamps) == len(t_est)
    with (Ros1Reader if name.endswith(".bag") else Ros2Reader)(bag) as reader:
        theirs = file_interface.read_bag_trajectory(reader, "/pose")
    np.testing.assert_allclose(est.stamps, theirs.timestamps, atol=1e-9)
    np.testing.assert_allclose(est.positions, theirs.positions_xyz, atol=1e-12)
    np.testing.assert_allclose(est.quaternions_xyzw, np.roll(theirs.orientations_quat_wxyz, -1, axis=1), atol=1e-12)
    ours = evaluate_poses(est, read_poses(tmp_path / "truth.tum"), EvaluationConfig(rpe_delta=1))
    _assert_like_evo(ours, _evo_errors(_tum(tmp_path / "truth.tum"), theirs, rpe=(1, "frames", False)))


def test_bag_topic_errors_name_what_the_bag_has(tmp_path):
    pytest.importorskip("rosbags")
    from indoorpose._io.bags import BagWriter

    bag = _write_pose_bag(tmp_path / "b.mcap", "geometry_msgs/msg/PoseStamped", [1.0, 2.0], np.zeros((2, 3)),
                          Rotation.identity(2))
    with BagWriter(tmp_path / "img.mcap") as w:
        w.add_topic("/camera/info", "sensor_msgs/msg/Temperature")
        w.write("/camera/info", 1, w.types["sensor_msgs/msg/Temperature"](header=w.header(1.0, "c"), temperature=1.0,
                                                                          variance=0.0))
    with pytest.raises(FileFormatError, match=r"no topic /odom; the bag has /pose \(geometry_msgs/msg/PoseStamped\)"):
        read_poses(bag, topic="/odom")
    with pytest.raises(FileFormatError, match="sensor_msgs/msg/Temperature, which cannot be a pose"):
        read_poses(tmp_path / "img.mcap", topic="/camera/info")
    assert len(read_poses(bag).stamps) == 2  # one pose topic: no --topic needed
    with pytest.raises(FileFormatError, match="a topic .* was given but this is a tum file"):
        write_tum(tmp_path / "x.tum", [0.0], [[0, 0, 0]], [np.eye(3)])
        read_poses(tmp_path / "x.tum", topic="/pose")


def _write_tf_bag(path, t_fast, t_slow):
    """map -> odom (moving linearly, 10 Hz), odom -> base (30 Hz), base -> camera (static), and a lone tree."""
    from indoorpose._io.bags import BagWriter

    def odom(t):
        yaw = 0.3 * np.ones_like(t)[:, None]
        return np.column_stack([0.1 * t, 0.05 * t, np.zeros_like(t)]), Rotation.from_euler("z", yaw)

    def base(t):
        return _path(t), _rot(t)

    cam_t, cam_R = np.array([0.1, 0.0, 0.3]), Rotation.from_euler("xyz", [-90, 0, -90], degrees=True)
    with BagWriter(path) as w:
        T = w.types
        w.add_topic("/tf", "tf2_msgs/msg/TFMessage")
        w.add_topic("/tf_static", "tf2_msgs/msg/TFMessage", latched=True)

        def tf(ts, parent, child, p, q):
            return T["geometry_msgs/msg/TransformStamped"](header=w.header(ts, parent), child_frame_id=child,
                                                           transform=w.transform(p, q))

        w.write("/tf_static", 0, T["tf2_msgs/msg/TFMessage"](transforms=[
            tf(0.0, "base", "camera", cam_t, cam_R.as_quat()), tf(0.0, "world2", "lonely", [0, 0, 0], [0, 0, 0, 1])]))
        events = sorted([(s, "odom") for s in t_slow] + [(s, "base") for s in t_fast])
        for s, which in events:
            if which == "odom":
                p, R = odom(np.array([s]))
                msg = tf(s, "map", "odom", p[0], R.as_quat()[0])
            else:
                p, R = base(np.array([s]))
                msg = tf(s, "odom", "base", p[0], R.as_quat()[0])
            w.write("/tf", int(s * 1e9), T["tf2_msgs/msg/TFMessage"](transforms=[msg]))
    return odom, base, cam_t, cam_R


def test_tf_chain_between_two_frames_is_the_composed_transform(tmp_path):
    pytest.importorskip("rosbags")
    t_fast = 10.0 + np.arange(90) / 30.0
    t_slow = 10.0 + np.arange(31) / 10.0
    odom, base, cam_t, cam_R = _write_tf_bag(tmp_path / "tf.bag", t_fast, t_slow)
    tr = read_poses(tmp_path / "tf.bag", topic="/tf:map.camera")
    # the stamps of both moving links inside the time both cover (the base's last at 12.967 s, odom's at 13.0)
    expect_t = np.unique(np.r_[t_fast, t_slow])
    expect_t = expect_t[(expect_t >= 10.0) & (expect_t <= t_fast[-1])]
    np.testing.assert_allclose(tr.stamps, expect_t)
    po, Ro = odom(expect_t)  # linear in time: interpolation is exact
    pb, Rb = base(expect_t)
    on_fast = np.isin(expect_t, t_fast)
    p_cam = po + Ro.apply(pb + Rb.apply(cam_t))
    R_cam = Ro * Rb * cam_R
    np.testing.assert_allclose(tr.positions[on_fast], p_cam[on_fast], atol=1e-9)
    ang = (Rotation.from_quat(tr.quaternions_xyzw[on_fast]).inv() * R_cam[on_fast]).magnitude()
    assert ang.max() < 1e-9
    inv = read_poses(tmp_path / "tf.bag", topic="/tf:camera.map")  # the other way: the inverse
    back = Rotation.from_quat(inv.quaternions_xyzw).apply(tr.positions) + inv.positions
    np.testing.assert_allclose(back, 0, atol=1e-9)
    with pytest.raises(FileFormatError, match="no TF frame nowhere; the bag's TF frames are base, camera, lonely, map"):
        read_poses(tmp_path / "tf.bag", topic="/tf:map.nowhere")
    with pytest.raises(FileFormatError, match="map and lonely are not connected .*rooted at map, world2"):
        read_poses(tmp_path / "tf.bag", topic="/tf:map.lonely")
    with pytest.raises(FileFormatError, match="holds many transforms; name one as /tf:PARENT.CHILD"):
        read_poses(tmp_path / "tf.bag", topic="/tf")


def test_cli_reports_rotation_and_rpe_in_the_table_and_the_json(tmp_path, capsys):
    rng = np.random.default_rng(10)
    _files(tmp_path, rng)
    assert main(["evaluate", str(tmp_path / "est.tum"), "--truth", str(tmp_path / "truth.tum"), "--rpe", "0.3",
                 "--rpe-unit", "m", "--json", str(tmp_path / "r.json")]) == 0
    out = capsys.readouterr().out
    assert "rotation error, deg" in out and "relative pose error over 0.3 m (consecutive pairs" in out
    rep = json.loads((tmp_path / "r.json").read_text())["estimates"][0]
    theirs = _evo_errors(_tum(tmp_path / "truth.tum"), _tum(tmp_path / "est.tum"), rpe=(0.3, "m", False))
    assert rep["stats"]["rot_rmse_deg"] == pytest.approx(theirs["r"]["rmse"], rel=1e-9)
    assert rep["rpe"]["trans_rmse_m"] == pytest.approx(theirs["rpe_t"]["rmse"], rel=1e-9)
    assert rep["rpe"]["rot_rmse_deg"] == pytest.approx(theirs["rpe_r"]["rmse"], rel=1e-9)
    assert "rot_error_deg" in rep["frames"][0]
    assert main(["evaluate", str(tmp_path / "est.tum"), "--truth", str(tmp_path / "truth.tum"),
                 "--rpe-unit", "m"]) == 2
    assert "--rpe-unit and --rpe-all-pairs need --rpe DELTA" in capsys.readouterr().err


def test_known_errors_cdf_and_losses():
    t = np.arange(10, dtype=float)
    truth = PoseTrack("truth", t, np.zeros((10, 3)))
    est_p = np.zeros((10, 3))
    est_p[:, 0] = [0.01, 0.02, 0.04, 0.06, 0.08, 0.12, 0.14, 0.2, 3.0, np.nan]  # one loss, one failed
    ev = evaluate_poses(PoseTrack("e", t, est_p), truth)
    assert ev.n_matched == 10 and ev.n_failed == 1 and len(ev.errors_m) == 9
    assert ev.stats["under_5cm"] == pytest.approx(3 / 9)
    assert ev.stats["under_10cm"] == pytest.approx(5 / 9)
    assert ev.stats["under_15cm"] == pytest.approx(7 / 9)
    assert ev.stats["loss_pct"] == pytest.approx(20.0)  # the 3 m frame and the failed frame, of 10
    assert ev.stats["max_m"] == pytest.approx(3.0)
    assert ev.rot_errors_deg is None and "rot_rmse_deg" not in ev.stats
    assert "without orientations" in ev.notes[0]


def test_a_failed_frame_does_not_take_a_truth_pose_from_a_located_one():
    """evo never sees failed frames (TUM has no row for them): they are left out of the association."""
    truth = PoseTrack("truth", np.array([0.0, 1.0]), np.zeros((2, 3)))
    est = PoseTrack("e", np.array([0.0, 0.004, 1.0]), np.array([[np.nan] * 3, [0.1, 0, 0], [0.2, 0, 0]]))
    ev = evaluate_poses(est, truth, EvaluationConfig(max_diff_s=0.01))
    assert sorted(ev.errors_m.tolist()) == pytest.approx([0.1, 0.2]) and ev.n_failed == 1


def test_horizontal_errors_ignore_height():
    t = np.arange(5, dtype=float)
    truth = PoseTrack("truth", t, np.zeros((5, 3)))
    est = PoseTrack("e", t, np.tile([0.03, 0.04, 1.0], (5, 1)))
    assert evaluate_poses(est, truth, EvaluationConfig(horizontal=True)).stats["rmse_m"] == pytest.approx(0.05)


def test_umeyama_recovers_a_similarity():
    rng = np.random.default_rng(5)
    X = rng.normal(size=(30, 3))
    R = Rotation.random(random_state=7).as_matrix()
    Y = 0.7 * X @ R.T + [1, 2, 3]
    R2, t2, s2 = umeyama(X, Y, with_scale=True)
    np.testing.assert_allclose(R2, R, atol=1e-10)
    assert s2 == pytest.approx(0.7) and np.allclose(t2, [1, 2, 3])
    with pytest.raises(ValueError, match="at least 3"):
        umeyama(X[:2], Y[:2])


def test_readers_csv_jsonl_and_errors(tmp_path):
    (tmp_path / "a.csv").write_text("t,frame,status,x_m,y_m,z_m,qx,qy,qz,qw\n1.0,0,ok,1,2,3,0,0,0,1\n"
                                    "2.0,1,failed,,,,,,,\n3.0,2,ok,1,2,4,0,0,1,0\n")
    tr = read_poses(tmp_path / "a.csv")
    assert tr.n_failed == 1 and tr.positions[2, 2] == 4.0 and tr.has_orientation
    np.testing.assert_allclose(tr.quaternions_xyzw[2], [0, 0, 1, 0])
    (tmp_path / "a.jsonl").write_text('{"t": 1.0, "camera_center": [1, 2, 3], "quaternion_xyzw": [0, 0, 0, 1]}\n'
                                      '{"t": 2.0, "camera_center": null}\n')
    js = read_poses(tmp_path / "a.jsonl")
    assert js.n_failed == 1 and js.has_orientation
    (tmp_path / "b.csv").write_text("time_ms,px,py\n1,2,3\n")
    with pytest.raises(FileFormatError, match="b.csv: CSV needs a time column"):
        read_poses(tmp_path / "b.csv")
    (tmp_path / "c.csv").write_text("t,x,y,z\n1,0,0,0\nabc,0,0,0\n")
    with pytest.raises(FileFormatError, match="c.csv: line 3: field t"):
        read_poses(tmp_path / "c.csv")
    (tmp_path / "d.tum").write_text("1 0 0 0 0 0 0 1\n2 0 0 0 0 0 0\n")
    with pytest.raises(FileFormatError, match="d.tum: line 2: 7 numbers; a TUM row has 8|d.tum: line 2: expected 8"):
        read_poses(tmp_path / "d.tum")
    (tmp_path / "e.tum").write_text("1 0 0 0 0 0 0 1\n2 0 0 0 0 0 0 3\n")
    with pytest.raises(FileFormatError, match="e.tum: line 2: quaternion qx qy qz qw has norm 3"):
        read_poses(tmp_path / "e.tum")
    (tmp_path / "f.txt").write_text("1 2 3 4 5\n")
    with pytest.raises(FileFormatError, match="f.txt: line 1: 5 numbers; a TUM row has 8 .* a KITTI row 12"):
        read_poses(tmp_path / "f.txt")


def test_cli_compare_plots_and_mismatched_times(tmp_path, capsys, figures):
    rng = np.random.default_rng(8)
    t_ref, P, t_est, E, Re = _files(tmp_path, rng)
    write_tum(tmp_path / "better.tum", t_est, _path(t_est) + rng.normal(0, 0.01, E.shape),
              _rot(t_est).inv().as_matrix())
    rc = main(["evaluate", str(tmp_path / "est.tum"), "--compare", str(tmp_path / "better.tum"),
               "--truth", str(tmp_path / "truth.tum"), "--plot-dir", str(tmp_path / "plots"),
               "--json", str(tmp_path / "rep.json")])
    out = capsys.readouterr().out
    assert rc == 0 and "est" in out and "better" in out and "<5cm %" in out
    rep = json.loads((tmp_path / "rep.json").read_text())
    a, b = rep["estimates"]
    assert b["stats"]["rmse_m"] < a["stats"]["rmse_m"]
    assert b["stats"]["rot_rmse_deg"] < 0.1 < 0.8 < a["stats"]["rot_rmse_deg"]  # (the stamps are 3 ms apart)
    assert 0.04 < a["stats"]["rmse_m"] / np.sqrt(3) < 0.05  # 4 cm per axis
    for png in ("trajectories.png", "errors.png", "cdf.png"):
        assert (tmp_path / "plots" / png).read_bytes()[:4] == b"\x89PNG"
    figures.check()
    assert figures.named("trajectories.png").axes[0].get_aspect() == 1.0
    assert [ax.get_ylabel() for ax in figures.named("errors.png").axes[:2]] == ["position error [m]",
                                                                                "rotation error [deg]"]
    # each estimate has one colour in the three figures (the truth and the start marker take none of the cycle)
    from matplotlib.colors import to_hex

    def colours(name, lines):
        return {ln.get_label().split(" (")[0]: to_hex(ln.get_color()) for ln in lines
                if ln.get_label().split(" (")[0] in ("est", "better")}

    top = colours("trajectories", figures.named("trajectories.png").axes[0].get_lines())
    over_time = colours("errors", figures.named("errors.png").axes[0].get_lines())
    cdf = colours("cdf", figures.named("cdf.png").axes[0].get_lines())
    assert top == over_time == cdf and len(set(top.values())) == 2
    # an estimate stamped with another clock: no match, both ranges named
    write_tum(tmp_path / "late.tum", t_est + 5000.0, E, np.tile(np.eye(3), (len(t_est), 1, 1)))
    assert main(["evaluate", str(tmp_path / "late.tum"), "--truth", str(tmp_path / "truth.tum")]) == 2
    err = capsys.readouterr().err
    assert "no frame matches the truth within 0.01 s" in err and "truth 100.000-109.967 s" in err
    # a partial overlap is evaluated, with a warning saying how many matched
    write_tum(tmp_path / "half.tum", t_est + 5.0, E, np.tile(np.eye(3), (len(t_est), 1, 1)))
    assert main(["evaluate", str(tmp_path / "half.tum"), "--truth", str(tmp_path / "truth.tum"),
                 "--max-diff", "0.02"]) == 0
    assert "frames matched the truth" in capsys.readouterr().err
