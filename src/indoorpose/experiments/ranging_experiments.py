"""Seed 002's ranging experiments in simulation: corner room (Table 4) and BC129 with the rig (Tables 6-9).

- ``corner-room-ranging`` (Table 4): the corner room's first position (Table 3, row 1) seen by the
  seed's camera; 6 of the detected tags (the seed saw 6), drawn at random per rendering. LS (the
  seed's 12-parameter fit and the rigid fit), c-MDS and SRLS from the tags' camera-frame
  positions and distances. A second scenario has the tag size off by 5 %: every camera-frame
  position, hence every distance, is then 5 % too long. The 12-parameter LS absorbs a scale
  exactly (an affine fit), the distance methods cannot - the pattern of the seed's Table 4 (LS
  0.96 %, MDS/SRLS about 6 %).
- ``bc129`` (Tables 6-9): the three-camera rig (:func:`indoorpose.sim.sites.seed002_rig`) at the seven
  poses of Table 7 in BC129 (44 tags of Table 5); the views are rendered and detected, and where
  more tags are detected than the seed's ``n_tags`` a random subset of that size is kept. The
  SRLS weights come from a range-noise model fitted to simulated tag-distance errors (renders at
  random rig poses, not the test poses). Methods: LS (12-parameter, rig frame), c-MDS, SRLS
  (weighted, rig-frame distances), SRLS as the seed ran it (unweighted, each camera's distance +
  0.04 m), the seed's average of the cameras, and the joint rig resection. The tables use AprilTag 3
  with the library's own edge refinement (``refine_edges``, before decoding) on top of the package's
  corner fit; the package's default detector (the corner fit alone) is evaluated on the same
  renderings too.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from indoorpose.camera import Camera
from indoorpose.execution import ExecutionConfig
from indoorpose.experiments._base import Experiment, ExperimentResult, ProgressFn, Ticks, parallel_map
from indoorpose.experiments._figures import bar_figure
from indoorpose.geometry import world_to_body_from_yaw
from indoorpose.localization.rig import CameraRig, RigLocalizer, RigLocateConfig
from indoorpose.localization.tag_ranging import RangeNoiseModel, locate_from_tags, tag_poses_in_camera
from indoorpose.markers.detector import Detection, DetectorConfig, MarkerDetector
from indoorpose.sim.render import Renderer, RenderOptions, look_at
from indoorpose.sim.sites import (
    BC129_EXTENT_M,
    BC129_SIZE_M,
    CORNER_ROOM_SIZE_M,
    bc129_rig_poses,
    bc129_room,
    bc129_site,
    corner_room,
    corner_room_site,
    seed002_camera,
    seed002_rig,
    seed_table,
)
from indoorpose.sitemap import Marker, SiteMap
from indoorpose.tables import format_table
from indoorpose.vocabulary import RangingMethod

__all__ = ["CORNER_ROOM_RANGING", "BC129_RIG", "run_corner_room_ranging", "run_bc129", "fit_range_noise",
           "range_noise_samples", "render_rig"]

SEED_TABLE4 = {  # seed 002 Table 4: computed location, RMSE, error ratio
    "mds": ((1.607, 1.100, 1.013), 0.139, 0.0617),
    "srls": ((1.603, 1.093, 1.019), 0.132, 0.0589),
    "ls": ((1.589, 1.121, 1.161), 0.022, 0.0096),
}
RENDER = RenderOptions(noise_std=2.0, blur_sigma=0.5, gradient=0.2)
TAG_SCALE_ERROR = 1.05


def _scaled_site(site: SiteMap, k: float) -> SiteMap:
    """The same tags with the size the user believes (k x the true size)."""
    return SiteMap([Marker.from_geometry(m.id, m.family, m.center, m.size * k, m.normal, m.up) for m in site],
                   name=site.name)


def _err(p: NDArray[np.float64], truth: NDArray[np.float64]) -> float:
    return float(np.linalg.norm(p - truth)) if np.all(np.isfinite(p)) else float("nan")


def _rms(errors: list[float]) -> float:
    e = np.asarray(errors, float)
    return float(np.sqrt(np.nanmean(e**2))) if np.any(np.isfinite(e)) else float("nan")


_RANGING_METHODS = ("mds", "mds-smacof", "srls", "ls", "ls_rigid")
# each of them as (method, LS model) for locate_from_tags
_RANGING_CALLS: dict[str, tuple[RangingMethod, Literal["rigid", "affine12"]]] = {
    "mds": ("mds", "rigid"), "mds-smacof": ("mds-smacof", "rigid"), "srls": ("srls", "rigid"),
    "ls": ("ls", "affine12"), "ls_rigid": ("ls", "rigid")}


def _ranging_scenarios() -> dict[str, float]:
    """Scenario name -> the factor on the tags' sizes the solvers are given (1: exact)."""
    return {"ideal": 1.0, f"tag size +{100 * (TAG_SCALE_ERROR - 1):.0f}%": TAG_SCALE_ERROR}


@lru_cache(maxsize=1)
def _corner_room_renderer() -> tuple[SiteMap, Camera, Renderer, MarkerDetector]:
    """The corner room, the seed's camera, its renderer and detector (built once per process)."""
    site = corner_room_site()
    cam = seed002_camera()
    return site, cam, Renderer(site, cam, RENDER, room=corner_room()), MarkerDetector(site.families)


def _ranging_rendering(seed: int, j: int, S: np.ndarray) -> tuple[int, dict[tuple[str, str], np.ndarray]]:
    """Rendering ``j`` from ``S`` [m] (aim, noise and the 6 tags drawn from ``default_rng([seed, j])``): the tags
    detected and each (scenario, method)'s camera centre [m], shape (3,), NaN where it failed."""
    rng = np.random.default_rng([seed, j])
    site, cam, renderer, detector = _corner_room_renderer()
    target = np.mean([m.center for m in site], axis=0)
    R = look_at(S, target + rng.normal(0, 0.05, 3), roll=rng.normal(0, 0.02))
    dets = detector.detect(renderer.render(R, S, rng).image)
    keep = [dets[i] for i in np.sort(rng.choice(len(dets), size=min(6, len(dets)), replace=False))]
    out = {}
    for sc, k in _ranging_scenarios().items():
        tags, _ = tag_poses_in_camera(keep, _scaled_site(site, k), cam)
        for m in _RANGING_METHODS:
            method, model = _RANGING_CALLS[m]
            out[(sc, m)] = np.asarray(locate_from_tags(tags, method, ls_model=model).camera_center, dtype=float)
    return len(dets), out


def run_corner_room_ranging(seed: int = 0, quick: bool = False, repeats: int | None = None,
                            execution: ExecutionConfig | None = None,
                            progress: ProgressFn | None = None) -> ExperimentResult:
    """Seed 002 Table 4 in simulation.

    Parameters
    ----------
    seed : int
    quick : bool
        5 renderings instead of 40.
    repeats : int, optional
    execution : ExecutionConfig or Executor, optional
        Where the renderings are made and solved (None: this process); the result does not depend on it.
    progress : callable, optional
        ``progress(done, total)`` after each rendering.

    Returns
    -------
    ExperimentResult
    """
    n_rep = repeats or (5 if quick else 40)
    S = seed_table("corner_room_positions").array("gt_x", "gt_y", "gt_z")[0]
    dist0 = float(np.linalg.norm(S))
    methods, scen = _RANGING_METHODS, _ranging_scenarios()
    done = parallel_map(_ranging_rendering, [(seed, j, S) for j in range(n_rep)], execution, Ticks(progress, n_rep))
    n_det = [n for n, _ in done]
    ests = {key: [c[key] for _, c in done] for key in done[0][1]}
    errs = {key: [_err(c, S) for c in v] for key, v in ests.items()}
    label = {"mds": "MDS", "mds-smacof": "MDS + SMACOF", "srls": "SRLS", "ls": "LS (12-param)",
             "ls_rigid": "LS (rigid)"}
    rows, cells = [], []
    for sc in scen:
        for m in methods:
            e = errs[(sc, m)]
            est = np.nanmean(np.array(ests[(sc, m)]), axis=0)
            rms = _rms(e)
            seed_row = SEED_TABLE4.get(m)
            row = {"scenario": sc, "method": m, "rmse_m": rms, "error_ratio": rms / dist0,
                   "mean_location": est.tolist(), "failed": int(np.count_nonzero(~np.isfinite(e)))}
            if seed_row:
                row.update({"seed_location": list(seed_row[0]), "seed_rmse_m": seed_row[1],
                            "seed_error_ratio": seed_row[2]})
            rows.append(row)
            cells.append([sc, label[m], f"({S[0]:.3f}, {S[1]:.3f}, {S[2]:.3f})",
                          "(%.3f, %.3f, %.3f)" % tuple(seed_row[0]) if seed_row else "-",
                          f"{seed_row[1]:.3f}" if seed_row else "-", f"{100 * seed_row[2]:.2f}%" if seed_row else "-",
                          "(%.3f, %.3f, %.3f)" % tuple(est), f"{rms:.3f}", f"{100 * rms / dist0:.2f}%",
                          row["failed"]])
    ideal = next(iter(scen))
    median = {m: float(np.nanmedian(errs[(ideal, m)])) / dist0 for m in methods}
    over2 = int(np.count_nonzero(np.asarray(errs[(ideal, "mds")]) > 0.02 * dist0))
    text = "\n".join([
        f"corner-room-ranging: seed 002 Table 4 in simulation ({n_rep} renderings of position 1; "
        f"6 of {np.mean(n_det):.1f} detected tags drawn per rendering; AprilTag 36h11, {CORNER_ROOM_SIZE_M} m)",
        "RMSE = camera-centre error over renderings [m]; ratio = RMSE / distance to the room origin "
        f"({dist0:.3f} m); 'computed' = mean estimate",
        format_table(["scenario", "method", "ground truth", "seed computed", "seed RMSE", "seed ratio",
                      "our computed", "our RMSE", "our ratio", "failed"], cells),
        "",
        "median error ratio, exact tag sizes: " + ", ".join(
            f"{label[m]} {100 * median[m]:.2f}%" for m in methods)
        + f"; renderings over 2 % (MDS): {over2} of {n_rep}",
        "",
        "Reading: with exact tag sizes the distance methods' median error is the figure to compare; their RMS is "
        "pulled up by the few renderings with an error of several percent. A tag-size error "
        "scales every camera-frame position: the 12-parameter LS is affine and absorbs it exactly, the "
        "rigid LS, MDS and SRLS cannot. That gives the size of the seed's gap (LS ~1 %, MDS/SRLS ~6 %); its "
        "direction depends on the sign of the size error and on the seed's other, unknown errors.",
    ])
    summary = {f"{sc}/{m}_error_ratio": _rms(errs[(sc, m)]) / dist0 for sc in scen for m in methods}
    summary.update({f"ideal/{m}_median_error_ratio": median[m] for m in methods})
    summary["repeats"] = n_rep
    return ExperimentResult(text, rows, summary)


def plot_corner_room_ranging(result: ExperimentResult, out: Path) -> list[str]:
    """Error ratio per method and scenario, with the seed's (Table 4)."""
    rows = result.rows
    scen = list(dict.fromkeys(r["scenario"] for r in rows))
    methods = list(dict.fromkeys(r["method"] for r in rows))
    val = {(r["scenario"], r["method"]): 100 * r["error_ratio"] for r in rows}
    seed = {m: next((100 * r["seed_error_ratio"] for r in rows if r["method"] == m and r.get("seed_error_ratio")),
                    None) for m in methods}
    series = {s: [val.get((s, m)) for m in methods] for s in scen}
    return [bar_figure(out / "corner_room_ranging.png", methods, series, "error ratio [%]",
                       "corner-room-ranging: error ratio per method (hatched: seed 002 Table 4)", xlabel="method",
                       seed={"seed": [seed[m] for m in methods]})]

CORNER_ROOM_RANGING = Experiment("corner-room-ranging", run_corner_room_ranging, plot=plot_corner_room_ranging)


# ------------------------------------------------------------------------------------------ BC129 rig

def render_rig(renderer: Renderer, rig: CameraRig, R_world_to_rig, center, rng, detector: MarkerDetector):
    """Render and detect each camera's view; returns a list of detection lists (rig order)."""
    out = []
    for cam in rig:
        Rc, Cc = cam.pose_world(R_world_to_rig, center)
        out.append(detector.detect(renderer.render(Rc, Cc, rng).image))
    return out


def range_noise_samples(renderer: Renderer, rig: CameraRig, site: SiteMap, detector: MarkerDetector,
                        rng: np.random.Generator) -> tuple[list[float], list[float]]:
    """Tag distances at one random rig pose in BC129 (drawn from ``rng``): the true distances [m] and the errors of
    the measured ones [m], one pair per detected tag."""
    d_true, err = [], []
    C = np.array([rng.uniform(1.0, BC129_EXTENT_M[0] - 1.0), rng.uniform(1.0, BC129_EXTENT_M[1] - 1.0), 1.67])
    Rw2r = world_to_body_from_yaw(rng.uniform(-np.pi, np.pi))
    for cam, dets in zip(rig, render_rig(renderer, rig, Rw2r, C, rng, detector)):
        _, Cc = cam.pose_world(Rw2r, C)
        tags, _ = tag_poses_in_camera(dets, site, cam.camera)
        for t in tags:
            true = float(np.linalg.norm(t.marker.center - Cc))
            d_true.append(true)
            err.append(t.distance_m - true)
    return d_true, err


def fit_range_noise(samples: list[tuple[list[float], list[float]]], rig: CameraRig) -> tuple[RangeNoiseModel, dict]:
    """Fit :class:`RangeNoiseModel` to the tag-distance errors of :func:`range_noise_samples` (one pair of lists per
    rig pose); also returns the fit's numbers (tags used, bias, the model's ``a_m`` and ``c_px``)."""
    d_true = np.array([d for ds, _ in samples for d in ds])
    err = np.array([e for _, es in samples for e in es])
    model = RangeNoiseModel.fit(d_true, err, rig.cameras[0].camera.fx, BC129_SIZE_M)
    return model, {"n_tags": int(len(err)), "bias_m": float(np.mean(err)), "rel_bias": float(np.mean(err / d_true)),
                   "a_m": model.a_m, "c_px": model.c_px}


def _subset(dets: list[list[Detection]], n_keep: int, rng) -> list[list[Detection]]:
    flat = [(k, d) for k, ds in enumerate(dets) for d in ds]
    if len(flat) <= n_keep:
        return dets
    keep = set(rng.choice(len(flat), size=n_keep, replace=False).tolist())
    out: list[list[Detection]] = [[] for _ in dets]
    for i, (k, d) in enumerate(flat):
        if i in keep:
            out[k].append(d)
    return out


BC129_METHODS: dict[str, tuple[str, dict[str, Any]]] = {
    # key: (label, RigLocateConfig overrides)
    "ls": ("LS", {"method": "ls", "ls_model": "affine12"}),
    "mds": ("MDS", {"method": "mds"}),
    "mds_seed": ("MDS seed", {"method": "mds", "range_model": "seed"}),
    "mds_smacof": ("MDS+SMACOF", {"method": "mds-smacof"}),
    "srls": ("SRLS", {"method": "srls", "srls_weights": "model"}),
    "srls_seed": ("SRLS seed", {"method": "srls", "range_model": "seed"}),
    "srls_unweighted": ("SRLS unw.", {"method": "srls"}),
    "srls_2d": ("SRLS 2D+h", {"method": "srls", "srls_weights": "model", "known_height_m": 1.67}),
    "average": ("average", {"method": "average"}),
    "rig_joint": ("rig joint", {"method": "resection"}),
}


@lru_cache(maxsize=1)
def _bc129_scene() -> tuple[SiteMap, CameraRig, Renderer]:
    """BC129's tags, the seed's rig and the renderer (built once per process)."""
    site = bc129_site()
    rig = seed002_rig()
    return site, rig, Renderer(site, rig.cameras[0].camera, RENDER, room=bc129_room())


@lru_cache(maxsize=2)
def _bc129_detector(refine_edges: bool) -> MarkerDetector:
    return MarkerDetector(_bc129_scene()[0].families, DetectorConfig(refine_edges=refine_edges))


def _noise_sample_task(seed: int, k: int, refine_edges: bool) -> tuple[list[float], list[float]]:
    """Noise-model pose ``k`` (drawn from ``default_rng([seed, 3, k])``, the same for both detector settings)."""
    site, rig, renderer = _bc129_scene()
    return range_noise_samples(renderer, rig, site, _bc129_detector(refine_edges), np.random.default_rng([seed, 3, k]))


def _bc129_rendering(seed: int, p: int, j: int, refine_edges: bool, noise: RangeNoiseModel) -> dict:
    """Rendering ``j`` of the rig at Table 7 position ``p`` (0-based) with one detector setting.

    The yaw jitter and the image noise come from ``default_rng([seed, 1, p, j])`` and the tag subset from
    ``default_rng([seed, 2, p, j])``, so both detector settings see the same renderings. Returns the tags seen
    and used, each method's rig-centre error [m] (NaN where it failed), and per camera the 12-parameter LS of that
    camera alone: ``(tags, error [m], why)``.
    """
    site, rig, renderer = _bc129_scene()
    pose = bc129_rig_poses()[p]
    C = pose["center"]
    rng = np.random.default_rng([seed, 1, p, j])
    Rw2r = world_to_body_from_yaw(pose["yaw_rad"] + rng.normal(0, 0.01))
    dets = render_rig(renderer, rig, Rw2r, C, rng, _bc129_detector(refine_edges))
    n_seen = sum(len(d) for d in dets)
    dets = _subset(dets, pose["n_tags"], np.random.default_rng([seed, 2, p, j]))
    errs = {}
    for key, (_, over) in BC129_METHODS.items():
        r = RigLocalizer(site, rig, RigLocateConfig(**over, range_noise=noise)).locate_detections(dets)
        errs[key] = _err(r.rig_center, C) if r.ok else float("nan")
    # Table 6: one camera alone with the 12-parameter LS, against that camera's position; every camera, so that the
    # table shows which of them can apply it
    ls = {}
    for k, name in enumerate(rig.names):
        _, Ck = rig.cameras[k].pose_world(Rw2r, C)
        tags, _ = tag_poses_in_camera(dets[k], site, rig.cameras[k].camera)
        rk = locate_from_tags(tags, "ls", ls_model="affine12")
        ls[name] = (len(dets[k]), _err(rk.camera_center, Ck) if rk.ok else float("nan"), _ls_why(rk))
    return {"n_seen": n_seen, "n_used": sum(len(d) for d in dets), "errs": errs, "ls": ls}


def _ls_why(result) -> str:
    """Why one camera's 12-parameter LS failed, in a word ("ok" when it did not): too few tags seen, or their
    centres in one plane (exactly, or too nearly for their noise)."""
    if result.ok:
        return "ok"
    if "too few" in result.reason:  # (its text says "4 not in one plane": looked at first)
        return "< 4 tags"
    if "coplanar" in result.reason:
        return "coplanar"
    return result.reason


def _n_noise_poses(quick: bool) -> int:
    """Random rig poses the range-noise model is fitted to, per detector setting."""
    return 4 if quick else 20


def _bc129_pass(seed: int, quick: bool, n_rep: int, refine_edges: bool, execution, tick: Ticks):
    """One evaluation of every method at the seven positions with one detector setting: the noise-model fit, then
    the renderings, each a task."""
    _, rig, _ = _bc129_scene()
    n_fit = _n_noise_poses(quick)
    samples = parallel_map(_noise_sample_task, [(seed, k, refine_edges) for k in range(n_fit)], execution, tick)
    noise, fit_info = fit_range_noise(samples, rig)
    poses = bc129_rig_poses()
    tasks = [(seed, p, j, refine_edges, noise) for p in range(len(poses)) for j in range(n_rep)]
    done = parallel_map(_bc129_rendering, tasks, execution, tick)
    rows, cells6, cells9 = [], [], []
    all_ratio: dict[str, list] = {k: [] for k in BC129_METHODS}
    for p, pose in enumerate(poses):
        C = pose["center"]
        dist0 = float(np.linalg.norm(C))
        mine = done[p * n_rep:(p + 1) * n_rep]
        errs = {k: [d["errs"][k] for d in mine] for k in BC129_METHODS}
        ls_tags = {name: [d["ls"][name][0] for d in mine] for name in rig.names}
        ls_errs = {name: [d["ls"][name][1] for d in mine] for name in rig.names}
        ls_why = {name: [d["ls"][name][2] for d in mine] for name in rig.names}
        n_seen, n_used = [d["n_seen"] for d in mine], [d["n_used"] for d in mine]
        row = {"position": pose["position"], "seed_n_tags": pose["n_tags"], "n_tags_detected": float(np.mean(n_seen)),
               "n_tags_used": float(np.mean(n_used)), "distance_m": dist0}
        seed_vals = {"ls": _err(pose["ls"], pose["ls_gt"]), "mds": _err(pose["mds"], C), "srls": _err(pose["srls"], C)}
        line9 = [pose["position"], pose["n_tags"], f"{np.mean(n_used):.1f}"]
        for key in BC129_METHODS:
            rms = _rms(errs[key])
            row[key] = {"rmse_m": rms, "error_ratio": rms / dist0,
                        "failed": int(np.count_nonzero(~np.isfinite(errs[key])))}
            all_ratio[key].append(rms / dist0)
            if key in ("ls", "mds", "srls"):
                s_dist = float(np.linalg.norm(pose["ls_gt"] if key == "ls" else C))
                row[key]["seed_rmse_m"] = seed_vals[key]
                row[key]["seed_error_ratio"] = seed_vals[key] / s_dist
                line9 += [f"{seed_vals[key]:.3f}", f"{100 * seed_vals[key] / s_dist:.2f}%"]
            line9 += [f"{rms:.3f}", f"{100 * rms / dist0:.2f}%"]
        cam = pose["ls_camera"]
        d_cam = float(np.linalg.norm(pose["ls_gt"]))
        per_camera: dict[str, dict[str, Any]] = {}
        for name in rig.names:
            e = _rms(ls_errs[name])
            failed = int(np.count_nonzero(~np.isfinite(ls_errs[name])))
            why = [w for w in ls_why[name] if w != "ok"]
            per_camera[name] = {"rmse_m": e, "failed": failed, "renderings": len(ls_errs[name]),
                                "tags": float(np.mean(ls_tags[name])),
                                "why": max(set(why), key=why.count) if why else "ok",
                                "failures": {w: why.count(w) for w in sorted(set(why))}}
        ours = float(per_camera[cam]["rmse_m"])
        row["ls_table6"] = {"camera": cam, "rmse_m": ours, "error_ratio": ours / d_cam, "seed_rmse_m": seed_vals["ls"],
                            "seed_error_ratio": seed_vals["ls"] / d_cam, "failed": per_camera[cam]["failed"],
                            "per_camera": per_camera}
        pc = per_camera[cam]
        ours6 = [f"{ours:.3f}", f"{100 * ours / d_cam:.2f}%"] if np.isfinite(ours) else ["failed", "-"]
        ours6.append(f"{pc['renderings'] - pc['failed']}/{pc['renderings']}")
        cells6.append([pose["position"], cam.replace("cam", ""), "(%.3f, %.3f)" % tuple(pose["ls_gt"][:2]),
                       f"{seed_vals['ls']:.3f}", f"{100 * seed_vals['ls'] / d_cam:.2f}%", *ours6,
                       "  ".join(_camera_cell(n.replace("cam", ""), per_camera[n]) for n in rig.names)])
        rows.append(row)
        cells9.append(line9)
    return rows, cells6, cells9, all_ratio, noise, fit_info


def _camera_cell(name: str, c: dict) -> str:
    """One camera's LS in Table 6: its RMSE over the renderings it solved, how many of how many, and why the
    others failed (e.g. ``139 0.027 3/10, 7 < 4 tags``)."""
    ok = c["renderings"] - c["failed"]
    head = f"{name} {c['rmse_m']:.3f} {ok}/{c['renderings']}" if ok else f"{name} - 0/{c['renderings']}"
    return head + "".join(f", {k} {w}" for w, k in c["failures"].items())


def run_bc129(seed: int = 0, quick: bool = False, repeats: int | None = None,
              execution: ExecutionConfig | None = None, progress: ProgressFn | None = None) -> ExperimentResult:
    """Seed 002 Tables 6-9 in simulation (the three-camera rig in BC129).

    The main tables use AprilTag 3 with the library's own edge refinement (``refine_edges``, the
    AprilTag library's default) before the package's corner fit; the same renderings are also
    evaluated with the package's default detector (the corner fit alone: ``refine_edges`` is off by
    default for recall on the shared real photos).

    Parameters
    ----------
    seed : int
    quick : bool
        One rendering per position (10 in the full run) and a smaller noise-model fit.
    repeats : int, optional
    execution : ExecutionConfig or Executor, optional
        Where the noise-model poses and the renderings are made and solved (None: this process); the result does
        not depend on it.
    progress : callable, optional
        ``progress(done, total)`` after each rendering of the rig (two passes of the noise-model poses and of the
        7 positions).

    Returns
    -------
    ExperimentResult
    """
    n_rep = repeats or (1 if quick else 10)
    tick = Ticks(progress, 2 * (_n_noise_poses(quick) + len(bc129_rig_poses()) * n_rep))
    rows, cells6, cells9, all_ratio, noise, fit_info = _bc129_pass(seed, quick, n_rep, True, execution, tick)
    rows_p, _, _, ratio_p, noise_p, _ = _bc129_pass(seed, quick, n_rep, False, execution, tick)
    plain_keys = ("srls", "srls_2d", "average", "rig_joint")
    cells_p = []
    for row, rp in zip(rows, rows_p):
        row["default_detector"] = {k: rp[k] for k in BC129_METHODS}
        cells_p.append([row["position"], *(f"{100 * rp[k]['error_ratio']:.2f}%" for k in plain_keys)])
    headers9 = ["pos", "seed tags", "our tags"]
    for key, (label, _) in BC129_METHODS.items():
        if key in ("ls", "mds", "srls"):
            headers9 += [f"seed {label}", "ratio"]
        headers9 += [f"{label}", "ratio"]
    summary: dict[str, Any] = {f"{k}_max_error_ratio": float(np.nanmax(v)) for k, v in all_ratio.items()}
    summary.update({f"{k}_mean_error_ratio": float(np.nanmean(v)) for k, v in all_ratio.items()})
    summary.update({f"default_detector/{k}_max_error_ratio": float(np.nanmax(ratio_p[k])) for k in plain_keys})
    summary["srls_below_1pct_everywhere"] = bool(np.nanmax(all_ratio["srls"]) < 0.01)
    summary["rig_joint_beats_average_everywhere"] = bool(all(
        r["rig_joint"]["rmse_m"] < r["average"]["rmse_m"] for r in rows))
    summary["range_noise_model"] = fit_info
    summary["range_noise_model_default_detector"] = {"a_m": noise_p.a_m, "c_px": noise_p.c_px}
    summary["repeats"] = n_rep
    text = "\n".join([
        f"bc129: seed 002 Tables 6-9 in simulation ({n_rep} rendering(s) per position; rig of 3 cameras "
        f"fx=1256 fy=1252, 0.04 m from the centre, 120 deg apart; AprilTag 36h11 {BC129_SIZE_M} m; "
        "tags kept as the seed's n_tags where more are detected; AprilTag 3 with refine_edges, corners fitted to the "
        "edges)",
        f"range noise fitted to {fit_info['n_tags']} simulated tag distances: sigma(d) = sqrt({noise.a_m:.4f}^2 + "
        f"({noise.c_px:.3f} d^2 / (f s))^2) m, bias {1000 * fit_info['bias_m']:+.1f} mm "
        f"(default detector: c = {noise_p.c_px:.3f} px)",
        "",
        "Table 6 format: LS (12-parameter) of one camera alone, against that camera's position; cam = the camera "
        "whose Table 7 position is Table 6's truth (x agrees; y differs by 0.24, 0.03, 0.03 m at positions 2, 3, 6)",
        format_table(["pos", "cam", "seed truth x, y", "seed RMSE", "seed ratio", "our RMSE", "our ratio",
                      "solved", "LS RMSE of each camera [m]"], cells6),
        "(each camera: RMSE over the renderings it solved, solved/all, and why the others failed - coplanar: the "
        "camera's tags lie in one plane, where the 12-parameter model is not determined, the seed's 'nearly "
        "impossible' case; < 4 tags: too few seen)",
        "",
        "Tables 8-9 format: rig centre error [m] (RMS over renderings) and error ratio (/ distance to the origin)",
        "MDS = rig-frame distances; MDS seed, SRLS seed = unweighted, each camera's distance + 0.04 m (the seed's "
        "way, for both); SRLS = weighted by the fitted noise model, rig-frame distances; SRLS unw. = unweighted, "
        "rig-frame distances; SRLS 2D+h = weighted, in 2D with the rig height known (1.67 m); average = the cameras "
        "resected one by one, averaged; rig joint = one resection of all cameras with the rig constraint",
        format_table(headers9, cells9),
        "",
        "The same renderings with the package's default detector (corners fitted to the edges, no refine_edges): error "
        "ratio",
        format_table(["pos", "SRLS", "SRLS 2D+h", "average", "rig joint"], cells_p),
        "",
        "max error ratio: " + ", ".join(f"{BC129_METHODS[k][0]} {100 * summary[f'{k}_max_error_ratio']:.2f}%"
                                         for k in BC129_METHODS),
        f"SRLS below 1 % at every position: {summary['srls_below_1pct_everywhere']}; "
        f"rig joint better than the average at every position: {summary['rig_joint_beats_average_everywhere']}",
    ])
    return ExperimentResult(text, rows, summary, {"positions": rows})


def plot_bc129(result: ExperimentResult, out: Path) -> list[str]:
    """RMSE per station for each method, with the seed's (Tables 6-9)."""
    rows = result.rows
    groups = [str(r["position"]) for r in rows]
    methods = [m for m in ("ls", "mds", "srls", "average", "rig_joint") if m in rows[0]]
    ours = {m: [100 * r[m]["rmse_m"] if r[m].get("rmse_m") is not None else None for r in rows] for m in methods}
    seed = {f"seed {m}": [100 * r[m]["seed_rmse_m"] if r[m].get("seed_rmse_m") is not None else None for r in rows]
            for m in ("ls", "mds", "srls") if m in rows[0]}
    return [bar_figure(out / "bc129.png", groups, ours, "camera error RMSE [cm]",
                       "bc129: error per station (hatched: seed 002 Tables 6-9)", seed=seed, logy=True,
                       xlabel="station (seed 002 Table 7)")]

BC129_RIG = Experiment("bc129", run_bc129, plot=plot_bc129)
