"""Per-frame poses from a frame source (``indoorpose track``, ``indoorpose ros2 node``): selection by stride and
time, marker tracking (:mod:`indoorpose.pipeline.marker_tracker`), the run into its sinks (:class:`TrackingRun`), and
trajectory
writers (TUM, CSV, JSON lines) that write as
frames come and publish the file atomically at the end, so an interrupted run keeps every frame
done so far."""

from __future__ import annotations

import csv
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Protocol, Sequence

import numpy as np
from numpy.typing import NDArray

from indoorpose._io import OutputFile
from indoorpose._io.output import write_error
from indoorpose.geometry import Hemisphere, quaternion_from_matrix
from indoorpose.localization.localize import Localizer, LocateResult
from indoorpose.pipeline.marker_tracker import MarkerTracker, TrackerConfig
from indoorpose.readers.sources import Frame, FrameSource
from indoorpose.trajectories.csv_poses import TRACK_CSV_HEADER
from indoorpose.trajectories.tum import TUM_HEADER, tum_line

__all__ = ["TrackConfig", "TrackedFrame", "track_frames", "TrajectoryWriter", "TRACK_FORMATS", "format_for",
           "PoseSink", "PrimarySink", "JsonLinesOut", "TrackingRun"]

TRACK_FORMATS = ("tum", "csv", "jsonl", "bag")


@dataclass(frozen=True)
class TrackConfig:
    """Which frames to use, and how to find the markers in them.

    Parameters
    ----------
    every : int
        Use every n-th frame of the source (1 = all).
    start_s, end_s : float, optional
        Seconds from the first frame's stamp: frames before ``start_s`` or after ``end_s`` are skipped.
    tracker : TrackerConfig
        Marker tracking; ``tracker.full_every = 1`` detects every frame in full (as ``locate``).
    """

    every: int = 1
    start_s: float | None = None
    end_s: float | None = None
    tracker: TrackerConfig = TrackerConfig()

    def __post_init__(self) -> None:
        if int(self.every) != self.every or self.every < 1:
            raise ValueError(f"--every must be a positive integer, got {self.every}")
        for name in ("start_s", "end_s"):
            v = getattr(self, name)
            if v is not None and not np.isfinite(v):
                raise ValueError(f"--{name[:-2]} must be a finite number of seconds, got {v}")
        if self.start_s is not None and self.end_s is not None and self.end_s < self.start_s:
            raise ValueError(f"--end ({self.end_s} s) is before --start ({self.start_s} s)")


@dataclass(frozen=True)
class TrackedFrame:
    """One frame's outcome: the frame's stamp, index and name, the localization result, and how the
    markers were found (``detection``: ``tracked`` or ``full``, ``none`` for a frame without an image;
    ``why_full``: why the whole frame was searched; ``image``: the frame's pixels when
    :func:`track_frames` was asked for them, else None; ``stamp_ns``: the source's exact stamp in nanoseconds when
    it has one, else None)."""

    index: int
    stamp_s: float
    name: str
    result: LocateResult
    detection: str = "full"
    why_full: str = ""
    image: NDArray | None = None
    stamp_ns: int | None = None

    def record(self) -> dict:
        """The frame's JSON-lines record: ``t``, ``frame``, ``detection``, ``detection_note``, the ``locate``
        record, and ``detections`` (every marker found: family, id, centre and corners in pixels, what
        ``indoorpose map check`` reads back)."""
        return {"t": round(self.stamp_s, 9), "frame": self.index, "detection": self.detection,
                "detection_note": self.why_full, **self.result.to_dict(),
                "detections": [{"family": d.family, "id": int(d.id),
                                "center": [round(float(v), 3) for v in d.center],
                                "corners": [[round(float(x), 3), round(float(y), 3)] for x, y in d.corners]}
                               for d in self.result.detections]}


def track_frames(source: FrameSource, localizer: Localizer, config: TrackConfig | None = None,
                 on_skip: Callable[[Frame], None] | None = None,
                 with_images: bool = False, first: int = 0, stop: int | None = None) -> Iterator[TrackedFrame]:
    """Localize the selected frames of a source, in order.

    Frames that could not be decoded give a failed result naming the frame and the reason (they are
    not dropped silently). Markers are tracked (:class:`~indoorpose.pipeline.marker_tracker.MarkerTracker`).

    Parameters
    ----------
    source : FrameSource
    localizer : Localizer
    config : TrackConfig, optional
    on_skip : callable, optional
        Called with each frame left out by the selection (for progress bars).
    with_images : bool
        Keep each frame's image in :attr:`TrackedFrame.image` (for writers that draw on it).
    first, stop : int
        Track the frames of source index ``first <= index < stop`` only (a time window). The frames before
        ``first`` are read for their stamps alone (not decoded where the source can avoid it). With ``first``
        a keyframe of the selection (a multiple of ``config.every * config.tracker.full_every``), the frames
        yielded are exactly those of the whole run over the same indices: windows stitch into the serial
        trajectory.
    """
    config = config or TrackConfig()
    tracker = MarkerTracker(localizer, config.tracker)
    t0 = None
    frames = source.frames(first, stop) if (first or stop is not None) else source
    for frame in frames:
        if t0 is None:
            t0 = frame.stamp_s
        rel = frame.stamp_s - t0
        if (frame.index % config.every or (config.start_s is not None and rel < config.start_s)):
            if on_skip:
                on_skip(frame)
            continue
        if config.end_s is not None and rel > config.end_s:
            break
        if frame.index < first:
            tracker.skip(frame.stamp_s)
            continue
        st = tracker.step(frame.image, frame.stamp_s, frame.name, frame.error, index=frame.index // config.every)
        yield TrackedFrame(frame.index, frame.stamp_s, frame.name, st.result, st.detection, st.why_full,
                           frame.image if with_images else None, frame.stamp_ns)


def format_for(path: str | os.PathLike, fmt: str | None = None) -> str:
    """The trajectory format of ``path``: ``fmt`` if given, else from the suffix (.tum/.txt, .csv, .jsonl; .mcap,
    .db3, .bag for a bag, written by :class:`~indoorpose.outputs.pose_bag.PoseBagWriter`)."""
    if fmt:
        if fmt not in TRACK_FORMATS:
            raise ValueError(f"--out-format must be one of {', '.join(TRACK_FORMATS)}, got {fmt!r}")
        return fmt
    suf = Path(path).suffix.lower()
    table = {".tum": "tum", ".txt": "tum", ".csv": "csv", ".jsonl": "jsonl", ".json": "jsonl", ".mcap": "bag",
             ".db3": "bag", ".bag": "bag"}
    if suf not in table:
        raise ValueError(f"{path}: cannot tell the format from the suffix; use .tum/.txt, .csv, .jsonl, or "
                         ".mcap/.db3/.bag for a ROS bag, or --out-format (bag: a ROS 2 bag folder)")
    return table[suf]


class TrajectoryWriter:
    """Stream poses to ``path`` through an :class:`~indoorpose._io.OutputFile`.

    The file replaces ``path`` only on :meth:`close` (a finished run); :meth:`abort` (an interrupted
    or failed run) leaves ``path`` as it was and keeps what was written as ``NAME.partial``.
    TUM rows (``t x y z qx qy qz qw``, camera to world, readable by evo) are written for located
    frames only; CSV and JSON lines have one row per frame, failed ones with their reason.

    Parameters
    ----------
    path : path-like
    fmt : {"tum", "csv", "jsonl"}, optional
        Default: from the suffix.
    inputs : iterable of path-like, optional
        The run's input files, which ``path`` must not be.
    """

    def __init__(self, path: str | os.PathLike, fmt: str | None = None, inputs=()) -> None:
        self.path = Path(path)
        self.format = format_for(path, fmt)
        if self.format == "bag":
            raise ValueError(f"{path}: a bag is written by indoorpose.outputs.pose_bag.PoseBagWriter, not "
                             f"TrajectoryWriter")
        self._out = OutputFile(path, inputs=inputs, keep_partial=True)
        self._f = self._out.file
        self._csv = None
        self._hemisphere = Hemisphere()  # the file's quaternions in one hemisphere along the track
        self.n_written = 0
        self.n_frames = 0
        if self.format == "tum":
            self._f.write(TUM_HEADER + "\n")
        elif self.format == "csv":
            self._csv = csv.writer(self._f, lineterminator="\n")
            self._csv.writerow(TRACK_CSV_HEADER)

    def write(self, tf: TrackedFrame) -> None:
        """Append one frame.

        Raises
        ------
        FileFormatError
            The file cannot be written (a full disk, a quota): the message names it.
        """
        try:
            self._write(tf)
        except OSError as exc:
            raise write_error(exc, self.path) from exc

    def _write(self, tf: TrackedFrame) -> None:
        res = tf.result
        self.n_frames += 1
        if self.format == "jsonl":  # the record carries the pose and its quaternion
            rec = tf.record()
            if rec["quaternion_xyzw"] is not None:
                rec["quaternion_xyzw"] = [round(float(v), 9) for v in self._hemisphere.follow(rec["quaternion_xyzw"])]
            self._f.write(json.dumps(rec) + "\n")
            self.n_written += res.ok
            self._f.flush()
            return
        pos = quat = std = None
        if res.ok:
            pos = res.camera_center
            R = res.R_world_to_cam
            if np.all(np.isfinite(R)):
                # in the hemisphere of the last frame's (q and -q are the same rotation: no sign flips in the file)
                quat = self._hemisphere.follow(quaternion_from_matrix(np.asarray(R).T))
            std = res.position_std_m
        if self.format == "tum":
            if pos is not None and quat is not None:
                self._f.write(tum_line(tf.stamp_s, pos, quat) + "\n")
                self.n_written += 1
        elif self._csv is not None:  # csv
            def cells(values, n, digits):
                if values is None:
                    return [""] * n
                return ["" if not np.isfinite(v) else f"{v:.{digits}f}" for v in values]

            self._csv.writerow([f"{tf.stamp_s:.9f}", tf.index, tf.name, res.status, res.reason,
                                *cells(pos, 3, 6), *cells(quat, 4, 9), *cells(std, 3, 6),
                                sum(m.used for m in res.markers)])
            self.n_written += res.ok
        self._f.flush()

    def close(self) -> None:
        """Sync the file and move it into place (the run finished)."""
        self._out.commit()

    def abort(self) -> Path | None:
        """Leave ``path`` as it was; returns where the partial result was kept (None if nothing was written)."""
        return self._out.abort()

    def discard(self) -> None:
        """Leave ``path`` as it was and keep nothing of what was written."""
        self._out.keep_partial = False
        self._out.abort()

    def __enter__(self) -> "TrajectoryWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


class PoseSink(Protocol):
    """Where a tracking run's frames go (a trajectory file, a bag, a live view, DDS topics).

    ``write`` takes each :class:`TrackedFrame` (with its image when the run keeps them); ``close`` finishes the
    output (the run ended); ``abort`` leaves the target as it was and returns where a partial result was kept
    (None when nothing was). A sink that is the run's *primary* output also has ``n_written`` and ``discard()``:
    when nothing was written it is discarded, not closed, so an earlier file stays.
    """

    def write(self, tracked: TrackedFrame) -> None: ...

    def close(self) -> None: ...

    def abort(self) -> Path | None: ...


class PrimarySink(PoseSink, Protocol):
    """A :class:`PoseSink` that can be the run's primary output: it counts the poses written and can be
    discarded (the target left as it was) when there are none."""

    n_written: int

    def discard(self) -> None: ...


class JsonLinesOut:
    """A sink printing each frame's JSON-lines record (``track`` without ``--out``)."""

    def __init__(self, write: Callable[[str], None]) -> None:
        self._write = write
        self.n_written = 0

    def write(self, tracked: TrackedFrame) -> None:
        self._write(json.dumps(tracked.record()))
        self.n_written += tracked.result.ok

    def close(self) -> None:
        pass

    def abort(self) -> None:
        return None

    def discard(self) -> None:
        pass


class TrackingRun:
    """One source tracked into its sinks: the pipeline of ``indoorpose track`` and ``indoorpose ros2 node``.

    Parameters
    ----------
    source : FrameSource
    localizer : Localizer
    config : TrackConfig, optional
    sinks : sequence of PoseSink
        Each gets every frame, in order.
    primary : PrimarySink, optional
        The output that must hold at least one pose to be kept (closed only then; else discarded).
    with_images : bool
        Keep each frame's image in :attr:`TrackedFrame.image` for the sinks.
    on_frame, on_skip : callable, optional
        Called with each tracked frame after the sinks, and with each frame the selection leaves out.

    Attributes
    ----------
    frames, failed, tracked : int
        Frames tracked, not located, found by tracking (not a full search).
    elapsed_s : float
    finished : bool
        The source ended (no error, no interrupt).
    complete : bool
        Finished with a pose in the primary output (or without one).
    kept : dict
        After an interrupted run: the partial result each sink kept (None when nothing), by sink.
    """

    def __init__(self, source: FrameSource, localizer: Localizer, config: TrackConfig | None = None,
                 sinks: Sequence[PoseSink] = (), primary: PrimarySink | None = None, with_images: bool = False,
                 on_frame: Callable[[TrackedFrame], None] | None = None,
                 on_skip: Callable[[Frame], None] | None = None) -> None:
        self.source, self.localizer, self.config = source, localizer, config
        self.sinks, self.primary = list(sinks), primary
        self.with_images, self.on_frame, self.on_skip = with_images, on_frame, on_skip
        self.frames = self.failed = self.tracked = 0
        self.elapsed_s = 0.0
        self.finished = self.complete = False
        self.kept: dict = {}

    def run(self) -> "TrackingRun":
        """Track every selected frame; finish the sinks together (:func:`~indoorpose._io.output_group`), or, when
        interrupted or failed, abort them (the partial results are in :attr:`kept`) and re-raise."""
        import time

        from indoorpose._io import output_group

        t0 = time.perf_counter()
        try:
            for tf in track_frames(self.source, self.localizer, self.config, on_skip=self.on_skip,
                                   with_images=self.with_images):
                self.frames += 1
                self.failed += not tf.result.ok
                self.tracked += tf.detection == "tracked"
                for sink in self.sinks:
                    sink.write(tf)
                if self.on_frame is not None:
                    self.on_frame(tf)
            self.finished = True
        finally:
            self.elapsed_s = time.perf_counter() - t0
            if self.finished:
                p = self.primary
                self.complete = p is None or bool(self.frames and getattr(p, "n_written", 1))
                with output_group():  # the outputs land together
                    for sink in self.sinks:
                        if sink is not p or self.complete:
                            sink.close()
                if p is not None and not self.complete:  # nothing selected or located: the earlier output stays
                    p.discard()
            else:
                for sink in self.sinks:
                    self.kept[sink] = sink.abort()
        return self
