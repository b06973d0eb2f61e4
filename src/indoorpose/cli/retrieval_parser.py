"""``indoorpose retrieval index | query``: seed 004 [Yan2024]'s GIRC image pre-retrieval."""

from __future__ import annotations

import json
import sys
from typing import Any

from indoorpose.cli._common import (
    add_deprecated_alias,
    add_execution_arguments,
    add_quiet,
    add_strict,
    expand_images,
    format_table,
    int_in,
    progress,
)

__all__ = ["add_parser", "run_index", "run_query"]


def add_parser(sub) -> None:
    """Register the subcommand and its two actions."""
    p = sub.add_parser("retrieval", help="image pre-retrieval with compatible rough sets (seed 004)",
                       description="Index reference images (with the poses they were taken at) and query them.")
    act = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    ix = act.add_parser("index", help="images (+ poses) -> GIRC database")
    ix.add_argument("images", nargs="+", metavar="IMAGE_OR_DIR")
    ix.add_argument("--poses", metavar="POSES.csv", help="x,y,phi[,stamp] per image, in the images' order")
    ix.add_argument("--out", required=True, metavar="DB.npz",
                    help="database: DB.npz (masks, thresholds, poses) and DB.npz.json beside it (settings, image "
                         "names); query reads both")
    ix.add_argument("--threshold", choices=("rough-entropy", "min-error", "otsu"), default="rough-entropy")
    ix.add_argument("--smoothing", choices=("gaussian", "median", "none"), default="gaussian")
    ix.add_argument("--granule", type=int_in(1, 256), default=4, help="k of the rough-entropy granules (pixels)")
    ix.add_argument("--mask-granule", type=int_in(1, 256), default=8, help="granule of the stored masks (pixels)")
    add_strict(ix, "an image was skipped (unreadable, or of another size than the first)")
    add_execution_arguments(ix)
    add_quiet(ix)
    ix.set_defaults(run=run_index)
    q = act.add_parser("query", help="rank the database by similarity to an image")
    q.add_argument("image", metavar="IMAGE")
    q.add_argument("--db", required=True, metavar="DB.npz")
    q.add_argument("-k", type=int_in(1, 100_000), default=5, help="answers (default 5)")
    q.add_argument("--circular", action="store_true", help="panoramas: best circular column shift")
    q.add_argument("--format", choices=["table", "json"], default="table", help="what to print (default table)")
    add_deprecated_alias(q, "--json", "--format json", "format", const="json",
                         why="--json names a report file in other commands")
    q.set_defaults(run=run_query)


def _read_grey(path: str):
    from indoorpose._io.images import read_image

    img, err = read_image(path)
    if img is None:
        raise ValueError(err)
    return img


def run_index(args) -> int:
    """Describe every readable image of one size and write the database."""
    from indoorpose._io.images import MAX_PIXELS
    from indoorpose.cli._common import Sized, check_outputs, executor_for
    from indoorpose.pipeline.batch import image_describer, map_images
    from indoorpose.readers.tours import read_odometry_csv
    from indoorpose.retrieval.girc import GircConfig, GircIndex, ObjectMasks

    check_outputs({"--out": args.out, "sidecar": args.out + ".json"}, inputs=[args.poses, *args.images])

    cfg = GircConfig(threshold=args.threshold, smoothing=args.smoothing, granule=args.granule,
                     mask_granule=args.mask_granule)
    paths = expand_images(args.images)
    poses = None
    if args.poses:
        poses, _ = read_odometry_csv(args.poses)
        if len(poses) != len(paths):
            raise ValueError(f"{len(paths)} images but {len(poses)} pose rows in {args.poses}")
    objects: list[ObjectMasks] = []
    names: list[str] = []
    keep: list[int] = []
    problems: list[str] = []
    shape: tuple[int, int] = (0, 0)
    index = {p: i for i, p in enumerate(paths)}
    skipped: list[tuple[str, str]] = []
    executor = executor_for(args, "indoorpose retrieval index")
    with executor:  # each image's rough-set object: chunks of images on the workers, in input order
        found = map_images(image_describer, (cfg,), paths, executor, None, MAX_PIXELS, skipped)
        for p, size, o in progress(Sized(found, len(paths)), "index", quiet=args.quiet):
            shape = shape if objects else (size[1], size[0])
            if o.threshold is None:
                problems.append(f"{p}: {o.reason}; indexed with an empty object (similar to nothing)")
            objects.append(o)
            names.append(p)
            keep.append(index[p])
        if executor.summary.distributed and not args.quiet:
            print(f"indoorpose retrieval index: {executor.summary.line()}", file=sys.stderr)
    problems = [f"{p}: {why}; skipped" + (" (one database holds images of one size)" if why.startswith("image is")
                                          else "") for p, why in skipped] + problems
    for msg in problems:
        print(f"indoorpose retrieval index: {msg}", file=sys.stderr)
    if not objects:
        raise ValueError("no readable images to index")
    db = GircIndex(objects, names, None if poses is None else poses[keep], cfg)
    db.save(args.out)
    print(f"{args.out}: {len(db)} images of {shape[1]} x {shape[0]} ({cfg.threshold}, {cfg.smoothing}, "
          f"{db.grid[0]} x {db.grid[1]} mask granules)" + (f"; {len(problems)} problem(s) above" if problems else ""))
    print(f"wrote {args.out} and {args.out}.json (settings and image names)")
    any_skipped = any("skipped" in m for m in problems)
    return 1 if (any_skipped and args.strict) else 0  # skipped images are listed; --strict makes them a failure


def run_query(args) -> int:
    """Print the k most similar database images."""
    from indoorpose.retrieval.girc import GircIndex

    db = GircIndex.load(args.db)
    img = _read_grey(args.image)
    if img.shape != db.image_shape:
        raise ValueError(f"{args.image}: image {img.shape[1]} x {img.shape[0]} differs from the database's "
                         f"{db.image_shape[1]} x {db.image_shape[0]}")
    r = db.query(img, args.k, circular=args.circular)
    answers = []
    for rank, (i, name, sim, sh) in enumerate(zip(r.index, r.names, r.similarity, r.shift), 1):
        a: dict[str, Any] = {"rank": rank, "id": int(i), "image": name, "similarity": round(float(sim), 6)}
        if args.circular:
            a["shift_columns"] = int(sh)
        if r.poses is not None:
            a["pose"] = [round(float(v), 6) for v in r.poses[rank - 1]]
        answers.append(a)
    if args.format == "json":
        print(json.dumps({"query": args.image, "database": args.db, "answers": answers}, indent=1))
        return 0
    head = ["rank", "id", "similarity", "image"] + (["x", "y", "phi"] if r.poses is not None else [])
    rows = [[a["rank"], a["id"], f"{a['similarity']:.4f}", a["image"]] +
            ([f"{v:.3f}" for v in a["pose"][:3]] if "pose" in a else []) for a in answers]
    print(format_table(head, rows))
    return 0
