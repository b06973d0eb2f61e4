"""The simulated home store of seed 003 [Omniview2021] taught and toured: what ``indoorpose simulate`` and the
omniview and retrieval experiments share.

A store is generated from a seed (:func:`~indoorpose.sim.store.make_store`); a teaching tour drives every aisle
with the odometry left after the seed's tile-based correction and teaches the reference graph; unknown tours are
driven later with raw wheel odometry, the illumination residual of the seed's luminance/colour control, pixel
noise and people near the robot.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from indoorpose.imaging.omni import sector_features
from indoorpose.sim.store import (
    StoreConfig,
    StorePlan,
    Tour,
    Viewing,
    make_store,
    make_tour,
    people_along,
    render_panoramas,
)

__all__ = ["N_SECTORS", "TEACH_ODOMETRY_NOISE", "TEST_ODOMETRY_NOISE", "QUICK_STORE", "StoreScene", "build_store_scene",
           "unknown_tour_features", "grey_panoramas"]

#: sectors of a panorama's features (seed 003)
N_SECTORS = 16
#: odometry noise (metres per metre, radians per metre) after the seed's tile-based correction
TEACH_ODOMETRY_NOISE = (0.002, 0.0003)
#: raw wheel odometry noise of the unknown tours
TEST_ODOMETRY_NOISE = (0.02, 0.005)


@dataclass
class StoreScene:
    """A store, its teaching tour and the tour's sector features (T, 16, 3): what a reference graph is taught
    from (:meth:`indoorpose.filters.appearance.ReferenceGraph.teach`, by the experiments and ``simulate refs``)."""

    plan: StorePlan
    teach: Tour
    teach_features: NDArray[np.float64]


#: the small store of the quick runs and the examples (30 x 24 m)
QUICK_STORE = StoreConfig(width_m=30.0, height_m=24.0, cross_aisles=3, open_blocks=2)


def build_store_scene(seed: int, teach_length_m: float = 1500.0, config: StoreConfig | None = None) -> StoreScene:
    """Generate the store of ``seed`` and drive its teaching tour (every aisle, ``teach_length_m`` metres) with
    its views' features."""
    rng = np.random.default_rng([seed, 10])
    plan = make_store(rng, config)
    teach = make_tour(plan, rng, teach_length_m, cover=True, recalibrate_every_m=150.0,
                      odometry_noise=TEACH_ODOMETRY_NOISE)
    F = np.concatenate([sector_features(render_panoramas(plan, teach.truth[i:i + 500], Viewing(), rng), N_SECTORS)
                        for i in range(0, len(teach.truth), 500)])
    return StoreScene(plan, teach, F)


def unknown_tour_features(world: StoreScene | Any, rng: np.random.Generator, length_m: float,
                          occlusion_pct: float = 0.0, people: int = 3, panoramas: bool = False):
    """Drive an unknown tour and render its views (illumination residual, noise, people, occlusion).

    ``world`` is anything with the store's ``plan`` (a scene, or an experiment's world with its graph).
    Returns ``(tour, features)`` with features (T, 16, 3), and the panoramas (T, rows, cols, 3)
    as a third item if ``panoramas``.
    """
    tour = make_tour(world.plan, rng, length_m, odometry_noise=TEST_ODOMETRY_NOISE)
    view = Viewing(luminance=1.0 + rng.uniform(-0.03, 0.03), color_temperature=rng.uniform(-0.02, 0.02),
                   pixel_noise=0.03, occlusion_pct=occlusion_pct)
    ppl = people_along(tour, rng, people) if people else None
    pano = render_panoramas(world.plan, tour.truth, view, rng, ppl)
    F = sector_features(pano, N_SECTORS)
    return (tour, F, pano) if panoramas else (tour, F)



def grey_panoramas(panoramas: NDArray) -> NDArray[np.uint8]:
    """RGB panoramas (N, H, W, 3) in [0, 1] -> uint8 grey (N, H, W) (ITU-R 601 weights)."""
    g = np.asarray(panoramas, np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)
    return np.clip(np.rint(g * 255.0), 0, 255).astype(np.uint8)
