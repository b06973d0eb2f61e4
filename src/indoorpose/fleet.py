"""Recordings as tasks on the execution layer (:mod:`indoorpose.execution`): many at once
(``indoorpose track RUN1.bag RUN2.mp4 DIR3 ... --out-dir DIR``, one trajectory per source) and long ones cut into
time windows (``--window S``) that are tracked in parallel and stitched in order.

A window starts on a keyframe of the tracker (:mod:`indoorpose.pipeline.marker_tracker`: every ``full_every``-th
selected frame
is searched in full and solved from no prior, and nothing from before it is carried past it), and its task reads
the frames before its start for their stamps alone (the warm-up: the tracker's typical frame interval). So each
window gives exactly the frames the serial run gives over the same indices, and the stitched trajectory is the
serial one, byte for byte.

Each task opens its source where it runs: the workers read it by its path (on a remote scheduler the sources
must be on a filesystem the workers share), or, with ``ship_inputs``, from the bytes sent with it (the source is
read here once and sent to the cluster once, whatever its number of windows). The trajectories are written here,
in order, atomically: a source that cannot be read (a corrupt bag, a missing topic) fails alone, named, its file
not written; the others finish. Interrupted (Ctrl-C), the run leaves the file it was writing as it was and no
partial file (the files of the sources already finished stay).
"""

from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

from indoorpose._io.shipped import ShippedTree, ship_tree
from indoorpose.camera import Camera
from indoorpose.execution import Executor, TaskFailure
from indoorpose.localization.localize import Localizer, LocateConfig
from indoorpose.pipeline.track import JsonLinesOut, TrackConfig, TrackedFrame, track_frames
from indoorpose.readers.frame_readers import ReadAhead
from indoorpose.readers.sources import BagSource, open_source
from indoorpose.sitemap import SiteMap
from indoorpose.track_outputs import pose_writer

__all__ = ["SourceRun", "WindowsRun", "WindowResult", "plan_windows", "track_window", "stitched_windows",
           "track_sources", "track_windows", "output_names", "SUFFIXES"]

SUFFIXES = {"tum": ".tum", "csv": ".csv", "jsonl": ".jsonl", "bag": ".mcap"}


@dataclass(frozen=True)
class SourceRun:
    """What tracking one source did.

    Attributes
    ----------
    source, out : str
    frames, located : int
    poses : int
        Poses written.
    windows : int
        Tasks the source was cut into.
    seconds : float
        The tasks' own time, added up.
    """

    source: str
    out: str
    frames: int
    located: int
    poses: int
    windows: int
    seconds: float


@dataclass(frozen=True)
class WindowResult:
    """One window's frames (no images) and the camera they were located with."""

    frames: list[TrackedFrame]
    camera: Camera
    seconds: float


def output_names(sources: Sequence[str], out_dir: str | os.PathLike, fmt: str) -> list[Path]:
    """One output file per source in ``out_dir``, named after the source (``run1.bag`` -> ``run1.tum``); sources
    of one name get ``_2``, ``_3``... (the next number whose name no other source has: names never collide, also
    when they differ only in case)"""
    stems = []
    for s in sources:
        p = Path(str(s).rstrip("/"))
        stems.append((p.stem if p.suffix else p.name) or "source")
    out, taken = [], set()
    for stem in stems:
        name, n = stem, 1
        while name.lower() in taken:  # never two sources in one file (x/run, y/run and z/run_2 included)
            n += 1
            name = f"{stem}_{n}"
        taken.add(name.lower())
        out.append(Path(out_dir) / f"{name}{SUFFIXES[fmt]}")
    return out


def plan_windows(n_frames: int, rate_hz: float | None, track: TrackConfig,
                 window_s: float | None) -> list[tuple[int, int | None]]:
    """``(first, stop)`` source indices of each window (the last one open-ended: ``stop`` None).

    Windows hold about ``window_s`` seconds at ``rate_hz`` and start on keyframes (multiples of ``every *
    full_every`` frames). One window when ``window_s`` is None or the source's length or rate is unknown.
    """
    if window_s is None or n_frames <= 0 or not rate_hz or rate_hz <= 0:
        return [(0, None)]
    if not window_s > 0:
        raise ValueError(f"--window must be a positive number of seconds, got {window_s}")
    step = track.every * track.tracker.full_every
    size = max(step, round(window_s * rate_hz / step) * step)
    starts = list(range(0, n_frames, size))
    if len(starts) > 1 and n_frames - starts[-1] < size // 2:  # no short last window: the one before it takes it
        starts.pop()
    return [(a, b) for a, b in zip(starts, starts[1:])] + [(starts[-1], None)]


def _renamed(frames: list[TrackedFrame], here: str, there: str) -> list[TrackedFrame]:
    """Frames of a shipped source under the sender's path (their names and reasons carry the unpacked copy's)."""
    if here == there:
        return frames
    out = []
    for tf in frames:
        res = dataclasses.replace(tf.result, image=tf.result.image.replace(here, there),
                                  reason=tf.result.reason.replace(here, there))
        out.append(dataclasses.replace(tf, name=tf.name.replace(here, there), result=res))
    return out


def track_window(source: str | ShippedTree, site: SiteMap, camera: Camera | None, locate: LocateConfig | None,
                 track: TrackConfig | None, topic: str | None, fps: float | None, max_pixels: int,
                 first: int = 0, stop: int | None = None) -> WindowResult:
    """Track the frames ``first <= index < stop`` of one source (a task).

    ``source`` is a path the task can open, or a :class:`~indoorpose._io.shipped.ShippedTree` (unpacked for the
    task; results name the sender's path). ``camera`` None: the bag's CameraInfo. Raises for a source that
    cannot be read, which the execution layer reports by the source's name.
    """
    t0 = time.perf_counter()
    if isinstance(source, ShippedTree):
        with source.unpacked() as here:
            res = track_window(here, site, camera, locate, track, topic, fps, max_pixels, first, stop)
        return WindowResult(_renamed(res.frames, here, source.name.rstrip("/")), res.camera, res.seconds)
    opened = open_source(source, topic, fps, max_pixels)
    if camera is None:
        if not isinstance(opened, BagSource):
            raise ValueError(f"{source}: --camera is needed (only a bag with a CameraInfo topic gives it)")
        camera = opened.camera_info()
    ahead = ReadAhead(opened)  # decoding on a second thread, as a single track does
    frames = list(track_frames(ahead, Localizer(site, camera, locate), track, first=first, stop=stop))
    return WindowResult(frames, camera, time.perf_counter() - t0)


def stitched_windows(sources: Sequence[str], site: SiteMap, camera: Camera | None, locate: LocateConfig | None,
                     track: TrackConfig | None, topic: str | None, fps: float | None, max_pixels: int,
                     executor: Executor, window_s: float | None = None,
                     on_plan: Callable[[int], None] | None = None
                     ) -> Iterator[tuple[int, int, int, WindowResult | TaskFailure]]:
    """Every window of every source, as ``(source index, window index, windows of the source, result)``, in order.

    Parameters
    ----------
    window_s : float, optional
        Cut each source into windows of about this many seconds (the source is opened here for its length and
        frame rate). None: one task per source.
    on_plan : callable, optional
        Called once with the number of tasks.
    """
    track = track or TrackConfig()
    if window_s is not None and camera is not None and camera.image_size is None:
        raise ValueError("--window needs the camera's image size (image_size in the camera file): each window "
                         "must check its frames against the size the whole recording has")
    plans: list[list[tuple[int, int | None]]] = []
    for s in sources:
        if window_s is None:
            plans.append([(0, None)])
            continue
        try:
            opened = open_source(s, topic, fps, max_pixels)
        except ValueError:  # a source that cannot be opened: its one task fails with the reason, named
            plans.append([(0, None)])
            continue
        plans.append(plan_windows(len(opened), opened.rate_hz, track, window_s))
    if on_plan is not None:
        on_plan(sum(len(p) for p in plans))
    ship = executor.config.ship_inputs

    def tasks():
        for s, plan in zip(sources, plans):
            src = ship_tree(s) if ship else s
            if ship and len(plan) > 1:
                src = executor.share(src)  # sent once, read by each of the source's windows
            for first, stop in plan:
                yield (src, site, camera, locate, track, topic, fps, max_pixels, first, stop)

    names = [f"{s}" if len(p) == 1 else f"{s} [frames {a}-{'end' if b is None else b - 1}]"
             for s, p in zip(sources, plans) for a, b in p]
    where = [(i, k, len(p)) for i, p in enumerate(plans) for k in range(len(p))]
    for (i, k, n), res in zip(where, executor.imap(track_window, tasks(), names, total=len(names))):
        yield i, k, n, res


def track_sources(sources: Sequence[str], outs: Sequence[str | os.PathLike], fmt: str, site: SiteMap,
                  camera: Camera | None, locate: LocateConfig | None, track: TrackConfig | None,
                  topic: str | None, fps: float | None, max_pixels: int, executor: Executor,
                  window_s: float | None = None, on_plan: Callable[[int], None] | None = None,
                  frames=None, tf_mode: str = "map-base") -> list[SourceRun | TaskFailure]:
    """Track each source into its output file (``fmt``: tum, csv, jsonl or bag), the windows stitched in order.

    ``frames`` (:class:`~indoorpose.robot_frames.RobotFrames`) and ``tf_mode`` set a bag's frames and ``/tf``.

    Returns
    -------
    list
        Per source, its :class:`SourceRun`, or the :class:`~indoorpose.execution.TaskFailure` of its first
        failed window (its file is then left as it was).
    """
    runs: list[SourceRun | TaskFailure | None] = [None] * len(sources)
    writer: Any = None  # a PoseBagWriter or a TrajectoryWriter, open while a source's windows arrive
    n_frames = n_located = 0
    seconds = 0.0

    inputs = [s for s in sources if Path(s).is_file()]

    def open_writer(i: int, cam: Camera):
        return pose_writer(outs[i], fmt, site, cam, frames=frames, tf_mode=tf_mode, inputs=inputs)

    try:
        for i, k, n, res in stitched_windows(sources, site, camera, locate, track, topic, fps, max_pixels,
                                             executor, window_s, on_plan):
            if runs[i] is not None:  # an earlier window of this source failed
                continue
            if isinstance(res, TaskFailure):
                if writer is not None:
                    writer.discard()
                    writer = None
                runs[i] = res
                continue
            if k == 0:
                writer = open_writer(i, res.camera)
                n_frames, n_located, seconds = 0, 0, 0.0
            for tf in res.frames:
                writer.write(tf)
            n_frames += len(res.frames)
            n_located += sum(tf.result.ok for tf in res.frames)
            seconds += res.seconds
            if k == n - 1:
                writer.close()
                runs[i] = SourceRun(str(sources[i]), str(outs[i]), n_frames, n_located, writer.n_written, n, seconds)
                writer = None
    except BaseException:
        if writer is not None:  # interrupted (Ctrl-C): the file being written stays as it was, nothing partial
            writer.discard()
        raise
    return runs  # type: ignore[return-value]


@dataclass(frozen=True)
class WindowsRun:
    """What tracking one source in windows into one output did.

    Attributes
    ----------
    frames, located, tracked : int
        Frames selected, located, and whose markers were tracked (not searched in full).
    windows : int
        Tasks the source was cut into.
    poses : int
        Poses written to ``out`` (0 when it was left as it was).
    written : bool
        Whether ``out`` was written: not when no frame was selected or located (an earlier file stays).
    """

    frames: int
    located: int
    tracked: int
    windows: int
    poses: int
    written: bool


def track_windows(source: str, out: str | os.PathLike | None, fmt: str | None, site: SiteMap,
                  camera: Camera | None, locate: LocateConfig | None, track: TrackConfig | None,
                  topic: str | None, fps: float | None, max_pixels: int, executor: Executor, window_s: float,
                  on_plan: Callable[[int], None] | None = None, frames=None, tf_mode: str = "map-base",
                  print_line: Callable[[str], None] = print,
                  on_frame: Callable[[TrackedFrame], None] | None = None) -> WindowsRun:
    """Track ``source`` in windows of about ``window_s`` seconds into ``out`` (``fmt``: tum, csv, jsonl or bag;
    None: JSON lines to ``print_line``), stitched in order: the serial run's trajectory.

    A window that fails stops the run with a ValueError naming it (the source cannot be read past it); a failed or
    interrupted run, or one that located nothing, leaves ``out`` as it was. ``on_frame`` sees every frame as it is
    written; ``frames`` and ``tf_mode`` are a bag's.
    """
    writer: Any = None  # the pose file or bag, opened when the first window comes back (with its camera)
    lines = JsonLinesOut(print_line)
    n = n_located = n_tracked = n_windows = 0
    try:
        for _, k, n_of, res in stitched_windows([source], site, camera, locate, track, topic, fps, max_pixels,
                                                executor, window_s, on_plan):
            if isinstance(res, TaskFailure):
                raise ValueError(f"{res.name}: failed: {res.error}")
            n_windows = n_of
            if k == 0 and out:
                writer = pose_writer(out, fmt, site, res.camera, frames=frames, tf_mode=tf_mode)
            for tf in res.frames:
                n += 1
                n_located += tf.result.ok
                n_tracked += tf.detection == "tracked"
                if on_frame is not None:
                    on_frame(tf)
                (writer or lines).write(tf)
    except BaseException:
        if writer is not None:  # failed or interrupted: out stays as it was, nothing partial
            writer.discard()
        raise
    if writer is None:
        return WindowsRun(n, n_located, n_tracked, n_windows, 0, False)
    if n_located == 0:  # nothing to show: the previous output is not replaced
        writer.discard()
        return WindowsRun(n, n_located, n_tracked, n_windows, 0, False)
    writer.close()
    return WindowsRun(n, n_located, n_tracked, n_windows, writer.n_written, True)
