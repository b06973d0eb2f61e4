"""Make the figures of ``docs/seeds.md``: each experiment's full run (``--seed 0``, as the page's numbers), its
PNGs copied into ``docs/figures/``.

    python tools/seed_figures.py                         # every experiment the page shows (about 2 h on 2 cores)
    python tools/seed_figures.py coded-weights bc129     # some of them

Each run's printout and ``--json`` go to ``--work`` (default: a new temporary folder), so that the page's numbers can
be read beside its figures.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from indoorpose.experiments import CATALOGUE

ROOT = Path(__file__).resolve().parents[1]
FIGURES = ROOT / "docs" / "figures"
# every experiment of the catalogue: the page shows the figures of each
SHOWN = tuple(CATALOGUE)


def main(argv: list[str] | None = None) -> int:
    """Run the experiments named (default: the page's) and copy their figures; exit 1 when one failed."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("names", nargs="*", help="experiments (default: the ones docs/seeds.md shows)")
    ap.add_argument("--work", metavar="DIR", help="where the runs write (default: a new temporary folder)")
    ap.add_argument("--figures", metavar="DIR", default=str(FIGURES), help="where the PNGs go (default docs/figures)")
    args = ap.parse_args(argv)
    names = args.names or list(SHOWN)
    work = Path(args.work or tempfile.mkdtemp(prefix="seed_figures_"))
    work.mkdir(parents=True, exist_ok=True)
    figures = Path(args.figures)
    figures.mkdir(parents=True, exist_ok=True)
    failed = 0
    for name in names:
        t0 = time.perf_counter()
        out = work / name
        with open(work / f"{name}.log", "w") as log:
            rc = subprocess.run([sys.executable, "-m", "indoorpose", "experiment", name, "--seed", "0", "--out",
                                 str(out), "--json", str(work / f"{name}.json")], stdout=log,
                                stderr=subprocess.STDOUT).returncode
        pngs = sorted(out.glob("*.png")) if rc == 0 else []
        for png in pngs:
            shutil.copyfile(png, figures / png.name)
        failed += rc != 0
        print(f"{name:24s} {'ok' if rc == 0 else f'exit {rc}':8s} {time.perf_counter() - t0:7.0f} s  "
              f"{', '.join(p.name for p in pngs) or '-'}", flush=True)
    print(f"printouts and JSON in {work}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
