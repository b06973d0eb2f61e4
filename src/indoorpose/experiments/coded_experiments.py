"""Seed 000's experiments in simulation: coded targets, unit vs Tukey weight.

- ``coded-exp1`` (seed Table 2): 22 targets on a wall, 4 camera positions (the seed's true
  values), a 24 mm lens on a Sony ILCE-QX1 (23.2 x 15.4 mm sensor, 5456 x 3632 px).
- ``coded-exp2`` (seed Table 3): 39 targets on a U-shaped wall, 12 stations (the seed's true
  values), 5-8 targets per image.
- ``coded-track`` (seed section 3.3): a 51-image straight track, plane deviation from the
  track and its CDF (seed: plane RMSE 0.14 m; 22 % / 67 % / 96 % of the points within
  0.05 / 0.10 / 0.15 m).

The seed's layouts are only partly given: target positions other than the three of Table 1,
the target size, the U-shaped wall and the track are ours (stated in the printed header).
The seed's errors come from a real camera: an ideal simulation has none of its error sources,
so each image also carries what the seed describes - target coordinates surveyed with a total
station (sigma 2 mm), a calibration off by sigma 0.3 % in focal length and 2 px in principal
point, and observation blunders (seed 000 [CodingImages2020]: 2.61 % of the observations over 3 RMSE and 4.17 %
over 2 RMSE; we displace each image centre by 3-15 px with probability 5 %). Both the seed's centre (the
ellipse/contour centre, biased under perspective) and our bias-corrected centre are used.

The layout (codes, target heights) is drawn from ``default_rng(seed)``; station ``k`` draws its aim, noise, survey,
calibration and blunders from ``default_rng([seed, k])``, so the stations can be tasks on workers (``execution``)
with the same result as in this process.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from indoorpose.camera import Camera
from indoorpose.execution import ExecutionConfig
from indoorpose.experiments._base import Experiment, ExperimentResult, ProgressFn, Ticks, parallel_map
from indoorpose.experiments._figures import bar_figure
from indoorpose.localization.localize import Localizer, LocateConfig
from indoorpose.markers.coded_codes import codebook, id_from_code_string
from indoorpose.markers.coded_seed_detector import SeedCodedDetector
from indoorpose.markers.detector import Detection
from indoorpose.sim.render import Renderer, RenderOptions, look_at
from indoorpose.sim.sites import seed_table
from indoorpose.sitemap import Marker, SiteMap
from indoorpose.solvers.resection import ResectionConfig, resect
from indoorpose.tables import format_table

__all__ = ["CODED_EXP1", "CODED_EXP2", "CODED_TRACK", "METHODS", "Exp1Scene", "StationView", "exp1_scene",
           "exp2_scene", "station_view", "sony_qx1_camera", "run_coded_exp1", "run_coded_exp2",
           "run_coded_track"]

SURVEY_SIGMA_M = 0.002
FOCAL_SIGMA_REL = 0.003
PRINCIPAL_SIGMA_PX = 2.0
TARGET_D_M = 0.15
BLUNDER_RATE = 0.05


def sony_qx1_camera(scale: float = 1.0) -> Camera:
    """Sony ILCE-QX1 with a 24 mm lens (seed 000 3.1): 23.2 x 15.4 mm, 5456 x 3632 px; ``scale`` resamples."""
    fx = 24.0 / 23.2 * 5456
    fy = 24.0 / 15.4 * 3632
    w, h = int(round(5456 * scale)), int(round(3632 * scale))
    return Camera(fx * scale, fy * scale, (w - 1) / 2, (h - 1) / 2, (), w, h)


@dataclass
class _Station:
    truth: NDArray[np.float64]
    estimates: dict  # method -> (3,) or NaN
    n_targets: int
    unit_residuals_px: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))  # (n, 2)
    n_seed_targets: int = 0  # read by the seed's detector


def _perturbed_camera(cam: Camera, rng: np.random.Generator) -> Camera:
    f = 1 + rng.normal(0, FOCAL_SIGMA_REL, 2)
    c = rng.normal(0, PRINCIPAL_SIGMA_PX, 2)
    return Camera(cam.fx * f[0], cam.fy * f[1], cam.cx + c[0], cam.cy + c[1], cam.dist, cam.width, cam.height)


def _surveyed(site: SiteMap, rng: np.random.Generator) -> SiteMap:
    return SiteMap([Marker.from_geometry(m.id, m.family, m.center + rng.normal(0, SURVEY_SIGMA_M, 3), m.size,
                                         m.normal, m.up) for m in site])


METHODS = ("unit/seed-centre", "tukey/seed-centre", "tukey-coord/seed-centre", "tukey-seed/seed-centre",
           "unit/corrected", "tukey/corrected", "unit-seed/seed-chain", "tukey-seed/seed-chain")
"""unit: unit weight; tukey: our Tukey (per point, least-median-of-squares start for few points); tukey-coord: the
seed's per-coordinate weights from the closed-form start; tukey-seed: the seed's resection as printed (per-coordinate
weights, eq. 9 start); unit-seed: unit weight from the eq. 9 start. seed-centre: our detector's ellipse centre, before
the bias correction; corrected: our bias-corrected centre; seed-chain: the seed's own detector
(:class:`~indoorpose.markers.coded_seed_detector.SeedCodedDetector`: Otsu, contours, the moment centre of eq. 4) on
the same image, with the same blunders on the same targets."""


def _resection_config(weighting: str, start_height: float) -> ResectionConfig:
    if weighting == "tukey-seed":
        return ResectionConfig.seed(start_height=start_height)
    if weighting == "unit-seed":
        return replace(ResectionConfig.seed(start_height=start_height), weighting="unit")
    if weighting == "tukey-coord":
        return replace(ResectionConfig.seed(), start="pnp")
    return ResectionConfig(weighting=weighting)  # type: ignore[arg-type]


@dataclass
class StationView:
    """One rendered station's observations: the surveyed site, the calibration used, the detections (their
    centres as detected) and the blunder added to some detections' centres (index -> pixels (2,))."""

    site: SiteMap
    camera: Camera
    detections: list
    blunders: dict
    seed_detections: list = field(default_factory=list)

    def centres(self, centre: str) -> list:
        """The detections with our detector's uncorrected (``"seed-centre"``) or bias-corrected (``"corrected"``)
        centres, or the seed's detector's (``"seed-chain"``), blunders added (by target id: the same on either)."""
        moved = []
        for d in (self.seed_detections if centre == "seed-chain" else self.detections):
            c = d.center if centre in ("corrected", "seed-chain") else d.center_uncorrected
            moved.append(Detection(d.family, d.id, d.corners, np.asarray(c + self.blunders.get(d.id, 0.0)), d.backend))
        return moved


def station_view(world: SiteMap, cam: Camera, S, target, rng, up=(0.0, 0.0, 1.0), realistic=True) -> StationView:
    """Render the targets from ``S`` (metres) looking at ``target`` and detect them, with the seed's error sources
    when ``realistic``: surveyed target coordinates, a perturbed calibration, observation blunders."""
    renderer = Renderer(world, cam, RenderOptions(noise_std=3.0, blur_sigma=0.6, gradient=0.2, texture=4.0,
                                                  supersample=1 if (cam.width or 0) > 3000 else 2))
    view = renderer.render(look_at(S, target, world_up=up), S, rng)
    site = _surveyed(world, rng) if realistic else world
    calib = _perturbed_camera(cam, rng) if realistic else cam
    loc = Localizer(site, calib, LocateConfig())
    dets = [d for d in loc.detector.detect(view.image) if site.get(d.family, d.id) is not None]
    # observation blunders: each image centre displaced by 3-15 px with probability 5 %, drawn once per station
    # so that every method sees the same blunders (a paired comparison), on the same targets whichever detector
    bad = np.flatnonzero(rng.random(len(dets)) < BLUNDER_RATE).tolist() if realistic else []
    blunder = {}
    for i in bad:
        a = rng.uniform(0, 2 * np.pi)
        blunder[dets[i].id] = rng.uniform(3, 15) * np.array([math.cos(a), math.sin(a)])
    seed_dets = [d for d in SeedCodedDetector(site.coded_codes()).detect(view.image)
                 if site.get(d.family, d.id) is not None]
    return StationView(site, calib, dets, blunder, seed_dets)


def _locate_station(world: SiteMap, cam: Camera, S, target, rng, up=(0.0, 0.0, 1.0),
                    realistic=True, start_height: float = 3.0) -> _Station:
    v = station_view(world, cam, S, target, rng, up, realistic)
    est, residuals = {}, np.zeros((0, 2))
    for method in METHODS:
        weighting, centre = method.split("/")
        est[method], res = _resect_centres(v.site, v.camera, v.centres(centre),
                                           _resection_config(weighting, start_height))
        if method == "unit/seed-centre":
            residuals = res
    return _Station(np.asarray(S, float), est, len(v.detections), residuals, len(v.seed_detections))


def _station_task(world: SiteMap, cam: Camera, seed: int, k: int, S, look, aim_sigma_m: float,
                  up=(0.0, 0.0, 1.0), start_height: float = 3.0) -> _Station:
    """Station ``k`` from ``S`` [m], aimed at ``look`` [m] plus a normal jitter of ``aim_sigma_m`` per axis; every
    draw from ``default_rng([seed, k])``."""
    rng = np.random.default_rng([seed, k])
    target = np.asarray(look, float) + rng.normal(0, aim_sigma_m, 3)
    return _locate_station(world, cam, S, target, rng, up=up, start_height=start_height)


def _resect_centres(site: SiteMap, cam: Camera, dets,
                    config: ResectionConfig) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The camera centre (3,) (NaN where the resection fails) and the image residuals (n, 2) px."""
    if len(dets) < 4:
        return np.full(3, np.nan), np.zeros((0, 2))
    P = np.array([site.marker(d.family, d.id).center for d in dets])
    uv = np.array([d.center for d in dets])
    r = resect(P, uv, cam, config=config)
    return (r.camera_center, r.residuals) if r.ok else (np.full(3, np.nan), np.zeros((0, 2)))


#: seed 000 section 2.2: the unit-weight residuals of 192 image coordinates (experiments 1 and 2) within 1, 1-2, 2-3
#: and over 3 times their RMSE, per cent
SEED_RESIDUAL_SHARES = (77.60, 15.62, 4.17, 2.61)


def residual_shares(residuals: NDArray[np.float64]) -> tuple[int, tuple[float, ...]]:
    """The number of coordinates and the shares (per cent) of ``|v|`` within 1, 1-2, 2-3 and over 3 RMSE of all of
    them (residuals (n, 2) px, pooled), as seed 000 section 2.2 counts them."""
    v = np.abs(np.asarray(residuals, float).ravel())
    if not len(v):
        return 0, (float("nan"),) * 4
    rmse = float(np.sqrt(np.mean(v * v)))
    k = np.digitize(v / rmse, [1.0, 2.0, 3.0])
    return len(v), tuple(float(100 * np.mean(k == b)) for b in range(4))


def _wall_targets(codes, centres, normal, up) -> SiteMap:
    return SiteMap([Marker.from_geometry(int(c), "coded24", p, TARGET_D_M, normal, up) for c, p in zip(codes, centres)])


def _improvement(err_u: float, err_t: float) -> float:
    return float("nan") if err_u <= 0 else 100.0 * (1.0 - err_t / err_u)


def _station_rows(stations, seed_rows, label):
    """Table rows in the seed's layout (mm) with the seed's numbers beside ours."""
    rows, variants, out = [], [], []
    for i, st in enumerate(stations):
        t = st.truth * 1000
        sr = seed_rows[i]
        cells = []
        rec = {"station": i + 1, "truth_mm": t.tolist(), "targets": st.n_targets}
        for method in METHODS:
            e = (st.estimates[method] * 1000 - t) if np.all(np.isfinite(st.estimates[method])) else np.full(3, np.nan)
            rec[method] = {"xyz_mm": (st.estimates[method] * 1000).tolist(), "err_mm": e.tolist()}
        for centre in ("seed-centre", "corrected"):
            eu = np.array(rec[f"unit/{centre}"]["err_mm"])
            et = np.array(rec[f"tukey/{centre}"]["err_mm"])
            rec[f"plane_improvement_{centre}"] = _improvement(np.hypot(*eu[:2]), np.hypot(*et[:2]))
            rec[f"elev_improvement_{centre}"] = _improvement(abs(eu[2]), abs(et[2]))
        for variant in ("tukey-coord", "tukey-seed"):
            eu = np.array(rec["unit/seed-centre"]["err_mm"])
            ev = np.array(rec[f"{variant}/seed-centre"]["err_mm"])
            rec[f"plane_improvement_{variant}"] = _improvement(np.hypot(*eu[:2]), np.hypot(*ev[:2]))
            rec[f"elev_improvement_{variant}"] = _improvement(abs(eu[2]), abs(ev[2]))
        # the seed's whole chain: its detector and moment centres, M1 and M2 both from the eq. 9 start
        eu = np.array(rec["unit-seed/seed-chain"]["err_mm"])
        ev = np.array(rec["tukey-seed/seed-chain"]["err_mm"])
        rec["plane_improvement_seed-chain"] = _improvement(np.hypot(*eu[:2]), np.hypot(*ev[:2]))
        rec["elev_improvement_seed-chain"] = _improvement(abs(eu[2]), abs(ev[2]))
        rec["seed_chain_targets"] = st.n_seed_targets
        su = np.array([float(sr["unit_X"]), float(sr["unit_Y"]), float(sr["unit_Z"])]) - \
            np.array([float(sr["true_X"]), float(sr["true_Y"]), float(sr["true_Z"])])
        stt = np.array([float(sr["tukey_X"]), float(sr["tukey_Y"]), float(sr["tukey_Z"])]) - \
            np.array([float(sr["true_X"]), float(sr["true_Y"]), float(sr["true_Z"])])
        rec["seed_plane_improvement"] = _improvement(np.hypot(*su[:2]), np.hypot(*stt[:2]))
        rec["seed_elev_improvement"] = _improvement(abs(su[2]), abs(stt[2]))
        out.append(rec)
        eu = np.array(rec["unit/seed-centre"]["err_mm"])
        et = np.array(rec["tukey/seed-centre"]["err_mm"])
        ec = np.array(rec["tukey/corrected"]["err_mm"])
        fmt = lambda v: "-" if not np.all(np.isfinite(v)) else "/".join(f"{x:.1f}" for x in v)  # noqa: E731
        pct = lambda v: "-" if not np.isfinite(v) else f"{v:.1f}%"  # noqa: E731
        cells = [i + 1, st.n_targets, "/".join(f"{x:.0f}" for x in t),
                 "/".join(f"{x:.1f}" for x in su), "/".join(f"{x:.1f}" for x in stt),
                 pct(rec["seed_plane_improvement"]), pct(rec["seed_elev_improvement"]),
                 fmt(eu), fmt(et), pct(rec["plane_improvement_seed-centre"]), pct(rec["elev_improvement_seed-centre"]),
                 fmt(ec)]
        rows.append(cells)
        variants.append([i + 1] + [c for v in ("tukey-seed", "tukey-coord") for c in (
            fmt(np.array(rec[f"{v}/seed-centre"]["err_mm"])), pct(rec[f"plane_improvement_{v}"]),
            pct(rec[f"elev_improvement_{v}"]))] + [
            st.n_seed_targets, fmt(np.array(rec["unit-seed/seed-chain"]["err_mm"])),
            fmt(np.array(rec["tukey-seed/seed-chain"]["err_mm"])), pct(rec["plane_improvement_seed-chain"]),
            pct(rec["elev_improvement_seed-chain"])])
    headers = [label, "targets", "true X/Y/Z mm", "seed M1 e_xyz", "seed M2 e_xyz", "seed plane", "seed elev",
               "ours M1 e_xyz", "ours M2 e_xyz", "ours plane", "ours elev", "ours M2+corr e_xyz"]
    variant_headers = [label, "seed's M2 e_xyz", "plane", "elev", "M2 coord+closed form e_xyz", "plane", "elev",
                       "chain targets", "chain M1 e_xyz", "chain M2 e_xyz", "chain plane", "chain elev"]
    return (headers, rows), (variant_headers, variants), out


def _summary(out) -> dict:
    def mean(key):
        v = np.array([r[key] for r in out], float)
        return float(np.nanmean(v)) if np.any(np.isfinite(v)) else float("nan")

    def rms(method, dims):
        e = np.array([r[method]["err_mm"] for r in out], float)[:, dims]
        return float(np.sqrt(np.nanmean(np.sum(e**2, axis=1))))

    s = {
        "seed_resection_mean_plane_improvement_pct": mean("plane_improvement_tukey-seed"),
        "seed_resection_mean_elev_improvement_pct": mean("elev_improvement_tukey-seed"),
        "coordinate_weights_mean_plane_improvement_pct": mean("plane_improvement_tukey-coord"),
        "coordinate_weights_mean_elev_improvement_pct": mean("elev_improvement_tukey-coord"),
        "seed_resection_solved": int(sum(np.all(np.isfinite(r["tukey-seed/seed-centre"]["err_mm"])) for r in out)),
        "seed_chain_mean_plane_improvement_pct": mean("plane_improvement_seed-chain"),
        "seed_chain_mean_elev_improvement_pct": mean("elev_improvement_seed-chain"),
        "seed_chain_solved": int(sum(np.all(np.isfinite(r["tukey-seed/seed-chain"]["err_mm"])) for r in out)),
        "seed_mean_plane_improvement_pct": mean("seed_plane_improvement"),
        "seed_mean_elev_improvement_pct": mean("seed_elev_improvement"),
        "ours_mean_plane_improvement_pct": mean("plane_improvement_seed-centre"),
        "ours_mean_elev_improvement_pct": mean("elev_improvement_seed-centre"),
        "ours_mean_plane_improvement_corrected_pct": mean("plane_improvement_corrected"),
        "ours_mean_elev_improvement_corrected_pct": mean("elev_improvement_corrected"),
    }
    for m in METHODS:
        s[f"{m}_plane_rms_mm"] = rms(m, [0, 1])
        s[f"{m}_elev_rms_mm"] = rms(m, [2])
    return s


def _residual_line(stations) -> str:
    """The unit-weight residuals' distribution beside the seed's."""
    n, shares = residual_shares(np.concatenate([st.unit_residuals_px for st in stations]))
    return ("unit-weight residuals within 1 / 1-2 / 2-3 / over 3 RMSE: seed 000 (192 coordinates of experiments 1 "
            "and 2) " + " / ".join(f"{x:.2f}" for x in SEED_RESIDUAL_SHARES) + f" %; ours ({n} coordinates) "
            + " / ".join(f"{x:.2f}" for x in shares) + " %")


def _text(title, table, variants, s, n_stations: int) -> str:
    lines = [title, "M1 = unit weight, M2 = Tukey weight (ours: per point); e = estimate - truth, mm; 'plane'/'elev' "
             "= accuracy improvement of M2 over M1 (seed: e_xy / e_z increase)", format_table(*table), "",
             "the seed's resection beside unit weight (seed's centres, the same images and blunders): M2 as printed "
             "(Tukey per image coordinate, eq. 9 start) and the same weights from the closed-form start; the seed's "
             "whole chain: its own detector and moment centres (the targets it read), M1 and M2 from the eq. 9 "
             "start; '-' = no convergence or fewer than 4 targets", format_table(*variants), ""]
    lines.append(
        f"mean improvement, plane / elevation: seed {s['seed_mean_plane_improvement_pct']:.1f}% / "
        f"{s['seed_mean_elev_improvement_pct']:.1f}%; ours (seed's centres) "
        f"{s['ours_mean_plane_improvement_pct']:.1f}% / "
        f"{s['ours_mean_elev_improvement_pct']:.1f}%; ours (bias-corrected centres) "
        f"{s['ours_mean_plane_improvement_corrected_pct']:.1f}% / {s['ours_mean_elev_improvement_corrected_pct']:.1f}%")
    lines.append(
        f"the seed's resection as printed: solved {s['seed_resection_solved']} of {n_stations}; mean improvement "
        f"{s['seed_resection_mean_plane_improvement_pct']:.1f}% / "
        f"{s['seed_resection_mean_elev_improvement_pct']:.1f}%; "
        f"coordinate weights from the closed-form start {s['coordinate_weights_mean_plane_improvement_pct']:.1f}% / "
        f"{s['coordinate_weights_mean_elev_improvement_pct']:.1f}%")
    lines.append(f"the seed's whole chain: solved {s['seed_chain_solved']} of {n_stations}; mean improvement "
                 f"{s['seed_chain_mean_plane_improvement_pct']:.1f}% / "
                 f"{s['seed_chain_mean_elev_improvement_pct']:.1f}%")
    lines.append("seed 000's abstract: Tukey improves the plane by 39.43 % and the elevation by 49.85 % on average "
                 "over its two experiments; ours here (seed's centres) "
                 f"{s['ours_mean_plane_improvement_pct']:+.1f} % / {s['ours_mean_elev_improvement_pct']:+.1f} %, "
                 f"the seed's resection as printed {s['seed_resection_mean_plane_improvement_pct']:+.1f} % / "
                 f"{s['seed_resection_mean_elev_improvement_pct']:+.1f} %")
    lines.append("RMS error plane / elevation [mm]: " + ", ".join(
        f"{m} {s[f'{m}_plane_rms_mm']:.1f} / {s[f'{m}_elev_rms_mm']:.1f}" for m in METHODS))
    return "\n".join(lines)


@dataclass
class Exp1Scene:
    """Seed 000 experiment 1's layout: 22 targets on the wall through Table 1's targets, the 4 true stations (metres),
    the point the cameras look at, the wall's up direction, eq. 9's H and the seed's rows of Table 2."""

    world: SiteMap
    truths: list
    look_at: NDArray[np.float64]
    up: NDArray[np.float64]
    start_height: float
    rows: list


def exp1_scene(rng: np.random.Generator) -> Exp1Scene:
    """Build :class:`Exp1Scene`; draws the 22 codes from ``rng``."""
    table = seed_table("coded_resection_results")
    rows = [r for r in table.rows if r["experiment"] == "1"]
    # the wall: the plane through the three targets of seed Table 1 (metres)
    t1 = seed_table("coded_targets_sample")
    known = t1.array("X_mm", "Y_mm", "Z_mm") / 1000.0
    normal = np.cross(known[1] - known[0], known[2] - known[0])
    normal /= np.linalg.norm(normal)
    if normal[2] < 0:
        normal = -normal  # facing the cameras (larger Z)
    up = np.array([0.0, 1.0, 0.0])
    up -= (up @ normal) * normal
    up /= np.linalg.norm(up)
    right = np.cross(up, normal)
    centre = known.mean(axis=0)
    grid = [centre + (x - 1.75) * right * 0.95 + (y - 1.0) * up * 0.85 for y in range(3) for x in range(8)][:22]
    book = codebook()
    codes = [int(c) for c in rng.choice(book, 22, replace=False)]
    codes[0] = id_from_code_string("110000000111000111000001")  # seed Table 1, row 2
    world = _wall_targets(codes, grid, normal, up)
    truths = [np.array([float(r["true_X"]), float(r["true_Y"]), float(r["true_Z"])]) / 1000.0 for r in rows]
    # eq. 9's H, the rough range from the cameras to the wall along Z (the wall is near the seed's XY plane)
    height = float(round(np.mean([S[2] for S in truths]) - centre[2]))
    return Exp1Scene(world, truths, centre, up, height, rows)


def run_coded_exp1(seed: int = 0, quick: bool = False, execution: ExecutionConfig | None = None,
                   progress: ProgressFn | None = None) -> ExperimentResult:
    """Seed 000 experiment 1 (Table 2) in simulation; the 4 stations are tasks where ``execution`` says (None: this
    process), with the same result anywhere."""
    cam = sony_qx1_camera(0.25 if quick else 1.0)
    scene = exp1_scene(np.random.default_rng(seed))
    world, centre, up, rows = scene.world, scene.look_at, scene.up, scene.rows
    tasks = [(world, cam, seed, k, S, centre, 0.1, tuple(up), scene.start_height) for k, S in enumerate(scene.truths)]
    stations = parallel_map(_station_task, tasks, execution, Ticks(progress, len(tasks)))
    table, variants, out = _station_rows(stations, rows, "group")
    s = _summary(out)
    title = (f"coded-exp1: seed 000 Table 2 in simulation ({'quick: 1/4 resolution' if quick else 'full resolution'}; "
             f"22 coded targets of {TARGET_D_M:.2f} m on the wall through Table 1's targets; Sony ILCE-QX1 24 mm, "
             f"{cam.width}x{cam.height})")
    s["unit_residual_shares_pct"] = list(residual_shares(np.concatenate([st.unit_residuals_px for st in stations]))[1])
    return ExperimentResult(_text(title, table, variants, s, len(stations)) + "\n" + _residual_line(stations), out, s)


def exp2_scene(rng: np.random.Generator) -> tuple[list, NDArray[np.float64], SiteMap]:
    """Seed 000 experiment 2's layout: the seed's rows of Table 3, the 12 true stations (12, 3) in metres and the 39
    targets on a U-shaped wall (ours); draws the codes and the targets' heights from ``rng``."""
    table = seed_table("coded_resection_results")
    rows = [r for r in table.rows if r["experiment"] == "2"]
    truths = np.array([[float(r["true_X"]), float(r["true_Y"]), float(r["true_Z"])] for r in rows]) / 1000.0
    # U-shaped wall around the track (y = -1.336 m): back wall y = +1.6 m, ends x = +4.6 and -5.6 m
    book = codebook()
    codes = [int(c) for c in rng.choice(book, 39, replace=False)]
    centres, normals = [], []
    for i in range(31):
        centres.append([-5.2 + 9.4 * i / 30, 1.6, -1.0 + 0.45 * math.sin(1.7 * i) + rng.uniform(-0.15, 0.15)])
        normals.append([0.0, -1.0, 0.0])
    for i in range(4):
        centres.append([4.6, 0.9 - 0.55 * i, -0.9 + 0.3 * (i % 2)])
        normals.append([-1.0, 0.0, 0.0])
        centres.append([-5.6, 0.9 - 0.55 * i, -0.9 + 0.3 * ((i + 1) % 2)])
        normals.append([1.0, 0.0, 0.0])
    world = SiteMap([Marker.from_geometry(c, "coded24", p, TARGET_D_M, n, [0, 0, 1]) for c, p, n in
                     zip(codes, centres, normals)])
    return rows, truths, world


def run_coded_exp2(seed: int = 0, quick: bool = False, execution: ExecutionConfig | None = None,
                   progress: ProgressFn | None = None) -> ExperimentResult:
    """Seed 000 experiment 2 (Table 3) in simulation: a U-shaped wall, 12 stations, which are tasks where
    ``execution`` says (None: this process), with the same result anywhere."""
    cam = sony_qx1_camera(0.25 if quick else 1.0)
    rows, truths, world = exp2_scene(np.random.default_rng(seed))
    # face the back wall, turning toward an end wall near the ends of the track
    tasks = [(world, cam, seed, k, S, [S[0] + 0.35 * np.sign(S[0]) * (abs(S[0]) > 3.0), 1.6, -0.9], 0.05)
             for k, S in enumerate(truths)]
    stations = parallel_map(_station_task, tasks, execution, Ticks(progress, len(tasks)))
    table, variants, out = _station_rows(stations, rows, "station")
    s = _summary(out)
    n = [st.n_targets for st in stations]
    title = (f"coded-exp2: seed 000 Table 3 in simulation ({'quick: 1/4 resolution' if quick else 'full resolution'}; "
             f"39 coded targets on a U-shaped wall, {min(n)}-{max(n)} targets per image (seed: 5-8); "
             f"Sony ILCE-QX1 24 mm, {cam.width}x{cam.height})")
    s["unit_residual_shares_pct"] = list(residual_shares(np.concatenate([st.unit_residuals_px for st in stations]))[1])
    return ExperimentResult(_text(title, table, variants, s, len(stations)) + "\n" + _residual_line(stations), out, s)


def run_coded_track(seed: int = 0, quick: bool = False, out_dir: str | None = None,
                    execution: ExecutionConfig | None = None,
                    progress: ProgressFn | None = None) -> ExperimentResult:
    """Seed 000 experiment 3 style: 51 images along a straight track; plane deviation and its CDF. The images are
    tasks where ``execution`` says (None: this process), with the same result anywhere."""
    rng = np.random.default_rng(seed)
    cam = Camera(1400.0, 1400.0, 959.5, 539.5, (), 1920, 1080) if not quick else \
        Camera(700.0, 700.0, 479.5, 269.5, (), 960, 540)
    book = codebook()
    n_targets = 40
    codes = [int(c) for c in rng.choice(book, n_targets, replace=False)]
    # targets on a wall 3 m beside a 10 m track (x from 0 to 10 m, y = 0, camera height 1.2 m)
    centres = [[-1.0 + 12.0 * i / (n_targets - 1), 3.0, 0.6 + 1.4 * ((i * 7) % 5) / 4 + rng.uniform(-0.1, 0.1)]
               for i in range(n_targets)]
    world = SiteMap([Marker.from_geometry(c, "coded24", p, 0.2, [0, -1, 0], [0, 0, 1]) for c, p in zip(codes, centres)])
    n_img = 51
    xs = np.linspace(0.0, 10.0, n_img)
    est: dict[str, list] = {m: [] for m in ("unit", "tukey", "tukey-seed", "seed-chain")}
    tasks = [(world, cam, seed, k, np.array([x, 0.0, 1.2]), [x + 0.3, 3.0, 1.2], 0.05) for k, x in enumerate(xs)]
    for st in parallel_map(_station_task, tasks, execution, Ticks(progress, n_img)):
        est["unit"].append(st.estimates["unit/seed-centre"])
        est["tukey"].append(st.estimates["tukey/seed-centre"])
        est["tukey-seed"].append(st.estimates["tukey-seed/seed-centre"])
        est["seed-chain"].append(st.estimates["tukey-seed/seed-chain"])
    truth = np.column_stack([xs, np.zeros(n_img), np.full(n_img, 1.2)])
    res: dict[str, dict[str, Any]] = {}
    for m, found in est.items():
        e = np.array(found)
        ok = np.all(np.isfinite(e), axis=1)
        if not ok.any():
            res[m] = {"plane_rmse_m": float("nan"), "max_dx_m": float("nan"), "max_dy_m": float("nan"), "n_ok": 0,
                      "station_rmse_m": float("nan"), "within_5cm": 0.0, "within_10cm": 0.0, "within_15cm": 0.0,
                      "errors": []}
            continue
        # the seed's measure: the deviation from the nearest point of the track (the segment y = 0, x in [0, 10] m),
        # which leaves out the error along the track; the error to the true station is given beside it
        nearest = np.column_stack([np.clip(e[ok, 0], xs[0], xs[-1]), np.zeros(int(ok.sum()))])
        dev_xy = np.abs(e[ok, :2] - nearest)
        plane = np.hypot(dev_xy[:, 0], dev_xy[:, 1])
        station = np.hypot(*(e[ok, :2] - truth[ok, :2]).T)
        res[m] = {"plane_rmse_m": float(np.sqrt(np.mean(plane**2))), "max_dx_m": float(dev_xy[:, 0].max()),
                  "max_dy_m": float(dev_xy[:, 1].max()), "n_ok": int(ok.sum()),
                  "station_rmse_m": float(np.sqrt(np.mean(station**2))),
                  "within_5cm": float(np.mean(plane < 0.05)), "within_10cm": float(np.mean(plane < 0.10)),
                  "within_15cm": float(np.mean(plane < 0.15)), "errors": plane.tolist()}
    seed_ref = {"plane_rmse_m": 0.14, "max_dx_m": 0.17, "max_dy_m": 0.22, "within_5cm": 0.22, "within_10cm": 0.67,
                "within_15cm": 0.96}
    rows = []
    for key, label, fmt in (("plane_rmse_m", "plane RMSE to the track "
                                             "[m]", ".4f"), ("max_dx_m", "max deviation X [m]", ".4f"),
                            ("max_dy_m", "max deviation Y [m]", ".4f"), ("station_rmse_m", "plane RMSE to the true "
                                                                                           "station [m]",
                                                                      ".4f")):
        seed_cell = f"{seed_ref[key]:.3f}" if key in seed_ref else "-"
        rows.append([label, seed_cell] + [f"{res[m][key]:{fmt}}" for m in est])
    for k, lab in (("within_5cm", "< 0.05 m"), ("within_10cm", "< 0.10 m"), ("within_15cm", "< 0.15 m")):
        rows.append([f"share of points {lab}", f"{100 * seed_ref[k]:.0f}%"] + [f"{100 * res[m][k]:.0f}%" for m in est])
    rows.append(["images solved", "51"] + [str(res[m]["n_ok"]) for m in est])
    text = "\n".join([
        f"coded-track: seed 000 experiment 3 style, {n_img} images along a 10 m straight track, 40 coded targets "
        f"of 0.20 m on a wall 3 m away, camera {cam.width}x{cam.height} fx={cam.fx:.0f}; seed's centres, with "
        "survey, calibration and blunder errors as in coded-exp1; seed's Tukey = weights per image coordinate, eq. 9 "
        "start; seed's chain = the same on the seed's own detector and moment centres",
        format_table(["figure", "seed 000", "ours unit", "ours Tukey", "seed's Tukey", "seed's chain"], rows),
    ])
    if out_dir:
        from pathlib import Path

        from indoorpose.evaluation.plots import plot_error_cdf

        Path(out_dir).mkdir(parents=True, exist_ok=True)
        path = Path(out_dir) / "coded_track_cdf.png"
        plot_error_cdf(path, {m: np.array(res[m]["errors"]) for m in res}, title="coded-track: plane deviation CDF")
        text += f"\nwrote {path}"
    summary = {m: {k: v for k, v in r.items() if k != "errors"} for m, r in res.items()}
    summary["seed"] = seed_ref
    return ExperimentResult(text, [{"x_m": float(x), **{m: est[m][i].tolist() for m in est}} for i, x in enumerate(xs)],
                            summary)


def _plot_coded_table(result: ExperimentResult, out: Path, name: str) -> list[str]:
    rows = result.rows
    groups = [str(r["station"]) for r in rows]
    keys = [k for k in ("unit/seed-centre", "tukey/seed-centre", "tukey-seed/seed-centre", "tukey/corrected")
            if k in rows[0]]
    plane = {k: [float(np.hypot(*r[k]["err_mm"][:2])) for r in rows] for k in keys}
    elev = {k: [abs(float(r[k]["err_mm"][2])) for r in rows] for k in keys}
    stem = name.replace("-", "_")
    return [bar_figure(out / f"{stem}_plane.png", groups, plane, "plane error |e_xy| [mm]",
                       f"{name}: plane error per station (M1 unit, M2 Tukey; tukey-seed: the "
                       f"seed's)", xlabel="station"),
            bar_figure(out / f"{stem}_elevation.png", groups, elev, "elevation error |e_z| [mm]",
                       f"{name}: elevation error per station", xlabel="station")]


def plot_coded_exp1(result: ExperimentResult, out: Path) -> list[str]:
    """Plane and elevation errors per station, unit vs Tukey (seed 000 Table 2)."""
    return _plot_coded_table(result, out, "coded-exp1")


def plot_coded_exp2(result: ExperimentResult, out: Path) -> list[str]:
    """Plane and elevation errors per station, unit vs Tukey (seed 000 Table 3)."""
    return _plot_coded_table(result, out, "coded-exp2")

CODED_EXP1 = Experiment("coded-exp1", run_coded_exp1, plot=plot_coded_exp1)
CODED_EXP2 = Experiment("coded-exp2", run_coded_exp2, plot=plot_coded_exp2)
CODED_TRACK = Experiment("coded-track", run_coded_track)
