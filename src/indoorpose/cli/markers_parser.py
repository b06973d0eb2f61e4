"""``indoorpose markers coded``: the code book and printable coded targets."""

from __future__ import annotations

import json
import sys
from pathlib import Path

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
    """Register the subcommand."""
    p = sub.add_parser("markers", help="printable markers: coded targets (seed 000) and their code book",
                       description="Marker design and printing.")
    msub = p.add_subparsers(dest="marker_kind", metavar="KIND")
    msub.required = True
    c = msub.add_parser("coded", help="circular coded targets (coded24)",
                        description="List the recommended code book, or write targets as PNG (and SVG, PDF sheet).")
    c.add_argument("ids", nargs="*", metavar="ID", help="target ids (integers) or 24-character 0/1 codes")
    c.add_argument("--list", action="store_true", help="print the recommended code book")
    c.add_argument("--format", choices=["table", "json"], default="table", help="with --list")
    c.add_argument("--diameter", type=float, metavar="M", help="outer (coding ring) diameter, metres")
    c.add_argument("--px-per-m", type=float, metavar="N", help="PNG resolution, pixels per metre")
    c.add_argument("--out", metavar="DIR", help="output folder")
    c.add_argument("--sheet", action="store_true", help="also write SVG files and a print-ready PDF sheet")
    c.set_defaults(run=run)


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


def run(args) -> int:
    """List the code book or write the targets."""
    from indoorpose.cli._common import format_table
    from indoorpose.markers.coded import write_png, write_sheet_pdf, write_svg
    from indoorpose.markers.coded_codes import CODEBOOK_DISTANCE, code_string, codebook, transitions

    book = codebook()
    if args.list:
        if args.format == "json":
            print(json.dumps([int(c) for c in book]))
        else:
            print(f"coded24 recommended code book: {len(book)} codes, minimum Hamming distance {CODEBOOK_DISTANCE} "
                  "(also against codes turned by one sector), >= 4 transitions, runs <= 8 sectors")
            rows = [[int(c), code_string(int(c)), int(transitions(int(c)))] for c in book]
            print(format_table(["id", "code (sector 0 first)", "transitions"], rows))
        return 0
    if not args.ids:
        raise ValueError("give target ids (or --list)")
    if args.diameter is None or args.px_per_m is None or args.out is None:
        raise ValueError("writing targets needs --diameter M, --px-per-m N and --out DIR")
    ids = [_parse_id(t) for t in args.ids]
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
    return 0
