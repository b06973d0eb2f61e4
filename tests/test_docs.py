"""The documentation site: it builds with ``mkdocs build --strict`` (every page in the nav, every link and every
API entry resolved, no warning), and every shell block on its pages runs as written or says why not, by the
README's rules (``tools/readme.py``). A page's runnable block makes its own inputs: the pages run in a fresh
folder, without the README's outputs."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
from readme import environment, match_output, readme_blocks, run_block, unignored  # noqa: E402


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


def test_every_pages_blocks_parse_and_every_skip_gives_a_reason():
    seen = 0
    for page in _nav_pages():
        for block in readme_blocks(page.read_text()):
            seen += 1
            assert block.skip is None or block.skip.strip(), f"{page.name} line {block.line}"
            assert all(reason.strip() for _, reason in block.skipped)
    assert seen >= 8


PAGES_WITH_BLOCKS = [p for p in _nav_pages() if any(not b.skip for b in readme_blocks(p.read_text()))]


@pytest.mark.slow
@pytest.mark.parametrize("page", PAGES_WITH_BLOCKS, ids=[p.name for p in PAGES_WITH_BLOCKS])
def test_a_pages_shell_blocks_run_as_written_and_print_what_it_shows(page, tmp_path):
    """The page's blocks, in order, in a fresh folder of their own; each output block shown must match what the
    commands print (numbers masked), as the README's (``python tools/readme.py --readme docs/PAGE --update``
    regenerates them)."""
    env = environment()
    for block in readme_blocks(page.read_text()):
        if block.skip:
            continue
        runs, printed, failure = run_block(block, tmp_path, env)
        assert not failure, f"{page.name} line {block.line}: {failure}"
        shown = [(block.line, block.output, printed)] if block.output else []
        shown += [(span[0], text, next(r.output for r in runs if cmd in r.command))
                  for cmd, span, text in block.excerpts]
        for line, text, out in shown:
            _, missing = match_output(text, out)
            assert not missing, f"{page.name} line {line}: shown but not printed: {missing}"
    # what the page's commands wrote is ignored by git, for a user who runs them in the repository's root
    if shutil.which("git") is not None:
        assert unignored(tmp_path) == []
