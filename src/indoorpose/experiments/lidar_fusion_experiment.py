"""``indoorpose experiment lidar-fusion``: LIDAR AMCL on raw wheel odometry, on the EKF's fused odometry, and
the EKF alone, with wheel slip (seed 004 [Yan2024] section 4: the EKF fuses odometry, IMU and UWB, and
AMCL takes its pose as odometry).

The office and the LIDAR are ``lidar-mcl``'s. The robot drives the corridor at 0.5 m/s and turns on the spot
at its ends (pi/2 rad/s), accelerating at 0.5 m/s^2 and 1.5 rad/s^2. Sensors, all drawn once per run and given to every
method:

- wheel odometry at 20 Hz: speed with a 2 % scale error and 0.01 m/s noise, yaw rate with 0.02 rad/s noise;
  slip episodes (on average one every 8 s, 1 s long) in which one wheel spins: the encoders report 10-30 %
  too much speed and a false yaw rate of 0.2-0.5 rad/s;
- an IMU gyro at 20 Hz: yaw rate with a 0.005 rad/s bias and 0.01 rad/s noise (it does not see the slip);
- UWB ranges at 10 Hz to four anchors at the office's corners (2.5 m high), 0.1 m noise, 5 % non-line-of-sight
  (1-3 m too long);
- a LIDAR scan at 5 Hz.

Methods: wheel odometry alone; the EKF alone (wheel + IMU + UWB, ``indoorpose fuse``'s filter); AMCL on the
wheel odometry; AMCL on the EKF's odometry without UWB (wheel + IMU, as ROS's robot_pose_ekf gives it); AMCL on
the EKF with UWB (the seed's system, :data:`SEED_CHAIN`: it loses to AMCL on the wheel odometry alone, because the
EKF's UWB corrections reach the particles as motion). AMCL starts from the seed's initial covariance around the true
start, with the same particle seed for every method.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from indoorpose.execution import ExecutionConfig
from indoorpose.experiments._base import Experiment, ExperimentResult, ProgressFn, Ticks, parallel_map
from indoorpose.experiments._figures import bar_figure
from indoorpose.experiments.lidar_experiment import SEED_COV
from indoorpose.filters.fused_amcl import AmclOnOdometry, OdometrySource, WheelDeadReckoning
from indoorpose.filters.fusion import PlanarFusion
from indoorpose.filters.lidar import LidarMCL, LidarMCLConfig
from indoorpose.filters.occupancy import FREE, Lidar2D, office_map
from indoorpose.measurements import ImuYawRate, UwbRange, WheelOdometry
from indoorpose.tables import format_table

__all__ = ["LIDAR_FUSION", "SlipDrive", "slip_drive", "run_lidar_fusion"]

DT_S = 0.05
ACCEL_MS2 = 0.5
YAW_ACCEL_RS2 = 1.5
SCAN_EVERY = 4  # a scan every 4 odometry periods: 5 Hz
#: seed 004's system: odometry, IMU and UWB fused in one EKF, whose pose AMCL takes as its odometry
SEED_CHAIN = "seed 004: AMCL on EKF (wheel + IMU + UWB)"
METHODS = ("wheel odometry alone", "EKF alone (wheel + IMU + UWB)", "AMCL on wheel odometry",
           "AMCL on EKF (wheel + IMU)", SEED_CHAIN)


@dataclass(frozen=True)
class SlipDrive:
    """One drive: the truth at each odometry period and every sensor's readings.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Seconds.
    truth : ndarray, shape (N, 3)
        ``(x, y, phi)``, metres and radians.
    measurements : list
        Wheel odometry, IMU and UWB, in time order.
    scans : list of (int, ndarray)
        Index into ``t`` and the ranges (m) of each scan.
    slipping : ndarray of bool, shape (N,)
    anchors : dict
        UWB anchor id -> (x, y, z).
    """

    t: NDArray[np.float64]
    truth: NDArray[np.float64]
    measurements: list
    scans: list
    slipping: NDArray[np.bool_]
    anchors: dict


def slip_drive(grid, lidar: Lidar2D, rng: np.random.Generator, duration_s: float) -> SlipDrive:
    """Simulate a corridor drive with wheel slip (module docstring) and every sensor's readings."""
    fr = grid.cells == FREE
    rows = [r for r in range(grid.shape[0]) if fr[r].mean() > 0.97]
    y = (float(np.mean(rows)) + 0.5) * grid.resolution
    w_m, h_m = grid.shape[1] * grid.resolution, grid.shape[0] * grid.resolution
    x_lo, x_hi = 1.0, w_m - 1.0
    n = int(duration_s / DT_S)
    t = np.arange(n, dtype=np.float64) * DT_S
    pose = np.array([rng.uniform(x_lo + 1, x_hi - 1), y, 0.0 if rng.random() < 0.5 else math.pi])
    truth, v_true, w_true = np.zeros((n, 3)), np.zeros(n), np.zeros(n)
    v = w = 0.0
    turned = None  # heading when a turn began
    for k in range(n):
        truth[k] = pose
        # drive at 0.5 m/s; near an end, brake and turn on the spot by pi (limited accelerations)
        heading = math.cos(pose[2])
        stop = v * v / (2 * ACCEL_MS2)
        if turned is None and not x_lo + stop <= pose[0] + math.copysign(stop + 0.05, heading) <= x_hi:
            turned = pose[2]
        if turned is not None:
            done = abs(math.atan2(math.sin(pose[2] - turned), math.cos(pose[2] - turned)))
            v_goal = 0.0
            w_goal = math.pi / 2 if v < 1e-6 and done + w * w / (2 * YAW_ACCEL_RS2) < math.pi else 0.0
            if done > math.pi - 0.02 and abs(w) < 1e-6:
                pose[2], turned = turned + math.pi, None
        else:
            v_goal, w_goal = 0.5, 0.0
        v += float(np.clip(v_goal - v, -ACCEL_MS2 * DT_S, ACCEL_MS2 * DT_S))
        w += float(np.clip(w_goal - w, -YAW_ACCEL_RS2 * DT_S, YAW_ACCEL_RS2 * DT_S))
        v_true[k], w_true[k] = v, w
        pose = pose + np.array([v * DT_S * math.cos(pose[2]), v * DT_S * math.sin(pose[2]), w * DT_S])
        pose[2] = math.atan2(math.sin(pose[2]), math.cos(pose[2]))
    # slip episodes: one wheel spins
    slipping = np.zeros(n, bool)
    slip_v, slip_w = np.zeros(n), np.zeros(n)
    k = int(rng.exponential(8.0) / DT_S)
    while k < n:
        m = min(n, k + int(1.0 / DT_S))
        slipping[k:m] = True
        slip_v[k:m] = rng.uniform(0.1, 0.3)
        slip_w[k:m] = rng.choice([-1.0, 1.0]) * rng.uniform(0.2, 0.5)
        k = m + int(rng.exponential(8.0) / DT_S)
    scale = 1.0 + rng.normal(0, 0.02)
    anchors = {"A": (0.0, 0.0, 2.5), "B": (w_m, 0.0, 2.5), "C": (w_m, h_m, 2.5), "D": (0.0, h_m, 2.5)}
    names = sorted(anchors)
    meas: list = []
    scans = []
    gyro_bias = 0.005
    for k in range(n):
        moving = v_true[k] > 0 or slipping[k]
        v_odo = scale * v_true[k] * (1 + slip_v[k]) + (slip_v[k] * 0.5 if slipping[k] else 0.0) \
            + rng.normal(0, 0.01) * moving
        w_odo = w_true[k] + slip_w[k] + rng.normal(0, 0.02)
        meas.append(WheelOdometry(float(t[k]), float(v_odo), float(w_odo)))
        meas.append(ImuYawRate(float(t[k]), float(w_true[k] + gyro_bias + rng.normal(0, 0.01))))
        if k % 2 == 0:
            a = names[(k // 2) % len(names)]
            d = np.linalg.norm(np.array([truth[k, 0], truth[k, 1], 0.0]) - np.asarray(anchors[a]))
            nlos = rng.uniform(1.0, 3.0) if rng.random() < 0.05 else 0.0
            meas.append(UwbRange(float(t[k]), a, float(d + nlos + rng.normal(0, 0.1))))
        if k % SCAN_EVERY == 0:
            scans.append((k, lidar.scan(grid, truth[k], rng)))
    return SlipDrive(t, truth, meas, scans, slipping, anchors)


def _fusion(drive: SlipDrive, uwb: bool) -> PlanarFusion:
    x0 = np.array([*drive.truth[0], 0.0, 0.0])
    P0 = np.diag([SEED_COV[0, 0], SEED_COV[1, 1], SEED_COV[2, 2], 0.1, 0.1])
    return PlanarFusion(x0, P0, float(drive.t[0]), drive.anchors if uwb else {})


def _feed(source, measurements, upto: float, start: int) -> int:
    """Give ``source`` the measurements from index ``start`` up to time ``upto`` (s); the next index."""
    i = start
    while i < len(measurements) and measurements[i].t <= upto + 1e-9:
        source.add(measurements[i])
        i += 1
    return i


def _track(drive: SlipDrive, method: str, grid, cfg: LidarMCLConfig, rng_seed) -> NDArray[np.float64]:
    """Position error (m) at each scan of ``method``."""
    use_uwb = "UWB" in method
    source: OdometrySource = (_fusion(drive, use_uwb) if "EKF" in method
                              else WheelDeadReckoning(drive.truth[0], float(drive.t[0])))
    amcl = None
    if method.startswith("AMCL"):
        mcl = LidarMCL(grid, cfg, np.random.default_rng(rng_seed))
        mcl.init_pose(drive.truth[0], SEED_COV)
        amcl = AmclOnOdometry(mcl, source)
    measurements = [m for m in drive.measurements if use_uwb or not isinstance(m, UwbRange)]
    errs, i = [], 0
    for k, ranges in drive.scans:
        tk = float(drive.t[k])
        i = _feed(source, measurements, tk, i)
        if amcl is not None:
            amcl.scan(tk, ranges)
            est = amcl.estimate()[0]
        else:
            est = source.pose_at(tk)
        errs.append(float(np.hypot(*(est[:2] - drive.truth[k, :2]))))
    return np.array(errs)


def run_lidar_fusion(seed: int = 0, quick: bool = False, progress: ProgressFn | None = None,
                     execution: ExecutionConfig | None = None) -> ExperimentResult:
    """AMCL on raw vs fused odometry vs the EKF alone, with wheel slip, the same drives for every method.

    The drives are drawn here, in order; each (drive, method) run is a task on ``execution``."""
    rng = np.random.default_rng([seed, 71])
    grid = office_map(np.random.default_rng([seed, 70]))  # lidar-mcl's office
    lidar = Lidar2D()
    n_rep = 2 if quick else 10
    duration = 30.0 if quick else 90.0
    cfg = LidarMCLConfig(max_particles=2000) if quick else LidarMCLConfig()
    tick = Ticks(progress, n_rep * len(METHODS))
    errs: dict[str, list] = {m: [] for m in METHODS}
    slip_share = []
    tasks = []
    for r in range(n_rep):
        drive = slip_drive(grid, lidar, rng, duration)
        slip_share.append(float(drive.slipping.mean()))
        tasks += [(drive, m, grid, cfg, [seed, r, 5]) for m in METHODS]
    for (_, m, *_), e in zip(tasks, parallel_map(_track, tasks, execution, tick)):
        errs[m].append(e)
    rows, cells = [], []
    for m in METHODS:
        e = np.concatenate(errs[m])
        final = np.array([x[-1] for x in errs[m]])
        rec = {"method": m, "runs": n_rep, "scans": int(e.size), "mean_m": float(e.mean()),
               "p95_m": float(np.quantile(e, 0.95)), "max_m": float(e.max()), "final_median_m": float(np.median(final)),
               "lost_pct": float(100 * np.mean(e > 0.5))}
        rows.append(rec)
        cells.append([m, f"{rec['mean_m']:.3f}", f"{rec['p95_m']:.3f}", f"{rec['max_m']:.2f}",
                      f"{rec['final_median_m']:.3f}", f"{rec['lost_pct']:.1f}"])
    by: dict[str, float] = {str(r["method"]): float(r["mean_m"]) for r in rows}  # type: ignore[arg-type]
    seed_chain, wheel = by[SEED_CHAIN], by["AMCL on wheel odometry"]
    text = "\n".join([
        f"lidar-fusion: AMCL on raw vs fused odometry vs the EKF alone (seed 004 section 4), lidar-mcl's office, "
        f"{n_rep} corridor drives of {duration:.0f} s with wheel slip ({100 * np.mean(slip_share):.0f} % of the time "
        f"slipping), every method on the same drives, readings and scans; {cfg.max_particles} particles max",
        format_table(["method", "mean err m", "p95 m", "max m", "final median m", "err > 0.5 m %"], cells),
        "",
        f"seed 004's chain (UWB inside the EKF that moves AMCL): {seed_chain:.3f} m mean, "
        f"{'worse' if seed_chain > wheel else 'better'} than AMCL on the wheel odometry alone ({wheel:.3f} m): "
        "the EKF's UWB corrections jump its pose, and AMCL takes each jump as motion of every particle",
        "without UWB in it (wheel + IMU, as ROS's robot_pose_ekf feeds AMCL): "
        f"{by['AMCL on EKF (wheel + IMU)']:.3f} m, "
        "the gyro carrying the turns through the slips; ROS keeps absolute sensors out of the odometry AMCL moves by",
        "seed 004 reports no accuracy figures for this chain; it states that AMCL on the EKF's fused odometry is "
        "more accurate than on the odometry alone",
    ])
    return ExperimentResult(text, rows, {"rows": rows, "slip_share": float(np.mean(slip_share))})


def plot_lidar_fusion(result: ExperimentResult, out: Path) -> list[str]:
    """Mean and 95th-percentile position error per method."""
    rows = result.rows
    return [bar_figure(out / "lidar_fusion.png", [r["method"] for r in rows],
                       {"mean": [r["mean_m"] for r in rows], "p95": [r["p95_m"] for r in rows]},
                       "position error [m]", "lidar-fusion: AMCL on raw vs fused odometry, wheel slip",
                       horizontal=True, logy=True, xlabel="method")]


LIDAR_FUSION = Experiment("lidar-fusion", run_lidar_fusion, plot=plot_lidar_fusion)
