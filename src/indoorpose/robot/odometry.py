"""Differential-drive odometry from encoder pulses (seed 002 [LCAV2017], section 3.1).

The seed's robot counts ``N = 512 x 43 = 22016`` pulses per wheel turn; a wheel's travel is
``l = 2 pi R p / N`` and the right encoder counts the other way round (its motor faces the left
one), so ``l_right = -2 pi R p_right / N``. With the wheel base L:

- forward travel ``ds = (l_left + l_right) / 2``,
- rotation ``dtheta = (l_left - l_right) / L`` (the seed's ``theta' = l_left / (L/2)`` for a turn
  on the spot; positive = clockwise, a right turn),

Seed convention for the pose (documented here because it is not the usual one): ``theta`` is the
angle of the robot's axis from the room's **y** axis, clockwise positive, so a robot at theta moving
forward by s goes ``x += s sin(theta)``, ``y += s cos(theta)`` (``tan theta' = dx / dy``). Functions
that take or return ``phi`` use the usual convention, counter-clockwise from the x axis:
``phi = pi/2 - theta``.

Integration uses the heading at the middle of each increment (exact for straight moves and turns on
the spot, the only moves the seed's robot makes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["DiffDrive", "wheel_travel", "integrate_pulses", "command_mismatches", "phi_from_theta", "theta_from_phi"]


@dataclass(frozen=True)
class DiffDrive:
    """Wheel geometry and encoders.

    Attributes
    ----------
    pulses_per_rev : int
        Pulses per wheel revolution (seed: 256 x 2 x 43 = 22016).
    wheel_base_m : float
        Distance between the wheels (seed: 0.40 m).
    wheel_diameter_m : float
        Seed: 0.31 m.
    right_inverted : bool
        The right encoder counts backwards (seed: yes).
    """

    pulses_per_rev: int = 22016
    wheel_base_m: float = 0.40
    wheel_diameter_m: float = 0.31
    right_inverted: bool = True

    def __post_init__(self) -> None:
        if self.pulses_per_rev <= 0 or not (self.wheel_base_m > 0) or not (self.wheel_diameter_m > 0):
            raise ValueError("pulses_per_rev, wheel_base_m and wheel_diameter_m must be positive")

    @property
    def metres_per_pulse(self) -> float:
        """``2 pi R / N``."""
        return math.pi * self.wheel_diameter_m / self.pulses_per_rev


def wheel_travel(d_left: NDArray, d_right: NDArray, drive: DiffDrive | None = None):
    """Wheel travel (m) from pulse increments, sign-corrected so that forward is positive on both.

    Parameters
    ----------
    d_left, d_right : array_like
        Pulse increments (raw encoder counts).
    drive : DiffDrive

    Returns
    -------
    l_left, l_right : ndarray
    """
    dr = drive or DiffDrive()
    k = dr.metres_per_pulse
    l_left = k * np.asarray(d_left, float)
    l_right = (-k if dr.right_inverted else k) * np.asarray(d_right, float)
    return l_left, l_right


def integrate_pulses(counts: NDArray, drive: DiffDrive | None = None,
                     start: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> NDArray[np.float64]:
    """Poses from cumulative encoder readings.

    Parameters
    ----------
    counts : ndarray, shape (T, 2)
        Cumulative (left, right) readings, as logged between commands (seed Listing 1).
    drive : DiffDrive
    start : (x, y, theta)
        Metres, radians; theta from the room's y axis, clockwise.

    Returns
    -------
    ndarray, shape (T, 3)
        (x, y, theta) at each reading; the first is ``start``.
    """
    c = np.asarray(counts, float)
    if c.ndim != 2 or c.shape[1] != 2:
        raise ValueError(f"counts must have shape (T, 2), got {c.shape}")
    if not np.all(np.isfinite(c)):
        raise ValueError("counts must be finite")
    dl, dr = wheel_travel(np.diff(c[:, 0]), np.diff(c[:, 1]), drive)
    b = (drive or DiffDrive()).wheel_base_m
    ds = 0.5 * (dl + dr)
    dth = (dl - dr) / b
    out = np.empty((len(c), 3))
    out[0] = start
    x, y, th = start
    for i in range(len(ds)):
        mid = th + 0.5 * dth[i]
        x += ds[i] * math.sin(mid)
        y += ds[i] * math.cos(mid)
        th += dth[i]
        out[i + 1] = (x, y, th)
    return out


#: what each motion command should do: (turn sign, travel sign), 0 where the command says nothing
_EXPECTED = {"f": (0, 1), "b": (0, -1), "r": (1, 0), "l": (-1, 0)}


def command_mismatches(commands, poses: NDArray, min_turn_rad: float = math.radians(10.0),
                       min_travel_m: float = 0.05) -> list[str]:
    """Motions whose pulses contradict their command: a left turn ``l`` that turns the robot clockwise, a
    forward ``f`` that goes backwards, and so on (a stop ``s`` and ``end`` are not checked: a robot still coasts).

    Parameters
    ----------
    commands : sequence of str
        The command of each reading (the motion up to reading k is command k's).
    poses : ndarray, shape (T, 3)
        :func:`integrate_pulses` of the readings.
    min_turn_rad, min_travel_m : float
        Turns and travels below these are not taken as contradicting.

    Returns
    -------
    list of str
        One sentence per contradiction, naming the reading (1-based) and what the pulses did.
    """
    P = np.asarray(poses, float)
    out = []
    for k in range(1, len(P)):
        want = _EXPECTED.get(str(commands[k]))
        if want is None:
            continue
        dth = float(P[k, 2] - P[k - 1, 2])
        mid = P[k - 1, 2] + 0.5 * dth
        # travel along the heading: theta is clockwise from y, so the axis is (sin theta, cos theta)
        along = float((P[k, 0] - P[k - 1, 0]) * math.sin(mid) + (P[k, 1] - P[k - 1, 1]) * math.cos(mid))
        turn, travel = want
        if turn and turn * dth < -min_turn_rad:
            way = "clockwise (right)" if dth > 0 else "counter-clockwise (left)"
            out.append(f"reading {k + 1}, {commands[k]!r}: the pulses turn the robot {abs(math.degrees(dth)):.1f} "
                       f"deg {way}, against the command")
        if travel and travel * along < -min_travel_m:
            way = "forward" if along > 0 else "backward"
            out.append(f"reading {k + 1}, {commands[k]!r}: the pulses move the robot {abs(along):.3f} m {way}, "
                       "against the command")
    return out


def phi_from_theta(theta):
    """Counter-clockwise heading from the x axis from the seed's clockwise angle from the y axis."""
    return np.pi / 2 - np.asarray(theta)


def theta_from_phi(phi):
    """The seed's clockwise angle from the y axis from a counter-clockwise heading from x."""
    return np.pi / 2 - np.asarray(phi)
