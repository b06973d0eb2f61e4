"""Planar fusion of wheel odometry, IMU yaw rate, UWB and visual fixes with an EKF (seed 004 [Yan2024], section 4).

State ``x = (px, py, phi, v, omega)``: position (m), heading (rad, counter-clockwise from the x
axis), forward speed (m/s) and yaw rate (rad/s). Between measurements the robot moves as a
unicycle at constant speed and yaw rate (midpoint heading); speed and yaw rate are random walks
driven by white acceleration noise (``q_v`` m^2/s^3, ``q_omega`` rad^2/s^3).

Measurements (each with its time stamp ``t`` in seconds and its noise):

- :class:`WheelOdometry` - speed and yaw rate from the encoders over the last interval;
- :class:`ImuYawRate` - the gyro's yaw rate;
- :class:`UwbRange` - range to a known anchor (3-D: anchors and the robot's tag have heights);
- :class:`PositionFix` - (x, y) with covariance, e.g. a UWB module's own position;
- :class:`PoseFix` - (x, y, phi) with covariance, e.g. ``indoorpose locate``.

Every update is gated by its Mahalanobis distance (chi-square at ``gate_probability``); rejected
measurements are reported, not applied. A gate can lock a filter out: once the state is off (a turn
missed while the wheels slipped), every reading disagrees with it and is rejected, and the filter
never comes back. So a kind of measurement (odometry, IMU, UWB, a position or pose source) rejected
at every arrival for ``relock_s`` seconds is applied: the covariance is inflated until that reading
sits on the gate (``P <- P d^2 / threshold``), the reading is applied, and the event says so.

Measurements may arrive out of order: the filter keeps
the last ``lag_s`` seconds of states and replays from the one before a late measurement; older
ones are rejected as too late. A measurement with no newer information (a missing sensor) simply
leaves the filter predicting.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from indoorpose.filters.ekf import EKF, gate_threshold
from indoorpose.measurements import ImuYawRate, Measurement, PoseFix, PositionFix, UwbRange, WheelOdometry

__all__ = ["FusionConfig", "WheelOdometry", "ImuYawRate", "UwbRange", "PositionFix", "PoseFix", "FusionEvent",
           "PlanarFusion", "unicycle_step", "initial_state"]


@dataclass(frozen=True)
class FusionConfig:
    """Process noise, gating and the out-of-order window.

    Attributes
    ----------
    q_v : float
        Acceleration noise density, m^2/s^3.
    q_omega : float
        Yaw acceleration noise density, rad^2/s^3.
    gate_probability : float
        Chi-square probability of the Mahalanobis gate (None-like 1.0 turns gating off).
    lag_s : float
        How late a measurement may arrive and still be used.
    tag_height_m : float
        Height of the robot's UWB tag (for 3-D ranges to anchors).
    relock_s : float or None
        A kind of measurement rejected at every arrival for this long (seconds) is applied with the
        covariance inflated (the gate lock-out; module docstring). None: never.
    """

    q_v: float = 0.05
    q_omega: float = 0.05
    gate_probability: float = 0.997
    lag_s: float = 2.0
    tag_height_m: float = 0.0
    relock_s: float | None = 1.0


@dataclass
class FusionEvent:
    """What happened to one measurement."""

    t: float
    kind: str
    accepted: bool
    nis: float = float("nan")
    reason: str = ""


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def unicycle_step(x: NDArray[np.float64], dt: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Move the state by dt at constant speed and yaw rate; return the new state and the Jacobian.

    Parameters
    ----------
    x : ndarray, shape (5,)
    dt : float, seconds

    Returns
    -------
    x_new : ndarray, shape (5,)
    F : ndarray, shape (5, 5)
    """
    px, py, phi, v, w = x
    mid = phi + 0.5 * w * dt
    c, s = math.cos(mid), math.sin(mid)
    out = np.array([px + v * dt * c, py + v * dt * s, float(_wrap(phi + w * dt)), v, w])
    F = np.eye(5)
    F[0, 2], F[0, 3], F[0, 4] = -v * dt * s, dt * c, -v * dt * s * 0.5 * dt
    F[1, 2], F[1, 3], F[1, 4] = v * dt * c, dt * s, v * dt * c * 0.5 * dt
    F[2, 4] = dt
    return out, F


def _process_noise(x: NDArray[np.float64], dt: float, cfg: FusionConfig) -> NDArray[np.float64]:
    u = np.array([math.cos(x[2]), math.sin(x[2])])
    Q = np.zeros((5, 5))
    qv, qw = cfg.q_v, cfg.q_omega
    Q[:2, :2] = qv * dt ** 3 / 3 * np.outer(u, u)
    Q[:2, 3] = Q[3, :2] = qv * dt ** 2 / 2 * u
    Q[3, 3] = qv * dt
    Q[2, 2], Q[2, 4], Q[4, 2], Q[4, 4] = qw * dt ** 3 / 3, qw * dt ** 2 / 2, qw * dt ** 2 / 2, qw * dt
    return Q + 1e-12 * np.eye(5)


@dataclass
class _Entry:
    t: float
    x: NDArray[np.float64]
    P: NDArray[np.float64]
    meas: Measurement | None = None  # None for the start state only


@dataclass
class PlanarFusion:
    """Time-ordered EKF fusion of the robot's sensors.

    Parameters
    ----------
    x0 : ndarray, shape (5,)
        Initial state (px, py, phi, v, omega).
    P0 : ndarray, shape (5, 5)
    t0 : float
        Time of the initial state (s).
    anchors : dict, optional
        UWB anchor id -> (x, y, z) in metres.
    config : FusionConfig
    """

    x0: NDArray
    P0: NDArray
    t0: float = 0.0
    anchors: dict = field(default_factory=dict)
    config: FusionConfig = field(default_factory=FusionConfig)

    def __post_init__(self) -> None:
        self.ekf = EKF(self.x0, self.P0)
        self.t = float(self.t0)
        self.events: list[FusionEvent] = []
        self._history: list[_Entry] = [_Entry(self.t, self.ekf.x.copy(), self.ekf.P.copy())]
        self._rejected_since: dict[str, float] = {}
        self._relock = False
        self.anchors = {str(k): np.asarray(v, float) for k, v in self.anchors.items()}
        for k, v in self.anchors.items():
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise ValueError(f"anchor {k!r}: expected finite (x, y, z), got {v}")

    @property
    def x(self) -> NDArray[np.float64]:
        """Current state."""
        return self.ekf.x

    @property
    def P(self) -> NDArray[np.float64]:
        """Current covariance."""
        return self.ekf.P

    def pose_at(self, t: float) -> NDArray[np.float64]:
        """``(x, y, phi)`` predicted to time ``t`` (s) from the current state, the filter unchanged.

        For ``t`` before the filter's time, the current pose.
        """
        dt = float(t) - self.t
        x = unicycle_step(self.ekf.x, dt)[0] if dt > 0 else self.ekf.x
        return np.array(x[:3], dtype=float)

    def _predict_to(self, t: float) -> None:
        dt = t - self.t
        if dt > 0:
            x_new, F = unicycle_step(self.ekf.x, dt)
            self.ekf.predict(lambda _x: x_new, F, _process_noise(self.ekf.x, dt, self.config))
            self.t = t

    def _gate(self, dof: int) -> float | None:
        p = self.config.gate_probability
        if p >= 1.0 or self._relock:
            return None
        return gate_threshold(dof, p)

    @staticmethod
    def _kind(m) -> str:
        """The lock-out bookkeeping's kind: all UWB anchors together, a position or pose fix by its source."""
        if isinstance(m, (PositionFix, PoseFix)):
            return m.source
        return {WheelOdometry: "odometry", ImuYawRate: "imu", UwbRange: "uwb"}.get(type(m), type(m).__name__)

    def _apply(self, m) -> FusionEvent:
        self._predict_to(float(m.t))
        kind_key = self._kind(m)
        since = self._rejected_since.get(kind_key)
        ev, dof = self._update(m)
        if (not ev.accepted and self.config.relock_s is not None and since is not None
                and float(m.t) - since >= self.config.relock_s):
            # locked out: the covariance is too small for what the sensors say. Inflate it until this
            # reading sits on the gate (P <- P d^2 / threshold) and apply it ungated
            nis = ev.nis
            factor = nis / gate_threshold(dof, self.config.gate_probability)
            self.ekf.P = self.ekf.P * factor
            self._relock = True
            ev, _ = self._update(m)
            self._relock = False
            ev.reason = (f"applied after {float(m.t) - since:.2f} s of rejections (gate lock-out): covariance "
                         f"inflated x{factor:.1f}, d^2 was {nis:.1f}")
        if ev.accepted:
            self._rejected_since.pop(kind_key, None)
        else:
            self._rejected_since.setdefault(kind_key, float(m.t))
        return ev

    def _update(self, m) -> tuple[FusionEvent, int]:
        """Apply ``m`` at the current time (gated unless relocking); the event and the measurement's dimension."""
        x, ekf = self.ekf.x, self.ekf
        if isinstance(m, WheelOdometry):
            H = np.zeros((2, 5))
            H[0, 3] = H[1, 4] = 1.0
            r = ekf.update([m.v, m.omega], x[[3, 4]], H, np.diag([m.sigma_v ** 2, m.sigma_omega ** 2]),
                           gate=self._gate(2))
            kind = "odometry"
        elif isinstance(m, ImuYawRate):
            H = np.zeros((1, 5))
            H[0, 4] = 1.0
            r = ekf.update([m.omega], [x[4]], H, [[m.sigma ** 2]], gate=self._gate(1))
            kind = "imu"
        elif isinstance(m, UwbRange):
            a = self.anchors[m.anchor]
            d = np.array([x[0] - a[0], x[1] - a[1], self.config.tag_height_m - a[2]])
            rng = float(np.linalg.norm(d))
            H = np.zeros((1, 5))
            if rng > 1e-9:
                H[0, :2] = d[:2] / rng
            r = ekf.update([m.range_m], [rng], H, [[m.sigma ** 2]], gate=self._gate(1))
            kind = f"uwb {m.anchor}"
        elif isinstance(m, PositionFix):
            H = np.zeros((2, 5))
            H[0, 0] = H[1, 1] = 1.0
            r = ekf.update(np.asarray(m.xy, float), x[:2], H, np.asarray(m.cov, float), gate=self._gate(2))
            kind = m.source
        elif isinstance(m, PoseFix):
            H = np.zeros((3, 5))
            H[0, 0] = H[1, 1] = H[2, 2] = 1.0

            def res(z, hx):
                y = z - hx
                y[2] = _wrap(y[2])
                return y

            r = ekf.update(np.asarray(m.pose, float), x[:3], H, np.asarray(m.cov, float), gate=self._gate(3),
                           residual=res)
            kind = m.source
        else:
            raise TypeError(f"unknown measurement type {type(m).__name__}")
        ekf.x[2] = float(_wrap(ekf.x[2]))
        return FusionEvent(float(m.t), kind, r.accepted, r.nis, "" if r.accepted else
                           f"rejected by the Mahalanobis gate (d^2 = {r.nis:.1f} > {r.threshold:.1f})"), H.shape[0]

    def _validate(self, m) -> None:
        t = float(m.t)
        if not math.isfinite(t):
            raise ValueError(f"{type(m).__name__}: non-finite time stamp {m.t}")
        if isinstance(m, UwbRange):
            if m.anchor not in self.anchors:
                raise ValueError(f"UWB range from unknown anchor {m.anchor!r} at t = {t:g} s "
                                 f"(known: {', '.join(sorted(self.anchors)) or 'none'})")
            if not (m.range_m >= 0 and math.isfinite(m.range_m)):
                raise ValueError(f"UWB range to {m.anchor!r} at t = {t:g} s must be finite and >= 0, got {m.range_m}")

    def add(self, m) -> FusionEvent:
        """Apply one measurement (in or out of time order); returns (and records) what happened."""
        self._validate(m)
        t = float(m.t)
        if t >= self.t:
            ev = self._apply(m)
            self._history.append(_Entry(self.t, self.ekf.x.copy(), self.ekf.P.copy(), m))
        elif t < self._history[0].t or self.t - t > self.config.lag_s:
            ev = FusionEvent(t, type(m).__name__, False, reason=f"arrived {self.t - t:.2f} s late, beyond the "
                             f"{self.config.lag_s:g} s window; dropped")
        else:
            # roll back to the last state before t and replay the later measurements with this one
            k = max(i for i, e in enumerate(self._history) if e.t <= t)
            later = [e.meas for e in self._history[k + 1:] if e.meas is not None]
            base = self._history[k]
            self.ekf.x, self.ekf.P, self.t = base.x.copy(), base.P.copy(), base.t
            self._history = self._history[:k + 1]
            ev = self._apply(m)
            self._history.append(_Entry(self.t, self.ekf.x.copy(), self.ekf.P.copy(), m))
            for lm in sorted(later, key=lambda q: float(q.t)):
                self._apply(lm)
                self._history.append(_Entry(self.t, self.ekf.x.copy(), self.ekf.P.copy(), lm))
            ev.reason = (ev.reason + "; " if ev.reason else "") + "out of order: replayed"
        # keep the window
        while len(self._history) > 1 and self._history[1].t < self.t - self.config.lag_s:
            self._history.pop(0)
        self.events.append(ev)
        return ev

    def run(self, measurements):
        """Apply measurements in the order given; return the filter time and state after each.

        Returns
        -------
        t : ndarray, shape (K,)
        x : ndarray, shape (K, 5)
        P : ndarray, shape (K, 5, 5)
        """
        ts, xs, Ps = [], [], []
        for m in measurements:
            self.add(m)
            ts.append(self.t)
            xs.append(self.ekf.x.copy())
            Ps.append(self.ekf.P.copy())
        return np.array(ts), np.array(xs).reshape(-1, 5), np.array(Ps).reshape(-1, 5, 5)


def initial_state(measurements: list, pose: tuple[float, float, float] | None = None
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The start ``(x (5,), P (5, 5))`` of :class:`PlanarFusion`: at ``pose`` (x, y m, phi rad; 0.1 m / 0.1 rad),
    else at the first position or pose fix among ``measurements`` (0.5 m; the heading unknown, pi, after a position
    fix, 0.2 rad after a pose fix); at rest (0.5 m/s, 0.5 rad/s).

    Raises
    ------
    ValueError
        No pose and no fix to start from.
    """
    if pose is not None:
        x, y, phi = pose
        return np.array([x, y, phi, 0.0, 0.0]), np.diag([0.1, 0.1, 0.1, 0.5, 0.5]) ** 2
    first = next((m for m in measurements if isinstance(m, (PositionFix, PoseFix))), None)
    if first is None:
        raise ValueError("no --initial-pose and no position or pose fix to start from")
    x, y = (first.xy if isinstance(first, PositionFix) else first.pose[:2])
    phi = first.pose[2] if isinstance(first, PoseFix) else 0.0
    P0 = np.diag([0.5, 0.5, np.pi if isinstance(first, PositionFix) else 0.2, 0.5, 0.5]) ** 2
    return np.array([x, y, phi, 0.0, 0.0]), P0
