"""Compile the Numba kernels ahead of time: what ``indoorpose kernels`` runs once after an install.

Numba compiles a kernel at its first call and keeps the machine code in its cache on disk (``cache=True``: next to
the module's source, or in ``NUMBA_CACHE_DIR``, or in the user's cache folder where the install is read-only). A
fresh install, an upgrade of Numba or an edited kernel module therefore makes the first ``track``, ``demo`` or
experiment wait for the compilation (seconds) before its first frame. :func:`compile_kernels` pays that once, ahead
of time, by running each compiled path on a small problem through the same calls a real run makes, so that the
argument types (and with them the compiled signatures) are the ones a run asks for. A kernel already in the cache is
only loaded.

Numba has no ahead-of-time compiler any more (``numba.pycc`` is deprecated), and its cache is keyed by the source
file's time stamp and the machine's CPU, so machine code cannot be shipped in a wheel: compiling on the machine
that runs it, after the install, is what is left.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from importlib import import_module
from typing import Callable

import numpy as np

from indoorpose.kernels import use_compiled_kernels

__all__ = ["KERNEL_MODULES", "KernelState", "CompileReport", "compile_kernels", "kernel_states"]

#: every module that holds Numba kernels
KERNEL_MODULES = (
    "indoorpose.imaging._contrast_compiled",
    "indoorpose.markers._corners_compiled",
    "indoorpose.solvers._resection_core",
    "indoorpose.solvers._ranging_core",
    "indoorpose.filters._lidar_compiled",
    "indoorpose.filters._nearest_compiled",
    "indoorpose.filters.omniview._soc_compiled",
    "indoorpose.filters.omniview._soc16_compiled",
)


@dataclass(frozen=True)
class KernelState:
    """One compiled kernel after :func:`compile_kernels`.

    Attributes
    ----------
    name : str
        ``module.function``, the module below ``indoorpose``.
    loaded : int
        Signatures loaded from the cache on disk in this process.
    compiled : int
        Signatures compiled in this process (and written to the cache).
    cache_dir : str
        Where its cache files are.
    """

    name: str
    loaded: int
    compiled: int
    cache_dir: str


@dataclass(frozen=True)
class CompileReport:
    """What :func:`compile_kernels` did.

    Attributes
    ----------
    kernels : tuple of KernelState
        Every kernel that a run's paths call (the helpers they call are compiled and cached with them).
    seconds : float
        Wall time of the whole, compilation and the small problems.
    stages : tuple of (str, float)
        Each path run and its seconds.
    """

    kernels: tuple[KernelState, ...]
    seconds: float
    stages: tuple[tuple[str, float], ...]

    @property
    def compiled(self) -> int:
        """Signatures compiled in this run (0: the cache held every one)."""
        return sum(k.compiled for k in self.kernels)

    @property
    def cache_dir(self) -> str:
        """The folder that holds the kernels' cache files (in subfolders per package)."""
        import os

        return os.path.commonpath([k.cache_dir for k in self.kernels]) if self.kernels else ""


def _dispatchers() -> dict[str, object]:
    """The Numba kernels of :data:`KERNEL_MODULES` that Python calls, by ``module.function`` (their helpers, named
    with a leading underscore, are compiled into them and cached with them)."""
    from numba.core.registry import CPUDispatcher

    out: dict[str, object] = {}
    for mod_name in KERNEL_MODULES:
        mod = import_module(mod_name)
        for attr, value in vars(mod).items():
            if isinstance(value, CPUDispatcher) and value.__module__ == mod_name and not attr.startswith("_"):
                out[f"{mod_name.removeprefix('indoorpose.')}.{attr}"] = value
    return out


def kernel_states() -> tuple[KernelState, ...]:
    """Each kernel's signatures loaded from the cache and compiled so far in this process, for the kernels called
    at least once."""
    out = []
    for name, disp in _dispatchers().items():
        stats = disp.stats  # type: ignore[attr-defined]
        loaded, compiled = sum(stats.cache_hits.values()), sum(stats.cache_misses.values())
        if loaded or compiled:
            out.append(KernelState(name, loaded, compiled, str(stats.cache_path)))
    return tuple(out)


def _markers_and_resection() -> None:
    """A frame's path: detection, contrast statistics, edge-fitted corners, the resection (tags and coded
    targets: the demo's mixed map)."""
    from indoorpose.localization.localize import Localizer
    from indoorpose.sim.sites import bc129_mixed_site, seed002_camera

    Localizer(bc129_mixed_site(), seed002_camera()).warm_up()


def _read_only_frames() -> None:
    """The image kernels on a read-only frame, as a ROS 2 message's buffer gives one (the write flag is part of a
    compiled signature)."""
    from indoorpose.imaging.contrast import range_and_noise
    from indoorpose.markers.corners import refine_corners_edges

    gray = np.full((120, 160), 200, np.uint8)
    gray[30:90, 50:110] = 20
    gray.flags.writeable = False
    range_and_noise(gray)
    quads = np.array([[[50.0, 30.0], [110.0, 30.0], [110.0, 90.0], [50.0, 90.0]],
                      [[51.0, 31.0], [109.0, 31.0], [109.0, 89.0], [51.0, 89.0]]])
    refine_corners_edges(gray, quads, 6)


def _ranging() -> None:
    """SRLS on a range fix (UWB, the survey's distances)."""
    from indoorpose.solvers.ranging import srls

    anchors = np.array([[0.0, 0.0, 2.5], [6.0, 0.0, 2.4], [6.0, 5.0, 2.6], [0.0, 5.0, 2.5], [3.0, 2.5, 0.3]])
    truth = np.array([2.0, 1.5, 1.0])
    srls(anchors, np.linalg.norm(anchors - truth, axis=1) + 0.01)


def _lidar() -> None:
    """A LIDAR AMCL update on the simulated office."""
    from indoorpose.filters.lidar import LidarMCL, LidarMCLConfig
    from indoorpose.filters.occupancy import Lidar2D, office_map

    rng = np.random.default_rng(0)
    grid = office_map(rng)
    pose = np.array([6.0, 9.5, 0.2])
    mcl = LidarMCL(grid, LidarMCLConfig(max_particles=200, min_particles=200), np.random.default_rng(1))
    mcl.init_pose(pose, np.diag([0.2, 0.2, 0.05]))
    mcl.update(Lidar2D().scan(grid, pose, rng))


def _omniview() -> None:
    """Omniview MCL steps on a small graph, through a lock check (SOC, the nearest nodes), with 16 sectors (their
    own kernels) and with 8 (the kernels of any sector count)."""
    from indoorpose.filters.appearance import ReferenceGraph
    from indoorpose.filters.omniview import MCLConfig, OmniviewMCL

    rng = np.random.default_rng(0)
    n = 200
    poses = np.column_stack([rng.uniform(0, 10, n), rng.uniform(0, 8, n), rng.uniform(-math.pi, math.pi, n)])
    cfg = MCLConfig()
    for sectors in (16, 8):
        graph = ReferenceGraph(poses, rng.uniform(0, 1, (n, sectors, 3)))
        mcl = OmniviewMCL(graph, cfg, np.random.default_rng(1))
        obs = rng.uniform(0, 1, (sectors, 3))
        for _ in range(cfg.lock.every + 1):
            mcl.step(np.zeros(3), np.array([0.25, 0.0, 0.01]), obs)
    graph.nearest_two(poses[:, :2])  # the grid's own answer (exact rotations, the sample-size study)


#: the paths run, in order, by name
_STAGES: tuple[tuple[str, Callable[[], None]], ...] = (
    ("markers and resection", _markers_and_resection),
    ("read-only frames", _read_only_frames),
    ("ranging", _ranging),
    ("LIDAR AMCL", _lidar),
    ("omniview MCL", _omniview),
)


def compile_kernels(progress: Callable[[str], None] | None = None) -> CompileReport:
    """Compile every Numba kernel this machine's runs call, or load it from the cache where it is there already.

    Parameters
    ----------
    progress : callable, optional
        Called with each stage's name before it runs.

    Returns
    -------
    CompileReport
        Each kernel's signatures loaded and compiled, and the time taken.

    Notes
    -----
    Switches this process to the compiled kernels (:func:`indoorpose.kernels.use_compiled_kernels`).
    """
    use_compiled_kernels(True)
    t0 = time.perf_counter()
    stages = []
    for name, run in _STAGES:
        if progress is not None:
            progress(name)
        ts = time.perf_counter()
        run()
        stages.append((name, time.perf_counter() - ts))
    return CompileReport(kernel_states(), time.perf_counter() - t0, tuple(stages))
