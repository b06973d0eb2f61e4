"""Seed 002 Table 3 in simulation: the small corner room seen from ten positions.

The corner room (16 AprilTags on walls x=0, y=0 and the floor) is rendered as seen by the
seed's camera (fx=1256, fy=1252, cx=694, cy=373) from the ten ground-truth positions of
Table 3, looking at the tags' centroid, and localized from the detected tags. The seed's LS
result, RMSE and error ratio (RMSE / distance to the room origin) are printed beside ours.

Every method localizes the same detections: our resection (unit or Tukey weight; corners or centres) and the
seed's 12-parameter LS of the tags' poses in the camera frame (``ls12``). Two scenarios: *ideal* (the map and the
calibration are exact) and *survey+calib*, with the
error sources the seed had and a perfect simulation lacks: tag centres surveyed with a laser
meter (sigma 3 mm per coordinate; the three measurements of Table 2 spread by 1-4 mm), and a
calibration off by sigma 0.5 % in focal length and 3 px in principal point (section 7.1 shows
the focal length settling within about 0.3 % only after 25 images).

Rendering ``j`` at position ``i`` draws its aim, noise, survey and calibration from ``default_rng([seed, i, j])``,
so the renderings can be tasks on workers (``execution``) with the same result as in this process.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from indoorpose.camera import Camera
from indoorpose.execution import ExecutionConfig
from indoorpose.experiments._base import Experiment, ExperimentResult, ProgressFn, Ticks, parallel_map
from indoorpose.experiments._figures import bar_figure
from indoorpose.localization.localize import Localizer, LocateConfig
from indoorpose.sim.render import Renderer, RenderOptions, look_at
from indoorpose.sim.sites import (
    corner_room,
    corner_room_site,
    seed002_camera,
    seed_table,
)
from indoorpose.sitemap import Marker, SiteMap
from indoorpose.solvers.resection import ResectionConfig
from indoorpose.tables import format_table

__all__ = ["CORNER_ROOM", "run_corner_room", "SURVEY_SIGMA_M", "FOCAL_SIGMA_REL", "PRINCIPAL_SIGMA_PX"]

SURVEY_SIGMA_M = 0.003
FOCAL_SIGMA_REL = 0.005
PRINCIPAL_SIGMA_PX = 3.0


def _surveyed(site: SiteMap, rng: np.random.Generator) -> SiteMap:
    return SiteMap([Marker.from_geometry(m.id, m.family, m.center + rng.normal(0, SURVEY_SIGMA_M, 3), m.size,
                                         m.normal, m.up) for m in site], name=site.name + " (surveyed)")


def _calibrated(cam: Camera, rng: np.random.Generator) -> Camera:
    f = 1 + rng.normal(0, FOCAL_SIGMA_REL, 2)
    c = rng.normal(0, PRINCIPAL_SIGMA_PX, 2)
    return Camera(cam.fx * f[0], cam.fy * f[1], cam.cx + c[0], cam.cy + c[1], cam.dist, cam.width, cam.height)


#: the methods on the exact map and calibration, then those on a surveyed map and a perturbed calibration
_IDEAL = {"unit": LocateConfig(resection=ResectionConfig(weighting="unit")),
          "tukey": LocateConfig(resection=ResectionConfig(weighting="tukey")),
          "tukey-centre": LocateConfig(observations="center"),
          # the seed's method: the 12-parameter LS of the tags' poses in the camera frame (section 6.3)
          "ls12": LocateConfig(method="ls", ls_model="affine12")}
_REAL = {f"real-{m}": _IDEAL[m] for m in ("unit", "tukey", "ls12")}


@lru_cache(maxsize=1)
def _scene() -> tuple[SiteMap, Camera, Renderer, dict[str, Localizer]]:
    """The room, the seed's camera, the renderer and the localizers on the exact map (built once per process)."""
    site = corner_room_site()
    cam = seed002_camera()
    renderer = Renderer(site, cam, RenderOptions(noise_std=3.0, blur_sigma=0.7, gradient=0.2), room=corner_room())
    return site, cam, renderer, {m: Localizer(site, cam, config) for m, config in _IDEAL.items()}


def _rendering(seed: int, i: int, j: int, S: np.ndarray) -> tuple[int, dict[str, float]]:
    """Rendering ``j`` from position ``i`` (centre ``S`` [m], shape (3,)): the tags detected and each method's
    camera-centre error [m] (NaN where it failed)."""
    rng = np.random.default_rng([seed, i, j])
    site, cam, renderer, locs = _scene()
    target = np.mean([m.center for m in site], axis=0)
    aim = target + rng.normal(0, 0.05, 3)
    R = look_at(S, aim, roll=rng.normal(0, 0.02))
    view = renderer.render(R, S, rng)
    dets = locs["unit"].detector.detect(view.image)
    surveyed, calibrated = _surveyed(site, rng), _calibrated(cam, rng)
    locs = {**locs, **{m: Localizer(surveyed, calibrated, config) for m, config in _REAL.items()}}
    results = {m: loc.locate_detections(dets) for m, loc in locs.items()}
    return len(dets), {m: float(np.linalg.norm(r.camera_center - S)) if r.ok else float("nan")
                       for m, r in results.items()}


def run_corner_room(seed: int = 0, quick: bool = False, repeats: int | None = None,
                    execution: ExecutionConfig | None = None,
                    progress: ProgressFn | None = None) -> ExperimentResult:
    """Run the experiment.

    Parameters
    ----------
    seed : int
    quick : bool
        One rendering per position instead of five.
    repeats : int, optional
        Renderings per position (different noise, aim jitter); overrides ``quick``.
    execution : ExecutionConfig or Executor, optional
        Where the renderings are made and localized (None: this process); the result does not depend on it.
    progress : callable, optional
        ``progress(done, total)`` after each rendering.

    Returns
    -------
    ExperimentResult
    """
    n_rep = repeats or (1 if quick else 5)
    locs, real_names = tuple(_IDEAL), tuple(_REAL)
    table = seed_table("corner_room_positions")
    gt = table.array("gt_x", "gt_y", "gt_z")
    seed_ls = table.array("ls_x", "ls_y", "ls_z")
    seed_rmse = table.array("rmse")[:, 0]
    seed_ratio = table.array("error_ratio")[:, 0]
    dist = table.array("distance")[:, 0]
    tasks = [(seed, i, j, S) for i, S in enumerate(gt) for j in range(n_rep)]
    done = parallel_map(_rendering, tasks, execution, Ticks(progress, len(tasks)))
    rows, cells = [], []
    all_err: dict[str, list] = {m: [] for m in (*locs, *real_names)}
    for i in range(len(gt)):
        mine = done[i * n_rep:(i + 1) * n_rep]
        n_tags = [n for n, _ in mine]
        errs = {m: [e[m] for _, e in mine] for m in (*locs, *real_names)}
        row = {"position": i + 1, "gt": gt[i].tolist(), "distance_m": float(dist[i]),
               "seed_ls": seed_ls[i].tolist(), "seed_rmse_m": float(seed_rmse[i]),
               "seed_error_ratio": float(seed_ratio[i]), "tags_detected": float(np.mean(n_tags))}
        line = [i + 1, f"({gt[i][0]:.3f}, {gt[i][1]:.3f}, {gt[i][2]:.3f})", f"{dist[i]:.3f}",
                f"{seed_rmse[i]:.4f}", f"{100 * seed_ratio[i]:.2f}%", f"{np.mean(n_tags):.1f}"]
        for m in (*locs, *real_names):
            e = np.array(errs[m])
            rms = float(np.sqrt(np.nanmean(e**2))) if np.any(np.isfinite(e)) else float("nan")
            row[f"{m}_rmse_m"] = rms
            row[f"{m}_error_ratio"] = rms / dist[i]
            row[f"{m}_failed"] = int(np.count_nonzero(~np.isfinite(e)))
            all_err[m] += list(e)
            line += [f"{rms:.4f}", f"{100 * rms / dist[i]:.2f}%"]
        rows.append(row)
        cells.append(line)
    headers = ["pos", "ground truth [m]", "dist_m", "seed RMSE", "seed ratio", "tags"]
    for m in (*locs, *real_names):
        headers += [f"{m} RMSE", f"{m} ratio"]
    summary = {
        "seed_mean_error_ratio": float(np.mean(seed_ratio)),
        "repeats": n_rep,
    }
    for m in (*locs, *real_names):
        ratios = np.array([r[f"{m}_error_ratio"] for r in rows])
        summary[f"{m}_mean_error_ratio"] = float(np.nanmean(ratios))
        summary[f"{m}_rmse_m"] = float(np.sqrt(np.nanmean(np.array(all_err[m]) ** 2)))
        summary[f"{m}_failed"] = int(np.count_nonzero(~np.isfinite(all_err[m])))
    text = "\n".join([
        f"corner-room: seed 002 Table 3 in simulation ({n_rep} rendering(s) per position; "
        "AprilTag 36h11, 0.15 m, camera fx=1256 fy=1252 cx=694 cy=373, 1296x730)",
        "RMSE = camera-centre error [m] (RMS over renderings); ratio = RMSE / distance to the room origin",
        format_table(headers, cells),
        "",
        f"mean error ratio: seed LS {100 * summary['seed_mean_error_ratio']:.2f}%, "
        + ", ".join(f"{m} {100 * summary[f'{m}_mean_error_ratio']:.2f}%" for m in (*locs, *real_names)),
        f"real-*: survey sigma {1000 * SURVEY_SIGMA_M:.0f} mm, focal sigma {100 * FOCAL_SIGMA_REL:.1f}%, "
        f"principal point sigma {PRINCIPAL_SIGMA_PX:.0f} px; the seed's laser-meter ground truth error is not "
        f"modelled; "
        "ls12 = the seed's 12-parameter LS of the tags' camera-frame poses, on the same detections",
    ])
    return ExperimentResult(text, rows, summary)


def plot_corner_room(result: ExperimentResult, out: Path) -> list[str]:
    """Error ratio per position: the seed's LS beside ours (ideal and with survey/calibration errors)."""
    rows = result.rows
    groups = [str(r["position"]) for r in rows]
    ours = {m: [100 * r[f"{m}_error_ratio"] for r in rows] for m in ("tukey", "ls12", "real-unit", "real-tukey",
                                                                        "real-ls12")
            if f"{m}_error_ratio" in rows[0]}
    return [bar_figure(out / "corner_room.png", groups, ours, "error ratio [%]",
                       "corner-room: error ratio per position (hatched: seed 002 Table "
                       "3)", xlabel="position (seed 002 Table 3)",
                       seed={"seed LS": [100 * r["seed_error_ratio"] for r in rows]})]

CORNER_ROOM = Experiment("corner-room", run_corner_room, plot=plot_corner_room)
