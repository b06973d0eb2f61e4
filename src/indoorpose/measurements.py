"""Time-stamped sensor measurements of a planar robot: what the sensor stream files hold and the fusion filter takes.

Each record carries its time stamp ``t`` (seconds) and its noise (standard deviations or a covariance, SI units).
They live apart from :mod:`indoorpose.filters.fusion` so that the readers of sensor logs
(:mod:`indoorpose.readers.streams`)
do not depend on the filter.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["WheelOdometry", "ImuYawRate", "UwbRange", "PositionFix", "PoseFix", "Measurement"]


@dataclass(frozen=True)
class WheelOdometry:
    """Speed (m/s) and yaw rate (rad/s) from the wheel encoders."""

    t: float
    v: float
    omega: float
    sigma_v: float = 0.02
    sigma_omega: float = 0.05


@dataclass(frozen=True)
class ImuYawRate:
    """Gyro yaw rate (rad/s)."""

    t: float
    omega: float
    sigma: float = 0.01


@dataclass(frozen=True)
class UwbRange:
    """Range (m) to the anchor ``anchor``."""

    t: float
    anchor: str
    range_m: float
    sigma: float = 0.1


@dataclass(frozen=True)
class PositionFix:
    """A position (x, y) with its 2 x 2 covariance."""

    t: float
    xy: tuple
    cov: tuple = ((0.01, 0.0), (0.0, 0.01))
    source: str = "position"


@dataclass(frozen=True)
class PoseFix:
    """A pose (x, y, phi) with its 3 x 3 covariance (phi counter-clockwise from x)."""

    t: float
    pose: tuple
    cov: tuple = ((1e-4, 0, 0), (0, 1e-4, 0), (0, 0, 1e-3))
    source: str = "visual"


Measurement = WheelOdometry | ImuYawRate | UwbRange | PositionFix | PoseFix
