"""Seed 003's experiments in the simulated home store: observation-model sigma, occlusion, kidnapping.

Protocol (as the seed's, section III-D): a store is generated from ``--seed``; a teaching tour
drives every aisle (odometry after the seed's tile-based correction, re-calibrated at the
reference point every 150 m) and builds the reference graph; unknown test tours (UT) are driven
later through random aisles, with the illumination residual left by the luminance/colour
control (+-3 % luminance, +-0.02 colour temperature), pixel noise, people walking near the robot
and the wheel odometry's drift. Every UT starts with no prior pose (global localization). A loss
is an estimation step with an error over 2.5 m (the seed's definition); errors are the distance
of the largest-cluster estimate from the true position, averaged over all steps of all repetitions.

- ``omniview-sigma`` (Table I): sigma of the Gaussian observation model 0.01-0.25, SOC and COC, our
  filter and seed 003's plain filter (:meth:`MCLConfig.seed_filter`) on the same tours.
- ``omniview-occlusion`` (Fig. 6): artificial occlusions (segments of Gaussian colour noise) over
  0-80 % of each unknown view, SOC and COC, ours and the seed's filter on the same tours.
- ``omniview-kidnap``: the robot is carried to another aisle mid-tour; steps and metres until
  the error stays under 1 m again, with and without grounded samples.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from indoorpose.execution import ExecutionConfig
from indoorpose.experiments._base import Experiment, ExperimentResult, ProgressFn, Ticks, parallel_map
from indoorpose.experiments._figures import bar_figure, line_figure
from indoorpose.filters.appearance import ReferenceGraph
from indoorpose.filters.omniview import (
    EmpiricalModel,
    ErrorScaleConfig,
    GaussianModel,
    LockCheckConfig,
    MCLConfig,
    OmniviewMCL,
    RecoveryConfig,
    run_tour,
)
from indoorpose.imaging.omni import sector_features
from indoorpose.sim.sites import seed_table
from indoorpose.sim.store import People, StoreConfig, StorePlan, Tour, Viewing, render_panoramas
from indoorpose.sim.store_world import N_SECTORS, QUICK_STORE, build_store_scene, unknown_tour_features
from indoorpose.tables import format_table

__all__ = ["OMNIVIEW_SIGMA", "OMNIVIEW_OCCLUSION", "OMNIVIEW_KIDNAP", "StoreWorld", "build_world", "tour_errors",
           "run_omniview_sigma", "run_omniview_occlusion", "run_omniview_kidnap"]

LOSS_M = 2.5


@dataclass
class StoreWorld:
    """A store, its teaching tour (and the tour's sector features) and the graph taught from it."""

    plan: StorePlan
    teach: Tour
    graph: ReferenceGraph
    teach_features: NDArray[np.float64] | None = None


def build_world(seed: int, teach_length_m: float = 1500.0, config: StoreConfig | None = None) -> StoreWorld:
    """Generate the store of ``seed``, drive the teaching tour (every aisle), teach the graph."""
    scene = build_store_scene(seed, teach_length_m, config)
    graph = ReferenceGraph.teach(scene.teach.odometry, scene.teach_features, metadata={"store_seed": seed})
    return StoreWorld(scene.plan, scene.teach, graph, scene.teach_features)


def first_fix(errors: NDArray[np.float64], hold: int = 10) -> int | None:
    """First step from which the error stays under 1 m for ``hold`` steps (end of global localization)."""
    ok = errors < 1.0
    run = np.convolve(ok.astype(int), np.ones(hold, int), mode="valid")
    hit = np.flatnonzero(run == hold)
    return int(hit[0]) if len(hit) else None


def tour_metrics(errors: list[NDArray[np.float64]]) -> dict:
    """The seed's figures over all steps, and the same after each tour's first fix."""
    e = np.concatenate(errors)
    fixes = [first_fix(x) for x in errors]
    after = [x[f:] for x, f in zip(errors, fixes) if f is not None]
    ea = np.concatenate(after) if after else np.array([np.nan])
    found = [f for f in fixes if f is not None]
    return {"mean_error_m": float(e.mean()), "sd_error_m": float(e.std()),
            "loss_pct": float(100 * np.mean(e > LOSS_M)), "median_error_m": float(np.median(e)),
            "after_fix_mean_error_m": float(np.mean(ea)), "after_fix_loss_pct": float(100 * np.mean(ea > LOSS_M)),
            "fixed_tours": len(found), "tours": len(errors),
            "median_steps_to_fix": float(np.median(found)) if found else None}


def snapshot_errors(world: StoreWorld, rng: np.random.Generator, n_nodes: int = 150, n_shots: int = 8,
                    method: str = "soc") -> NDArray[np.float64]:
    """Errors between snapshots taken at reference nodes and the nodes' expected observations (seed Fig. 4).

    Each snapshot sees the illumination residual, pixel noise and a person nearby, as the unknown
    tours do; the pose is the node's labelled pose.
    """
    from indoorpose.filters.omniview import observation_errors

    nodes = rng.choice(len(world.graph), size=min(n_nodes, len(world.graph)), replace=False)
    poses = world.graph.poses[nodes]
    out = []
    for _ in range(n_shots):
        view = Viewing(luminance=1.0 + rng.uniform(-0.03, 0.03), color_temperature=rng.uniform(-0.02, 0.02),
                       pixel_noise=0.03)
        person = People(poses[None, :, :2] + rng.normal(0, 1.5, (1, len(poses), 2)), 0.25,
                        np.clip(rng.normal(0.45, 0.2, (1, 3)), 0.05, 0.95))
        F = np.concatenate([sector_features(render_panoramas(world.plan, poses[i:i + 1], view, rng,
                                                             People(person.centers[:, i:i + 1], 0.25, person.colors)),
                                            N_SECTORS) for i in range(len(poses))])
        exp = world.graph.expected(poses, exact=True)
        out.append([float(observation_errors(exp[i:i + 1], F[i], method)[0]) for i in range(len(poses))])
    return np.array(out).ravel()


def tour_errors(graph: ReferenceGraph, configs: dict, r: int, odometry: NDArray, features: NDArray,
                 truth: NDArray, samples: int) -> dict:
    """Errors of every config on one tour (filter seed ``[r, 7]``: the same whichever process runs it).

    A config is ``(method, sigma)`` for ours or ``(method, sigma, "seed")`` for seed 003's plain filter
    (:meth:`MCLConfig.seed_filter`: sigma on the raw errors), or ``(method, model)`` (see :func:`_repeat`).
    """
    out = {}
    for k, (method, sigma, *variant) in configs.items():
        gaussian = isinstance(sigma, float)
        model = GaussianModel(sigma) if gaussian else sigma
        if variant == ["seed"]:
            cfg = MCLConfig.seed_filter(n_samples=samples, method=method)
        else:
            cfg = MCLConfig(n_samples=samples, method=method,
                            scale=ErrorScaleConfig() if gaussian else ErrorScaleConfig.off())
        mcl = OmniviewMCL(graph, cfg, np.random.default_rng([r, 7]), model)
        out[k] = run_tour(mcl, odometry, features, truth).errors()
    return out


def _repeat(world, rng, n_rep, length_m, configs: dict, occlusion_pct=0.0, samples=6000,
            execution: ExecutionConfig | None = None,
            tick: Ticks | None = None):
    """Errors per config over the same n_rep unknown tours (each config sees the same tours).

    A config is ``(method, sigma)`` (Gaussian model, adaptive error scale) or ``(method, model)``
    with a model object (its own error units, scale 1). The tours are drawn in order from ``rng``
    first; the filter runs (one task per tour) may then go to workers (``execution``) with identical results.
    """
    tours = [unknown_tour_features(world, rng, length_m, occlusion_pct) for _ in range(n_rep)]
    tasks = [(world.graph, configs, r, t.odometry, F, t.truth, samples) for r, (t, F) in enumerate(tours)]
    runs = parallel_map(tour_errors, tasks, execution, tick)
    return {k: [run[k] for run in runs] for k in configs}


def run_omniview_sigma(seed: int = 0, quick: bool = False, repeats: int | None = None,
                       length_m: float | None = None, execution: ExecutionConfig | None = None,
                       progress: ProgressFn | None = None) -> ExperimentResult:
    """Seed 003 Table I: observation-model sigma vs mean error, its sigma and % losses (SOC and COC).

    ``execution``: where the filter runs go (the figures do not depend on it); ``progress(done, total)``
    after each tour.
    """
    n_rep = repeats or (2 if quick else 50)
    length = length_m or (30.0 if quick else 100.0)
    samples = 2000 if quick else 6000
    world = build_world(seed, 200.0, QUICK_STORE) if quick else build_world(seed)
    rng = np.random.default_rng([seed, 20])
    seed_rows = seed_table("mcl_observation_model").rows
    sigmas = [float(r["sigma"]) for r in seed_rows]
    configs: dict[tuple, tuple] = {(m, s): (m, s) for s in sigmas for m in ("soc", "coc")}
    # seed 003's plain filter at every sigma, on the same tours
    configs.update({(m, s, "seed"): (m, s, "seed") for s in sigmas for m in ("soc", "coc")})
    # the empirical model of seed Fig. 4, learned from snapshots at reference nodes; its Gaussian
    # fit defines the error unit in which sigma is swept (seed units: the fit is sigma = 0.1)
    snaps = {m: snapshot_errors(world, np.random.default_rng([seed, 21]), 40 if quick else 150,
                                4 if quick else 8, m) for m in ("soc", "coc")}
    emp = {m: EmpiricalModel.fit(snaps[m]) for m in ("soc", "coc")}
    for m in ("soc", "coc"):
        configs[(m, "empirical")] = (m, emp[m])
    errs = _repeat(world, rng, n_rep, length, configs, samples=samples, execution=execution,
                   tick=Ticks(progress, n_rep))
    rows: list[dict[str, Any]] = []
    cells: list[list] = []
    seed_cells: list[list] = []
    for sr, s in zip(seed_rows, sigmas):
        soc, coc = tour_metrics(errs[("soc", s)]), tour_metrics(errs[("coc", s)])
        soc_p, coc_p = tour_metrics(errs[("soc", s, "seed")]), tour_metrics(errs[("coc", s, "seed")])
        seed_cells.append([f"{s:.2f}", sr["soc_error"], sr["soc_loss_pct"], f"{soc_p['mean_error_m']:.2f}",
                           f"{soc_p['sd_error_m']:.2f}", f"{soc_p['loss_pct']:.2f}", sr["coc_error"],
                               sr["coc_loss_pct"],
                           f"{coc_p['mean_error_m']:.2f}", f"{coc_p['sd_error_m']:.2f}", f"{coc_p['loss_pct']:.2f}"])
        rows.append({"sigma": s, "soc": soc, "coc": coc, "seed_filter_soc": soc_p, "seed_filter_coc": coc_p,
                     "seed_soc": {"mean_error_m": float(sr["soc_error"]), "sd_error_m": float(sr["soc_sd"]),
                                  "loss_pct": float(sr["soc_loss_pct"])},
                     "seed_coc": {"mean_error_m": float(sr["coc_error"]), "sd_error_m": float(sr["coc_sd"]),
                                  "loss_pct": float(sr["coc_loss_pct"])}})
        cells.append([f"{s:.2f}", sr["soc_error"], sr["soc_sd"], sr["soc_loss_pct"],
                      f"{soc['mean_error_m']:.2f}", f"{soc['sd_error_m']:.2f}", f"{soc['loss_pct']:.2f}",
                      sr["coc_error"], sr["coc_sd"], sr["coc_loss_pct"],
                      f"{coc['mean_error_m']:.2f}", f"{coc['sd_error_m']:.2f}", f"{coc['loss_pct']:.2f}"])
    soc_e, coc_e = tour_metrics(errs[("soc", "empirical")]), tour_metrics(errs[("coc", "empirical")])
    rows_emp = {"sigma": "empirical", "soc": soc_e, "coc": coc_e}
    cells.append(["empirical", "-", "-", "-", f"{soc_e['mean_error_m']:.2f}", f"{soc_e['sd_error_m']:.2f}",
                  f"{soc_e['loss_pct']:.2f}", "-", "-", "-", f"{coc_e['mean_error_m']:.2f}",
                  f"{coc_e['sd_error_m']:.2f}", f"{coc_e['loss_pct']:.2f}"])
    best = {m: min(rows, key=lambda r: r[m]["mean_error_m"])["sigma"] for m in ("soc", "coc")}
    best_p = {m: min(rows, key=lambda r: r[f"seed_filter_{m}"]["mean_error_m"])["sigma"] for m in ("soc", "coc")}
    rows.append(rows_emp)
    snap_med = {m: float(np.median(emp[m].edges[:-1][emp[m].values >= 0.5])) if np.any(emp[m].values >= 0.5)
                else None for m in ("soc", "coc")}
    text = "\n".join([
        f"omniview-sigma: seed 003 Table I in the simulated store (store seed {seed}, {len(world.graph)} nodes "
        f"from a {world.teach.length_m:.0f} m teaching tour; {n_rep} unknown tours of {length:.0f} m per cell, "
        f"global localization, {samples} + 200 grounded samples, 16 sectors)",
        "errors in m (mean over all steps, global localization included), losses = % of steps with an error over "
        "2.5 m; sigma in seed units: observation errors (mean absolute differences per channel in [0, 1]) divided "
        f"by the running RMS error at the estimate / {ErrorScaleConfig().rms_seed_units} (SOC and COC alike)",
        format_table(["sigma", "seed SOC", "sd", "loss%", "SOC", "sd", "loss%",
                      "seed COC", "sd", "loss%", "COC", "sd", "loss%"], cells),
        "",
        f"lowest mean error at sigma = {best['soc']:g} (SOC), {best['coc']:g} (COC); seed: 0.10 (SOC), 0.20 (COC)",
        "'empirical': the observation model learned from snapshots at reference nodes (seed Fig. 4)",
        "",
        "seed 003's plain filter on the same tours (MCLConfig.seed_filter: uniform start, sigma on the raw errors, no "
        "adaptive scale, gain tracking or lock check; 6000 + 200 samples in the full run)",
        format_table(["sigma", "seed SOC", "loss%", "filter SOC", "sd", "loss%", "seed COC", "loss%",
                      "filter COC", "sd", "loss%"], seed_cells),
        f"lowest mean error of the seed's filter at sigma = {best_p['soc']:g} (SOC), {best_p['coc']:g} (COC)",
    ])
    summary = {"best_sigma_soc": best["soc"], "best_sigma_coc": best["coc"], "repeats": n_rep, "tour_m": length,
               "seed_filter_best_sigma_soc": best_p["soc"], "seed_filter_best_sigma_coc": best_p["coc"],
               "nodes": len(world.graph), "empirical_model_half_likelihood_error": snap_med,
               "rms_seed_units": ErrorScaleConfig().rms_seed_units}
    return ExperimentResult(text, rows, summary)


OCCLUSIONS = (0, 10, 20, 30, 40, 50, 60, 70, 80)


def run_omniview_occlusion(seed: int = 0, quick: bool = False, repeats: int | None = None,
                           length_m: float | None = None, execution: ExecutionConfig | None = None,
                           progress: ProgressFn | None = None) -> ExperimentResult:
    """Seed 003 Fig. 6: artificial occlusion 0-80 % vs mean error, SOC and COC (``execution``: where the tours run;
    ``progress(done, total)`` after each tour)."""
    n_rep = repeats or (2 if quick else 20)
    length = length_m or (30.0 if quick else 100.0)
    samples = 2000 if quick else 6000
    occs = (0, 40, 80) if quick else OCCLUSIONS
    world = build_world(seed, 200.0, QUICK_STORE) if quick else build_world(seed)
    rng = np.random.default_rng([seed, 30])
    rows: list[dict[str, Any]] = []
    cells: list[list] = []
    seed_cells: list[list] = []
    tick = Ticks(progress, len(occs) * n_rep)
    for occ in occs:
        errs = _repeat(world, rng, n_rep, length, {"soc": ("soc", 0.1), "coc": ("coc", 0.1),
                                                   "seed_soc": ("soc", 0.1, "seed"), "seed_coc": ("coc", 0.1, "seed")},
                       occ, samples, execution, tick)
        soc, coc = tour_metrics(errs["soc"]), tour_metrics(errs["coc"])
        soc_p, coc_p = tour_metrics(errs["seed_soc"]), tour_metrics(errs["seed_coc"])
        rows.append({"occlusion_pct": occ, "soc": soc, "coc": coc, "seed_filter_soc": soc_p, "seed_filter_coc": coc_p})
        seed_cells.append([occ, f"{soc_p['mean_error_m']:.2f}", f"{soc_p['loss_pct']:.2f}",
                           f"{coc_p['mean_error_m']:.2f}", f"{coc_p['loss_pct']:.2f}"])
        cells.append([occ, f"{soc['mean_error_m']:.2f}", f"{soc['sd_error_m']:.2f}", f"{soc['loss_pct']:.2f}",
                      f"{soc['after_fix_mean_error_m']:.2f}", f"{soc['after_fix_loss_pct']:.2f}",
                      f"{coc['mean_error_m']:.2f}", f"{coc['sd_error_m']:.2f}", f"{coc['loss_pct']:.2f}",
                      f"{coc['after_fix_mean_error_m']:.2f}", f"{coc['after_fix_loss_pct']:.2f}"])
    extra = {"occlusion_pct": [r["occlusion_pct"] for r in rows],
             "soc_mean_error_m": [r["soc"]["mean_error_m"] for r in rows],
             "coc_mean_error_m": [r["coc"]["mean_error_m"] for r in rows],
             "soc_loss_pct": [r["soc"]["loss_pct"] for r in rows],
             "coc_loss_pct": [r["coc"]["loss_pct"] for r in rows],
             "seed_filter_soc_mean_error_m": [r["seed_filter_soc"]["mean_error_m"] for r in rows],
             "seed_filter_coc_mean_error_m": [r["seed_filter_coc"]["mean_error_m"] for r in rows]}
    soc_ok = [r["occlusion_pct"] for r in rows if r["soc"]["mean_error_m"] < 1.0]
    coc_ok = [r["occlusion_pct"] for r in rows if r["coc"]["mean_error_m"] < 1.0]
    text = "\n".join([
        f"omniview-occlusion: seed 003 Fig. 6 in the simulated store (store seed {seed}, {len(world.graph)} nodes; "
        f"{n_rep} unknown tours of {length:.0f} m per level (the seed: 50 repetitions), global localization, "
        f"{samples} samples; Gaussian "
        "observation model sigma = 0.1, as the seed)",
        "seed (UT1): SOC and COC alike up to 30 % (about 0.7 m), COC rising steeply after; SOC low up to 60 %",
        "'fixed' columns: from each tour's first fix on (error under 1 m for 10 steps), i.e. without the "
        "global-localization phase",
        format_table(["occlusion %", "SOC error m", "sd", "loss%", "fixed err", "fixed loss%",
                      "COC error m", "sd", "loss%", "fixed err", "fixed loss%"], cells),
        "",
        f"mean error under 1 m up to: SOC {max(soc_ok) if soc_ok else 'none'} %, COC "
        f"{max(coc_ok) if coc_ok else 'none'} %",
        "",
        "seed 003's plain filter on the same tours (uniform start, sigma 0.1 on the raw errors, no adaptive scale, "
        "gain tracking or lock check)",
        format_table(["occlusion %", "filter SOC m", "loss%", "filter COC m", "loss%"], seed_cells),
    ])
    summary = {**extra, "repeats": n_rep, "tour_m": length}
    return ExperimentResult(text, rows, summary, extra)


def _recovery(errors: NDArray[np.float64], t0: int, dist: NDArray[np.float64], hold: int = 10):
    """Steps and metres after ``t0`` until the error stays under 1 m for ``hold`` steps."""
    for t in range(t0, len(errors) - hold):
        if np.all(errors[t:t + hold] < 1.0):
            return t - t0, float(dist[t] - dist[t0])
    return None, None


def _kidnap_runs(graph: ReferenceGraph, variants: dict, r: int, odo: NDArray, feats: NDArray, truth: NDArray,
                 t_kid: int, dist: NDArray) -> dict:
    """(localized before, steps, metres to recover) of every variant on one kidnapping tour (filter seed [r, 9])."""
    out = {}
    for g, cfg in variants.items():
        mcl = OmniviewMCL(graph, cfg, np.random.default_rng([r, 9]), GaussianModel(0.1))
        e = run_tour(mcl, odo, feats, truth).errors()
        pre_ok = bool(np.all(e[t_kid - 10:t_kid] < 1.0))
        steps, metres = _recovery(e, t_kid, dist)
        out[g] = (pre_ok, steps, metres)
    return out


def run_omniview_kidnap(seed: int = 0, quick: bool = False, repeats: int | None = None,
                        execution: ExecutionConfig | None = None,
                        progress: ProgressFn | None = None) -> ExperimentResult:
    """Kidnapping: time to recover with and without grounded samples (``execution``: where the tours run;
    ``progress(done, total)`` after each tour)."""
    n_rep = repeats or (2 if quick else 20)
    samples = 2000 if quick else 6000
    world = build_world(seed, 200.0, QUICK_STORE) if quick else build_world(seed)
    rng = np.random.default_rng([seed, 40])
    no_lock = LockCheckConfig.off()
    variants = {"seed 003's filter (200 grounded)": MCLConfig.seed_filter(samples, 200),
                "200 grounded, no lock check": MCLConfig(n_samples=samples, n_grounded=200, lock=no_lock),
                "0, no lock check": MCLConfig(n_samples=samples, n_grounded=0, lock=no_lock),
                "200 + lock check (default)": MCLConfig(n_samples=samples, n_grounded=200),
                "0 + lock check": MCLConfig(n_samples=samples, n_grounded=0),
                "200 + lock check + resetting": MCLConfig(n_samples=samples, n_grounded=200,
                                                          recovery=RecoveryConfig.resetting())}
    tasks = []
    for r in range(n_rep):
        tour, F = unknown_tour_features(world, rng, 80.0 if quick else 120.0)
        T = len(tour.truth)
        t_kid = T // 3
        # carry the robot: the second part of the tour is replaced by one elsewhere in the store
        tour2, F2 = unknown_tour_features(world, rng, 60.0 if quick else 100.0)
        truth = np.vstack([tour.truth[:t_kid], tour2.truth])
        odo2 = tour2.odometry - tour2.odometry[0] + tour.odometry[t_kid - 1]  # odometry sees no motion
        odo2[:, 2] = tour2.odometry[:, 2] - tour2.odometry[0, 2] + tour.odometry[t_kid - 1, 2]
        c, s = np.cos(odo2[0, 2] - tour2.odometry[0, 2]), np.sin(odo2[0, 2] - tour2.odometry[0, 2])
        rel = tour2.odometry[:, :2] - tour2.odometry[0, :2]
        odo2[:, :2] = tour.odometry[t_kid - 1, :2] + rel @ np.array([[c, s], [-s, c]])
        odo = np.vstack([tour.odometry[:t_kid], odo2])
        feats = np.vstack([F[:t_kid], F2])
        step_len = np.r_[0.0, np.linalg.norm(np.diff(truth[:, :2], axis=0), axis=1)]
        step_len[t_kid] = 0.0
        tasks.append((world.graph, variants, r, odo, feats, truth, t_kid, np.cumsum(step_len)))
    runs = parallel_map(_kidnap_runs, tasks, execution, Ticks(progress, n_rep))
    res = {g: [run[g] for run in runs] for g in variants}
    rows, cells = [], []
    for g, lst in res.items():
        ok = [x for x in lst if x[0]]
        rec = [x for x in ok if x[1] is not None]
        steps = [x[1] for x in rec]
        metres = [x[2] for x in rec]
        row = {"grounded": g, "runs": len(lst), "localized_before": len(ok), "recovered": len(rec),
               "median_steps": float(np.median(steps)) if steps else None,
               "median_m": float(np.median(metres)) if metres else None,
               "max_steps": int(max(steps)) if steps else None}
        rows.append(row)
        cells.append([g, len(lst), len(ok), len(rec), row["median_steps"] if steps else "-",
                      f"{row['median_m']:.1f}" if metres else "-", row["max_steps"] if steps else "-"])
    text = "\n".join([
        f"omniview-kidnap: the robot carried to another aisle a third into the tour ({n_rep} runs, {samples} "
        "regular samples, SOC, sigma 0.1); recovery = error under 1 m for 10 steps in a row",
        format_table(["filter, grounded samples", "runs", "localized before", "recovered", "median steps", "median m",
                      "max steps"],
                     cells),
        "",
        "seed 003 III-C: grounded samples act as 'nuclei of crystallization' when a new localization is needed",
    ])
    return ExperimentResult(text, rows, {"grounded": rows, "repeats": n_rep})


def plot_omniview_sigma(result: ExperimentResult, out: Path) -> list[str]:
    """Mean error and losses against sigma, SOC and COC: ours, seed 003's plain filter and the seed's Table I."""
    rows = [r for r in result.rows if r["sigma"] != "empirical"]
    x = [r["sigma"] for r in rows]
    files = []
    for key, label, stem in (("mean_error_m", "mean error [m]", "error"), ("loss_pct", "losses [% of "
                                                                                       "steps]", "losses")):
        files.append(line_figure(out / f"omniview_sigma_{stem}.png", x,
                                 {"SOC": [r["soc"][key] for r in rows], "COC": [r["coc"][key] for r in rows],
                                  "seed's filter, SOC": [r["seed_filter_soc"][key] for r in rows],
                                  "seed's filter, COC": [r["seed_filter_coc"][key] for r in rows]},
                                 "sigma of the observation model [feature distance]", label,
                                 f"omniview-sigma: {label.split(' [')[0]} vs sigma (dashed: seed 003 Table I)",
                                 seed={"seed SOC": [r["seed_soc"][key] for r in rows],
                                       "seed COC": [r["seed_coc"][key] for r in rows]}, logy=True))
    return files


def plot_omniview_occlusion(result: ExperimentResult, out: Path) -> list[str]:
    """Mean error against occlusion, SOC and COC, ours and seed 003's plain filter (seed Fig. 6)."""
    e = result.extra
    return [line_figure(out / "omniview_occlusion.png", e["occlusion_pct"],
                        {"SOC": e["soc_mean_error_m"], "COC": e["coc_mean_error_m"],
                         "seed's filter, SOC": e["seed_filter_soc_mean_error_m"],
                         "seed's filter, COC": e["seed_filter_coc_mean_error_m"]}, "occlusion [% of the view]",
                        "mean error [m]", "omniview-occlusion: mean error vs occlusion (seed 003 Fig. 6)", hline=2.5,
                        hline_label="2.5 m: a step beyond is lost")]


def plot_omniview_kidnap(result: ExperimentResult, out: Path) -> list[str]:
    """Median and largest recovery time per variant."""
    rows = result.rows
    return [bar_figure(out / "omniview_kidnap.png", [r["grounded"] for r in rows],
                       {"median steps": [r["median_steps"] for r in rows], "max steps": [r["max_steps"] for r in rows]},
                       "steps until the error stays under 1 m [filter "
                       "steps]", "omniview-kidnap: recovery after kidnapping",
                       horizontal=True, xlabel="filter (grounded samples, lock check)", missing="not recovered",
                       values=True)]

OMNIVIEW_SIGMA = Experiment("omniview-sigma", run_omniview_sigma, plot=plot_omniview_sigma)
OMNIVIEW_OCCLUSION = Experiment("omniview-occlusion", run_omniview_occlusion, plot=plot_omniview_occlusion)
OMNIVIEW_KIDNAP = Experiment("omniview-kidnap", run_omniview_kidnap, plot=plot_omniview_kidnap)
