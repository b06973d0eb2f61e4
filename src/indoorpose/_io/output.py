"""The one way the project writes a file: complete or not at all, never over an input or a device.

:class:`OutputFile` writes into a temporary file of its own in the target's folder
(``.NAME.<pid>.<random>.tmp``, so two runs writing the same output never share one), flushes and
fsyncs it, and renames it over the target in one atomic step, then fsyncs the folder. Until then
the previous file stays as it was; a run that fails or is interrupted removes its temporary file,
or, for streamed outputs (``keep_partial``), leaves what it wrote as ``NAME.partial`` and says so.
Outputs written inside :func:`output_group` land together: each is complete on disk first, then
all are renamed in one burst with Ctrl-C and SIGTERM held back, so a map never lands beside the
report of an earlier run. Temporary files of processes that died without cleaning up (SIGKILL,
power loss) are removed by the next writer of the same target.

The target is resolved first (:func:`resolve_output`): through symlinks to the file they name (the
link stays a link), refused when it exists and is not a regular file (a folder, a device such as
``/dev/full``, a fifo), when it is one of the command's inputs, or when its folder is missing or not
writable - before any work is done.
"""

from __future__ import annotations

import contextlib
import contextvars
import errno
import os
import re
import signal
import stat
import tempfile
import threading
from pathlib import Path
from typing import IO, Callable, Iterable, Iterator

from indoorpose._io.errors import FileFormatError
from indoorpose._io.inputs import output_clash

__all__ = ["OutputFile", "output_group", "land", "write_error", "resolve_output", "atomic_write_text",
           "atomic_write_bytes",
           "save_figure", "write_image"]


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a folder"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a fifo"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def resolve_output(path: str | os.PathLike, inputs: Iterable[str | os.PathLike | None] = ()) -> Path:
    """The file to write for the output ``path``, checked before any work is done.

    Besides ``inputs``, the inputs noted by :func:`indoorpose._io.inputs.reading` are refused: a file the command
    read, and a file inside a folder it lists that the listing would read (:func:`~indoorpose._io.inputs.output_clash`).

    Parameters
    ----------
    path : path-like
        As the user gave it; a symlink is followed to the file it names.
    inputs : iterable of path-like or None
        The command's input files: an output that is one of them is refused.

    Returns
    -------
    Path
        The real path of the file to write.

    Raises
    ------
    FileFormatError
        The target exists and is not a regular file, is one of ``inputs``, or its folder is
        missing or not writable.
    """
    given = Path(path)
    target = Path(os.path.realpath(given))
    try:
        st = os.stat(target)
    except FileNotFoundError:
        st = None
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise FileFormatError(f"{given}: is {_kind(st.st_mode)}, not a file; refusing to replace it")
    folder = target.parent
    if not folder.is_dir():
        raise FileFormatError(f"{given}: the folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise FileFormatError(f"{given}: the folder {folder} is not writable")
    clash = output_clash(target)
    if clash:
        raise FileFormatError(f"{given}: {clash}; refusing to write over it")
    if st is not None:
        for inp in inputs:
            if inp is None:
                continue
            try:
                if os.path.samefile(target, inp):
                    raise FileFormatError(f"{given}: is also an input of this command ({inp}); "
                                          "write the output elsewhere")
            except FileNotFoundError:
                continue
    return target


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def _remove_stale(target: Path) -> None:
    """Remove temporary files of ``target`` left by processes that no longer run."""
    # exactly the names OutputFile makes (mkstemp's 8 random characters), nothing a user may have named alike
    pattern = re.compile(re.escape(f".{target.name}.") + r"(\d+)\.[A-Za-z0-9_]{8}\.tmp$")
    try:
        names = os.listdir(target.parent)
    except OSError:
        return
    for name in names:
        m = pattern.match(name)
        if m and int(m.group(1)) != os.getpid() and not _pid_alive(int(m.group(1))):
            try:
                os.unlink(target.parent / name)
            except OSError:
                pass


class OutputFile:
    """A file being written; it replaces the target only when :meth:`commit` is called.

    Use as a context manager (commit on success, :meth:`abort` on an exception) or call the two
    methods yourself.

    Parameters
    ----------
    path : path-like
        The output as given (see :func:`resolve_output`).
    inputs : iterable of path-like, optional
        The command's inputs, which the output must not be.
    binary : bool
        Open for bytes instead of UTF-8 text.
    keep_partial : bool
        On :meth:`abort`, keep what was written as ``NAME.partial`` (streamed outputs).

    Attributes
    ----------
    file : file object
        Write here.
    path : Path
        The output as given.
    target : Path
        The file that will be replaced.
    """

    def __init__(self, path: str | os.PathLike, *, inputs: Iterable[str | os.PathLike | None] = (),
                 binary: bool = False, keep_partial: bool = False) -> None:
        self.path = Path(path)
        self.target = resolve_output(path, inputs)
        self.keep_partial = keep_partial
        _remove_stale(self.target)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.target.name}.{os.getpid()}.", suffix=".tmp",
                                   dir=self.target.parent)
        self.tmp = Path(tmp)
        self.file: IO = os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", encoding="utf-8", newline="")
        self.done = False

    def commit(self) -> Path:
        """Sync the file and move it into place; returns the target.

        Inside :func:`output_group` the file is synced now and moved when the group ends.
        """
        if self.done:
            return self.target
        try:
            self.file.flush()
            os.fsync(self.file.fileno())
            self.file.close()
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(self.tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file ordinary permissions
        except BaseException as exc:
            self.abort()
            raise write_error(exc, self.path) from exc
        group = _GROUP.get()
        if group is not None:
            group.append(self)
            return self.target
        return self._move()

    def _move(self) -> Path:
        try:
            os.replace(self.tmp, self.target)
        except BaseException as exc:
            self.abort()
            raise write_error(exc, self.path) from exc
        self.done = True
        try:  # make the rename itself durable (a crash right after it keeps the new file)
            dfd = os.open(self.target.parent, os.O_RDONLY)
            try:
                os.fsync(dfd)
            finally:
                os.close(dfd)
        except OSError:  # pragma: no cover - folders cannot be opened on some platforms
            pass
        return self.target

    def abort(self) -> Path | None:
        """Leave the target as it was; returns where the partial result was kept (``keep_partial``), else None."""
        if self.done:
            return None
        self.done = True
        try:
            self.file.close()
        except OSError:
            pass
        if self.keep_partial:
            try:
                if self.tmp.stat().st_size > 0:
                    partial = self.target.with_name(self.target.name + ".partial")
                    os.replace(self.tmp, partial)
                    return partial
            except OSError:
                pass
        try:
            os.unlink(self.tmp)
        except OSError:
            pass
        return None

    def __enter__(self) -> IO:
        return self.file

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.commit()
            return
        self.abort()
        named = write_error(exc, self.path)
        if named is not exc:
            raise named from exc


def write_error(exc: BaseException, path: str | os.PathLike) -> BaseException:
    """``exc`` as a :class:`FileFormatError` naming ``path`` when it is an OS error that names no file
    (a full disk, a quota, an I/O error: ``[Errno 28] No space left on device``)."""
    if isinstance(exc, OSError) and not isinstance(exc, FileFormatError) and exc.filename is None:
        reason = exc.strerror or errno.errorcode.get(exc.errno or 0, str(exc))
        return FileFormatError(f"{path}: cannot write: {reason}; the previous file, if any, is left as it was")
    return exc


class _Deferred:
    """A finished output of another writer (a bag folder, an MCAP recording) whose last step waits for its group."""

    def __init__(self, move: Callable[[], object], undo: Callable[[], object]) -> None:
        self.move, self.undo = move, undo

    def _move(self) -> None:
        self.move()

    def abort(self) -> None:
        self.undo()


def land(move: Callable[[], object], undo: Callable[[], object]) -> None:
    """Put a finished output in place now with ``move()``, or, inside :func:`output_group`, when the group ends
    (``undo()`` when it fails instead): for writers that cannot use :class:`OutputFile` (a bag folder, an MCAP
    file written by another library), so that they land with the run's other outputs."""
    group = _GROUP.get()
    if group is None:
        move()
    else:
        group.append(_Deferred(move, undo))  # type: ignore[arg-type]


_GROUP: contextvars.ContextVar[list[OutputFile] | None] = contextvars.ContextVar("indoorpose_output_group",
                                                                                 default=None)


@contextlib.contextmanager
def output_group() -> Iterator[None]:
    """Outputs committed inside land together when the block ends, or none of them does.

    Each :class:`OutputFile` committed in the block is written and synced; at the end of the block
    all are renamed into place one after the other with SIGINT and SIGTERM held back (so a Ctrl-C
    cannot fall between two of them). An exception in the block removes them all and leaves every
    previous file as it was.
    """
    if _GROUP.get() is not None:  # nested: the outer group decides
        yield
        return
    pending: list[OutputFile] = []
    token = _GROUP.set(pending)
    try:
        yield
    except BaseException:
        for f in pending:
            f.abort()
        raise
    finally:
        _GROUP.reset(token)
    held = {signal.SIGINT, signal.SIGTERM}
    main = threading.current_thread() is threading.main_thread() and hasattr(signal, "pthread_sigmask")
    old = signal.pthread_sigmask(signal.SIG_BLOCK, held) if main else None
    try:
        for i, f in enumerate(pending):
            try:
                f._move()
            except BaseException:
                for g in pending[i + 1:]:
                    g.abort()
                raise
    finally:
        if old is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)


def atomic_write_text(path: str | os.PathLike, text: str, inputs: Iterable[str | os.PathLike | None] = ()) -> None:
    """Write ``text`` (UTF-8) to ``path`` through :class:`OutputFile`.

    Parameters
    ----------
    path : path-like
    text : str
    inputs : iterable of path-like, optional
        Files the output must not be.
    """
    with OutputFile(path, inputs=inputs) as fh:
        fh.write(text)


def atomic_write_bytes(path: str | os.PathLike, data: bytes, inputs: Iterable[str | os.PathLike | None] = ()) -> None:
    """Write ``data`` to ``path`` through :class:`OutputFile`."""
    with OutputFile(path, inputs=inputs, binary=True) as fh:
        fh.write(data)


def save_figure(fig, path: str | os.PathLike, **savefig_kw) -> None:
    """Save a matplotlib figure to ``path`` through :class:`OutputFile` (format from the suffix)."""
    fmt = Path(path).suffix.lstrip(".").lower() or "png"
    with OutputFile(path, binary=True) as fh:
        fig.savefig(fh, format=fmt, **savefig_kw)


def write_image(path: str | os.PathLike, image) -> None:
    """Encode ``image`` (by the suffix, as ``cv2.imwrite``) and write it through :class:`OutputFile`."""
    import cv2

    suffix = Path(path).suffix or ".png"
    ok, buf = cv2.imencode(suffix, image)
    if not ok:
        raise FileFormatError(f"{path}: cannot encode an image as {suffix}")
    atomic_write_bytes(path, buf.tobytes())
