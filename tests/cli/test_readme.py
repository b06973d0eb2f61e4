"""The README is run: every shell block, in order, in one fresh folder, as a new user would.

The rules (skip markers, exit statuses, output excerpts) are those of ``tools/readme.py``, which runs
the same blocks and, with ``--update``, regenerates the outputs the README shows. Here each output
block must match what the commands print: every shown line (numbers masked) appears in the output, in
order, and every table shown has the columns and the number of rows printed.
"""

from __future__ import annotations

import re
import shutil
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))
from readme import README, environment, match_output, readme_blocks, run_block, tables, template, unignored  # noqa: E402

# the blocks run in order in one folder (a later block reads what an earlier one wrote): one test process runs
# them (ONE_PROCESS in tests/conftest.py); a block whose selected predecessors ran elsewhere fails saying so


def test_the_readme_blocks_parse_and_every_skip_gives_a_reason():
    blocks = readme_blocks(README.read_text())
    assert len(blocks) >= 1 and any("indoorpose demo" in c for b in blocks for c in b.commands)
    for b in blocks:
        assert b.skip is None or b.skip.strip()
        assert all(reason.strip() for _, reason in b.skipped)


def _slug(heading: str) -> str:
    """A heading's anchor as GitHub and MkDocs' toc both make it (lower case, punctuation dropped, spaces to -)."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def test_the_readme_is_short_and_every_link_reaches_its_page_and_heading():
    text = README.read_text()
    assert len(text.splitlines()) < 200  # what it is, the two commands, the path in ten steps, where to go next
    links = re.findall(r"\]\(((?:docs/)?[\w.-]+\.md)(?:#([\w-]+))?\)", text)
    assert len(links) >= 20
    for page, anchor in links:
        path = README.parent / page
        assert path.is_file(), page
        if anchor:
            headings = {_slug(h) for h in re.findall(r"^#+ (.+)$", path.read_text(), re.M)}
            assert anchor in headings, f"{page}#{anchor}: no such heading"
    steps = re.findall(r"^(\d+)\. ", text.split("## From a camera", 1)[1].split("\n## ", 1)[0], re.M)
    assert steps == [str(k) for k in range(1, 11)]


def test_here_documents_are_one_command():
    text = "```bash\ncat > m.yaml <<'EOF'\nmarkers:\n  - {id: 0}  # a comment kept\nEOF\nindoorpose x \\\n  --y\n```\n"
    (block,) = readme_blocks(text)
    heredoc = "cat > m.yaml <<'EOF'\nmarkers:\n  - {id: 0}  # a comment kept\nEOF"
    assert block.commands == [heredoc, "indoorpose x    --y"]


def test_a_table_is_found_with_its_columns_and_rows():
    text = "x\n  a  b\n----  ----\n  1  2\n  3  4\n\nafter\n"
    assert tables(text) == [(["a", "b"], 2)]
    text = "  a  b\n----  ----\n  1  2\nout.csv: 2 rows\nwrote out.csv\n"
    assert tables(text) == [(["a", "b"], 1)]
    assert tables("  a  b\n----  ----\n  1  2\n...\n") == [(["a", "b"], None)]


def test_progress_lines_are_recognised():
    from readme import PROGRESS

    for line in ("locate:  86 % (6/7 img), 2 s, 2.7 img/s, about 0 s left", "track: 40 frame, 3 s, 12.0 frame/s",
                 "survey: detecting: 100 % (76/76 img), 5 s, 15.9 img/s, about 0 s left"):
        assert PROGRESS.match(line)
    for line in ("survey: placing 73 cameras (8 s)", "demo_out/x.png: ok", "44 markers (3 control) from 73 images"):
        assert not PROGRESS.match(line)


def test_output_excerpts_match_by_shape_and_take_the_new_numbers():
    printed = "progress: 50 %\n  a      b\n---  -----\n  1  0.250\n  2  10.125\nwrote x.csv (3.2 s)\n" \
              "worst: p1 0.5 px, p2 0.4 px, p3 0.1 px\n"
    shown = "  a     b\n---  ----\n  1  0.20\n...\nwrote x.csv (1.0 s)\nworst: p1 0.3 px, ...\n"
    updated, missing = match_output(shown, printed)
    assert missing == []
    assert updated == ["  a      b", "---  -----", "  1  0.250", "...", "wrote x.csv (3.2 s)", "worst: p1 0.5 px, ..."]
    assert template("x 0.25 y  -3") == "x # y #"
    updated, missing = match_output("failed: no markers\n", printed)
    assert missing == ["failed: no markers"]
    # after a gap the rows shown are the table's last ones
    rows = "".join(f"row {k} {k * 1.5}\n" for k in range(1, 4)) + "row 4 6.0 control\n" + \
        "".join(f"row {k} {k * 1.5}\n" for k in range(5, 8)) + "\ndone\n"  # a row of another shape within
    updated, missing = match_output("row 1 0.1\nrow 2 0.2\n...\nrow 8 0.8\nrow 9 0.9\n\ndone\n", rows)
    assert missing == [] and updated == ["row 1 1.5", "row 2 3.0", "...", "row 6 9.0", "row 7 10.5", "", "done"]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("readme")


_BLOCKS = readme_blocks(README.read_text())
_STATE: dict[str, str] = {}
_RAN: set[int] = set()


@pytest.mark.parametrize("block", _BLOCKS, ids=[f"line{b.line}" for b in _BLOCKS])
@pytest.mark.slow
def test_readme_block_runs_as_written(block, workdir, request):
    if block.skip:
        pytest.skip(block.skip)
    if _STATE.get("failed"):
        pytest.skip(f"an earlier block failed ({_STATE['failed']}); later ones need its outputs")
    selected = {item.callspec.id for item in request.session.items
                if getattr(item, "originalname", None) == "test_readme_block_runs_as_written"}
    missed = [b.line for b in _BLOCKS if b.line < block.line and not b.skip and f"line{b.line}" in selected
              and b.line not in _RAN]
    if missed:
        pytest.fail(f"README line {block.line}: the blocks before it (lines {missed}) ran in another test process; "
                    "they must run in one, in order (-n0, or the file in ONE_PROCESS of tests/conftest.py)")
    _RAN.add(block.line)
    runs, printed, failure = run_block(block, workdir, environment())
    for r in runs:
        print(f"   skip  {r.command}  ({r.skipped})" if r.skipped else f"{r.seconds:7.1f} s  {r.command}")
    if failure:
        _STATE["failed"] = f"README line {block.line}"
        pytest.fail(f"README line {block.line}: {failure}")
    shown = [(block.line, block.output, printed)] if block.output else []
    shown += [(span[0], text, next(r.output for r in runs if cmd in r.command)) for cmd, span, text in block.excerpts]
    for line, text, out in shown:
        _, missing = match_output(text, out)
        assert not missing, (f"README line {line}: shown but not printed (run `python tools/readme.py "
                             f"--update` after a change of output):\n" + "\n".join(missing)
                             + f"\n--- printed:\n{out[-3000:]}")
        got = tables(out)
        for cols, rows in tables(text):
            match = [g for g in got if g[0] == cols]
            assert match, f"README line {line}: no table with columns {cols} in the output:\n{out[-3000:]}"
            assert rows is None or any(g[1] == rows for g in match), (
                f"README line {line}: table {cols[:3]}... has {[g[1] for g in match]} rows, the README "
                f"shows {rows}")


@pytest.mark.slow
def test_what_the_readme_writes_is_ignored_by_git(workdir):
    if len(_RAN) < sum(1 for b in _BLOCKS if not b.skip) or _STATE.get("failed"):
        pytest.skip("the README's blocks did not all run in this process")
    if shutil.which("git") is None:
        pytest.skip("no git on this machine")
    assert unignored(workdir) == []
