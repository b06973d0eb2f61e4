"""Seed 000's Tukey weights examined: its Figs. 10/11, and when Tukey beats unit weight.

- ``coded-weights`` (seed Figs. 10 and 11): the residuals and Tukey weights of experiment 1's group 1
  (the same rendered image as ``coded-exp1``'s first group), for the seed's resection as printed (a weight
  per image coordinate, eqs. 25-27 with c = 8) and ours (a weight per point), binned by |v| / m0 as the seed's
  Fig. 11 does, with the |v| / m0 at which each weight reaches zero. The seed's figures put zero weight
  above 2 m0; with c = 8 the weight only reaches zero at ``c MAD / m0`` (about 5.4 m0 per coordinate and
  9.4 m0 per point for Gaussian residuals), so the figures and c = 8 cannot both hold.
- ``coded-blunders``: the seed's Tukey gains (35.6 / 56.0 % in Table 2, 42.2 / 43.7 % in Table 3) against the
  kinds of error its setting had - image noise only, calibration and survey errors, a mis-decoded target
  (matched to another target's coordinates), one target surveyed 5 cm off, a partly occluded target (its
  centre moved by 15-40 % of its image radius), one coordinate off, and 5 % blunders of 3-15 px - on both
  experiments' layouts without rendering: the targets are projected with the camera, every method gets the
  same draws.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from indoorpose.camera import Camera
from indoorpose.execution import ExecutionConfig
from indoorpose.experiments._base import Experiment, ExperimentResult, ProgressFn, Ticks, parallel_map
from indoorpose.experiments.coded_experiments import exp1_scene, exp2_scene, sony_qx1_camera, station_view
from indoorpose.sim.render import look_at
from indoorpose.solvers.resection import Resection, ResectionConfig, resect
from indoorpose.tables import format_table

__all__ = ["CODED_WEIGHTS", "CODED_BLUNDERS", "run_coded_weights", "run_coded_blunders", "zero_weight_ratio"]

#: seed 000 Fig. 11: weights of the observations below m0, in 1-2 m0 and above 2 m0 (min, max)
SEED_FIG11 = {"< 1 m0": (0.57, 1.00), "1-2 m0": (0.36, 0.90), "> 2 m0": (0.0, 0.0)}
#: median |v| / sigma of Gaussian residuals: of one coordinate, and of a 2-D residual's length (Rayleigh)
GAUSS_MAD_COORDINATE = 0.6745
GAUSS_MAD_POINT = math.sqrt(2.0 * math.log(2.0))


def zero_weight_ratio(residuals, weight_per: str, tukey_c: float, m0: float) -> float:
    """The |v| / m0 beyond which the Tukey weight is zero: ``c MAD / m0`` (eqs. 26-27).

    Parameters
    ----------
    residuals : array_like, shape (N, 2)
        Pixels.
    weight_per : {"coordinate", "point"}
    tukey_c : float
    m0 : float
        Standard deviation of unit weight, pixels.
    """
    r = np.asarray(residuals, float)
    mad = np.median(np.abs(r)) if weight_per == "coordinate" else math.sqrt(np.median(np.sum(r * r, axis=1)))
    return float(tukey_c * mad / m0)


def _observations(res: Resection, weight_per: str) -> tuple[np.ndarray, np.ndarray]:
    """|v| / m0 and the weight of each observation: the 2N coordinates, or the N points' residual lengths."""
    if weight_per == "coordinate":
        return np.abs(res.residuals).reshape(-1) / res.sigma0, res.coordinate_weights.reshape(-1)
    return np.hypot(res.residuals[:, 0], res.residuals[:, 1]) / res.sigma0, res.weights


def _bins(ratio: np.ndarray, weight: np.ndarray) -> dict:
    out = {}
    for name, sel in (("< 1 m0", ratio < 1), ("1-2 m0", (ratio >= 1) & (ratio <= 2)), ("> 2 m0", ratio > 2)):
        w = weight[sel]
        out[name] = {"n": int(sel.sum()), "min": float(w.min()) if w.size else None,
                     "max": float(w.max()) if w.size else None}
    return out


def run_coded_weights(seed: int = 0, quick: bool = False, progress: ProgressFn | None = None) -> ExperimentResult:
    """Seed 000 Figs. 10/11: residuals and Tukey weights of experiment 1's group 1, the seed's and ours."""
    cam = sony_qx1_camera(0.25 if quick else 1.0)
    scene = exp1_scene(np.random.default_rng(seed))
    tick = Ticks(progress, 1)
    # the same draws as coded-exp1's group 1 (its station 0's stream): the look-at jitter, then the station's view
    rng = np.random.default_rng([seed, 0])
    target = scene.look_at + rng.normal(0, 0.1, 3)
    view = station_view(scene.world, cam, scene.truths[0], target, rng, up=tuple(scene.up))
    tick()
    dets = view.centres("seed-centre")
    P = np.array([view.site.marker(d.family, d.id).center for d in dets])
    uv = np.array([d.center for d in dets])
    variants = {"seed (per coordinate)": ("coordinate", ResectionConfig.seed(start_height=scene.start_height)),
                "ours (per point)": ("point", ResectionConfig())}
    rows: list[dict] = []
    summary: dict[str, dict] = {}
    for label, (per, cfg) in variants.items():
        res = resect(P, uv, view.camera, config=cfg)
        if not res.ok:
            summary[label] = {"failed": res.reason}
            continue
        ratio, weight = _observations(res, per)
        zero = zero_weight_ratio(res.residuals, per, cfg.tukey_c, res.sigma0)
        gauss = cfg.tukey_c * (GAUSS_MAD_COORDINATE if per == "coordinate" else GAUSS_MAD_POINT)
        # the c that would put the zero at 2 m0, as the seed's Fig. 11 shows
        c_fig = 2.0 * cfg.tukey_c / zero
        summary[label] = {"m0_px": float(res.sigma0), "observations": int(ratio.size), "bins": _bins(ratio, weight),
                          "zero_weight_at_m0": zero, "gaussian_zero_weight_at_m0": gauss,
                          "c_for_zero_at_2_m0": c_fig,
                          "weight_at_1_m0": float((1 - min(1.0 / zero, 1.0) ** 2) ** 2),
                          "weight_at_2_m0": float((1 - min(2.0 / zero, 1.0) ** 2) ** 2),
                          "rejected": int(np.count_nonzero(weight == 0))}
        for k, (q, w) in enumerate(zip(ratio, weight)):
            rows.append({"variant": label, "observation": k, "v_over_m0": float(q), "weight": float(w)})
    table = []
    for b, (lo, hi) in SEED_FIG11.items():
        cells = [f"weights of |v| {b}", f"{lo:.2f}-{hi:.2f}"]
        for label in variants:
            s = summary[label]
            if "bins" not in s:
                cells.append("failed")
                continue
            bb = s["bins"][b]
            cells.append(f"{bb['min']:.2f}-{bb['max']:.2f} (n={bb['n']})" if bb["n"] else "none (n=0)")
        table.append(cells)
    for key, lab, seed_val in (("zero_weight_at_m0", "weight zero beyond |v| / m0", "2"),
                               ("gaussian_zero_weight_at_m0", "  the same for Gaussian residuals", "-"),
                               ("weight_at_1_m0", "weight at |v| = 1 m0", "0.57-1.00"),
                               ("weight_at_2_m0", "weight at |v| = 2 m0", "about 0.36"),
                               ("c_for_zero_at_2_m0", "c that puts the zero at 2 m0", "8 (printed)"),
                               ("m0_px", "m0 [px]", "< 0.25 mm")):
        table.append([lab, seed_val] + [f"{summary[v][key]:.2f}" if key in summary[v] else "-" for v in variants])
    text = "\n".join([
        f"coded-weights: seed 000 Figs. 10/11, experiment 1 group 1 in simulation ({len(dets)} targets, the image of "
        f"coded-exp1's group 1, {'quick: 1/4 resolution' if quick else 'full resolution'}); Tukey c = 8; |v| of a "
        "coordinate (seed) or of a point's residual vector (ours), m0 = sigma0 of the resection",
        format_table(["figure", "seed 000", *variants], table),
        "",
        "With c = 8 a weight is zero only beyond c MAD = 8 x 0.67 m0 = 5.4 m0 per coordinate (Gaussian residuals); the "
        "seed's Fig. 11 (zero above 2 m0, 0.57 at 1 m0) needs c MAD = 2 m0, i.e. c near 3, and its example (0.75 mm, "
        "'more than three times m0', weight zero) is also below 5.4 m0: the printed figures and c = 8 disagree.",
    ])
    return ExperimentResult(text, rows, summary)


def plot_coded_weights(result: ExperimentResult, out: Path) -> list[str]:
    """Seed Fig. 10 (|v| / m0 and weight per observation) and Fig. 11 (weight against |v| / m0)."""
    from indoorpose.figures import finish, legend_outside, subplots

    out.mkdir(parents=True, exist_ok=True)
    variants = sorted({r["variant"] for r in result.rows})
    fig, axes = subplots(len(variants), 1, figsize=(9.0, 2.8 * len(variants)), squeeze=False)
    for ax, v in zip(axes[:, 0], variants):
        rr = [r for r in result.rows if r["variant"] == v]
        k = np.arange(len(rr))
        ax.bar(k, [r["v_over_m0"] for r in rr], color="tab:blue", label="|v| / m0")
        ax.set_ylabel("|v| / m0 [1]")
        ax.set_xlabel("observation [index]" + (" (x, y of each target)" if "coordinate" in v else " (target)"))
        ax2 = ax.twinx()
        ax2.plot(k, [r["weight"] for r in rr], "o", color="tab:red", label="Tukey weight P")
        ax2.set_ylim(-0.05, 1.05)
        ax2.set_ylabel("weight P [1]")
        ax.set_title(f"coded-weights: residual and weight of each observation, {v}", fontsize=10)
        h1, l1 = ax.get_legend_handles_labels()
        h2, l2 = ax2.get_legend_handles_labels()
        legend_outside(ax2, h1 + h2, l1 + l2)
    paths = [str(out / "coded_weights_fig10.png")]
    finish(fig, paths[0])
    fig, ax = subplots(figsize=(8.0, 4.5))
    for (marker, colour), v in zip((("o", "tab:blue"), ("s", "tab:orange")), variants):
        rr = [r for r in result.rows if r["variant"] == v]
        ax.plot([r["v_over_m0"] for r in rr], [r["weight"] for r in rr], marker, color=colour, alpha=0.7,
                label=f"{v}: observations")
        zero = result.summary[v]["zero_weight_at_m0"]
        q = np.linspace(0, max(zero * 1.1, 3.0), 200)
        ax.plot(q, (1 - np.minimum(q / zero, 1.0) ** 2) ** 2, "-", color=colour,
                label=f"{v}: eq. 25, zero at {zero:.1f} m0")
    for (lo, hi), (a, b) in zip(SEED_FIG11.values(), ((0, 1), (1, 2), (2, 3))):
        ax.fill_between([a, b], [lo, lo], [hi, hi], color="grey", alpha=0.25,
                        label="seed Fig. 11: weight range" if a == 0 else None)
    ax.set_xlabel("|v| / m0 [1]")
    ax.set_ylabel("Tukey weight P [1]")
    ax.set_title("coded-weights: weight against |v| / m0 (seed Fig. 11), c = 8", fontsize=10)
    ax.grid(alpha=0.3)
    legend_outside(ax)
    paths.append(str(out / "coded_weights_fig11.png"))
    finish(fig, paths[1])
    return paths


# --- coded-blunders -------------------------------------------------------------------------------------------

KINDS = ("noise only", "calibration + survey", "mis-decoded target", "target surveyed 5 cm off",
         "occluded target", "one coordinate off", "5% blunders 3-15 px")
METHODS = {"unit": ResectionConfig(weighting="unit"), "Tukey (ours)": ResectionConfig(),
           "Tukey (seed, per coordinate)": replace(ResectionConfig.seed(), start="pnp")}
NOISE_PX = 0.5


def _visible(cam: Camera, R, S, P, normals) -> np.ndarray:
    """Indices of the targets in the image and facing the camera."""
    uv = cam.project(P, R, S)
    facing = np.einsum("ij,ij->i", normals, S - P) > 0
    width, height = cam.known_size()
    inside = (uv[:, 0] > 20) & (uv[:, 0] < width - 20) & (uv[:, 1] > 20) & (uv[:, 1] < height - 20)
    depth = (P - S) @ R[2]
    return np.flatnonzero(facing & inside & (depth > 0))


def _trial(kind: str, cam: Camera, R, S, P, radius_px, rng) -> tuple[np.ndarray, np.ndarray, Camera]:
    """One draw of ``kind``: world points (n, 3) as the resection is given them, pixels (n, 2) and the calibration."""
    n = len(P)
    uv = cam.project(P, R, S) + rng.normal(0, NOISE_PX, (n, 2))
    known = P.copy()
    calib = cam
    i = int(rng.integers(n))
    if kind == "calibration + survey":
        f = 1 + rng.normal(0, 0.003, 2)
        c = rng.normal(0, 2.0, 2)
        calib = Camera(cam.fx * f[0], cam.fy * f[1], cam.cx + c[0], cam.cy + c[1], cam.dist, cam.width, cam.height)
        known = known + rng.normal(0, 0.002, known.shape)
    elif kind == "mis-decoded target":
        j = (i + 1 + int(rng.integers(n - 1))) % n
        known[i] = P[j]
    elif kind == "target surveyed 5 cm off":
        d = rng.normal(0, 1, 3)
        known[i] = P[i] + 0.05 * d / np.linalg.norm(d)
    elif kind == "occluded target":
        a = rng.uniform(0, 2 * np.pi)
        uv[i] += rng.uniform(0.15, 0.4) * radius_px[i] * np.array([math.cos(a), math.sin(a)])
    elif kind == "one coordinate off":
        uv[i, int(rng.integers(2))] += rng.choice([-1, 1]) * rng.uniform(10, 20)
    elif kind == "5% blunders 3-15 px":
        for k in np.flatnonzero(rng.random(n) < 0.05):
            a = rng.uniform(0, 2 * np.pi)
            uv[k] += rng.uniform(3, 15) * np.array([math.cos(a), math.sin(a)])
    return known, uv, calib


def _layouts(rng: np.random.Generator):
    """(name, camera, [(R, S)], P (n, 3), normals (n, 3), target diameter m) of both experiments' layouts."""
    cam = sony_qx1_camera(1.0)
    e1 = exp1_scene(rng)
    P1 = np.array([m.center for m in e1.world])
    N1 = np.array([m.normal for m in e1.world])
    poses1 = []
    for S in e1.truths:
        poses1.append((look_at(S, e1.look_at + rng.normal(0, 0.1, 3), world_up=tuple(e1.up)), np.asarray(S, float)))
    _, truths2, world2 = exp2_scene(rng)
    P2 = np.array([m.center for m in world2])
    N2 = np.array([m.normal for m in world2])
    poses2 = []
    for S in truths2:
        look = np.array([S[0] + 0.35 * np.sign(S[0]) * (abs(S[0]) > 3.0), 1.6, -0.9])
        poses2.append((look_at(S, look + rng.normal(0, 0.05, 3)), np.asarray(S, float)))
    d = next(iter(e1.world)).size
    return [("exp1", cam, poses1, P1, N1, d), ("exp2", cam, poses2, P2, N2, d)]


def _blunder_errors(draws: list) -> dict[str, list]:
    """Each method's camera-centre error (3,) on each ``(known, uv, calib, S)`` draw, NaN where it failed (a
    task)."""
    errs: dict[str, list] = {m: [] for m in METHODS}
    for known, uv, calib, S in draws:
        for m, cfg in METHODS.items():
            r = resect(known, uv, calib, config=cfg)
            errs[m].append(r.camera_center - S if r.ok else np.full(3, np.nan))
    return errs


def run_coded_blunders(seed: int = 0, quick: bool = False, progress: ProgressFn | None = None,
                       execution: ExecutionConfig | None = None, trials: int | None = None) -> ExperimentResult:
    """When Tukey weight beats unit weight: each kind of error of the seed's setting, paired draws.

    The draws are made here, in order; each (layout, kind)'s resections are a task on ``execution``.

    Parameters
    ----------
    seed : int
    quick : bool
        10 draws per camera position and kind of error instead of 100.
    progress : callable, optional
    execution : ExecutionConfig or Executor, optional
    trials : int, optional
        Draws per camera position and kind of error (overrides ``quick``).
    """
    if trials is not None and trials < 1:
        raise ValueError(f"trials must be at least 1, got {trials}")
    rng = np.random.default_rng(seed)
    layouts = _layouts(rng)
    n_trials = trials if trials is not None else 10 if quick else 100
    tick = Ticks(progress, len(layouts) * len(KINDS))
    rows, table = [], []
    cases, tasks = [], []
    for name, cam, poses, P, normals, diameter in layouts:
        for kind in KINDS:
            draws = []
            for Rwc, S in poses:
                vis = _visible(cam, Rwc, S, P, normals)
                radius = 0.5 * diameter * cam.fx / np.linalg.norm(P[vis] - S, axis=1)
                for _ in range(n_trials):
                    draws.append((*_trial(kind, cam, Rwc, S, P[vis], radius, rng), S))
            cases.append((name, kind, poses))
            tasks.append((draws,))
    for (name, kind, poses), errs in zip(cases, parallel_map(_blunder_errors, tasks, execution, tick)):
        rec = {"layout": name, "kind": kind, "trials": n_trials * len(poses)}
        e_u = np.array(errs["unit"])
        for m in METHODS:
            e = np.array(errs[m])
            rec[m] = {"plane_rms_mm": 1000 * float(np.sqrt(np.nanmean(np.sum(e[:, :2] ** 2, axis=1)))),
                      "elev_rms_mm": 1000 * float(np.sqrt(np.nanmean(e[:, 2] ** 2))),
                      "failed": int(np.count_nonzero(~np.isfinite(e[:, 0])))}
            if m != "unit":
                rec[m]["plane_gain_pct"] = 100 * (1 - rec[m]["plane_rms_mm"] / rec["unit"]["plane_rms_mm"])
                rec[m]["elev_gain_pct"] = 100 * (1 - rec[m]["elev_rms_mm"] / rec["unit"]["elev_rms_mm"])
                # the share of draws where this method's plane error is below unit weight's
                rec[m]["plane_wins"] = float(np.nanmean(np.hypot(*e[:, :2].T) < np.hypot(*e_u[:, :2].T)))
        rows.append(rec)
        table.append([name, kind, f"{rec['unit']['plane_rms_mm']:.1f} / {rec['unit']['elev_rms_mm']:.1f}"] + [
            f"{rec[m]['plane_gain_pct']:+.0f}% / {rec[m]['elev_gain_pct']:+.0f}%"
            + (f" ({rec[m]['failed']} failed)" if rec[m]["failed"] else "") for m in METHODS if m != "unit"])
    text = "\n".join([
        f"coded-blunders: when Tukey beats unit weight (seed 000: +35.6 / +56.0 % in Table 2, +42.2 / +43.7 % in "
        f"Table 3). Targets projected (no rendering) at the seed's stations, Sony ILCE-QX1 full resolution, "
        f"{NOISE_PX} px noise, {n_trials} draws per station, every method on the same draws; one target per image "
        "carries the error unless stated",
        format_table(["layout", "error", "unit RMS [mm]", "Tukey ours gain", "Tukey seed gain"], table),
        "RMS and gains: plane / elevation; gain = 1 - RMS(Tukey) / RMS(unit), positive: Tukey is better; exp1 = "
        "Table 2's 4 stations and 22 targets, exp2 = Table 3's 12 stations and 39 targets; Tukey seed = weights per "
        "image coordinate (from the closed-form start), iterating as the seed prints it; (N failed): draws whose "
        "adjustment did not converge (the seed's loop cycles where a weight flips at the threshold), left out of its "
        "RMS",
    ])
    summary = {f"{r['layout']}: {r['kind']}": {m: r[m] for m in METHODS} for r in rows}
    return ExperimentResult(text, rows, summary)


def plot_coded_blunders(result: ExperimentResult, out: Path) -> list[str]:
    """The plane gain of each Tukey weighting over unit weight, per kind of error and layout."""
    from indoorpose.experiments._figures import bar_figure

    out.mkdir(parents=True, exist_ok=True)
    series = {}
    for layout in dict.fromkeys(r["layout"] for r in result.rows):
        for m in METHODS:
            if m != "unit":
                series[f"{layout}: {m}"] = [r[m]["plane_gain_pct"] for r in result.rows if r["layout"] == layout]
    return [bar_figure(out / "coded_blunders_gain.png", list(KINDS), series, "plane gain over unit weight [%]",
                       "coded-blunders: Tukey's gain by kind of error (seed: +36 to +42 %)", horizontal=True,
                       xlabel="error added")]


CODED_WEIGHTS = Experiment("coded-weights", run_coded_weights, plot=plot_coded_weights)
CODED_BLUNDERS = Experiment("coded-blunders", run_coded_blunders, plot=plot_coded_blunders)
