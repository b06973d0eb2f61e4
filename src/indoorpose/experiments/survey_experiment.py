"""Issue 9: survey room BC129 from photos (seed 002 [LCAV2017]'s 44 tags, Table 5) with three control tags.

A 12 MP survey camera takes 20 overview photos from near the middle of the room, 40 closer ones walking
along the walls and 4 of each corner, each taking in the three tags nearest the corner on both walls
(``indoorpose.sim.survey_photos``; wall x = 7.355 has only 5 tags, 2.5 m from the nearest on the other
walls, and is tied in by these); the tags are detected (full run: rendered
photos and AprilTag 3; ``--quick``: the projected corners) and every corner gets 1 px of Gaussian noise on
top (the issue's operating point). Three control tags (122, 44, 80 on three walls) with 1 mm sigma fix the
frame. Reported: marker-centre RMS error against the truth after the bundle adjustment and from pairwise
chaining alone, the predicted (covariance) sigma, and the localization of seed 002's seven stations
(Table 7, its webcam) with the surveyed map against the true map.

Photo ``k`` is rendered with the noise of ``default_rng([seed, 90, k])``, draw ``r`` of the corner noise comes from
``default_rng([seed, 91, r])`` and station ``k``'s image from ``default_rng([seed, 92, k])``: the photos, the surveys
and the stations are tasks where ``execution`` says, with the same result anywhere (bar the times printed).
"""

from __future__ import annotations

import time
from functools import lru_cache
from pathlib import Path

import numpy as np

from indoorpose.execution import ExecutionConfig
from indoorpose.experiments._base import Experiment, ExperimentResult, ProgressFn, Ticks, parallel_map
from indoorpose.experiments._figures import bar_figure
from indoorpose.sim.sites import BC129_EXTENT_M, bc129_room, bc129_site, seed002_camera, seed_table
from indoorpose.sim.survey_photos import CONTROL_IDS, FAMILY, project_detections, survey_camera, survey_photo_poses
from indoorpose.sitemap import SiteMap
from indoorpose.tables import format_table

__all__ = ["SURVEY_BC129", "run_survey_bc129"]



@lru_cache(maxsize=1)
def _photo_renderer():
    """BC129 as the 12 MP survey camera sees it, and the detector (built once per process)."""
    from indoorpose.markers.detector import MarkerDetector
    from indoorpose.sim.render import Renderer, RenderOptions

    ren = Renderer(bc129_site(), survey_camera(), RenderOptions(noise_std=2.0, blur_sigma=0.6), room=bc129_room())
    return ren, MarkerDetector([FAMILY])


def _rendered_detections(seed: int, k: int, R, S) -> list:
    """Survey photo ``k`` from ``S`` [m] with ``R_world_to_cam`` ``R`` (noise from ``default_rng([seed, 90, k])``),
    rendered and its tags detected."""
    ren, det = _photo_renderer()
    return det.detect(ren.render(R, S, np.random.default_rng([seed, 90, k])).image)


def _with_noise(dets, rng, noise_px):
    from dataclasses import replace

    out = []
    for ds in dets:
        nd = []
        for d in ds:
            c = d.corners + rng.normal(0.0, noise_px, d.corners.shape)
            nd.append(replace(d, corners=c, center=c.mean(axis=0)))
        out.append(nd)
    return out


@lru_cache(maxsize=1)
def _station_renderer():
    """BC129 as seed 002's webcam sees it, and a localizer with the true map (built once per process)."""
    from indoorpose.localization.localize import Localizer
    from indoorpose.sim.render import Renderer, RenderOptions

    site, cam = bc129_site(), seed002_camera()
    return Renderer(site, cam, RenderOptions(noise_std=2.0, blur_sigma=0.5), room=bc129_room()), Localizer(site, cam)


def _station(seed: int, k: int, S, site_surveyed: SiteMap) -> dict:
    """Seed 002 Table 7 station ``k`` (0-based, at ``S`` [m]), its webcam's image (noise from
    ``default_rng([seed, 92, k])``) located with the true and the surveyed map: camera-centre errors [m]."""
    from indoorpose.localization.localize import Localizer
    from indoorpose.sim.render import best_heading, look_at

    ren, loc_t = _station_renderer()
    yaw = best_heading(loc_t.site, loc_t.camera, S)
    img = ren.render(look_at(S, S + [np.cos(yaw), np.sin(yaw), 0.0]), S, np.random.default_rng([seed, 92, k])).image
    rt, rs = loc_t.locate(img), Localizer(site_surveyed, loc_t.camera).locate(img)
    et = float(np.linalg.norm(rt.camera_center - S)) if rt.ok else float("nan")
    es = float(np.linalg.norm(rs.camera_center - S)) if rs.ok else float("nan")
    return {"station": k + 1, "truth": S.tolist(), "error_true_map_m": et, "error_surveyed_map_m": es,
            "distance_m": float(np.linalg.norm(S))}


def _survey_draw(seed: int, r: int, base: list, cam, control: SiteMap, size_m: float) -> tuple[dict, SiteMap, list,
                                                                                              list[int]]:
    """Noise draw ``r`` (1 px on every corner, from ``default_rng([seed, 91, r])``) surveyed: its row of the table,
    the surveyed map, what was left out, and the photos per tag."""
    from indoorpose.survey import SurveyConfig, survey_detections

    truth = {m.id: m.center for m in bc129_site()}
    dets = _with_noise(base, np.random.default_rng([seed, 91, r]), 1.0)
    t1 = time.perf_counter()
    res = survey_detections(dets, [f"photo {k + 1}" for k in range(len(base))], cam, control,
                            config=SurveyConfig(default_size_m=size_m, chaining_alone=True))
    dt = time.perf_counter() - t1
    free = [m for m in res.markers if not m.control]
    e = np.array([np.linalg.norm(m.center - truth[m.key[1]]) for m in free])
    # chaining_alone: every marker has its chained centre
    ec = np.array([np.linalg.norm(np.asarray(m.chained_center, float) - truth[m.key[1]]) for m in free])
    sd = np.array([np.linalg.norm(m.std_m) for m in free])  # sqrt of the covariance trace
    row = {"draw": r, "markers": len(free), "rms_mm": 1000 * float(np.sqrt(np.mean(e ** 2))),
           "max_mm": 1000 * float(e.max()), "chain_rms_mm": 1000 * float(np.sqrt(np.mean(ec ** 2))),
           "chain_max_mm": 1000 * float(ec.max()), "predicted_rms_mm": 1000 * float(np.sqrt(np.mean(sd ** 2))),
           "within_3_sigma_pct": 100 * float(np.mean(e <= 3 * sd)), "sigma0": res.bundle.sigma0,
           "seconds": dt, "left_out": len(res.left_out),
           "unreliable": sum(not m.reliable for m in free)}
    return row, res.site, list(res.left_out), [m.n_images for m in res.markers]


def run_survey_bc129(seed: int = 0, quick: bool = False, execution: ExecutionConfig | None = None,
                     progress: ProgressFn | None = None) -> ExperimentResult:
    """Survey BC129 from 76 photos with 3 control tags; 3 noise draws (1 with ``quick``). The photos, the surveys
    and the stations are tasks where ``execution`` says (None: this process)."""
    site = bc129_site()
    cam = survey_camera()
    poses = survey_photo_poses(BC129_EXTENT_M, 20, 40, pan_rad=0.9, per_corner=4, site=site, camera=cam)
    t0 = time.perf_counter()
    n_runs = 1 if quick else 3
    st = seed_table("bc129_positions").array("gt_x", "gt_y", "gt_z")
    # a unit: a task (a photo rendered and detected, a survey, a station located)
    tick = Ticks(progress, (0 if quick else len(poses)) + n_runs + len(st))
    if quick:
        base = project_detections(site, cam, poses, np.random.default_rng([seed, 90]), noise_px=0.0)
        source = "projected corners"
    else:
        base = parallel_map(_rendered_detections, [(seed, k, R, S) for k, (R, S) in enumerate(poses)], execution,
                            tick)
        source = "rendered 12 MP photos, AprilTag 3"
    t_detect = time.perf_counter() - t0
    control = SiteMap([site.marker(FAMILY, i) for i in CONTROL_IDS])
    draws = parallel_map(_survey_draw, [(seed, r, base, cam, control, site.markers[0].size) for r in range(n_runs)],
                         execution, tick)
    runs = [d[0] for d in draws]
    _, first_site, left_out, n_views = draws[0]
    stations = parallel_map(_station, [(seed, k, S, first_site) for k, S in enumerate(st)], execution, tick)
    cells = [[r["draw"] + 1, r["markers"], f"{r['rms_mm']:.1f}", f"{r['max_mm']:.1f}", f"{r['chain_rms_mm']:.0f}",
              f"{r['predicted_rms_mm']:.1f}", f"{r['within_3_sigma_pct']:.0f}", r["unreliable"], f"{r['sigma0']:.2f}",
              f"{r['seconds']:.1f}"] for r in runs]
    st_cells = [[s["station"], "(%.3f, %.3f, %.3f)" % tuple(s["truth"]), f"{100 * s['error_true_map_m']:.2f}",
                 f"{100 * s['error_surveyed_map_m']:.2f}"] for s in stations]
    mean_rms = float(np.mean([r["rms_mm"] for r in runs]))
    text = "\n".join([
        f"survey-bc129: room BC129 (seed 002 Table 5, 44 AprilTags of {site.markers[0].size * 1000:.0f} mm), "
        f"{len(poses)} photos ({source}; {t_detect:.0f} s) + 1 px corner noise, controls "
        f"{', '.join(map(str, CONTROL_IDS))} (1 mm); each tag in {min(n_views)}-{max(n_views)} photos "
        f"(mean {np.mean(n_views):.1f})",
        "seed: none (seeds 000 and 002 measured every marker by total station / laser meter); target: centre RMS "
        "<= 5 mm at 1 px",
        format_table(["draw", "markers", "BA rms mm", "BA max mm", "chaining rms mm", "predicted mm",
                      "within 3 sd %", "unreliable", "sigma0", "s"], cells),
        "",
        f"marker-centre RMS after the adjustment: {mean_rms:.1f} mm (mean of {len(runs)} draw(s)); pairwise chaining "
        f"alone: {np.mean([r['chain_rms_mm'] for r in runs]):.0f} mm",
        *[f"left out: {x}" for x in left_out],
        "",
        "seed 002 Table 7 stations, its webcam, camera-centre error [cm] with the true and the surveyed map:",
        format_table(["station", "ground truth [m]", "true map", "surveyed map"], st_cells),
    ])
    summary = {"mean_rms_mm": mean_rms, "target_mm": 5.0, "photos": len(poses), "controls": list(CONTROL_IDS),
               "source": source,
               "station_mean_error_true_map_m": float(np.nanmean([s["error_true_map_m"] for s in stations])),
               "station_mean_error_surveyed_map_m": float(np.nanmean([s["error_surveyed_map_m"] for s in stations]))}
    return ExperimentResult(text, runs, summary, {"stations": stations})


def plot_survey_bc129(result: ExperimentResult, out: Path) -> list[str]:
    """Marker-centre error with and without the adjustment, and the stations with both maps."""
    runs = result.rows
    st = result.extra["stations"]
    return [bar_figure(out / "survey_bc129.png", [f"draw {r['draw'] + 1}" for r in runs],
                       {"bundle adjustment": [r["rms_mm"] for r in runs],
                        "pairwise chaining": [r["chain_rms_mm"] for r in runs],
                        "predicted": [r["predicted_rms_mm"] for r in runs]}, "marker-centre RMS error [mm]",
                       "survey-bc129: marker centres against the truth", logy=True, xlabel="random draw of the photos"),
            bar_figure(out / "survey_bc129_stations.png", [str(s["station"]) for s in st],
                       {"true map": [100 * s["error_true_map_m"] for s in st],
                        "surveyed map": [100 * s["error_surveyed_map_m"] for s in st]},
                       "camera-centre error [cm]", "survey-bc129: seed 002 Table 7 stations",
                       xlabel="station (seed 002 Table 7)")]


SURVEY_BC129 = Experiment("survey-bc129", run_survey_bc129, plot=plot_survey_bc129)
