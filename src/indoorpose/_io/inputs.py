"""What a command reads: opened safely, with a bounded size, and remembered so that no output lands on it.

Every input file is opened through :func:`open_input` / :func:`read_input_bytes`: it must be a regular file (a
fifo would block the reader for ever, ``/dev/zero`` and ``/dev/urandom`` have no end and no size to check), and at
most ``max_bytes`` are read whatever the file claims, so a limit holds for the bytes actually read. Image folders
are listed through :func:`list_folder`, in natural order (``2.png`` before ``10.png``).

Within :func:`reading` (the command line opens one per command) each file read and each folder listed is noted.
:func:`output_clash` then tells whether an output path is one of them, or would land inside a listed folder with a
suffix that the folder's listing reads (an output PNG in a photo folder is read as a photo next time): the output
layer (:func:`indoorpose._io.output.resolve_output`, :class:`indoorpose._io.bags.BagWriter`) refuses such a path,
whatever the command. A file the command writes that its own listing would not read (``photos/site.yaml`` beside
``photos/*.png``) is allowed.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
import re
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Iterable, Iterator

from indoorpose._io.errors import FileFormatError

__all__ = ["reading", "note_input", "note_folder", "output_clash", "check_regular", "open_input",
           "read_input_bytes", "list_folder", "natural_key", "IMAGE_SUFFIXES"]

#: the file suffixes taken as images when a folder is listed or shipped (lower case)
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".webp")


@dataclass
class _Inputs:
    files: set[str] = field(default_factory=set)
    folders: dict[str, tuple[str, ...]] = field(default_factory=dict)


_READ: contextvars.ContextVar[_Inputs | None] = contextvars.ContextVar("indoorpose_inputs", default=None)


def _real(path: str | os.PathLike) -> str:
    return os.path.realpath(os.fspath(path))


@contextlib.contextmanager
def reading() -> Iterator[None]:
    """Note the inputs read inside the block (nested blocks share the outer one's)."""
    if _READ.get() is not None:
        yield
        return
    token = _READ.set(_Inputs())
    try:
        yield
    finally:
        _READ.reset(token)


def note_input(path: str | os.PathLike) -> None:
    """Remember ``path`` (a file or a bag folder) as read by this command."""
    reg = _READ.get()
    if reg is not None:
        reg.files.add(_real(path))


def note_folder(path: str | os.PathLike, suffixes: Iterable[str]) -> None:
    """Remember that this command reads the files of ``path`` whose suffix is one of ``suffixes`` (lower case)."""
    reg = _READ.get()
    if reg is not None:
        real = _real(path)
        reg.folders[real] = tuple(sorted(set(reg.folders.get(real, ())) | {s.lower() for s in suffixes}))


def output_clash(target: str | os.PathLike) -> str | None:
    """Why the output ``target`` must not be written (None when it may): it is, or is inside, an input this
    command read, or it lies in a folder the command lists and has a suffix that listing reads."""
    reg = _READ.get()
    if reg is None:
        return None
    real = _real(target)
    for f in reg.files:
        if real == f:
            return f"is also an input of this command ({f})"
        if real.startswith(f.rstrip(os.sep) + os.sep):
            return f"is inside {f}, an input of this command"
    for folder, suffixes in reg.folders.items():
        if real == folder:
            return f"is the input folder {folder} of this command"
        if real.startswith(folder.rstrip(os.sep) + os.sep):
            inside = Path(real).relative_to(folder)
            if len(inside.parts) == 1 and Path(real).suffix.lower() in suffixes:
                return (f"is inside the input folder {folder}, where it would be read as an input "
                        f"({'/'.join(suffixes)} files are); write it elsewhere")
    return None


def check_regular(path: str | os.PathLike, kind: str = "file") -> os.stat_result:
    """``os.stat(path)`` for an existing regular file; otherwise a :class:`FileFormatError` naming it."""
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise FileFormatError(f"{p}: no such file") from None
    except OSError as exc:
        raise FileFormatError(f"{p}: cannot read ({exc.strerror or exc})") from None
    if stat.S_ISDIR(st.st_mode):
        raise FileFormatError(f"{p}: is a folder, not a {kind}")
    if not stat.S_ISREG(st.st_mode):
        what = ("a fifo" if stat.S_ISFIFO(st.st_mode) else "a device" if stat.S_ISCHR(st.st_mode) or
                stat.S_ISBLK(st.st_mode) else "a socket" if stat.S_ISSOCK(st.st_mode) else "not a regular file")
        raise FileFormatError(f"{p}: is {what}, not a regular file (the {kind} must be a file)")
    return st


def open_input(path: str | os.PathLike, kind: str = "file") -> IO[bytes]:
    """Open a regular input file for bytes (never blocks on a fifo); the file is noted as read."""
    check_regular(path, kind)
    fd = os.open(os.fspath(path), os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    try:
        st = os.fstat(fd)  # the file opened, not one swapped in after the check
        if not stat.S_ISREG(st.st_mode):
            raise FileFormatError(f"{path}: is not a regular file (the {kind} must be a file)")
        os.set_blocking(fd, True)
        fh = os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise
    note_input(path)
    return fh


def read_input_bytes(path: str | os.PathLike, max_bytes: int, kind: str = "file") -> bytes:
    """All bytes of a regular input file, refused when more than ``max_bytes`` (counted as read, not as claimed)."""
    with open_input(path, kind) as fh:
        try:
            data = fh.read(max_bytes + 1)
        except OSError as exc:
            raise FileFormatError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if len(data) > max_bytes:
        raise FileFormatError(f"{path}: more than {max_bytes / 1024**2:.0f} MB; not a {kind}")
    return data


_DIGITS = re.compile(r"(\d+)")


def natural_key(name: str) -> tuple:
    """Sort key putting ``frame2`` before ``frame10`` (runs of digits compared as numbers)."""
    return tuple((0, int(part), part) if part.isdigit() else (1, 0, part) for part in _DIGITS.split(name))


def list_folder(path: str | os.PathLike, suffixes: Iterable[str]) -> list[str]:
    """The regular files of a folder whose suffix (lower case) is in ``suffixes``, in natural order; the folder
    is noted as read with those suffixes."""
    suffixes = tuple(s.lower() for s in suffixes)
    p = Path(path)
    files = [f for f in p.iterdir() if f.suffix.lower() in suffixes and f.is_file()]
    files.sort(key=lambda f: natural_key(f.name))
    note_folder(p, suffixes)
    return [str(f) for f in files]
