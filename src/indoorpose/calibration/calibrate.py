"""Intrinsic calibration from pattern views (OpenCV's Zhang calibration), with per-view errors,
outlier views rejected by name, and the convergence of the intrinsics with the number of views
(seed 002 [LCAV2017] sections 5.1 and 7.1).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Literal, Sequence

import cv2
import numpy as np
from numpy.typing import NDArray
from threadpoolctl import threadpool_limits

from indoorpose.camera import Camera

__all__ = ["CalibrationConfig", "PatternView", "ViewReport", "CalibrationResult", "calibrate_views",
           "ConvergenceResult", "calibration_convergence", "MODEL_PARAMETERS"]

#: distortion coefficients estimated by each model, in OpenCV's order
MODEL_PARAMETERS = {"k1k2": ("k1", "k2", "p1", "p2"), "plumb_bob": ("k1", "k2", "p1", "p2", "k3"),
                    "rational": ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")}


@dataclass(frozen=True)
class CalibrationConfig:
    """How to calibrate.

    Parameters
    ----------
    model : {"plumb_bob", "k1k2", "rational"}
        Distortion model: k1 k2 p1 p2 k3 (OpenCV's default, ROS's plumb_bob), k1 k2 p1 p2 (k3 fixed at
        0, for narrow lenses), or the 8-coefficient rational model.
    fix_aspect_ratio, fix_principal_point, zero_tangential : bool
        OpenCV's CALIB_FIX_ASPECT_RATIO, CALIB_FIX_PRINCIPAL_POINT, CALIB_ZERO_TANGENT_DIST.
    min_views : int
        Fewest usable views to calibrate at all (OpenCV needs 3; seed 002 says at least 10).
    outlier_factor : float
        A view is rejected when its RMS reprojection error exceeds ``outlier_factor`` x the median
        view RMS and ``outlier_floor_px``; calibration is repeated without it.
    outlier_floor_px : float
        Views under this RMS (pixels) are never rejected.
    max_rounds : int
        Rejection rounds at most.
    duplicate_px : float
        A view whose points are all within this RMS (pixels) of an earlier view's is a near-duplicate and not used.
    min_tilt_deg : float
        The largest angle between two views' pattern normals must reach this (degrees), else the focal length
        is not determined and the calibration is refused.
    """

    model: Literal["plumb_bob", "k1k2", "rational"] = "plumb_bob"
    fix_aspect_ratio: bool = False
    fix_principal_point: bool = False
    zero_tangential: bool = False
    min_views: int = 6
    outlier_factor: float = 3.0
    outlier_floor_px: float = 0.5
    max_rounds: int = 3
    duplicate_px: float = 0.5
    min_tilt_deg: float = 5.0

    def __post_init__(self) -> None:
        if self.model not in MODEL_PARAMETERS:
            raise ValueError(f"model must be one of {', '.join(MODEL_PARAMETERS)}, got {self.model!r}")
        if self.min_views < 3:
            raise ValueError(f"min_views must be at least 3, got {self.min_views}")
        if not self.outlier_factor > 1:
            raise ValueError(f"outlier_factor must be above 1, got {self.outlier_factor}")

    def flags(self) -> int:
        """OpenCV calibration flags for this configuration."""
        f = 0
        if self.model == "k1k2":
            f |= cv2.CALIB_FIX_K3
        if self.model == "rational":
            f |= cv2.CALIB_RATIONAL_MODEL
        if self.fix_aspect_ratio:
            f |= cv2.CALIB_FIX_ASPECT_RATIO
        if self.fix_principal_point:
            f |= cv2.CALIB_FIX_PRINCIPAL_POINT
        if self.zero_tangential:
            f |= cv2.CALIB_ZERO_TANGENT_DIST
        return f


@dataclass(frozen=True)
class PatternView:
    """One image's pattern points.

    Parameters
    ----------
    name : str
        The image (file name), used in reports.
    image_points : ndarray, shape (N, 2)
        Pixels.
    object_points : ndarray, shape (N, 3)
        Board metres (z = 0).
    """

    name: str
    image_points: NDArray[np.float64]
    object_points: NDArray[np.float64]


@dataclass(frozen=True)
class ViewReport:
    """Per-view outcome: RMS reprojection error (px) and whether the view was used."""

    name: str
    n_points: int
    rms_px: float
    used: bool
    reason: str = ""


@dataclass
class CalibrationResult:
    """A calibration.

    Attributes
    ----------
    camera : Camera
    rms_px : float
        RMS reprojection error over all points of the used views, pixels.
    views : list of ViewReport
        Every view given, in order.
    std : dict
        One-sigma uncertainty of each estimated intrinsic (``fx, fy, cx, cy, k1, ...``), from
        ``cv2.calibrateCameraExtended``.
    rvecs, tvecs : list of ndarray, shape (3,)
        Board poses of the used views (board -> camera, Rodrigues, metres).
    """

    camera: Camera
    rms_px: float
    views: list[ViewReport]
    std: dict[str, float]
    rvecs: list[NDArray[np.float64]] = field(default_factory=list)
    tvecs: list[NDArray[np.float64]] = field(default_factory=list)

    @property
    def used(self) -> list[str]:
        """Names of the views the calibration uses."""
        return [v.name for v in self.views if v.used]

    @property
    def rejected(self) -> list[ViewReport]:
        """Views rejected as outliers (with their RMS and the reason)."""
        return [v for v in self.views if not v.used]

    def to_dict(self) -> dict:
        """A JSON-ready report."""
        return {"camera": self.camera.to_dict(), "rms_px": self.rms_px, "std": self.std,
                "views": [{"name": v.name, "n_points": v.n_points, "rms_px": v.rms_px, "used": v.used,
                           "reason": v.reason} for v in self.views]}


def _check_view(v: PatternView) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    img = np.asarray(v.image_points, float).reshape(-1, 2)
    obj = np.asarray(v.object_points, float).reshape(-1, 3)
    if len(img) != len(obj):
        raise ValueError(f"{v.name}: {len(img)} image points but {len(obj)} object points")
    if len(img) < 4:
        raise ValueError(f"{v.name}: {len(img)} points (need at least 4)")
    if not (np.all(np.isfinite(img)) and np.all(np.isfinite(obj))):
        raise ValueError(f"{v.name}: non-finite point coordinates")
    return obj.astype(np.float32), img.astype(np.float32)


def _run(obj, img, image_size, config: CalibrationConfig):
    flags = config.flags()
    K0 = None
    if config.fix_aspect_ratio or config.fix_principal_point:
        W, H = image_size
        K0 = np.array([[max(W, H), 0, (W - 1) / 2], [0, max(W, H), (H - 1) / 2], [0, 0, 1]], float)
        flags |= cv2.CALIB_USE_INTRINSIC_GUESS
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)
    # OpenCV's LAPACK (its own OpenBLAS) on one thread: with more, the standard deviations' sums run in another
    # order, and their last digits would depend on the machine's cores and on where the calibration runs
    with threadpool_limits(1, user_api="blas"):
        # OpenCV takes None for the outputs it is not given a guess of; its stubs want arrays
        out = cv2.calibrateCameraExtended(obj, img, image_size, K0, None,  # type: ignore[call-overload]
                                          flags=flags, criteria=crit)
    rms, K, d, rvecs, tvecs, std_in, _, per_view = out
    return rms, K, d.ravel(), rvecs, tvecs, std_in.ravel(), per_view.ravel()


def _distinct_views(views: list[PatternView], data: list, config: CalibrationConfig):
    """Which views are used, and why not: a view whose points lie where another view's are (the same photo twice, a
    camera that did not move) adds no information but would shrink the reported uncertainties as if it did."""
    used = np.ones(len(views), bool)
    reasons = [""] * len(views)
    for i in range(len(views)):
        for j in range(i):
            if used[j] and len(data[i][1]) == len(data[j][1]) and np.array_equal(data[i][0], data[j][0]):
                rms_diff = float(np.sqrt(np.mean(np.sum((data[i][1] - data[j][1]) ** 2, axis=1))))
                if rms_diff < config.duplicate_px:
                    used[i] = False
                    reasons[i] = (f"near-duplicate of {views[j].name} (points {rms_diff:.2f} px apart, under "
                                  f"{config.duplicate_px:g} px): the same view adds no information")
                    break
    return used, reasons


def _check_tilts(rvecs, config: CalibrationConfig) -> None:
    """Refuse views that hardly differ in tilt: the focal length is determined by views of the pattern at
    different tilts."""
    normals = [cv2.Rodrigues(np.asarray(r, float))[0][:, 2] for r in rvecs]
    spread = max((float(np.degrees(np.arccos(np.clip(abs(a @ b), -1, 1)))) for a in normals for b in normals),
                 default=0.0)
    if spread < config.min_tilt_deg:
        raise ValueError(f"the {len(normals)} views differ in tilt by {spread:.1f} deg at most (under "
                         f"{config.min_tilt_deg:g} deg): the focal length cannot be told from the distance - tilt "
                         "the pattern by 20-45 deg in different directions between the photos")


def _view_rms(obj, img, K, d) -> float:
    """A view's RMS reprojection error (px) under the calibration ``K, d`` (NaN when its pose cannot be found)."""
    ok, rv, tv = cv2.solvePnP(obj, img, K, d)
    if not ok:
        return float("nan")
    proj, _ = cv2.projectPoints(obj, rv, tv, K, d)
    return float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))


def calibrate_views(views: Sequence[PatternView], image_size: tuple[int, int],
                    config: CalibrationConfig | None = None) -> CalibrationResult:
    """Calibrate a camera from pattern views, rejecting outlier views.

    Parameters
    ----------
    views : sequence of PatternView
        One per image in which the pattern was found.
    image_size : (int, int)
        ``(width, height)`` in pixels.
    config : CalibrationConfig, optional

    Returns
    -------
    CalibrationResult

    Raises
    ------
    ValueError
        Fewer than ``config.min_views`` views (the message says how many there are), or a view with
        mismatched or too few points (named).
    """
    config = config or CalibrationConfig()
    views = list(views)
    if len(views) < config.min_views:
        raise ValueError(f"{len(views)} usable image(s) with the pattern found; calibration needs at least "
                         f"{config.min_views} (seed 002 recommends 10 or more, from varied angles)")
    data = [_check_view(v) for v in views]
    used, reasons = _distinct_views(views, data, config)
    if used.sum() < config.min_views:
        raise ValueError(f"{int(used.sum())} distinct view(s) among {len(views)} images with the pattern found "
                         f"({len(views) - int(used.sum())} near-duplicates); calibration needs at least "
                         f"{config.min_views} from varied angles - move the pattern between the photos")
    rms_view = np.full(len(views), np.nan)
    distinct = used.copy()
    for _ in range(config.max_rounds + 1):
        idx = np.flatnonzero(used)
        rms, K, d, rvecs, tvecs, std_in, per_view = _run([data[i][0] for i in idx], [data[i][1] for i in idx],
                                                         image_size, config)
        rms_view[idx] = per_view
        limit = max(config.outlier_factor * float(np.median(per_view)), config.outlier_floor_px)
        bad = idx[per_view > limit]
        if len(bad) == 0 or used.sum() - len(bad) < config.min_views:
            break
        for i in bad:
            used[i] = False
            reasons[i] = (f"outlier: RMS {rms_view[i]:.2f} px > {limit:.2f} px "
                          f"({config.outlier_factor:g} x the median view)")
    _check_tilts(rvecs, config)
    # the rejected views' errors under the final calibration
    for i in np.flatnonzero(~used & distinct):
        again = _view_rms(*data[i], K, d)
        if np.isfinite(again):  # else its RMS when it was last used stays
            rms_view[i] = again
    names = MODEL_PARAMETERS[config.model]
    dist = tuple(float(x) for x in d[:len(names)])
    camera = Camera(K[0, 0], K[1, 1], K[0, 2], K[1, 2], dist, image_size[0], image_size[1])
    try:  # a model fitted where the views were, folding over beyond them: it would be refused when read back
        camera.check_distortion()
    except ValueError as exc:
        raise ValueError(f"the calibration's distortion cannot be used: {exc}; take views with the pattern near the "
                         "image corners, or choose a simpler --model") from None
    labels = ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"]
    std = {labels[i]: float(std_in[i]) for i in range(4)}
    std.update({n: float(std_in[4 + labels[4:].index(n)]) for n in names})
    reports = [ViewReport(v.name, len(data[i][1]), float(rms_view[i]), bool(used[i]), reasons[i])
               for i, v in enumerate(views)]
    return CalibrationResult(camera, float(rms), reports, std,
                             [np.asarray(r, float).ravel() for r in rvecs],
                             [np.asarray(t, float).ravel() for t in tvecs])


@dataclass(frozen=True)
class ConvergenceResult:
    """Intrinsics against the number of views used (the first n, in the given order).

    Attributes
    ----------
    counts : ndarray, shape (M,)
    fx, fy, cx, cy : ndarray, shape (M,)
        Pixels.
    std : ndarray, shape (M, 4)
        One-sigma uncertainties of fx, fy, cx, cy, pixels.
    stable_from : int or None
        Smallest n from which fx and fy stay within ``tolerance`` of the value with all views.
    tolerance : float
        Relative (0.005 = 0.5 %).
    """

    counts: NDArray[np.int64]
    fx: NDArray[np.float64]
    fy: NDArray[np.float64]
    cx: NDArray[np.float64]
    cy: NDArray[np.float64]
    std: NDArray[np.float64]
    stable_from: int | None
    tolerance: float

    def to_dict(self) -> dict:
        """A JSON-ready record."""
        return {"counts": self.counts.tolist(), "fx": self.fx.tolist(), "fy": self.fy.tolist(),
                "cx": self.cx.tolist(), "cy": self.cy.tolist(), "std": self.std.tolist(),
                "stable_from": self.stable_from, "tolerance": self.tolerance}


def _intrinsics_of(obj, img, image_size, config: CalibrationConfig) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(fx, fy, cx, cy)`` [px] and their standard deviations from one calibration of these views."""
    _, K, _, _, _, s, _ = _run(obj, img, image_size, config)
    return np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2]]), s[:4]


def calibration_convergence(views: Sequence[PatternView], image_size: tuple[int, int],
                            config: CalibrationConfig | None = None, counts: Sequence[int] | None = None,
                            tolerance: float = 0.005, progress: Callable[[], None] | None = None,
                            map_tasks: Callable[[Callable, list[tuple]], list] | None = None) -> ConvergenceResult:
    """Calibrate with the first n views for each n (seed 002 Fig. 10-12), without outlier rejection.

    Parameters
    ----------
    views : sequence of PatternView
        In capture order (pass only the views the full calibration kept).
    image_size : (int, int)
    config : CalibrationConfig, optional
    counts : sequence of int, optional
        The n to try (default: every n from ``config.min_views`` to all views).
    tolerance : float
        Relative band around the all-views focal lengths that defines ``stable_from``.
    progress : callable, optional
        Called with no argument after each calibration (one per count, and one with all views), when
        ``map_tasks`` is not given.
    map_tasks : callable, optional
        ``map_tasks(fn, tasks) -> [fn(*t) for t in tasks]`` in order, anywhere (an experiment passes one that sends
        the calibrations to workers); they are independent, so the result does not depend on where they run.
    """
    config = config or CalibrationConfig()
    data = [_check_view(v) for v in views]
    if len(data) < config.min_views:
        raise ValueError(f"{len(data)} views; the convergence needs at least {config.min_views}")
    ns = np.array(sorted(set(int(n) for n in (counts or range(config.min_views, len(data) + 1)))))
    if ns.min() < 3 or ns.max() > len(data):
        raise ValueError(f"counts must lie in [3, {len(data)}]")
    tasks = [([o for o, _ in data[:n]], [i for _, i in data[:n]], image_size, config) for n in (*ns, len(data))]
    if map_tasks is None:
        done = []
        for t in tasks:
            done.append(_intrinsics_of(*t))
            if progress is not None:
                progress()
    else:
        done = map_tasks(_intrinsics_of, tasks)
    v = np.array([d[0] for d in done[:-1]])
    stds = [d[1] for d in done[:-1]]
    fx_all, fy_all = done[-1][0][:2]
    ok = (np.abs(v[:, 0] / fx_all - 1) <= tolerance) & (np.abs(v[:, 1] / fy_all - 1) <= tolerance)
    stable = None
    for k in range(len(ns)):
        if ok[k:].all():
            stable = int(ns[k])
            break
    return ConvergenceResult(ns, v[:, 0], v[:, 1], v[:, 2], v[:, 3], np.array(stds), stable, tolerance)
