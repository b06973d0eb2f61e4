"""``indoorpose fuse``: EKF fusion of recorded odometry, IMU, UWB and visual-fix streams."""

from __future__ import annotations

import sys

import numpy as np

from indoorpose.cli._common import add_deprecated_alias, float_in

__all__ = ["add_parser", "run_fuse"]


def add_parser(sub) -> None:
    """Register ``fuse``."""
    p = sub.add_parser("fuse", help="EKF fusion of recorded sensor streams (CSV) into a trajectory",
                       description="Fuse wheel odometry, IMU yaw rate, UWB ranges or positions and visual "
                                   "fixes (CSV streams, see indoorpose.readers.streams) into one trajectory.")
    p.add_argument("--odometry", metavar="ODO.csv", help="t,v,omega[,sigma_v,sigma_omega]")
    p.add_argument("--imu", metavar="IMU.csv", help="t,omega[,sigma]")
    p.add_argument("--uwb", metavar="UWB.csv", help="t,anchor,range[,sigma] (needs --anchors)")
    p.add_argument("--anchors", metavar="ANCHORS.csv", help="id,x,y,z")
    p.add_argument("--uwb-position", metavar="UWBPOS.csv", help="t,x,y[,sigma]")
    p.add_argument("--fixes", metavar="FIXES.csv", help="t,x,y,phi[,sigma_xy,sigma_phi] (e.g. from locate)")
    p.add_argument("--initial-pose", metavar="X,Y,PHI", help="initial pose (default: the first position or fix)")
    add_deprecated_alias(p, "--start", "--initial-pose", "initial_pose", type=str,
                         why="--start is a time in seconds in track")
    p.add_argument("--tag-height", type=float_in(-100, 100), default=0.0, metavar="M", help="height of the robot's UWB "
                                                                                            "tag")
    p.add_argument("--gate", type=float_in(0, 1, low_open=True), default=0.997, help="chi-square probability of the "
                                                                                     "outlier gate "
                                                             "(1 turns it off)")
    p.add_argument("--out", required=True, metavar="TRAJ.tum", help="fused trajectory (TUM)")
    p.add_argument("--csv", metavar="TRAJ.csv", help="also t,x,y,phi,v,omega,sx,sy,sphi")
    p.add_argument("--plot", metavar="PNG", help="top view of the fused trajectory and the fixes")
    p.set_defaults(run=run_fuse)


def run_fuse(args) -> int:
    """Read the streams, merge by time, fuse, write the trajectory and the rejection report."""
    from indoorpose.cli._common import compiled_stream

    compiled_stream(args.command)
    from indoorpose._io import atomic_write_text
    from indoorpose.cli._common import check_outputs
    from indoorpose.filters.fusion import FusionConfig, PlanarFusion, initial_state
    from indoorpose.measurements import PoseFix, PositionFix
    from indoorpose.readers import streams
    from indoorpose.trajectories import write_planar_tum

    check_outputs({"--out": args.out, "--csv": args.csv, "--plot": args.plot},
                  inputs=[args.odometry, args.imu, args.uwb, args.anchors, args.uwb_position, args.fixes])

    anchors = streams.read_anchors(args.anchors) if args.anchors else {}
    meas = streams.read_measurements(odometry=args.odometry, imu=args.imu, uwb=args.uwb, anchors=anchors,
                                     uwb_position=args.uwb_position, fixes=args.fixes)
    pose = None
    if args.initial_pose:
        try:
            values = [float(v) for v in args.initial_pose.split(",")]
        except ValueError:
            values = []
        if len(values) != 3:
            raise ValueError(f"--initial-pose: expected X,Y,PHI, got {args.initial_pose!r}")
        pose = (values[0], values[1], values[2])
    x0, P0 = initial_state(meas, pose)
    f = PlanarFusion(x0, P0, float(meas[0].t), anchors,
                     FusionConfig(gate_probability=args.gate, tag_height_m=args.tag_height))
    t, X, P = f.run(meas)
    keep = np.r_[np.diff(t) > 0, True]  # one row per time stamp (after all its measurements)
    t, X, P = t[keep], X[keep], P[keep]
    write_planar_tum(args.out, t, X[:, :2], X[:, 2])
    if args.csv:
        sd = np.sqrt(np.stack([P[:, 0, 0], P[:, 1, 1], P[:, 2, 2]], axis=1))
        lines = ["t,x,y,phi,v,omega,sx,sy,sphi"] + [",".join(f"{v:.6f}" for v in (ti, *xi, *si))
                                                   for ti, xi, si in zip(t, X, sd)]
        atomic_write_text(args.csv, "\n".join(lines) + "\n")
    rejected = [e for e in f.events if not e.accepted]
    for e in rejected[:20]:
        print(f"indoorpose fuse: t = {e.t:.3f} s, {e.kind}: {e.reason}", file=sys.stderr)
    if len(rejected) > 20:
        print(f"indoorpose fuse: ... and {len(rejected) - 20} more rejected", file=sys.stderr)
    if args.plot:
        from indoorpose.evaluation.plots import plot_fused_top

        fixes = np.array([m.pose[:2] if isinstance(m, PoseFix) else m.xy for m in meas
                          if isinstance(m, (PoseFix, PositionFix))]).reshape(-1, 2)
        plot_fused_top(args.plot, X[:, :2], P[:, :2, :2], fixes, anchors,
                       title=f"fused trajectory, top view ({len(rejected)} measurements rejected)")
        print(f"{args.plot}: top view of the fused trajectory, its 2-sigma ellipses and the fixes", file=sys.stderr)
    print(f"{args.out}: {len(t)} poses from {len(meas)} measurements; {len(rejected)} rejected "
          f"(Mahalanobis gate or too late); final sd x {np.sqrt(P[-1, 0, 0]):.3f} m, y {np.sqrt(P[-1, 1, 1]):.3f} m")
    return 0
