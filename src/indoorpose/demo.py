"""The built-in demo: a camera path through room BC129 (seed 002 [LCAV2017]), localized frame by frame.

The path visits the seven stations of seed 002 Table 7 (the rig centres), with frames in between. Every third
AprilTag is replaced by a coded target of seed 000 (a mixed site map: tag corners and coded-target centres are
resected together) [CodingImages2020]. At each frame the camera turns to the heading that sees the most markers. Two
tags were moved after the survey (the rendered world differs from the site map), the kind of gross error seed 000's
Tukey weighting is for. Every frame is localized with unit and Tukey weight, and the map is checked against the
Tukey frames (:func:`~indoorpose.maphealth.check_map`): which tags moved, by how much, and where they are now."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from indoorpose.camera import Camera
from indoorpose.evaluation.metrics import ErrorSummary, summarize_errors
from indoorpose.localization.localize import Localizer, LocateConfig, LocateResult
from indoorpose.maphealth import MapHealth, check_map, evidence_from_result
from indoorpose.sim.render import Renderer, RenderOptions, best_heading, look_at
from indoorpose.sim.sites import BC129_EXTENT_M, bc129_mixed_site, bc129_room, bc129_site, seed002_camera, seed_table
from indoorpose.sitemap import Marker, SiteMap
from indoorpose.solvers.resection import ResectionConfig

__all__ = ["DemoConfig", "DemoFrame", "DemoResult", "run_demo", "demo_path", "MOVED_TAGS", "frame_table",
           "station_table", "summary_table", "marker_notes", "write_outputs"]

# tag id -> displacement (m) between the survey and the day of the demo
MOVED_TAGS: dict[int, tuple[float, float, float]] = {120: (0.0, 0.12, 0.0), 56: (0.0, 0.0, -0.10)}
# the coded targets: at every third tag position (bc129_mixed_site)



@dataclass(frozen=True)
class DemoConfig:
    """Settings of the demo.

    Attributes
    ----------
    frames_between : int
        Frames between consecutive stations.
    seed : int
        Seed of every random choice (noise, jitter, occluders).
    render : RenderOptions
    moved_tags : bool
        Move the tags of :data:`MOVED_TAGS` in the rendered world (not in the map).
    coded : bool
        Replace every third tag by a coded24 target (seed 000): the map mixes both families.
    """

    frames_between: int = 8
    seed: int = 0
    render: RenderOptions = field(default_factory=lambda: RenderOptions(
        noise_std=3.0, blur_sigma=0.6, gradient=0.25, occlusion_probability=0.08))
    moved_tags: bool = True
    coded: bool = True


@dataclass
class DemoFrame:
    """One frame: truth and the two estimates."""

    index: int
    station: int | None
    truth: NDArray[np.float64]
    results: dict[str, LocateResult]
    image: NDArray[np.uint8] | None = None
    truth_R: NDArray[np.float64] | None = None


@dataclass
class DemoResult:
    """All frames, the summaries per weighting, and the map check of the Tukey frames."""

    frames: list[DemoFrame]
    summaries: dict[str, ErrorSummary]
    site: SiteMap
    stations: NDArray[np.float64]
    camera: Camera
    health: MapHealth | None = None

    def estimates(self, method: str) -> NDArray[np.float64]:
        """Camera centres of one method, shape (N, 3), NaN where failed."""
        return np.array([f.results[method].camera_center for f in self.frames])

    def truths(self) -> NDArray[np.float64]:
        """True camera centres, shape (N, 3)."""
        return np.array([f.truth for f in self.frames])

    def errors(self, method: str) -> NDArray[np.float64]:
        """Camera-centre errors of one method, metres, shape (N,), NaN where failed."""
        return np.linalg.norm(self.estimates(method) - self.truths(), axis=1)

    def report(self) -> dict:
        """The ``report.json`` content."""
        out: dict = {m: s.to_dict() for m, s in self.summaries.items()}
        out["frames"] = [
            {
                "frame": f.index, "station": f.station, "truth": [round(float(v), 4) for v in f.truth],
                **{m: {"status": r.status, "reason": r.reason,
                       "camera_center": None if not r.ok else [round(float(v), 4) for v in r.camera_center],
                       "error_m": None if not r.ok else round(float(np.linalg.norm(r.camera_center - f.truth)), 4),
                       "rejected_markers": [mk.id for mk in r.markers if mk.used and mk.weight == 0.0]}
                   for m, r in f.results.items()},
            }
            for f in self.frames
        ]
        return out


def _moved_world(site: SiteMap) -> SiteMap:
    markers = []
    for m in site:
        shift = np.asarray(MOVED_TAGS.get(m.id, (0.0, 0.0, 0.0)) if m.family == "apriltag_36h11" else (0.0, 0.0, 0.0))
        markers.append(Marker.from_geometry(m.id, m.family, m.center + shift, m.size, m.normal, m.up))
    return SiteMap(markers, name=site.name + " (as found)")


def demo_path(frames_between: int) -> tuple[NDArray[np.float64], list[int | None]]:
    """Camera positions visiting the seven stations of seed 002 Table 7.

    Returns
    -------
    positions : ndarray, shape (N, 3)
    station : list of int or None
        Station number (1-7) of each frame, None between stations.
    """
    st = seed_table("bc129_positions").array("gt_x", "gt_y", "gt_z")
    pos = []
    lab: list[int | None] = []
    for i in range(len(st)):
        pos.append(st[i])
        lab.append(i + 1)
        if i + 1 < len(st):
            for t in np.linspace(0, 1, frames_between + 2)[1:-1]:
                pos.append((1 - t) * st[i] + t * st[i + 1])
                lab.append(None)
    return np.array(pos), lab


def run_demo(config: DemoConfig | None = None, progress=None) -> DemoResult:
    """Render the path, localize every frame with unit and Tukey weighting.

    Parameters
    ----------
    config : DemoConfig, optional
    progress : callable, optional
        Wraps the frame iterator (e.g. a progress bar).

    Returns
    -------
    DemoResult
    """
    cfg = config or DemoConfig()
    rng = np.random.default_rng(cfg.seed)
    site = bc129_mixed_site() if cfg.coded else bc129_site()
    world = _moved_world(site) if cfg.moved_tags else site
    cam = seed002_camera()
    renderer = Renderer(world, cam, cfg.render, room=bc129_room())
    # the unit-weight baseline as printed: no consistency check (it would fail the frames the moved tags pull off)
    tukey = LocateConfig(resection=ResectionConfig(weighting="tukey"))
    unit = replace(tukey, resection=ResectionConfig(weighting="unit"), max_sigma0_px=math.inf)
    localizers = {"unit": Localizer(site, cam, unit), "tukey": Localizer(site, cam, tukey)}
    positions, labels = demo_path(cfg.frames_between)
    frames: list[DemoFrame] = []
    prev = None
    it = range(len(positions))
    for i in (progress(it) if progress else it):
        S = positions[i] + np.array([0.0, 0.0, rng.normal(0, 0.01)])
        yaw = best_heading(site, cam, S, prev)
        prev = yaw
        pitch = rng.normal(0, np.deg2rad(2.0))
        d = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), np.sin(pitch)])
        R = look_at(S, S + d, roll=rng.normal(0, np.deg2rad(1.5)))
        view = renderer.render(R, S, rng)
        detections = localizers["unit"].detector.detect(view.image)
        results = {w: loc.locate_detections(detections, f"frame{i:03d}") for w, loc in localizers.items()}
        frames.append(DemoFrame(i, labels[i], S, results, view.image, R))
    truths = np.array([f.truth for f in frames])
    summaries = {
        w: summarize_errors(np.array([f.results[w].camera_center for f in frames]), truths)
        for w in localizers
    }
    health = check_map([evidence_from_result(f.results["tukey"], cam, f.index) for f in frames], site, cam)
    return DemoResult(frames, summaries, site, seed_table("bc129_positions").array("gt_x", "gt_y", "gt_z"), cam,
                      health)


def room_extent() -> tuple[float, float]:
    """BC129's size in x and y, metres."""
    return BC129_EXTENT_M


def _fmt(v, nd=3):
    return "-" if v is None else f"{v:.{nd}f}"


def frame_table(res: DemoResult) -> tuple[list[str], list[list]]:
    """Every frame's truth, markers used and errors of both weightings: ``(header, rows)``."""
    err = {m: res.errors(m) for m in ("unit", "tukey")}
    rows = []
    for i, f in enumerate(res.frames):
        u, t = f.results["unit"], f.results["tukey"]
        rej = [str(mk.id) for mk in t.markers if mk.used and mk.weight == 0.0]
        rows.append([f.index, f.station or "", f"{f.truth[0]:.2f}", f"{f.truth[1]:.2f}", f"{f.truth[2]:.2f}",
                     sum(mk.used and mk.family != "coded24" for mk in t.markers),
                     sum(mk.used and mk.family == "coded24" for mk in t.markers),
                     _fmt(err["unit"][i] * 100 if u.ok else None, 1),
                     _fmt(err["tukey"][i] * 100 if t.ok else None, 1),
                     ",".join(rej) or "-"])
    return (["frame", "station", "x_m", "y_m", "z_m", "tags", "coded", "unit_err_cm", "tukey_err_cm",
             "tukey_rejected"], rows)


def station_table(res: DemoResult) -> tuple[list[str], list[list]]:
    """Seed 002 Table 7's stations: error and error ratio (error / distance to the room origin) of both
    weightings: ``(header, rows)``."""
    rows = []
    for f in res.frames:
        if f.station is None:
            continue
        d = float(np.linalg.norm(f.truth))
        cells = [f.station, f"({f.truth[0]:.3f}, {f.truth[1]:.3f}, {f.truth[2]:.3f})"]
        for m in ("unit", "tukey"):
            r = f.results[m]
            e = float(np.linalg.norm(r.camera_center - f.truth)) if r.ok else None
            cells += [_fmt(e), "-" if e is None else f"{100 * e / d:.2f}%"]
        rows.append(cells)
    return ["station", "ground truth [m]", "unit err_m", "unit ratio", "tukey err_m", "tukey ratio"], rows


def summary_table(res: DemoResult) -> tuple[list[str], list[list]]:
    """Each weighting's RMSE, median, p90, max error (m), error ratio and counts: ``(header, rows)``."""
    rows = [[m, _fmt(s.rmse_m, 4), _fmt(s.median_error_m, 4), _fmt(s.p90_error_m, 4), _fmt(s.max_error_m, 4),
             f"{100 * s.mean_error_ratio:.2f}%", s.n_frames, s.n_failed] for m, s in res.summaries.items()]
    return ["weighting", "rmse_m", "median_m", "p90_m", "max_m", "error_ratio", "frames", "failed"], rows


def marker_notes(res: DemoResult, moved: dict) -> list:
    """The top view's named markers: the tags moved after the survey, and every marker the Tukey weighting
    rejected (weight 0) in some frame, with the number of frames."""
    from collections import Counter

    from indoorpose.evaluation.plots import MarkerNote

    rejected = Counter((mk.family, mk.id) for f in res.frames for mk in f.results["tukey"].markers
                       if mk.used and mk.weight == 0.0)
    notes = []
    for m in res.site:
        key = (m.family, m.id)
        name = f"{'coded' if m.family == 'coded24' else 'tag'} {m.id}"
        times = f"rejected in {rejected[key]} frames" if rejected[key] else "never rejected"
        if m.family == "apriltag_36h11" and m.id in moved:
            shift = np.asarray(moved[m.id], float)
            how = f"moved {np.linalg.norm(shift):.2f} m" + (" (down)" if shift[2] < 0 and not shift[:2].any() else
                                                            " (up)" if shift[2] > 0 and not shift[:2].any() else "")
            notes.append(MarkerNote(name, tuple(m.center[:2]), f"{how}; {times}", "moved",
                                    tuple(m.center[:2] + shift[:2])))
        elif rejected[key]:
            notes.append(MarkerNote(name, tuple(m.center[:2]), times, "rejected"))
    return notes


def write_outputs(res: DemoResult, out: Path, moved_tags: bool) -> None:
    """Write the demo's files into ``out``: report.json, the top view and error CDF, the map check (health.json,
    map_health.png, bc129_site_checked.yaml), every frame (named by its stamp, 10 Hz) and the stations as PNG, the
    TUM trajectories (truth, unit, Tukey), the site map and the camera."""
    import json

    from indoorpose._io import atomic_write_text, write_image
    from indoorpose.evaluation.plots import plot_error_cdf, plot_trajectory_top
    from indoorpose.trajectories import write_tum

    out.mkdir(parents=True, exist_ok=True)
    if res.health is not None:
        from indoorpose.maphealth.report import plot_health, write_report, write_updated_map

        write_report(res.health, out / "health.json")
        write_updated_map(res.health, res.site, out / "bc129_site_checked.yaml")
        plot_health(res.health, res.site, out / "map_health.png")
    atomic_write_text(out / "report.json", json.dumps(res.report(), indent=1) + "\n")
    truth = res.truths()
    markers_xy = np.array([m.center[:2] for m in res.site])
    plot_trajectory_top(out / "trajectory_top.png", truth, {m: res.estimates(m) for m in ("unit", "tukey")},
                        markers_xy, room_extent(), res.stations, title="BC129 demo: true path and estimates",
                        notes=marker_notes(res, MOVED_TAGS if moved_tags else {}))
    plot_error_cdf(out / "error_cdf.png", {m: res.errors(m) for m in ("unit", "tukey")},
                   title="BC129 demo: error CDF")
    stamps = np.arange(len(res.frames)) / 10.0  # frames at 10 Hz
    # every frame, named by its time stamp (track reads the stamps from the names); stations also by number
    (out / "frames").mkdir(exist_ok=True)
    (out / "stations").mkdir(exist_ok=True)
    for f, t in zip(res.frames, stamps):
        if f.image is not None:
            write_image(out / "frames" / f"{t:08.3f}.png", f.image)
            if f.station is not None:
                write_image(out / "stations" / f"station{f.station}.png", f.image)
    nan_R = np.full((3, 3), np.nan)
    write_tum(out / "groundtruth.tum", stamps, truth, [nan_R if f.truth_R is None else f.truth_R for f in res.frames])
    for m in ("unit", "tukey"):
        rots = [f.results[m].R_world_to_cam for f in res.frames]  # NaN where it failed
        write_tum(out / f"trajectory_{m}.tum", stamps, res.estimates(m), rots)
    res.site.save(out / "bc129_site.yaml")
    res.camera.save(out / "camera.yaml")
