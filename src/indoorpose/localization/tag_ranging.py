"""Localization from marker positions in the camera frame and from distances (seed 002 [LCAV2017] sections 6.1, 6.3).

Each detected square marker of known size gives its pose in the camera frame (``cv2.solvePnPGeneric``
with IPPE: both solutions of the planar two-fold ambiguity), hence its position and its distance.
From those and the markers' surveyed positions the camera is placed by the 3D-3D fit (LS,
:func:`indoorpose.solvers.rigid_ls`), by SRLS or by classical MDS (:mod:`indoorpose.solvers.ranging`).

The two-fold ambiguity of a small or distant marker (both IPPE poses reproject within the noise)
is resolved by the other markers: every candidate implies a camera rotation, and the candidate
that agrees with the rotation the unambiguous markers imply is taken. What cannot be resolved is
flagged. For ranging, only the distance is used, which both candidates share to within
millimetres. The mirror ambiguity of SRLS/MDS with coplanar markers is resolved by the markers'
facing directions: a marker is seen from its front, so the camera lies on the normal's side.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from indoorpose.camera import Camera
from indoorpose.markers.detector import Detection
from indoorpose.markers.families import is_coded
from indoorpose.sitemap import Marker, SiteMap
from indoorpose.solvers.ranging import RangingFix, mds_locate, range_weights, srls
from indoorpose.solvers.result import CovarianceResult
from indoorpose.solvers.rigid import rigid_ls
from indoorpose.vocabulary import RANGING_METHODS, RangingMethod, one_of

__all__ = [
    "TagPose", "RangeNoiseModel", "RangingLocate", "tag_poses_in_camera", "locate_from_tags",
    "rotation_angle_deg", "DEFAULT_RANGE_NOISE", "choose_candidate",
]



@dataclass
class TagPose:
    """A marker's pose in the camera frame from its four corners.

    Attributes
    ----------
    marker : Marker
        The surveyed marker.
    position_cam : ndarray, shape (3,)
        Marker centre in the camera frame (OpenCV: x right, y down, z forward), metres.
    R_tag_to_cam : ndarray, shape (3, 3)
        Rotation from the marker frame (x right, y up, z out of the face) to the camera frame.
    reprojection_px : float
        RMS corner reprojection error of this solution.
    alternative_position_cam : ndarray, shape (3,)
    alternative_R_tag_to_cam : ndarray, shape (3, 3)
    alternative_reprojection_px : float
        The other IPPE solution.
    ambiguous : bool
        True when the two-fold ambiguity could not be resolved.
    resolved_by : str
        ``"reprojection"``, ``"other markers"`` or ``""``.
    """

    marker: Marker
    position_cam: NDArray[np.float64]
    R_tag_to_cam: NDArray[np.float64]
    reprojection_px: float
    alternative_position_cam: NDArray[np.float64]
    alternative_R_tag_to_cam: NDArray[np.float64]
    alternative_reprojection_px: float
    ambiguous: bool = False
    resolved_by: str = ""

    @property
    def distance_m(self) -> float:
        """Camera centre to marker centre, metres."""
        return float(np.linalg.norm(self.position_cam))

    @property
    def R_world_to_cam(self) -> NDArray[np.float64]:
        """The camera rotation this marker implies, shape (3, 3)."""
        return self.R_tag_to_cam @ _R_world_to_tag(self.marker)

    @property
    def alternative_R_world_to_cam(self) -> NDArray[np.float64]:
        """The camera rotation the alternative solution implies, shape (3, 3)."""
        return self.alternative_R_tag_to_cam @ _R_world_to_tag(self.marker)

    def swap(self) -> None:
        """Take the alternative solution."""
        self.position_cam, self.alternative_position_cam = self.alternative_position_cam, self.position_cam
        self.R_tag_to_cam, self.alternative_R_tag_to_cam = self.alternative_R_tag_to_cam, self.R_tag_to_cam
        self.reprojection_px, self.alternative_reprojection_px = self.alternative_reprojection_px, self.reprojection_px


@dataclass(frozen=True)
class RangeNoiseModel:
    """Standard deviation of a marker distance from its apparent size.

    ``sigma(d) = sqrt(a^2 + (c d^2 / (f s))^2)``: a distance from a marker of side ``s`` seen with
    focal length ``f`` is ``f s / size_px``, so a corner noise of ``c`` pixels gives ``c d^2 / (f s)``.

    Attributes
    ----------
    a_m : float
        Floor, metres.
    c_px : float
        Effective size noise, pixels (0.25 px fits our renders of 0.1 m tags: ``indoorpose experiment bc129``).
    """

    a_m: float = 0.002
    c_px: float = 0.25

    def sigma(self, distance_m: ArrayLike, focal_px: float, size_m: ArrayLike) -> NDArray[np.float64]:
        """Range standard deviation, metres, for each distance (array_like, shape (n,))."""
        d = np.asarray(distance_m, float)
        return np.sqrt(self.a_m**2 + (self.c_px * d**2 / (focal_px * np.asarray(size_m, float))) ** 2)

    @classmethod
    def fit(cls, distance_m: ArrayLike, error_m: ArrayLike, focal_px: float, size_m: float) -> "RangeNoiseModel":
        """Fit ``a`` and ``c`` to range errors (shape (n,) each), robustly.

        Weighted least squares on the squared errors (weights from the previous round's model),
        dropping errors over 3 sigma(d) each round (a wrong detection or an unresolved pose flip
        must not inflate the floor ``a``).
        """
        d = np.asarray(distance_m, float)
        e = np.asarray(error_m, float)
        if d.shape != e.shape or d.ndim != 1 or len(d) < 3:
            raise ValueError("distance_m and error_m must be 1-D of the same length (at least 3)")
        keep = np.isfinite(d) & np.isfinite(e)
        model = cls()
        for _ in range(6):
            # e^2 has standard deviation ~ sqrt(2) sigma^2: weight each row by 1 / sigma_prev(d)^2
            wt = 1.0 / model.sigma(d[keep], focal_px, size_m) ** 2
            G = np.column_stack([np.ones(int(keep.sum())), (d[keep] ** 2 / (focal_px * size_m)) ** 2]) * wt[:, None]
            coef, *_ = np.linalg.lstsq(G, e[keep] ** 2 * wt, rcond=None)
            coef = np.clip(coef, 1e-12, None)
            model = cls(float(np.sqrt(coef[0])), float(np.sqrt(coef[1])))
            keep = np.isfinite(d) & np.isfinite(e) & (np.abs(e) <= 3.0 * model.sigma(d, focal_px, size_m))
        return model


DEFAULT_RANGE_NOISE = RangeNoiseModel()


def _R_world_to_tag(m: Marker) -> NDArray[np.float64]:
    return np.vstack([m.right, m.up, m.normal])


def rotation_angle_deg(R1: NDArray[np.float64], R2: NDArray[np.float64]) -> float:
    """Angle of ``R1 R2^T``, degrees."""
    c = (np.trace(R1 @ R2.T) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def _mean_rotation(Rs: list[NDArray[np.float64]]) -> NDArray[np.float64]:
    U, _, Vt = np.linalg.svd(np.sum(Rs, axis=0))
    return U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0]) @ Vt


def tag_poses_in_camera(
    detections: list[Detection],
    site: SiteMap,
    camera: Camera,
    *,
    decisive_ratio: float = 3.0,
    agree_deg: float = 10.0,
) -> tuple[list[TagPose], list[str]]:
    """Each mapped square marker's pose in the camera frame, both IPPE solutions kept.

    Parameters
    ----------
    detections : list of Detection
    site : SiteMap
        Gives each marker's size and geometry; unmapped markers are skipped.
    camera : Camera
        Intrinsics and distortion (the corners are used as detected).
    decisive_ratio : float
        A solution is taken on its own when the other's RMS reprojection error is this many
        times larger (and at least 0.2 px larger).
    agree_deg : float
        Rotations within this angle count as agreeing when the markers vote.

    Returns
    -------
    poses : list of TagPose
    notes : list of str
        Why detections were skipped (unmapped, duplicate, coded target without corners).
    """
    poses: list[TagPose] = []
    notes: list[str] = []
    seen: set = set()
    for det in detections:
        m = site.get(det.family, det.id)
        if m is None:
            notes.append(f"{det.family}:{det.id} not in the site map")
            continue
        if is_coded(det.family):
            notes.append(f"{det.family}:{det.id} is a coded target (a centre only, no pose)")
            continue
        if m.key in seen:
            notes.append(f"{det.family}:{det.id} detected twice; second ignored")
            continue
        seen.add(m.key)
        local = (m.corners - m.center) @ _R_world_to_tag(m).T
        h = m.size / 2.0
        square = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
        flag = cv2.SOLVEPNP_IPPE_SQUARE if np.allclose(local, square, atol=1e-9) else cv2.SOLVEPNP_IPPE
        obj = square if flag == cv2.SOLVEPNP_IPPE_SQUARE else local
        try:
            pts, K, dist = camera.opencv_inputs(det.corners)  # a fisheye lens: undistorted first
            n_sol, rvecs, tvecs, errs = cv2.solvePnPGeneric(
                obj.astype(np.float64), pts.reshape(-1, 1, 2), K, dist, flags=flag
            )
        except cv2.error as exc:  # degenerate corners
            notes.append(f"{det.family}:{det.id}: no pose from its corners ({exc.msg.strip()[:60]})")
            continue
        if n_sol < 1:
            notes.append(f"{det.family}:{det.id}: no pose from its corners")
            continue
        sols = []
        for rv, tv, er in zip(rvecs, tvecs, np.asarray(errs).reshape(-1)):
            R = np.asarray(cv2.Rodrigues(rv)[0], dtype=float)
            sols.append((float(er), R, np.asarray(tv, dtype=float).reshape(3)))
        sols.sort(key=lambda t: t[0])
        if len(sols) == 1:
            sols.append(sols[0])
        (e0, R0, t0), (e1, R1, t1) = sols[0], sols[1]
        decisive = e1 >= decisive_ratio * e0 and e1 - e0 > 0.2
        poses.append(TagPose(m, t0, R0, e0, t1, R1, e1, ambiguous=not decisive,
                             resolved_by="reprojection" if decisive else ""))
    _resolve_by_consensus(poses, agree_deg)
    return poses, notes


def _resolve_by_consensus(poses: list[TagPose], agree_deg: float) -> None:
    """Resolve each ambiguous marker by the camera rotation the others agree on."""
    if not any(p.ambiguous for p in poses):
        return
    trusted = [p.R_world_to_cam for p in poses if not p.ambiguous]
    if not trusted and len(poses) < 2:
        return  # a single marker: nothing to compare with, left flagged
    if not trusted:
        # vote: the candidate rotation that most markers can agree with
        cands = [p.R_world_to_cam for p in poses] + [p.alternative_R_world_to_cam for p in poses]
        support = [sum(min(rotation_angle_deg(Rc, p.R_world_to_cam),
                           rotation_angle_deg(Rc, p.alternative_R_world_to_cam)) < agree_deg for p in poses)
                   for Rc in cands]
        best = int(np.argmax(support))
        if support[best] < 2:
            return  # no two markers agree: leave flagged
        trusted = [cands[best]]
    ref = _mean_rotation(trusted)
    for p in poses:
        if not p.ambiguous:
            continue
        a0 = rotation_angle_deg(p.R_world_to_cam, ref)
        a1 = rotation_angle_deg(p.alternative_R_world_to_cam, ref)
        if a1 < a0:
            p.swap()
            a0, a1 = a1, a0
        # the consensus rotation is good to a degree or two: a 3-degree margin decides
        if a0 < agree_deg and a1 - a0 > 3.0:
            p.ambiguous, p.resolved_by = False, "other markers"


@dataclass(kw_only=True)
class RangingLocate(CovarianceResult):
    """A camera position from marker positions or distances (status, reason and warnings as every :class:`Result`).

    Attributes
    ----------
    method : {"ls", "srls", "mds", "mds-smacof"}
    camera_center : ndarray, shape (3,)
        World metres (NaN when failed).
    covariance : ndarray, shape (3, 3)
        Position covariance, m^2 (NaN where not available).
    R_world_to_cam : ndarray, shape (3, 3)
        From the LS fit (NaN for SRLS/MDS, which give a position only).
    candidates : ndarray, shape (m, 3)
        Positions that fit equally (the mirror ambiguity); ``camera_center`` is the one chosen.
    tags : list of TagPose
    """

    method: str = "srls"
    camera_center: NDArray[np.float64] = field(default_factory=lambda: np.full(3, np.nan))
    covariance: NDArray[np.float64] = field(default_factory=lambda: np.full((3, 3), np.nan))
    R_world_to_cam: NDArray[np.float64] = field(default_factory=lambda: np.full((3, 3), np.nan))
    candidates: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    tags: list = field(default_factory=list)


def _in_front(s: NDArray[np.float64], markers: list[Marker]) -> int:
    return sum(float(m.normal @ (s - m.center)) > 0 for m in markers)


def choose_candidate(fix: RangingFix, markers: list[Marker]) -> tuple[NDArray[np.float64], list[str]]:
    """Pick among a fix's mirror candidates the one in front of the markers' faces.

    Returns
    -------
    position : ndarray, shape (3,)
    warnings : list of str
        Empty when resolved; a warning naming both candidates when not.
    """
    if not fix.ambiguous:
        return fix.position, []
    votes = [_in_front(c, markers) for c in fix.candidates]
    best = int(np.argmax(votes))
    if votes.count(votes[best]) == 1:
        return fix.candidates[best], [
            f"mirror ambiguity resolved by the markers' facing direction (the other candidate "
            f"{np.round(fix.candidates[1 - best], 3).tolist()} is behind {len(markers) - votes[1 - best]} of them)"
        ]
    return fix.position, [
        "mirror ambiguity NOT resolved: candidates "
        "" + " and ".join(str(np.round(c, 3).tolist()) for c in fix.candidates)
    ]


def _horizontal(world: NDArray[np.float64], r: NDArray[np.float64], height_m: float,
                warnings: list[str]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The markers' (x, y) and the horizontal distances ``sqrt(r^2 - (z_marker - h)^2)`` for a sensor at the known
    height ``h``; a distance shorter than its height difference is set to 0 (and said in ``warnings``)."""
    if not math.isfinite(height_m):
        raise ValueError(f"known_height_m must be finite, got {height_m}")
    dz = world[:, 2] - height_m
    short = r < np.abs(dz)
    if np.any(short):
        warnings.append(f"{int(short.sum())} distance(s) shorter than the height difference: set to 0 horizontally")
    return world[:, :2], np.sqrt(np.clip(r**2 - dz**2, 0.0, None))


def _model_weights(r, P, markers, noise: RangeNoiseModel, focal_px: float | None) -> NDArray[np.float64]:
    """SRLS weights from the range-noise model: inverse variances of the distances (``weights="model"``)."""
    if focal_px is None:
        raise ValueError("focal_px is needed for weights='model'")
    return range_weights(np.maximum(r, 1e-3), noise.sigma(np.linalg.norm(P, axis=1), focal_px,
                                                          [m.size for m in markers]))


def locate_from_tags(
    tags: list[TagPose],
    method: RangingMethod = "srls",
    *,
    ls_model: Literal["rigid", "affine12"] = "rigid",
    range_offset_m: float = 0.0,
    weights: Literal["none", "model"] = "none",
    noise: RangeNoiseModel = DEFAULT_RANGE_NOISE,
    focal_px: float | None = None,
    positions: NDArray[np.float64] | None = None,
    known_height_m: float | None = None,
) -> RangingLocate:
    """Place the camera (or a rig centre) from marker positions/distances in its frame.

    Parameters
    ----------
    tags : list of TagPose
    method : {"ls", "srls", "mds", "mds-smacof"}
        ``ls``: 3D-3D fit of the markers' camera-frame positions to their world positions;
        ``srls``/``mds``/``mds-smacof``: from the distances only (``mds-smacof``: classical MDS refined by
        stress minimisation).
    ls_model : {"rigid", "affine12"}
        See :func:`indoorpose.solvers.rigid_ls` (``affine12`` is the seed's 12-parameter LS).
    range_offset_m : float
        Added to every distance (seed 002 section 7.4 adds 0.04 m, lens to rig centre).
    weights : {"none", "model"}
        SRLS weights: none (the seed) or from ``noise`` (inverse range variances).
    noise : RangeNoiseModel
    focal_px : float, optional
        Focal length for the noise model (needed with ``weights="model"``).
    positions : ndarray, shape (n, 3), optional
        Marker positions in the frame to be located, overriding ``tag.position_cam`` (a rig's
        frame, from the cameras' extrinsics).
    known_height_m : float, optional
        The sensor's height (world z) when it is known, e.g. a camera on a ground robot: SRLS/MDS
        then solve in 2D on the horizontal distances ``sqrt(r^2 - (z_marker - h)^2)``. With markers
        all near the sensor's height the distances say little about z (vertical dilution), and
        this removes the weakest direction.

    Returns
    -------
    RangingLocate
    """
    one_of(method, RANGING_METHODS, "method")
    if weights not in ("none", "model"):
        raise ValueError(f"weights must be 'none' or 'model', got {weights!r}")
    n = len(tags)
    P = np.array([t.position_cam for t in tags]).reshape(-1, 3) if positions is None else np.asarray(positions, float)
    world = np.array([t.marker.center for t in tags]).reshape(-1, 3)
    markers = [t.marker for t in tags]
    warnings = [f"{t.marker.family}:{t.marker.id}: two-fold pose ambiguity unresolved" for t in tags
                if t.ambiguous and method == "ls"]
    if method == "ls":
        fit = rigid_ls(P, world, model=ls_model)
        if not fit.ok:
            return RangingLocate(status="failed", reason=fit.reason, method="ls", tags=tags, warnings=warnings)
        R_w2c = fit.R_cam_to_world.T if ls_model == "rigid" else np.full((3, 3), np.nan)
        return RangingLocate(status="ok", method="ls", camera_center=fit.camera_center, R_world_to_cam=R_w2c,
                             candidates=fit.camera_center[None], tags=tags, warnings=warnings + fit.warnings)
    if n < 4:
        return RangingLocate(status="failed", reason=f"too few markers for ranging: {n} (need at least 4 in 3D)",
                             method=method, tags=tags, warnings=warnings)
    r = np.linalg.norm(P, axis=1) + range_offset_m
    anchors = world
    if known_height_m is not None:
        anchors, r = _horizontal(world, r, known_height_m, warnings)
    try:
        if method == "srls":
            w = None if weights == "none" else _model_weights(r, P, markers, noise, focal_px)
            fix = srls(anchors, r, w)
        else:
            fix = mds_locate(anchors, r, stress=method == "mds-smacof")
    except ValueError as exc:
        return RangingLocate(status="failed", reason=str(exc), method=method, tags=tags, warnings=warnings)
    if not fix.ok:
        return RangingLocate(status="failed", reason=fix.reason, method=method, tags=tags,
                             warnings=warnings + fix.warnings)
    if known_height_m is not None:
        fix = _lift(fix, known_height_m)
    pos, extra = choose_candidate(fix, markers)
    other = [w for w in fix.warnings if not w.startswith("mirror ambiguity")]
    return RangingLocate(status="ok", method=method, camera_center=pos, covariance=fix.covariance,
                         candidates=fix.candidates, tags=tags, warnings=warnings + other + extra)


def _lift(fix: RangingFix, height: float) -> RangingFix:
    """A 2D fix at a known height as a 3D fix (z variance 0)."""
    cov = np.zeros((3, 3))
    cov[:2, :2] = fix.covariance
    lift = lambda p: np.r_[p, height]  # noqa: E731
    return RangingFix(status=fix.status, reason=fix.reason, method=fix.method, position=lift(fix.position),
                      candidates=np.array([lift(c) for c in fix.candidates]), ambiguous=fix.ambiguous, cost=fix.cost,
                      range_residuals_m=fix.range_residuals_m, _covariance=cov, multiplier=fix.multiplier,
                      warnings=fix.warnings)
