"""The README is run: every shell block, in order, in one fresh folder, as a new user would.

The Quick start's ``pip install X &&`` is dropped (the package is installed already) and the test
command itself is not run again. Python blocks (the Library snippet) run too, with ``python -c`` in the same folder. A command the tests
cannot run says so in the README itself, at the end of its line:
``# (not run by the tests: REASON)``; a whole block, with ``<!-- not run by the tests: REASON -->``
on the line before it. ``<!-- exit N -->`` before a block states the exit status its commands end
with (default 0). When a block is followed by a plain block of output, the tables in it (a header
line, then a line of dashes) must appear in what the commands printed: the same columns and the
same number of rows.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
SKIP_LINE = re.compile(r"#\s*\(not run by the tests: ([^)]*)\)")
SKIP_BLOCK = re.compile(r"<!--\s*not run by the tests:\s*(.*?)\s*-->")
EXIT = re.compile(r"<!--\s*exit (\d+)\s*-->")


@dataclass
class Block:
    line: int
    commands: list[str]
    skipped: list[tuple[str, str]] = field(default_factory=list)
    skip: str | None = None
    exit: int = 0
    output: str | None = None
    python: str | None = None


def readme_blocks(text: str) -> list[Block]:
    """The README's ``bash`` blocks with their markers and the output block after each."""
    lines = text.splitlines()
    blocks: list[Block] = []
    i = 0
    while i < len(lines):
        if lines[i].strip() == "```python":
            j = i + 1
            while lines[j].strip() != "```":
                j += 1
            before = "\n".join(lines[max(0, i - 2):i])
            b = Block(i + 1, [], python="\n".join(lines[i + 1:j]))
            m = SKIP_BLOCK.search(before)
            b.skip = m.group(1) if m else None
            blocks.append(b)
            i = j + 1
            continue
        if lines[i].strip() == "```bash":
            before = "\n".join(lines[max(0, i - 2):i])
            j = i + 1
            body = []
            while lines[j].strip() != "```":
                body.append(lines[j])
                j += 1
            cmds, skipped, cur = [], [], ""
            for raw in body:
                if raw.rstrip().endswith("\\"):
                    cur += raw.rstrip()[:-1] + " "
                    continue
                cmd = (cur + raw).strip()
                cur = ""
                if not cmd or cmd.startswith("#"):
                    continue
                m = SKIP_LINE.search(cmd)
                (skipped.append((cmd, m.group(1))) if m else cmds.append(cmd))
            b = Block(i + 1, cmds, skipped)
            m = SKIP_BLOCK.search(before)
            b.skip = m.group(1) if m else None
            m = EXIT.search(before)
            b.exit = int(m.group(1)) if m else 0
            k = j + 1
            while k < len(lines) and not lines[k].strip():
                k += 1
            if k < len(lines) and lines[k].strip() == "```":
                end = k + 1
                while lines[end].strip() != "```":
                    end += 1
                b.output = "\n".join(lines[k + 1:end])
            blocks.append(b)
            i = j
        i += 1
    return blocks


def _message(line: str) -> bool:
    """A line a command prints after its table ("odo.tum: 8 poses", "wrote ...", "fx, fy within ..."), not a row."""
    return bool(re.match(r"^\S+:\s", line)) or line.startswith(("wrote ", "note:", "warning:")) or \
        bool(re.match(r"^\S+, ", line))


def tables(text: str) -> list[tuple[list[str], int | None]]:
    """(columns, number of rows) of each table in ``text``: a header line, a line of dashes, rows."""
    lines = text.splitlines()
    out = []
    for k in range(1, len(lines)):
        if re.fullmatch(r"[-\s]+", lines[k]) and "--" in lines[k] and lines[k - 1].strip():
            rows = 0
            for r in lines[k + 1:]:
                if not r.strip() or re.fullmatch(r"[-\s]+", r) or _message(r):
                    break
                if r.strip() == "...":  # rows left out of the README: the count is not checked
                    rows = None
                    break
                rows += 1
            out.append((lines[k - 1].split(), rows))
    return out


def test_the_readme_blocks_parse_and_every_skip_gives_a_reason():
    blocks = readme_blocks(README.read_text())
    assert len(blocks) >= 15
    for b in blocks:
        assert b.skip is None or b.skip.strip()
        assert all(reason.strip() for _, reason in b.skipped)


def test_a_table_is_found_with_its_columns_and_rows():
    text = "x\n  a  b\n----  ----\n  1  2\n  3  4\n\nafter\n"
    assert tables(text) == [(["a", "b"], 2)]
    text = "  a  b\n----  ----\n  1  2\nout.csv: 2 rows\nwrote out.csv\n"
    assert tables(text) == [(["a", "b"], 1)]
    assert tables("  a  b\n----  ----\n  1  2\n...\n") == [(["a", "b"], None)]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("readme")


_BLOCKS = readme_blocks(README.read_text())
_STATE: dict[str, str] = {}


@pytest.mark.parametrize("block", _BLOCKS, ids=[f"line{b.line}" for b in _BLOCKS])
def test_readme_block_runs_as_written(block, workdir):
    if block.skip:
        pytest.skip(block.skip)
    if _STATE.get("failed"):
        pytest.skip(f"an earlier block failed ({_STATE['failed']}); later ones need its outputs")
    env = dict(os.environ)
    env["PATH"] = os.path.dirname(sys.executable) + os.pathsep + env.get("PATH", "")
    env.setdefault("MPLBACKEND", "Agg")
    printed = ""
    if block.python is not None:
        r = subprocess.run([sys.executable, "-c", block.python], cwd=workdir, env=env, capture_output=True,
                           text=True, timeout=600)
        if r.returncode != 0:
            _STATE["failed"] = f"README line {block.line}"
            pytest.fail(f"README line {block.line}: the Python snippet failed:\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}")
        return
    for cmd in block.commands:
        if "pytest" in cmd.split("#")[0]:
            print(f"   skip  {cmd}  (the test command itself)")
            continue
        # the package is installed already (this is its test run): `pip install X && rest` runs the rest
        cmd = re.sub(r"^pip install \S+ && ", "", cmd)
        t0 = time.perf_counter()
        r = subprocess.run(["bash", "-c", cmd], cwd=workdir, env=env, capture_output=True, text=True, timeout=1500)
        took = time.perf_counter() - t0
        printed += r.stdout + r.stderr
        expected = block.exit if cmd == block.commands[-1] else 0
        if r.returncode != expected:
            _STATE["failed"] = f"README line {block.line}"
            pytest.fail(f"README line {block.line}: `{cmd}` exited {r.returncode} (expected {expected}) after "
                        f"{took:.0f} s\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}")
        print(f"{took:7.1f} s  {cmd}")
    if block.output:
        got = tables(printed)
        for cols, rows in tables(block.output):
            match = [g for g in got if g[0] == cols]
            assert match, f"README line {block.line}: no table with columns {cols} in the output:\n{printed[-3000:]}"
            assert rows is None or any(g[1] == rows for g in match), (f"README line {block.line}: table {cols[:3]}... has "
                                                      f"{[g[1] for g in match]} rows, the README shows {rows}")
    for cmd, reason in block.skipped:
        print(f"   skip  {cmd}  ({reason})")
