"""Plain-text tables and report text that fit a terminal (120 columns).

Written here rather than taken from a library because the layout is small and fixed: right-aligned
columns under a header and a line of dashes (what the README shows and its test parses). A table wider
than the width is cut into blocks of columns that each fit, the first ``key_columns`` repeated in every
block, as pandas wraps a wide frame; in a free-text column (a reason, a note, a warning) a cell longer
than ``max_cell`` characters goes below the table as a numbered note and leaves its number in the cell.
"""

from __future__ import annotations

import textwrap
from typing import Iterable, Sequence

__all__ = ["WIDTH", "NOTE_COLUMNS", "format_table", "wrap_text"]

#: the terminal width every table and report line fits
WIDTH = 120


#: headers of free-text columns, whose long cells become notes below the table
NOTE_COLUMNS = ("reason", "note", "notes", "warning", "warnings", "tukey_rejected")


def format_table(headers: Sequence[str], rows: Iterable[Sequence[object]], width: int = WIDTH,
                 key_columns: int = 1, max_cell: int = 48, note_columns: Sequence[str] = NOTE_COLUMNS) -> str:
    """A plain-text table with right-aligned columns, no wider than ``width``.

    Parameters
    ----------
    headers : sequence of str
    rows : iterable of sequences
        Cells, turned into text with ``str``.
    width : int
        Widest line, characters.
    key_columns : int
        Columns repeated at the left of each block when the table is cut.
    max_cell : int
        Longer cells of the ``note_columns`` become notes ``[k] text`` below the table.
    note_columns : sequence of str
        Headers of the free-text columns (other cells, such as file names, are never cut).

    Returns
    -------
    str
        Lines joined by newlines (no trailing newline); blocks and notes separated by a blank line.
    """
    headers = [str(h) for h in headers]
    cells = [[str(c) for c in r] for r in rows]
    notes: list[str] = []
    free = {j for j, h in enumerate(headers) if h.lower() in note_columns}
    for r in cells:
        for j, c in enumerate(r):
            if j in free and len(c) > max_cell:
                notes.append(c)
                r[j] = f"[{len(notes)}]"
    widths = [len(h) for h in headers]
    for r in cells:
        widths = [max(w, len(c)) for w, c in zip(widths, r)]
    keys = list(range(min(key_columns, len(headers))))
    blocks, cur = [], list(keys)
    for j in range(len(keys), len(headers)):
        if len(cur) > len(keys) and sum(widths[k] + 2 for k in cur) + widths[j] > width:
            blocks.append(cur)
            cur = list(keys)
        cur.append(j)
    blocks.append(cur)
    parts = []
    for cols in blocks:
        lines = ["  ".join(headers[k].rjust(widths[k]) for k in cols),
                 "  ".join("-" * widths[k] for k in cols)]
        lines += ["  ".join(r[k].rjust(widths[k]) if k < len(r) else " " * widths[k] for k in cols) for r in cells]
        parts.append("\n".join(lines))
    if notes:
        parts.append("\n".join(textwrap.fill(f"[{k}] {n}", width, subsequent_indent="    ")
                               for k, n in enumerate(notes, 1)))
    return "\n\n".join(parts)


def wrap_text(text: str, width: int = WIDTH) -> str:
    """``text`` with every line longer than ``width`` wrapped at spaces, continuation lines indented by two
    spaces more than the line's own indent; shorter lines (tables among them) are left as they are, and a
    word longer than ``width`` (a path) is not cut."""
    out = []
    for line in text.splitlines():
        if len(line) <= width:
            out.append(line)
            continue
        indent = line[:len(line) - len(line.lstrip())]
        out.append(textwrap.fill(line.strip(), width, initial_indent=indent, subsequent_indent=indent + "  ",
                                 break_on_hyphens=False, break_long_words=False))  # a path stays whole
    return "\n".join(out)
