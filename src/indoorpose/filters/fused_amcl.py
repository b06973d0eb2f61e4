"""LIDAR AMCL driven by fused odometry, as seed 004 [Yan2024] section 4 connects them.

The seed's robot runs an EKF over wheel odometry, the IMU and UWB, and its AMCL takes the EKF's pose
as odometry: the particles move by the EKF's pose increment between two scans (the odometry motion
model of :mod:`indoorpose.filters.particles`) and are weighted by the scan. :class:`AmclOnOdometry`
does that for any *odometry source*, an object with ``add(measurement)`` and ``pose_at(t)``:

- :class:`indoorpose.filters.fusion.PlanarFusion`: the EKF (wheel odometry + IMU, with or without UWB);
- :class:`WheelDeadReckoning`: the wheel odometry alone, integrated as the robot's base driver does
  (what ROS AMCL gets from ``/odom`` without an EKF).
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from indoorpose.filters.lidar import LidarMCL
from indoorpose.measurements import WheelOdometry

__all__ = ["OdometrySource", "WheelDeadReckoning", "AmclOnOdometry"]


class OdometrySource(Protocol):
    """What :class:`AmclOnOdometry` needs of its odometry."""

    def add(self, m) -> object:
        """Take one measurement (the source ignores the kinds it does not use)."""

    def pose_at(self, t: float) -> NDArray[np.float64]:
        """``(x, y, phi)`` at time ``t`` (s), metres and radians."""


class WheelDeadReckoning:
    """Wheel odometry integrated on its own: each :class:`~indoorpose.measurements.WheelOdometry` holds
    ``(v, omega)`` until the next one (a unicycle at the midpoint heading); other measurements are ignored.

    Parameters
    ----------
    pose0 : array_like, shape (3,)
        ``(x, y, phi)`` at ``t0``.
    t0 : float
        Seconds.
    """

    def __init__(self, pose0, t0: float = 0.0) -> None:
        self.pose = np.asarray(pose0, float).reshape(3).copy()
        self.t = float(t0)
        self.v = self.omega = 0.0

    def _advance(self, t: float) -> NDArray[np.float64]:
        dt = max(float(t) - self.t, 0.0)
        x, y, phi = self.pose
        # unicycle, midpoint heading: p += v dt (cos, sin)(phi + omega dt / 2); phi += omega dt
        mid = phi + 0.5 * self.omega * dt
        return np.array([x + self.v * dt * math.cos(mid), y + self.v * dt * math.sin(mid),
                         math.atan2(math.sin(phi + self.omega * dt), math.cos(phi + self.omega * dt))])

    def add(self, m) -> None:
        """Integrate to ``m.t`` and take its speed and yaw rate, if ``m`` is wheel odometry."""
        if isinstance(m, WheelOdometry):
            self.pose, self.t = self._advance(m.t), max(float(m.t), self.t)
            self.v, self.omega = float(m.v), float(m.omega)

    def pose_at(self, t: float) -> NDArray[np.float64]:
        """The pose at ``t`` (s), extrapolated with the last speed and yaw rate."""
        return self._advance(t)


class AmclOnOdometry:
    """:class:`~indoorpose.filters.lidar.LidarMCL` moved by an odometry source's pose increments.

    Parameters
    ----------
    mcl : LidarMCL
        Initialised (``init_pose`` or ``global_init``).
    odometry : OdometrySource
    """

    def __init__(self, mcl: LidarMCL, odometry: OdometrySource) -> None:
        self.mcl, self.odometry = mcl, odometry
        self._last: NDArray[np.float64] | None = None

    def add(self, m) -> object:
        """Pass a measurement (wheel odometry, IMU, UWB...) to the odometry source."""
        return self.odometry.add(m)

    def scan(self, t: float, ranges: NDArray) -> bool:
        """Move the particles by the odometry since the last scan, then weight them by this scan (ranges, m).

        Returns whether the filter updated (AMCL skips updates while the robot has not moved enough).
        """
        pose = self.odometry.pose_at(t)
        if self._last is not None:
            self.mcl.predict(self._last, pose)
        self._last = pose
        return self.mcl.update(ranges)

    def estimate(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(x, y, phi)`` and its covariance (3, 3), as :meth:`LidarMCL.estimate`."""
        return self.mcl.estimate()
