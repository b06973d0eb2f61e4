"""Helpers shared by the subcommands: image lists, progress bars, table formatting."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Iterable, Iterator, Sequence, TypeVar

from indoorpose.localize import IMAGE_SUFFIXES

__all__ = ["expand_images", "read_images", "progress", "format_table", "add_detector_arguments", "detector_config"]

T = TypeVar("T")


def expand_images(paths: Sequence[str]) -> list[str]:
    """Expand folders into their image files (sorted); other paths are kept as given.

    A path that does not exist is kept, so that it is reported as a failed line.
    """
    out: list[str] = []
    for p in paths:
        path = Path(p)
        if path.is_dir():
            files = sorted(str(f) for f in path.iterdir() if f.is_file() and f.suffix.lower() in IMAGE_SUFFIXES)
            out.extend(files)
        else:
            out.append(p)
    return out


def read_images(paths: Sequence[str], desc: str, skipped: list[tuple[str, str]],
                size: tuple[int, int] | None = None) -> Iterator[tuple[str, "object"]]:
    """Yield ``(path, grey image)`` for the readable images of one size, with a progress bar.

    Unreadable images, and images of another size than ``size`` (or, without it, than the first readable
    image), are appended to ``skipped`` as ``(path, reason)`` and not yielded.
    """
    from indoorpose.localize import read_image

    whose = "the first was" if size is None else "the camera is calibrated for"
    for path in progress(paths, desc):
        img, err = read_image(path)
        if img is None:
            skipped.append((path, err.removeprefix(f"{path}: ")))
            continue
        this = (img.shape[1], img.shape[0])
        if size is None:
            size = this
        elif this != size:
            skipped.append((path, f"image is {this[0]}x{this[1]}, {whose} {size[0]}x{size[1]}"))
            continue
        yield path, img


def progress(items: Sequence[T], desc: str, min_items: int = 4) -> Iterator[T]:
    """A tqdm progress bar on stderr for more than a few items (silent otherwise)."""
    if len(items) < min_items:
        return iter(items)
    from tqdm import tqdm

    return iter(tqdm(items, desc=desc, file=sys.stderr, unit="img", leave=False, dynamic_ncols=True))


def format_table(headers: Sequence[str], rows: Iterable[Sequence[object]]) -> str:
    """Plain-text table with right-aligned columns."""
    rows = [[str(c) for c in r] for r in rows]
    widths = [len(h) for h in headers]
    for r in rows:
        widths = [max(w, len(c)) for w, c in zip(widths, r)]
    line = "  ".join(h.rjust(w) for h, w in zip(headers, widths))
    sep = "  ".join("-" * w for w in widths)
    body = ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in rows]
    return "\n".join([line, sep, *body])


def add_detector_arguments(p) -> None:
    """The detector options shared by ``detect``, ``locate`` and ``track``."""
    p.add_argument("--detector", choices=["auto", "opencv", "apriltag3"], default="auto",
                   help="auto = AprilTag 3 for AprilTag families, OpenCV ArUco otherwise (default)")
    p.add_argument("--corner-refinement", choices=["edge", "subpix", "none"], default="edge",
                   help="corners of square markers: lines fitted to the edges (default), cv2.cornerSubPix, or "
                        "the detector's own")
    p.add_argument("--quad-decimate", type=float, default=1.0,
                   help="AprilTag 3 decimation: 1 = full resolution (default), 2 = faster, misses small tags")
    p.add_argument("--min-white-black-diff", type=int, metavar="GREY",
                   help="AprilTag 3: neighbourhoods spanning fewer grey levels are not searched (default: set per "
                        "image from its contrast and noise; 5 = the library's own, slow on noisy images)")
    p.add_argument("--refine-edges", action="store_true",
                   help="AprilTag 3's own edge refinement before decoding (off by default: fewer tags found on "
                        "real photos)")


def detector_config(args):
    """Build a DetectorConfig from parsed arguments (validated there)."""
    from indoorpose.markers.apriltag import DetectorConfig

    return DetectorConfig(backend=args.detector, corner_refinement=args.corner_refinement,
                          quad_decimate=args.quad_decimate, min_white_black_diff=args.min_white_black_diff,
                          refine_edges=args.refine_edges)
