"""`indoorpose simulate` makes the inputs of every README example: what it writes is right, not only there."""

import csv

import numpy as np
import pytest

from indoorpose.cli.main import main


def _csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_streams_fuse_to_the_truth_and_the_nlos_ranges_are_rejected(tmp_path, capsys):
    from indoorpose.trajectories import read_poses

    assert main(["simulate", "streams", "--out", str(tmp_path), "--duration", "20", "--seed", "3"]) == 0
    msg = capsys.readouterr().out
    n_ranges, n_nlos = int(msg.split(" UWB ranges")[0].split()[-1]), int(msg.split("UWB ranges (")[1].split()[0])
    assert n_nlos > 0
    assert main(["fuse", "--odometry", str(tmp_path / "odo.csv"), "--imu", str(tmp_path / "imu.csv"),
                 "--uwb", str(tmp_path / "uwb.csv"), "--anchors", str(tmp_path / "anchors.csv"),
                 "--initial-pose", "5,1,0", "--out", str(tmp_path / "fused.tum")]) == 0
    rejected = int(capsys.readouterr().out.split(" rejected")[0].split()[-1])
    # the 3 m outliers are all rejected, and the 0.997 gate takes about 0.3 % of the good ranges too
    assert n_nlos <= rejected <= n_nlos + 0.01 * n_ranges
    est, truth = read_poses(tmp_path / "fused.tum"), read_poses(tmp_path / "truth.tum")
    np.testing.assert_allclose(est.stamps, truth.stamps)
    err = np.linalg.norm(est.positions[:, :2] - truth.positions[:, :2], axis=1)
    assert np.sqrt(np.mean(err**2)) < 0.05 and err.max() < 0.2


def test_the_command_file_is_the_seeds_listing_2(tmp_path):
    from indoorpose.robot.logs import read_command_file

    assert main(["simulate", "commands", "--out", str(tmp_path / "c.txt")]) == 0
    cmds = read_command_file(tmp_path / "c.txt")
    assert [(c.time_s, c.name) for c in cmds] == [(0, "s"), (1, "r"), (3, "s"), (4, "f"), (4.8, "s"), (5, "b"),
                                                   (7.5, "s")]


def test_the_rig_views_locate_at_the_seeds_positions(tmp_path, capsys):
    assert main(["simulate", "rig", "--out", str(tmp_path), "--positions", "2"]) == 0
    truth = _csv(tmp_path / "truth.csv")
    assert [r["position"] for r in truth] == ["1", "2"]
    capsys.readouterr()
    assert main(["locate", *(str(tmp_path / c) for c in ("cam139", "cam145", "cam141")), "--rig",
                 str(tmp_path / "rig.yaml"), "--map", str(tmp_path / "site.yaml"), "--format", "json"]) == 0
    import json

    recs = [json.loads(ln) for ln in capsys.readouterr().out.splitlines()]
    for rec, t in zip(recs, truth):
        got = np.array(rec["camera_center"])
        assert np.linalg.norm(got - [float(t["x"]), float(t["y"]), float(t["z"])]) < 0.01


def test_the_reference_set_has_one_pose_per_image_and_wrapped_headings(tmp_path):
    from indoorpose._io.images import read_image

    assert main(["simulate", "refs", "--out", str(tmp_path), "--images", "30"]) == 0
    poses = _csv(tmp_path / "refs_poses.csv")
    images = sorted((tmp_path / "refs").iterdir())
    assert len(poses) == len(images) == 30
    assert all(-np.pi <= float(p["phi"]) <= np.pi for p in poses)
    img, err = read_image(tmp_path / "view.png")
    assert err == "" and img.shape == read_image(images[0])[0].shape == (24, 128)
    assert main(["retrieval", "index", str(tmp_path / "refs"), "--poses", str(tmp_path / "refs_poses.csv"),
                 "--granule", "2", "--mask-granule", "2", "--out", str(tmp_path / "db.npz")]) == 0


@pytest.mark.parametrize("kind", ["video", "bag"])
def test_the_walk_as_a_video_and_a_bag_tracks_to_the_truth(tmp_path, capsys, kind):
    from indoorpose.trajectories import read_poses

    assert main(["simulate", "walk", "--out", str(tmp_path), "--frames", "12", f"--{kind}"]) == 0
    source = tmp_path / ("walk.mp4" if kind == "video" else "bag")
    out = tmp_path / "t.tum"
    extra = ["--topic", "/camera/image_raw"] if kind == "bag" else []
    assert main(["track", str(source), "--map", str(tmp_path / "site.yaml"), "--camera", str(tmp_path / "camera.yaml"),
                 "--out", str(out), *extra]) == 0
    est, truth = read_poses(out), read_poses(tmp_path / "groundtruth.tum")
    assert len(est.stamps) >= 11
    if kind == "bag":  # the header stamps are the truth's
        idx = np.searchsorted(truth.stamps, est.stamps)
        np.testing.assert_allclose(truth.stamps[idx], est.stamps, atol=1e-6)
        err = np.linalg.norm(est.positions - truth.positions[idx], axis=1)
        assert np.median(err) < 0.01  # lossless mono8 frames
    else:  # the video's stamps are frame / fps from 0; MPEG-4 is lossy
        err = np.linalg.norm(est.positions - truth.positions[:len(est.positions)], axis=1)
        assert np.median(err) < 0.03
