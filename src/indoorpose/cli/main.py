"""``indoorpose`` entry point: one parser module per subcommand."""

from __future__ import annotations

import argparse
import sys
from importlib import import_module
from typing import Sequence

__all__ = ["build_parser", "main", "EXIT_STATUSES"]

#: the exit statuses of every command (shown by ``indoorpose --help``)
EXIT_STATUSES = """exit statuses (every command):
  0    done; inputs that could not be used (an unreadable image, a frame without a pose) are listed
  1    some asked-for results are missing (or, with --strict, some inputs were skipped)
  2    bad input or usage: the message names the file, line, field or option
  3    internal error: a bug; the traceback is printed (please report it)
  130  interrupted (Ctrl-C); 143 terminated (SIGTERM): outputs are left as they were
  141  the reader of standard output went away (a closed pipe, as `| head`): nothing more is printed
"""


class _Version(argparse.Action):
    """``--version``: the package's version, read only when asked for."""

    def __init__(self, option_strings, dest, **kwargs) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, help="show the version and exit")

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        import indoorpose

        print(f"indoorpose {indoorpose.__version__}")
        parser.exit()


#: each command and the module that parses it, in the order ``--help`` lists them
_COMMANDS = {
    "locate": "locate_parser", "check": "check_parser", "detect": "detect_parser", "markers": "markers_parser",
    "demo": "demo_parser", "experiment": "experiment_parser", "omniview": "omniview_parser",
    "retrieval": "retrieval_parser", "odometry": "robot_parser", "drive": "robot_parser", "fuse": "fuse_parser",
    "calibrate": "calibrate_parser", "simulate": "simulate_parser", "track": "track_parser",
    "evaluate": "evaluate_parser", "plot": "plot_parser", "survey": "survey_parser", "ros2": "ros2_parser",
    "map": "map_parser", "kernels": "kernels_parser",
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The top-level parser with every subcommand, or with ``command``'s only (what running it needs: the other
    sixteen cost a one-photo command 40 ms to build)."""
    parser = argparse.ArgumentParser(
        prog="indoorpose",
        description="Where is the camera in the room? Marker detection, robust space resection, experiments.",
        epilog=EXIT_STATUSES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action=_Version)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    modules = [_COMMANDS[command]] if command in _COMMANDS else dict.fromkeys(_COMMANDS.values())
    for name in modules:
        import_module(f"indoorpose.cli.{name}").add_parser(sub)
    from indoorpose.cli.examples import EXAMPLES, epilog

    for command, p in sub.choices.items():  # each command's help ends with its examples
        if command in EXAMPLES:
            p.epilog = epilog(command, p.epilog or "")
            p.formatter_class = LinesKept
    return parser


class LinesKept(argparse.HelpFormatter):
    """Help text filled to the terminal, except text written in lines (examples, exit statuses), kept as written."""

    def _fill_text(self, text, width, indent):
        if "\n" in text.strip("\n"):
            return "".join(indent + line for line in text.splitlines(keepends=True))
        return super()._fill_text(text, width, indent)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so that every ``finally`` runs (outputs are left whole)."""


def _on_sigterm(signum, frame) -> None:
    raise Terminated()


def _on_sigint(signum, frame) -> None:
    """Ctrl-C: KeyboardInterrupt here, and the flag the progress checks at every item (an interrupt raised inside a
    garbage-collector callback is only printed by Python, and the command would run on)."""
    from indoorpose.cli._progress import INTERRUPTED

    INTERRUPTED.set()
    raise KeyboardInterrupt


def _interrupt_in_chain(exc: BaseException) -> KeyboardInterrupt | None:
    """The Ctrl-C or SIGTERM behind ``exc``, if any.

    A signal that arrives while compiled code (Numba, a C extension) is calling back into Python is
    raised there and comes out wrapped, e.g. as ``SystemError(...) from Terminated()``; it is still a
    stop, not a bug.
    """
    seen: set[int] = set()
    cur: BaseException | None = exc
    while cur is not None and id(cur) not in seen:
        if isinstance(cur, KeyboardInterrupt):
            return cur
        seen.add(id(cur))
        cur = cur.__cause__ or cur.__context__
    return None


class _ClosedStdout:
    """Standard output when the process was started with it closed (``>&-``): writing to it is an error, so a
    command whose results go there does not exit 0 having shown nothing."""

    def write(self, text: str) -> int:
        import errno

        raise OSError(errno.EBADF, "standard output is closed; what this command prints would be lost "
                                   "(redirect it to a file, or to /dev/null)")

    def flush(self) -> None:
        pass

    def isatty(self) -> bool:
        return False

    def fileno(self) -> int:
        import io

        raise io.UnsupportedOperation("standard output is closed")


def _broken_pipe() -> int:
    """The reader of stdout went away (``indoorpose ... | head``): stop quietly, as ``yes | head`` does."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # Python's flush at exit would fail again on the pipe
    except (OSError, ValueError, AttributeError):
        pass
    return 141


def _stopped(interrupt: KeyboardInterrupt) -> int:
    if isinstance(interrupt, Terminated):
        print("terminated", file=sys.stderr)
        return 143
    print("interrupted", file=sys.stderr)
    return 130


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (:data:`EXIT_STATUSES`)."""
    import signal
    import threading

    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(next((a for a in argv if not a.startswith("-")), None))
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0), or an option out of range (2, argparse printed why)
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    from indoorpose._io.inputs import reading
    from indoorpose.cli._progress import INTERRUPTED

    previous = previous_int = None
    INTERRUPTED.clear()
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # not where SIGINT is ignored (nohup, &)
            previous_int = signal.signal(signal.SIGINT, _on_sigint)
    import warnings

    def show(message, category, filename, lineno, file=None, line=None):  # a user's warning, not a developer's
        print(f"indoorpose {args.command}: warning: {message}", file=sys.stderr)

    old_show = warnings.showwarning
    warnings.showwarning = show
    closed_stdout = sys.stdout is None
    if closed_stdout:
        sys.stdout = _ClosedStdout()
    try:
        with reading():  # every file and folder the command reads is noted: no output may land on one
            from indoorpose.kernels import compiled_kernels

            compiled_kernels()  # a bad INDOORPOSE_KERNELS is refused before any work, not at the first frame
            return int(args.run(args) or 0)
    except KeyboardInterrupt as exc:
        return _stopped(exc)
    except BrokenPipeError:
        return _broken_pipe()
    except Exception as exc:
        interrupt = _interrupt_in_chain(exc)
        if interrupt is not None:
            return _stopped(interrupt)
        if isinstance(exc.__cause__ or exc.__context__, BrokenPipeError):
            return _broken_pipe()
        if isinstance(exc, (ValueError, OSError)):
            print(f"indoorpose {args.command}: error: {exc}", file=sys.stderr)
            return 2
        import traceback

        traceback.print_exc(file=sys.stderr)
        print(f"indoorpose {args.command}: internal error (a bug; please report it with the traceback above)",
              file=sys.stderr)
        return 3
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        if previous_int is not None:
            signal.signal(signal.SIGINT, previous_int)
        INTERRUPTED.clear()
        warnings.showwarning = old_show
        if closed_stdout:
            sys.stdout = None


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
