"""Parsing helpers the text formats share: numbered data lines, numbers with their line in errors, quaternions."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from indoorpose._io import FileFormatError, excerpt

__all__ = ["numbers", "check_quaternions", "data_lines"]


def numbers(path, n: int, line: str, sep: str | None, count: int, what: str) -> list[float]:
    fields = line.split(sep)
    try:
        vals = [float(v) for v in fields]
    except ValueError:
        raise FileFormatError(f"{path}: line {n}: not numbers: {excerpt(line.strip(), 80, False)}") from None
    if len(vals) < count or (sep is None and len(vals) != count):
        raise FileFormatError(f"{path}: line {n}: expected {count} values ({what}), got {len(vals)}")
    if not all(math.isfinite(v) for v in vals[:count]):
        raise FileFormatError(f"{path}: line {n}: values must be finite, got {excerpt(line.strip(), 120, False)}")
    return vals[:count]


def check_quaternions(path, q: NDArray[np.float64], lines: NDArray[np.int64], names: str, layout: str) -> None:
    norm = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(~((norm > 0.5) & (norm < 2.0)))
    if len(bad):
        raise FileFormatError(f"{path}: line {int(lines[bad[0]])}: quaternion {names} has norm {norm[bad[0]]:.3g}; "
                              f"a rotation's is 1 ({layout})")


def data_lines(path, text: str):
    for n, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if s and not s.startswith("#"):
            yield n, s
