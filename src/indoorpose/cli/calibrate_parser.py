"""``indoorpose calibrate``: camera intrinsics from photos of a chessboard, ChArUco board or circle grid."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from indoorpose.cli._common import (
    add_deprecated_alias,
    add_execution_arguments,
    add_quiet,
    add_strict,
    float_in,
    int_in,
)

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
    """Register the subcommand."""
    from indoorpose.cli._common import add_image_arguments

    p = sub.add_parser("calibrate", help="calibrate a camera from pattern photos (OpenCV)",
                       description="Find the pattern in every image, calibrate (OpenCV), reject outlier images by "
                                   "name, and write the camera in our YAML and OpenCV FileStorage (and optionally "
                                   "ROS camera_info).")
    p.add_argument("images", nargs="+", metavar="IMAGE_OR_DIR")
    p.add_argument("--pattern", choices=["chessboard", "charuco", "circles", "acircles"], default="chessboard")
    p.add_argument("--grid", metavar="COLSxROWS",
                   help="required: chessboard: inner corners (9x6); charuco: squares (7x5); circles/acircles: "
                        "circles per row x rows (acircles as OpenCV's asymmetric grid, e.g. 4x11)")
    add_deprecated_alias(p, "--size", "--grid", "grid", why="--size is a length in metres in other commands")
    p.add_argument("--square", type=float_in(0, 10, low_open=True), required=True, metavar="M",
                   help="square side or circle spacing, metres")
    p.add_argument("--marker", type=float_in(0, 10, low_open=True), metavar="M", help="charuco: marker side, metres "
                                                                                      "(default 0.75 x square)")
    p.add_argument("--dictionary", default="aruco_5x5_100", help="charuco: marker dictionary (default aruco_5x5_100)")
    p.add_argument("--model", choices=["plumb_bob", "k1k2", "rational"], default="plumb_bob",
                   help="distortion: k1 k2 p1 p2 k3 (default), k1 k2 p1 p2, or 8-coefficient rational")
    p.add_argument("--fix-aspect", action="store_true", help="fx = fy")
    p.add_argument("--fix-principal-point", action="store_true", help="principal point at the image centre")
    p.add_argument("--zero-tangential", action="store_true", help="p1 = p2 = 0")
    p.add_argument("--min-images", type=int_in(3, 10_000), default=6,
                   help="fewest usable images, 3 or more (default 6)")
    p.add_argument("--outlier-factor", type=float_in(0, 1e6, low_open=True), default=3.0,
                   help="reject an image whose RMS error is over this times the median image (default 3)")
    p.add_argument("--out", required=True, metavar="CAMERA.yaml", help="our camera YAML")
    add_image_arguments(p)
    p.add_argument("--opencv-out", metavar="FILE.yaml",
                   help="OpenCV FileStorage copy (default: OUT with .opencv.yaml)")
    p.add_argument("--ros-out", metavar="FILE.yaml", help="also a ROS camera_info YAML")
    p.add_argument("--camera-name", default="camera", help="camera_name in the ROS file")
    p.add_argument("--convergence", metavar="PLOT.png",
                   help="plot fx, fy, cx, cy against the number of images used (seed 002 Fig. 10-12)")
    p.add_argument("--json", metavar="REPORT.json", help="write the full report (per image, uncertainties)")
    add_strict(p, "an image was skipped (unreadable, no pattern found) or rejected as an outlier view")
    add_execution_arguments(p)
    add_quiet(p)
    p.set_defaults(run=run)


def run(args) -> int:
    """Calibrate; exit 0 when a camera was written (skipped and rejected images are listed; with ``--strict``
    they make it 1), 2 when it could not be."""
    from indoorpose._io import output_group
    from indoorpose.calibration import CalibrationConfig, Pattern, parse_size
    from indoorpose.cli._common import check_outputs, expand_images

    if args.grid is None:
        raise ValueError("calibrate needs --grid COLSxROWS (the pattern's corners or circles per row x rows)")
    cols, rows = parse_size(args.grid)
    pattern = Pattern(args.pattern, cols, rows, args.square, args.marker, args.dictionary)
    config = CalibrationConfig(model=args.model, fix_aspect_ratio=args.fix_aspect,
                               fix_principal_point=args.fix_principal_point, zero_tangential=args.zero_tangential,
                               min_views=args.min_images, outlier_factor=args.outlier_factor)
    paths = expand_images(args.images)
    if not paths:
        raise ValueError("no images found in the given folders")
    cv_out = args.opencv_out or str(Path(args.out).with_suffix("")) + ".opencv.yaml"
    check_outputs({"--out": args.out, "--opencv-out": cv_out, "--ros-out": args.ros_out,
                   "--convergence": args.convergence, "--json": args.json}, inputs=paths)
    with output_group():  # the camera files, the plot and the report land together or not at all
        return _calibrate(args, pattern, config, paths, cv_out)


def _calibrate(args, pattern, config, paths, cv_out) -> int:
    from indoorpose._io import atomic_write_text
    from indoorpose.calibration import PatternView, calibrate_views, calibration_convergence
    from indoorpose.cli._common import Sized, executor_for, format_table, max_pixels, progress
    from indoorpose.pipeline.batch import map_images, pattern_detector

    cols, rows = pattern.cols, pattern.rows
    views: list = []
    skipped: list[tuple[str, str]] = []
    size = None
    executor = executor_for(args, "calibrate")
    with executor:  # the detection stage: chunks of photos on the workers, in input order
        found = map_images(pattern_detector, (pattern,), paths, executor, None, max_pixels(args), skipped)
        for path, this, det in progress(Sized(found, len(paths)), "calibrate", quiet=args.quiet):
            size = size or this
            if det is None:
                skipped.append((path, f"{args.pattern} {cols}x{rows} not found"))
                continue
            views.append(PatternView(path, det.image_points, det.object_points))
        if executor.summary.distributed and not args.quiet:
            print(f"calibrate: detection: {executor.summary.line()}", file=sys.stderr)
    for path, why in skipped:
        print(f"skipped {path}: {why}", file=sys.stderr)
    if size is None:
        raise ValueError("none of the images could be read")
    result = calibrate_views(views, size, config)
    rows_out = [[Path(v.name).name, v.n_points, f"{v.rms_px:.3f}", "used" if v.used else "rejected", v.reason]
                for v in result.views]
    rows_out += [[Path(p).name, 0, "-", "skipped", why] for p, why in skipped]
    print(format_table(["image", "points", "rms_px", "status", "reason"], rows_out))
    cam, s = result.camera, result.std
    print(f"\n{len(result.used)} of {len(paths)} images used ({len(result.rejected)} rejected, {len(skipped)} "
          f"skipped); "
          f"RMS reprojection error {result.rms_px:.3f} px")
    print(f"fx {cam.fx:.2f} +- {s['fx']:.2f}  fy {cam.fy:.2f} +- {s['fy']:.2f}  cx {cam.cx:.2f} +- {s['cx']:.2f}  "
          f"cy {cam.cy:.2f} +- {s['cy']:.2f} px  ({size[0]}x{size[1]})")
    print("distortion " + "  ".join(f"{k} {v:.5f} +- {s[k]:.5f}" for k, v in
                                    zip(("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"), cam.dist)))
    cam.save(args.out)
    cam.save(cv_out, format="opencv")
    written = [args.out, cv_out]
    if args.ros_out:
        cam.save(args.ros_out, format="ros", name=args.camera_name)
        written.append(args.ros_out)
    report = result.to_dict()
    report["skipped"] = [{"name": p, "reason": why} for p, why in skipped]
    report["pattern"] = {"kind": args.pattern, "cols": cols, "rows": rows, "square_m": args.square}
    if args.convergence:
        from indoorpose.calibration.plots import plot_convergence

        kept = [v for v, r in zip(views, result.views) if r.used]
        conv = calibration_convergence(kept, size, config)
        plot_convergence(args.convergence, conv)
        report["convergence"] = conv.to_dict()
        written.append(args.convergence)
        step = max(1, len(conv.counts) // 12)
        print("\nconvergence (first n images, in the order given):")
        print(format_table(["images", "fx", "fy", "cx", "cy"],
                           [[n, f"{a:.1f}", f"{b:.1f}", f"{c:.1f}", f"{d:.1f}"] for n, a, b, c, d in
                            list(zip(conv.counts, conv.fx, conv.fy, conv.cx, conv.cy))[::step]]))
        if conv.stable_from is None:
            print(f"fx, fy not yet within {100 * conv.tolerance:g} % of the final value: take more images from "
                  "varied angles")
        else:
            print(f"fx, fy within {100 * conv.tolerance:g} % of the final value from {conv.stable_from} images on")
    if args.json:
        atomic_write_text(args.json, json.dumps(report, indent=1))
        written.append(args.json)
    print("wrote " + ", ".join(written))
    return 1 if (args.strict and (skipped or result.rejected)) else 0
