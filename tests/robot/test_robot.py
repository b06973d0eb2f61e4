"""Seed 002's robot: encoder odometry, command files and pulse logs, the simulated robot, the planner."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from indoorpose._io import FileFormatError
from indoorpose.robot import (
    DiffDrive,
    PulseRecord,
    SimRobotConfig,
    SimulatedRobot,
    commands_for_path,
    integrate_pulses,
    parse_commands,
    plan_point_to_point,
    read_pulse_log,
    run_commands,
    write_pulse_log,
)

D = DiffDrive()


def test_known_moves():
    p = 22016  # one wheel turn: pi * 0.31 m
    # forward: left counts up, the right encoder (mounted the other way) counts down
    poses = integrate_pulses([[0, 0], [p, -p]])
    assert poses[1] == pytest.approx([0.0, math.pi * 0.31, 0.0], abs=1e-12)
    # turn on the spot, right (clockwise): both raw counts up; theta' = l / (L/2)
    poses = integrate_pulses([[0, 0], [p, p]])
    assert poses[1] == pytest.approx([0.0, 0.0, math.pi * 0.31 / 0.2], abs=1e-12)
    # a right angle then forward: theta = 90 deg from y is the +x direction
    q = round(22016 * (math.pi / 2 * 0.2) / (math.pi * 0.31))
    poses = integrate_pulses([[0, 0], [q, q], [q + p, q - p]])
    assert poses[2, 0] == pytest.approx(math.pi * 0.31, rel=1e-3) and abs(poses[2, 1]) < 1e-3


@given(st.lists(st.tuples(st.sampled_from(["f", "b", "r", "l"]), st.integers(1, 40000)), min_size=1, max_size=12))
@settings(max_examples=60, deadline=None)
def test_integration_matches_the_analytic_path(moves):
    """Straight moves and turns on the spot, integrated from the counts, land where geometry says."""
    k = D.metres_per_pulse
    counts = [[0, 0]]
    x = y = th = 0.0
    for m, n in moves:
        left, right = counts[-1]
        if m in "fb":
            s = n if m == "f" else -n
            counts.append([left + s, right - s])
            x += s * k * math.sin(th)
            y += s * k * math.cos(th)
        else:
            s = n if m == "r" else -n
            counts.append([left + s, right + s])
            th += 2 * s * k / D.wheel_base_m
    poses = integrate_pulses(np.array(counts))
    assert poses[-1] == pytest.approx([x, y, th], abs=1e-9)


def test_command_files_and_their_errors():
    cmds = parse_commands("0\ts\n1 r\n3 s  # stop turning\n4 f\n4.8 s\n5 b\n7.5 s\n")
    assert [c.name for c in cmds] == ["s", "r", "s", "f", "s", "b", "s"] and cmds[4].time_s == 4.8
    for text, msg in [("0 s\n1 x\n", "line 2: unknown command 'x'"),
                      ("0 s\n2 f\n1 s\n", "line 3: time 1 s goes backwards"),
                      ("0 s\nsoon f\n", "line 2: time 'soon' is not a number"),
                      ("0 s\n1 end\n2 f\n", "line 3: command after 'end'"),
                      ("0 s f\n", "line 1: expected 'TIME COMMAND'"),
                      ("# nothing\n", "no commands")]:
        with pytest.raises(FileFormatError, match=msg):
            parse_commands(text, "cmd.txt")


def test_pulse_log_round_trip_and_errors(tmp_path):
    recs = [PulseRecord("s", -10048, -10837), PulseRecord("b", -15031, -4780), PulseRecord("l", -2003, 9402)]
    write_pulse_log(tmp_path / "out.txt", recs)
    assert read_pulse_log(tmp_path / "out.txt") == recs
    timed = [PulseRecord("f", 1, 2, 0.5), PulseRecord("s", 3, 4, 1.25)]
    write_pulse_log(tmp_path / "t.txt", timed)
    assert read_pulse_log(tmp_path / "t.txt") == timed
    (tmp_path / "bad.txt").write_text("s\n10 20\nf\n30 x\n")
    with pytest.raises(FileFormatError, match="bad.txt: line 4: encoder readings must be integers"):
        read_pulse_log(tmp_path / "bad.txt")
    (tmp_path / "bad2.txt").write_text("s\n10 20\nf\n")
    with pytest.raises(FileFormatError, match="line 3: command 'f' has no encoder readings"):
        read_pulse_log(tmp_path / "bad2.txt")
    (tmp_path / "bad3.txt").write_text("s\n1 2 5.0\nf\n3 4 2.0\n")
    with pytest.raises(FileFormatError, match="line 4: time 2 s goes backwards"):
        read_pulse_log(tmp_path / "bad3.txt")


def test_simulated_robot_slips_while_rotating_and_odometry_overstates_the_turn():
    cmds = parse_commands("0 s\n1 r\n3 s\n4 f\n6 s\n")
    turns = []
    for seed in range(4):
        robot = SimulatedRobot(rng=np.random.default_rng(seed))
        recs, truth = run_commands(robot, cmds)
        odo = integrate_pulses(np.array([[0, 0]] + [[r.left, r.right] for r in recs]))
        # the counted turn is larger than the true one by the run's slip
        ratio = truth[-1, 2] / odo[-1, 2]
        assert ratio == pytest.approx(1 - robot.slip, abs=0.01)
        turns.append(truth[-1, 2])
    assert np.ptp(turns) > 0.05  # slip varies run to run
    # no slip, no lag, no delay: odometry is the truth
    ideal = SimRobotConfig(accel_tau_s=1e-3, delay_s=0.0, delay_jitter_s=0.0, rotation_slip=(0.0, 0.0))
    robot = SimulatedRobot(ideal, np.random.default_rng(0))
    recs, truth = run_commands(robot, cmds)
    odo = integrate_pulses(np.array([[0, 0]] + [[r.left, r.right] for r in recs]))
    assert np.abs(odo - truth).max() < 2e-3


def test_planner_and_command_path_reach_the_waypoints():
    turn, s = plan_point_to_point((0.0, 0.0, 0.0), (1.0, 1.0))
    assert turn == pytest.approx(math.pi / 4) and s == pytest.approx(math.sqrt(2))
    turn, _ = plan_point_to_point((0.0, 0.0, math.pi / 2), (0.0, -1.0))  # facing +x, target behind-right
    assert turn == pytest.approx(math.pi / 2)
    assert plan_point_to_point((1.0, 2.0, 0.3), (1.0, 2.0)) == (0.0, 0.0)
    ideal = SimRobotConfig(accel_tau_s=1e-3, delay_s=0.0, delay_jitter_s=0.0, rotation_slip=(0.0, 0.0), dt_s=0.001)
    way = np.array([[0.0, 1.0], [1.0, 1.0], [1.0, 0.0]])
    robot = SimulatedRobot(ideal, np.random.default_rng(0))
    run_commands(robot, commands_for_path((0.0, 0.0, 0.0), way, ideal))
    assert np.hypot(*(robot.pose[:2] - way[-1])) < 0.01
    # with the seed's lag, delay and slip the same file misses: why the seed calls in-advance runs imprecise
    robot = SimulatedRobot(rng=np.random.default_rng(1))
    run_commands(robot, commands_for_path((0.0, 0.0, 0.0), way))
    assert np.hypot(*(robot.pose[:2] - way[-1])) > 0.05


def test_cli_drive_and_odometry(tmp_path, capsys):
    from indoorpose.cli.main import main
    from indoorpose.trajectories import read_tum

    (tmp_path / "command.txt").write_text("0 s\n1 r\n3 s\n4 f\n4.8 s\n5 b\n7.5 s\n")
    assert main(["drive", str(tmp_path / "command.txt"), "--sim", "--log", str(tmp_path / "out.txt"),
                 "--truth", str(tmp_path / "truth.tum")]) == 0
    out = capsys.readouterr()
    assert out.out == "" and "rotation slip" in out.err and "out.txt: 7 records" in out.err  # the log is in the file
    assert (tmp_path / "out.txt").read_text().startswith("s\n0\t0\t1.000\nr\n")
    assert main(["drive", str(tmp_path / "command.txt"), "--sim"]) == 0  # no --log: the log on stdout
    assert capsys.readouterr().out.startswith("s\n0\t0\nr\n")
    assert main(["odometry", str(tmp_path / "out.txt"), "--out", str(tmp_path / "odo.tum")]) == 0
    odo, truth = read_tum(tmp_path / "odo.tum"), read_tum(tmp_path / "truth.tum")
    assert len(odo.stamps) == len(truth.stamps) == 7  # a pose per reading, the first the origin
    assert np.allclose(odo.stamps, truth.stamps)
    (tmp_path / "bad.txt").write_text("0 s\n1 x\n")
    assert main(["drive", str(tmp_path / "bad.txt"), "--sim"]) == 2
    assert "bad.txt: line 2: unknown command 'x'" in capsys.readouterr().err
    assert main(["drive", str(tmp_path / "command.txt")]) == 2
    assert "pass --sim" in capsys.readouterr().err


# seed 002's Listing 1 (output.txt), as printed: its encoders were not zeroed when the log began
LISTING_1 = "s\n-10048\t-10837\nb\n-15031\t-4780\ns\n-15031\t-4780\nl\n-2003\t9402\ns\n-2003\t9402\n" \
            "f\n4030\t3528\ns\n4030\t3528\n"


def test_odometry_of_the_seeds_listing_1_starts_at_its_first_reading(tmp_path, capsys):
    """The first reading is the origin: no false first turn (taking the encoders to start at 0 gave -132 deg)."""
    from indoorpose.cli.main import main
    from indoorpose.robot.odometry import integrate_pulses
    from indoorpose.trajectories import read_tum

    (tmp_path / "output.txt").write_text(LISTING_1)
    assert main(["odometry", str(tmp_path / "output.txt"), "--out", str(tmp_path / "odo.tum")]) == 0
    out = capsys.readouterr()
    assert "origin: the first reading (s: -10048 -10837)" in out.err
    rows = [line.split() for line in out.out.splitlines()[2:9]]
    assert [r[0] for r in rows] == ["s", "b", "s", "l", "s", "f", "s"]
    assert [float(v) for v in rows[0][3:]] == [0.0, 0.0, 0.0]
    counts = np.array([[-10048, -10837], [-15031, -4780], [-15031, -4780], [-2003, 9402], [-2003, 9402],
                       [4030, 3528], [4030, 3528]], float)
    expected = integrate_pulses(counts)
    got = np.array([[float(v) for v in r[3:]] for r in rows])
    np.testing.assert_allclose(got[:, :2], expected[:, :2], atol=5e-4)
    np.testing.assert_allclose(got[:, 2], np.degrees(expected[:, 2]), atol=0.05)
    assert abs(got[1, 2]) < 60  # the 'b' leg: well short of the false -132 deg the zero origin gave
    assert np.array_equal(got[1], got[2]) and np.array_equal(got[3], got[4])  # a stop does not move the robot
    assert len(read_tum(tmp_path / "odo.tum").stamps) == 7
    # the seed's own inconsistency, said: its 'l' (a left turn) turns the robot 172 deg clockwise by its formulas
    warned = [line for line in out.err.splitlines() if "against the command" in line]
    assert len(warned) == 1 and "reading 4, 'l'" in warned[0] and "172.4 deg clockwise" in warned[0]


def test_command_mismatches_name_each_contradicting_motion_and_nothing_else():
    from indoorpose.robot.odometry import DiffDrive, command_mismatches, integrate_pulses

    k = 1.0 / DiffDrive().metres_per_pulse  # pulses per metre of wheel travel
    # forward 1 m, a right turn of 90 deg (each wheel 0.1 pi m), a "left" turn that turns right, backward 0.5 m
    turn = int(round(0.1 * np.pi * k))
    steps = [("s", 0, 0), ("f", k, -k), ("r", turn, turn), ("l", turn, turn), ("b", -0.5 * k, 0.5 * k)]
    counts = np.cumsum([[dl, dr] for _, dl, dr in steps], axis=0)
    poses = integrate_pulses(counts)
    said = command_mismatches([c for c, _, _ in steps], poses)
    assert len(said) == 1 and said[0].startswith("reading 4, 'l'") and "90.0 deg clockwise" in said[0]
    relabelled = ["s", "b", "r", "r", "f"]  # forward called backward and backward called forward
    said = command_mismatches(relabelled, poses)
    assert [s.split(",")[0] for s in said] == ["reading 2", "reading 5"]
    assert "1.000 m forward" in said[0] and "0.500 m backward" in said[1]


def test_cli_interactive_drive_logs_readings_between_commands(tmp_path, capsys, monkeypatch):
    import io

    from indoorpose.cli import robot_parser
    from indoorpose.cli.main import main

    clock = iter([0.0, 1.0, 2.0, 4.0, 5.0, 6.0])  # start, then when each valid typed line arrives (s)
    monkeypatch.setattr(robot_parser.time, "monotonic", lambda: next(clock))
    monkeypatch.setattr("sys.stdin", io.StringIO("s\nf\nwhat\ns\nr\nend\n"))
    assert main(["drive", "--interactive", "--sim", "--log", str(tmp_path / "typed.txt")]) == 0
    err = capsys.readouterr().err
    assert "unknown command 'what'" in err
    recs = read_pulse_log(tmp_path / "typed.txt")
    assert [r.command for r in recs] == ["s", "f", "s", "r", "end"]
    # forward for ~2 s: the left count rose and the right one fell; the turn moved both up
    f_left = recs[1].left - recs[0].left
    f_right = recs[1].right - recs[0].right
    assert f_left > 5000 and f_right < -5000
    assert recs[3].left > recs[2].left and recs[3].right > recs[2].right
