"""Synthetic worlds for tests, the demo and benchmarks."""

from indoorpose.sim.render import RenderedView, Renderer, RenderOptions, Room, look_at
from indoorpose.sim.sites import (
    bc129_rig_poses,
    bc129_room,
    bc129_site,
    corner_room,
    corner_room_site,
    seed002_camera,
    seed002_rig,
    seed_table,
)

__all__ = ["Renderer", "RenderOptions", "RenderedView", "Room", "look_at", "bc129_room", "corner_room", "bc129_site",
           "corner_room_site",
           "seed002_camera", "seed_table", "seed002_rig", "bc129_rig_poses"]
