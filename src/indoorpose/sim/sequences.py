"""Rendered camera sequences with a known trajectory: a walk around a room, for tracking tests and benchmarks.

A hand-held or robot camera walks a loop around the room's centre, looking at the walls (the
look direction turns between outward and along the path), with the height bobbing and the view
swaying as a walker's does. Frames are rendered through a camera with lens distortion, each with
its own sensor noise, and carry their ground truth.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from indoorpose.camera import Camera
from indoorpose.sim.render import Renderer, RenderOptions, Room, look_at
from indoorpose.sim.sites import bc129_room, bc129_site, seed002_camera
from indoorpose.sitemap import SiteMap

__all__ = ["SequenceFrame", "walk_camera", "walk_poses", "render_sequence", "bc129_walk"]


@dataclass
class SequenceFrame:
    """One rendered frame with its ground truth.

    Attributes
    ----------
    index : int
    stamp_s : float
    image : ndarray, shape (H, W), uint8
    R_world_to_cam : ndarray, shape (3, 3)
    camera_center : ndarray, shape (3,)
        World metres.
    visible : list of (family, id)
        Markers wholly inside the image (by 2 px) and facing the camera.
    corners : dict
        ``(family, id) -> ndarray (4, 2)``: true (distorted) pixel corners of every marker drawn.
    noise_std : float
        The frame's sensor noise, grey levels.
    """

    index: int
    stamp_s: float
    image: NDArray[np.uint8]
    R_world_to_cam: NDArray[np.float64]
    camera_center: NDArray[np.float64]
    visible: list = field(default_factory=list)
    corners: dict = field(default_factory=dict)
    noise_std: float = 0.0


def walk_camera(scale: float = 1.0) -> Camera:
    """Seed 002's camera (1296 x 730, fx = 1256) with a wide-angle lens's distortion, optionally scaled.

    Parameters
    ----------
    scale : float
        Image scale (0.5 gives 648 x 365, for fast tests).
    """
    base = seed002_camera()
    cam = Camera(base.fx, base.fy, base.cx, base.cy, (-0.18, 0.09, 0.0008, -0.0006, -0.015), base.width, base.height)
    return cam if scale == 1.0 else cam.scaled(scale)


def walk_poses(
    n_frames: int,
    fps: float = 30.0,
    *,
    centre: tuple[float, float] = (3.68, 3.55),
    radius_m: float = 1.5,
    speed_m_s: float = 0.7,
    height_m: float = 1.6,
    start_angle: float = 0.0,
) -> tuple[NDArray[np.float64], list[NDArray[np.float64]], NDArray[np.float64]]:
    """Poses of a walk along a circle around ``centre``, looking out at the walls.

    Parameters
    ----------
    n_frames : int
    fps : float
    centre : (float, float)
        World metres.
    radius_m, speed_m_s, height_m : float
    start_angle : float
        Radians, where on the circle the walk starts.

    Returns
    -------
    stamps : ndarray, shape (n,)
        Seconds from 0.
    R_world_to_cam : list of ndarray (3, 3)
    camera_centers : ndarray, shape (n, 3)
    """
    t = np.arange(int(n_frames)) / float(fps)
    a = start_angle + speed_m_s * t / radius_m
    cx, cy = centre
    C = np.column_stack([cx + radius_m * np.cos(a), cy + radius_m * np.sin(a),
                         height_m + 0.025 * np.sin(2 * np.pi * 1.8 * t)])  # head bob at the step rate
    Rs = []
    for k in range(len(t)):
        # between outward (0) and along the path (pi/2), turning slowly; sway of the head
        off = 0.55 + 0.35 * np.sin(2 * np.pi * 0.23 * t[k])
        yaw = a[k] + off
        pitch = 0.04 * np.sin(2 * np.pi * 0.9 * t[k])
        d = np.array([np.cos(yaw), np.sin(yaw), pitch])
        Rs.append(look_at(C[k], C[k] + d, roll=0.03 * np.sin(2 * np.pi * 0.9 * t[k] + 1.0)))
    return t, Rs, C


def render_sequence(
    site: SiteMap,
    camera: Camera,
    stamps: NDArray[np.float64],
    R_world_to_cam: list[NDArray[np.float64]],
    camera_centers: NDArray[np.float64],
    rng: np.random.Generator,
    *,
    noise_range: tuple[float, float] = (2.0, 4.0),
    blur_sigma: float = 0.5,
    room: Room | None = None,
    progress=None,
) -> list[SequenceFrame]:
    """Render the frames of a trajectory.

    Parameters
    ----------
    site : SiteMap
    camera : Camera
        With width and height.
    stamps, R_world_to_cam, camera_centers
        As :func:`walk_poses` returns them.
    rng : numpy.random.Generator
        Noise of each frame (drawn uniformly from ``noise_range``) and its pixels.
    noise_range : (float, float)
        Grey levels.
    blur_sigma : float
        Pixels.
    room : Room, optional
        Walls, floor and ceiling behind the markers.
    progress : callable, optional
        Called once per rendered frame (for progress bars).

    Returns
    -------
    list of SequenceFrame
    """
    renderers: dict[float, Renderer] = {}
    frames = []
    for k, (t, R, C) in enumerate(zip(stamps, R_world_to_cam, camera_centers)):
        noise = float(np.round(rng.uniform(*noise_range), 1))
        ren = renderers.get(noise)
        if ren is None:
            ren = Renderer(site, camera, RenderOptions(noise_std=noise, blur_sigma=blur_sigma), room=room)
            renderers[noise] = ren
            if len(renderers) > 1:  # share the cached textures and distortion maps
                first = next(iter(renderers.values()))
                ren._textures, ren._dist_maps = first._textures, first._dist_maps
        view = ren.render(R, C, rng)
        frames.append(SequenceFrame(k, float(t), view.image, view.R_world_to_cam, view.camera_center,
                                    view.fully_visible(*camera.known_size()), dict(view.corners), noise))
        if progress is not None:
            progress()
    return frames


def bc129_walk(n_frames: int, rng: np.random.Generator, *, scale: float = 1.0, fps: float = 30.0,
               noise_range: tuple[float, float] = (2.0, 4.0), progress=None, world: SiteMap | None = None
               ) -> tuple[SiteMap, Camera, list[SequenceFrame]]:
    """A walk around seed 002's room BC129 (its 44 tags), rendered through :func:`walk_camera`.

    Parameters
    ----------
    n_frames : int
    rng : numpy.random.Generator
    scale : float
        Image scale of the camera.
    fps : float
    noise_range : (float, float)
    progress : callable, optional
    world : SiteMap, optional
        The markers as they are on the day (rendered), when they differ from the surveyed ``site`` returned
        (:func:`indoorpose.sim.map_changes.change_site`).

    Returns
    -------
    site, camera, frames
    """
    site, cam = bc129_site(), walk_camera(scale)
    stamps, Rs, Cs = walk_poses(n_frames, fps, start_angle=np.pi)  # from the west wall (most tags) on
    return site, cam, render_sequence(world or site, cam, stamps, Rs, Cs, rng, noise_range=noise_range,
                                      room=bc129_room(), progress=progress)
