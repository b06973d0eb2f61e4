"""Seed 004's image pre-retrieval in the simulated store of seed 003 [Gross2003].

- ``retrieval``: the database is one grey panorama per reference node (teaching conditions), the
  queries are views of unknown tours (illumination residual, pixel noise, people). A query is
  answered right at k when one of the top k places lies within 2 m of the true position. GIRC with
  three thresholds (rough entropy, minimum error, Otsu) and three pre-filters is compared with a
  grey-histogram intersection, tiny-image correlation and, for reference, the omniview filter's own
  16-sector colour comparison (SOC against every node and heading). Query times over the store's
  database and over 1,000 and 10,000 precomputed entries (the database tiled; a query's cost does
  not depend on content), for the panoramas and for 640 x 480 images.
- ``retrieval-global``: global localization of the omniview MCL with and without pre-retrieval
  (the top-5 GIRC places, headings from the best circular shift, injected as a mixture proposal
  every step), from the seed's uniform start and from the observation start; steps and metres
  until the error stays under 1 m.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from indoorpose.execution import ExecutionConfig
from indoorpose.experiments._base import (
    Experiment,
    ExperimentResult,
    ProgressFn,
    Ticks,
    executor_for,
    parallel_map,
)
from indoorpose.experiments._figures import bar_figure
from indoorpose.experiments.omniview_experiments import build_world, first_fix
from indoorpose.filters.omniview import GaussianModel, MCLConfig, OmniviewMCL, ProposalConfig, run_tour
from indoorpose.imaging.omni import sector_features
from indoorpose.retrieval.baselines import HistogramIndex, TinyImageIndex
from indoorpose.retrieval.girc import GircConfig, GircIndex, describe
from indoorpose.sim.store import (
    Viewing,
    make_tour,
    omni_image_from_panorama,
    people_along,
    render_panoramas,
)
from indoorpose.sim.store_world import N_SECTORS, QUICK_STORE, TEST_ODOMETRY_NOISE, grey_panoramas
from indoorpose.tables import format_table

__all__ = ["RETRIEVAL", "RETRIEVAL_GLOBAL", "girc_hints", "run_retrieval", "run_retrieval_global"]

RIGHT_M = 2.0


def _unknown_views(world, rng, length_m: float):
    """An unknown tour: truth, odometry, panoramas (same conditions as the omniview experiments)."""
    tour = make_tour(world.plan, rng, length_m, odometry_noise=TEST_ODOMETRY_NOISE)
    view = Viewing(luminance=1.0 + rng.uniform(-0.03, 0.03), color_temperature=rng.uniform(-0.02, 0.02),
                   pixel_noise=0.03)
    pan = render_panoramas(world.plan, tour.truth, view, rng, people_along(tour, rng, 3))
    return tour, pan


def _node_db_images(world, rng) -> NDArray[np.uint8]:
    pan = np.concatenate([render_panoramas(world.plan, world.graph.poses[i:i + 500], Viewing(), rng)
                          for i in range(0, len(world.graph), 500)])
    return pan


def girc_hints(index: GircIndex, grey: NDArray[np.uint8], k: int = 5) -> NDArray[np.float64]:
    """Top-k GIRC places of a grey panorama as pose hints (k, 3).

    The heading is the place's node heading plus the best circular shift: panorama columns run
    counter-clockwise from the heading, so a view whose mask matches the node's after rolling by
    s columns was taken at heading ``phi_node + s 2 pi / columns``.
    """
    r = index.query(grey, k, circular=True)
    if r.poses is None:
        raise ValueError("the GIRC index was built without poses: it gives no pose hints")
    poses = r.poses.copy()
    poses[:, 2] = np.angle(np.exp(1j * (poses[:, 2] + r.shift * (2 * math.pi / index.grid[1]))))
    return poses


def _recall(ranked_poses: list[NDArray], truth: NDArray) -> tuple[float, float]:
    hit1 = [np.hypot(*(p[0, :2] - t[:2])) <= RIGHT_M for p, t in zip(ranked_poses, truth)]
    hit5 = [np.any(np.hypot(*(p[:5, :2] - t[:2]).T) <= RIGHT_M) for p, t in zip(ranked_poses, truth)]
    return 100.0 * float(np.mean(hit1)), 100.0 * float(np.mean(hit5))


def _time_ms(fn, n: int = 5) -> float:
    fn()
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n * 1000.0


def _tiled(index: GircIndex, n: int) -> GircIndex:
    """A copy of an index tiled to ``n`` entries (for timing only)."""
    rep = int(math.ceil(n / len(index)))
    out = GircIndex.__new__(GircIndex)
    out.config, out.grid, out.image_shape = index.config, index.grid, index.image_shape
    out.lower = np.tile(index.lower, (rep, 1, 1))[:n]
    out.upper = np.tile(index.upper, (rep, 1, 1))[:n]
    out.n_lower = np.tile(index.n_lower, rep)[:n]
    out.thresholds = np.tile(index.thresholds, rep)[:n]
    out.names = [str(i) for i in range(n)]
    out.poses = None
    return out


GIRC_VARIANTS = {  # panoramas of 24 x 128: 2 x 2 granules for the threshold and the masks
    "GIRC rough entropy + Gaussian (seed)": GircConfig(threshold="rough-entropy", smoothing="gaussian", granule=2,
                                                        mask_granule=2),
    "GIRC rough entropy + median": GircConfig(threshold="rough-entropy", smoothing="median", granule=2,
                                              mask_granule=2),
    "GIRC rough entropy, no filter": GircConfig(threshold="rough-entropy", smoothing="none", granule=2,
                                                mask_granule=2),
    "GIRC minimum error + Gaussian": GircConfig(threshold="min-error", smoothing="gaussian", mask_granule=2),
    "GIRC Otsu + Gaussian": GircConfig(threshold="otsu", smoothing="gaussian", mask_granule=2),
    "GIRC rough entropy, 4 x 4 granules": GircConfig(threshold="rough-entropy", smoothing="gaussian", granule=4,
                                                     mask_granule=4),
    "crisp object masks (1 x 1 granules)": GircConfig(threshold="rough-entropy", smoothing="gaussian", granule=2,
                                                      mask_granule=1),
}


#: queries per task: a GIRC query over the full store's 2,223 places takes 8-60 ms
_QUERIES_PER_TASK = 100


def _rank(index, config: GircConfig | None, queries: NDArray[np.uint8]) -> list[NDArray[np.float64]]:
    """The poses (5, 3) of the 5 best places for each grey query (N, H, W) in ``index``: GIRC descriptors of
    ``config`` compared with every circular shift, or (``config`` None) the baseline index's own comparison."""
    if config is None:
        return [index.query(g, 5).poses for g in queries]
    return [index.query(describe(g, config), 5, circular=True).poses for g in queries]


def run_retrieval(seed: int = 0, quick: bool = False, execution: ExecutionConfig | None = None,
                  progress: ProgressFn | None = None) -> ExperimentResult:
    """GIRC vs plain baselines on the store's place database: recall@1/5 within 2 m, query times.

    The store, its database and the query tours are drawn here; the queries are ranked in batches of
    ``_QUERIES_PER_TASK``, tasks where ``execution`` says (None: this process), with the same recall anywhere. The
    query times are measured here, one query at a time, after the batches.
    """
    with executor_for(execution) as ex:
        return _retrieval(seed, quick, ex, progress)


def _retrieval(seed: int, quick: bool, ex, progress: ProgressFn | None) -> ExperimentResult:
    world = build_world(seed, 200.0, QUICK_STORE) if quick else build_world(seed)
    rng = np.random.default_rng([seed, 50])
    db_pan = _node_db_images(world, rng)
    db_grey = grey_panoramas(db_pan)
    poses = world.graph.poses
    n_tours, step = (2, 6) if quick else (10, 4)
    pans, truths = [], []
    for _ in range(n_tours):  # under half a second each
        tour, pan = _unknown_views(world, rng, 30.0 if quick else 100.0)
        pans.append(pan[::step])
        truths.append(tour.truth[::step])
    q_pan = np.concatenate(pans)
    q_truth = np.concatenate(truths)
    q_grey = grey_panoramas(q_pan)
    batches = [q_grey[a:a + _QUERIES_PER_TASK] for a in range(0, len(q_grey), _QUERIES_PER_TASK)]
    tick = Ticks(progress, (len(GIRC_VARIANTS) + 2) * len(batches) + 1)  # each method's batches, then SOC

    def ranked_by(index, config):
        shared = ex.share(index)
        parts = parallel_map(_rank, [(shared, config, q) for q in batches], ex, tick)
        return [p for part in parts for p in part]

    rows, cells = [], []

    def add(name, ranked, ms_db, ms_1k=None, ms_10k=None):
        r1, r5 = _recall(ranked, q_truth)
        row = {"method": name, "recall_at_1_pct": r1, "recall_at_5_pct": r5, "query_ms_db": ms_db,
               "query_ms_1000": ms_1k, "query_ms_10000": ms_10k}
        rows.append(row)
        cells.append([name, f"{r1:.1f}", f"{r5:.1f}", f"{ms_db:.2f}",
                      "-" if ms_1k is None else f"{ms_1k:.2f}", "-" if ms_10k is None else f"{ms_10k:.2f}"])

    for name, cfg in GIRC_VARIANTS.items():
        index = GircIndex.from_images(list(db_grey), poses=poses, config=cfg)
        ranked = ranked_by(index, cfg)
        q0 = describe(q_grey[0], cfg)
        ms_db = _time_ms(lambda: index.query(q0, 5, circular=True))
        big = {n: _tiled(index, n) for n in (1000, 10000)}
        add(name, ranked, ms_db, *[_time_ms(lambda b=big[n]: b.query(q0, 5, circular=True)) for n in (1000, 10000)])
    hist = HistogramIndex(list(db_grey), poses=poses)
    add("grey histogram intersection", ranked_by(hist, None), _time_ms(lambda: hist.query(q_grey[0])))
    tiny = TinyImageIndex(list(db_grey), poses=poses, size=(32, 6), circular=True)
    add("tiny image correlation (32 x 6, circular)", ranked_by(tiny, None), _time_ms(lambda: tiny.query(q_grey[0])))
    # the omniview filter's own view comparison, for reference
    mcl = OmniviewMCL(world.graph, MCLConfig(n_samples=10, n_grounded=0), np.random.default_rng(0))
    feats = sector_features(q_pan, N_SECTORS)

    def soc_rank(f):
        E = mcl.node_errors(f).min(axis=1)
        return poses[np.argsort(E)[:5]]

    add("omniview SOC, 16 sector colours", [soc_rank(f) for f in feats], _time_ms(lambda: soc_rank(feats[0]), 2))
    tick()

    # 640 x 480 images: GIRC query time over 1,000 and 10,000 precomputed entries
    omni = [omni_image_from_panorama(p) for p in db_pan[:50]]
    cfg640 = GircConfig(mask_granule=8)
    idx640 = GircIndex.from_images(omni, config=cfg640)
    q640 = describe(omni_image_from_panorama(q_pan[0]), cfg640)
    t640 = {n: _time_ms(lambda b=_tiled(idx640, n): b.query(q640, 5)) for n in (1000, 10000)}
    t_desc = _time_ms(lambda: describe(omni[0], cfg640), 10)
    text = "\n".join([
        f"retrieval: seed 004's GIRC in the simulated store (store seed {seed}): database = {len(poses)} reference "
        f"nodes' grey panoramas ({db_grey.shape[1]} x {db_grey.shape[2]}), queries = {len(q_grey)} views of "
        f"{n_tours} unknown tours (illumination residual, noise, people); right = a place within {RIGHT_M:g} m",
        format_table(["method", "recall@1 %", "recall@5 %", f"ms/query ({len(poses)})", "ms (1,000)", "ms (10,000)"],
                     cells),
        "",
        f"640 x 480 images (8 x 8 mask granules, 60 x 80 grid, no shifts): GIRC query {t640[1000]:.2f} ms over 1,000, "
        f"{t640[10000]:.2f} ms over 10,000 precomputed entries (target <= 20 ms); describing one image "
        f"(smoothing, rough-entropy threshold, masks) {t_desc:.2f} ms",
        "seed 004 reports no retrieval figures; it claims OSR is cheap and robust, which the times support and the "
        "recall columns put in proportion",
    ])
    summary = {"queries": int(len(q_grey)), "database": int(len(poses)),
               "girc_640x480_ms": {"1000": t640[1000], "10000": t640[10000]}, "describe_640x480_ms": t_desc}
    return ExperimentResult(text, rows, summary)


def _global_run(graph, samples: int, start: Literal["observation", "uniform"], r: int, odometry, features, truth,
                hints) -> NDArray[np.float64]:
    """One global localization on one tour (a task): the position error per step, m."""
    mcl = OmniviewMCL(graph, MCLConfig(n_samples=samples, proposal=ProposalConfig(start=start)),
                      np.random.default_rng([r, 11]), GaussianModel(0.1))
    return run_tour(mcl, odometry, features, truth, hints).errors()


def _cell(value, fmt: str) -> str:
    return "-" if value is None else format(value, fmt)


def _global_row(name: str, runs: list) -> dict:
    """One start variant's row: starts, fixes, steps and metres to the fix, mean error, loss rate (> 2.5 m)."""
    fixed = [x for x in runs if x[0] is not None]
    steps = [x[0] for x in fixed]
    metres = [x[1] for x in fixed]
    e = np.concatenate([x[2] for x in runs])
    return {"variant": name, "starts": len(runs), "fixed": len(fixed),
            "median_steps": float(np.median(steps)) if steps else None,
            "mean_steps": float(np.mean(steps)) if steps else None,
            "median_m": float(np.median(metres)) if metres else None,
            "max_steps": int(max(steps)) if steps else None,
            "mean_error_m": float(e.mean()), "loss_pct": float(100 * np.mean(e > 2.5))}


def run_retrieval_global(seed: int = 0, quick: bool = False, repeats: int | None = None,
                         progress: ProgressFn | None = None,
                         execution: ExecutionConfig | None = None) -> ExperimentResult:
    """Global localization with and without GIRC pre-retrieval (mixture proposal), >= 20 starts.

    The tours and their GIRC hints are made here, in order; each (tour, variant) run is a task on ``execution``."""
    n_rep = repeats or (3 if quick else 20)
    samples = 2000 if quick else 6000
    world = build_world(seed, 200.0, QUICK_STORE) if quick else build_world(seed)
    rng = np.random.default_rng([seed, 60])
    cfg = GIRC_VARIANTS["GIRC rough entropy + Gaussian (seed)"]
    index = GircIndex.from_images(list(grey_panoramas(_node_db_images(world, rng))), poses=world.graph.poses,
                                  config=cfg)
    # our filter throughout (adaptive error scale, gain tracking, lock check): the rows differ in the start and the
    # hints only; "uniform" is seed 003's start, not its filter
    variants = {("uniform", False): "uniform start", ("uniform", True): "uniform start + GIRC",
                ("observation", False): "observation start", ("observation", True): "observation start + GIRC"}
    res: dict[tuple, list] = {k: [] for k in variants}
    tick = Ticks(progress, n_rep * len(variants))
    tasks, dists = [], []
    for r in range(n_rep):
        tour, pan = _unknown_views(world, rng, 40.0 if quick else 60.0)
        F = sector_features(pan, N_SECTORS)
        grey = grey_panoramas(pan)
        hints = [girc_hints(index, g) for g in grey]
        step_len = np.r_[0.0, np.linalg.norm(np.diff(tour.truth[:, :2], axis=0), axis=1)]
        dists.append(np.cumsum(step_len))
        tasks += [(world.graph, samples, start, r, tour.odometry, F, tour.truth, hints if use else None)
                  for start, use in variants]
    for k, e in enumerate(parallel_map(_global_run, tasks, execution, tick)):
        f = first_fix(e)
        dist = dists[k // len(variants)]
        res[list(variants)[k % len(variants)]].append((f, None if f is None else float(dist[f]), e))
    rows = [_global_row(name, res[k]) for k, name in variants.items()]
    cells = [[r["variant"], r["starts"], r["fixed"], _cell(r["median_steps"], ".1f"), _cell(r["mean_steps"], ".1f"),
              _cell(r["median_m"], ".2f"), _cell(r["max_steps"], "d"), f"{r['mean_error_m']:.2f}",
              f"{r['loss_pct']:.2f}"] for r in rows]
    text = "\n".join([
        f"retrieval-global: omniview MCL global localization with GIRC pre-retrieval (store seed {seed}, {n_rep} "
        f"unknown tours from random starts, {samples} + 200 grounded samples, SOC, sigma 0.1); GIRC: top-5 places of "
        "each view, 10 % of the samples drawn around them every step; fixed = error under 1 m for 10 steps",
        format_table(["variant", "starts", "fixed", "median steps", "mean steps", "median m", "max steps",
                      "mean error m", "loss %"], cells),
    ])
    return ExperimentResult(text, rows, {"variants": rows, "repeats": n_rep})


def plot_retrieval(result: ExperimentResult, out: Path) -> list[str]:
    """Recall at 1 and 5 per method."""
    rows = result.rows
    return [bar_figure(out / "retrieval.png", [r["method"] for r in rows],
                       {"recall@1": [r["recall_at_1_pct"] for r in rows],
                        "recall@5": [r["recall_at_5_pct"] for r in rows]},
                       "recall [% of queries within 2 m]", "retrieval: GIRC vs baselines", horizontal=True,
                       xlabel="method")]


def plot_retrieval_global(result: ExperimentResult, out: Path) -> list[str]:
    """Steps to the first fix and mean error per start variant."""
    rows = result.rows
    return [bar_figure(out / "retrieval_global.png", [r["variant"] for r in rows],
                       {"median steps to fix": [r["median_steps"] for r in rows],
                        "max steps to fix": [r["max_steps"] for r in rows]},
                       "steps to a fix [filter steps]", "retrieval-global: global localization with and without "
                                                        "pre-retrieval",
                       horizontal=True, xlabel="variant", values=True)]

RETRIEVAL = Experiment("retrieval", run_retrieval, plot=plot_retrieval)
RETRIEVAL_GLOBAL = Experiment("retrieval-global", run_retrieval_global, plot=plot_retrieval_global)
