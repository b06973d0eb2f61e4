"""``indoorpose locate``: one camera pose per image."""

from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

from indoorpose.cli._common import (
    Sized,
    StreamTable,
    add_detector_arguments,
    add_execution_arguments,
    add_quiet,
    detector_config,
    executor_for,
    expand_images,
    float_in,
    max_pixels,
    progress,
    single_image_threads,
)
from indoorpose.geometry import Hemisphere
from indoorpose.vocabulary import LOCATE_METHODS, TUKEY_C

__all__ = ["add_parser", "run", "add_solver_arguments", "locate_config"]


def add_parser(sub) -> None:
    """Register the subcommand."""
    p = sub.add_parser("locate", help="camera position per image from a site map and a calibrated camera",
                       description="Detect the map's markers and locate the camera; one result per image "
                                   "(with --rig: per set of synchronized images, one per rig camera).")
    p.add_argument("images", nargs="+", metavar="IMAGE_OR_DIR")
    p.add_argument("--map", required=True, metavar="SITE.yaml", help="site map (YAML or CSV)")
    cam = p.add_mutually_exclusive_group(required=True)
    cam.add_argument("--camera", metavar="CAMERA.yaml", help="camera file (ours or OpenCV's)")
    cam.add_argument("--rig", metavar="RIG.yaml",
                     help="camera rig file; IMAGES are then one folder per rig camera (in rig order, the i-th "
                          "images form frame i) or image files in groups of one per camera")
    p.add_argument("--rig-average", action="store_true", help="with --rig and --method resection: the seed's "
                   "average of the cameras resected one by one instead of the joint resection")
    add_solver_arguments(p)
    p.add_argument("--format", choices=["table", "json", "csv"], default="table")
    p.add_argument("--annotate", metavar="DIR", help="also write each photo drawn with what was found, as DIR/<photo "
                   "name>.png: detections by their use (used green, down-weighted orange, rejected red, not in the "
                   "map grey), the map's markers reprojected with the pose (cyan), the status; not with --rig")
    add_execution_arguments(p)
    add_quiet(p)
    p.set_defaults(run=run)


def add_solver_arguments(p) -> None:
    """The pose-solver options shared by ``locate`` and ``track``."""
    p.add_argument("--method", choices=LOCATE_METHODS, default="resection",
                   help="resection (collinearity, default); or from each marker's pose in the camera frame: "
                        "ls (3D-3D fit), srls, mds or mds-smacof (distances only, seed 002; mds-smacof: classical "
                        "MDS refined by stress minimisation). With --rig, resection is the joint rig resection")
    p.add_argument("--ls-model", choices=["rigid", "affine12"], default="rigid",
                   help="ls: rigid fit (default) or the seed's 12-parameter LS (fails for coplanar markers)")
    p.add_argument("--srls-weights", choices=["none", "model"], default="none",
                   help="srls: unweighted (the seed) or inverse range variances from the range-noise model")
    p.add_argument("--known-height", type=float_in(-1e4, 1e4), metavar="Z_M",
                   help="srls/mds: the camera (rig) height in metres when known; solves in 2D")
    p.add_argument("--weighting", choices=["tukey", "unit"], default="tukey")
    p.add_argument("--tukey-c", type=float_in(0, 1e6, low_open=True), default=TUKEY_C,
                   help=f"Tukey regression factor c (seed 000: {TUKEY_C:g})")
    p.add_argument("--observations", choices=["corners", "center"], default="corners",
                   help="marker corners (default) or centres only")
    p.add_argument("--max-sigma0", type=float_in(0, math.inf, low_open=True), metavar="PX",
                   help="resection: a pose whose sigma0 (px) is larger fails as 'markers disagree' (default 3; with "
                        "Tukey weighting one disagreeing marker is rejected first); inf: no check (a method as "
                        "printed, e.g. --weighting unit to compare with Tukey)")
    add_detector_arguments(p)


def locate_config(args):
    """A :class:`LocateConfig` from the parsed solver options (validated)."""
    from indoorpose.localization.localize import LocateConfig

    extra = {} if args.max_sigma0 is None else {"max_sigma0_px": args.max_sigma0}
    if extra and args.method != "resection":
        raise ValueError(f"--max-sigma0 checks a resection's sigma0; --method {args.method} has none")
    return LocateConfig(observations=args.observations, detector=detector_config(args),
                        resection=resection_config(args), method=args.method, ls_model=args.ls_model,
                        srls_weights=args.srls_weights, known_height_m=args.known_height, **extra)


def rig_locate_config(args):
    """A :class:`RigLocateConfig` from the parsed solver options (``--rig-average`` is the averaged resection)."""
    from indoorpose.localization.rig import RigLocateConfig

    if args.rig_average and args.method != "resection":
        raise ValueError("--rig-average goes with --method resection")
    if args.max_sigma0 is not None:
        raise ValueError("--max-sigma0 is not applied to a rig's joint resection")
    return RigLocateConfig(method="average" if args.rig_average else args.method, observations=args.observations,
                           resection=resection_config(args), ls_model=args.ls_model,
                           srls_weights=args.srls_weights, known_height_m=args.known_height,
                           detector=detector_config(args))


def resection_config(args):
    """The :class:`ResectionConfig` of ``--weighting`` and ``--tukey-c`` (bounded by their parsers)."""
    from indoorpose.solvers.resection import ResectionConfig

    return ResectionConfig(weighting=args.weighting, tukey_c=args.tukey_c)


def run(args) -> int:
    """Localize every image (or rig frame); exit 1 if any failed."""
    from indoorpose.camera import Camera
    from indoorpose.localization.localize import Localizer
    from indoorpose.sitemap import SiteMap

    site = SiteMap.load(args.map)
    config = locate_config(args)
    if args.rig:
        if args.annotate:
            raise ValueError("--annotate draws single-camera photos; with --rig it is not available")
        return _run_rig(args, site)
    if args.rig_average:
        raise ValueError("--rig-average needs --rig")
    camera = Camera.load(args.camera)
    Localizer(site, camera, config)  # refuses a bad setting before any work
    paths = expand_images(args.images)
    if not paths:
        raise ValueError("no images found in the given folders")
    annotated = None
    if args.annotate:
        from indoorpose._io.errors import FileFormatError
        from indoorpose.cli._common import check_outputs
        from indoorpose.outputs.annotate import AnnotatedPhotos

        folder = Path(args.annotate)
        if folder.exists() and not folder.is_dir():
            raise FileFormatError(f"--annotate {folder}: a file, not a folder")
        if folder.is_dir():  # not an input folder, writable (a new folder is neither an input nor taken)
            check_outputs({"--annotate": str(folder / f"{Path(paths[0]).stem}.png")},  # the first photo drawn
                          [*args.images, args.map, args.camera])
        try:
            annotated = AnnotatedPhotos(folder, camera, site)
        except OSError as exc:
            raise FileFormatError(f"--annotate {folder}: cannot make the folder ({exc.strerror})") from exc
    single_image_threads(paths)
    writer = _csv_writer() if args.format == "csv" else None
    from indoorpose.pipeline.batch import locate_images

    table = None
    if args.format == "table":
        table = StreamTable(["image", "status", "x_m", "y_m", "z_m", "std_xyz_cm", "sigma0_px", "markers",
                             "rejected", "reason"], [min(60, max(len(p) for p in paths)), 6, 6, 6, 6, 11, 9, 7, 8, 0])
    n_failed = n_hinted = 0
    hemisphere = Hemisphere()
    executor = executor_for(args, "locate")
    # in chunks on the workers (in this process: the next images read on a second thread), in input order
    results = locate_images(site, camera, config, paths, executor, max_pixels(args))
    with executor:
        for k, res in enumerate(progress(Sized(results, len(paths)), "locate", quiet=args.quiet)):
            path = paths[k]
            if hasattr(res, "error"):  # a chunk that broke (a task failure): each of its images failed
                from indoorpose.localization.localize import LocateResult

                res = LocateResult(image=path, status="failed", reason=res.error)
            n_failed += not res.ok
            _emit(args, res, path, writer, table, hemisphere)
            if annotated is not None:
                annotated.write(path, res)
            if not res.ok and n_hinted < MAX_HINTS:
                n_hinted += _hint(path, res, site, camera, config, args)
        if len(paths) > 1 and not args.quiet:
            print(f"locate: {len(paths)} images, {len(paths) - n_failed} located, {n_failed} failed", file=sys.stderr)
        if executor.summary.distributed and not args.quiet:
            print(f"locate: {executor.summary.line()}", file=sys.stderr)
    if table is not None:
        table.close()
    if annotated is not None and not args.quiet:
        print(f"locate: {len(annotated.written)} annotated photo(s) in {args.annotate}", file=sys.stderr)
    return 1 if n_failed else 0


#: failed photos per run that get a hint (each costs ``indoorpose check``'s search, 0.2-1.5 s)
MAX_HINTS = 3


def _hint(path: str, res, site, camera, config, args) -> int:
    """For a photo that failed: ``indoorpose check``'s findings on stderr, each with its fix (1 when any was
    printed)."""
    from indoorpose._io.images import read_image
    from indoorpose.localization.photo_check import check_photo

    if res.reason.endswith("no such file") or "not a readable image" in res.reason:
        return 0
    image, _ = read_image(path)
    if image is None:
        return 0
    found = [f for f in check_photo(image, site, camera, Path(path).name, config, camera_name=args.camera,
                                    map_name=args.map).findings if f.problem and f.kind != "image-size"]
    for f in found:
        print(f"locate: hint ({Path(path).name}): {f.message}", file=sys.stderr)
    return int(bool(found))


#: the columns of ``locate --format csv`` (one row per image or rig frame)
CSV_COLUMNS = ["image", "status", "reason", "method", "x_m", "y_m", "z_m", "std_x_m", "std_y_m", "std_z_m",
               "qx", "qy", "qz", "qw", "yaw_rad", "phi_rad", "omega_rad", "kappa_rad", "sigma0_px", "n_points",
               "n_markers_used", "warnings"]


def _csv_writer():
    writer = csv.writer(sys.stdout, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    return writer


def _csv_row(record: dict, n_markers_used: int) -> list:
    """One CSV row of a locate record (empty cells where the record has null); a rig frame's unreadable images are
    named with the warnings."""
    def cells(values, n):
        return [("" if v is None else v) for v in values] if values is not None else [""] * n

    return [record["image"], record["status"], record["reason"], record["method"],
            *cells(record["camera_center"], 3), *cells(record["camera_center_std_m"], 3),
            *cells(record["quaternion_xyzw"], 4), "" if record["planar_x_y_yaw"] is None else
            cells(record["planar_x_y_yaw"], 3)[2], *cells(record["angles_phi_omega_kappa"], 3),
            "" if record["sigma0_px"] is None else record["sigma0_px"], record["n_points"], n_markers_used,
            "; ".join([*record["warnings"], *record.get("unreadable", [])])]


def _emit(args, res, path: str, writer, table, hemisphere) -> None:
    """Print one result in the chosen format (quaternions kept in the hemisphere of the previous image's)."""
    if args.format == "json":
        print(json.dumps(_followed(res.to_dict(), hemisphere)), flush=True)
    elif args.format == "csv":
        writer.writerow(_csv_row(_followed(res.to_dict(), hemisphere), sum(1 for m in res.markers if m.used)))
        sys.stdout.flush()
    else:
        table.row(_table_row(path, res))


def _followed(record: dict, hemisphere) -> dict:
    """The record with its quaternion in the hemisphere of the stream's last one (``q`` and ``-q`` are the same
    rotation: a stream of photos along a path then has no sign flips in its components)."""
    if record["quaternion_xyzw"] is not None:
        record["quaternion_xyzw"] = [round(float(v), 9) for v in hemisphere.follow(record["quaternion_xyzw"])]
    return record


def _frames(images: list[str], n_cams: int) -> list[list[str]]:
    """Group rig images into frames: n folders (one per camera) or a flat list in groups of n."""
    from pathlib import Path

    if len(images) == n_cams and all(Path(p).is_dir() for p in images):
        lists = [expand_images([p]) for p in images]
        counts = [len(x) for x in lists]
        if len(set(counts)) != 1:
            raise ValueError("rig folders hold different numbers of images: "
                             + ", ".join(f"{p}: {c}" for p, c in zip(images, counts)))
        return [list(f) for f in zip(*lists)]
    paths = expand_images(images)
    if len(paths) % n_cams:
        raise ValueError(f"{len(paths)} images do not form frames of {n_cams} (one image per rig camera, in rig order)")
    return [paths[i:i + n_cams] for i in range(0, len(paths), n_cams)]


def _run_rig(args, site) -> int:
    from indoorpose.localization.rig import CameraRig, RigLocalizer, RigLocateResult
    from indoorpose.pipeline.batch import locate_rig_frames

    rig = CameraRig.load(args.rig)
    config = rig_locate_config(args)
    RigLocalizer(site, rig, config)  # refuses a bad setting before any work
    frames = _frames(args.images, len(rig))
    if not frames:
        raise ValueError("no images found in the given folders")
    writer = _csv_writer() if args.format == "csv" else None
    table = None
    if args.format == "table":
        table = StreamTable(["frame", "status", "x_m", "y_m", "z_m", "std_xyz_cm", "markers/cam", "notes"],
                            [len(str(len(frames))), 6, 8, 8, 8, 14, 3 * len(rig), 0])
    n_failed = 0
    hemisphere = Hemisphere()
    executor = executor_for(args, "locate")
    results = locate_rig_frames(site, rig, config, frames, executor, max_pixels(args))
    with executor:
        for i, res in enumerate(progress(Sized(results, len(frames)), "locate", quiet=args.quiet)):
            frame = frames[i]
            if hasattr(res, "error"):  # a chunk that broke (a task failure): each of its frames failed
                res = RigLocateResult(status="failed", reason=res.error, method=config.method,
                                      n_markers=[0] * len(rig))
            n_failed += not res.ok
            if table is not None:
                table.row(_rig_table_row(i, res))
                continue
            record = _followed({"frame": i, "images": frame, **res.to_dict(image="; ".join(frame))}, hemisphere)
            if writer is None:  # --format json
                print(json.dumps(record), flush=True)
            else:
                writer.writerow(_csv_row(record, record["n_points"]))
                sys.stdout.flush()
    if executor.summary.distributed and not args.quiet:
        print(f"locate: {executor.summary.line()}", file=sys.stderr)
    if table is not None:
        table.close()
    return 1 if n_failed else 0


def _rig_table_row(i: int, res) -> list:
    s = res.position_std_m * 100
    xyz = [f"{v:.3f}" for v in res.rig_center] if res.ok else ["-"] * 3
    return [i, res.status, *xyz, "/".join(f"{v:.2f}" for v in s) if res.ok and np.all(np.isfinite(s)) else "-",
            "/".join(str(n) for n in res.n_markers), "; ".join([res.reason, *res.unreadable,
                                                                *res.warnings]).strip("; ")]


def _table_row(path, res):
    if not res.ok:
        return [path, "failed", "-", "-", "-", "-", "-", sum(m.used for m in res.markers), "-", res.reason]
    c = res.camera_center
    s = res.position_std_m * 100
    used = [m for m in res.markers if m.used]
    rejected = [str(m.id) for m in used if m.weight == 0.0]
    sigma0 = f"{res.resection.sigma0:.2f}" if res.resection is not None else "-"
    std = "/".join(f"{v:.1f}" for v in s) if np.all(np.isfinite(s)) else "-"
    return [path, "ok", f"{c[0]:.3f}", f"{c[1]:.3f}", f"{c[2]:.3f}", std, sigma0, len(used), ",".join(rejected) or "-",
            "; ".join(f"warning: {w}" for w in res.warnings)]
