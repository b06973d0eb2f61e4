"""``indoorpose survey``: a site map from overlapping photos and a few control markers."""

from __future__ import annotations

import json
import sys
import time

from indoorpose.cli._common import float_in

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
    """Register the subcommand."""
    from indoorpose.cli._common import add_detector_arguments, add_execution_arguments, add_quiet

    p = sub.add_parser("survey", help="survey the markers from photos (bundle adjustment) and write the site map",
                       description="Detect the markers in overlapping photos, chain their poses out from the "
                                   "control markers, adjust everything in one bundle adjustment and write a site "
                                   "map with each marker's covariance.")
    p.add_argument("images", nargs="+", metavar="IMAGE_OR_DIR")
    p.add_argument("--camera", required=True, metavar="CAMERA.yaml", help="the photos' camera (ours, OpenCV or ROS)")
    p.add_argument("--control", required=True, metavar="CONTROL.yaml",
                   help="site map of the control markers (their surveyed poses)")
    p.add_argument("--out", required=True, metavar="SITE.yaml", help="the surveyed site map (controls included)")
    p.add_argument("--size", type=float_in(0, 10, low_open=True), metavar="M", help="black-square side of the other "
                                                                                    "markers, metres")
    p.add_argument("--coded-diameter", type=float_in(0, 10, low_open=True), metavar="M",
                   help="outer diameter of coded targets not in --markers, metres (with --family coded24: their "
                        "centres are surveyed as points)")
    p.add_argument("--markers", metavar="TEMPLATE.yaml",
                   help="site map or template naming the other markers and their sizes (e.g. from "
                        "'markers apriltag --map-template'); only these are surveyed when given")
    p.add_argument("--family", action="append", default=[], help="marker family to detect (repeatable; default: "
                                                                  "the control file's and the template's)")
    p.add_argument("--loss", choices=["huber", "tukey", "cauchy", "soft_l1", "linear"], default="huber")
    p.add_argument("--sigma-px", type=float_in(0, 1000, low_open=True), default=1.0, help="a-priori corner sigma, px "
                                                                                          "(default 1)")
    p.add_argument("--control-sigma", type=float_in(0, 100), default=0.001, metavar="M",
                   help="sigma of the control poses, m (default 0.001; 0 holds them fixed)")
    p.add_argument("--refine-intrinsics", action="store_true", help="adjust fx, fy, cx, cy and distortion too")
    p.add_argument("--camera-out", metavar="CAMERA.yaml", help="with --refine-intrinsics: write the adjusted camera")
    p.add_argument("--report", metavar="REPORT.json", help="per-image and per-marker report")
    p.add_argument("--plot", metavar="PLOT.png", help="3D plot of markers and camera stations")
    p.add_argument("--strict", action="store_true",
                   help="exit 1 when any photo was skipped or not used (default: only when markers are left out)")
    add_quiet(p)
    add_detector_arguments(p)
    add_execution_arguments(p)
    p.set_defaults(run=run)


def survey_config(args, has_template: bool = False):
    """The :class:`SurveyConfig` of the adjustment options; with a ``--markers`` template its sizes are used."""
    from indoorpose.survey import BundleConfig, SurveyConfig

    return SurveyConfig(default_size_m=None if has_template else args.size,
                        default_coded_diameter_m=args.coded_diameter,
                        bundle=BundleConfig(loss=args.loss, sigma_px=args.sigma_px, control_sigma_m=args.control_sigma,
                                            refine_intrinsics=args.refine_intrinsics))


def run(args) -> int:
    """Survey; exit 0 when the map is written (skipped photos listed), 1 when markers were left out (or, with
    ``--strict``, photos skipped), 2 for bad input."""
    from indoorpose._io import output_group
    from indoorpose.camera import Camera
    from indoorpose.cli._common import (
        Sized,
        check_outputs,
        detector_config,
        executor_for,
        expand_images,
        max_pixels,
        progress,
    )
    from indoorpose.markers.detector import MarkerDetector
    from indoorpose.pipeline.batch import map_images, marker_detector
    from indoorpose.sitemap import SiteMap
    from indoorpose.survey import survey_detections

    check_outputs({"--out": args.out, "--camera-out": args.camera_out if args.refine_intrinsics else None,
                   "--report": args.report, "--plot": args.plot},
                  inputs=[args.camera, args.control, args.markers, *args.images])
    camera = Camera.load(args.camera)
    control = SiteMap.load(args.control)
    template = SiteMap.load(args.markers) if args.markers else None
    sizes = {m.key: m.size for m in template} if template else None
    if args.size is None and template is None:
        raise ValueError("give --size (the other markers' black-square side) or --markers TEMPLATE.yaml")
    families = list(dict.fromkeys([f.lower() for f in args.family] + control.families
                                  + (template.families if template else [])))
    config = survey_config(args, template is not None)
    paths = expand_images(args.images)
    if not paths:
        raise ValueError("no images found in the given folders")
    coded = template.coded_codes() if template else None
    MarkerDetector(families, detector_config(args), coded_codes=coded)  # a bad setting before any work
    dets: list = []
    names: list[str] = []
    skipped: list[tuple[str, str]] = []
    wanted = None if sizes is None else set(sizes) | {m.key for m in control}
    executor = executor_for(args, "survey")
    t_detect = time.monotonic()
    with executor:  # the detection stage: chunks of photos on the workers, in input order
        found = map_images(marker_detector, (families, detector_config(args), coded), paths, executor,
                           camera.image_size, max_pixels(args), skipped)
        for path, _, d in progress(Sized(found, len(paths)), "survey: detecting", quiet=args.quiet):
            if wanted is not None:
                d = [x for x in d if (x.family, x.id) in wanted]
            dets.append(d)
            names.append(path)
        if executor.summary.distributed and not args.quiet:
            print(f"survey: detection: {executor.summary.line()}", file=sys.stderr)
    for path, why in skipped:
        print(f"skipped: {path}: {why}", file=sys.stderr)
    if not dets:
        raise ValueError(f"none of the {len(paths)} image(s) could be used (see the skipped lines above)")
    t0 = time.monotonic()
    detection_s = time.monotonic() - t_detect

    def stage(line: str) -> None:  # one line per stage, on a terminal as in a log
        if not args.quiet:
            print(f"survey: {line} ({time.monotonic() - t0:.0f} s)", file=sys.stderr, flush=True)

    res = survey_detections(dets, names, camera, control, sizes, config, progress=stage)
    with output_group():  # the map, the camera, the plot and the report land together or not at all
        return _report(args, res, paths, skipped, detection_s)


def _print_doubts(res) -> None:
    """The unreliable markers (standard output), the photos not used, what was left out and the notes (standard
    error)."""
    from indoorpose.tables import wrap_text

    unreliable = [m for m in res.markers if not m.reliable]
    if unreliable:
        print(wrap_text("unreliable (seen in fewer than 2 images, or predicted sigma over 2 cm: a weak link in the "
                        "view graph; take more photos linking them): "
                        + ", ".join(f"{m.key[0]}:{m.key[1]}" for m in unreliable)))
    for r in res.images:
        if r.status != "used":
            print(f"{r.status}: {r.name}: {r.reason}", file=sys.stderr)
    for line in res.left_out:
        print(f"left out: {line}", file=sys.stderr)
    for line in res.notes:
        print(f"note: {line}", file=sys.stderr)


def _report(args, res, paths, skipped, detection_s: float) -> int:
    import yaml

    from indoorpose._io import atomic_write_text
    from indoorpose.tables import format_table, wrap_text

    atomic_write_text(args.out, yaml.safe_dump(res.site_dict(), sort_keys=False, default_flow_style=None))
    print(format_table(*res.marker_table()))
    used = [r for r in res.images if r.status == "used"]
    worst = sorted(used, key=lambda r: -r.rms_px)[:3]
    print(f"\n{len(res.markers)} markers ({sum(m.control for m in res.markers)} control) from {len(used)} of "
          f"{len(paths)} images; sigma0 {res.bundle.sigma0:.2f} (corner sigma {args.sigma_px:g} px)")
    print(wrap_text("worst images: " + ", ".join(f"{r.name} {r.rms_px:.2f} px" for r in worst)))
    print(wrap_text(res.reach_line()))
    if res.bundle.sigma0 > 1.5:
        print(f"warning: sigma0 {res.bundle.sigma0:.2f} is well over 1: the corners are worse than --sigma-px "
              f"{args.sigma_px:g}, or part of the map converged to a wrong solution (look at the worst images "
              "and the unreliable markers; more photos linking the weak part help)", file=sys.stderr)
    _print_doubts(res)
    written = [args.out]
    if args.refine_intrinsics and args.camera_out:
        res.bundle.camera.save(args.camera_out)
        written.append(args.camera_out)
    if args.plot:
        from indoorpose.survey.plots import plot_survey

        plot_survey(args.plot, res)
        written.append(args.plot)
    if args.report:
        atomic_write_text(args.report, json.dumps(res.report_dict(skipped, args.refine_intrinsics), indent=1,
                                                  default=float))
        written.append(args.report)
    print("wrote " + ", ".join(written))
    if not args.quiet:  # where the time went: a row per stage
        stages = [("detection", detection_s), *res.stages]
        print(format_table(["stage", "seconds"], [[k, f"{v:.1f}"] for k, v in stages]
                           + [["total", f"{sum(v for _, v in stages):.1f}"]]), file=sys.stderr)
    # 1 when asked-for markers could not be placed; skipped or unused photos are reported, and count
    # as a failure only with --strict
    unused = bool(skipped) or any(r.status != "used" for r in res.images)
    return 1 if (res.left_out or (args.strict and unused)) else 0
