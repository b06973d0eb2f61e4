"""Small file helpers shared by the file formats (atomic writes, YAML loading)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import yaml

__all__ = ["atomic_write_text", "load_yaml_file", "FileFormatError"]


class FileFormatError(ValueError):
    """A user file (camera, site map, rig) is malformed; the message names file and field."""


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically (temporary file in the same folder, fsync, rename, fsync of the folder).

    Parameters
    ----------
    path : path-like
        Destination file; its folder must exist.
    text : str
        Content, written as UTF-8.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file ordinary permissions
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    try:  # make the rename itself durable (a crash right after it keeps the new file)
        dfd = os.open(path.parent or ".", os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:  # pragma: no cover - folders cannot be opened on some platforms
        pass


def load_yaml_file(path: str | os.PathLike) -> object:
    """Parse a YAML file, turning parser errors into :class:`FileFormatError` naming the line.

    OpenCV FileStorage files start with ``%YAML:1.0`` and tag matrices ``!!opencv-matrix``;
    both are accepted.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise FileFormatError(f"{path}: cannot read ({exc.strerror or exc})") from exc
    if text.startswith("%YAML:1.0"):
        text = "%YAML 1.1" + text[len("%YAML:1.0"):]
        if not text.splitlines()[1:2] or text.splitlines()[1].strip() != "---":
            first, _, rest = text.partition("\n")
            text = first + "\n---\n" + rest
    loader = yaml.SafeLoader
    try:
        return yaml.load(text, Loader=_opencv_loader(loader))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        raise FileFormatError(f"{path}:{where} invalid YAML: {getattr(exc, 'problem', exc)}") from exc


def _opencv_loader(base):
    class _Loader(base):  # type: ignore[misc, valid-type]
        pass

    def _matrix(loader, node):
        return loader.construct_mapping(node, deep=True)

    _Loader.add_constructor("tag:yaml.org,2002:opencv-matrix", _matrix)
    return _Loader
