"""The documentation site: it builds with ``mkdocs build --strict`` (every page in the nav, every link and every
API entry resolved, no warning), and every shell block on its pages runs as written or says why not, by the
README's rules (``tools/readme.py``). A page's runnable block makes its own inputs: the pages run in a fresh
folder, without the README's outputs."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
from readme import environment, readme_blocks, run_block  # noqa: E402


def _nav_pages() -> list[Path]:
    nav = yaml.safe_load((ROOT / "mkdocs.yml").read_text())["nav"]
    return [ROOT / "docs" / next(iter(item.values())) for item in nav]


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


def test_every_pages_shell_blocks_run_as_written_or_give_a_reason(tmp_path):
    seen = 0
    for page in _nav_pages():
        for block in readme_blocks(page.read_text()):
            seen += 1
            assert block.skip is None or block.skip.strip(), f"{page.name} line {block.line}"
            assert all(reason.strip() for _, reason in block.skipped)
            if block.skip:
                continue
            runs, printed, failure = run_block(block, tmp_path, environment())
            assert not failure, f"{page.name} line {block.line}: {failure}"
    assert seen >= 1  # the experiments' list on benchmarks.md at least
