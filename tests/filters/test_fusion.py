"""EKF core and the planar fusion of odometry, IMU, UWB and visual fixes (seed 004 section 4)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from indoorpose.filters.ekf import EKF, gate_threshold
from indoorpose.filters.fusion import (
    FusionConfig,
    ImuYawRate,
    PlanarFusion,
    PoseFix,
    PositionFix,
    UwbRange,
    WheelOdometry,
)


def _plain_kf(x, P, F, Q, H, R, z):
    """Textbook Kalman filter step (standard covariance form, explicit inverse)."""
    x = F @ x
    P = F @ P @ F.T + Q
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    x = x + K @ (z - H @ x)
    P = (np.eye(len(x)) - K @ H) @ P
    return x, P


@given(st.integers(0, 10_000), st.integers(1, 30))
@settings(max_examples=40, deadline=None)
def test_linear_ekf_equals_the_plain_kalman_filter(seed, steps):
    rng = np.random.default_rng(seed)
    dt = 0.1
    F = np.eye(4)
    F[0, 2] = F[1, 3] = dt
    Q = 0.01 * np.eye(4)
    H = np.eye(2, 4)
    R = np.diag([0.05, 0.02])
    x0, P0 = rng.normal(0, 1, 4), np.eye(4)
    ekf = EKF(x0, P0)
    x, P = x0.copy(), P0.copy()
    for _ in range(steps):
        z = rng.normal(0, 1, 2)
        ekf.predict(None, F, Q)
        ekf.update(z, H @ ekf.x, H, R)
        x, P = _plain_kf(x, P, F, Q, H, R, z)
    assert np.allclose(ekf.x, x, atol=1e-12, rtol=0) and np.allclose(ekf.P, P, atol=1e-12, rtol=0)


def test_gate_rejects_an_outlier_and_leaves_the_state():
    ekf = EKF(np.zeros(2), np.eye(2) * 0.01)
    r = ekf.update([5.0, 0.0], [0.0, 0.0], np.eye(2), np.eye(2) * 0.01, gate=gate_threshold(2))
    assert not r.accepted and r.nis > r.threshold and np.all(ekf.x == 0)
    r = ekf.update([0.1, 0.0], [0.0, 0.0], np.eye(2), np.eye(2) * 0.01, gate=gate_threshold(2))
    assert r.accepted and ekf.x[0] == pytest.approx(0.05)


ANCHORS = {"A": (0.0, 0.0, 2.5), "B": (10.0, 0.0, 2.5), "C": (10.0, 8.0, 2.5), "D": (0.0, 8.0, 2.5)}


def _circle_run(rng, T=60.0, dt=0.05, outliers=0.0):
    """A robot on a circle (r = 3 m around (5, 4)); noisy odometry, IMU and 4 UWB anchors at 10 Hz."""
    v, w = 0.5, 0.5 / 3.0
    meas, truth, bad = [], [], set()
    for k in range(int(T / dt)):
        t = (k + 1) * dt
        ang = -math.pi / 2 + w * t
        x, y, phi = 5 + 3 * math.cos(ang), 4 + 3 * math.sin(ang), ang + math.pi / 2
        truth.append((t, x, y, phi))
        meas.append(WheelOdometry(t, v * (1 + rng.normal(0, 0.02)), w + rng.normal(0, 0.02)))
        meas.append(ImuYawRate(t, w + rng.normal(0, 0.005), 0.005))
        if k % 2 == 0:
            for a, (ax, ay, az) in ANCHORS.items():
                r = math.sqrt((x - ax) ** 2 + (y - ay) ** 2 + az ** 2) + rng.normal(0, 0.1)
                if rng.random() < outliers:
                    r += 3.0  # non-line-of-sight
                    bad.add((round(t, 6), a))
                meas.append(UwbRange(t, a, r, 0.1))
    return meas, np.array(truth), bad


def _start():
    return np.array([5.0, 1.0, 0.0, 0.5, 0.5 / 3.0]), np.diag([0.5, 0.5, 0.3, 0.1, 0.1]) ** 2


def test_fusion_tracks_a_circle_and_rejects_nlos_ranges():
    rng = np.random.default_rng(3)
    meas, truth, bad = _circle_run(rng, outliers=0.1)
    x0, P0 = _start()
    f = PlanarFusion(x0, P0, anchors=ANCHORS)
    t, X, P = f.run(meas)
    # compare at the truth times
    idx = np.searchsorted(t, truth[:, 0], side="right") - 1
    err = np.hypot(X[idx, 0] - truth[:, 1], X[idx, 1] - truth[:, 2])
    assert np.median(err[200:]) < 0.08 and err[200:].max() < 0.3
    rejected = {(round(e.t, 6), e.kind.split()[1]) for e in f.events if not e.accepted}
    assert all(e.kind.startswith("uwb") and "Mahalanobis" in e.reason for e in f.events if not e.accepted)
    # nearly every NLOS range is rejected, nearly no good one
    assert len(rejected & bad) >= 0.9 * len(bad) and len(rejected - bad) <= 0.02 * len(bad) + 3
    # the covariance stays symmetric positive definite
    assert np.all(np.linalg.eigvalsh(f.P) > 0) and np.allclose(f.P, f.P.T)


def test_out_of_order_measurements_give_the_in_order_result():
    rng = np.random.default_rng(4)
    meas, _, _ = _circle_run(rng, T=10.0)
    x0, P0 = _start()
    a = PlanarFusion(x0, P0, anchors=ANCHORS)
    a.run(meas)
    # swap neighbouring blocks: late by up to 0.3 s, within the 2 s window
    shuffled = list(meas)
    for i in range(0, len(shuffled) - 12, 12):
        shuffled[i:i + 12] = shuffled[i + 6:i + 12] + shuffled[i:i + 6]
    b = PlanarFusion(x0, P0, anchors=ANCHORS)
    b.run(shuffled)
    assert np.allclose(a.x, b.x, atol=1e-9) and np.allclose(a.P, b.P, atol=1e-9)
    assert any("out of order" in e.reason for e in b.events)
    late = b.add(PositionFix(b.t - 5.0, (0.0, 0.0)))
    assert not late.accepted and "beyond the 2 s window" in late.reason


def test_pose_fix_wraps_the_heading_and_bad_input_is_named():
    x0 = np.array([0.0, 0.0, math.pi - 0.05, 0.0, 0.0])
    f = PlanarFusion(x0, np.diag([1.0, 1.0, 0.1, 0.01, 0.01]), config=FusionConfig(gate_probability=1.0))
    f.add(PoseFix(0.1, (0.0, 0.0, -math.pi + 0.05), ((1e-4, 0, 0), (0, 1e-4, 0), (0, 0, 1e-4))))
    assert abs(abs(f.x[2]) - math.pi) < 0.06  # moved across +-pi, not through 0
    with pytest.raises(ValueError, match="unknown anchor 'Z'"):
        PlanarFusion(x0, np.eye(5), anchors=ANCHORS).add(UwbRange(0.1, "Z", 3.0))
    with pytest.raises(ValueError, match="must be finite and >= 0"):
        PlanarFusion(x0, np.eye(5), anchors=ANCHORS).add(UwbRange(0.1, "A", -1.0))
    with pytest.raises(ValueError, match="non-finite time stamp"):
        f.add(ImuYawRate(float("nan"), 0.0))


def test_cli_fuse_streams_and_bad_rows(tmp_path, capsys, figures):
    from indoorpose.cli.main import main
    from indoorpose.trajectories import read_tum

    rng = np.random.default_rng(5)
    meas, truth, _ = _circle_run(rng, T=20.0, outliers=0.05)
    (tmp_path / "anchors.csv").write_text("id,x,y,z\n" +
                                           "".join(f"{k},{x},{y},{z}\n" for k, (x, y, z) in ANCHORS.items()))
    (tmp_path / "odo.csv").write_text("t,v,omega\n" + "".join(f"{m.t},{m.v},{m.omega}\n" for m in meas
                                                             if isinstance(m, WheelOdometry)))
    (tmp_path / "imu.csv").write_text("t,omega,sigma\n" + "".join(f"{m.t},{m.omega},0.005\n" for m in meas
                                                                 if isinstance(m, ImuYawRate)))
    (tmp_path / "uwb.csv").write_text("t,anchor,range\n" + "".join(f"{m.t},{m.anchor},{m.range_m}\n" for m in meas
                                                                  if isinstance(m, UwbRange)))
    args = ["fuse", "--odometry", str(tmp_path / "odo.csv"), "--imu", str(tmp_path / "imu.csv"),
            "--uwb", str(tmp_path / "uwb.csv"), "--anchors", str(tmp_path / "anchors.csv"),
            "--initial-pose", "5,1,0", "--out", str(tmp_path / "fused.tum"), "--csv", str(tmp_path / "fused.csv"),
            "--plot", str(tmp_path / "fused.png")]
    assert main(args) == 0
    out = capsys.readouterr()
    assert "rejected" in out.out and "Mahalanobis" in out.err
    assert f"{tmp_path / 'fused.png'}: top view of the fused trajectory" in out.err
    traj = read_tum(tmp_path / "fused.tum")
    assert len(traj.stamps) == len(truth)
    err = np.hypot(traj.positions[:, 0] - truth[:, 1], traj.positions[:, 1] - truth[:, 2])
    assert np.median(err[100:]) < 0.1
    assert (tmp_path / "fused.png").read_bytes()[:4] == b"\x89PNG"
    figures.check()
    ax = figures.named("fused.png").axes[0]
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert ax.get_title() and ax.get_aspect() == 1.0 and "start" in legend and "end" in legend
    assert "UWB anchors (4)" in legend and {t.get_text() for t in ax.texts} == set(ANCHORS)
    # bad rows are named
    (tmp_path / "uwb_bad.csv").write_text("t,anchor,range\n0.1,A,3.0\n0.2,Q,4.0\n")
    assert main(args[:5] + ["--uwb", str(tmp_path / "uwb_bad.csv"), "--anchors", str(tmp_path / "anchors.csv"),
                            "--initial-pose", "5,1,0", "--out", str(tmp_path / "x.tum")]) == 2
    assert "uwb_bad.csv: line 3: field anchor: unknown anchor 'Q'" in capsys.readouterr().err
    (tmp_path / "odo_bad.csv").write_text("t,v,omega\n0.2,0.5,0\n0.1,0.5,0\n")
    assert main(["fuse", "--odometry", str(tmp_path / "odo_bad.csv"), "--initial-pose", "0,0,0",
                 "--out", str(tmp_path / "x.tum")]) == 2
    assert "odo_bad.csv: line 3: time 0.1 s goes backwards" in capsys.readouterr().err


def test_locate_csv_with_time_stamps_feeds_position_fixes(tmp_path):
    from indoorpose.filters.fusion import PositionFix
    from indoorpose.readers.streams import read_visual_fixes

    (tmp_path / "fixes.csv").write_text(
        "t,image,status,reason,method,x_m,y_m,z_m,std_x_m,std_y_m,std_z_m\n"
        "0.5,a.png,ok,,resection,1.0,2.0,1.5,0.01,0.02,0.01\n"
        "1.0,b.png,failed,too few markers,resection,,,,,,\n"
        "1.5,c.png,ok,,resection,1.1,2.1,1.5,0.01,0.01,0.01\n")
    fixes = read_visual_fixes(tmp_path / "fixes.csv")
    assert [f.t for f in fixes] == [0.5, 1.5] and all(isinstance(f, PositionFix) for f in fixes)
    assert fixes[0].xy == (1.0, 2.0) and fixes[0].cov[1][1] == pytest.approx(0.0004)


def test_a_filter_locked_out_by_its_gate_comes_back():
    """A filter 3 m off with a small covariance rejects every UWB range: after relock_s of rejections one is
    applied with the covariance inflated, and the filter converges; with relock_s=None it stays locked out."""
    from indoorpose.filters.fusion import FusionConfig, PlanarFusion
    from indoorpose.measurements import UwbRange, WheelOdometry

    anchors = {"A": (0.0, 0.0, 2.5), "B": (10.0, 0.0, 2.5), "C": (10.0, 8.0, 2.5), "D": (0.0, 8.0, 2.5)}
    truth = np.array([5.0, 4.0, 0.0])
    final = {}
    for relock in (1.0, None):
        rng = np.random.default_rng(3)
        f = PlanarFusion(np.array([2.0, 4.0, 0.0, 0.0, 0.0]), np.diag([0.01, 0.01, 0.01, 1e-4, 1e-4]),
                         anchors=anchors, config=FusionConfig(relock_s=relock))
        events = []
        for k in range(1, 101):
            t = 0.05 * k
            f.add(WheelOdometry(t, 0.0, 0.0))
            a = "ABCD"[k % 4]
            r = float(np.linalg.norm(np.r_[truth[:2], 0.0] - anchors[a]) + rng.normal(0, 0.05))
            events.append(f.add(UwbRange(t, a, r)))
        final[relock] = (float(np.hypot(*(f.x[:2] - truth[:2]))), events)
    err, events = final[1.0]
    relocked = [e for e in events if "gate lock-out" in e.reason]
    assert relocked and all(e.accepted for e in relocked) and relocked[0].t >= 1.0
    assert err < 0.2
    err_off, events_off = final[None]
    assert err_off > 2.5 and not any(e.accepted for e in events_off)
