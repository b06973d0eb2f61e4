"""Print the package's structure: the import graph between its parts, and its largest modules and functions.

Usage::

    python tools/structure.py imports   # one line per part: the parts it imports; upward imports and cycles
    python tools/structure.py sizes     # the largest modules (lines) and functions (lines, with their file)
    python tools/structure.py eager     # what ``indoorpose --help`` loads (parts of indoorpose, heavy libraries)

A *part* is a top-level module or sub-package of ``indoorpose`` (``cli``, ``filters``, ``localize`` ...). The
layers are read from the import-linter contract in ``pyproject.toml`` (the contract CI checks with
``lint-imports``); an import from a lower layer to a higher one is printed as ``UP``, and each forbidden
contract's direct imports between parts are listed. ``PYTHONPATH=OTHER/src python tools/structure.py imports``
prints another checkout's graph against this one's contracts. The graph comes from grimp
(import-linter's engine), so it counts imports inside functions too.
"""

from __future__ import annotations

import argparse
import ast
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "indoorpose"


def _layers() -> list[list[str]]:
    """The layers contract of ``pyproject.toml``, top first, each a list of part names."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    for contract in config["tool"]["importlinter"]["contracts"]:
        if contract["type"] == "layers":
            return [[name.strip().removeprefix(PACKAGE + ".") for name in line.replace(":", "|").split("|")]
                    for line in contract["layers"]]
    raise SystemExit("pyproject.toml has no layers contract")


def _part(module: str) -> str | None:
    bits = module.split(".")
    if len(bits) < 2 or bits[0] != PACKAGE:
        return None
    return "cli" if bits[1] == "__main__" else bits[1]  # ``python -m indoorpose`` is the command line's entry


def part_graph() -> dict[str, set[str]]:
    """Map each part to the parts it imports (any import statement, at module level or in a function)."""
    import grimp

    graph = grimp.build_graph(PACKAGE, include_external_packages=False)
    edges: dict[str, set[str]] = {}
    for module in graph.modules:
        source = _part(module)
        if source is None:
            continue
        edges.setdefault(source, set())
        for target_module in graph.find_modules_directly_imported_by(module):
            target = _part(target_module)
            if target is not None and target != source:
                edges[source].add(target)
    return edges


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one part (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in sorted(edges.get(node, ())):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                top = stack.pop()
                on_stack.discard(top)
                component.append(top)
                if top == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(edges):
        if node not in index:
            visit(node)
    return found


def print_imports() -> int:
    edges = part_graph()
    layers = _layers()
    level = {name: depth for depth, names in enumerate(layers) for name in names}
    width = max(map(len, edges))
    upward = 0
    for depth, names in enumerate(layers):
        print(f"layer {depth}: {' | '.join(names)}")
    unplaced = sorted(set(edges) - set(level) - {"data"})
    if unplaced:
        print(f"not in a layer: {' '.join(unplaced)}")
    print()
    for source in sorted(edges, key=lambda name: (level.get(name, -1), name)):
        shown = []
        for target in sorted(edges[source], key=lambda name: (level.get(name, 99), name)):
            # layer 0 is the top: a target at the same depth or above (a smaller number) is against the layers
            up = source in level and target in level and level[target] <= level[source]
            upward += up
            shown.append(f"UP:{target}" if up else target)
        print(f"{source:<{width}} -> {' '.join(shown) or '(nothing)'}")
    cycles = _cycles(edges)
    print()
    print(f"upward or sideways imports: {upward}; cycles: "
          + ("; ".join(" <-> ".join(c) for c in cycles) if cycles else "none"))
    for name, sources, targets in _forbidden():
        hits = sorted(f"{s} -> {d}" for s in sources for d in edges.get(s, ()) if d in targets)
        print(f"{name}: " + (", ".join(hits) if hits else "kept"))
    return 0


def _forbidden() -> list[tuple[str, set[str], set[str]]]:
    """The forbidden contracts of ``pyproject.toml``: (name, source parts, forbidden parts)."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    out = []
    for contract in config["tool"]["importlinter"]["contracts"]:
        if contract["type"] == "forbidden":
            out.append((contract["name"], {_part(m) for m in contract["source_modules"]},
                        {_part(m) for m in contract["forbidden_modules"]}))
    return out


def _functions(tree: ast.AST):
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield node


def print_sizes(top: int) -> int:
    modules = []
    functions = []
    for path in sorted((ROOT / "src" / PACKAGE).rglob("*.py")):
        text = path.read_text()
        rel = path.relative_to(ROOT / "src").as_posix()
        modules.append((text.count("\n"), rel))
        for node in _functions(ast.parse(text)):
            functions.append((node.end_lineno - node.lineno + 1, f"{rel}:{node.name}"))
        classes = [n for n in ast.walk(ast.parse(text)) if isinstance(n, ast.ClassDef)]
        for cls in classes:
            n_methods = sum(isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) for n in cls.body)
            if n_methods >= 12:
                functions.append((0, f"{rel}:{cls.name} (class with {n_methods} methods)"))
    print(f"largest modules (lines), {len(modules)} modules:")
    for lines, name in sorted(modules, reverse=True)[:top]:
        print(f"  {lines:5d}  {name}")
    print(f"largest functions (lines), {sum(1 for n, _ in functions if n)} functions:")
    for lines, name in sorted((f for f in functions if f[0]), reverse=True)[:top]:
        print(f"  {lines:5d}  {name}")
    big_classes = [name for lines, name in functions if not lines]
    print("classes with 12 or more methods: " + (", ".join(big_classes) if big_classes else "none"))
    return 0


EAGER_PROBE = """
import sys
from indoorpose.cli.main import build_parser
build_parser()
ours = sorted({m.split('.')[1] for m in sys.modules if m.startswith('indoorpose.')})
heavy = [m for m in ('cv2', 'matplotlib', 'scipy', 'numba', 'rosbags', 'pupil_apriltags') if m in sys.modules]
print('parts loaded: ' + ' '.join(ours))
print('heavy libraries loaded: ' + (' '.join(heavy) or 'none'))
"""


def print_eager() -> int:
    done = subprocess.run([sys.executable, "-c", EAGER_PROBE], capture_output=True, text=True, cwd=ROOT)
    sys.stdout.write(done.stdout)
    sys.stderr.write(done.stderr)
    return done.returncode


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="what", required=True)
    sub.add_parser("imports", help="the import graph between the package's parts")
    sizes = sub.add_parser("sizes", help="the largest modules and functions")
    sizes.add_argument("--top", type=int, default=12, help="rows per list (default 12)")
    sub.add_parser("eager", help="what building the command-line parser loads")
    args = parser.parse_args(argv)
    if args.what == "imports":
        return print_imports()
    if args.what == "sizes":
        return print_sizes(args.top)
    return print_eager()


if __name__ == "__main__":
    raise SystemExit(main())
