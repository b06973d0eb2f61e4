"""JSON files and JSON-lines records the project reads (sidecars, pose documents, ``locate`` and
``track`` output): every failure - not UTF-8, invalid, nested too deep for Python's parser, too
large - is a :class:`FileFormatError` that names the file and line.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from indoorpose._io.errors import FileFormatError
from indoorpose._io.inputs import check_regular, read_input_bytes

__all__ = ["MAX_JSON_BYTES", "load_json_file", "json_line"]

#: largest JSON file read whole, bytes
MAX_JSON_BYTES = 64 * 1024**2


def json_line(text: str, source: str, lineno: int) -> object:
    """Parse one JSON value (a line of a JSON-lines file).

    Raises
    ------
    FileFormatError
        ``source: line N: ...`` for invalid JSON or nesting too deep (``json`` recurses once per
        level and a line of 100000 ``[`` would otherwise end in RecursionError).
    """
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise FileFormatError(f"{source}: line {lineno}: not JSON ({exc.msg})") from None
    except RecursionError:
        raise FileFormatError(f"{source}: line {lineno}: JSON nested too deep") from None


def load_json_file(path: str | os.PathLike, kind: str) -> dict:
    """A JSON object from ``path`` (a sidecar), with every failure naming the file.

    Raises
    ------
    FileFormatError
        Missing, over 64 MB, not UTF-8, invalid or nested too deep, or not an object.
    """
    p = Path(path)
    if not os.path.lexists(p):
        raise FileFormatError(f"{p}: no such file (the {kind})")
    if check_regular(p, kind).st_size > MAX_JSON_BYTES:
        raise FileFormatError(f"{p}: over {MAX_JSON_BYTES // 1024**2} MB; not a {kind}")
    try:
        text = read_input_bytes(p, MAX_JSON_BYTES, kind).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise FileFormatError(f"{p}: not UTF-8 text (byte {exc.start})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise FileFormatError(f"{p}: line {exc.lineno}: invalid JSON ({exc.msg})") from None
    except RecursionError:
        raise FileFormatError(f"{p}: nested too deep to be a {kind}") from None
    if not isinstance(data, dict):
        raise FileFormatError(f"{p}: expected a JSON object (the {kind}), got {type(data).__name__}")
    return data
