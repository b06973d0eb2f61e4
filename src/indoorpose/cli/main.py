"""``indoorpose`` entry point: one parser module per subcommand."""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from indoorpose import __version__
from indoorpose.cli import (
    calibrate_parser,
    demo_parser,
    evaluate_parser,
    detect_parser,
    experiment_parser,
    fuse_parser,
    locate_parser,
    markers_parser,
    omniview_parser,
    plot_parser,
    retrieval_parser,
    robot_parser,
    simulate_parser,
    survey_parser,
    track_parser,
)

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every subcommand."""
    parser = argparse.ArgumentParser(
        prog="indoorpose",
        description="Where is the camera in the room? Marker detection, robust space resection, experiments.",
    )
    parser.add_argument("--version", action="version", version=f"indoorpose {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module in (locate_parser, detect_parser, markers_parser, demo_parser, experiment_parser, omniview_parser,
                   retrieval_parser, robot_parser, fuse_parser, calibrate_parser,
                   simulate_parser, track_parser, evaluate_parser, plot_parser,
                   survey_parser):
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (0 ok, 1 some images failed, 2 bad input)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except (ValueError, OSError) as exc:
        print(f"indoorpose {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
