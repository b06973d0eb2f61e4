"""``indoorpose map check SOURCE...``: which markers of the site map moved, went missing or were added."""

from __future__ import annotations

import sys

from indoorpose.cli._common import add_quiet, float_in, int_in

__all__ = ["add_parser", "add_map_check_arguments", "map_check_config", "run_check"]


def add_map_check_arguments(p) -> None:
    """The options of the check itself (``track --map-health`` runs it with their defaults)."""
    p.add_argument("--map-sigma", type=float_in(0, 1), default=0.002, metavar="M",
                   help="standard deviation of each surveyed marker corner per axis, metres (default 0.002): moves "
                        "within what the corners say are not reported")
    p.add_argument("--alpha", type=float_in(0, 0.5, low_open=True), default=1e-3, metavar="P",
                   help="false-alarm rate of 'moved' and 'missing' per marker (default 0.001)")
    p.add_argument("--size", type=float_in(0, 10, low_open=True), metavar="M",
                   help="black-square side of new markers, metres (default: the map's median for their family)")


def map_check_config(args):
    """The :class:`~indoorpose.maphealth.MapCheckConfig` of the options."""
    from indoorpose.maphealth import MapCheckConfig

    return MapCheckConfig(alpha=args.alpha, map_sigma_m=args.map_sigma, new_size_m=args.size,
                          suspect_alpha=min(0.5, max(0.01, 10 * args.alpha)))


def add_parser(sub) -> None:
    """Register ``map`` and its subcommand ``check``."""
    from indoorpose.cli.locate_parser import add_solver_arguments

    m = sub.add_parser("map", help="keep the site map true: markers moved, missing or new, from ordinary runs",
                       description="Work on a site map from what runs saw.")
    msub = m.add_subparsers(dest="map_command", metavar="SUBCOMMAND")
    msub.required = True
    p = msub.add_parser("check", help="which markers moved, went missing or were added, and where they are now",
                        description="Localize every frame of the SOURCEs against the map (or read an earlier "
                                    "`track --out run.jsonl`), then test every marker against the camera poses the "
                                    "other markers give (a chi-square test with the stated false-alarm rate), and "
                                    "estimate moved and new markers' poses.")
    p.add_argument("source", metavar="SOURCE", nargs="+",
                   help="image folder, video, ROS bag, or the JSON lines of `indoorpose track --out run.jsonl`")
    p.add_argument("--map", required=True, metavar="SITE.yaml")
    p.add_argument("--camera", metavar="CAMERA.yaml",
                   help="our YAML, OpenCV or ROS camera_info (a bag's CameraInfo when not given)")
    p.add_argument("--report", metavar="health.json", help="write the verdict of every marker as JSON")
    p.add_argument("--out", metavar="UPDATED.yaml",
                   help="write the updated site map: moved and new markers at their estimated poses, missing ones "
                        "left out, each change commented (never the --map file)")
    p.add_argument("--plot", metavar="health.png", help="plan view: markers, moves, missing and new ones, the path")
    p.add_argument("--all", action="store_true", help="list every marker, ok and unseen ones too")
    p.add_argument("--topic", help="bag image topic")
    p.add_argument("--full-every", type=int_in(1, 1_000_000), metavar="K",
                   help="videos and bags: every K-th frame searched in full (default 15, as track); image folders "
                        "are photos, each searched in full (default 1)")
    add_map_check_arguments(p)
    add_solver_arguments(p)
    add_quiet(p)
    p.set_defaults(run=run_check)


def run_check(args) -> int:
    """Check the map; exit 0 when a verdict was reached (whatever it is), 2 on bad input."""
    from indoorpose.camera import Camera
    from indoorpose.cli._common import check_outputs
    from indoorpose.maphealth import check_map
    from indoorpose.maphealth.report import health_table, plot_health, write_report, write_updated_map
    from indoorpose.sitemap import SiteMap

    if args.method != "resection":
        raise ValueError(f"--method {args.method}: the map check needs the resection's poses and their covariances "
                         "(--method resection, the default)")
    check_outputs({"--report": args.report, "--out": args.out, "--plot": args.plot},
                  inputs=[args.map, args.camera, *args.source])
    site = SiteMap.load(args.map)
    camera = Camera.load(args.camera) if args.camera else None
    evidence: list = []
    for source in args.source:
        ev, camera = _evidence(args, source, site, camera)
        evidence += ev
    if camera is None:  # pragma: no cover - every source gives one or fails
        raise ValueError("--camera CAMERA.yaml is needed")
    if len(evidence) < 2:
        print(f"map check: warning: {len(evidence)} frame: no marker can be judged from one view (every marker is "
              "'insufficient')", file=sys.stderr)
    health = check_map(evidence, site, camera, map_check_config(args))
    print(health_table(health, args.all))
    if args.report:
        write_report(health, args.report)
    if args.out:
        write_updated_map(health, site, args.out)
        print(f"map check: updated map -> {args.out}", file=sys.stderr)
    if args.plot:
        plot_health(health, site, args.plot)
    return 0


def _evidence(args, source: str, site, camera):
    """The evidence of one SOURCE, and the camera (a bag's CameraInfo when none was given)."""
    from pathlib import Path

    if source.endswith(".jsonl"):
        if camera is None:
            raise ValueError(f"{source}: --camera CAMERA.yaml is needed to read a track run's records")
        return _records(source, camera), camera
    from indoorpose.cli._common import max_pixels
    from indoorpose.cli._progress import progress_bar
    from indoorpose.cli.locate_parser import locate_config
    from indoorpose.localization.localize import Localizer
    from indoorpose.maphealth import evidence_from_result
    from indoorpose.pipeline.marker_tracker import TrackerConfig
    from indoorpose.pipeline.track import TrackConfig, track_frames
    from indoorpose.readers.sources import BagSource, open_source

    opened = open_source(source, args.topic, None, max_pixels(args))  # stamps play no part
    if camera is None:
        if not isinstance(opened, BagSource):
            raise ValueError("--camera CAMERA.yaml is needed (only a bag with a sensor_msgs/CameraInfo topic gives it)")
        camera = opened.camera_info()
    full_every = args.full_every or (1 if Path(source).is_dir() and not isinstance(opened, BagSource) else 15)
    localizer = Localizer(site, camera, locate_config(args))
    bar = progress_bar(len(opened) or None, "map check", "frame", quiet=args.quiet)
    out = []
    try:
        for tf in track_frames(opened, localizer, TrackConfig(tracker=TrackerConfig(full_every=full_every)),
                               on_skip=lambda f: bar.update(1)):
            bar.update(1)
            if not tf.result.ok:  # as track says it: the frame is named and skipped
                bar.write(f"map check: frame {tf.index} ({tf.name}): failed: {tf.result.reason}", file=sys.stderr)
            out.append(evidence_from_result(tf.result, camera, tf.index, tf.detection != "tracked"))
    finally:
        bar.close()
    print(f"map check: {source}: {len(out)} frames, {sum(e.ok for e in out)} located", file=sys.stderr)
    return out, camera


def _records(path: str, camera) -> list:
    """The evidence of a track run's JSON lines (line-numbered errors)."""
    from indoorpose._io.json_files import json_line
    from indoorpose._io.text_files import read_text
    from indoorpose.maphealth import evidence_from_record

    out = []
    for lineno, line in enumerate(read_text(path).splitlines(), 1):
        if not line.strip():
            continue
        rec = json_line(line, path, lineno)
        if not isinstance(rec, dict):
            raise ValueError(f"{path}: line {lineno}: not a track record (a JSON object)")
        out.append(evidence_from_record(rec, camera, f"{path}: line {lineno}"))
    if not out:
        raise ValueError(f"{path}: no records")
    return out
