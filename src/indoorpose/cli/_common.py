"""Helpers shared by the subcommands: image lists, progress bars, table formatting."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Generic, Iterable, Iterator, Sequence, TypeVar

from indoorpose._io.images import IMAGE_SUFFIXES
from indoorpose.tables import format_table

__all__ = ["QUIET_HELP", "add_quiet", "add_strict", "expand_images", "read_images", "progress", "format_table",
           "add_detector_arguments", "detector_config",
           "add_image_arguments", "max_pixels", "check_outputs", "StreamTable", "int_in", "float_in"]

T = TypeVar("T")


def single_image_threads(paths: Sequence[str]) -> None:
    """One image: OpenCV runs on this thread alone. Its kernels on one photo take a millisecond or less, and waking
    its pool for each cost the command 0.1-0.15 s of CPU for no gain in wall time (``benchmarks/locate_startup.py``).
    More images keep OpenCV's threads (and the next image is read on a second thread)."""
    if len(paths) == 1:
        import cv2

        cv2.setNumThreads(1)


def compiled_stream(command: str) -> None:
    """A command over a stream of frames or steps: run the compiled kernels (Numba's start is repaid within a few
    frames), and say on stderr when a kernel is compiled because Numba's cache does not hold it yet (once after an
    install: seconds before the first frame, with no other sign of life)."""
    from indoorpose.kernels import on_first_compile, use_compiled_kernels

    use_compiled_kernels()

    def tell(name: str) -> None:
        print(f"indoorpose {command}: compiling the Numba kernels for this machine (first use after an install or "
              "an upgrade; about 10-30 s, once; `indoorpose kernels` does it ahead of time)", file=sys.stderr,
              flush=True)

    on_first_compile(tell)


def expand_images(paths: Sequence[str]) -> list[str]:
    """Expand folders into their image files (natural order: ``2.png`` before ``10.png``); other paths are kept as
    given. The folders are noted as inputs (no output of the command may land on their images).

    A path that does not exist is kept, so that it is reported as a failed line.
    """
    from indoorpose._io.images import list_images

    out: list[str] = []
    for p in paths:
        path = Path(p)
        if path.is_dir():
            out.extend(list_images(path))
        else:
            out.append(p)
    return out


def read_images(paths: Sequence[str], desc: str, skipped: list[tuple[str, str]],
                size: tuple[int, int] | None = None, max_pixels: int | None = None,
                quiet: bool = False) -> Iterator[tuple[str, "object"]]:
    """Yield ``(path, grey image)`` for the readable images of one size, with a progress bar (none with
    ``quiet``).

    Unreadable images, and images of another size than ``size`` (or, without it, than the first readable
    image), are appended to ``skipped`` as ``(path, reason)`` and not yielded.
    """
    from indoorpose._io.images import MAX_PIXELS, read_image

    whose = "the first was" if size is None else "the camera is calibrated for"
    for path in progress(paths, desc, quiet=quiet):
        img, err = read_image(path, max_pixels=max_pixels or MAX_PIXELS)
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


QUIET_HELP = "no progress (a bar on a terminal, a line per 10 %% with the time left in a log)"


def add_quiet(parser) -> None:
    """``--quiet``: the same option, with the same meaning, on every command that shows progress."""
    parser.add_argument("--quiet", action="store_true", help=QUIET_HELP)


def add_strict(parser, what: str) -> None:
    """``--strict``: exit 1 when inputs were skipped (``what`` names them), not only when results are missing."""
    parser.add_argument("--strict", action="store_true", help=f"exit 1 when {what} (default: listed, exit 0)")


def add_deprecated_alias(parser, old: str, new: str, dest: str, *, type=None, const=None, choices=None,
                         why: str = "") -> None:
    """Keep the old spelling ``old`` of ``new`` working for a release, with a warning on stderr.

    The alias is hidden from ``--help``. With ``const`` it is a flag that stores ``const`` into ``dest`` (e.g.
    ``retrieval query --json`` as ``--format json``); otherwise it takes a value, converted by ``type`` and
    checked against ``choices``.
    """
    import argparse

    note = f"indoorpose: warning: {old} is deprecated{' here' if why else ''}; use {new}" + (f" ({why})" if why else "")

    class Deprecated(argparse.Action):
        def __call__(self, parser_, namespace, values, option_string=None):
            print(note, file=sys.stderr)
            setattr(namespace, self.dest, const if const is not None else values)

    parser.add_argument(old, dest=dest, action=Deprecated, nargs=0 if const is not None else None,
                        type=None if const is not None else type, choices=choices, default=argparse.SUPPRESS,
                        help=argparse.SUPPRESS)


def add_execution_arguments(parser, inputs: bool = True) -> None:
    """``--scheduler local|serial|ADDRESS`` and ``--workers N``: where many tasks run (:mod:`indoorpose.execution`;
    ``INDOORPOSE_SCHEDULER`` / ``INDOORPOSE_WORKERS`` set the defaults)."""
    parser.add_argument("--scheduler", metavar="local|serial|ADDRESS",
                        help="where the tasks run: local (default: a Dask LocalCluster in this process, sized to "
                             "the cores), serial (this process), or a Dask scheduler's address (tcp://host:8786)")
    parser.add_argument("--workers", type=int_in(1, 4096), metavar="N",
                        help="worker processes of the local cluster (default: the cores)")
    if not inputs:  # the tasks make their own data (experiments): nothing to ship
        return
    parser.add_argument("--ship-inputs", action="store_true",
                        help="with a scheduler address: send the input files' bytes with the tasks, for workers "
                             "that do not see this machine's files (default: workers open the paths given)")


def executor_for(args, label: str):
    """An :class:`~indoorpose.execution.Executor` of the options that says, unless ``--quiet``, where it runs."""
    from indoorpose.execution import Executor

    quiet = getattr(args, "quiet", False)
    return Executor(execution_config(args), on_start=None if quiet else
                    (lambda line: print(f"{label}: {line}", file=sys.stderr)))


def execution_config(args):
    """The :class:`~indoorpose.execution.ExecutionConfig` of ``--scheduler`` and ``--workers``."""
    from indoorpose.execution import ExecutionConfig

    return ExecutionConfig.from_env(args.scheduler, args.workers, getattr(args, "ship_inputs", False))


class Sized(Generic[T]):
    """An iterable given a length (for a progress bar over a stream of results)."""

    def __init__(self, items: Iterable[T], n: int) -> None:
        self.items, self.n = items, n

    def __len__(self) -> int:
        return self.n

    def __iter__(self) -> Iterator[T]:
        return iter(self.items)


def progress(items: Sequence[T] | Sized[T], desc: str, min_items: int = 4, quiet: bool = False) -> Iterator[T]:
    """Progress on stderr for more than a few items: a bar on a terminal, a line per 10 % in a log
    (:mod:`indoorpose.cli._progress`); silent for fewer items or with ``quiet``."""
    if len(items) < min_items or quiet:
        return iter(items)
    from indoorpose.cli._progress import iterate

    return iterate(items, len(items), desc, "img")


def int_in(lo: int, hi: int):
    """An argparse ``type``: an integer in ``[lo, hi]`` (every count a user types is bounded).

    A value outside is an argparse error (exit 2, naming the option), before any work.
    """
    import argparse

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer from {lo} to {hi}, got {text[:40]!r}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be from {lo} to {hi}, got {text[:40]}")
        return value

    parse.__name__ = "integer"
    return parse


def float_in(lo: float, hi: float, *, low_open: bool = False, high_open: bool = False):
    """An argparse ``type``: a finite number in ``[lo, hi]`` (``(lo`` / ``hi)`` when open; ``inf`` too when ``hi``
    is a closed ``inf``); NaN is refused."""
    import argparse
    import math

    what = f"{'(' if low_open else '['}{lo:g}, {hi:g}{')' if high_open else ']'}"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number in {what}, got {text[:40]!r}") from None
        ok = ((math.isfinite(value) or value == hi == math.inf and not high_open)
              and (value > lo if low_open else value >= lo)
              and (value < hi if high_open else value <= hi))
        if not ok:
            raise argparse.ArgumentTypeError(f"must be a number in {what}, got {text[:40]}")
        return value

    parse.__name__ = "number"
    return parse


class StreamTable:
    """A table printed a row at a time, as results come (a Ctrl-C keeps the rows printed so far).

    The widths are fixed up front (a longer cell pushes its row to the right); columns are right
    aligned but the last, which holds free text; a row that would pass ``max_width`` columns has its
    last cell cut, and :meth:`close` prints it whole below the table. Rows go through ``tqdm.write`` so that they do not
    tear a progress bar on the same terminal.

    Parameters
    ----------
    headers : sequence of str
    widths : sequence of int
        Least width per column (the header's length is the floor).
    out : file object, optional
        Default ``sys.stdout``.
    """

    def __init__(self, headers: Sequence[str], widths: Sequence[int], out=None, max_width: int = 120) -> None:
        self.out = out or sys.stdout
        self.widths = [max(len(h), int(w)) for h, w in zip(headers, widths)]
        self.max_width = max_width
        self.notes: list[str] = []
        self._print(self._line(headers))
        self._print("  ".join("-" * w for w in self.widths))

    def _line(self, cells: Sequence[object]) -> str:
        text = [str(c) for c in cells]
        head = [c.rjust(w) for c, w in zip(text[:-1], self.widths[:-1])]
        return "  ".join([*head, text[-1]]).rstrip()

    def _print(self, line: str) -> None:
        from tqdm import tqdm

        tqdm.write(line, file=self.out)
        self.out.flush()

    def row(self, cells: Sequence[object]) -> None:
        """Print one row now; a last cell that would pass ``max_width`` is cut and given whole by :meth:`close`."""
        text = [str(c) for c in cells]
        line = self._line(text)
        if len(line) > self.max_width:
            self.notes.append(text[-1])
            mark = f" [{len(self.notes)}]"
            room = max(self.max_width - (len(self._line([*text[:-1], "x"])) - 1) - len(mark) - 3, 10)
            text[-1] = text[-1][:room].rstrip() + "..." + mark
            line = self._line(text)
        self._print(line)

    def close(self) -> None:
        """Print the notes cut from rows (in full, numbered) below the table."""
        if self.notes:
            self._print("")
            for k, note in enumerate(self.notes, 1):
                self._print(f"[{k}] {note}")


def check_outputs(outputs: dict[str, str | None], inputs: Iterable[str | None] = ()) -> None:
    """Refuse, before any work, outputs that cannot or must not be written.

    Parameters
    ----------
    outputs : dict of str to path or None
        Option name (as the user typed it, e.g. ``"--out"``) to the path given; ``None`` = not given.
    inputs : iterable of path or None
        The command's input files and folders: an output that is one of them, inside an input bag folder, or an
        image inside an input image folder is refused.

    Raises
    ------
    FileFormatError
        An output is a folder, a device or an input; its folder is missing or not writable; or two
        options name the same file.
    """
    from indoorpose._io.inputs import note_folder, note_input
    from indoorpose._io.output import resolve_output

    given = [i for i in inputs if i is not None]
    for i in given:  # an input folder is a bag folder or an image folder: nothing may land on what it holds
        if Path(i).is_dir():
            if (Path(i) / "metadata.yaml").is_file():
                note_input(i)
            else:
                note_folder(i, IMAGE_SUFFIXES)
    seen: dict[Path, str] = {}
    for option, path in outputs.items():
        if path is None:
            continue
        real = resolve_output(path, inputs=given)
        if real in seen:
            from indoorpose._io.errors import FileFormatError

            raise FileFormatError(f"{option} {path}: is also the {seen[real]} output; give each output its own file")
        seen[real] = option


def add_image_arguments(p) -> None:
    """``--max-pixels``, for every command that reads image files."""
    from indoorpose._io.images import MAX_PIXELS

    p.add_argument("--max-pixels", type=int_in(1, 10**10), default=MAX_PIXELS, metavar="N",
                   help=f"refuse images with more pixels, read from the file's header before decoding "
                        f"(default {MAX_PIXELS})")


def max_pixels(args) -> int:
    """The validated ``--max-pixels``."""
    if args.max_pixels < 1:
        raise ValueError(f"--max-pixels must be positive, got {args.max_pixels}")
    return int(args.max_pixels)


def add_detector_arguments(p) -> None:
    """The detector options shared by ``detect``, ``locate`` and ``track``."""
    p.add_argument("--detector", choices=["auto", "opencv", "apriltag3"], default="auto",
                   help="auto = AprilTag 3 for AprilTag families, OpenCV ArUco otherwise (default)")
    p.add_argument("--corner-refinement", choices=["edge", "subpix", "none"], default="edge",
                   help="corners of square markers: lines fitted to the edges (default), cv2.cornerSubPix, or "
                        "the detector's own")
    p.add_argument("--quad-decimate", type=float_in(1, 16), default=1.0,
                   help="AprilTag 3 decimation: 1 = full resolution (default), 2 = faster, misses small tags")
    p.add_argument("--min-white-black-diff", type=int_in(0, 255), metavar="GREY",
                   help="AprilTag 3: neighbourhoods spanning fewer grey levels are not searched (default: set per "
                        "image from its contrast and noise; 5 = the library's own, slow on noisy images)")
    p.add_argument("--refine-edges", action="store_true",
                   help="AprilTag 3's own edge refinement before decoding (off by default: fewer tags found on "
                        "real photos)")
    p.add_argument("--coded-detector", choices=["ours", "seed"], default="ours",
                   help="coded targets: our perspective-aware detector (default) or seed 000's contour pipeline as "
                        "printed (Otsu, Hu moments 0.05, circularity 0.9-1.1, moment centre; near-frontal views)")
    add_image_arguments(p)


def detector_config(args):
    """Build a DetectorConfig from parsed arguments (validated there)."""
    from indoorpose.markers.detector import DetectorConfig

    return DetectorConfig(backend=args.detector, corner_refinement=args.corner_refinement,
                          quad_decimate=args.quad_decimate, min_white_black_diff=args.min_white_black_diff,
                          refine_edges=args.refine_edges, coded_detector=args.coded_detector)
