"""``indoorpose experiment omniview-samples``: seed 003 [Gross2003] III-C's sample-count study in the simulated store.

The seed: "the highest efficiency was achieved with 4.000-10.000 regular and 200-500 grounded samples depending
on the complexity of the task", and "about 100 ms for 6.000 samples" per update on a 1500 MHz Athlon. Here:
regular samples 4000, 6000 and 10000 by grounded samples 200 and 500 (quick: 2000 and 4000 by 200 and 500), our
filter (SOC, sigma 0.1), every cell on the same unknown tours with global localization; mean error, losses
(over 2.5 m) and the filter's time per step on this machine.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from indoorpose.execution import ExecutionConfig
from indoorpose.experiments._base import Experiment, ExperimentResult, ProgressFn, Ticks, parallel_map
from indoorpose.experiments._figures import line_figure
from indoorpose.experiments.omniview_experiments import build_world, tour_metrics
from indoorpose.filters.omniview import GaussianModel, MCLConfig, OmniviewMCL, run_tour
from indoorpose.sim.store_world import QUICK_STORE, unknown_tour_features
from indoorpose.tables import format_table

__all__ = ["OMNIVIEW_SAMPLES", "run_omniview_samples"]


#: the filters each cell runs: ours, and seed 003's plain filter (uniform start, raw error scale, no gain tracking,
#: no lock check) with the same sample counts
FILTERS = {"ours": lambda n, g: MCLConfig(n_samples=n, n_grounded=g, method="soc"),
           "seed 003's filter": lambda n, g: MCLConfig.seed_filter(n, g, "soc")}


def _cells_on_tour(graph, cells, r: int, odometry, features, truth) -> dict:
    """Errors (m per step) and filter milliseconds per step of every (filter, samples, grounded) cell on one tour."""
    # the graph's shared tables (the rotation table, the nearest-node grid) built before any cell is timed: the
    # first cell would otherwise pay for them
    graph.rotation_table()
    graph.nearest_two(graph.poses[:, :2])
    out = {}
    for f, n, g in cells:
        mcl = OmniviewMCL(graph, FILTERS[f](n, g), np.random.default_rng([r, 7]), GaussianModel(0.1))
        t0 = time.perf_counter()
        res = run_tour(mcl, odometry, features, truth)
        out[(f, n, g)] = (res.errors(), 1000.0 * (time.perf_counter() - t0) / len(odometry))
    return out


def run_omniview_samples(seed: int = 0, quick: bool = False, repeats: int | None = None,
                         execution: ExecutionConfig | None = None,
                         progress: ProgressFn | None = None) -> ExperimentResult:
    """Error, losses and time per step against the numbers of regular and grounded samples (the same tours)."""
    n_rep = repeats or (2 if quick else 20)
    length = 30.0 if quick else 100.0
    regular = (2000, 4000) if quick else (4000, 6000, 10000)
    grounded = (200, 500)
    cells = [(f, n, g) for f in FILTERS for n in regular for g in grounded]
    world = build_world(seed, 200.0, QUICK_STORE) if quick else build_world(seed)
    rng = np.random.default_rng([seed, 50])
    tours = [unknown_tour_features(world, rng, length) for _ in range(n_rep)]
    tasks = [(world.graph, cells, r, t.odometry, F, t.truth) for r, (t, F) in enumerate(tours)]
    runs = parallel_map(_cells_on_tour, tasks, execution, Ticks(progress, n_rep))
    rows, table = [], []
    for c in cells:
        met = tour_metrics([run[c][0] for run in runs])
        ms = float(np.median([run[c][1] for run in runs]))
        rows.append({"filter": c[0], "samples": c[1], "grounded": c[2], "tours": n_rep, "ms_per_step": ms, **met})
        table.append([c[0], c[1], c[2], f"{met['mean_error_m']:.2f}", f"{met['sd_error_m']:.2f}",
                      f"{met['loss_pct']:.2f}",
                      f"{met['after_fix_mean_error_m']:.2f}",
                      "-" if met["median_steps_to_fix"] is None else f"{met['median_steps_to_fix']:.0f}", f"{ms:.1f}"])
    best = {f: min((r for r in rows if r["filter"] == f), key=lambda r: r["mean_error_m"]) for f in FILTERS}
    text = "\n".join([
        f"omniview-samples: seed 003 III-C's sample-count study in the simulated store (store seed {seed}, "
        f"{len(world.graph)} nodes; {n_rep} unknown tours of {length:.0f} m, global localization, SOC, sigma 0.1; "
        f"every "
        "cell on the same tours)",
        "seed: best with 4000-10000 regular and 200-500 grounded samples; about 100 ms per update for 6000 samples "
        "(1500 MHz Athlon)",
        format_table(["filter", "samples", "grounded", "error m", "sd", "loss%", "fixed err", "steps to fix",
                      "ms/step"], table),
        "",
        "lowest mean error: " + "; ".join(f"{f} {b['samples']} + {b['grounded']} samples ({b['mean_error_m']:.2f} m)"
                                          for f, b in best.items()),
        "ms/step: the filter update on this machine (one core), median over the tours; seed 003's filter: uniform "
        "start, raw error scale, no gain tracking, no lock check (MCLConfig.seed_filter)",
    ])
    return ExperimentResult(text, rows, {"repeats": n_rep, "best": {f: {"samples": b["samples"], "grounded":
                                                                         b["grounded"]} for f, b in best.items()}})


def plot_omniview_samples(result: ExperimentResult, out: Path) -> list[str]:
    """Mean error and time per step against the number of regular samples, one line per filter and grounded
    count."""
    rows = result.rows
    x = sorted({r["samples"] for r in rows})
    files = []
    for key, label, stem in (("mean_error_m", "mean error [m]", "error"), ("ms_per_step", "time per step [ms]",
                                                                           "time")):
        series = {f"{f}, {g} grounded": [next(r[key] for r in rows if r["filter"] == f and r["samples"] == n
                                              and r["grounded"] == g) for n in x]
                  for f in FILTERS for g in sorted({r["grounded"] for r in rows})}
        files.append(line_figure(out / f"omniview_samples_{stem}.png", x, series, "regular samples [count]", label,
                                 f"omniview-samples: {label.split(' [')[0]} vs samples (seed 003 III-C)"))
    return files


OMNIVIEW_SAMPLES = Experiment("omniview-samples", run_omniview_samples, plot=plot_omniview_samples)
