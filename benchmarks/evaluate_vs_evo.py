"""``indoorpose evaluate`` against evo's Python API on the same files: every input format, APE translation and
rotation, RPE in frames and metres, and the time each takes.

The files: a smooth 3D path with a turning camera, the truth at 30 Hz, the estimate at 10 Hz with 3 ms of stamp
jitter, 3 cm position noise and 0.6 deg rotation noise. Written as TUM (the truth with repeated and swapped stamps,
as the TUM RGB-D benchmark's own ground truth has them), EuRoC CSV, KITTI (row by row) and ROS bags
(``PoseStamped`` in a ROS 2 MCAP file, ``PoseWithCovarianceStamped`` in a ROS 2 SQLite file, ``Odometry`` in a
ROS 1 bag). Each row is one format: ours and evo's RMSEs and the largest relative difference over every statistic
(rmse, mean, median, std, min, max of each metric). The last table times both on a long pair of TUM files.

    python benchmarks/evaluate_vs_evo.py [--poses 3000] [--long 20000] [--json OUT]
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _util import parser, table, write_json

STATS = ("rmse", "mean", "median", "std", "min", "max")


def _path(t):
    return np.column_stack([3 + 2 * np.cos(0.1 * t), 2 + np.sin(0.07 * t), 1.3 + 0.05 * np.sin(t)])


def _rot(t):
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("zyx", np.column_stack([0.2 * t, 0.2 * np.sin(0.5 * t), 0.1 * np.cos(0.7 * t)]))


def _make(d: Path, n: int, rng) -> dict:
    from scipy.spatial.transform import Rotation

    from indoorpose._io.bags import BagWriter
    from indoorpose.trajectories import write_euroc, write_tum

    t = 50.0 + np.arange(n) / 30.0
    P, R = _path(t), _rot(t)
    write_tum(d / "truth.tum", t, P, R.inv().as_matrix())
    lines = (d / "truth.tum").read_text().splitlines()
    body = lines[1:]
    for k in (40, 400, 1200):  # repeated stamps
        body.insert(k, body[k - 1])
    body[900], body[901] = body[901], body[900]  # and two swapped
    (d / "truth_repeats.tum").write_text("\n".join([lines[0], *body]) + "\n")
    write_euroc(d / "truth_euroc.csv", t, P, R.inv().as_matrix())
    te = t[::3] + rng.uniform(-0.003, 0.003, len(t[::3]))
    E = _path(te) + rng.normal(0, 0.03, (len(te), 3))
    Re = Rotation.from_rotvec(rng.normal(0, 0.006, (len(te), 3))) * _rot(te)
    write_tum(d / "est.tum", te, E, Re.inv().as_matrix())
    # KITTI: the truth and the estimate at the same instants, row by row
    Pk, Rk = _path(te), _rot(te)
    for name, pos, rot in (("gt_kitti.txt", Pk, Rk), ("est_kitti.txt", E, Re)):
        M = np.concatenate([rot.as_matrix(), pos[:, :, None]], axis=2).reshape(len(pos), 12)
        (d / name).write_text("\n".join(" ".join(f"{v:.12e}" for v in row) for row in M) + "\n")
    q = Re.as_quat()
    for name, msgtype in (("est.mcap", "geometry_msgs/msg/PoseStamped"),
                          ("est.db3", "geometry_msgs/msg/PoseWithCovarianceStamped"),
                          ("est.bag", "nav_msgs/msg/Odometry")):
        with BagWriter(d / name) as w:
            w.add_topic("/pose", msgtype)
            for k, (ti, p, qi) in enumerate(zip(te, E, q)):
                h, pose = w.header(ti, "map", seq=k), w.pose(p, qi)
                if msgtype == "geometry_msgs/msg/PoseStamped":
                    msg = w.message(msgtype, header=h, pose=pose)
                else:
                    msg = w.message(msgtype, header=h, pose=w.message("geometry_msgs/msg/PoseWithCovariance",
                                                                      pose=pose))
                w.write("/pose", int(round(ti * 1e9)), msg)
    return {"n_truth": n, "n_est": len(te)}


def _evo_metrics(ref, est, rpe, associate=True) -> dict:
    from evo.core import metrics, sync

    if associate:
        ref, est = sync.associate_trajectories(ref, est, max_diff=0.01)
    out = {}
    for key, rel in (("trans", metrics.PoseRelation.translation_part), ("rot",
                                                                        metrics.PoseRelation.rotation_angle_deg)):
        ape = metrics.APE(rel)
        ape.process_data((ref, est))
        out[f"ape_{key}"] = ape.get_all_statistics()
        delta, unit = rpe
        m = metrics.RPE(rel, delta, metrics.Unit.frames if unit == "frames" else metrics.Unit.meters)
        m.process_data((ref, est))
        out[f"rpe_{key}"] = m.get_all_statistics()
    return out


def _ours(ev) -> dict:
    s, r = ev.stats, ev.rpe
    return {"ape_trans": {k: s[f"{k}_m"] for k in STATS}, "ape_rot": {k: s[f"rot_{k}_deg"] for k in STATS},
            "rpe_trans": {k: r[f"trans_{k}_m"] for k in STATS}, "rpe_rot": {k: r[f"rot_{k}_deg"] for k in STATS}}


def _worst(a: dict, b: dict) -> float:
    return max(abs(a[m][k] - b[m][k]) / max(abs(b[m][k]), 1e-300) for m in a for k in STATS)


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--poses", type=int, default=3000, help="truth poses (30 Hz)")
    p.add_argument("--long", type=int, default=20000, help="truth poses of the timing pair")
    args = p.parse_args()
    from evo.tools import file_interface
    from rosbags.rosbag1 import Reader as Ros1Reader
    from rosbags.rosbag2 import Reader as Ros2Reader

    from indoorpose.evaluation.evaluate import EvaluationConfig, evaluate_poses
    from indoorpose.trajectories import read_poses

    rng = np.random.default_rng(3)
    rows, out = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        sizes = _make(d, args.poses, rng)

        def evo_bag(path, topic="/pose"):
            with (Ros1Reader if path.suffix == ".bag" else Ros2Reader)(path) as reader:
                return file_interface.read_bag_trajectory(reader, topic)

        tum = file_interface.read_tum_trajectory_file
        cases = [
            ("TUM", "est.tum", "truth.tum", {}, lambda: (tum(str(d / "truth.tum")), tum(str(d / "est.tum")))),
            ("TUM, repeats", "est.tum", "truth_repeats.tum", {},
             lambda: (tum(str(d / "truth_repeats.tum")), tum(str(d / "est.tum")))),
            ("EuRoC truth", "est.tum", "truth_euroc.csv", {},
             lambda: (file_interface.read_euroc_csv_trajectory(str(d / "truth_euroc.csv")), tum(str(d / "est.tum")))),
            ("KITTI rows", "est_kitti.txt", "gt_kitti.txt", {},
             lambda: (file_interface.read_kitti_poses_file(str(d / "gt_kitti.txt")),
                      file_interface.read_kitti_poses_file(str(d / "est_kitti.txt")))),
            ("ROS2 mcap Pose", "est.mcap", "truth.tum", {"topic": "/pose"},
             lambda: (tum(str(d / "truth.tum")), evo_bag(d / "est.mcap"))),
            ("ROS2 db3 PoseCov", "est.db3", "truth.tum", {"topic": "/pose"},
             lambda: (tum(str(d / "truth.tum")), evo_bag(d / "est.db3"))),
            ("ROS1 Odometry", "est.bag", "truth.tum", {"topic": "/pose"},
             lambda: (tum(str(d / "truth.tum")), evo_bag(d / "est.bag"))),
        ]
        for rpe in ((1, "frames"), (1.0, "m")):
            for name, est_f, truth_f, kw, evo_read in cases:
                ev = evaluate_poses(read_poses(d / est_f, **kw), read_poses(d / truth_f),
                                    EvaluationConfig(rpe_delta=rpe[0], rpe_unit=rpe[1]))
                ref, est = evo_read()
                theirs = _evo_metrics(ref, est, rpe, associate=not name.startswith("KITTI"))
                ours = _ours(ev)
                worst = _worst(ours, theirs)
                label = f"{name}; RPE {rpe[0]:g} {rpe[1]}"
                rows.append([name, f"{rpe[0]:g} {rpe[1]}", f"{ours['ape_trans']['rmse']:.5f}",
                             f"{theirs['ape_trans']['rmse']:.5f}",
                             f"{ours['ape_rot']['rmse']:.4f}", f"{theirs['ape_rot']['rmse']:.4f}",
                             f"{ours['rpe_trans']['rmse']:.5f}", f"{theirs['rpe_trans']['rmse']:.5f}",
                             f"{ours['rpe_rot']['rmse']:.4f}", f"{theirs['rpe_rot']['rmse']:.4f}", f"{worst:.1e}"])
                out[label] = {"ours": ours, "evo": theirs, "max_rel_diff": worst, "matched": ev.n_matched}
        # timing: a long pair, read + associate + APE (translation, rotation) + RPE 1 frame, each tool
        t = 10.0 + np.arange(args.long) / 30.0
        from indoorpose.trajectories import write_tum

        write_tum(d / "long_truth.tum", t, _path(t), _rot(t).inv().as_matrix())
        te = t[::2] + rng.uniform(-0.003, 0.003, len(t[::2]))
        write_tum(d / "long_est.tum", te, _path(te) + rng.normal(0, 0.03, (len(te), 3)), _rot(te).inv().as_matrix())
        times = {"ours": [], "evo": []}
        for _ in range(3):
            t0 = time.perf_counter()
            evaluate_poses(read_poses(d / "long_est.tum"), read_poses(d / "long_truth.tum"),
                           EvaluationConfig(rpe_delta=1))
            times["ours"].append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            _evo_metrics(tum(str(d / "long_truth.tum")), tum(str(d / "long_est.tum")), (1, "frames"))
            times["evo"].append(time.perf_counter() - t0)
    print(f"evaluate vs evo on the same files: truth {sizes['n_truth']} poses at 30 Hz, estimate {sizes['n_est']} at "
          "10 Hz (TUM, repeats: the truth with 3 repeated and 2 swapped stamps; KITTI: both at the estimate's "
          "instants, row by row); RMSE of APE and RPE, translation t (m) and rotation r "
          "(deg), and the largest relative difference over all six statistics of all four metrics")
    print("(ours, then evo's, for each metric)")
    print(table(["format", "RPE", "APE t", "evo", "APE r", "evo", "RPE t", "evo", "RPE r", "evo", "rel diff"], rows))
    ms = {k: 1e3 * float(np.median(v)) for k, v in times.items()}
    print(f"\ntime to read, associate and compute APE (t, r) and RPE (1 frame) on TUM files of {args.long} and "
          f"{len(te)} poses, median of 3")
    print(table(["tool", "ms", "vs evo"], [[k, f"{v:.0f}", f"{v / ms['evo']:.2f}x"] for k, v in ms.items()]))
    out["timing_ms"] = ms
    write_json(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
