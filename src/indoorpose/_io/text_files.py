"""Reading a user's text file (CSV streams, logs, trajectories, maps) with every failure naming it.

``open(path, encoding="utf-8").read()`` fails with messages that do not name the file (``'utf-8'
codec can't decode byte 0xff in position 7``); :func:`read_text` says which file, which line and
which byte, and refuses files too large to be what the command expects before reading them.
"""

from __future__ import annotations

import os
from pathlib import Path

from indoorpose._io.errors import FileFormatError
from indoorpose._io.inputs import check_regular, read_input_bytes

__all__ = ["MAX_TEXT_BYTES", "read_text"]

#: largest text file read whole, bytes (a day of 1 kHz IMU rows is about 2 GB; logs this size are
#: split first)
MAX_TEXT_BYTES = 2 * 1024**3


def read_text(path: str | os.PathLike, kind: str = "text file", max_bytes: int = MAX_TEXT_BYTES) -> str:
    """The whole of a UTF-8 text file (a UTF-8 byte-order mark is dropped).

    Parameters
    ----------
    path : path-like
    kind : str
        What the file should be, for messages.
    max_bytes : int

    Raises
    ------
    FileFormatError
        Missing, a folder, not a regular file (a fifo, a device), unreadable, over ``max_bytes`` (as read), or not
        UTF-8 (the line and byte named).
    """
    p = Path(path)
    size = check_regular(p, kind).st_size
    if size > max_bytes:
        raise FileFormatError(f"{p}: {size / 1024**2:.0f} MB is more than a {kind} may be "
                              f"({max_bytes / 1024**2:.0f} MB)")
    data = read_input_bytes(p, max_bytes, kind)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise FileFormatError(f"{p}: line {line}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset "
                              f"{exc.start}); save the {kind} as UTF-8") from None
