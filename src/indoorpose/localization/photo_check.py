"""``indoorpose check``: what stands between one photo and its pose, said as sentences with the fix.

A user's own files go wrong in a few ways that a plain ``locate`` answers misleadingly: tags of another family
than the map's ("no markers detected"), tags printed at another size than the map's (a pose off by the ratio and a
sigma0 of pixels), markers left at a template's placeholder (0, 0, 0) ("no convergence"), a normal that points
into the wall, a marker turned on the wall, a camera file calibrated at another image size. :func:`check_photo`
looks for each: it searches the photo for every square-marker family, locates it with the map as it is, and
then asks what-if questions of the resection — the map with every size scaled by one factor (the factor that
fits best, by a search over sigma0), one marker's normal flipped or its corners turned by a quarter — and reports
a fix only when it turns a bad fit into a good one. Nothing here changes a file.

There is no library for this: it is the project's own reading of its own failure modes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from indoorpose.camera import Camera
from indoorpose.localization.localize import Localizer, LocateConfig, LocateResult
from indoorpose.markers.detector import Detection, DetectorConfig, MarkerDetector
from indoorpose.markers.families import bits_per_side, is_coded
from indoorpose.sitemap import Marker, SiteMap
from indoorpose.solvers.resection import ResectionConfig

__all__ = ["SCAN_FAMILIES", "Finding", "PhotoCheck", "check_photo", "map_findings"]

#: the families searched in every photo: one dictionary per bit size covers the smaller ones' ids (the ArUco
#: dictionaries of 50, 100 and 250 are the first ids of the one of 1000); not apriltag_16h5 (searched when the map
#: has it), whose 30 codes 5 bits apart read noise and coded targets as tags

SCAN_FAMILIES = ("apriltag_36h11", "apriltag_25h9", "apriltag_36h10", "aruco_4x4_1000", "aruco_5x5_1000",
                 "aruco_6x6_1000", "aruco_7x7_1000", "aruco_original", "aruco_mip_36h12")

#: a fit is good below this sigma0 (px) and a what-if is reported when it makes a bad fit this many times better
GOOD_SIGMA0_PX = 1.0
BETTER_BY = 3.0


@dataclass(frozen=True)
class Finding:
    """One thing found: ``kind`` (``image-size``, ``family``, ``size``, ``placeholder``, ``duplicate``, ``normal``,
    ``turned``, ``moved``, ``unmapped``, ``not-seen``, ``weak``, ``ok``), a sentence that says what and how to fix
    it, and the markers it is about."""

    kind: str
    message: str
    markers: tuple[tuple[str, int], ...] = ()

    @property
    def problem(self) -> bool:
        """False for the kinds that only inform (``ok``, ``unmapped``)."""
        return self.kind not in ("ok", "unmapped")


@dataclass
class PhotoCheck:
    """What :func:`check_photo` found.

    Attributes
    ----------
    image : str
    image_size : (int, int)
        Width, height of the photo (px).
    found : dict of str to list of int
        Every square marker in the photo, by family (all of :data:`SCAN_FAMILIES` and the map's searched).
    mapped : dict of str to list of int
        The map's markers, by family.
    result : LocateResult
        ``locate`` with the map as it is.
    findings : list of Finding
    other_detections : list of Detection
        The markers of families the map does not have (drawn by ``check --annotate``).
    """

    image: str
    image_size: tuple[int, int]
    found: dict[str, list[int]]
    mapped: dict[str, list[int]]
    result: LocateResult
    findings: list[Finding] = field(default_factory=list)
    other_detections: list[Detection] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True when the photo located and nothing looks wrong."""
        return self.result.ok and not any(f.problem for f in self.findings)


def _ids(pairs) -> dict[str, list[int]]:
    out: dict[str, list[int]] = {}
    for fam, i in pairs:
        out.setdefault(fam, []).append(int(i))
    return {f: sorted(set(v)) for f, v in sorted(out.items())}


def _id_list(ids, limit: int = 12) -> str:
    ids = sorted(ids)
    text = ", ".join(str(i) for i in ids[:limit])
    return text + (f" and {len(ids) - limit} more" if len(ids) > limit else "")


def _marker_names(keys) -> str:
    keys = list(keys)
    fams = {f for f, _ in keys}
    if len(fams) == 1:
        return f"{next(iter(fams))} {'marker' if len(keys) == 1 else 'markers'} {_id_list(i for _, i in keys)}"
    return ", ".join(f"{f} {i}" for f, i in keys)


def map_findings(site: SiteMap, source: str = "the map") -> list[Finding]:
    """What is wrong with a map on its own: markers at the template's placeholder (0, 0, 0), markers sharing one
    centre."""
    out = []
    zero = [m.key for m in site if not is_coded(m.family) and np.all(np.abs(m.center) < 1e-9)]
    if zero:
        out.append(Finding("placeholder", f"{_marker_names(zero)} in {source} {'is' if len(zero) == 1 else 'are'} "
                           "at (0, 0, 0), a template's placeholder: measure each centre (and normal, up) and write it "
                           "in, or delete the marker (see 'Your own room' in the docs)", tuple(zero)))
    seen: dict[tuple[float, ...], tuple[str, int]] = {}
    dup = []
    for m in site:
        key = tuple(np.round(m.center, 4))
        if key in seen and not np.all(np.abs(m.center) < 1e-9):
            dup.append((seen[key], m.key))
        seen.setdefault(key, m.key)
    for a, b in dup:
        out.append(Finding("duplicate", f"{a[0]} {a[1]} and {b[0]} {b[1]} in {source} have the same centre: one was "
                           "copied and not changed; measure it", (a, b)))
    return out


@dataclass(frozen=True)
class _Fit:
    """A Tukey resection of the photo's square markers against a (changed) map: its sigma0 (px, inf when it
    failed) and each marker's mean weight."""

    sigma0: float
    weights: dict[tuple[str, int], float]

    def accepts(self, key: tuple[str, int]) -> bool:
        return self.weights.get(key, 0.0) >= 0.5


def _fit(site: SiteMap, camera: Camera, detections: list[Detection]) -> _Fit:
    """The Tukey resection of ``detections`` against ``site``, without the sigma0 check; when the markers disagree
    (sigma0 over :data:`GOOD_SIGMA0_PX`), the best of the resections that leave one marker out, that marker at
    weight 0 (as ``locate``'s consensus: one marker moved since the survey pulls a Tukey fit of a few markers
    with it)."""
    cfg = LocateConfig(resection=ResectionConfig(), max_sigma0_px=math.inf, detector=DetectorConfig())
    localizer = Localizer(site, camera, cfg)

    def one(dets: list[Detection]) -> _Fit:
        res = localizer.locate_detections(dets, "check")
        if not (res.ok and res.resection is not None):
            return _Fit(math.inf, {})
        return _Fit(float(res.resection.sigma0),
                    {(m.family, int(m.id)): float(m.weight) for m in res.markers if m.used})

    best = one(detections)
    if best.sigma0 < GOOD_SIGMA0_PX or len(detections) < 3:
        return best
    for k in range(len(detections)):
        fit = one(detections[:k] + detections[k + 1:])
        if fit.sigma0 < best.sigma0:
            best = _Fit(fit.sigma0, {**fit.weights, (detections[k].family, int(detections[k].id)): 0.0})
    return best


def _with(site: SiteMap, changed: dict[tuple[str, int], Marker]) -> SiteMap:
    return SiteMap([changed.get(m.key, m) for m in site], site.name)


def _scaled(site: SiteMap, s: float) -> SiteMap:
    """Every square marker's corners at ``s`` times its size about its centre."""
    return SiteMap([m if is_coded(m.family) else replace(
        m, size=m.size * s, corners=m.center + s * (m.corners - m.center)) for m in site], site.name)


def _best_scale(site: SiteMap, camera: Camera, dets: list[Detection]) -> tuple[float, _Fit]:
    """The common size factor (0.2-5) that fits best and its fit: a grid in log steps of 8 %, then golden section
    around the best."""

    def f(x: float) -> float:
        return _fit(_scaled(site, math.exp(x)), camera, dets).sigma0

    grid = np.log(np.geomspace(0.2, 5.0, 41))
    fits = np.array([f(x) for x in grid])
    k = int(np.argmin(fits))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
    g = (math.sqrt(5) - 1) / 2
    a, b = hi - g * (hi - lo), lo + g * (hi - lo)
    fa, fb = f(a), f(b)
    for _ in range(16):
        if fa < fb:
            hi, b, fb = b, a, fa
            a = hi - g * (hi - lo)
            fa = f(a)
        else:
            lo, a, fa = a, b, fb
            b = lo + g * (hi - lo)
            fb = f(b)
    x = a if fa < fb else b
    return math.exp(x), _fit(_scaled(site, math.exp(x)), camera, dets)


def _flipped(m: Marker) -> Marker:
    """The marker facing the other way (normal negated, up kept): its left and right swap."""
    return Marker.from_geometry(m.id, m.family, m.center, m.size, -m.normal, m.up)


def _turned(m: Marker, quarters: int) -> Marker:
    """The marker turned on its wall by ``quarters`` x 90 degrees (its top edge to the right for 1)."""
    up = m.up
    for _ in range(quarters % 4):
        up = np.cross(up, m.normal)  # up -> right
    return Marker.from_geometry(m.id, m.family, m.center, m.size, m.normal, up)


def _placeholder(m: Marker) -> bool:
    return bool(np.all(np.abs(m.center) < 1e-9))


def check_photo(image: NDArray, site: SiteMap, camera: Camera, name: str = "photo",
                config: LocateConfig | None = None, camera_name: str = "the camera file",
                map_name: str = "the map") -> PhotoCheck:
    """Check one photo against a map and a camera, and say what looks wrong and how to fix it.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, 3), uint8
    site : SiteMap
    camera : Camera
    name : str
        The photo's name in the messages.
    config : LocateConfig, optional
        The settings ``locate`` would use (default: its defaults).
    camera_name, map_name : str
        How the messages name the camera file and the map.

    Returns
    -------
    PhotoCheck
    """
    config = config or LocateConfig()
    h, w = image.shape[:2]
    findings: list[Finding] = []
    size = camera.image_size
    if size is not None and tuple(size) != (w, h):
        cw, ch = size
        same_shape = abs(cw / w - ch / h) < 1e-3 * max(cw / w, 1.0)
        fix = (f"the photo is {w / cw:.3g} times the calibrated size: calibrate at {w}x{h}, or use "
               f"a camera file scaled by {w / cw:.6g} (fx, fy, cx, cy and the size) for a photo resized from the "
               "calibrated size") if same_shape else (
               "another camera, or a cropped or rotated photo: use the camera file made at this size "
               "(indoorpose calibrate)")
        findings.append(Finding("image-size", f"{name} is {w}x{h} px but {camera_name} is calibrated at {cw}x{ch}: "
                                f"{fix}"))
    findings += map_findings(site, map_name)
    localizer = Localizer(site, camera, config)
    detections = localizer.detector.detect(image)
    result = (LocateResult(image=name, status="failed", reason=findings[0].message, detections=detections)
              if findings and findings[0].kind == "image-size" else localizer.locate_detections(detections, name))
    mapped = _ids(m.key for m in site)
    # every other family in the photo
    square = [f for f in SCAN_FAMILIES if f not in site.families]
    others: list[Detection] = []
    if square:
        scan = MarkerDetector(square, DetectorConfig()).detect(image)
        own = [d.corners for d in detections if not is_coded(d.family)]
        for d in scan:
            # the same printed square read by a larger dictionary of the map's own family is not another marker,
            # nor is a family of fewer cells read inside a tag of more (16h5's codes turn up inside 36h11 tags)
            inside = [q for q in own] + [o.corners for o in scan if bits_per_side(o.family) > bits_per_side(d.family)]
            if not any(_inside(d.center, q) for q in inside):
                others.append(d)
    found = _ids([*((d.family, d.id) for d in result.detections), *((d.family, d.id) for d in others)])
    mapped_here = [d for d in result.detections if site.get(d.family, d.id) is not None]
    if others and not any(not is_coded(d.family) for d in mapped_here):
        fams = _ids((d.family, d.id) for d in others)
        what = "; ".join(f"{len(v)} {f} (ids {_id_list(v)})" for f, v in fams.items())
        best = max(fams, key=lambda f: len(fams[f]))
        findings.append(Finding("family", f"{name} shows {what} but {map_name} lists {', '.join(site.families)} "
                                f"only: the map's family is wrong — set 'family: {best}' for these markers (or print "
                                f"{site.families[0]} tags)", tuple((d.family, d.id) for d in others)))
    unmapped = [(d.family, d.id) for d in result.detections if site.get(d.family, d.id) is None]
    # markers in view under one of the map's families that the map lists, by their ids, under another one not in
    # view: the family written for them is wrong
    in_view = {(d.family, int(d.id)) for d in result.detections}
    relabel: dict[tuple[str, str], list] = {}
    for fam, i in unmapped:
        there = [m.family for m in site if int(m.id) == int(i) and m.family != fam and not is_coded(m.family)
                 and (m.family, int(m.id)) not in in_view]
        if there:
            relabel.setdefault((fam, there[0]), []).append((fam, i))
    for (fam, written), group in relabel.items():
        it, ids, are = ("it", "its id", "is") if len(group) == 1 else ("them", "these ids", "are")
        findings.append(Finding("family", f"{_marker_names(group)} {are} in view, and {map_name} lists {ids} as "
                                f"{written}: the family written for {it} is wrong — set 'family: {fam}' for {it} "
                                f"(or print {written} tags)", tuple(group)))
    unmapped = [k for k in unmapped if not any(k in group for group in relabel.values())]
    if unmapped and mapped_here:
        findings.append(Finding("unmapped", f"{_marker_names(unmapped)} {'is' if len(unmapped) == 1 else 'are'} in "
                                f"view but not in {map_name}: add {'it' if len(unmapped) == 1 else 'them'} (indoorpose "
                                "survey, or measure by hand) to use more of the photo", tuple(unmapped)))
    seen = [d for d in mapped_here if not is_coded(d.family)]
    placeholders = [d for d in seen if _placeholder(site.marker(d.family, d.id))]
    if placeholders and len(seen) > len(placeholders) and not result.ok:
        rest = [d for d in seen if not _placeholder(site.marker(d.family, d.id))]
        if _fit(site, camera, rest).sigma0 < GOOD_SIGMA0_PX:
            keys = tuple((d.family, d.id) for d in placeholders)
            findings.append(Finding("placeholder", f"the photo locates without {_marker_names(keys)} at the "
                                    "placeholder: measure their centres", keys))
    if len(seen) >= 2 and not placeholders and not (findings and findings[0].kind == "image-size"):
        findings += _what_ifs(site, camera, seen, result, map_name)
    if result.ok and not any(f.kind == "family" for f in findings):
        findings += _not_seen(site, camera, result, w, h, map_name)
    if result.ok and not any(f.problem for f in findings):
        s0 = result.resection.sigma0 if result.resection is not None else math.nan
        findings.append(Finding("ok", f"{name} locates with {sum(m.used for m in result.markers)} markers, sigma0 "
                                f"{s0:.2f} px: nothing looks wrong"))
    return PhotoCheck(name, (w, h), found, mapped, result, findings, others)


def _inside(p: NDArray, quad: NDArray) -> bool:
    import cv2

    return cv2.pointPolygonTest(np.asarray(quad, np.float32), (float(p[0]), float(p[1])), False) >= 0


def _what_ifs(site: SiteMap, camera: Camera, seen: list[Detection], result: LocateResult,
              map_name: str) -> list[Finding]:
    """Fixes that make the markers agree: one size factor for all the square markers, or one marker that the
    others reject flipped or turned (each what-if a Tukey resection, so that a marker moved since the survey does
    not hide the fix of another); a marker no fix brings back is named as moved."""
    base = _fit(site, camera, seen)
    keys = [(d.family, int(d.id)) for d in seen]
    out: list[Finding] = []
    if not (base.sigma0 < GOOD_SIGMA0_PX and sum(base.accepts(k) for k in keys) >= 0.75 * len(keys)):
        s, fit = _best_scale(site, camera, seen)
        if fit.sigma0 < GOOD_SIGMA0_PX and fit.sigma0 * BETTER_BY < base.sigma0 and abs(s - 1) > 0.03:
            sizes = sorted({m.size for m in site if not is_coded(m.family)})
            now = ", ".join(f"{v:g} m" for v in sizes)
            new = ", ".join(f"{v * s:.3f} m" for v in sizes)
            return [Finding("size", f"the tags in the photo are {s:.3f} times the size {map_name} gives ({now}): "
                            f"they fit at {new} (sigma0 {fit.sigma0:.2f} px instead of {base.sigma0:.2f} px) — "
                            f"measure a printed tag's black square and write that size in {map_name}, or print "
                            f"them at {now}", tuple(keys))]
    if len(seen) < 3:
        return out
    # the markers the others reject (all of them when no consensus was found)
    suspects = [k for k in keys if not base.accepts(k)] if math.isfinite(base.sigma0) else keys
    moved = []
    for key in suspects:
        m = site.marker(*key)
        for label, changed in (("flipped", _flipped(m)), ("turned", _turned(m, 1)), ("turned", _turned(m, 2)),
                               ("turned", _turned(m, 3))):
            fit = _fit(_with(site, {m.key: changed}), camera, seen)
            if fit.sigma0 < GOOD_SIGMA0_PX and fit.accepts(key):
                before = (f"as mapped the others reject it; {label} it fits them, sigma0 {fit.sigma0:.2f} px"
                          if math.isfinite(base.sigma0) and base.sigma0 < GOOD_SIGMA0_PX else
                          f"sigma0 {fit.sigma0:.2f} px {label}, {base.sigma0:.2f} px as mapped")
                if label == "flipped":
                    text = (f"{m.family} {m.id}'s normal in {map_name} points into its wall: flip it to "
                            f"{_vec(-m.normal)} ({before})")
                else:
                    text = (f"{m.family} {m.id} is turned on its wall against {map_name}: its up is "
                            f"{_vec(changed.up)} in the photo, not {_vec(m.up)} ({before}) — fix 'up' in the map, "
                            "or turn the printed tag")
                out.append(Finding("normal" if label == "flipped" else "turned", text, (m.key,)))
                break
        else:
            if math.isfinite(base.sigma0) and base.sigma0 < GOOD_SIGMA0_PX:
                moved.append(key)
    if moved:
        out.append(Finding("moved", f"{_marker_names(moved)} {'disagrees' if len(moved) == 1 else 'disagree'} with "
                           f"the other markers (rejected; sigma0 {base.sigma0:.2f} px without): moved since the "
                           f"survey, or measured wrong — re-measure, or let `indoorpose map check` find where it is "
                           "now", tuple(moved)))
    if not out and not result.ok:
        out.append(Finding("weak", f"the markers disagree (sigma0 {base.sigma0:.2f} px) and no single fix explains "
                           "it: check the markers' centres against a tape measure, and the camera file"))
    return out


def _vec(v) -> str:
    return "[" + ", ".join(f"{x:.3g}" if abs(x) > 1e-9 else "0" for x in np.asarray(v, float)) + "]"


def _not_seen(site: SiteMap, camera: Camera, result: LocateResult, w: int, h: int, map_name: str) -> list[Finding]:
    """Map markers the pose puts well inside the photo, facing the camera and at least 20 px wide, that were not
    detected."""
    R, C = result.R_world_to_cam, result.camera_center
    found = {(d.family, d.id) for d in result.detections}
    missing = []
    for m in site:
        if m.key in found or is_coded(m.family) or float(np.dot(m.normal, C - m.center)) <= 0:
            continue
        uv = camera.project(m.corners, R, C)
        if not np.all(np.isfinite(uv)):
            continue
        inside = np.all((uv[:, 0] > 0.05 * w) & (uv[:, 0] < 0.95 * w) & (uv[:, 1] > 0.05 * h) & (uv[:, 1] < 0.95 * h))
        if inside and float(np.min(np.linalg.norm(uv - np.roll(uv, 1, axis=0), axis=1))) >= 20:
            missing.append(m.key)
    if not missing:
        return []
    return [Finding("not-seen", f"{_marker_names(missing)} should be in view by the pose found but "
                    f"{'was' if len(missing) == 1 else 'were'} not detected: covered, in glare, or another id in "
                    f"{map_name} than on the wall", tuple(missing))]
