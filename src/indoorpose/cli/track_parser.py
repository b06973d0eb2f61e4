"""``indoorpose track SOURCE``: per-frame poses from a folder, video, camera, stream or ROS bag."""

from __future__ import annotations

import sys
from pathlib import Path

from indoorpose.cli._common import add_deprecated_alias, add_execution_arguments, add_quiet, float_in, int_in
from indoorpose.vocabulary import FOXGLOVE_PORT

__all__ = ["add_parser", "run", "add_robot_arguments", "robot_frames", "track_outputs"]


def add_robot_arguments(p, live: bool) -> None:
    """``--robot`` and ``--tf`` (track: bags and Foxglove; ros2 node: the live topics)."""
    p.add_argument("--robot", metavar="ROBOT.yaml",
                   help="frame names and the camera's mounting on base_link (base_to_camera); the pose published is "
                        "then base_link's in the map (REP 105), else the camera optical frame's")
    modes = ["map-odom", "map-base", "none"] if live else ["map-base", "none"]
    p.add_argument("--tf", choices=modes,
                   help=("what /tf carries: map -> odom so that map -> odom -> base_link is the fix (the default when "
                         "odom -> base_link arrives on /tf, as AMCL), map -> base_link (no odometry; the default "
                         "otherwise), or nothing" if live else
                         "what a bag's /tf carries: map -> base_link (the optical frame without --robot; default) "
                         "or nothing"))


def robot_frames(args):
    """The :class:`~indoorpose.robot_frames.RobotFrames` of ``--robot`` (REP 105 defaults without one)."""
    from indoorpose.robot_frames import RobotFrames

    return RobotFrames.load(args.robot) if args.robot else RobotFrames()


def add_parser(sub) -> None:
    """Register the subcommand."""
    from indoorpose.cli.locate_parser import add_solver_arguments

    p = sub.add_parser("track", help="camera pose per frame of a folder, video, camera, stream or ROS bag",
                       description="Locate the camera in every selected frame of SOURCE and write the trajectory "
                                   "with time stamps (TUM for evo, CSV or JSON lines).")
    p.add_argument("source", metavar="SOURCE", nargs="+",
                   help="image folder, video file, camera index (0), stream URL, or ROS bag (.bag, ROS 2 folder, "
                        ".db3, .mcap); several with --out-dir: one trajectory each, tracked in parallel")
    p.add_argument("--map", required=True, metavar="SITE.yaml")
    p.add_argument("--camera", metavar="CAMERA.yaml",
                   help="our YAML, OpenCV or ROS camera_info; for a bag, default: its sensor_msgs/CameraInfo")
    p.add_argument("--topic", help="bag image topic (sensor_msgs/Image or CompressedImage)")
    p.add_argument("--every", type=int_in(1, 1_000_000), default=1, metavar="N", help="use every N-th frame")
    p.add_argument("--start", type=float_in(0, 1e9), metavar="S", help="skip frames before S seconds from the first "
                                                                       "frame")
    p.add_argument("--end", type=float_in(0, 1e9), metavar="S", help="stop after S seconds from the first frame")
    p.add_argument("--fps", type=float_in(0, 10_000, low_open=True), help="frame rate to stamp an image folder "
                                                                          "(default 30) or override a video's")
    p.add_argument("--full-every", type=int_in(1, 1_000_000), default=15, metavar="K",
                   help="every K-th frame of the source is a keyframe, searched in full and solved from no prior "
                        "(default 15); in between, only where the map predicts markers from the last poses. "
                        "1 = every frame in full")
    p.add_argument("--realtime", action="store_true",
                   help="never lag behind the source: always take the newest frame and count the ones dropped "
                        "(cameras and streams); a recorded source is replayed at the rate of its stamps")
    p.add_argument("--out", metavar="TRAJ", help="trajectory file (.tum/.txt, .csv, .jsonl) or ROS bag (.mcap, .db3: "
                                                  "ROS 2; .bag: ROS 1); default: JSON lines on stdout")
    p.add_argument("--out-format", choices=["tum", "csv", "jsonl", "bag"],
                   help="the --out file's format when its suffix does not say it (bag: a ROS 2 bag folder)")
    add_deprecated_alias(p, "--format", "--out-format", "out_format", choices=["tum", "csv", "jsonl", "bag"],
                         why="--format is what a command prints in other commands")
    p.add_argument("--out-dir", metavar="DIR",
                   help="one trajectory per SOURCE in DIR, named after it (--out-format, default tum); the sources "
                        "are tasks on --scheduler / --workers")
    p.add_argument("--window", type=float_in(0, 1e9, low_open=True), metavar="S",
                   help="cut each recording into windows of about S seconds, tracked in parallel on --scheduler / "
                        "--workers and stitched: the same trajectory as without --window")
    add_execution_arguments(p)
    p.add_argument("--bag-images", action="store_true",
                   help="with a bag --out: also each frame with its detections drawn (JPEG) and the CameraInfo")
    add_robot_arguments(p, live=False)
    add_quiet(p)
    p.add_argument("--strict", action="store_true",
                   help="exit 1 when any frame was not located (default: only when none was)")
    p.add_argument("--foxglove", action="store_true",
                   help="serve a live view to Foxglove (WebSocket, ws://HOST:PORT): the map, the camera and its path, "
                        "the image with the detections, per-frame health (pip install 'indoorpose[foxglove]')")
    p.add_argument("--port", type=int_in(0, 65535), metavar="N", help=f"the --foxglove port (default {FOXGLOVE_PORT}; "
                                                                      f"0: any free)")
    p.add_argument("--foxglove-host", metavar="HOST",
                   help="the address --foxglove binds (default 127.0.0.1, this machine; 0.0.0.0: the network)")
    p.add_argument("--foxglove-mcap", metavar="FILE.mcap", help="record the --foxglove channels to an MCAP file "
                                                                "(with or without --foxglove)")
    p.add_argument("--foxglove-wait", type=float_in(0, 3600), metavar="S",
                   help="with --foxglove and a recorded source: wait up to S seconds for a viewer to connect before "
                        "the first frame (a replay otherwise ends before Foxglove is open)")
    p.add_argument("--map-health", metavar="health.json",
                   help="check the map against this run when it ends (as `indoorpose map check`: markers moved, "
                        "missing, new) and write the verdict of every marker here")
    p.add_argument("--viz", action="store_true", help="live 3D view with rerun (pip install indoorpose[viz])")
    p.add_argument("--viz-save", metavar="FILE.rrd", help="write the rerun recording to a file instead of a viewer")
    add_solver_arguments(p)
    p.set_defaults(run=run)


def track_config(args):
    """The :class:`TrackConfig` of ``--every``, ``--start``, ``--end`` and ``--full-every``."""
    from indoorpose.pipeline.marker_tracker import TrackerConfig
    from indoorpose.pipeline.track import TrackConfig

    if args.full_every < 1:
        raise ValueError(f"--full-every must be at least 1, got {args.full_every}")
    return TrackConfig(args.every, args.start, args.end, TrackerConfig(full_every=args.full_every))


def run(args) -> int:
    """Track; exit 0 when the trajectory was written (frames without a pose are listed), 1 when no frame was
    located (or, with ``--strict``, any frame failed), 2 on bad input."""
    from indoorpose.cli._common import compiled_stream

    compiled_stream(args.command)
    from indoorpose.cli._common import max_pixels
    from indoorpose.cli._progress import progress_bar
    from indoorpose.cli.locate_parser import locate_config
    from indoorpose.localization.localize import Localizer
    from indoorpose.maphealth.report import health_table
    from indoorpose.readers.frame_readers import LatestFrame, ReadAhead
    from indoorpose.readers.sources import open_source
    from indoorpose.sitemap import SiteMap
    from indoorpose.track_outputs import open_sinks

    if len(args.source) > 1 or args.out_dir or args.window:
        if args.map_health:
            raise ValueError("--map-health checks one run: give one SOURCE without --out-dir or --window (or run "
                             "`indoorpose map check` on the trajectories' JSON lines)")
        return _run_many(args)
    used = [o for o, v in (("--scheduler", args.scheduler), ("--workers", args.workers),
                           ("--ship-inputs", args.ship_inputs)) if v]
    if used:
        raise ValueError(f"{', '.join(used)} spread windows or sources over workers: give --window S, or several "
                         "sources with --out-dir")
    (source_path,) = args.source
    site = SiteMap.load(args.map)
    config = track_config(args)
    if args.fps is not None and not args.fps > 0:
        raise ValueError(f"--fps must be positive, got {args.fps}")
    outputs = track_outputs(args)  # every output checked before the work
    opened = open_source(source_path, args.topic, args.fps, max_pixels(args))
    camera = _camera(args, opened)
    localizer = Localizer(site, camera, locate_config(args))
    localizer.warm_up()  # before the first frame: a --realtime replay starts its clock with it
    source = LatestFrame(opened, pace=not opened.live) if args.realtime else ReadAhead(opened)
    print(f"track: {source.description}", file=sys.stderr)
    for warning in getattr(opened, "warnings", []):
        print(f"track: warning: {warning}", file=sys.stderr)
    sinks = open_sinks(outputs, site, camera, header_frame=getattr(opened, "frame_id", ""),
                       print_line=lambda line: print(line, flush=True),
                       say_health=lambda h: print(health_table(h), file=sys.stderr))
    if sinks.foxglove is not None and sinks.foxglove.port is not None:
        print(f"track: Foxglove: open ws://{outputs.foxglove_host}:{sinks.foxglove.port} in Foxglove (Open "
              "connection > Foxglove WebSocket)" + ("" if args.realtime or opened.live else
                                                   "; --realtime replays at the source's rate"), file=sys.stderr)
    if args.foxglove_wait is not None:
        if sinks.foxglove is None or sinks.foxglove.port is None:
            raise ValueError("--foxglove-wait waits for a Foxglove viewer: add --foxglove")
        if not opened.live:
            print(f"track: waiting up to {args.foxglove_wait:g} s for a Foxglove viewer ...", file=sys.stderr,
                  flush=True)
            came = sinks.foxglove.wait_for_viewer(args.foxglove_wait)
            print("track: a viewer connected; starting" if came else
                  f"track: no viewer after {args.foxglove_wait:g} s; starting", file=sys.stderr)
    bar = progress_bar(None if args.realtime else (len(opened) or None), "track", "frame", quiet=args.quiet)

    failures = _FailureLines(lambda line: bar.write(line, file=sys.stderr))

    def on_frame(tf) -> None:
        bar.update(1)
        failures.frame(tf)

    job = sinks.tracking_run(source, localizer, config, with_images=args.bag_images, on_frame=on_frame,
                             on_skip=lambda f: bar.update(1))
    try:
        job.run()
    finally:
        failures.close()
        bar.close()
        _say_what_was_kept(args, job, sinks.writer, sinks.foxglove)
    # half the frames or more failed: a mistake in the map or the camera file is likely (not frames that miss the
    # markers now and then); check the failed frame that saw the most markers
    if job.finished and job.frames and 2 * job.failed >= job.frames and not opened.live \
            and failures.telling is not None:
        _hint(args, source_path, site, camera, localizer.config, failures.telling)
    return _report(args, job, sinks.writer, source, outputs.format)


class _FailureLines:
    """One line per failed frame, but a run of frames failing for the same reason as one line (a map of the wrong
    family fails every frame alike: 180 identical lines said nothing the first did not)."""

    def __init__(self, write) -> None:
        self.write = write
        self._run: list = []  # consecutive failed frames with one reason: (index, name, reason)
        #: the source index of the failed frame with the most detections (the one a hint checks), None before any
        self.telling: int | None = None
        self._most = -1

    def frame(self, tf) -> None:
        if tf.result.ok:
            self.close()
            return
        if tf.detection != "none" and len(tf.result.detections) > self._most:
            self.telling, self._most = tf.index, len(tf.result.detections)
        reason = tf.result.reason
        if self._run and self._run[-1][2] != reason:
            self.close()
        if not self._run:
            self.write(f"frame {tf.index} ({tf.name}): failed: {reason}")
        self._run.append((tf.index, tf.name, reason))

    def close(self) -> None:
        """The end of a run of failures: how many more failed alike."""
        if len(self._run) == 2:
            j, name, _ = self._run[-1]
            self.write(f"frame {j} ({name}): failed alike")
        elif len(self._run) > 2:
            (i, _, _), (j, name, _) = self._run[1], self._run[-1]
            self.write(f"frames {i}-{j} (to {name}): failed alike ({len(self._run) - 1} frames)")
        self._run = []


def _hint(args, source_path: str, site, camera, config, index: int) -> None:
    """``indoorpose check``'s findings on the source's frame ``index`` (a failed one), on stderr."""
    from indoorpose.cli._common import max_pixels
    from indoorpose.localization.photo_check import check_photo
    from indoorpose.readers.sources import open_source

    first = next((f for f in open_source(source_path, args.topic, args.fps, max_pixels(args))
                  if f.index == index), None)
    if first is None or first.image is None:
        return
    for f in check_photo(first.image, site, camera, first.name, config, camera_name=args.camera or "the camera",
                         map_name=args.map).findings:
        if f.problem:
            print(f"track: hint (frame {first.index}, {first.name}): {f.message}", file=sys.stderr)


def track_outputs(args):
    """The :class:`~indoorpose.track_outputs.TrackOutputs` of ``--out``, ``--foxglove*``, ``--viz*`` and
    ``--map-health``, each checked: no output may land on an input or on another output."""
    from indoorpose.cli._common import check_outputs
    from indoorpose.track_outputs import TrackOutputs

    if (args.port is not None or args.foxglove_host) and not args.foxglove:
        raise ValueError("--port and --foxglove-host set the --foxglove server; add --foxglove")
    if args.map_health and args.method != "resection":
        raise ValueError(f"--map-health with --method {args.method}: the map check needs the resection's poses and "
                         "their covariances (--method resection, the default)")
    outputs = TrackOutputs(
        out=args.out, out_format=args.out_format, bag_images=args.bag_images,
        foxglove_port=(FOXGLOVE_PORT if args.port is None else args.port) if args.foxglove else None,
        foxglove_host=args.foxglove_host or "127.0.0.1", foxglove_mcap=args.foxglove_mcap, rerun=args.viz,
        rerun_save=args.viz_save, map_health=args.map_health, frames=robot_frames(args), tf_mode=args.tf or "map-base",
        inputs=tuple(f for f in (args.map, args.camera, *(s for s in args.source if Path(s).is_file())) if f))
    read = [f for f in (args.map, args.camera, *args.source) if f]
    if args.foxglove_mcap:
        check_outputs({"--foxglove-mcap": args.foxglove_mcap, "--out": args.out}, inputs=read)
    if outputs.format == "bag" and Path(args.out).suffix:  # a bag file (a ROS 2 bag folder is checked by the writer)
        check_outputs({"--out": args.out}, inputs=outputs.inputs)
    if args.map_health:
        check_outputs({"--map-health": args.map_health, "--out": args.out, "--foxglove-mcap": args.foxglove_mcap},
                      inputs=read)
    return outputs


def _camera(args, opened):
    """``--camera``, else the bag's CameraInfo (said), else an error."""
    from indoorpose.camera import Camera
    from indoorpose.readers.sources import BagSource

    if args.camera:
        return Camera.load(args.camera)
    if isinstance(opened, BagSource):
        camera = opened.camera_info()
        print(f"track: camera from the bag's CameraInfo: fx {camera.fx:.1f}, fy {camera.fy:.1f}, cx {camera.cx:.1f}, "
              f"cy {camera.cy:.1f} px, {len(camera.dist)} distortion coefficients", file=sys.stderr)
        return camera
    raise ValueError("--camera CAMERA.yaml is needed (only a bag with a sensor_msgs/CameraInfo topic gives it)")


def _say_what_was_kept(args, job, writer, fox) -> None:
    """After a run that wrote nothing, or stopped: which outputs stayed as they were, which partial ones were kept."""
    n = job.frames
    if args.out and job.finished and not job.complete:  # nothing selected or located: the output stays
        print(f"track: {'no frame selected' if not n else 'no frame located'}; {args.out} not written "
              "(left as it was)", file=sys.stderr)
    elif args.out and not job.finished:  # interrupted or failed: the previous output stays, the partial one named
        partial = job.kept.get(writer)
        kept = f"{writer.n_written} poses kept in {partial}" if partial else "nothing written"
        print(f"track: stopped after {n} frames; {args.out} left as it was; {kept}", file=sys.stderr)
    if fox and not job.finished and job.kept.get(fox):
        print(f"track: the Foxglove recording so far is kept in {job.kept[fox]}", file=sys.stderr)


def _report(args, job, writer, source, out_format) -> int:
    """The summary lines of a finished run, and the exit status."""
    n, n_failed, n_tracked, elapsed = job.frames, job.failed, job.tracked, job.elapsed_s
    complete = bool(args.out) and job.complete
    where = f" -> {args.out} ({writer.format}, {writer.n_written} poses)" if complete else ""
    if out_format == "bag" and where:
        where += "; topics: " + ", ".join(f"{t} {c}" for t, c in writer.counts.items())
    rate = f"{n / elapsed:.1f} frames/s" if elapsed > 0 and n else "no frames"
    print(f"track: {n} frames, {n - n_failed} located, {n_failed} failed{where}", file=sys.stderr)
    print(f"track: {rate} over {elapsed:.2f} s; markers tracked in {n_tracked} frames, searched in full in "
          f"{n - n_tracked}", file=sys.stderr)
    if args.realtime:
        print(f"track: realtime: {source.dropped} of {source.delivered} frames dropped (the newest frame was "
              "always taken)", file=sys.stderr)
    if n == 0:
        raise ValueError("no frames selected (check --start/--end/--every against the source's length)")
    return 1 if (n_failed == n or (args.strict and n_failed)) else 0


def _run_many(args) -> int:
    """Track several sources into ``--out-dir``, or one into ``--out`` (or stdout), as tasks (a source each, or
    ``--window`` pieces); exit 1 when a source failed or located nothing (any frame failed, with ``--strict``)."""
    import time

    from indoorpose.camera import Camera
    from indoorpose.cli._common import execution_config, max_pixels
    from indoorpose.cli._progress import progress_bar
    from indoorpose.cli.locate_parser import locate_config
    from indoorpose.execution import Executor
    from indoorpose.fleet import track_sources
    from indoorpose.sitemap import SiteMap

    many = _check_many(args)
    site = SiteMap.load(args.map)
    camera = Camera.load(args.camera) if args.camera else None
    locate, track = locate_config(args), track_config(args)
    fmt, outs = _many_outputs(args, many)
    bar = progress_bar(None, "track", "task", quiet=args.quiet)

    def on_plan(n: int) -> None:
        bar.reset(total=n)

    executor = Executor(execution_config(args), progress=lambda done, total: bar.update(done - bar.n),
                        on_start=None if args.quiet else lambda line: bar.write(f"track: {line}", file=sys.stderr))
    t_start = time.perf_counter()
    try:
        with executor:
            if many:
                runs = track_sources(args.source, outs, fmt, site, camera, locate, track, args.topic, args.fps,
                                     max_pixels(args), executor, args.window, on_plan, robot_frames(args),
                                     args.tf or "map-base")
            else:
                windows = _track_windows(args, fmt, site, camera, locate, track, executor, on_plan, bar)
    finally:
        bar.close()
    if many:
        return _report_sources(args, runs, executor)
    return _report_windows(args, windows, fmt, time.perf_counter() - t_start, executor)


def _track_windows(args, fmt, site, camera, locate, track, executor, on_plan, bar):
    """:func:`~indoorpose.fleet.track_windows` of the one source, its failed frames written above the bar."""
    from indoorpose.cli._common import max_pixels
    from indoorpose.fleet import track_windows

    def on_frame(tf) -> None:
        if not tf.result.ok:
            bar.write(f"frame {tf.index} ({tf.name}): failed: {tf.result.reason}", file=sys.stderr)

    try:
        return track_windows(args.source[0], args.out, fmt, site, camera, locate, track, args.topic, args.fps,
                             max_pixels(args), executor, args.window, on_plan, robot_frames(args),
                             args.tf or "map-base", print_line=lambda line: print(line, flush=True),
                             on_frame=on_frame)
    except BaseException:
        if args.out:
            print(f"track: stopped; {args.out} left as it was", file=sys.stderr)
        raise


def _check_many(args) -> bool:
    """Whether the run writes one output per source (``--out-dir``); refuses what follows one source frame by
    frame."""
    many = bool(len(args.source) > 1 or args.out_dir)
    if len(args.source) > 1 and not args.out_dir:
        raise ValueError(f"{len(args.source)} sources: give --out-dir DIR (one trajectory per source)")
    single = [o for o, v in (("--foxglove", args.foxglove), ("--foxglove-mcap", args.foxglove_mcap),
                             ("--viz", args.viz), ("--viz-save", args.viz_save), ("--realtime", args.realtime),
                             ("--bag-images", args.bag_images), ("--out", many and args.out)) if v]
    if single:
        raise ValueError(f"{', '.join(single)} follow{'s' * (len(single) == 1)} one source frame by frame; with "
                         + ("--out-dir each source gets its own trajectory" if many else
                            "--window the frames are tracked in pieces"))
    return many


def _many_outputs(args, many: bool):
    """The output format and, with ``--out-dir``, each source's output path; every target checked before any work
    (no output may land on an input; a bag target must be free)."""
    from indoorpose.cli._common import check_outputs
    from indoorpose.fleet import output_names
    from indoorpose.pipeline.track import format_for

    inputs = [f for f in (args.map, args.camera, *args.source) if f and Path(f).is_file()]
    if many:
        fmt = args.out_format or "tum"
        outs = output_names(args.source, args.out_dir, fmt)
        Path(args.out_dir).mkdir(parents=True, exist_ok=True)
        if fmt != "bag":
            check_outputs({f"--out-dir ({o.name})": str(o) for o in outs}, inputs=inputs)
        return fmt, outs
    fmt = format_for(args.out, args.out_format) if args.out else None
    if args.out and fmt != "bag":
        check_outputs({"--out": args.out}, inputs=inputs)
    elif args.out:  # a bag target is checked before the windows are tracked, not when the first one is back
        from indoorpose._io.bags import check_bag_target

        check_outputs({}, inputs=[*inputs, *(s for s in args.source if Path(s).is_dir())])  # notes the folders
        check_bag_target(args.out)
    return fmt, None


def _report_windows(args, run, fmt, elapsed: float, executor) -> int:
    """The summary of one source tracked in windows, and the exit status."""
    n, n_failed, n_tracked, n_windows = run.frames, run.frames - run.located, run.tracked, run.windows
    if args.out and not run.written:
        print(f"track: no frame {'selected' if not n else 'located'}; {args.out} not written (left as it was)",
              file=sys.stderr)
    out_line = f" -> {args.out} ({fmt}, {run.poses} poses)" if run.written else ""
    rate = f"{n / elapsed:.1f} frames/s" if elapsed > 0 and n else "no frames"
    print(f"track: {n} frames, {n - n_failed} located, {n_failed} failed{out_line}", file=sys.stderr)
    print(f"track: {rate} over {elapsed:.2f} s in {n_windows} windows; markers tracked in {n_tracked} frames, "
          f"searched in full in {n - n_tracked}", file=sys.stderr)
    print(f"track: {executor.summary.line()}", file=sys.stderr)
    if n == 0:
        raise ValueError("no frames selected (check --start/--end/--every against the source's length)")
    return 1 if (n_failed == n or (args.strict and n_failed)) else 0


def _report_sources(args, runs, executor) -> int:
    """A line per source tracked into ``--out-dir``, and the exit status."""
    from indoorpose.execution import TaskFailure

    bad = 0
    for run in runs:
        if isinstance(run, TaskFailure):
            bad += 1
            print(f"track: {run.name}: failed: {run.error}", file=sys.stderr)
        else:
            bad += run.located == 0 or (args.strict and run.located < run.frames)
            windows = f", {run.windows} windows" if run.windows > 1 else ""
            print(f"track: {run.source}: {run.frames} frames, {run.located} located -> {run.out} ({run.poses} poses"
                  f"{windows}, {run.seconds:.1f} s)", file=sys.stderr)
    print(f"track: {executor.summary.line()}", file=sys.stderr)
    return 1 if bad else 0
