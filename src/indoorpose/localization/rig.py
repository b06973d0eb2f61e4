"""Multi-camera rigs (seed 002 [LCAV2017] section 7.4: three cameras on the robot) and their localization.

A rig is a set of calibrated cameras with fixed extrinsics in a rig frame (x forward, y left, z
up, metres; the origin is the point to be localized, e.g. the rig centre). Rig file (YAML)::

    name: seed 002 three-camera rig
    cameras:
      - name: cam139
        camera: cam139.yaml          # a camera file (relative to the rig file) or an inline mapping
        position: [0.04, 0.0, 0.0]   # camera centre in the rig frame, metres
        yaw_deg: 0.0                 # viewing direction: yaw about z from x, pitch up, roll about the axis
        pitch_deg: 0.0
        roll_deg: 0.0
        # or instead of yaw/pitch/roll: R_rig_to_cam: [[...], [...], [...]] (OpenCV camera axes)

Localization methods (:class:`RigLocalizer`):

* ``resection``: one joint resection of all cameras' marker corners with the rig constraint
  (:func:`indoorpose.solvers.rig_resection.resect_rig_normalized`);
* ``average``: each camera resected on its own, its rig-centre estimate formed with its own
  orientation, and the estimates averaged (the seed averages the cameras' positions);
* ``ls`` / ``srls`` / ``mds``: all cameras' marker positions carried into the rig frame by the
  extrinsics; LS fits them, SRLS and MDS use their distances from the rig origin. With
  ``range_model="seed"`` the distances are instead each camera's distance plus the lens-to-centre
  offset (0.04 m in the seed).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from indoorpose._io.images import MAX_PIXELS, read_image
from indoorpose.camera_rig import CameraRig, R_rig_to_cam_from_angles, RigCamera
from indoorpose.localization.tag_ranging import (
    DEFAULT_RANGE_NOISE,
    RangeNoiseModel,
    RangingLocate,
    locate_from_tags,
    tag_poses_in_camera,
)
from indoorpose.markers.detector import Detection, DetectorConfig, MarkerDetector
from indoorpose.markers.families import is_coded
from indoorpose.sitemap import SiteMap
from indoorpose.solvers.resection import ResectionConfig, resect
from indoorpose.solvers.result import CovarianceResult, json_number, pose_record
from indoorpose.solvers.rig_resection import RigResection, RigView, resect_rig_normalized
from indoorpose.vocabulary import DISTANCE_METHODS, RIG_METHODS, RigMethod, one_of

# the rig model lives in indoorpose.camera_rig; named here too for the library's users
__all__ = [
    "RigCamera", "CameraRig", "RigLocateConfig", "RigLocateResult", "RigLocalizer", "R_rig_to_cam_from_angles",
]


@dataclass(frozen=True)
class RigLocateConfig:
    """Settings of :class:`RigLocalizer`.

    Attributes
    ----------
    method : {"resection", "average", "ls", "srls", "mds", "mds-smacof"}
    observations : {"corners", "center"}
        For the resections: each marker's four corners, or its centre only (coded targets always give their
        centre).
    range_model : {"rig", "seed"}
        Ranging: distances from the rig origin through the extrinsics (``rig``), or each camera's
        distance plus ``range_offset_m`` (``seed``, section 7.4).
    range_offset_m : float
    ls_model : {"rigid", "affine12"}
    srls_weights : {"none", "model"}
    range_noise : RangeNoiseModel
        The range noise model behind ``srls_weights="model"``.
    known_height_m : float or None
        Rig-centre height when known (a rig on a ground robot): SRLS/MDS solve in 2D.
    resection : ResectionConfig
        Every field is used. The single-camera resections (``average``, and the start poses of ``resection``)
        run :func:`~indoorpose.solvers.resect` with it; the joint adjustment
        (:func:`~indoorpose.solvers.rig_resection.resect_rig_normalized`) takes its weighting, limits, tolerances,
        covariance model and weak-geometry ratio, and ``ambiguity_ratio`` judges the poses it reaches from the
        different cameras' starts.
    detector : DetectorConfig
        The marker detector of :meth:`RigLocalizer.locate_images`.
    """

    method: RigMethod = "resection"
    observations: Literal["corners", "center"] = "corners"
    range_model: Literal["rig", "seed"] = "rig"
    range_offset_m: float = 0.04
    ls_model: Literal["rigid", "affine12"] = "rigid"
    srls_weights: Literal["none", "model"] = "none"
    range_noise: RangeNoiseModel = DEFAULT_RANGE_NOISE
    known_height_m: float | None = None
    resection: ResectionConfig = field(default_factory=ResectionConfig)
    detector: DetectorConfig = field(default_factory=DetectorConfig)


@dataclass(kw_only=True)
class RigLocateResult(CovarianceResult):
    """Where the rig is (status, reason and warnings as every :class:`Result`).

    Attributes
    ----------
    method : str
    rig_center : ndarray, shape (3,)
    R_world_to_rig : ndarray, shape (3, 3)
        NaN for the ranging methods (a position only).
    covariance : ndarray, shape (3, 3)
        Position covariance, m^2 (NaN where not available).
    n_markers : list of int
        Mapped markers seen per camera.
    joint : RigResection or None
    ranging : RangingLocate or None
    unreadable : list of str
        The frame's images that could not be used (unreadable, or not the size their camera is calibrated for),
        each with why; the rig is located from the other cameras.
    """

    method: str = "resection"
    rig_center: NDArray[np.float64] = field(default_factory=lambda: np.full(3, np.nan))
    R_world_to_rig: NDArray[np.float64] = field(default_factory=lambda: np.full((3, 3), np.nan))
    covariance: NDArray[np.float64] = field(default_factory=lambda: np.full((3, 3), np.nan))
    n_markers: list = field(default_factory=list)
    joint: RigResection | None = None
    ranging: RangingLocate | None = None
    unreadable: list = field(default_factory=list)

    def pose_covariance(self) -> NDArray[np.float64]:
        """(6, 6) covariance of the rig's pose in ROS ``PoseWithCovariance`` order: position x, y, z (m), then the
        rotation about the map's x, y, z axes (rad); the orientation block is NaN without a joint resection.

        The joint resection perturbs ``R_world_to_rig <- exp([d]x) R_world_to_rig``, i.e. the rig-to-map rotation
        by ``exp(-[R_rig_to_world d]x)`` on the left: ``theta = -R_rig_to_world d``.
        """
        out = np.full((6, 6), np.nan)
        if not self.ok:
            return out
        if self.joint is None:
            out[:3, :3] = self.position_covariance
            return out
        T = np.eye(6)
        T[3:, 3:] = -self.joint.R_world_to_rig.T
        # C_ros = T C T^T, T = blockdiag(I, -R_rig_to_world)
        return T @ self.joint.covariance @ T.T

    def to_dict(self, image: str = "") -> dict:
        """The locate record of the rig (:data:`~indoorpose.solvers.result.RECORD_KEYS`): ``camera_center`` and
        ``R_world_to_cam`` are the rig frame's origin and world-to-rig rotation, ``n_points`` the mapped markers
        over all cameras, and ``n_markers`` (per camera) and ``unreadable`` are added; ``image`` names the
        frame."""
        common: dict[str, Any] = {"image": image, "status": self.status, "reason": self.reason, "method": self.method,
                  "warnings": list(self.warnings), "n_points": int(sum(self.n_markers)), "markers": []}
        rec = pose_record(common) if not self.ok else pose_record(
            common, center=self.rig_center, R_world_to_cam=self.R_world_to_rig,
            pose_covariance=self.pose_covariance(), heading_axis=0,
            sigma0_px=None if self.joint is None else json_number(self.joint.sigma0, 4),
            iterations=None if self.joint is None else self.joint.iterations)
        rec["n_markers"] = [int(n) for n in self.n_markers]
        rec["unreadable"] = list(self.unreadable)
        return rec


def _ambiguity(solutions: list[RigResection], ratio: float) -> list[str]:
    """A warning when the joint adjustment from another start reaches a pose elsewhere (over 1 mm away) that fits
    nearly as well: its sigma0^2 within ``ratio`` of the best's (``ResectionConfig.ambiguity_ratio``)."""
    best = solutions[0]
    for other in solutions[1:]:
        gap = float(np.linalg.norm(other.rig_center - best.rig_center))
        q = (other.sigma0 / best.sigma0) ** 2 if best.sigma0 > 0 else np.inf
        if gap > 1e-3 and q < ratio:
            return [f"pose ambiguity: the rig adjusted from another camera's start lies {gap:.3f} m away and fits "
                    f"nearly as well (sigma0^2 ratio {q:.2f} < {ratio:g}); add markers off the plane or nearer"]
    return []


class RigLocalizer:
    """Localizes a camera rig from one synchronized set of detections (one list per camera).

    Parameters
    ----------
    site : SiteMap
    rig : CameraRig
    config : RigLocateConfig
    """

    def __init__(self, site: SiteMap, rig: CameraRig, config: RigLocateConfig | None = None) -> None:
        self.site = site
        self.rig = rig
        self.config = config or RigLocateConfig()
        one_of(self.config.method, RIG_METHODS, "method")
        if self.config.observations not in ("corners", "center"):
            raise ValueError(f"observations must be 'corners' or 'center', got {self.config.observations!r}")
        self.detector = MarkerDetector(site.families, self.config.detector, coded_codes=site.coded_codes())

    def locate_images(self, images: Sequence, max_pixels: int = MAX_PIXELS) -> RigLocateResult:
        """Localize from one synchronized set of images, one per rig camera (in rig order).

        Parameters
        ----------
        images : sequence of path-like or ShippedFile
        max_pixels : int
            Larger images are refused unread.

        Returns
        -------
        RigLocateResult
            An image that cannot be read, or is not the size its camera is calibrated for, is listed in
            ``unreadable`` and the rig is located from the other cameras.
        """
        if len(images) != len(self.rig):
            raise ValueError(f"images: {len(images)} given for a rig of {len(self.rig)} cameras")
        detections: list[list[Detection]] = []
        unreadable: list[str] = []
        for path, cam in zip(images, self.rig):
            img, err = read_image(path, max_pixels=max_pixels)
            bad = err if img is None else cam.camera.size_mismatch(img, cam.name)
            if bad or img is None:
                unreadable.append(bad if img is None else f"{getattr(path, 'path', path)}: {bad}")
                detections.append([])
                continue
            detections.append(self.detector.detect(img))
        res = self.locate_detections(detections)
        res.unreadable = unreadable
        return res

    def _points(self, dets: list[Detection]):
        world, pix, seen = [], [], set()
        for d in dets:
            m = self.site.get(d.family, d.id)
            if m is None or m.key in seen:
                continue
            seen.add(m.key)
            if is_coded(d.family) or self.config.observations == "center":
                world.append(m.center[None])
                pix.append(d.center[None])
            else:
                world.append(m.corners)
                pix.append(d.corners)
        if not world:
            return np.zeros((0, 3)), np.zeros((0, 2)), 0
        return np.vstack(world), np.vstack(pix), len(seen)

    def locate_detections(self, detections: list[list[Detection]]) -> RigLocateResult:
        """Localize from per-camera detections (``detections[k]`` for ``rig.cameras[k]``).

        Returns
        -------
        RigLocateResult
            Failed with a reason (too few markers, degenerate geometry); never raises for bad geometry.
        """
        cfg = self.config
        if len(detections) != len(self.rig):
            raise ValueError(f"detections: {len(detections)} lists given for a rig of {len(self.rig)} cameras")
        pts = [self._points(d) for d in detections]
        counts = [p[2] for p in pts]
        if sum(counts) == 0:
            return RigLocateResult(status="failed", reason="no mapped markers seen by any camera", method=cfg.method,
                                   n_markers=counts)
        if cfg.method in ("resection", "average"):
            return self._resect(pts, counts, detections)
        return self._range(detections, counts)

    def _single(self, k: int, P, uv):
        cam = self.rig.cameras[k]
        res = resect(P, uv, cam.camera, config=self.config.resection)
        if not res.ok:
            return None, res
        R_w2r = cam.R_rig_to_cam.T @ res.R_world_to_cam
        C = res.camera_center - R_w2r.T @ cam.center_rig
        return (R_w2r, C), res

    def _resect(self, pts, counts, detections) -> RigLocateResult:
        cfg = self.config
        singles = []
        for k, (P, uv, _) in enumerate(pts):
            if len(P) >= 4:
                pose, res = self._single(k, P, uv)
                if pose is not None:
                    singles.append((k, pose, res))
        if cfg.method == "average":
            if not singles:
                return RigLocateResult(status="failed", reason="no camera could be resected on its own",
                                       method="average", n_markers=counts)
            C = np.mean([p[1] for _, p, _ in singles], axis=0)
            warn = [] if len(singles) == sum(c > 0 for c in counts) else [
                f"averaged {len(singles)} of {sum(c > 0 for c in counts)} cameras that saw markers"]
            cov = np.mean([r.position_covariance for _, _, r in singles], axis=0) / len(singles)
            return RigLocateResult(status="ok", method="average", rig_center=C, covariance=cov, n_markers=counts,
                                   warnings=warn)
        views = []
        for k, (P, uv, _) in enumerate(pts):
            if len(P) == 0:
                continue
            cam = self.rig.cameras[k]
            views.append(RigView(cam.R_rig_to_cam, cam.center_rig, cam.camera.fx, cam.camera.fy, P,
                                 cam.camera.undistort_points(uv, normalized=True)))
        starts = [p for _, p, _ in singles]
        if not starts:
            # no camera alone: start from the rigid fit of the markers' rig-frame positions
            rng = self._range_locate(detections, "ls")
            if rng is not None and rng.ok and np.all(np.isfinite(rng.R_world_to_cam)):
                starts.append((rng.R_world_to_cam, rng.camera_center))
        if not starts:
            return RigLocateResult(status="failed", reason="no start pose: no camera sees enough markers on its own",
                                   method="resection", n_markers=counts)
        sols = [resect_rig_normalized(views, R0, C0, cfg.resection) for R0, C0 in starts]
        good = sorted((s for s in sols if s.ok), key=lambda s: s.sigma0)
        if not good:
            return RigLocateResult(status="failed", reason=sols[-1].reason, method="resection", n_markers=counts)
        best = good[0]
        warn = list(best.warnings) + _ambiguity(good, cfg.resection.ambiguity_ratio)
        return RigLocateResult(status="ok", method="resection", rig_center=best.rig_center,
                               R_world_to_rig=best.R_world_to_rig, covariance=best.position_covariance,
                               n_markers=counts, joint=best, warnings=warn)

    def _range_locate(self, detections, method) -> RangingLocate | None:
        cfg = self.config
        tags, positions = [], []
        for cam, dets in zip(self.rig, detections):
            poses, _ = tag_poses_in_camera(dets, self.site, cam.camera)
            for t in poses:
                tags.append(t)
                if cfg.range_model == "seed":
                    d = t.distance_m + cfg.range_offset_m
                    positions.append(t.position_cam / max(t.distance_m, 1e-12) * d)
                else:
                    positions.append(cam.to_rig(t.position_cam[None])[0])
        if not tags:
            return None
        P = np.array(positions)
        focal = float(np.mean([c.camera.fx for c in self.rig]))
        return locate_from_tags(tags, method, ls_model=cfg.ls_model, weights=cfg.srls_weights, focal_px=focal,
                                noise=cfg.range_noise, positions=P,
                                known_height_m=cfg.known_height_m if method in DISTANCE_METHODS else None)

    def _range(self, detections, counts) -> RigLocateResult:
        cfg = self.config
        if cfg.method == "ls" and cfg.range_model == "seed":
            raise ValueError("range_model='seed' applies to srls/mds only (LS uses the rig-frame positions)")
        r = self._range_locate(detections, cfg.method)
        if r is None:
            return RigLocateResult(status="failed", reason="no marker pose from any camera", method=cfg.method,
                                   n_markers=counts)
        if not r.ok:
            return RigLocateResult(status="failed", reason=r.reason, method=cfg.method, n_markers=counts, ranging=r,
                                   warnings=r.warnings)
        R = r.R_world_to_cam if cfg.method == "ls" else np.full((3, 3), np.nan)
        return RigLocateResult(status="ok", method=cfg.method, rig_center=r.camera_center, R_world_to_rig=R,
                               covariance=r.covariance, n_markers=counts, ranging=r, warnings=r.warnings)

