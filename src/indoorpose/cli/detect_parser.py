"""``indoorpose detect``: marker detection only, no map needed."""

from __future__ import annotations

import json
import sys

from indoorpose.cli._common import (
    Sized,
    add_detector_arguments,
    add_execution_arguments,
    add_quiet,
    detector_config,
    executor_for,
    expand_images,
    format_table,
    progress,
    single_image_threads,
)

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
    """Register the subcommand."""
    p = sub.add_parser("detect", help="detect markers in images (no site map needed)",
                       description="Detect square markers; one result per image.")
    p.add_argument("images", nargs="+", metavar="IMAGE_OR_DIR")
    p.add_argument("--family", action="append", default=None, metavar="NAME",
                   help="marker family, repeatable (default apriltag_36h11); e.g. aruco_6x6_250")
    p.add_argument("--format", choices=["table", "json"], default="table")
    add_detector_arguments(p)
    add_execution_arguments(p)
    add_quiet(p)
    p.set_defaults(run=run)


def run(args) -> int:
    """Detect and print; exit 1 if any image could not be read."""
    from indoorpose.cli._common import max_pixels
    from indoorpose.markers.detector import MarkerDetector
    from indoorpose.pipeline.batch import detect_images

    families = [f.lower() for f in (args.family or ["apriltag_36h11"])]
    MarkerDetector(families, detector_config(args))  # refuses an unknown family or setting before any work
    paths = expand_images(args.images)
    single_image_threads(paths)
    if not paths:
        raise ValueError("no images found in the given folders")
    any_failed = False
    rows = []
    executor = executor_for(args, "detect")
    with executor:
        records = detect_images(families, detector_config(args), paths, executor, max_pixels(args))
        for k, record in enumerate(progress(Sized(records, len(paths)), "detect", quiet=args.quiet)):
            path = paths[k]
            if hasattr(record, "error"):  # a chunk that broke (a task failure): each of its images failed
                record = {"image": path, "status": "failed", "reason": record.error, "detections": []}
            if record["status"] != "ok":
                any_failed = True
                if args.format == "table":
                    print(f"{path}: failed: {record['reason']}", file=sys.stderr)
            else:
                for d in record["detections"]:
                    rows.append([path, d["family"], d["id"], f"{d['center'][0]:.2f}", f"{d['center'][1]:.2f}",
                                 d.get("backend", "")])
                if not record["detections"] and args.format == "table":
                    rows.append([path, "-", "-", "-", "-", "none found"])
            if args.format == "json":  # the detections as Detection.to_dict() gives them (the backend is the table's)
                print(json.dumps({**record, "detections": [{k: v for k, v in d.items() if k != "backend"}
                                                           for d in record["detections"]]}), flush=True)
        if executor.summary.distributed and not args.quiet:
            print(f"detect: {executor.summary.line()}", file=sys.stderr)
    if args.format == "table":
        print(format_table(["image", "family", "id", "u_px", "v_px", "detector"], rows))
    return 1 if any_failed else 0

