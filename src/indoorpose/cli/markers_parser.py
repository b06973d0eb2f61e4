"""``indoorpose markers coded``: the code book and printable coded targets."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from indoorpose.cli._common import float_in

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
    """Register the subcommand."""
    p = sub.add_parser("markers", help="printable markers: AprilTag/ArUco sheets, coded targets (seed 000) and their "
                                       "code book",
                       description="Marker design and printing.")
    msub = p.add_subparsers(dest="marker_kind", metavar="KIND")
    msub.required = True
    c = msub.add_parser("coded", help="circular coded targets (coded24)",
                        description="List the recommended code book, or write targets as PNG (and SVG, PDF sheet).")
    c.add_argument("ids", nargs="*", metavar="ID", help="target ids (integers) or 24-character 0/1 codes")
    c.add_argument("--list", action="store_true", help="print the recommended code book (its size and first codes)")
    c.add_argument("--all", action="store_true", help="with --list: every code, not the first 20")
    c.add_argument("--format", choices=["table", "json"], default="table", help="with --list")
    c.add_argument("--diameter", type=float_in(0, 10, low_open=True), metavar="M", help="outer (coding ring) diameter, "
                                                                                        "metres")
    c.add_argument("--px-per-m", type=float_in(0, 1e6, low_open=True), metavar="N", help="PNG resolution, pixels per "
                                                                                         "metre")
    c.add_argument("--out", metavar="DIR", help="output folder")
    c.add_argument("--sheet", action="store_true", help="also write SVG files and a print-ready PDF sheet")
    c.add_argument("--map-template", metavar="SITE.yaml", help="also write a site-map template for these targets")
    c.set_defaults(run=run)
    for kind, default in (("apriltag", "apriltag_36h11"), ("aruco", "aruco_6x6_250")):
        t = msub.add_parser(kind, help=f"print-ready {kind} sheet (PDF at true scale)",
                            description="A vector PDF at true scale: cut marks, id labels, a 100 mm scale bar to "
                                        "check the printer; optionally the site-map template for the printed ids.")
        t.add_argument("--family", default=default, help=f"marker family as in site maps (default {default})")
        t.add_argument("--ids", required=True, help="ids: 0-29 or 1,4,7-9")
        t.add_argument("--size", type=float_in(0, 10, low_open=True), required=True, metavar="M",
                       help="side of the black square, metres")
        t.add_argument("--paper", choices=["a4", "a3", "letter"], default="a4")
        t.add_argument("--out", required=True, metavar="SHEET.pdf")
        t.add_argument("--map-template", metavar="SITE.yaml", help="also write a site-map template for these ids")
        t.set_defaults(run=run_tags, kind=kind)


def _parse_id(text: str) -> int:
    from indoorpose.markers.coded_codes import N_SECTORS, id_from_code_string

    t = text.strip()
    if set(t) <= {"0", "1"} and (len(t) == N_SECTORS or (len(t) > 1 and t.startswith("0")) or len(t) > 8):
        return id_from_code_string(t)  # a 0/1 code; refused with its length unless 24 long
    try:
        v = int(t)
    except ValueError:
        raise ValueError(f"not an id or a 24-character code: {text!r}") from None
    if not 0 <= v < 1 << N_SECTORS:
        raise ValueError(f"coded24 id must be in [0, 16777215], got {v}")
    return v


def run_tags(args) -> int:
    """Write an AprilTag / ArUco sheet (and the site-map template)."""
    from indoorpose.cli._common import check_outputs
    from indoorpose.markers.sheets import family_id_count, parse_ids, write_map_template, write_tag_sheet

    check_outputs({"--out": args.out, "--map-template": args.map_template})

    fam = args.family.lower()
    if args.kind == "apriltag" and not fam.startswith("apriltag_"):
        raise ValueError(f"--family {args.family}: not an AprilTag family (apriltag_16h5, apriltag_25h9, "
                         "apriltag_36h10, apriltag_36h11); ArUco families go with 'markers aruco'")
    if args.kind == "aruco" and fam.startswith("apriltag_"):
        raise ValueError(f"--family {args.family}: an AprilTag family; use 'markers apriltag'")
    ids = parse_ids(args.ids, family_id_count(fam))
    pages = write_tag_sheet(args.out, fam, ids, args.size, args.paper)
    print(f"{args.out}: {len(ids)} {fam} markers, {args.size * 1000:g} mm, {pages} page{'s' if pages > 1 else ''} "
          f"{args.paper.upper()} - print at 100 % and check the 100 mm scale bar")
    if args.map_template:
        write_map_template(args.map_template, fam, ids, args.size)
        print(f"{args.map_template}: site-map template for ids {args.ids} (fill in the surveyed poses)")
    return 0


def run(args) -> int:
    """List the code book or write the targets."""
    from indoorpose.cli._common import format_table
    from indoorpose.markers.coded import check_target_size, write_png, write_sheet_pdf, write_svg
    from indoorpose.markers.coded_codes import CODEBOOK_DISTANCE, code_string, codebook, transitions

    book = codebook()
    if args.list:
        if args.format == "json":
            print(json.dumps([int(c) for c in book]))
        else:
            print(f"coded24 recommended code book: {len(book)} codes, minimum Hamming distance {CODEBOOK_DISTANCE} "
                  "(also against codes turned by up to two sectors), >= 4 transitions, runs <= 8 sectors")
            shown = book if args.all else book[:20]
            rows = [[int(c), code_string(int(c)), int(transitions(int(c)))] for c in shown]
            print(format_table(["id", "code (sector 0 first)", "transitions"], rows))
            if len(shown) < len(book):
                print(f"... and {len(book) - len(shown)} more (--all prints every code, --format json gives the ids)")
        return 0
    if not args.ids:
        raise ValueError("give target ids (or --list)")
    if args.diameter is None or args.px_per_m is None or args.out is None:
        raise ValueError("writing targets needs --diameter M, --px-per-m N and --out DIR")
    ids = [_parse_id(t) for t in args.ids]
    check_target_size(args.diameter, args.px_per_m)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    in_book = set(int(c) for c in book)
    for cid in ids:
        if cid not in in_book:
            print(f"warning: {cid} ({code_string(cid)}) is not in the recommended code book: "
                  "it is decoded only when read without error", file=sys.stderr)
        path = write_png(cid, args.diameter, args.px_per_m, out)
        print(path)
        if args.sheet:
            print(write_svg(cid, args.diameter, out))
    if args.sheet:
        pdf = out / "coded24_sheet.pdf"
        pages = write_sheet_pdf(ids, args.diameter, pdf)
        print(f"{pdf} ({pages} page{'s' if pages > 1 else ''}, A4, print at 100 %)")
    if args.map_template:
        from indoorpose.markers.sheets import write_map_template

        write_map_template(args.map_template, "coded24", ids, args.diameter)
        print(f"{args.map_template}: site-map template for {len(ids)} coded targets (fill in the surveyed poses)")
    return 0
