"""CSV files the project reads (site maps, sensor streams, odometry, trajectories): rows whose errors
name the file and line, and headers checked for repeated columns."""

from __future__ import annotations

import csv
from typing import Iterable, Iterator

from indoorpose._io.errors import FileFormatError, excerpt

__all__ = ["csv_rows", "csv_header"]


def csv_rows(lines: Iterable[str], source: str, first_line: int = 1) -> Iterator[tuple[int, list[str]]]:
    """``(line number, fields)`` for each row of ``lines`` (``csv.reader``).

    A malformed row (a field over the ``csv`` module's size limit, a stray quote) is a
    :class:`FileFormatError` naming ``source`` and the line, not a ``csv.Error``.

    Parameters
    ----------
    lines : iterable of str
    source : str
        The file's name, for messages.
    first_line : int
        The line number of the first of ``lines``.
    """
    reader = csv.reader(lines)
    while True:
        try:
            row = next(reader)
        except StopIteration:
            return
        except csv.Error as exc:
            raise FileFormatError(f"{source}: line {first_line + reader.line_num - 1}: {exc}") from None
        yield first_line + reader.line_num - 1, row


def csv_header(fields: list[str], source: str, line: int = 1) -> list[str]:
    """The header's column names, stripped and lower-cased; a column named twice is refused."""
    names = [f.strip().lower() for f in fields]
    seen: set[str] = set()
    for name in names:
        if name in seen and name:
            raise FileFormatError(f"{source}: line {line}: column {excerpt(name, 30)} appears twice in the header")
        seen.add(name)
    return names
