"""``indoorpose locate``: one camera pose per image."""

from __future__ import annotations

import csv
import json
import sys

from indoorpose.cli._common import add_detector_arguments, detector_config, expand_images, format_table, progress

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
    """Register the subcommand."""
    p = sub.add_parser("locate", help="camera position per image from a site map and a calibrated camera",
                       description="Detect the map's markers and resect the camera; one result per image.")
    p.add_argument("images", nargs="+", metavar="IMAGE_OR_DIR")
    p.add_argument("--map", required=True, metavar="SITE.yaml", help="site map (YAML or CSV)")
    p.add_argument("--camera", required=True, metavar="CAMERA.yaml", help="camera file (ours or OpenCV's)")
    p.add_argument("--weighting", choices=["tukey", "unit"], default="tukey")
    p.add_argument("--tukey-c", type=float, default=8.0, help="Tukey regression factor c (seed 000: 8)")
    p.add_argument("--observations", choices=["corners", "center"], default="corners",
                   help="marker corners (default) or centres only")
    p.add_argument("--format", choices=["table", "json", "csv"], default="table")
    add_detector_arguments(p)
    p.set_defaults(run=run)


def run(args) -> int:
    """Localize every image; exit 1 if any image failed."""
    from indoorpose.camera import Camera
    from indoorpose.localize import LocateConfig, Localizer
    from indoorpose.sitemap import SiteMap

    site = SiteMap.load(args.map)
    camera = Camera.load(args.camera)
    if not args.tukey_c > 0:
        raise ValueError(f"--tukey-c must be positive, got {args.tukey_c}")
    config = LocateConfig(weighting=args.weighting, tukey_c=args.tukey_c, observations=args.observations,
                          detector=detector_config(args))
    localizer = Localizer(site, camera, config)
    paths = expand_images(args.images)
    if not paths:
        raise ValueError("no images found in the given folders")
    writer = None
    if args.format == "csv":
        writer = csv.writer(sys.stdout, lineterminator="\n")
        writer.writerow(["image", "status", "reason", "x_m", "y_m", "z_m", "std_x_m", "std_y_m", "std_z_m",
                         "phi_rad", "omega_rad", "kappa_rad", "sigma0_px", "n_points", "n_markers_used", "warnings"])
    rows = []
    n_failed = 0
    for path in progress(paths, "locate"):
        res = localizer.locate_file(path)
        n_failed += not res.ok
        if args.format == "json":
            print(json.dumps(res.to_dict()), flush=True)
        elif args.format == "csv":
            d = res.to_dict()
            c = d["camera_center"] or [""] * 3
            s = d["camera_center_std_m"] or [""] * 3
            a = d["angles_phi_omega_kappa"] or [""] * 3
            used = sum(1 for m in res.markers if m.used)
            writer.writerow([path, res.status, res.reason, *c, *s, *a, d["sigma0_px"] or "", res.n_points, used,
                             "; ".join(d["warnings"])])
        else:
            rows.append(_table_row(path, res))
    if args.format == "table":
        print(format_table(["image", "status", "x_m", "y_m", "z_m", "std_xyz_cm", "sigma0_px", "markers",
                            "rejected", "reason"], rows))
    return 1 if n_failed else 0


def _table_row(path, res):
    if not res.ok:
        return [path, "failed", "-", "-", "-", "-", "-", sum(m.used for m in res.markers), "-", res.reason]
    c = res.resection.camera_center
    s = res.resection.position_std_m * 100
    used = [m for m in res.markers if m.used]
    rejected = [str(m.id) for m in used if m.weight == 0.0]
    return [path, "ok", f"{c[0]:.3f}", f"{c[1]:.3f}", f"{c[2]:.3f}", "/".join(f"{v:.1f}" for v in s),
            f"{res.resection.sigma0:.2f}", len(used), ",".join(rejected) or "-",
            "; ".join(f"warning: {w}" for w in res.resection.warnings)]
