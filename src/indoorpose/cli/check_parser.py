"""``indoorpose check``: one photo against the map and the camera file, and what to fix when it does not locate."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from indoorpose.cli._common import add_detector_arguments

__all__ = ["add_parser", "run"]

EPILOG = """exit status: 0 the photo locates and nothing looks wrong; 1 something to fix (each finding
says what); 2 bad input
"""


def add_parser(sub) -> None:
    """Register the subcommand."""
    p = sub.add_parser("check", help="why a photo does not locate: families, sizes, placeholders, normals, camera",
                       description="Check one photo against a site map and a camera file: which marker families "
                                   "and ids are in the photo and in the map, whether it locates, and the likely "
                                   "mistake with its fix (the map's family, the tags' printed size, markers left "
                                   "at a placeholder, a flipped normal, a marker turned on its wall, a camera "
                                   "file of another image size, mapped markers that should be seen).",
                       epilog=EPILOG)
    p.add_argument("photo", metavar="PHOTO")
    p.add_argument("--map", required=True, metavar="SITE.yaml", help="site map (YAML or CSV)")
    p.add_argument("--camera", required=True, metavar="CAMERA.yaml", help="camera file (ours or OpenCV's)")
    p.add_argument("--annotate", metavar="DIR", help="also draw the photo, as DIR/<photo name>.png (as locate "
                   "--annotate): the map's detections by use, the other families' (magenta), the map reprojected "
                   "with the pose found (cyan)")
    p.add_argument("--format", choices=["table", "json"], default="table",
                   help="table (default): the report as lines; json: one record")
    add_detector_arguments(p)
    p.set_defaults(run=run)


def run(args) -> int:
    """Check the photo; exit 1 when anything needs fixing."""
    from indoorpose._io.errors import FileFormatError
    from indoorpose._io.images import read_image
    from indoorpose.camera import Camera
    from indoorpose.cli._common import check_outputs, detector_config
    from indoorpose.localization.localize import LocateConfig
    from indoorpose.localization.photo_check import check_photo
    from indoorpose.sitemap import SiteMap

    site = SiteMap.load(args.map)
    camera = Camera.load(args.camera)
    drawn = None
    if args.annotate:
        drawn = Path(args.annotate) / f"{Path(args.photo).stem}.png"
        if Path(args.annotate).exists() and not Path(args.annotate).is_dir():
            raise FileFormatError(f"--annotate {args.annotate}: a file, not a folder")
        if Path(args.annotate).is_dir():
            check_outputs({"--annotate": str(drawn)}, [args.photo, args.map, args.camera])
    image, why = read_image(args.photo)
    if image is None:
        raise FileFormatError(why)
    report = check_photo(image, site, camera, Path(args.photo).name, LocateConfig(detector=detector_config(args)),
                         camera_name=args.camera, map_name=args.map)
    if drawn is not None:
        from indoorpose.outputs.annotate import AnnotatedPhotos

        colour, _ = read_image(args.photo, color=True)
        drawn.parent.mkdir(parents=True, exist_ok=True)
        AnnotatedPhotos.write_one(drawn, image if colour is None else colour, report.result, camera, site,
                                  report.other_detections)
    if args.format == "json":
        print(json.dumps(_record(report)))
    else:
        print("\n".join(_lines(report, args)))
    if drawn is not None:
        print(f"check: drawn in {drawn}", file=sys.stderr)
    return 0 if report.ok else 1


def _families(ids: dict[str, list[int]]) -> str:
    if not ids:
        return "none"
    return "; ".join(f"{fam} {_ranges(v)} ({len(v)})" for fam, v in ids.items())


def _ranges(ids: list[int]) -> str:
    """``0-43`` for consecutive ids, ``1, 4, 21`` otherwise (at most 12 shown)."""
    if len(ids) > 3 and ids == list(range(ids[0], ids[-1] + 1)):
        return f"{ids[0]}-{ids[-1]}"
    return ", ".join(str(i) for i in ids[:12]) + (f" and {len(ids) - 12} more" if len(ids) > 12 else "")


def _lines(report, args) -> list[str]:
    res = report.result
    w, h = report.image_size
    out = [f"{args.photo}: {w}x{h} px",
           f"  in the photo: {_families(report.found)}",
           f"  in the map:   {_families(report.mapped)}"]
    if res.ok:
        c = res.camera_center
        s0 = res.resection.sigma0 if res.resection is not None else float("nan")
        out.append(f"  locate: ok at ({c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f}) m, "
                   f"{sum(m.used for m in res.markers)} markers, sigma0 {s0:.2f} px")
    else:
        out.append(f"  locate: failed: {res.reason}")
    for f in report.findings:
        out.append(f"  {'ok' if f.kind == 'ok' else 'fix' if f.problem else 'note'} [{f.kind}]: {f.message}")
    return out


def _record(report) -> dict:
    return {"image": report.image, "image_size": list(report.image_size), "found": report.found,
            "mapped": report.mapped, "ok": report.ok, "locate": report.result.to_dict(),
            "findings": [{"kind": f.kind, "problem": f.problem, "message": f.message,
                          "markers": [[fam, i] for fam, i in f.markers]} for f in report.findings]}
