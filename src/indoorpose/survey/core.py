"""``survey``: a site map from overlapping photos and a few control markers (detections in, map out)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from indoorpose.camera import Camera
from indoorpose.markers.detector import Detection
from indoorpose.markers.families import is_coded
from indoorpose.sitemap import Marker, SiteMap
from indoorpose.survey.bundle import BundleConfig, BundleResult, bundle_adjust
from indoorpose.survey.graph import ControlReach, MarkerKey, Observation, PointObservation, components, control_reach
from indoorpose.survey.initial import initialize, triangulate_points
from indoorpose.survey.repair import ancestors, flip_branch, misfits, replace_markers, resect_images, rms_by

__all__ = ["SurveyConfig", "MarkerSurvey", "ImageReport", "SurveyResult", "survey_detections", "marker_pose"]


def marker_pose(m: Marker) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A site-map marker as ``(R marker -> world, centre)``: columns right, up, normal."""
    return np.column_stack([m.right, m.up, m.normal]), np.asarray(m.center, float)


@dataclass(frozen=True)
class SurveyConfig:
    """Settings of :func:`survey_detections`.

    Parameters
    ----------
    default_size_m : float, optional
        Black-square side of square markers that are neither controls nor in ``sizes``.
    default_coded_diameter_m : float, optional
        Outer diameter of coded targets not in ``sizes`` (written to the map; their centres, which
        the survey measures, do not depend on it).
    min_images : int
        Markers seen in fewer images are reported as unreliable (they are still written).
    max_std_m : float
        Markers whose predicted centre sigma (root of the covariance's trace) exceeds this are reported as
        unreliable too: a weakly linked part of the view graph.
    max_branch_trials : int
        Cameras placed on an ambiguous view whose other branch is tried when the adjusted survey leaves
        images that do not fit (each trial a local adjustment of the camera's subtree, see
        :func:`indoorpose.survey.repair.flip_branch`).
    adjust_growth : float
        The initialization adjusts what it has placed whenever the placed cameras have grown by this
        factor (> 1; smaller is slower and safer for weakly linked walls): the cameras placed since the last
        adjustment and the markers they see, the other cameras held (a local adjustment, as incremental structure
        from motion runs), or everything when the placed cameras have grown by ``global_adjust_growth``.
    adjust_window : int
        At most this many cameras are placed between two adjustments, however many are placed already: in a
        large building a tenth is hundreds of cameras chained on unadjusted ones, and chaining errors pile up.
    global_adjust_growth : float
        Growth of the placed cameras between two adjustments of all of them (>= ``adjust_growth``). With
        ``bundle.refine_intrinsics`` every adjustment takes all (``adjust_growth``): the intrinsics are common to all
        the photos, and a window would fit its poses to them as they are.
    chaining_alone : bool
        Also place every marker by pairwise chaining alone (no adjustment at all) and report that centre
        (:attr:`MarkerSurvey.chained_center`), to show what the adjustment gains. One more initialization.
    bundle : BundleConfig
    """

    default_size_m: float | None = None
    default_coded_diameter_m: float | None = None
    min_images: int = 2
    max_std_m: float = 0.02
    max_branch_trials: int = 3
    adjust_growth: float = 1.1
    adjust_window: int = 100
    global_adjust_growth: float = 1.5
    chaining_alone: bool = False
    bundle: BundleConfig = field(default_factory=BundleConfig)

    def __post_init__(self) -> None:
        for v in (self.default_size_m, self.default_coded_diameter_m):
            if v is not None and not (np.isfinite(v) and v > 0):
                raise ValueError(f"marker size must be a positive length in metres, got {v}")
        if not self.adjust_growth > 1.0:
            raise ValueError(f"adjust_growth must be greater than 1, got {self.adjust_growth}")
        if not self.adjust_window >= 1:
            raise ValueError(f"adjust_window must be at least 1, got {self.adjust_window}")
        if not self.global_adjust_growth >= self.adjust_growth:
            raise ValueError(f"global_adjust_growth must be at least adjust_growth ({self.adjust_growth}), got "
                             f"{self.global_adjust_growth}")


@dataclass(frozen=True)
class MarkerSurvey:
    """One marker of the surveyed map.

    Attributes
    ----------
    key : (family, id)
    R : ndarray (3, 3)
        Marker -> world (columns right, up, normal).
    center : ndarray (3,)
        Metres.
    size : float
    covariance : ndarray (3, 3) or None
        Of the centre, m^2 (None for controls held fixed).
    n_images : int
    rms_px : float
        RMS corner residual over its observations.
    control : bool
    reliable : bool
        Seen in at least ``min_images`` images, and its predicted centre sigma under ``max_std_m``.
    chained_center : ndarray (3,) or None
        The centre from pairwise chaining alone, without any adjustment (with ``SurveyConfig.chaining_alone``;
        else None). NaN for a coded target the chaining could not triangulate.
    """

    key: MarkerKey
    R: NDArray[np.float64]
    center: NDArray[np.float64]
    size: float
    covariance: NDArray[np.float64] | None
    n_images: int
    rms_px: float
    control: bool
    reliable: bool
    chained_center: NDArray[np.float64] | None

    @property
    def std_m(self) -> NDArray[np.float64]:
        """Standard deviations of the centre, metres (zeros for fixed controls)."""
        return np.zeros(3) if self.covariance is None else np.sqrt(np.diag(self.covariance))


@dataclass(frozen=True)
class ImageReport:
    """One image: markers used and RMS residual (px), or why it was left out."""

    name: str
    n_markers: int
    rms_px: float
    status: str
    reason: str = ""


@dataclass
class SurveyResult:
    """The survey.

    Attributes
    ----------
    markers : list of MarkerSurvey
    images : list of ImageReport
    left_out : list of str
        Components of the view graph not linked to any control (their markers and images named).
    notes : list of str
        Detections not used (unknown size, duplicates, coded targets that could not be triangulated).
    bundle : BundleResult
    camera_poses : dict name -> (R world->camera, t)
    reach : ControlReach
        Each marker's links and distance to the nearest control, and the largest gap between control points.
    stages : list of (str, float)
        Seconds per stage, in order (linking, placing, final adjustment, ...).
    """

    markers: list[MarkerSurvey]
    images: list[ImageReport]
    left_out: list[str]
    notes: list[str]
    bundle: BundleResult
    camera_poses: dict[str, tuple[NDArray, NDArray]]
    reach: ControlReach
    stages: list[tuple[str, float]] = field(default_factory=list)

    def reach_line(self) -> str:
        """One line: the largest gap between control points, and the marker farthest from any control with its
        sigma."""
        r = self.reach
        out = f"largest gap between control points {r.largest_gap_m:.1f} m"
        if r.gap_between:
            out += " (" + " - ".join(f"{f}:{i}" for f, i in r.gap_between) + ")"
        far = r.farthest()
        if far is not None:
            m = next(x for x in self.markers if x.key == far)
            out += (f"; farthest marker {far[0]}:{far[1]}: {r.links[far]} photo link(s), {r.distance_m[far]:.1f} m "
                    f"from a control, sigma {1000 * float(np.linalg.norm(m.std_m)):.1f} mm")
        return out

    @property
    def site(self) -> SiteMap:
        """The surveyed site map (controls included)."""
        out = []
        for m in self.markers:
            out.append(Marker.from_geometry(m.key[1], m.key[0], m.center, m.size, m.R[:, 2], m.R[:, 1]))
        return SiteMap(out, name="survey")

    def site_dict(self) -> dict:
        """The site-map YAML structure with the survey's extra fields per marker (ignored by the loader):
        ``std_m``, ``covariance`` (centre, m^2), ``images``, ``rms_px``, ``control``, ``reliable``."""
        rows = []
        for m, base in zip(self.markers, self.site.to_dict()["markers"]):
            row = dict(base)
            row.update(control=m.control, reliable=m.reliable, images=m.n_images, rms_px=round(float(m.rms_px), 4),
                       std_m=[round(float(v), 6) for v in m.std_m])
            if m.covariance is not None:
                row["covariance"] = [[float(f"{v:.6e}") for v in r] for r in m.covariance]
            rows.append(row)
        return {"markers": rows}

    def marker_table(self) -> tuple[list[str], list[list]]:
        """Each marker's centre (m), standard deviations (mm), images, RMS residual (px) and note:
        ``(header, rows)``."""
        rows = [[f"{m.key[0]}:{m.key[1]}", *(f"{v:.4f}" for v in m.center),
                 "/".join(f"{v:.1f}" for v in m.std_m * 1000),
                 m.n_images, f"{m.rms_px:.2f}", "control" if m.control else ("" if m.reliable else "unreliable")]
                for m in self.markers]
        return ["marker", "x_m", "y_m", "z_m", "std_xyz_mm", "images", "rms_px", "note"], rows

    def report_dict(self, skipped: Sequence[tuple[str, str]] = (), camera: bool = False) -> dict:
        """The JSON report (``survey --report``): sigma0, every image's use, the photos ``skipped`` (name, why),
        what was left out, the notes and every marker; the refined camera with ``camera``."""
        rep = {"sigma0": self.bundle.sigma0, "stages_s": dict(self.stages),
               "largest_control_gap_m": self.reach.largest_gap_m, "images": [vars(r) for r in self.images],
               "skipped": [{"name": p, "reason": w} for p, w in skipped], "left_out": self.left_out,
               "notes": self.notes,
               "markers": [{"family": m.key[0], "id": m.key[1], "center": m.center.tolist(), "std_m": m.std_m.tolist(),
                            "images": m.n_images, "rms_px": m.rms_px, "control": m.control, "reliable": m.reliable,
                            "control_links": self.reach.links.get(m.key),
                            "control_distance_m": self.reach.distance_m.get(m.key),
                            "chained_center": None if m.chained_center is None else m.chained_center.tolist()}
                           for m in self.markers]}
        if camera:
            rep["camera"] = self.bundle.camera.to_dict()
        return rep


def _facing(center: NDArray[np.float64], camera_centres: list, squares: list | None = None,
            plane_tol_m: float = 0.03, reach_m: float = 2.0) -> NDArray[np.float64]:
    """Orientation (columns right, up, normal) of a coded target, whose centre is all the survey measures.

    On the wall of a surveyed square marker (within ``reach_m`` of it and ``plane_tol_m`` of its plane):
    that marker's orientation, the nearest such. Otherwise facing the cameras that saw it: normal towards
    their mean, up the world z made perpendicular to it (x when the normal is vertical).
    """
    near = [m for m in squares or [] if abs(m.R[:, 2] @ (center - m.center)) <= plane_tol_m
            and np.linalg.norm(center - m.center) <= reach_m]
    if near:
        return min(near, key=lambda m: float(np.linalg.norm(center - m.center))).R.copy()
    n = np.mean(np.asarray(camera_centres, float), axis=0) - center
    n /= np.linalg.norm(n)
    ref = np.array([0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    up = ref - (ref @ n) * n
    up /= np.linalg.norm(up)
    return np.column_stack([np.cross(up, n), up, n])


def survey_detections(detections: list[list[Detection]], names: list[str], camera: Camera, control: SiteMap,
                      sizes: dict[MarkerKey, float] | None = None, config: SurveyConfig | None = None,
                      progress: Callable[[str], None] | None = None) -> SurveyResult:
    """Survey marker poses from detections in overlapping images.

    Parameters
    ----------
    detections : list of list of Detection
        Per image (corners as detected, distorted pixels).
    names : list of str
        The images, for reports.
    camera : Camera
    control : SiteMap
        The control markers with their surveyed poses.
    sizes : dict, optional
        Black-square side per marker (e.g. from a printed site-map template).
    config : SurveyConfig, optional
    progress : callable, optional
        Called with a line naming each stage as it starts (linking, placing the cameras, the final adjustment,
        the repairs of what does not fit, the branch trials, the coded targets), and during the placing with the
        cameras placed, of how many, and the time left.

    Returns
    -------
    SurveyResult

    Raises
    ------
    ValueError
        A control marker never seen in any image, no control linked to any other marker, or markers
        without a size and no default.
    """
    cfg = config or SurveyConfig()
    say = progress or (lambda line: None)
    clock = _Stages()
    clock.start("linking")
    ctrl, sizes = _controls(control, sizes)
    notes: list[str] = []
    images: dict[int, ImageReport] = {}
    obs, pts = _observations(detections, names, sizes, cfg, notes, images)
    seen_keys = {o.marker for o in obs}
    unseen = sorted(k for k in ctrl if k not in seen_keys)
    if unseen:
        raise ValueError("control marker(s) never seen in any image: " + ", ".join(f"{f}:{i}" for f, i in unseen))
    obs, keep_imgs, left_out = _linked_to_controls(obs, set(ctrl), names, images)
    known = {k: marker_pose(m) for k, m in ctrl.items()}
    n_img, n_mk = len({o.image for o in obs}), len({o.marker for o in obs})
    say(f"{n_mk} markers linked to the controls in {n_img} images" + (f", {len(left_out)} group(s) left out"
                                                                     if left_out else "")
        + f"; placing marker and camera poses out from the {len(ctrl)} controls")
    chain_c: dict = {}
    chain_m: dict = {}
    if cfg.chaining_alone:
        clock.start("chaining alone")
        say("pairwise chaining alone, without adjustment (for comparison)")
        chain_c, chain_m = initialize(obs, sizes, camera, known, sigma_px=cfg.bundle.sigma_px)
    ba = _adjust_with_branches(obs, sizes, camera, known, names, cfg, say, clock)
    clock.start("coded targets")
    ba, pts = _with_coded_points(obs, pts, keep_imgs, ba, sizes, camera, known, cfg, notes, say)
    clock.start("reports")
    for j, (n, rms) in rms_by([o.image for o in obs], ba.residuals_px,
                               [p.image for p in pts], ba.point_residuals_px).items():
        images[j] = ImageReport(names[j], n, rms, "used")
    markers = _marker_reports(obs, pts, ba, sizes, set(ctrl), chain_m, chain_c, camera, cfg)
    order = sorted(images)
    cam_poses = {names[j]: ba.cameras[j] for j in sorted(ba.cameras)}
    reach = control_reach([*obs, *pts], {m.key: m.center for m in markers}, set(ctrl))
    return SurveyResult(markers, [images[j] for j in order], left_out, notes, ba, cam_poses, reach, clock.done())


class _Stages:
    """Seconds per named stage, in the order first started (a stage started again adds to its time)."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.name: str | None = None
        self.t0 = time.perf_counter()

    def start(self, name: str) -> None:
        """End the current stage and start ``name``."""
        now = time.perf_counter()
        if self.name is not None:
            self.seconds[self.name] = self.seconds.get(self.name, 0.0) + now - self.t0
        self.name, self.t0 = name, now

    def done(self) -> list[tuple[str, float]]:
        """End the current stage; every stage's seconds."""
        self.start("")
        self.seconds.pop("", None)
        return list(self.seconds.items())


def _controls(control: SiteMap, sizes: dict | None) -> tuple[dict, dict]:
    """The control markers by key, and the sizes with theirs; coded controls are refused (a centre places no
    camera)."""
    sizes = dict(sizes or {})
    ctrl = {m.key: m for m in control}
    for k, m in ctrl.items():
        sizes[k] = m.size
    coded_ctrl = sorted(k for k in ctrl if is_coded(k[0]))
    if coded_ctrl:
        raise ValueError("control marker(s) " + ", ".join(f"{f}:{i}" for f, i in coded_ctrl) + ": coded targets "
                         "give a centre, no pose, and cannot place a camera; use square markers as controls")
    return ctrl, sizes


def _with_coded_points(obs, pts, keep_imgs, ba: BundleResult, sizes, camera, known, cfg: SurveyConfig,
                       notes: list[str], say):
    """The coded-target centres of the linked images, triangulated from the adjusted cameras, and one adjustment
    with them: ``(adjustment, the points kept)``; the ones left out are named in ``notes``."""
    unlinked = sorted({p.marker for p in pts} - {p.marker for p in pts if p.image in keep_imgs})
    for k in unlinked:
        notes.append(f"{k[0]}:{k[1]}: seen only in images not linked to a control; left out")
    pts = [p for p in pts if p.image in keep_imgs]
    if not pts:
        return ba, pts
    say(f"triangulating {len({p.marker for p in pts})} coded-target centres; adjusting again with them")
    p0, failed = triangulate_points(pts, ba.cameras, camera)
    for k, why in sorted(failed.items()):
        notes.append(f"{k[0]}:{k[1]}: {why}; left out")
    pts = [p for p in pts if p.marker in p0]
    if pts:
        ba = bundle_adjust(obs, sizes, camera, ba.cameras, ba.markers, known, cfg.bundle, pts, p0)
    return ba, pts


def _observations(detections, names, sizes, cfg: SurveyConfig, notes: list[str], images: dict):
    """Marker corners and coded-target centres per image, with their sizes (``sizes`` is filled in with the
    defaults); photos without markers go to ``images`` as skipped, doubts to ``notes``."""
    obs: list[Observation] = []
    pts: list[PointObservation] = []
    no_size: set[MarkerKey] = set()
    for i, dets in enumerate(detections):
        if not dets:
            images[i] = ImageReport(names[i], 0, float("nan"), "skipped", "no markers detected")
            continue
        seen: set[MarkerKey] = set()
        for d in dets:
            key = (d.family, int(d.id))
            if key in seen:
                notes.append(f"{names[i]}: {d.family}:{d.id} detected twice; second ignored")
                continue
            seen.add(key)
            if key not in sizes:
                default = cfg.default_coded_diameter_m if is_coded(d.family) else cfg.default_size_m
                if default is None:
                    no_size.add(key)
                    continue
                sizes[key] = default
            if is_coded(d.family):  # a centre only: a point of the adjustment
                pts.append(PointObservation(i, key, np.asarray(d.center, float)))
            else:
                obs.append(Observation(i, key, np.asarray(d.corners, float)))
    if no_size:
        notes.append("no size for " + ", ".join(f"{f}:{i}" for f, i in sorted(no_size))
                     + " (give a default size - for coded targets the coded diameter - or list them in the markers "
                       "file); left out")
    return obs, pts


def _linked_to_controls(obs: list[Observation], controls: set, names, images: dict):
    """The observations of the view-graph components that hold a control; the others are named as left out.

    Returns (observations kept, their images, one line per group left out).
    """
    keep_imgs: set[int] = set()
    left_out = []
    for imgs, mks in components(obs):
        if mks & controls:
            keep_imgs |= imgs
        else:
            left_out.append(f"{len(mks)} marker(s) " + ", ".join(f"{f}:{i}" for f, i in sorted(mks))
                            + f" in {len(imgs)} image(s) " + ", ".join(names[j] for j in sorted(imgs))
                            + ": not linked to any control marker")
            for j in imgs:
                images[j] = ImageReport(names[j], 0, float("nan"), "left out", "sees no marker linked to a control")
    obs = [o for o in obs if o.image in keep_imgs]
    if not obs:
        raise ValueError("no image links a control marker to any other marker")
    return obs, keep_imgs, left_out


def _adjust_with_branches(obs, sizes, camera, known, names, cfg: SurveyConfig, say, clock: _Stages) -> BundleResult:
    """Place every camera (local and global adjustments as it grows) and adjust all; then repair what does not fit,
    locally (:mod:`indoorpose.survey.repair`): the misfit markers placed again from the adjusted cameras, the misfit
    images from the adjusted markers, and only if some images still do not fit, the other branch of the ambiguous
    placements they (or the markers they see) were chained from, nearest first, each with its subtree adjusted
    locally with the rest held: from the adjusted poses, then from the chained ones (before the final adjustment
    spread the guess around it); a better trial is kept and the whole adjusted again.

    Cameras placed on an ambiguous view are best guesses; ``cfg.max_branch_trials`` bounds the trials.
    """
    n_img, n_mk = len({o.image for o in obs}), len({o.marker for o in obs})
    # when the next adjustment of all is due, and the intrinsics as the last one refined them (with refine_intrinsics)
    schedule: dict = {"next_global": 4, "camera": camera, "t0": time.perf_counter(), "said": 0}

    # the intrinsics are one unknown of all the photos: refining them, every adjustment takes all (a window would
    # fit its poses to the intrinsics as they are)
    global_growth = cfg.adjust_growth if cfg.bundle.refine_intrinsics else cfg.global_adjust_growth

    def adjust(cams, mks, recent):
        elapsed = time.perf_counter() - schedule["t0"]
        left = f", about {elapsed / len(cams) * (n_img - len(cams)):.0f} s to go" if len(cams) >= 20 else ""
        if len(cams) >= schedule["next_global"] or not recent:  # all of it
            schedule["next_global"] = int(np.ceil(len(cams) * global_growth))
            say(f"placed {len(cams)} of {n_img} cameras ({100 * len(cams) / n_img:.0f} %{left}); adjusting them all")
            sub = [o for o in obs if o.image in cams and o.marker in mks]
            held: set[int] = set()
        else:  # the recent cameras and the markers they see, tied to the held cameras that see those markers
            if schedule["said"] + 0.1 * n_img <= len(cams):  # a line per tenth
                say(f"placed {len(cams)} of {n_img} cameras ({100 * len(cams) / n_img:.0f} %{left}); adjusting the "
                    f"{len(recent)} placed since the last adjustment, and their markers")
                schedule["said"] = len(cams)
            free = {o.marker for o in obs if o.image in recent and o.marker in mks}
            sub = [o for o in obs if o.image in cams and o.marker in free]
            held = {o.image for o in sub} - recent
        seen = {o.marker for o in sub} | set(known)  # a marker only guessed cameras see waits as it is
        # an intermediate adjustment: 30 evaluations and 3 reweightings at most (the final one refines the weights)
        inter = replace(cfg.bundle, max_nfev=30, irls_rounds=min(cfg.bundle.irls_rounds, 3))
        r = bundle_adjust(sub, sizes, schedule["camera"], cams, {k: v for k, v in mks.items() if k in seen}, known,
                          inter, with_covariance=False, fixed_cameras=held)
        schedule["camera"] = r.camera
        return {**cams, **r.cameras}, {**mks, **r.markers}

    say(f"placing {n_img} cameras and {n_mk} markers, adjusting every {100 * (cfg.adjust_growth - 1):.0f} % of "
        "new cameras")
    forced: list[int] = []
    parents: dict = {}
    clock.start("placing")
    cams0, mks0 = initialize(obs, sizes, camera, known, adjust, sigma_px=cfg.bundle.sigma_px, forced_out=forced,
                             adjust_growth=cfg.adjust_growth, adjust_window=cfg.adjust_window, parents_out=parents)
    missing = {o.image for o in obs} - set(cams0)
    if missing:  # cannot happen for a connected component; kept as a guard with a clear message
        raise ValueError("could not place image(s) " + ", ".join(names[j] for j in sorted(missing)))
    clock.start("final adjustment")
    say(f"bundle adjustment of all {len(cams0)} cameras and {len(mks0)} markers")
    ba = bundle_adjust(obs, sizes, schedule["camera"], cams0, mks0, known, cfg.bundle)
    sigma = cfg.bundle.sigma_px
    # the markers that do not fit (a wrong IPPE branch pulls its cameras with it), then the images
    bad_markers = misfits(obs, ba, sigma, known, "marker")
    if bad_markers:
        clock.start("re-placing misfits")
        ba = replace_markers(obs, sizes, known, cfg.bundle, ba, bad_markers, say)
    bad = misfits(obs, ba, sigma, known)
    if bad:
        clock.start("re-placing misfits")
        ba = resect_images(obs, sizes, known, cfg.bundle, ba, bad, names, say)
        bad = misfits(obs, ba, sigma, known)
    # the ambiguous placements the misfits, or the markers they see, were chained from, nearest first
    seen = {o.marker for o in obs if o.image in bad}
    guesses = [j for j in ancestors(parents, bad, seen) if j in forced][:cfg.max_branch_trials] if bad else []
    # each trial from the adjusted poses, then (if that is not better) from the chained ones: the final adjustment
    # may have spread a wrong guess into the cameras and markers around its branch, which a local trial holds
    chained = replace(ba, cameras={**ba.cameras, **cams0}, markers={**ba.markers, **mks0})
    for n, j in enumerate(guesses):
        if not bad:
            break
        clock.start("branch trials")
        # (once a trial is kept, its adjusted survey is the only start: the chained poses hold the guess it mended)
        for base, where in ((ba, "adjusted"), (chained, "chained"))[:1 if chained is ba else 2]:
            moved, trial = flip_branch(obs, sizes, known, cfg.bundle, base, j, parents)
            tried = (f"{trial.n_cameras} camera(s) and {trial.n_markers} marker(s) adjusted locally from the {where} "
                     f"poses: cost {trial.cost_before:.1f} -> {trial.cost_after:.1f}") if trial is not None \
                else "it has one pose"
            say(f"{len(bad)} image(s) do not fit: the other pose of ambiguous view {names[j]} ({n + 1} of "
                f"{len(guesses)}): {tried}")
            if moved is None or trial is None or not trial.better:
                continue
            full = bundle_adjust(obs, sizes, ba.camera, moved.cameras, moved.markers, known, cfg.bundle)
            if full.cost < ba.cost:
                ba, bad = full, misfits(obs, full, sigma, known)
                chained = ba
                break
    return ba


def _marker_reports(obs, pts, ba: BundleResult, sizes, controls: set, chain_m, chain_c, camera,
                    cfg: SurveyConfig) -> list[MarkerSurvey]:
    """One :class:`MarkerSurvey` per square marker, then per coded target (its face turned to its cameras)."""
    markers = []
    per_mk = rms_by([o.marker for o in obs], ba.residuals_px)
    for key in sorted(per_mk, key=lambda k: (k[0], k[1])):
        R, c = ba.markers[key]
        cov6 = ba.marker_covariance.get(key)
        n, rms = per_mk[key]
        cov = None if cov6 is None else cov6[:3, :3]
        weak = cov is not None and np.sqrt(max(np.trace(cov), 0.0)) > cfg.max_std_m
        markers.append(MarkerSurvey(key, R, c, sizes[key], cov, n,
                                    rms, key in controls, n >= cfg.min_images and not weak,
                                    chain_m[key][1].copy() if chain_m else None))
    squares = list(markers)
    chain_p, _ = triangulate_points(pts, chain_c, camera) if pts and chain_c else ({}, {})
    for key, (n, rms) in sorted(rms_by([], np.zeros((0, 4, 2)), [p.marker for p in pts],
                                        ba.point_residuals_px).items()):
        cov = ba.point_covariance[key]
        weak = np.sqrt(max(np.trace(cov), 0.0)) > cfg.max_std_m
        R = _facing(ba.points[key], [-ba.cameras[p.image][0].T @ ba.cameras[p.image][1] for p in pts
                                     if p.marker == key], squares)
        markers.append(MarkerSurvey(key, R, ba.points[key].copy(), sizes[key], cov, n, rms, False,
                                    n >= cfg.min_images and not weak,
                                    chain_p.get(key, np.full(3, np.nan)).copy() if chain_c else None))
    return markers
