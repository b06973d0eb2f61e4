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


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so that every ``finally`` runs (outputs are left whole)."""


def _on_sigterm(signum, frame) -> None:
    raise Terminated()


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status.

    0 ok; 1 some inputs failed (images not located, frames failed); 2 bad input (the message names
    the file and field); 3 an internal error (a bug: the traceback is printed); 130 interrupted
    (Ctrl-C), 143 terminated (SIGTERM).
    """
    import signal
    import threading

    parser = build_parser()
    args = parser.parse_args(argv)
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        return int(args.run(args) or 0)
    except (ValueError, OSError) as exc:
        print(f"indoorpose {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except Terminated:
        print("terminated", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception:
        import traceback

        traceback.print_exc(file=sys.stderr)
        print(f"indoorpose {args.command}: internal error (a bug; please report it with the traceback above)",
              file=sys.stderr)
        return 3
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
