"""Where a tracking run's frames go, chosen by what the user asks for.

One place builds every output of ``track`` and :mod:`indoorpose.fleet`: the pose file or bag
(:func:`pose_writer`: TUM, CSV, JSON lines, a ROS 1 or ROS 2 bag), JSON lines on a stream when there is no file,
the Foxglove view and its MCAP recording, the rerun view and the map check run at the end
(:class:`TrackOutputs` names them, :func:`open_sinks` opens them, :meth:`TrackSinks.tracking_run` runs a source
into them). It sits above :mod:`indoorpose.pipeline` and :mod:`indoorpose.outputs`, which do not know each other.
The options' checks against the files a command reads (no output may land on an input) are the command's.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Sequence

from indoorpose.robot_frames import RobotFrames

if TYPE_CHECKING:
    from indoorpose.camera import Camera
    from indoorpose.localization.localize import Localizer
    from indoorpose.maphealth.check import MapHealth
    from indoorpose.maphealth.sink import MapHealthSink
    from indoorpose.outputs.foxglove_view import FoxgloveView
    from indoorpose.outputs.viz import RerunView
    from indoorpose.pipeline.track import PoseSink, PrimarySink, TrackConfig, TrackedFrame, TrackingRun
    from indoorpose.readers.sources import Frame, FrameSource
    from indoorpose.sitemap import SiteMap

__all__ = ["TrackOutputs", "TrackSinks", "open_sinks", "pose_writer"]


@dataclass(frozen=True)
class TrackOutputs:
    """The outputs of one tracking run.

    Parameters
    ----------
    out : str, optional
        The pose file (``.tum``/``.txt``, ``.csv``, ``.jsonl``) or ROS bag (``.mcap``, ``.db3``: ROS 2; ``.bag``:
        ROS 1); None: JSON lines on the stream :func:`open_sinks` is given.
    out_format : {"tum", "csv", "jsonl", "bag"}, optional
        ``out``'s format when its suffix does not say it.
    bag_images : bool
        A bag ``out`` also gets each frame with its detections drawn (JPEG) and the CameraInfo.
    foxglove_port : int, optional
        Serve the live Foxglove view on this port (0: any free one); None: no server.
    foxglove_host : str
        The address the server binds.
    foxglove_mcap : str, optional
        Record the Foxglove channels to this MCAP file (with or without the server).
    rerun : bool
        Show the run in a rerun viewer; ``rerun_save`` writes the recording to a file instead.
    rerun_save : str, optional
    map_health : str, optional
        Check the map against the run when it ends and write every marker's verdict to this JSON file.
    frames : RobotFrames
        Frame names and the camera's mounting (a bag's and Foxglove's ``/tf``).
    tf_mode : {"map-base", "none"}
        What a bag's and Foxglove's ``/tf`` carry.
    inputs : tuple of str
        Files the run reads: a trajectory file refuses to replace one of them.
    """

    out: str | None = None
    out_format: str | None = None
    bag_images: bool = False
    foxglove_port: int | None = None
    foxglove_host: str = "127.0.0.1"
    foxglove_mcap: str | None = None
    rerun: bool = False
    rerun_save: str | None = None
    map_health: str | None = None
    frames: RobotFrames = field(default_factory=RobotFrames)
    tf_mode: str = "map-base"
    inputs: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        fmt = self.format  # a suffix that names no format is refused here, before any work
        if self.bag_images and fmt != "bag":
            raise ValueError("--bag-images needs a bag --out (.mcap, .db3, .bag, or --out-format bag)")

    @property
    def format(self) -> str | None:
        """``out``'s format (tum, csv, jsonl or bag; from its suffix unless ``out_format`` says it), None without
        ``out``; ValueError for a suffix that names none."""
        from indoorpose.pipeline.track import format_for

        return format_for(self.out, self.out_format) if self.out else None

    @property
    def foxglove(self) -> bool:
        """Whether a Foxglove view is opened (a server, an MCAP recording, or both)."""
        return self.foxglove_port is not None or self.foxglove_mcap is not None


def pose_writer(path: str | os.PathLike, fmt: str | None, site: SiteMap, camera: Camera, *,
                frames: RobotFrames | None = None, tf_mode: str = "map-base", images: bool = False,
                header_frame: str = "", inputs: Sequence[str] = ()) -> PrimarySink:
    """The pose output ``path``: a :class:`~indoorpose.outputs.pose_bag.PoseBagWriter` when ``fmt`` is ``"bag"``,
    else a :class:`~indoorpose.pipeline.track.TrajectoryWriter` (``fmt`` None: from the suffix) that refuses to
    replace any of ``inputs``. ``frames``, ``tf_mode``, ``images`` and ``header_frame`` are the bag's."""
    if fmt == "bag":
        from indoorpose.outputs.pose_bag import PoseBagWriter

        return PoseBagWriter(path, site, camera, images=images, frames=frames, tf_mode=tf_mode,
                             header_frame=header_frame)
    from indoorpose.pipeline.track import TrajectoryWriter

    return TrajectoryWriter(path, fmt, inputs=list(inputs))


@dataclass
class TrackSinks:
    """The open outputs of one run.

    Attributes
    ----------
    writer : PoseSink
        The pose file or bag, or the JSON lines printer.
    primary : PrimarySink or None
        ``writer`` when it is a file or bag (discarded, the earlier file kept, when nothing was located).
    foxglove, rerun, map_health : sink or None
        The views and the map check asked for.
    """

    writer: PoseSink
    primary: PrimarySink | None = None
    foxglove: FoxgloveView | None = None
    rerun: RerunView | None = None
    map_health: MapHealthSink | None = None

    def all(self) -> list[PoseSink]:
        """Every sink, the pose output first."""
        return [s for s in (self.writer, self.rerun, self.foxglove, self.map_health) if s is not None]

    def tracking_run(self, source: FrameSource, localizer: Localizer, config: TrackConfig, *,
                     with_images: bool = False, on_frame: Callable[[TrackedFrame], None] | None = None,
                     on_skip: Callable[[Frame], None] | None = None) -> TrackingRun:
        """The run of ``source`` into these sinks (not started: call its ``run()``); the frames keep their images
        when ``with_images`` or when a Foxglove view shows them."""
        from indoorpose.pipeline.track import TrackingRun

        return TrackingRun(source, localizer, config, self.all(), primary=self.primary,
                           with_images=with_images or self.foxglove is not None, on_frame=on_frame, on_skip=on_skip)


def open_sinks(outputs: TrackOutputs, site: SiteMap, camera: Camera, *, header_frame: str = "",
               print_line: Callable[[str], None] = print,
               say_health: Callable[[MapHealth], None] | None = None) -> TrackSinks:
    """Open the outputs of ``outputs`` for a run on ``site`` with ``camera``.

    Parameters
    ----------
    outputs : TrackOutputs
    site : SiteMap
    camera : Camera
    header_frame : str
        The images' own frame id (a bag's ``header.frame_id``): the optical frame's name when ``outputs.frames``
        gives none.
    print_line : callable
        Takes each JSON line when there is no ``out`` file.
    say_health : callable, optional
        Given the map check's :class:`~indoorpose.maphealth.check.MapHealth` when the run ends.

    Returns
    -------
    TrackSinks
    """
    fox = view = health = None
    if outputs.foxglove:
        from indoorpose.outputs.foxglove_view import FoxgloveView

        fox = FoxgloveView(site, camera, port=outputs.foxglove_port, host=outputs.foxglove_host,
                           mcap=outputs.foxglove_mcap, frames=outputs.frames, tf_mode=outputs.tf_mode,
                           header_frame=header_frame)
    if outputs.rerun or outputs.rerun_save:
        from indoorpose.outputs.viz import RerunView

        view = RerunView(site, camera, save=outputs.rerun_save)
    primary = None
    if outputs.out:
        primary = pose_writer(outputs.out, outputs.format, site, camera, frames=outputs.frames,
                              tf_mode=outputs.tf_mode, images=outputs.bag_images,
                              header_frame=header_frame, inputs=outputs.inputs)
    if outputs.map_health:
        from indoorpose.maphealth.sink import MapHealthSink

        health = MapHealthSink(site, camera, outputs.map_health, say=say_health)
    if primary is not None:
        writer: PoseSink = primary
    else:
        from indoorpose.pipeline.track import JsonLinesOut

        writer = JsonLinesOut(print_line)
    return TrackSinks(writer, primary, fox, view, health)
