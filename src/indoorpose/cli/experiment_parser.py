"""``indoorpose experiment NAME``: reproductions of the seeds' tables."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from indoorpose.cli._common import add_deprecated_alias, add_execution_arguments, add_quiet, int_in

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
    """Register the subcommand."""
    from indoorpose.experiments import CATALOGUE

    p = sub.add_parser("experiment", help="reproduce a seed's table (seed's numbers beside ours)",
                       description="Experiments: " + "; ".join(f"{k}: {v[2]}" for k, v in CATALOGUE.items()))
    p.add_argument("name", choices=sorted(CATALOGUE), metavar="NAME", help=", ".join(sorted(CATALOGUE)))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quick", action="store_true", help="small run (under a minute)")
    p.add_argument("--json", metavar="OUT", help='write {"rows": [...], "summary": {...}} to OUT')
    p.add_argument("--out", metavar="DIR", default="experiment_out",
                   help="folder for the figures (PNG, named after the experiment; default experiment_out)")
    add_execution_arguments(p, inputs=False)
    add_deprecated_alias(p, "--jobs", "--workers", "workers", type=int_in(1, 4096),
                         why="every command that runs many tasks takes --scheduler and --workers")
    add_quiet(p)
    p.set_defaults(run=run)


def run(args) -> int:
    """Run one experiment and print its table."""
    from indoorpose.cli._common import compiled_stream

    compiled_stream(args.command)
    from indoorpose._io import atomic_write_text
    from indoorpose.cli._common import check_outputs, execution_config, executor_for
    from indoorpose.cli._progress import progress_bar
    from indoorpose.experiments import CATALOGUE, get_experiment
    from indoorpose.tables import wrap_text

    check_outputs({"--json": args.json})
    exp = get_experiment(args.name)
    execution_config(args)  # a bad --scheduler / --workers / variable: said first
    if not exp.parallel and (args.scheduler or args.workers):
        raise ValueError(f"{args.name} runs in this process (it has no repeated runs to send to workers); --scheduler "
                         f"and "
                         f"--workers apply to {', '.join(n for n in sorted(CATALOGUE) if get_experiment(n).parallel)}")
    bar = None

    def progress(done: int, total: int) -> None:
        nonlocal bar
        if bar is None:  # created at the first report, when the experiment knows its total
            bar = progress_bar(total, f"experiment {args.name}", "runs", quiet=args.quiet)
        if bar.total != total:  # an experiment may learn its total as it goes
            bar.total = total
        bar.update(done - bar.n)

    executor = executor_for(args, f"experiment {args.name}")  # one cluster for all the experiment's runs
    try:
        with executor:
            result = exp.run(seed=args.seed, quick=args.quick, out_dir=args.out,
                             execution=executor if exp.parallel else None, progress=progress)
    finally:
        if bar is not None:
            bar.close()
    if exp.parallel and not args.quiet:
        print(f"experiment {args.name}: {executor.summary.line()}", file=sys.stderr)
    print(wrap_text(result.text))  # tables fit already; long prose lines are wrapped at 120 columns
    if result.figures:
        print(wrap_text("figures: " + ", ".join(result.figures)))
    if args.json:
        atomic_write_text(Path(args.json), json.dumps({"rows": result.rows, "summary": result.summary, **result.extra},
                                                      indent=1) + "\n")
    return 0
