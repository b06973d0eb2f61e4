"""``omniview-ablation``: each of our additions to seed 003's filter [Gross2003] turned off on its own, and the
seed's plain filter, on the same tours.

Every variant runs on the same unknown tours (clean, and with 40 % of each view occluded, seed III-D.4) with the
same filter seed per tour; the table gives the seed's figures (mean error, losses over 2.5 m) for each.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from indoorpose.execution import ExecutionConfig
from indoorpose.experiments._base import Experiment, ExperimentResult, ProgressFn, Ticks, parallel_map
from indoorpose.experiments._figures import bar_figure
from indoorpose.experiments.omniview_experiments import build_world, tour_metrics
from indoorpose.filters.appearance import ReferenceGraph
from indoorpose.filters.omniview import (
    ErrorScaleConfig,
    GainConfig,
    LockCheckConfig,
    MCLConfig,
    OmniviewMCL,
    ProposalConfig,
    RecoveryConfig,
    run_tour,
)
from indoorpose.sim.sites import seed_table
from indoorpose.sim.store_world import QUICK_STORE, unknown_tour_features
from indoorpose.tables import format_table

__all__ = ["OMNIVIEW_ABLATION", "run_omniview_ablation", "ablation_configs"]

#: the occlusion of the second condition, % of each view
OCCLUDED_PCT = 40.0


def ablation_configs(samples: int) -> dict[str, MCLConfig]:
    """The variants: ours, ours with one addition off (or sensor resetting on), and the seed's plain filter."""
    ours = MCLConfig(n_samples=samples)
    return {
        "ours (every addition)": ours,
        "- observation start": replace(ours, proposal=ProposalConfig(start="uniform")),
        "- adaptive error scale": replace(ours, scale=ErrorScaleConfig.off()),
        "- lock check": replace(ours, lock=LockCheckConfig.off()),
        "- gain tracking": replace(ours, gain=GainConfig.off()),
        "+ sensor resetting": replace(ours, recovery=RecoveryConfig.resetting()),
        "seed 003's plain filter": MCLConfig.seed_filter(n_samples=samples),
    }


def _runs(graph: ReferenceGraph, configs: dict, r: int, odometry: NDArray, features: NDArray,
          truth: NDArray) -> dict:
    """Errors of every variant on one tour (filter seed ``[r, 7]`` for each: the same whichever process runs it)."""
    return {k: run_tour(OmniviewMCL(graph, cfg, np.random.default_rng([r, 7])), odometry, features, truth).errors()
            for k, cfg in configs.items()}


def run_omniview_ablation(seed: int = 0, quick: bool = False, repeats: int | None = None,
                          execution: ExecutionConfig | None = None,
                          progress: ProgressFn | None = None) -> ExperimentResult:
    """Each variant on the same tours, clean and occluded (``execution``: where the tours run; ``progress`` after
    each tour)."""
    n_rep = repeats or (2 if quick else 10)
    samples = 2000 if quick else 6000
    length = 30.0 if quick else 100.0
    world = build_world(seed, 200.0, QUICK_STORE) if quick else build_world(seed)
    configs = ablation_configs(samples)
    rng = np.random.default_rng([seed, 70])
    conditions = {"clean": 0.0, f"{OCCLUDED_PCT:g} % occluded": OCCLUDED_PCT}
    tick = Ticks(progress, n_rep * len(conditions))
    results: dict[str, dict[str, dict]] = {}
    for cond, occ in conditions.items():
        tours = [unknown_tour_features(world, rng, length, occ) for _ in range(n_rep)]
        tasks = [(world.graph, configs, r, t.odometry, F, t.truth) for r, (t, F) in enumerate(tours)]
        runs = parallel_map(_runs, tasks, execution, tick)
        results[cond] = {k: tour_metrics([run[k] for run in runs]) for k in configs}
    rows, cells = [], []
    for k in configs:
        row: dict[str, Any] = {"variant": k}
        cell = [k]
        for cond in conditions:
            m = results[cond][k]
            row[cond] = m
            cell += [f"{m['mean_error_m']:.2f}", f"{m['loss_pct']:.2f}"]
        rows.append(row)
        cells.append(cell)
    names = list(conditions)
    seed_row = next(r for r in seed_table("mcl_observation_model").rows if float(r["sigma"]) == 0.10)
    text = "\n".join([
        f"omniview-ablation: {n_rep} unknown tours of {length:g} m per condition, {samples} + 200 samples, SOC, "
        "sigma 0.1; every variant on the same tours with the same filter seed per tour",
        format_table(["variant", f"{names[0]}: mean m", "losses %", f"{names[1]}: mean m", "losses %"], cells),
        "",
        f"seed 003 Table I (its filter, SOC, sigma 0.10, its store, 50 runs): {float(seed_row['soc_error']):.2f} m "
        f"mean "
        f"error, {float(seed_row['soc_loss_pct']):.2f} % losses",
    ])
    return ExperimentResult(text, rows, {"repeats": n_rep, "samples": samples, "conditions": names})


def plot_omniview_ablation(result: ExperimentResult, out: Path) -> list[str]:
    """Mean error per variant, clean and occluded."""
    names = result.summary["conditions"]
    rows = result.rows
    return [bar_figure(out / "omniview_ablation.png", [r["variant"] for r in rows],
                       {c: [r[c]["mean_error_m"] for r in rows] for c in names}, "mean error [m]",
                       "omniview-ablation: each addition off on its own (same tours)", horizontal=True,
                       xlabel="filter variant")]


OMNIVIEW_ABLATION = Experiment("omniview-ablation", run_omniview_ablation, plot=plot_omniview_ablation)
