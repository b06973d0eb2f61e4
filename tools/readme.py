"""Run the README as a new user would, and bring the outputs it shows up to date with the code.

    python tools/readme.py             # run every block in a fresh folder; list each command, its time
                                       # and the README output lines the run no longer prints
    python tools/readme.py --update    # the same, then rewrite the README's output blocks with this run's
                                       # numbers (one command regenerates every figure the README shows)
    python tools/readme.py --update --all   # the long blocks the tests leave out too (the full experiments,
                                            # about 2 hours on 2 cores)
    python tools/readme.py --readme docs/robot.md --update   # a page of the documentation site, in a folder
                                                             # of its own (tests/test_docs.py runs each so)

The README's shell blocks run in order in one folder. A command the tests cannot run says so at the end
of its line, ``# (not run by the tests: REASON)``; a whole block, with ``<!-- not run by the tests:
REASON -->`` on the line before it; ``<!-- exit N -->`` there states the exit status the block's last
command ends with (default 0). The Quick start's ``pip install ... &&`` is dropped (the package is
installed) and the test command is not run again. Python blocks (the Library snippet) run with
``python -c`` in the same folder.

An output block (a plain fenced block right after a shell block) is an excerpt of what the commands
print, in order: each of its lines must match a printed line once numbers are masked (``0.013`` and
``57`` both read ``#``) and runs of spaces are collapsed; a line that is only ``...`` stands for lines
left out, and a line ending in ``...`` for the rest of a printed line. ``--update`` replaces each
matched line with the printed one, so table widths and numbers come from the current code.
``tests/cli/test_readme.py`` runs the same blocks with the same rules.

A command may carry a here-document (``cat > map.yaml <<'EOF'`` up to ``EOF``). A page whose blocks read a file
the project cannot make (a real photo the user downloads) names it, relative to the repository's root, on a
``<!-- test inputs: PATH ... -->`` line; the runs copy it into their folder first.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["README", "Block", "CommandRun", "readme_blocks", "page_inputs", "copy_inputs", "tables", "template",
           "match_output", "unignored",
           "run_block", "update_readme"]

README = Path(__file__).resolve().parents[1] / "README.md"
SKIP_LINE = re.compile(r"#\s*\(not run by the tests: ([^)]*)\)")
SKIP_BLOCK = re.compile(r"<!--\s*not run by the tests:\s*(.*?)\s*-->")
EXIT = re.compile(r"<!--\s*exit (\d+)\s*-->")
OUTPUT_OF = re.compile(r"<!--\s*output of:\s*(.*?)\s*-->")
HEREDOC = re.compile(r"<<-?\s*'?\"?(\w+)'?\"?\s*$")  # `cat > f <<'EOF'`: the lines up to EOF are one command
INPUTS = re.compile(r"<!--\s*test inputs:\s*(.*?)\s*-->", re.S)
NUMBER = re.compile(r"[-+]?\d+(?:[.,]\d+)*(?:e[-+]?\d+)?")
# the plain progress lines a command prints when stderr is not a terminal (on a terminal: a bar that clears)
PROGRESS = re.compile(r"^.+?: +\d+ % \(\d+/\d+ [^)]*\), .* left$|^[^:\n]+: \d+ \S+, [\d.]+ \S+, [\d.]+ \S+/s$")


@dataclass
class Block:
    """One fenced block of the README that runs.

    Attributes
    ----------
    line : int
        README line of the opening fence (1-based).
    commands : list of str
        Shell commands (continuation lines joined), comments dropped.
    skipped : list of (str, str)
        Commands marked not to run, with the reason.
    skip : str or None
        Why the whole block does not run.
    exit : int
        Exit status of the block's last command.
    output : str or None
        The output block shown after it.
    output_span : (int, int) or None
        Its lines in the README (0-based, end exclusive).
    python : str or None
        The code of a Python block.
    excerpts : list of (str, (int, int), str)
        Output blocks shown further down for one of this block's commands (marked ``<!-- output of:
        COMMAND -->``): the command, the span, the text.
    """

    line: int
    commands: list[str]
    skipped: list[tuple[str, str]] = field(default_factory=list)
    skip: str | None = None
    exit: int = 0
    output: str | None = None
    output_span: tuple[int, int] | None = None
    python: str | None = None
    excerpts: list[tuple[str, tuple[int, int], str]] = field(default_factory=list)


@dataclass
class CommandRun:
    """One command as run: its text, seconds, exit status, what it printed, and the reason when it was
    not run."""

    command: str
    seconds: float | None
    status: int | None
    skipped: str | None = None
    output: str = ""


def readme_blocks(text: str) -> list[Block]:
    """The README's ``bash`` and ``python`` blocks with their markers and the output block after each."""
    lines = text.splitlines()
    blocks: list[Block] = []
    i = 0
    while i < len(lines):
        fence = lines[i].strip()
        before = "\n".join(lines[max(0, i - 2):i])
        of = OUTPUT_OF.search(before)
        if fence == "```" and of:  # an output shown apart from its block
            end = i + 1
            while lines[end].strip() != "```":
                end += 1
            owner = next((b for b in reversed(blocks) if any(of.group(1) in c for c in b.commands)), None)
            if owner is None:
                raise ValueError(f"README line {i + 1}: 'output of: {of.group(1)}' names no command above it")
            owner.excerpts.append((of.group(1), (i + 1, end), "\n".join(lines[i + 1:end])))
            i = end + 1
            continue
        if fence not in ("```bash", "```python"):
            i += 1
            continue
        j = i + 1
        while lines[j].strip() != "```":
            j += 1
        body = lines[i + 1:j]
        m = SKIP_BLOCK.search(before)
        if fence == "```python":
            b = Block(i + 1, [], python="\n".join(body), skip=m.group(1) if m else None)
        else:
            cmds, skipped, cur = [], [], ""
            heredoc = None  # the terminator of a here-document being read: its lines join the command
            for raw in body:
                if heredoc is not None:
                    cur += raw + "\n"
                    if raw.strip() == heredoc:
                        cmds.append(cur.rstrip("\n"))
                        cur, heredoc = "", None
                    continue
                h = HEREDOC.search(raw)
                if h and not raw.lstrip().startswith("#"):
                    cur, heredoc = cur + raw + "\n", h.group(1)
                    continue
                if raw.rstrip().endswith("\\"):
                    cur += raw.rstrip()[:-1] + " "
                    continue
                cmd = (cur + raw).strip()
                cur = ""
                if not cmd or cmd.startswith("#"):
                    continue
                s = SKIP_LINE.search(cmd)
                (skipped.append((cmd, s.group(1))) if s else cmds.append(cmd))
            b = Block(i + 1, cmds, skipped, skip=m.group(1) if m else None)
            e = EXIT.search(before)
            b.exit = int(e.group(1)) if e else 0
            k = j + 1
            while k < len(lines) and not lines[k].strip():
                k += 1
            if k < len(lines) and lines[k].strip() == "```":
                end = k + 1
                while lines[end].strip() != "```":
                    end += 1
                b.output = "\n".join(lines[k + 1:end])
                b.output_span = (k + 1, end)
        blocks.append(b)
        i = j + 1
    return blocks


def page_inputs(text: str) -> list[Path]:
    """The files a page's blocks read that the project cannot make (a real photo a user downloads, where the tests
    have no network), named on ``<!-- test inputs: PATH ... -->`` lines, relative to the repository's root; the
    runs copy them into the work folder first."""
    return [README.parent / name for m in INPUTS.finditer(text) for name in m.group(1).split()]


def copy_inputs(files: list[Path], workdir: Path) -> list[Path]:
    """Copy ``files`` into ``workdir``; returns those that do not exist (nothing is copied then)."""
    missing = [f for f in files if not f.is_file()]
    if not missing:
        for f in files:
            shutil.copyfile(f, Path(workdir) / f.name)
    return missing


def _message(line: str) -> bool:
    """A line a command prints after its table ("odo.tum: 8 poses", "wrote ...", "fx, fy within ..."), not a row."""
    return bool(re.match(r"^\S+:\s", line)) or line.startswith(("wrote ", "note:", "warning:")) or \
        bool(re.match(r"^\S+, ", line))


def tables(text: str) -> list[tuple[list[str], int | None]]:
    """(columns, number of rows) of each table in ``text``: a header line, a line of dashes, rows
    (None when the rows end in a ``...`` line: some were left out)."""
    lines = text.splitlines()
    out = []
    for k in range(1, len(lines)):
        if re.fullmatch(r"[-\s]+", lines[k]) and "--" in lines[k] and lines[k - 1].strip():
            rows: int | None = 0
            for r in lines[k + 1:]:
                if not r.strip() or re.fullmatch(r"[-\s]+", r) or _message(r):
                    break
                if r.strip() == "...":
                    rows = None
                    break
                rows += 1
            out.append((lines[k - 1].split(), rows))
    return out


def template(line: str) -> str:
    """``line`` with every number masked as ``#``, runs of dashes (a table's rule) and of spaces collapsed:
    its shape."""
    return " ".join(re.sub(r"-{2,}", "--", NUMBER.sub("#", line)).split())


def match_output(shown: str, printed: str) -> tuple[list[str], list[str]]:
    """Match the README's output excerpt against what the commands printed.

    Parameters
    ----------
    shown : str
        The output block of the README.
    printed : str
        The commands' stdout and stderr, as they came.

    Returns
    -------
    updated : list of str
        The excerpt's lines with each matched line replaced by the printed one (numbers and widths of
        the current code); ``...`` lines kept, unmatched lines kept as they were.
    missing : list of str
        The excerpt's lines that match no printed line.
    """
    out_lines = printed.splitlines()
    shapes = [template(x) for x in out_lines]
    pos, updated, missing = 0, [], []
    shown_lines = shown.splitlines()
    for i, line in enumerate(shown_lines):
        if line.strip() in ("", "..."):
            updated.append(line)
            continue
        prefix = line.rstrip().endswith("...")
        want = template(line.rstrip()[:-3]) if prefix else template(line)
        if i and shown_lines[i - 1].strip() == "..." and not prefix:
            # after a gap, the k lines shown of this shape are the last ones before the next line shown
            # (the tail of a table before its blank line or summary)
            k = 1
            while i + k < len(shown_lines) and template(shown_lines[i + k]) == want:
                k += 1
            anchor = len(out_lines)
            if i + k < len(shown_lines) and shown_lines[i + k].strip() != "...":
                nxt = template(shown_lines[i + k])
                anchor = next((j for j in range(pos, len(out_lines)) if shapes[j] == nxt), anchor)
            same = [j for j in range(pos, anchor) if shapes[j] == want]
            if len(same) >= k:
                pos = same[-k]

        def fits(k: int) -> bool:
            return shapes[k].startswith(want) if prefix else shapes[k] == want

        hit = next((k for k in range(pos, len(out_lines)) if fits(k)), None)
        if hit is None:  # stdout and stderr may interleave differently: anywhere in the output
            hit = next((k for k in range(len(out_lines)) if fits(k)), None)
        if hit is None:
            missing.append(line)
            updated.append(line)
            continue
        pos = hit + 1
        if prefix:
            n_tokens = len(line.rstrip()[:-3].split())
            kept = out_lines[hit].split()[:n_tokens]
            lead = out_lines[hit][:len(out_lines[hit]) - len(out_lines[hit].lstrip())]
            updated.append(lead + " ".join(kept) + " ...")
        else:
            updated.append(out_lines[hit].rstrip())
    return updated, missing


def environment() -> dict[str, str]:
    """The commands' environment: this Python's scripts first on PATH, no display, unbuffered output (so
    that stdout and stderr interleave as on a terminal)."""
    env = dict(os.environ)
    env["PATH"] = os.path.dirname(sys.executable) + os.pathsep + env.get("PATH", "")
    env.setdefault("MPLBACKEND", "Agg")
    env["PYTHONUNBUFFERED"] = "1"
    return env


def run_block(block: Block, workdir: Path, env: dict[str, str] | None = None,
              timeout_s: float = 1500) -> tuple[list[CommandRun], str, str | None]:
    """Run one block's commands in ``workdir``, in order, stopping at the first unexpected exit status.

    Returns
    -------
    runs : list of CommandRun
        Every command of the block, run or skipped.
    printed : str
        What the commands printed (stdout and stderr together, as a terminal shows them: without the
        progress lines, which a terminal shows as a bar that clears).
    failure : str or None
        What went wrong, or None when every command ended as the README says.
    """
    env = env or environment()
    runs: list[CommandRun] = []
    printed = ""
    if block.python is not None:
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-c", block.python], cwd=workdir, env=env, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True, timeout=timeout_s)
        runs.append(CommandRun("python: Library snippet", time.perf_counter() - t0, r.returncode))
        fail = None if r.returncode == 0 else f"the Python snippet failed:\n{r.stdout[-4000:]}"
        return runs, r.stdout, fail
    for cmd in block.commands:
        if "pytest" in cmd.split("#")[0]:
            runs.append(CommandRun(cmd, None, None, "the test command itself"))
            continue
        # the package is installed already (this is its test run): `pip install X && rest` runs the rest
        run = re.sub(r"^pip install [^&]+&& ", "", cmd)
        t0 = time.perf_counter()
        r = subprocess.run(["bash", "-c", run], cwd=workdir, env=env, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True, timeout=timeout_s)
        took = time.perf_counter() - t0
        out = "".join(x for x in r.stdout.splitlines(keepends=True) if not PROGRESS.match(x.rstrip("\n")))
        printed += out
        runs.append(CommandRun(cmd, took, r.returncode, output=out))
        expected = block.exit if cmd == block.commands[-1] else 0
        if r.returncode != expected:
            return runs, printed, (f"`{cmd}` exited {r.returncode} (expected {expected}) after {took:.0f} s\n"
                                   f"{r.stdout[-4000:]}")
    runs += [CommandRun(cmd, None, None, reason) for cmd, reason in block.skipped]
    return runs, printed, None


def unignored(folder: Path) -> list[str]:
    """The names at the top of ``folder`` (a run's folder) that the repository's ``.gitignore`` does not ignore: what
    a user who ran the commands in the repository's root would see as untracked (``git check-ignore``)."""
    names = [p.name + ("/" if p.is_dir() else "") for p in sorted(Path(folder).iterdir())]
    out = subprocess.run(["git", "check-ignore", "--no-index", "--stdin"], input="\n".join(names),
                         cwd=README.parent, capture_output=True, text=True).stdout.split()
    return [n for n in names if n not in out]


def update_readme(text: str, replacements: dict[str, str]) -> tuple[str, list[str]]:
    """``text`` with each output block's old content replaced by its new content.

    Returns
    -------
    text : str
    lost : list of str
        Old contents not found exactly once inside a fenced block (edited meanwhile): left as they are.
    """
    lost = []
    for old, new in replacements.items():
        fenced = f"```\n{old}\n```"
        if text.count(fenced) != 1:
            lost.append(old)
            continue
        text = text.replace(fenced, f"```\n{new}\n```")
    return text, lost


def main(argv: list[str] | None = None) -> int:
    """Run the README's blocks; with ``--update`` rewrite its output blocks. Exit 1 when a block fails."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--update", action="store_true", help="rewrite the README's output blocks with this run's")
    ap.add_argument("--workdir", metavar="DIR", help="run in DIR (default: a new temporary folder)")
    ap.add_argument("--all", action="store_true",
                    help="also run the blocks marked 'not run by the tests' (the full experiments)")
    ap.add_argument("--readme", default=str(README), metavar="README.md")
    args = ap.parse_args(argv)
    path = Path(args.readme)
    text = path.read_text()
    work = Path(args.workdir or tempfile.mkdtemp(prefix="readme_"))
    work.mkdir(parents=True, exist_ok=True)
    env = environment()
    missing = copy_inputs(page_inputs(text), work)
    if missing:
        print(f"{path.name} reads {', '.join(map(str, missing))}, which is not here", file=sys.stderr)
        return 1
    replacements: dict[str, str] = {}  # an output block's old text -> its new text
    failed = False
    total = 0.0
    print(f"running the README's blocks in {work}", file=sys.stderr)
    for b in readme_blocks(text):
        if b.skip and not args.all:
            for cmd in b.commands + [c for c, _ in b.skipped] or ["python: Library snippet"]:
                print(f"    skip  L{b.line:<4d} {cmd}  ({b.skip})", flush=True)
            continue
        runs, printed, failure = run_block(b, work, env)
        for r in runs:
            if r.skipped:
                print(f"    skip  L{b.line:<4d} {r.command}  ({r.skipped})", flush=True)
            else:
                total += r.seconds
                print(f"{r.seconds:6.1f} s  L{b.line:<4d} {r.command}", flush=True)
        if failure:
            print(f"README line {b.line}: {failure}", file=sys.stderr)
            failed = True
            break
        shown = [(b.output_span, b.output, printed)] if b.output is not None else []
        shown += [(span, excerpt, next(r.output for r in runs if cmd in r.command))
                  for cmd, span, excerpt in b.excerpts]
        for span, excerpt, out in shown:
            updated, missing = match_output(excerpt, out)
            for line in missing:
                print(f"README line {span[0]}: shown but not printed: {line}", file=sys.stderr)
            replacements[excerpt] = "\n".join(updated)
    print(f"{total:6.1f} s  in all", flush=True)
    if args.update and not failed:
        current = path.read_text()  # edits made while the run went on are kept
        new, lost = update_readme(current, replacements)
        for old in lost:
            print(f"not updated (the README changed there during the run): {old.splitlines()[0][:80]}",
                  file=sys.stderr)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(new)
        os.replace(tmp, path)
        print(f"wrote {path} ({sum(a != b for a, b in zip(new.splitlines(), current.splitlines()))} lines changed)",
              file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
