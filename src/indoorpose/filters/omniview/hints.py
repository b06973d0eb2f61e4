"""Pose hints: samples re-drawn around poses another source suggests (image pre-retrieval, UWB).

A mixture proposal: a share of the samples is placed around the hints after the motion update and weighted with
the others by today's view, so a wrong hint costs only those samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["HintConfig", "draw_around"]


@dataclass(frozen=True)
class HintConfig:
    """Settings of the pose hints.

    Attributes
    ----------
    share : float
        Share of the samples re-drawn around the hints of a step, in [0, 1] (0: hints ignored).
    jitter_m : float
        Position spread (standard deviation, m) around a hint.
    jitter_rad : float
        Heading spread (standard deviation, rad) around a hint with a heading.
    """

    share: float = 0.1
    jitter_m: float = 0.3
    jitter_rad: float = 0.2

    def __post_init__(self) -> None:
        if not 0 <= self.share <= 1:
            raise ValueError(f"the hints' share must be in [0, 1], got {self.share}")
        if not (self.jitter_m >= 0 and self.jitter_rad >= 0):
            raise ValueError(f"jitters must be >= 0, got {self.jitter_m}, {self.jitter_rad}")


def draw_around(hints: NDArray[np.float64], n: int, config: HintConfig,
                rng: np.random.Generator) -> NDArray[np.float64]:
    """``n`` samples spread around pose hints, equally many per hint.

    Parameters
    ----------
    hints : ndarray, shape (k, 3)
        x, y (m), phi (rad); a NaN heading means unknown (drawn uniform).
    n : int
    config : HintConfig
    rng : numpy.random.Generator

    Returns
    -------
    ndarray, shape (n, 3)
    """
    H = np.atleast_2d(np.asarray(hints, float))
    if H.ndim != 2 or H.shape[1] != 3 or not np.all(np.isfinite(H[:, :2])):
        raise ValueError(f"hints must be finite poses of shape (k, 3), got shape {H.shape}")
    pick = H[np.arange(n) % len(H)]
    out = pick.copy()
    out[:, :2] += rng.normal(0, config.jitter_m, (n, 2))
    unknown = ~np.isfinite(pick[:, 2])
    out[unknown, 2] = rng.uniform(-math.pi, math.pi, int(unknown.sum()))
    out[~unknown, 2] += rng.normal(0, config.jitter_rad, int((~unknown).sum()))
    return out
