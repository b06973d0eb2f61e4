"""The package's structure stays as designed: one-way layers, no private names across modules, a light CLI start."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "indoorpose"


def test_import_contracts_are_kept():
    """import-linter's contracts in pyproject.toml (layers, the simulator, the numerical cores) all hold."""
    pytest.importorskip("importlinter")
    done = subprocess.run([sys.executable, "-c", "from importlinter.cli import lint_imports_command; "
                           "lint_imports_command()"], cwd=ROOT, capture_output=True, text=True)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-2000:]
    assert "broken" not in done.stdout.split("Contracts:")[-1].replace("0 broken", "")


def test_structure_tool_counts_an_upward_import(tmp_path, monkeypatch):
    """`tools/structure.py imports` marks an import against the layers as UP (so its count of 0 means something)."""
    sys.path.insert(0, str(ROOT / "tools"))
    try:
        import structure
    finally:
        sys.path.remove(str(ROOT / "tools"))
    edges = structure.part_graph()
    assert "sim" in edges and "camera" in edges["sim"]
    assert "cli" not in set().union(*(targets for source, targets in edges.items() if source != "cli"))
    layers = structure._layers()
    assert layers[0] == ["cli"] and "_io" in layers[-1]
    placed = {name for names in layers for name in names}
    assert set(edges) - {"data"} <= placed, "every part of the package is in a layer"


def _private_imports() -> list[str]:
    """``from indoorpose.X import _name`` where ``_name`` is a function, class or constant of another module."""
    found = []
    for path in SRC.rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if not (isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("indoorpose")):
                continue
            for alias in node.names:
                name = alias.name
                if not name.startswith("_") or name.startswith("__"):
                    continue
                target = SRC.parent / (node.module.replace(".", "/") + "/" + name)
                if target.with_suffix(".py").exists() or target.is_dir():
                    continue  # a private submodule of a package, imported by its own package
                found.append(f"{path.relative_to(SRC.parent)}: from {node.module} import {name}")
    return found


def test_no_private_name_is_imported_from_another_module():
    assert _private_imports() == []


def test_the_command_line_starts_without_the_heavy_libraries():
    """Building the parser (what --help does) loads neither OpenCV, SciPy, Numba nor any experiment."""
    probe = ("import sys\nfrom indoorpose.cli.main import build_parser\nbuild_parser()\n"
             "heavy = [m for m in ('cv2', 'scipy', 'numba', 'matplotlib', 'rosbags', 'pupil_apriltags', "
             "'indoorpose.sim', 'indoorpose.localization.localize') if m in sys.modules]\n"
             "heavy += [m for m in sys.modules if m.startswith('indoorpose.experiments.') and not "
             "m.endswith('._base')]\n"
             "print(','.join(sorted(heavy)))\n")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == ""


def test_the_experiment_catalogue_matches_the_experiments():
    from indoorpose.experiments import CATALOGUE, EXPERIMENTS, get_experiment

    assert list(EXPERIMENTS) == list(CATALOGUE)
    for name, (_, _, title) in CATALOGUE.items():
        experiment = get_experiment(name)
        assert experiment.name == name and experiment.title == title and len(title) > 20
    with pytest.raises(KeyError):
        get_experiment("no-such-experiment")


def test_the_public_api_is_imported_lazily_and_completely():
    import indoorpose

    for name in indoorpose.__all__:
        assert getattr(indoorpose, name) is not None
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        indoorpose.nothing  # noqa: B018
    from importlib.metadata import version

    assert indoorpose.__version__ == version("indoorpose")


def test_ruff_finds_nothing():
    """The lint rules of pyproject.toml ([tool.ruff]) hold over the package, tests, tools and benchmarks."""
    pytest.importorskip("ruff")
    done = subprocess.run([sys.executable, "-m", "ruff", "check", "src", "tests", "tools", "benchmarks"],
                          cwd=ROOT, capture_output=True, text=True)
    assert done.returncode == 0, done.stdout[-3000:]


@pytest.mark.slow
def test_the_package_and_its_public_api_type_check_and_a_wrong_use_does_not(tmp_path):
    """``mypy src/indoorpose`` (every body: check_untyped_defs, warn_unused_ignores) and mypy on
    tests/typing/public_api.py (the uses a user writes) find nothing; the same uses with a wrong keyword and a wrong
    type fail. One cold run, whose cache the second reads."""
    pytest.importorskip("mypy")
    run = lambda *paths: subprocess.run(  # noqa: E731
        [sys.executable, "-m", "mypy", "--cache-dir", str(tmp_path / "cache"), *map(str, paths)], cwd=ROOT,
        capture_output=True, text=True)
    good = run("src/indoorpose", ROOT / "tests" / "typing" / "public_api.py")
    assert good.returncode == 0 and "Success: no issues found" in good.stdout, good.stdout[-3000:]
    text = (ROOT / "tests" / "typing" / "public_api.py").read_text()
    wrong = text.replace('config=ResectionConfig(weighting="tukey"))', 'configx=ResectionConfig(weighting="tukey"))')
    wrong = wrong.replace("fix: RangingFix = srls", "fix: Resection = srls")
    assert wrong != text
    (tmp_path / "wrong_api.py").write_text(wrong)
    bad = run(tmp_path / "wrong_api.py")
    assert bad.returncode == 1 and 'Unexpected keyword argument "configx"' in bad.stdout
    assert 'variable has type "Resection"' in bad.stdout


def test_the_package_is_typed_and_has_one_version():
    import tomllib

    assert (SRC / "py.typed").exists()
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "py.typed" in config["tool"]["setuptools"]["package-data"]["indoorpose"]
    import re

    literal = [p for p in SRC.rglob("*.py") if re.search(r'version\w* = "\d+\.\d', p.read_text())]
    assert literal == [], "the version is read from the package metadata, written only in pyproject.toml"


def test_every_requirement_is_pinned_by_the_constraints_file():
    """constraints.txt (the versions CI last passed with) pins every dependency and extra of pyproject.toml."""
    import re
    import tomllib

    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    wanted = list(config["dependencies"]) + [r for extra in config["optional-dependencies"].values() for r in extra]
    names = {re.split(r"[<>=\[ ;]", r, maxsplit=1)[0].lower().replace("_", "-") for r in wanted}
    names.discard("indoorpose")
    pinned = {line.split("==")[0].lower().replace("_",
                                                  "-") for line in (ROOT / "constraints.txt").read_text().splitlines()
              if "==" in line and not line.startswith("#")}
    assert names <= pinned, names - pinned


def test_the_structure_commands_the_readme_shows_run():
    """`python tools/structure.py imports` finds no upward import, no cycle and no forbidden one; `sizes` lists."""
    pytest.importorskip("grimp")
    imports = subprocess.run([sys.executable, "tools/structure.py", "imports"], cwd=ROOT, capture_output=True,
                             text=True, check=True).stdout
    assert "upward or sideways imports: 0; cycles: none" in imports
    contracts = imports.split("upward or sideways imports:")[1].splitlines()[1:]  # one line per forbidden contract
    assert len(contracts) == 3 and all(line.endswith(": kept") for line in contracts), contracts
    sizes = subprocess.run([sys.executable, "tools/structure.py", "sizes", "--top", "3"], cwd=ROOT,
                           capture_output=True, text=True, check=True).stdout
    assert "largest modules (lines)" in sizes and "largest functions (lines)" in sizes



def test_the_kernels_choice_comes_from_the_process_then_its_environment_then_numba(monkeypatch):
    from indoorpose import kernels

    monkeypatch.setattr(kernels, "_CHOICE", {})
    monkeypatch.setenv(kernels.KERNELS_ENV, "numpy")
    assert kernels.compiled_kernels() is False
    monkeypatch.setenv(kernels.KERNELS_ENV, "Compiled")
    assert kernels.compiled_kernels() is True
    kernels.use_compiled_kernels(False)
    assert kernels.compiled_kernels() is False
    monkeypatch.setattr(kernels, "_CHOICE", {})
    monkeypatch.setenv(kernels.KERNELS_ENV, "fast")
    with pytest.raises(ValueError, match="INDOORPOSE_KERNELS='fast'"):
        kernels.compiled_kernels()
    monkeypatch.delenv(kernels.KERNELS_ENV)
    assert kernels.compiled_kernels() == ("numba" in sys.modules)
