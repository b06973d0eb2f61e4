"""The built-in demo: a camera path through room BC129 (seed 002 [LCAV2017]), localized frame by frame.

The path visits the seven stations of seed 002 Table 7 (the rig centres), with frames in between. Every third
AprilTag is replaced by a coded target of seed 000 (a mixed site map: tag corners and coded-target centres are
resected together) [CodingImages2020]. At each frame the camera turns to the heading that sees the most markers. Two
tags were moved after the survey (the rendered world differs from the site map), the kind of gross error seed 000's
Tukey weighting is for. Every frame is localized with unit and Tukey weight, and the map is checked against the
Tukey frames (:func:`~indoorpose.maphealth.check_map`): which tags moved, by how much, and where they are now."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from indoorpose.camera import Camera
from indoorpose.evaluation.metrics import ErrorSummary, summarize_errors
from indoorpose.localize import Localizer, LocateConfig, LocateResult
from indoorpose.maphealth import MapHealth, check_map, evidence_from_result
from indoorpose.sim.render import Renderer, RenderOptions, best_heading, look_at
from indoorpose.sim.sites import BC129_EXTENT_M, bc129_mixed_site, bc129_room, bc129_site, seed002_camera, seed_table
from indoorpose.sitemap import Marker, SiteMap
from indoorpose.solvers.resection import ResectionConfig

__all__ = ["DemoConfig", "DemoFrame", "DemoResult", "run_demo", "demo_path", "MOVED_TAGS"]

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
    pos, lab = [], []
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
    localizers = {w: Localizer(site, cam, LocateConfig(resection=ResectionConfig(weighting=w),
                                                       **({"max_sigma0_px": math.inf} if w == "unit" else {})))
                  for w in ("unit", "tukey")}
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
