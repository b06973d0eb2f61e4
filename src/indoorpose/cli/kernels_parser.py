"""``indoorpose kernels``: compile the Numba kernels ahead of time (once after an install) and list them."""

from __future__ import annotations

from indoorpose.cli._common import add_quiet, format_table

__all__ = ["add_parser", "run"]

def add_parser(sub) -> None:
    """Register the subcommand."""
    p = sub.add_parser(
        "kernels", help="compile the Numba kernels ahead of time (once after an install) and list them",
        description="Compile every Numba kernel that track, the demo, the filters and the experiments call, or load "
                    "it from Numba's cache on disk where it is there already, by running each path once on a small "
                    "problem; then list each kernel, what was done with it and where its cache is. Without it, the "
                    "first run after an install (or an upgrade of Numba) compiles them before its first frame.",
    )
    add_quiet(p)
    p.set_defaults(run=run)


def run(args) -> int:
    """Compile (or load) the kernels, print the table; exit 0."""
    import sys

    from indoorpose.precompile import compile_kernels

    def stage(name: str) -> None:
        if not args.quiet:
            print(f"indoorpose kernels: {name} ...", file=sys.stderr, flush=True)

    report = compile_kernels(stage)
    rows = [[k.name, k.compiled, k.loaded] for k in report.kernels]
    print(format_table(["kernel", "compiled now", "from the cache"], rows))
    n_sig = sum(k.compiled + k.loaded for k in report.kernels)
    what = (f"compiled {report.compiled} of {n_sig} signatures" if report.compiled
            else f"all {n_sig} signatures were in the cache already")
    print(f"{len(report.kernels)} kernels, {what}, in {report.seconds:.1f} s; cache in {report.cache_dir}")
    return 0
