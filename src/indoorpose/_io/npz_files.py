"""The one way the project reads ``.npz`` archives (tours, reference graphs, retrieval databases):
no pickles, a bound on the decompressed size, and every failure a :class:`FileFormatError` that
names the file.

``numpy.load`` alone turns an empty, truncated or plain ``.npy`` file into ``EOFError``,
``zipfile.BadZipFile`` or an array without ``.files``; a small archive of zeros can expand to
gigabytes. The member sizes are read from the zip directory before anything is decompressed.
"""

from __future__ import annotations

import os
import zipfile
import zlib
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from indoorpose._io.errors import FileFormatError, excerpt
from indoorpose._io.inputs import check_regular, note_input

__all__ = ["MAX_NPZ_BYTES", "load_npz"]

#: largest total decompressed size of an archive's arrays, bytes
MAX_NPZ_BYTES = 8 * 1024**3


def load_npz(path: str | os.PathLike, kind: str, required: dict[str, int | None] | None = None,
             max_bytes: int = MAX_NPZ_BYTES) -> dict[str, NDArray]:
    """Every array of an ``.npz`` archive, checked.

    Parameters
    ----------
    path : path-like
    kind : str
        What the file should be, for messages ("tour", "reference graph").
    required : dict of str to int or None, optional
        Arrays that must be present, with their number of dimensions (None: any).
    max_bytes : int
        Refuse archives whose arrays decompress to more.

    Returns
    -------
    dict of str to ndarray
        Numeric arrays (object arrays, i.e. pickles, are refused).

    Raises
    ------
    FileFormatError
        Missing, empty, not a zip archive (a plain ``.npy``, a truncated download), too large, an
        array missing or of the wrong rank, or not numeric.
    """
    p = Path(path)
    if not p.exists():
        raise FileFormatError(f"{p}: no such file")
    if check_regular(p, f"{kind} file").st_size == 0:
        raise FileFormatError(f"{p}: empty file (a {kind} is an .npz archive)")
    note_input(p)
    with open(p, "rb") as fh:
        magic = fh.read(6)
    if magic == b"\x93NUMPY":
        raise FileFormatError(f"{p}: a single .npy array, not a {kind} (.npz archive of named arrays)")
    try:
        with zipfile.ZipFile(p) as zf:
            total = sum(info.file_size for info in zf.infolist())
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        raise FileFormatError(f"{p}: not a {kind} file (not a complete .npz archive: {exc})") from None
    if total > max_bytes:
        raise FileFormatError(f"{p}: its arrays would take {total / 1024**2:.0f} MB once decompressed; "
                              f"at most {max_bytes / 1024**2:.0f} MB")
    out: dict[str, NDArray] = {}
    try:
        with np.load(p, allow_pickle=False) as z:
            for name in z.files:
                out[name] = np.asarray(z[name])
    except (zipfile.BadZipFile, zlib.error, OSError, EOFError, ValueError, KeyError) as exc:
        raise FileFormatError(f"{p}: not a {kind} file (truncated or corrupt: {excerpt(str(exc), 120, False)})"
                              ) from None
    for name, a in out.items():
        if a.dtype.kind not in "biuf":
            raise FileFormatError(f"{p}: array {excerpt(name)} holds {a.dtype} values, not numbers")
    required = required or {}
    for name, ndim in required.items():
        if name not in out:
            raise FileFormatError(f"{p}: array '{name}' is missing (a {kind} has "
                                  f"{', '.join(required)})")
        if ndim is not None and out[name].ndim != ndim:
            raise FileFormatError(f"{p}: array '{name}' must have {ndim} dimension(s), got shape {out[name].shape}")
    return out
