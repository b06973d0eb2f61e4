"""Synthetic worlds for tests, the demo and benchmarks."""

from indoorpose.sim.render import Renderer, RenderOptions, RenderedView, look_at
from indoorpose.sim.sites import bc129_site, corner_room_site, seed002_camera, seed_table

__all__ = ["Renderer", "RenderOptions", "RenderedView", "look_at", "bc129_site", "corner_room_site",
           "seed002_camera", "seed_table"]
