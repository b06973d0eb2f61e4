"""Seed 003 [Gross2003] Table II, Fig. 5 and the localization at the reference point, in the simulated store.

- Unknown tours as the seed's: UT1 (55 m), UT2 (47 m, "a demanding tour with a great number of natural
  occlusions and disturbances": here 12 people near the robot and 25 % of each view occluded), UT4 (340 m).
  Every tour starts with no prior pose (global localization). Table II (top): mean error, its standard
  deviation and the losses (error over 2.5 m) per tour; Fig. 5: the error along one run of each tour.
- The reference point (seed III-D.3, Table II bottom): tours that end at the teaching tour's re-calibration
  point; the error of the last estimate. The seed measures there because its tours' ground truth is
  odometry-labelled; ours is exact everywhere, so this row shows only the end-of-tour accuracy at a place
  with few disturbances.

Methods, each on the same tours and views: SOC and COC with our filter, and with seed 003's plain filter
(:meth:`MCLConfig.seed_filter`). The seed's text keeps Table II's SOC column (mean error and sigma, m): UT1 0.71
(0.25), UT2 0.93 (1.47), UT4 0.45 (0.20), and at the reference point after three tours 0.31 (0.04), 0.62 (0.08),
0.60 (0.07); its COC column is lost. Its text says SOC loses the position in under 0.5 % of the estimates, COC
fails almost completely on UT2 (2-30 m), and at the reference point both are about equal.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from indoorpose.execution import ExecutionConfig
from indoorpose.experiments._base import Experiment, ExperimentResult, ProgressFn, Ticks, parallel_map
from indoorpose.experiments.omniview_experiments import build_world, tour_errors, tour_metrics
from indoorpose.imaging.omni import sector_features
from indoorpose.sim.store import Viewing, make_tour, people_along, render_panoramas
from indoorpose.sim.store_world import N_SECTORS, QUICK_STORE, TEST_ODOMETRY_NOISE
from indoorpose.tables import format_table

__all__ = ["OMNIVIEW_TOURS", "run_omniview_tours", "TOURS"]

#: name -> (length m, people near the robot, occlusion % of each view)
TOURS = {"UT1": (55.0, 3, 0.0), "UT2": (47.0, 12, 25.0), "UT4": (340.0, 3, 0.0)}
CONFIGS = {"SOC": ("soc", 0.1), "COC": ("coc", 0.1), "seed filter SOC": ("soc", 0.1, "seed"),
           "seed filter COC": ("coc", 0.1, "seed")}
SEED_TEXT = {"UT1": "SOC < 0.5 % losses", "UT2": "COC 2-30 m (fails)", "UT4": "SOC smaller throughout",
             "reference point": "SOC = COC roughly"}
#: seed 003 Table II's SOC column as its text prints it: (mean error m, sigma m); three tours at the reference point
SEED_SOC = {"UT1": ((0.71, 0.25),), "UT2": ((0.93, 1.47),), "UT4": ((0.45, 0.20),),
            "reference point": ((0.31, 0.04), (0.62, 0.08), (0.60, 0.07))}


def _views(world, rng, length_m: float, people: int, occlusion: float, end_at=None):
    tour = make_tour(world.plan, rng, length_m, odometry_noise=TEST_ODOMETRY_NOISE, end_at=end_at)
    view = Viewing(luminance=1.0 + rng.uniform(-0.03, 0.03), color_temperature=rng.uniform(-0.02, 0.02),
                   pixel_noise=0.03, occlusion_pct=occlusion)
    ppl = people_along(tour, rng, people) if people else None
    return tour, sector_features(render_panoramas(world.plan, tour.truth, view, rng, ppl), N_SECTORS)


def run_omniview_tours(seed: int = 0, quick: bool = False, repeats: int | None = None,
                       execution: ExecutionConfig | None = None,
                       progress: ProgressFn | None = None) -> ExperimentResult:
    """Seed 003 Table II (UT1, UT2, UT4 and the reference point) and Fig. 5, ours and the seed's filter."""
    n_rep = repeats or (2 if quick else 20)
    n_ref = 2 if quick else 10
    scale = 0.3 if quick else 1.0
    samples = 2000 if quick else 6000
    world = build_world(seed, 200.0, QUICK_STORE) if quick else build_world(seed)
    rng = np.random.default_rng([seed, 40])
    tours, labels = [], []
    for name, (length, people, occ) in TOURS.items():
        for _ in range(n_rep):
            tours.append(_views(world, rng, length * scale, people, occ))
            labels.append(name)
    ref_len = 60.0 * scale
    for _ in range(n_ref):
        tours.append(_views(world, rng, ref_len, 3, 0.0, end_at=world.plan.reference_point))
        labels.append("reference point")
    tasks = [(world.graph, CONFIGS, r, t.odometry, F, t.truth, samples) for r, (t, F) in enumerate(tours)]
    runs = parallel_map(tour_errors, tasks, execution, Ticks(progress, len(tasks)))
    rows, cells = [], []
    for name in (*TOURS, "reference point"):
        idx = [i for i, lab in enumerate(labels) if lab == name]
        rec = {"tour": name, "runs": len(idx), "length_m": float(np.mean([tours[i][0].length_m for i in idx]))}
        cell = [name, f"{rec['length_m']:.0f}"]
        for m in CONFIGS:
            if name == "reference point":
                last = np.array([runs[i][m][-1] for i in idx])
                rec[m] = {"final_error_m": float(last.mean()), "final_sd_m": float(last.std()),
                          "final_lost": int(np.count_nonzero(last > 2.5))}
                cell.append(f"{last.mean():.2f} ({last.std():.2f})")
            else:
                met = tour_metrics([runs[i][m] for i in idx])
                rec[m] = met
                cell.append(f"{met['mean_error_m']:.2f} ({met['sd_error_m']:.2f}) {met['loss_pct']:.1f}%")
        seed_soc = SEED_SOC[name]
        rec["seed_soc"] = [{"mean_error_m": m, "sd_m": sd} for m, sd in seed_soc]
        cell.append(", ".join(f"{m:.2f} ({sd:.2f})" for m, sd in seed_soc))
        cell.append(SEED_TEXT[name])
        rows.append(rec)
        cells.append(cell)
    # Fig. 5: the first run of each tour
    courses = {}
    for name in TOURS:
        i = labels.index(name)
        d = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(tours[i][0].truth[:, :2], axis=0), axis=1))]
        courses[name] = {"distance_m": d.tolist(), **{m: np.asarray(runs[i][m]).tolist() for m in CONFIGS}}
    text = "\n".join([
        f"omniview-tours: seed 003 Table II and Fig. 5 in the simulated store (store seed {seed}, {len(world.graph)} "
        f"nodes; {n_rep} runs per tour (the seed: 50){', lengths x 0.3 (quick)' if quick else ''}, global "
        f"localization, {samples} + "
        f"200 "
        "samples, sigma 0.1; UT2 with 12 people and 25 % of each view occluded; reference point: "
        f"{n_ref} tours of {ref_len:.0f} m ending at the re-calibration point, the last estimate's error)",
        "cells: mean error m (sd) and losses (% of steps over 2.5 m); reference point: final error m (sd)",
        format_table(["tour", "m", *CONFIGS, "seed SOC m (sd)", "seed 003 (text)"], cells),
        "",
        "the seed's SOC column is its Table II's (the reference point: three tours); its COC column is not in its text",
        *_against_seed(rows),
    ])
    return ExperimentResult(text, rows, {"rows": rows, "repeats": n_rep}, {"courses": courses})


def _against_seed(rows: list[dict]) -> list[str]:
    """One line per tour: our SOC's mean error against the seed's, and which is smaller."""
    out = []
    for rec in rows:
        ours = rec["SOC"].get("mean_error_m", rec["SOC"].get("final_error_m"))
        seeds = [s["mean_error_m"] for s in rec["seed_soc"]]
        seed_mean = float(np.mean(seeds))
        verdict = "smaller than the seed's" if ours < min(seeds) else (
            "larger than the seed's: worse" if ours > max(seeds) else "within the seed's range")
        out.append(f"{rec['tour']}: our SOC {ours:.2f} m against the seed's {seed_mean:.2f} m"
                   f"{' (mean of its three)' if len(seeds) > 1 else ''}: {verdict}")
    return out


def plot_omniview_tours(result: ExperimentResult, out: Path) -> list[str]:
    """Seed Fig. 5: the error along one run of each tour, with the 2.5 m loss line."""
    from indoorpose.figures import SERIES_STYLES, finish, legend_outside, subplots

    out.mkdir(parents=True, exist_ok=True)
    courses = result.extra["courses"]
    fig, axes = subplots(len(courses), 1, figsize=(9.0, 2.6 * len(courses)), squeeze=False)
    for ax, (name, c) in zip(axes[:, 0], courses.items()):
        for (_, line), m in zip(SERIES_STYLES, CONFIGS):
            ax.plot(c["distance_m"], c[m], line, label=m, lw=1.2)
        ax.axhline(2.5, color="grey", lw=0.8, ls=":", label="2.5 m (lost)")
        ax.set_yscale("log")
        ax.set_xlabel("distance travelled [m]")
        ax.set_ylabel("error [m]")
        ax.set_title(f"omniview-tours: {name}, error along the tour (seed 003 Fig. 5)", fontsize=10)
        ax.grid(alpha=0.3)
        legend_outside(ax)
    path = out / "omniview_tours_fig5.png"
    finish(fig, path)
    return [str(path)]


OMNIVIEW_TOURS = Experiment("omniview-tours", run_omniview_tours, plot=plot_omniview_tours)
