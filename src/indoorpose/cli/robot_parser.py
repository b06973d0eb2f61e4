"""``indoorpose odometry`` and ``indoorpose drive``: seed 002 [LCAV2017]'s encoder odometry and robot commands."""

from __future__ import annotations

import sys
import time

import numpy as np

from indoorpose.cli._common import float_in, int_in

__all__ = ["add_parser", "run_odometry", "run_drive"]


def add_parser(sub) -> None:
    """Register ``odometry`` and ``drive``."""
    o = sub.add_parser("odometry", help="pulse log -> trajectory (TUM text)",
                       description="Integrate a pulse log (seed 002 Listing 1) into a trajectory; the first "
                                   "reading is the origin (the encoders are not zeroed when a log starts).")
    o.add_argument("pulses", metavar="PULSES.txt")
    o.add_argument("--out", metavar="TRAJ.tum", help="write the trajectory (TUM: time x y z qx qy qz qw)")
    _drive_args(o)
    o.set_defaults(run=run_odometry)
    d = sub.add_parser("drive", help="run a command file (or typed commands) on a robot; log the pulses",
                       description="Drive the (simulated) robot by a command file (seed 002 Listing 2) or "
                                   "interactively (f, b, r, l, s, end), logging the encoder readings between "
                                   "commands (Listing 1).")
    d.add_argument("commands", nargs="?", metavar="COMMANDS.txt")
    d.add_argument("--interactive", action="store_true", help="read commands from the terminal as they are typed")
    d.add_argument("--sim", action="store_true", help="use the simulated robot (lag, delay, rotation slip)")
    d.add_argument("--seed", type=int, default=0, help="simulated robot's random seed")
    d.add_argument("--log", metavar="PULSES.txt", help="write the pulse log here")
    d.add_argument("--truth", metavar="TRUTH.tum", help="simulation: write the true trajectory")
    _drive_args(d)
    d.set_defaults(run=run_drive)


def _drive_args(p) -> None:
    p.add_argument("--wheel-base", type=float_in(0, 100, low_open=True), default=0.40, metavar="M")
    p.add_argument("--wheel-diameter", type=float_in(0, 100, low_open=True), default=0.31, metavar="M")
    p.add_argument("--pulses-per-rev", type=int_in(1, 1_000_000_000), default=22016)


def _drive(args):
    from indoorpose.robot.odometry import DiffDrive

    return DiffDrive(args.pulses_per_rev, args.wheel_base, args.wheel_diameter)


def run_odometry(args) -> int:
    """Print (and write) the trajectory of a pulse log."""
    from indoorpose.cli._common import check_outputs, format_table
    from indoorpose.robot.logs import read_pulse_log
    from indoorpose.robot.odometry import command_mismatches, integrate_pulses, phi_from_theta
    from indoorpose.trajectories import write_planar_tum

    check_outputs({"--out": args.out}, inputs=[args.pulses])

    recs = read_pulse_log(args.pulses)
    if not recs:
        raise ValueError(f"{args.pulses}: no readings")
    # the encoders are not zeroed when a log starts (seed 002's Listing 1 begins at -10048 -10837): the first
    # reading, logged with the first command before any motion (a stop, in the seed's logs and ours), is the origin
    counts = np.array([[r.left, r.right] for r in recs], float)
    poses = integrate_pulses(counts, _drive(args))
    t = np.array([r.time_s if r.time_s is not None else float(i) for i, r in enumerate(recs)])
    rows = [[r.command, r.left, r.right, f"{p[0]:.3f}", f"{p[1]:.3f}", f"{np.degrees(p[2]):.1f}"]
            for r, p in zip(recs, poses)]
    print(f"origin: the first reading ({recs[0].command}: {recs[0].left} {recs[0].right}) is x = y = 0, "
          "theta = 0", file=sys.stderr)
    print(format_table(["command", "left", "right", "x m", "y m", "theta deg (cw from y)"], rows))
    for line in command_mismatches([r.command for r in recs], poses):
        # (seed 002's Listing 1 has one: its 'l' turns the robot 172 deg clockwise by its own formulas)
        print(f"{args.pulses}: {line} (l = 2 pi R p / N, the right encoder counting backwards)", file=sys.stderr)
    if args.out:
        write_planar_tum(args.out, t, poses[:, :2], phi_from_theta(poses[:, 2]))
        print(f"{args.out}: {len(poses)} poses (TUM; heading as yaw counter-clockwise from x)")
    return 0


def run_drive(args) -> int:
    """Run commands on the simulated robot, print and log the readings."""
    from indoorpose.cli._common import check_outputs
    from indoorpose.robot.driver import SimRobotConfig, SimulatedRobot, run_commands
    from indoorpose.robot.logs import COMMANDS, PulseRecord, read_command_file, write_pulse_log
    from indoorpose.robot.odometry import phi_from_theta
    from indoorpose.trajectories import write_planar_tum

    check_outputs({"--log": args.log, "--truth": args.truth}, inputs=[args.commands])

    if not args.sim:
        raise ValueError("only the simulated robot is built in: pass --sim (a real robot plugs in through "
                         "indoorpose.robot.RobotDriver)")
    robot = SimulatedRobot(SimRobotConfig(drive=_drive(args)), np.random.default_rng(args.seed))
    if args.interactive == bool(args.commands):
        raise ValueError("give either a command file or --interactive")
    if args.commands:
        records, truth = run_commands(robot, read_command_file(args.commands))
    else:
        records, poses = [], [robot.pose.copy()]
        print("commands: f b r l s end", file=sys.stderr)
        last = time.monotonic()
        for line in sys.stdin:
            cmd = line.strip().lower()
            if not cmd:
                continue
            if cmd not in COMMANDS:
                print(f"unknown command {cmd!r} (f, b, r, l, s, end)", file=sys.stderr)
                continue
            now = time.monotonic()
            robot.advance(now - last)
            last = now
            left, right = robot.read_counts()
            # the readings when this command is sent, then the command (the seed's log alternates them)
            if records:
                records[-1] = PulseRecord(records[-1].command, left, right, robot.time_s)
            records.append(PulseRecord(cmd, left, right, robot.time_s))
            poses.append(robot.pose.copy())
            print(f"{cmd}\n{left}\t{right}", flush=True)
            robot.send(cmd)
            if cmd == "end":
                robot.advance(1.0)
                left, right = robot.read_counts()
                records[-1] = PulseRecord("end", left, right, robot.time_s)
                poses[-1] = robot.pose.copy()
                break
        truth = np.array(poses)
    for r in records if args.commands and not args.log else []:  # no --log: the log goes to stdout
        print(f"{r.command}\n{r.left}\t{r.right}")
    if args.log:
        write_pulse_log(args.log, records)
        print(f"{args.log}: {len(records)} records", file=sys.stderr)
    if args.truth and truth is not None:
        # the pose at each reading (the log's rows; truth[0] is the pose before the first command)
        t = np.array([r.time_s for r in records])
        at = truth[1:1 + len(t)]
        write_planar_tum(args.truth, t[:len(at)], at[:, :2], phi_from_theta(at[:, 2]))
    print(f"simulated rotation slip this run: {100 * robot.slip:.1f} % of the wheel travel", file=sys.stderr)
    return 0
