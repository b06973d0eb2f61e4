"""Input files sent to workers as bytes (``--ship-inputs``), for Dask workers that do not see this machine's files.

A :class:`ShippedFile` is one file's bytes under the path it has here (which is what results and errors name); a
:class:`ShippedTree` is a source made of several files (an image folder, a ROS 2 bag folder) and is unpacked by
the worker into a temporary folder that lives as long as the task (:meth:`ShippedTree.unpacked`).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

__all__ = ["ShippedFile", "ShippedTree", "ship_file", "ship_tree", "MAX_SHIP_BYTES"]


@dataclass(frozen=True)
class ShippedFile:
    """One input file's bytes.

    Attributes
    ----------
    name : str
        The file's path on the machine that sent it.
    data : bytes or None
        None when it could not be read there; ``error`` says why (it names the file).
    error : str
    """

    name: str
    data: bytes | None
    error: str = ""

    def __str__(self) -> str:
        return self.name


def ship_file(path: str | os.PathLike) -> ShippedFile:
    """Read ``path`` for sending; a file that cannot be read is shipped as its error (the task reports it)."""
    p = Path(path)
    if not p.exists():
        return ShippedFile(str(path), None, f"{p}: no such file")
    if p.is_dir():
        return ShippedFile(str(path), None, f"{p}: is a folder")
    from indoorpose._io.errors import FileFormatError
    from indoorpose._io.inputs import read_input_bytes

    try:
        return ShippedFile(str(path), read_input_bytes(p, MAX_SHIP_BYTES, "shipped input"))
    except FileFormatError as exc:
        return ShippedFile(str(path), None, str(exc))


@dataclass(frozen=True)
class ShippedTree:
    """A source of one or more files: a file, or a folder's files (not its sub-folders).

    Attributes
    ----------
    name : str
        The source's path on the machine that sent it.
    files : dict of str to bytes
        File name (inside the folder, or the file's own name) to its bytes.
    is_dir : bool
    """

    name: str
    files: dict[str, bytes]
    is_dir: bool

    @property
    def nbytes(self) -> int:
        """Bytes shipped."""
        return sum(len(b) for b in self.files.values())

    @contextlib.contextmanager
    def unpacked(self) -> Iterator[str]:
        """The path to open where the task runs: a temporary copy, removed afterwards."""
        tmp = tempfile.mkdtemp(prefix="indoorpose-shipped-")
        try:
            root = Path(tmp) / Path(self.name.rstrip("/")).name
            folder = root if self.is_dir else root.parent
            folder.mkdir(parents=True, exist_ok=True)
            for n, data in self.files.items():
                (folder / n).write_bytes(data)
            yield str(root if self.is_dir else folder / next(iter(self.files)))
        finally:
            shutil.rmtree(tmp, ignore_errors=True)


#: the most bytes one shipped source may hold (they travel in one task's message)
MAX_SHIP_BYTES = 2 * 1024**3


def _ships(name: str, in_bag: bool) -> bool:
    """Whether a folder's file is part of the source: a bag's metadata and storage, or a folder's images."""
    from indoorpose._io.inputs import IMAGE_SUFFIXES

    low = name.lower()
    if in_bag:
        return low == "metadata.yaml" or low.endswith((".mcap", ".db3"))
    return low.endswith(IMAGE_SUFFIXES)


def ship_tree(path: str | os.PathLike) -> ShippedTree:
    """Read a source (a file, or the files of a folder that the source reads: a bag folder's metadata and storage
    files, an image folder's images) for sending; other files of the folder stay here.

    Raises
    ------
    ValueError
        The source does not exist, cannot be read, or holds more than :data:`MAX_SHIP_BYTES` (named).
    """
    from indoorpose._io.inputs import read_input_bytes

    p = Path(path)
    try:
        if p.is_dir():
            in_bag = (p / "metadata.yaml").is_file()
            files = [f for f in sorted(p.iterdir()) if f.is_file() and _ships(f.name, in_bag)]
        elif p.is_file():
            files = [p]
        else:
            files = None
        if files is not None:
            total = sum(f.stat().st_size for f in files)
            if total > MAX_SHIP_BYTES:
                raise ValueError(f"{path}: {total / 1024**2:.0f} MB to ship is over the {MAX_SHIP_BYTES // 1024**2} MB "
                                 "a task may carry; give the workers the files (without --ship-inputs) instead")
            data = {f.name: read_input_bytes(f, MAX_SHIP_BYTES, "shipped input") for f in files}
            return ShippedTree(str(path), data, p.is_dir())
    except OSError as exc:
        raise ValueError(f"{path}: cannot read it to ship it to the workers ({exc.strerror or exc})") from exc
    raise ValueError(f"{path}: no such file or folder (--ship-inputs sends files; a camera or stream is read where "
                     "it is)")
