"""Tables and report text fit 120 columns and keep every cell (property tests on random tables)."""

from __future__ import annotations

import re

from hypothesis import given
from hypothesis import strategies as st

from indoorpose.tables import format_table, wrap_text

cell = st.text(alphabet="abcxyz0123456789.-%", min_size=1, max_size=70)


@given(st.integers(1, 25), st.integers(0, 6), st.data())
def test_every_line_fits_and_every_cell_is_kept(n_cols, n_rows, data):
    headers = [f"h{j}" + "x" * data.draw(st.integers(0, 12)) for j in range(n_cols)]
    headers[-1] = "reason" if n_cols > 1 else headers[-1]  # a free-text column: its long cells become notes
    rows = [[data.draw(cell) for _ in range(n_cols)] for _ in range(n_rows)]
    text = format_table(headers, rows, width=120, max_cell=48)
    assert max(len(line) for line in text.splitlines()) <= 120
    blocks = text.split("\n\n")
    tables = [b for b in blocks if not b.startswith("[")]
    notes = "".join("".join(b.split()) for b in blocks if b.startswith("["))  # without the wrapping
    # each block: header, dashes, one line per row; the key column in every block
    for b in tables:
        lines = b.splitlines()
        assert len(lines) == 2 + n_rows and set(lines[1]) <= {"-", " "}
        assert lines[0].split()[0] == headers[0]
    shown = [h for b in tables for h in b.splitlines()[0].split()]
    assert shown[0] == headers[0] and [h for h in shown if h != headers[0]] == headers[1:]
    for r in rows:
        for c in r:
            if len(c) > 48 and r.index(c) == n_cols - 1 and n_cols > 1:
                assert c in notes
            else:
                assert any(re.search(rf"(^|\s){re.escape(c)}(\s|$)", b) for b in tables)


def test_narrow_tables_are_left_as_they_were():
    assert format_table(["a", "bb"], [[1, 2], [10, "x"]]) == " a  bb\n--  --\n 1   2\n10   x"


def test_long_cells_of_free_text_become_numbered_notes_and_names_stay():
    text = format_table(["frame", "reason"], [[1, "ok"], [2, "failed: " + "no markers detected; " * 4]])
    table, notes = text.split("\n\n")
    assert table.splitlines()[-1].split() == ["2", "[1]"]
    assert notes.startswith("[1] failed: no markers detected;")
    path = "/data/site/2026-12-17/run3/left_camera/frames/000123.png"  # 56 characters, but a name: never cut
    assert format_table(["image", "status"], [[path, "ok"]]).splitlines()[-1] == path + "      ok"


@given(st.text(alphabet="abc def-/.,", min_size=0, max_size=400))
def test_wrapped_text_fits_and_keeps_the_words(text):
    out = wrap_text(text, 120)
    assert all(len(line) <= 120 for line in out.splitlines() if " " in line.strip())
    assert out.split() == text.split()  # no word cut, none lost
