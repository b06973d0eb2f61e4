"""Image in, pose out: detect the site's markers, match them to the map, resect the camera.

A marker detected but absent from the map is reported and not used. Each used marker gives
its four corners (default) or its centre (the seeds' choice) as observations.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, cast

import numpy as np
from numpy.typing import NDArray

from indoorpose._io.images import IMAGE_SUFFIXES, read_image
from indoorpose.camera import Camera
from indoorpose.geometry import pose_covariance_ros_from_pok
from indoorpose.localization.tag_ranging import RangingLocate, locate_from_tags, tag_poses_in_camera
from indoorpose.markers.detector import Detection, DetectorConfig, MarkerDetector
from indoorpose.markers.families import is_coded
from indoorpose.sitemap import SiteMap
from indoorpose.solvers.resection import Resection, ResectionConfig, resect
from indoorpose.solvers.result import Result, json_array, json_number, pose_record
from indoorpose.vocabulary import LOCATE_METHODS, LocateMethod, RangingMethod, one_of

__all__ = ["LocateConfig", "MarkerReport", "LocateResult", "Localizer", "read_image", "IMAGE_SUFFIXES"]



@dataclass(frozen=True)
class LocateConfig:
    """Settings of the localization pipeline.

    Attributes
    ----------
    observations : {"corners", "center"}
        Four corners per marker, or its centre only (intersection of the diagonals).
    detector : DetectorConfig
    resection : ResectionConfig
        The resection's settings, among them ``weighting`` (Tukey or unit) and ``tukey_c``; e.g.
        ``LocateConfig(resection=ResectionConfig(weighting="unit"))``.
    method : {"resection", "ls", "srls", "mds", "mds-smacof"}
        ``resection`` (collinearity equations, seed 000) or, from each marker's pose in the camera
        frame (seed 002): ``ls`` (3D-3D fit), ``srls``, ``mds`` (classical) or ``mds-smacof`` (classical
        refined by stress minimisation) (distances only).
    ls_model : {"rigid", "affine12"}
        For ``ls``: the rigid fit or the seed's 12-parameter LS.
    srls_weights : {"none", "model"}
        For ``srls``: unweighted (the seed) or inverse range variances from the default noise model.
    known_height_m : float or None
        For ``srls``/``mds``/``mds-smacof``: the camera height when known (solve in 2D).
    max_sigma0_px : float
        ``resection``: the largest a-posteriori sigma0 (pixels, one image coordinate) of a pose reported ok.
        Marker corners are found to a fraction of a pixel, so a larger sigma0 means the markers disagree (one
        moved, swapped or mis-measured in the map, a wrong size or camera). Such a pose is
        ``failed: markers disagree (ids ...)``; with Tukey weighting it is first retried without each marker in
        turn, and when leaving out one marker makes the rest agree, that marker is rejected (a warning names
        it) and the pose is ok. ``inf`` turns the check off (a method run as printed, for comparisons).
    """

    observations: Literal["corners", "center"] = "corners"
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    resection: ResectionConfig = field(default_factory=ResectionConfig)
    method: LocateMethod = "resection"
    ls_model: Literal["rigid", "affine12"] = "rigid"
    srls_weights: Literal["none", "model"] = "none"
    known_height_m: float | None = None
    max_sigma0_px: float = 3.0

    def __post_init__(self) -> None:
        if not self.max_sigma0_px > 0:
            raise ValueError(f"LocateConfig.max_sigma0_px must be a positive number of pixels (inf: no check), got "
                             f"{self.max_sigma0_px!r}")


@dataclass
class MarkerReport:
    """How one detected marker was used.

    Attributes
    ----------
    family, id
    used : bool
        False if the marker is not in the map.
    residual_px : float
        RMS residual length over its observations (NaN if unused or failed).
    weight : float
        Mean weight of its observations (0 for rejected, 1 for unit weight).
    note : str
    """

    family: str
    id: int
    used: bool
    residual_px: float = float("nan")
    weight: float = float("nan")
    note: str = ""

    def to_dict(self) -> dict:
        """JSON-ready dict."""
        return {
            "family": self.family, "id": int(self.id), "used": self.used,
            "residual_px": json_number(self.residual_px, 3), "weight": json_number(self.weight, 3), "note": self.note,
        }


@dataclass(kw_only=True)
class LocateResult(Result):
    """Outcome of localizing one image (status, reason and warnings as every :class:`Result`; the warnings are
    the estimate's unless given).

    Attributes
    ----------
    image : str
        File name or label.
    resection : Resection or None
    detections : list of Detection
    markers : list of MarkerReport
    n_points : int
        Observations given to the resection (markers for the ranging methods).
    ranging : RangingLocate or None
        The result of ``method`` ``ls``/``srls``/``mds``.
    method : str
    observation_labels : list of (family, id, point)
        Which marker and point (``TL``, ``TR``, ``BR``, ``BL`` or ``center``) each resection
        observation is, in the order of ``resection.residuals``.
    """

    image: str
    resection: Resection | None = None
    detections: list[Detection] = field(default_factory=list)
    markers: list[MarkerReport] = field(default_factory=list)
    n_points: int = 0
    ranging: RangingLocate | None = None
    method: str = "resection"
    observation_labels: list[tuple[str, int, str]] = field(default_factory=list)

    def __post_init__(self) -> None:
        super().__post_init__()
        estimate = self.ranging if self.ranging is not None else self.resection
        if not self.warnings and estimate is not None:
            self.warnings = list(estimate.warnings)

    @property
    def camera_center(self) -> NDArray[np.float64]:
        """Camera centre, world metres, shape (3,) (NaN when failed)."""
        if self.ok and self.ranging is not None:
            return self.ranging.camera_center
        return self.resection.camera_center if self.ok and self.resection else np.full(3, np.nan)

    @property
    def position_covariance(self) -> NDArray[np.float64]:
        """Covariance of the camera centre, m^2, shape (3, 3) (NaN when failed or unknown)."""
        if self.ok and self.ranging is not None:
            return np.asarray(self.ranging.covariance, float)[:3, :3]
        return self.resection.position_covariance if self.ok and self.resection else np.full((3, 3), np.nan)

    @property
    def R_world_to_cam(self) -> NDArray[np.float64]:
        """(3, 3) world-to-camera rotation, OpenCV camera frame (NaN when failed or unknown)."""
        if self.ok and self.ranging is not None:
            return self.ranging.R_world_to_cam
        if self.ok and self.resection is not None:
            return self.resection.R_world_to_cam
        return np.full((3, 3), np.nan)

    def pose_covariance(self) -> NDArray[np.float64]:
        """(6, 6) covariance of the camera's pose in the world, in ROS ``PoseWithCovariance`` order.

        Position x, y, z (m) then the rotation about the world's fixed x, y, z axes (rad), i.e. a small
        rotation vector applied on the left of the camera-to-world rotation. The resection's (phi, omega, kappa)
        block is carried over by :func:`~indoorpose.geometry.pose_covariance_ros_from_pok`; the ranging methods
        estimate no orientation covariance, so that block is NaN (as everything is when the frame failed).
        """
        out = np.full((6, 6), np.nan)
        if self.ok and self.ranging is not None:
            out[:3, :3] = self.position_covariance
        elif self.ok and self.resection is not None:
            out = pose_covariance_ros_from_pok(self.resection.covariance, self.resection.angles_phi_omega_kappa)
        return out

    def to_dict(self) -> dict:
        """The locate record (``indoorpose locate --format json``): every key of
        :data:`~indoorpose.solvers.result.RECORD_KEYS`, null where the method estimates nothing of the kind."""
        common: dict[str, Any] = {"image": self.image, "status": self.status, "reason": self.reason,
                                  "method": self.method, "warnings": list(self.warnings), "n_points": self.n_points,
                                  "markers": [m.to_dict() for m in self.markers]}
        r, g = self.resection, self.ranging
        if not self.ok or (g is None and r is None):
            return pose_record(common)
        pose: dict[str, Any] = {"center": self.camera_center, "R_world_to_cam": self.R_world_to_cam,
                                "pose_covariance": self.pose_covariance()}
        if g is not None:
            return pose_record(common, **pose, candidates=json_array(g.candidates, 6))
        if r is None:
            return pose_record(common)
        observations = [{"family": f, "id": int(i), "point": pt, "residual_px": json_array(res_uv, 4),
                         "weight": json_number(w, 4)}
                        for (f, i, pt), res_uv, w in zip(self.observation_labels, r.residuals, r.weights)]
        return pose_record(common, **pose, covariance=json_array(r.covariance, 12),
                           angles_phi_omega_kappa=json_array(r.angles_phi_omega_kappa, 9),
                           sigma0_px=json_number(r.sigma0, 4), iterations=r.iterations, weighting=r.weighting,
                           observations=observations)


class Localizer:
    """Localizes images of one site with one camera.

    Parameters
    ----------
    site : SiteMap
    camera : Camera
    config : LocateConfig
    """

    def __init__(self, site: SiteMap, camera: Camera, config: LocateConfig | None = None) -> None:
        self.site = site
        self.camera = camera
        self.config = config or LocateConfig()
        if self.config.observations not in ("corners", "center"):
            raise ValueError(f"observations must be 'corners' or 'center', got {self.config.observations!r}")
        one_of(self.config.method, LOCATE_METHODS, "method")
        self.detector = MarkerDetector(site.families, self.config.detector, coded_codes=site.coded_codes())

    def warm_up(self) -> None:
        """Run the detector and the corner refinement on a blank frame and the solver on the map's first marker seen
        from 1.5 m, so that the first real frame does not pay for first use (compiled kernels loaded, detector
        tables built): a live camera or a ``--realtime`` replay would otherwise drop the frames that arrive
        meanwhile (Numba's start alone is 20 frames at 30 fps). The results are discarded.

        The solver sees the map's first square marker (a coded target alone gives one point); a map of coded
        targets only warms it on a synthetic view of 8 points."""
        w, h = self.camera.image_size or (int(2 * self.camera.cx + 1), int(2 * self.camera.cy + 1))
        self.detector.warm_up(w, h)
        m = next((m for m in self.site if not is_coded(m.family)), None)
        if m is None:
            if len(self.site):
                self._warm_up_solver()
            return
        n = np.asarray(m.normal, float) / np.linalg.norm(m.normal)
        up = np.asarray(m.up, float)
        z = -n  # the camera looks at the marker
        x = np.cross(-up, z)
        if np.linalg.norm(x) < 1e-9:
            return
        x /= np.linalg.norm(x)
        R = np.vstack([x, np.cross(z, x), z])  # world -> camera: rows are the camera axes in the world
        S = np.asarray(m.center, float) + 1.5 * n
        px = self.camera.project(m.corners, R, S)
        if np.all(np.isfinite(px)):
            det = Detection(m.family, m.id, px, px.mean(axis=0), "warm-up")
            self.locate_detections([det], "warm-up")

    def _warm_up_solver(self) -> None:
        """Resect a synthetic view: the 8 corners of a 1 m cube 3 m ahead of a camera at the origin."""
        cube = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (2.5, 3.5)])
        px = self.camera.project(cube, np.eye(3), np.zeros(3))
        if np.all(np.isfinite(px)):
            resect(cube, px, self.camera, config=self.config.resection)

    def locate(self, image: NDArray, name: str = "image") -> LocateResult:
        """Localize one image.

        Parameters
        ----------
        image : ndarray, shape (H, W) or (H, W, 3)
        name : str
            Label carried into the result.

        Returns
        -------
        LocateResult
        """
        bad = self.size_mismatch(image)
        if bad:
            return LocateResult(image=name, status="failed", reason=bad)
        detections = self.detector.detect(image)
        return self.locate_detections(detections, name)

    def size_mismatch(self, image: NDArray) -> str:
        """Why ``image`` does not fit the camera's calibrated size ("" when it does or the size is unknown)."""
        return self.camera.size_mismatch(image)

    def locate_detections(self, detections: list[Detection], name: str = "image",
                          initial_pose: tuple[NDArray, NDArray] | None = None) -> LocateResult:
        """Resect from detections already made (same rules as :meth:`locate`).

        Parameters
        ----------
        detections : list of Detection
        name : str
        initial_pose : (R_world_to_cam (3, 3), camera_center (3,)), optional
            Start values of the resection (``method="resection"``; see :func:`resect`), e.g. the
            pose predicted by tracking. The ranging methods solve in closed form and need none.
        """
        cfg = self.config
        if cfg.method != "resection":
            return self._locate_ranging(detections, name)
        world, pixels, owner, labels = [], [], [], []
        reports: list[MarkerReport] = []
        seen: set[tuple[str, int]] = set()
        for det in detections:
            marker = self.site.get(det.family, det.id)
            key = (det.family, det.id)
            if marker is None:
                note = "unknown code: not in the site map" if is_coded(det.family) else "not in the site map"
                reports.append(MarkerReport(det.family, det.id, False, note=note))
                continue
            if key in seen:
                reports.append(MarkerReport(det.family, det.id, False, note="detected twice; second ignored"))
                continue
            seen.add(key)
            idx = len(reports)
            reports.append(MarkerReport(det.family, det.id, True))
            if cfg.observations == "corners" and not is_coded(det.family):
                world.append(marker.corners)
                pixels.append(det.corners)
                owner += [idx] * 4
                labels += [(det.family, det.id, c) for c in ("TL", "TR", "BR", "BL")]
            else:
                world.append(marker.center[None])
                pixels.append(det.center[None])
                owner.append(idx)
                labels.append((det.family, det.id, "center"))
        n_used = len(seen)
        if not detections:
            return LocateResult(image=name, status="failed",
                                reason=f"no markers detected (searched: {', '.join(self.site.families)})",
                                detections=detections, markers=reports)
        if n_used == 0:
            return LocateResult(image=name, status="failed",
                                reason=f"{len(detections)} marker(s) detected, none in the site map",
                                detections=detections, markers=reports)
        P = np.vstack(world)
        uv = np.vstack(pixels)
        res = resect(P, uv, self.camera, config=cfg.resection, initial_pose=initial_pose)
        owner_arr = np.asarray(owner)
        if res.ok and not res.sigma0 <= cfg.max_sigma0_px:
            res = self._consensus(P, uv, owner_arr, res, reports)
        if res.ok:
            rn = np.linalg.norm(res.residuals, axis=1)
            for idx in set(owner):
                sel = owner_arr == idx
                reports[idx].residual_px = float(np.sqrt(np.mean(rn[sel] ** 2)))
                reports[idx].weight = float(np.mean(res.weights[sel]))
                if reports[idx].weight == 0.0:
                    reports[idx].note = "rejected (Tukey weight 0)"
        reason = res.reason
        if not res.ok and len(P) < 4:
            reason = f"{res.reason} ({n_used} mapped marker(s) seen; centre observations need 4 markers)"
        return LocateResult(image=name, status=res.status, reason=reason, resection=res, detections=detections,
                            markers=reports, n_points=len(P), observation_labels=labels)

    def _consensus(self, P: NDArray, uv: NDArray, owner: NDArray, res, reports: list[MarkerReport]):
        """The markers disagree (sigma0 over ``max_sigma0_px``): the pose without the one marker whose removal makes
        the others agree, or a failed result naming the markers that disagree most."""
        from dataclasses import replace

        cfg = self.config
        limit = cfg.max_sigma0_px
        idxs = sorted(set(owner.tolist()))
        best = None
        if len(idxs) >= 3 and cfg.resection.weighting == "tukey":  # two markers left still give a checked pose
            for idx in idxs:
                keep = owner != idx
                r = resect(P[keep], uv[keep], self.camera, config=cfg.resection)
                if r.ok and r.sigma0 <= limit and (best is None or r.sigma0 < best[1].sigma0):
                    best = (idx, r, keep)
        if best is not None:
            idx, r, keep = best
            # all markers again, started from the agreeing pose: the robust weights now reject what disagrees
            full = resect(P, uv, self.camera, config=cfg.resection, initial_pose=(r.R_world_to_cam, r.camera_center))
            if full.ok and full.sigma0 <= limit:
                r, keep = full, np.ones(len(P), bool)
            residuals = np.asarray(uv - self.camera.project(P, r.R_world_to_cam, r.camera_center), float)
            residuals[keep] = r.residuals
            weights = np.zeros(len(P))
            weights[keep] = r.weights
            cw = np.zeros((len(P), 2))
            cw[keep] = r.coordinate_weights
            rn = np.linalg.norm(residuals, axis=1)
            off = {i: float(np.sqrt(np.mean(rn[owner == i] ** 2))) for i in idxs}
            bad = [i for i in idxs if off[i] > limit and not np.any(weights[owner == i] > 0.5)]
            bad = bad or [idx]
            names = ", ".join(f"{reports[i].family} {reports[i].id} ({off[i]:.1f} px)" for i in bad)
            warning = (f"markers disagree: {names} off where the other {len(idxs) - len(bad)} markers put "
                       f"{'them' if len(bad) > 1 else 'it'} (RMS); rejected - moved or mis-measured in the map?")
            return replace(r, residuals=residuals, weights=weights, coordinate_weights=cw,
                           warnings=[*r.warnings, warning])
        rn = np.linalg.norm(res.residuals, axis=1)
        rms = {idx: float(np.sqrt(np.mean(rn[owner == idx] ** 2))) for idx in idxs}
        worst = sorted(idxs, key=lambda i: -rms[i])[:max(2, len(idxs) // 2)]
        names = ", ".join(f"{reports[i].id} ({rms[i]:.0f} px)" for i in worst)
        single = "no single marker explains it" if cfg.resection.weighting == "tukey" else "unit weights reject none"
        why = (f"markers disagree (ids {names}): sigma0 {res.sigma0:.1f} px is over {limit:g} px and {single}; check "
               "the site map (a moved marker, a wrong size or family) and the camera file")
        return replace(res, status="failed", reason=why)

    def _locate_ranging(self, detections: list[Detection], name: str) -> LocateResult:
        cfg = self.config
        if not detections:
            return LocateResult(image=name, status="failed", reason="no markers detected", detections=detections,
                                method=cfg.method)
        tags, _ = tag_poses_in_camera(detections, self.site, self.camera)
        used = {t.marker.key for t in tags}
        reports = []
        for det in detections:
            m = self.site.get(det.family, det.id)
            if m is None:
                reports.append(MarkerReport(det.family, det.id, False, note="not in the site map"))
            elif is_coded(det.family):
                reports.append(MarkerReport(det.family, det.id, False, note="coded target: no pose for ranging"))
            else:
                t = next((t for t in tags if t.marker.key == m.key), None)
                note = "" if t is None else ("two-fold pose ambiguity unresolved" if t.ambiguous else "")
                reports.append(MarkerReport(det.family, det.id, m.key in used,
                                            residual_px=t.reprojection_px if t else float("nan"), note=note))
        if not tags:
            return LocateResult(image=name, status="failed",
                                reason=f"{len(detections)} marker(s) detected, none usable for ranging",
                                detections=detections, markers=reports, method=cfg.method)
        r = locate_from_tags(tags, cast(RangingMethod, cfg.method), ls_model=cfg.ls_model, weights=cfg.srls_weights,
                             focal_px=self.camera.fx, known_height_m=cfg.known_height_m)
        return LocateResult(image=name, status=r.status, reason=r.reason, detections=detections, markers=reports,
                            n_points=len(tags), ranging=r, method=cfg.method)
