"""The documentation site: it builds with ``mkdocs build --strict`` (every page in the nav, every link and every
API entry resolved, no warning), and every shell block on its pages runs as written or says why not, by the
README's rules (``tools/readme.py``). A page's runnable block makes its own inputs: the pages run in a fresh
folder, without the README's outputs."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
from readme import copy_inputs, environment, match_output, page_inputs, readme_blocks, run_block, unignored  # noqa: E402


def _nav_pages() -> list[Path]:
    """The site's pages in the nav's order (sections walked)."""
    def walk(items):
        for item in items:
            value = next(iter(item.values()))
            if isinstance(value, list):
                yield from walk(value)
            else:
                yield ROOT / "docs" / value

    return list(walk(yaml.safe_load((ROOT / "mkdocs.yml").read_text())["nav"]))


def test_the_site_builds_strictly_with_every_page(tmp_path):
    pytest.importorskip("mkdocs", reason="the docs extra")
    run = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d", str(tmp_path / "site")],
                         cwd=ROOT, capture_output=True, text=True, env={**environment(), "NO_MKDOCS_2_WARNING": "1"})
    assert run.returncode == 0, run.stdout + run.stderr
    for page in _nav_pages():
        out = tmp_path / "site" / ("index.html" if page.stem == "index" else f"{page.stem}/index.html")
        assert out.is_file(), out
    api = (tmp_path / "site" / "api" / "index.html").read_text()
    assert "Localizes images of one site" in api and "Space resection" in api  # the docstrings, rendered
    # every page of docs/ is in the nav (strict mode only warns of the others)
    assert sorted(p.name for p in (ROOT / "docs").glob("*.md")) == sorted(p.name for p in _nav_pages())


def test_every_figure_a_page_shows_is_there_and_every_figure_there_is_shown():
    import re

    shown = {m for page in _nav_pages() for m in re.findall(r"!\[[^\]]*\]\((figures/[\w.-]+\.png)\)", page.read_text())}
    there = {f"figures/{p.name}" for p in (ROOT / "docs" / "figures").glob("*.png")}
    assert shown == there
    # the seeds page names, beside each figure, the experiment that drew it; tools/seed_figures.py runs those
    from seed_figures import SHOWN

    text = (ROOT / "docs" / "seeds.md").read_text()
    drawn = set(re.findall(r"\(`([a-z0-9-]+)`\)$", text, re.M))
    assert drawn == set(SHOWN)


@pytest.mark.slow
def test_the_seed_figures_tool_runs_an_experiment_and_copies_its_figures(tmp_path, capsys):
    from seed_figures import main

    assert main(["coded-weights", "--work", str(tmp_path / "work"), "--figures", str(tmp_path / "figs")]) == 0
    made = sorted(p.name for p in (tmp_path / "figs").iterdir())
    assert made == ["coded_weights_fig10.png", "coded_weights_fig11.png"]
    assert (tmp_path / "work" / "coded-weights.json").is_file()
    assert "coded-weights" in capsys.readouterr().out
    assert main(["no-such-experiment", "--work", str(tmp_path / "work"), "--figures", str(tmp_path / "figs")]) == 1


def test_every_pages_blocks_parse_and_every_skip_gives_a_reason():
    seen = 0
    for page in _nav_pages():
        for block in readme_blocks(page.read_text()):
            seen += 1
            assert block.skip is None or block.skip.strip(), f"{page.name} line {block.line}"
            assert all(reason.strip() for _, reason in block.skipped)
    assert seen >= 8


PAGES_WITH_BLOCKS = [p for p in _nav_pages() if any(not b.skip for b in readme_blocks(p.read_text()))]

# A block that only makes inputs (``indoorpose demo --quiet``, ``indoorpose simulate walk ...``), as several pages
# begin, runs once per test run: the first test process to reach it runs it in a folder shared by the run's processes
# (pytest-xdist's workers), and every page that begins the same way gets a copy of that folder (and its printout)
_MADE_WAIT_S = 900.0


def _makes_inputs(block) -> bool:
    return bool(block.commands) and not block.skipped and block.exit == 0 and all(
        c.startswith(("indoorpose demo", "indoorpose simulate ")) for c in block.commands)


def _shared_cache(tmp_path_factory) -> Path:
    """A folder this run's test processes share: the parent of a pytest-xdist worker's base folder (each run has its
    own), or the base folder itself in a run of one process."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


def _made_by_the_run(block, env, cache: Path):
    """The folder and printout of ``block`` run once for this run's processes: ``(folder, printed, failure)``.

    The process whose ``mkdir`` of ``<key>.claim`` succeeds runs it and then writes ``<key>.done`` (or ``<key>.failed``
    with the reason); the others wait for either."""
    key = hashlib.sha1("\n".join(block.commands).encode()).hexdigest()[:16]
    made, done, failed = cache / f"made-{key}", cache / f"made-{key}.done", cache / f"made-{key}.failed"
    try:
        (cache / f"made-{key}.claim").mkdir()
    except FileExistsError:
        deadline = time.monotonic() + _MADE_WAIT_S
        while not (done.exists() or failed.exists()):
            if time.monotonic() > deadline:
                return None, "", f"waited {_MADE_WAIT_S:.0f} s for another test process to run {block.commands}"
            time.sleep(0.2)
    else:
        made.mkdir()
        runs, printed, failure = run_block(block, made, env)
        target = failed if failure else done
        target.with_suffix(".tmp").write_text(failure or printed)
        target.with_suffix(".tmp").replace(target)
    if failed.exists():
        return None, "", failed.read_text()
    return made, done.read_text(), None


def _run(block, folder: Path, env, cache: Path):
    """``run_block``, or what the same input-making block printed and wrote when this run ran it, copied into
    ``folder``."""
    if not _makes_inputs(block):
        return run_block(block, folder, env)
    made, printed, failure = _made_by_the_run(block, env, cache)
    if failure:
        return [], printed, failure
    for item in made.iterdir():
        (shutil.copytree if item.is_dir() else shutil.copyfile)(item, folder / item.name)
    return [], printed, None


@pytest.mark.slow
@pytest.mark.parametrize("page", PAGES_WITH_BLOCKS, ids=[p.name for p in PAGES_WITH_BLOCKS])
def test_a_pages_shell_blocks_run_as_written_and_print_what_it_shows(page, tmp_path, tmp_path_factory):
    """The page's blocks, in order, in a fresh folder of their own; each output block shown must match what the
    commands print (numbers masked), as the README's (``python tools/readme.py --readme docs/PAGE --update``
    regenerates them)."""
    env = environment()
    missing = copy_inputs(page_inputs(page.read_text()), tmp_path)
    if missing:
        pytest.skip(f"{page.name} reads {', '.join(map(str, missing))} (a real photo, not part of the repository)")
    cache = _shared_cache(tmp_path_factory)
    for block in readme_blocks(page.read_text()):
        if block.skip:
            continue
        runs, printed, failure = _run(block, tmp_path, env, cache)
        assert not failure, f"{page.name} line {block.line}: {failure}"
        shown = [(block.line, block.output, printed)] if block.output else []
        shown += [(span[0], text, next(r.output for r in runs if cmd in r.command))
                  for cmd, span, text in block.excerpts]
        for line, text, out in shown:
            _, missing = match_output(text, out)
            assert not missing, f"{page.name} line {line}: shown but not printed: {missing}"
    # what the page's commands wrote is ignored by git, for a user who runs them in the repository's root
    if shutil.which("git") is not None:
        assert unignored(tmp_path) == []  # (the files a user downloads for a page too)
