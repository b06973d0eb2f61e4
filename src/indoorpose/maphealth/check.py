"""The map check: which markers moved, went missing or were added, from the frames of ordinary runs.

For every marker of the map, over all frames together:

* **moved**: its observations disagree with the camera poses the *other* markers give. Each frame's pose without the
  marker is a Gauss-Newton step from the frame's pose (:func:`~indoorpose.maphealth.adjust.leave_one_out`) and two
  more on the other markers' points, with the covariance the frame reported plus the information the marker gave.
  The marker's pose is adjusted to its observations with those poses as uncertain priors
  (:func:`~indoorpose.maphealth.adjust.adjust_marker`), and the displacement is tested against zero with a
  chi-square test: ``T = d^T (C_fit + C_shared + C_map)^-1 d``, 6 degrees of freedom (3 for a coded target's
  centre). ``C_map`` is the survey's uncertainty of the marker (``map_sigma_m`` per corner), ``C_shared`` what the
  other markers' survey errors do to the fit through every frame's pose at once (:meth:`_Run.shared`). A marker
  that stayed should be reported moved with probability ``alpha`` (on rendered walks it is 3-5 times that:
  ``benchmarks/map_health.py``); ``suspect`` below ``suspect_alpha``. Markers found moved are then left out of every
  frame's pose and the markers seen with them judged again.
* **missing**: in view (projected inside the image, facing the camera, large enough to be detected) in frames with
  a pose, and detected in too few of them: the binomial probability of so few detections for a marker detected in at
  least ``detect_rate`` of its in-view frames is below ``alpha``.
* **new**: detected in ``min_frames`` frames with a pose, not in the map; its pose adjusted the same way (its size
  ``new_size_m``, else the map's median for its family).
* **ok**; **insufficient** (seen, or in view, in too few frames that other markers pose, or a new marker whose
  detections fit no one pose); **unseen** (never in view).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np
from numpy.typing import NDArray

from indoorpose.camera import Camera
from indoorpose.geometry import rotation_exp, skew
from indoorpose.maphealth.adjust import (
    adjust_marker,
    camera_jacobian,
    displacement_test,
    leave_one_out,
    project_ideal,
)
from indoorpose.maphealth.evidence import POINT_NAMES, FrameEvidence
from indoorpose.markers.families import is_coded
from indoorpose.sitemap import Marker, SiteMap

__all__ = ["MapCheckConfig", "MarkerHealth", "MapHealth", "check_map", "STATUSES"]

#: the statuses, most urgent first
STATUSES = ("moved", "missing", "new", "suspect", "insufficient", "ok", "unseen")


@dataclass(frozen=True)
class MapCheckConfig:
    """Settings of :func:`check_map`.

    Attributes
    ----------
    alpha : float
        False-alarm rate of ``moved`` and of ``missing``, per marker and check.
    suspect_alpha : float
        A marker whose displacement test gives a p-value below this (and not below ``alpha``) is ``suspect``.
    map_sigma_m : float
        Standard deviation of each surveyed corner (a coded target: its centre), per axis, metres: the marker's
        pose is known to what four such corners give. Displacements within it are not moves.
    min_frames : int
        Frames (with a pose without the marker) needed for a verdict on a marker, or to add a new one.
    min_other_markers : int
        A frame counts for a marker when at least this many other markers gave its pose,
    max_pose_sigma_m : float
        and that pose's position is known to this (root of the covariance's trace, metres): a frame that other
        markers hardly fix tells little, and its pose without the marker is then only roughly linear.
    detect_rate : float
        The detection rate, per in-view frame, that a marker still on the wall is assumed to reach at least.
    min_side_px, max_view_angle_deg, margin_px : float
        In view: the projected side at least ``min_side_px``, the view within ``max_view_angle_deg`` of the
        marker's normal, every corner ``margin_px`` inside the image.
    corner_bias_px : float
        Standard deviation of a corner bias common to a marker's every view (the detector's), pixels: it bounds
        what many frames can say, above all of a small marker's tilt.
    max_fit_chi2 : float
        A moved or new marker is placed only when its observations fit one pose: chi-square per degree of freedom at
        most this (else a moved one is ``suspect``, a new one ``insufficient``).
    new_size_m : float or None
        Side of new markers (default: the map's median for the family).
    sigma_px : float or None
        Standard deviation of one observed coordinate, pixels (default: from the run's residuals, robustly).
    """

    alpha: float = 1e-3
    suspect_alpha: float = 0.01
    map_sigma_m: float = 0.002
    min_frames: int = 3
    min_other_markers: int = 2
    max_pose_sigma_m: float = 0.1
    corner_bias_px: float = 0.1
    max_fit_chi2: float = 8.0
    detect_rate: float = 0.5
    min_side_px: float = 20.0
    max_view_angle_deg: float = 70.0
    margin_px: float = 8.0
    new_size_m: float | None = None
    sigma_px: float | None = None

    def __post_init__(self) -> None:
        for name in ("alpha", "suspect_alpha", "detect_rate"):
            v = getattr(self, name)
            if not 0 < v < 1:
                raise ValueError(f"MapCheckConfig.{name} must be between 0 and 1, got {v!r}")
        if not self.map_sigma_m >= 0:
            raise ValueError(f"MapCheckConfig.map_sigma_m must be a non-negative number of metres, got "
                             f"{self.map_sigma_m!r}")
        if self.min_frames < 2:
            raise ValueError(f"MapCheckConfig.min_frames must be at least 2, got {self.min_frames!r}")
        if self.new_size_m is not None and not self.new_size_m > 0:
            raise ValueError(f"MapCheckConfig.new_size_m must be positive, got {self.new_size_m!r}")


@dataclass
class MarkerHealth:
    """The verdict on one marker.

    Attributes
    ----------
    family, id
    status : str
        One of :data:`STATUSES`.
    frames_seen : int
        Frames in which it was detected.
    frames_in_view : int
        Frames with a pose in which the map's marker was in view.
    frames_used : int
        Frames that entered its adjustment (posed without it).
    displacement_m : float or None
        Length of the move of its centre (moved, suspect, ok: the fitted move; None otherwise).
    rotation_deg : float or None
        Angle of its turn.
    center_map, center_now : ndarray (3,) or None
        World metres.
    center_sigma_m : float or None
        Root of the trace of ``center_now``'s covariance: the RMS length of its error.
    p_value : float or None
        Of the displacement test (moved, suspect, ok) or of the missing test (missing).
    marker_now : Marker or None
        Its estimated pose (moved, suspect, ok, new).
    note : str
    """

    family: str
    id: int
    status: str
    frames_seen: int = 0
    frames_in_view: int = 0
    frames_used: int = 0
    displacement_m: float | None = None
    rotation_deg: float | None = None
    center_map: NDArray[np.float64] | None = None
    center_now: NDArray[np.float64] | None = None
    center_sigma_m: float | None = None
    p_value: float | None = None
    marker_now: Marker | None = None
    note: str = ""

    def to_dict(self) -> dict:
        """The ``health.json`` record."""
        def vec(v):
            return None if v is None else [round(float(x), 5) for x in v]

        def num(v, d):
            return None if v is None or not math.isfinite(v) else round(float(v), d)

        return {"family": self.family, "id": int(self.id), "status": self.status, "frames_seen": self.frames_seen,
                "frames_in_view": self.frames_in_view, "frames_used": self.frames_used,
                "displacement_m": num(self.displacement_m, 5), "rotation_deg": num(self.rotation_deg, 3),
                "center_map": vec(self.center_map), "center_now": vec(self.center_now),
                "center_sigma_m": num(self.center_sigma_m, 5),
                "p_value": None if self.p_value is None else float(f"{self.p_value:.4g}"), "note": self.note}


@dataclass
class MapHealth:
    """The outcome of a map check.

    Attributes
    ----------
    markers : list of MarkerHealth
        Every marker of the map, then the new ones.
    frames : int
        Frames given.
    frames_located : int
        Frames with a pose.
    sigma_px : float
        The observation noise used, pixels.
    config : MapCheckConfig
    path : ndarray, shape (F, 3)
        Camera centres of the located frames, world metres (for the plan view).
    """

    markers: list[MarkerHealth]
    frames: int
    frames_located: int
    sigma_px: float
    config: MapCheckConfig
    path: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))

    def by_status(self, status: str) -> list[MarkerHealth]:
        """The markers of one status."""
        return [m for m in self.markers if m.status == status]

    def get(self, family: str, id: int) -> MarkerHealth | None:
        """One marker's verdict."""
        return next((m for m in self.markers if m.family == family and m.id == id), None)

    def counts(self) -> dict[str, int]:
        """Markers per status, in :data:`STATUSES` order."""
        return {s: len(self.by_status(s)) for s in STATUSES}

    def to_dict(self) -> dict:
        """The ``health.json`` content."""
        c = self.config
        return {"markers": [m.to_dict() for m in self.markers], "frames": self.frames,
                "frames_located": self.frames_located, "counts": self.counts(),
                "test": {"alpha": c.alpha, "suspect_alpha": c.suspect_alpha, "map_sigma_m": c.map_sigma_m,
                         "sigma_px": round(self.sigma_px, 4), "min_frames": c.min_frames,
                         "detect_rate": c.detect_rate}}

    def updated_site(self, site: SiteMap) -> tuple[SiteMap, dict[tuple[str, int], str]]:
        """The site map with moved and new markers at their estimated poses and missing ones left out.

        Returns
        -------
        site : SiteMap
        changes : dict
            ``(family, id) -> text`` saying what changed and on what evidence (for the file's comments).
        """
        verdict = {(m.family, m.id): m for m in self.markers}
        out, changes = [], {}
        for mk in site:
            h = verdict.get(mk.key)
            if h is not None and h.status == "moved" and h.marker_now is not None:
                out.append(h.marker_now)
                changes[mk.key] = (f"moved {1000 * (h.displacement_m or 0):.1f} mm, turned {h.rotation_deg or 0:.1f} "
                                   f"deg (+-{1000 * (h.center_sigma_m or 0):.1f} mm; p = {h.p_value:.2g} over "
                                   f"{h.frames_used} frames); was at {_fmt(h.center_map)}")
            elif h is not None and h.status == "missing":
                changes[mk.key] = (f"missing: left out (in view in {h.frames_in_view} frames, detected in "
                                   f"{h.frames_seen}; p = {h.p_value:.2g}); was at {_fmt(mk.center)} size {mk.size:g}")
            else:
                out.append(mk)
        for h in self.by_status("new"):
            if h.marker_now is not None:
                out.append(h.marker_now)
                changes[(h.family, h.id)] = (f"new: seen in {h.frames_used} frames (+-"
                                             f"{1000 * (h.center_sigma_m or 0):.1f} mm)")
        return SiteMap(out, name=site.name + " (checked)"), changes


def _fmt(v) -> str:
    return "[" + ", ".join(f"{float(x):.4f}" for x in v) + "]"


# ----------------------------------------------------------------------------------------------- the check
def check_map(evidence: Iterable[FrameEvidence], site: SiteMap, camera: Camera,
              config: MapCheckConfig | None = None) -> MapHealth:
    """Check every marker of ``site`` against the frames' evidence, and find the new ones.

    Parameters
    ----------
    evidence : iterable of FrameEvidence
    site : SiteMap
        The map the frames were localized against.
    camera : Camera
        With its image size (for the in-view test).
    config : MapCheckConfig, optional

    Returns
    -------
    MapHealth

    Raises
    ------
    ValueError
        When no frame was given, none has a pose against this map, or the poses used markers it does not hold
        (the run was localized against another map).
    """
    cfg = config or MapCheckConfig()
    frames = list(evidence)
    located = _located_frames(frames, site)
    markers = list(site)
    run = _Run(located, markers, camera, cfg)
    # a moved marker pulls the poses of the frames that see it, and so the verdicts on its neighbours: once found,
    # it is left out of every frame's pose and the markers are judged again
    first = run
    verdicts = [run.verdict(m, mk) for m, mk in enumerate(markers)]
    moved = [m for m, h in enumerate(verdicts) if h.status == "moved"]
    if moved:
        run = _Run(located, markers, camera, cfg, exclude=moved)
        # judged again: the markers seen in a frame with a moved one (the others' evidence did not change)
        beside = np.any(first.pair_index[np.any(first.pair_index[:, moved] >= 0, axis=1)] >= 0, axis=0)
        verdicts = [run.verdict(m, mk) if beside[m] else verdicts[m] for m, mk in enumerate(markers)]
    seen = {m.key: 0 for m in markers}
    for key in (k for e in frames for k in e.detected if k in seen):
        seen[key] += 1
    in_view, seen_in_view = run.in_view()
    out = []
    for m, mk in enumerate(markers):
        h = verdicts[m]
        h.frames_seen, h.frames_in_view = seen[mk.key], int(in_view[m])
        if h.status == "insufficient" and h.frames_in_view:
            h = run.missing_test(h, int(seen_in_view[m]))
        elif h.status == "insufficient" and not h.frames_seen:
            h.status, h.note = "unseen", "never in view"
        out.append(h)
    # a new marker seen only beside moved ones stays insufficient: those frames' poses are what the moved markers
    # pulled them to (tens of centimetres with two markers in view), not a place to put it from
    out += run.new_markers(frames, site)
    return MapHealth(out, len(frames), len(located), run.sigma_px, cfg, run.C.copy())


def _located_frames(frames: list[FrameEvidence], site: SiteMap) -> list[FrameEvidence]:
    """The frames with a pose against ``site``; a ValueError when there are none, or when the poses used markers the
    map does not hold (judged against this map, every marker would look missing)."""
    if not frames:
        raise ValueError("map check: no frames")
    located = [e for e in frames if e.ok]
    if not located:
        raise ValueError(f"map check: none of the {len(frames)} frames has a pose against the map {site.name!r} "
                         "(is it this site's map, and this camera?)")
    foreign = sorted({k for e in located for k in e.keys if site.get(*k) is None})
    if foreign:
        names = ", ".join(f"{f} {i}" for f, i in foreign[:8]) + (" ..." if len(foreign) > 8 else "")
        raise ValueError(f"map check: the frames' poses were computed with {len(foreign)} marker(s) that the map "
                         f"{site.name!r} does not hold ({names}); check against the map the run was localized with")
    return located


def _sum_by(index: NDArray, values: NDArray, n: int) -> NDArray[np.float64]:
    """``out[k] = sum of values[index == k]``, shape (n, ...): ``np.add.at``, by sorted segments (several times
    faster on stacks of small matrices)."""
    order = np.argsort(index, kind="stable")
    idx = index[order]
    starts = np.searchsorted(idx, np.arange(n))
    out = np.zeros((n,) + values.shape[1:])
    present = np.flatnonzero(np.diff(np.append(starts, len(idx))) > 0)
    if len(present):
        out[present] = np.add.reduceat(values[order], starts[present], axis=0)
    return out



def _normal_equations(K4, R, C, X, obs, w, index, n):
    """``N_k = sum w J^T J`` and ``g_k = sum w J^T r`` of camera poses over the points of each group ``k``.

    Parameters
    ----------
    R, C : ndarray, shapes (P, 3, 3), (P, 3)
        The pose each point is seen from.
    X, obs, w : ndarray, shapes (P, 3), (P, 2), (P,)
        World points, their observed ideal pixels and weights.
    index : ndarray of int, shape (P,)
        The group (frame, or frame and left-out marker) of each point; ``n`` groups.

    Returns
    -------
    N : ndarray, shape (n, 6, 6)
    g : ndarray, shape (n, 6)
    """
    uv, _, D = project_ideal(K4, R, C, X)
    J = camera_jacobian(R, C, X, D)
    N = _sum_by(index, w[:, None, None] * np.einsum("pai,paj->pij", J, J), n)
    g = _sum_by(index, w[:, None] * np.einsum("pai,pa->pi", J, obs - uv), n)
    return N, g

class _Run:
    """The located frames as arrays, and the leave-one-out poses of every (frame, marker) pair."""

    def __init__(self, located: list[FrameEvidence], markers: list[Marker], camera: Camera, cfg: MapCheckConfig,
                 exclude: Sequence[int] = ()):
        self.cfg, self.camera, self.markers = cfg, camera, markers
        self.located = located
        self.K4 = np.array([camera.fx, camera.fy, camera.cx, camera.cy], float)
        self.R = np.array([e.R_world_to_cam for e in located])
        self.C = np.array([e.camera_center for e in located])
        self.cov = np.array([e.covariance for e in located])
        index = {mk.key: i for i, mk in enumerate(markers)}
        # every marker's points: the four corners then the centre
        self.points = np.array([np.vstack([mk.corners, mk.center[None]]) for mk in markers])
        names = {p: i for i, p in enumerate((*POINT_NAMES, "center"))}
        fi, mi, pi, obs, w = [], [], [], [], []
        for f, e in enumerate(located):
            for key, pt, uv, wt in zip(e.keys, e.points, e.observed, e.weights):
                m = index.get(key)
                if m is not None:
                    fi.append(f)
                    mi.append(m)
                    pi.append(names[pt])
                    obs.append(uv)
                    w.append(wt)
        self.fi, self.mi, self.pi = np.array(fi, int), np.array(mi, int), np.array(pi, int)
        self.obs, self.w = np.array(obs, float).reshape(-1, 2), np.array(w, float)
        if len(exclude):
            self._without(np.isin(self.mi, exclude))
        self._leave_one_out()

    def _without(self, drop: NDArray[np.bool_], iterations: int = 3) -> None:
        """Every frame's pose (and covariance) without the observations ``drop`` (Gauss-Newton from the pose)."""
        F = len(self.located)
        X = self.points[self.mi, self.pi]

        def normal(w):
            return _normal_equations(self.K4, self.R[self.fi], self.C[self.fi], X, self.obs, w, self.fi, F)

        N_all, _ = normal(self.w)
        w = np.where(drop, 0.0, self.w)
        counts = np.bincount(self.fi[w > 0], minlength=F)
        fine = counts >= 8  # two markers' corners at least
        for _ in range(iterations):
            N, g = normal(w)
            st = np.zeros((F, 6))
            st[fine] = np.linalg.solve(N[fine] + 1e-12 * np.eye(6), g[fine][..., None])[..., 0]
            self.C = self.C + st[:, :3]
            self.R = self.R @ rotation_exp(-st[:, 3:])
        # C_f + a_f (N_without^-1 - N_f^-1), as for one marker left out (see _leave_one_out)
        inv_all = np.linalg.inv(N_all + 1e-12 * np.eye(6))
        a = np.trace(self.cov[:, :3, :3], axis1=1, axis2=2) / np.trace(inv_all[:, :3, :3], axis1=1, axis2=2)
        cov = np.full_like(self.cov, np.nan)
        cov[fine] = self.cov[fine] + a[fine, None, None] * (np.linalg.inv(N[fine]) - inv_all[fine])
        self.cov = 0.5 * (cov + cov.transpose(0, 2, 1))
        self.w = w
        keep = np.isin(self.fi, np.flatnonzero(fine))
        self.fi, self.mi, self.pi, self.obs, self.w = (self.fi[keep], self.mi[keep], self.pi[keep], self.obs[keep],
                                                       self.w[keep])

    # -------------------------------------------------------------------------------------------------------------
    def _leave_one_out(self) -> None:
        cfg, F, M = self.cfg, len(self.located), len(self.markers)
        X = self.points[self.mi, self.pi]
        R, C = self.R[self.fi], self.C[self.fi]
        uv, _, D = project_ideal(self.K4, R, C, X)
        J = camera_jacobian(R, C, X, D)
        r = self.obs - uv
        good = self.w > 0.5
        sig = 1.4826 * float(np.median(np.abs(r[good]))) if np.any(good) else 1.0
        self.sigma_px = float(cfg.sigma_px if cfg.sigma_px is not None else max(sig, 0.05))
        JtJ = self.w[:, None, None] * np.einsum("pai,paj->pij", J, J)
        Jtr = self.w[:, None] * np.einsum("pai,pa->pi", J, r)
        # a survey error e_k of a marker point X_k moves the frame's pose by N^-1 T_k e_k, T_k = w_k J_k^T (duv/dX_k)
        E = D @ R
        JtE = self.w[:, None, None] * np.einsum("pai,paj->pij", J, E)
        N_f, g_f = _sum_by(self.fi, JtJ, F), _sum_by(self.fi, Jtr, F)
        pair = self.fi * M + self.mi
        uniq, inv = np.unique(pair, return_inverse=True)
        inv = inv.reshape(-1)
        P = len(uniq)
        N_p, g_p, w_p = np.zeros((P, 6, 6)), np.zeros((P, 6)), np.zeros(P)
        N_p, g_p = _sum_by(inv, JtJ, P), _sum_by(inv, Jtr, P)
        np.maximum.at(w_p, inv, self.w)
        T_p = _sum_by(inv * 5 + self.pi, JtE, P * 5).reshape(P, 5, 6, 3)
        pf, pm = uniq // M, uniq % M
        self.pair_T = T_p
        self.pair_index = np.full((F, M), -1)
        self.pair_index[pf, pm] = np.arange(P)
        step, N_wo, ok = leave_one_out(N_f[pf], g_f[pf], N_p, g_p)
        used_markers = np.bincount(pf, weights=(w_p > 0).astype(float), minlength=F)
        ok &= (used_markers[pf] - (w_p > 0)) >= cfg.min_other_markers
        pair_R = self.R[pf] @ rotation_exp(-step[:, 3:])
        pair_C = self.C[pf] + step[:, :3]
        N_wo = self._iterate(pf, pm, pair_R, pair_C, N_wo, ok, X)
        # the frame's reported covariance plus what the marker's information took off it, on the scale the frame
        # reported: C_wo = C_f + a_f (N_wo^-1 - N_f^-1), a_f = tr(C_f,pos) / tr(N_f^-1,pos)
        Nf_inv = np.linalg.inv(N_f + 1e-300 * np.eye(6))
        a = np.trace(self.cov[:, :3, :3], axis1=1, axis2=2) / np.trace(Nf_inv[:, :3, :3], axis1=1, axis2=2)
        cov_wo = np.full((P, 6, 6), np.nan)
        self.Nf_inv, self.pair_Ninv = Nf_inv, np.full((P, 6, 6), np.nan)
        if np.any(ok):
            self.pair_Ninv[ok] = np.linalg.inv(N_wo[ok])
            extra = self.pair_Ninv[ok] - Nf_inv[pf[ok]]
            cov_wo[ok] = self.cov[pf[ok]] + a[pf[ok], None, None] * extra
            cov_wo[ok] = 0.5 * (cov_wo[ok] + cov_wo[ok].transpose(0, 2, 1))
            ok[ok] = np.trace(cov_wo[ok][:, :3, :3], axis1=1, axis2=2) <= cfg.max_pose_sigma_m ** 2
        self.pair_frame, self.pair_marker, self.pair_ok = pf, pm, ok
        self.pair_C, self.pair_R = pair_C, pair_R
        self.pair_cov = cov_wo
        order = np.argsort(inv, kind="stable")
        starts = np.searchsorted(inv[order], np.arange(P))
        self.pair_points = np.split(order, starts[1:])
        # the survey measured each corner with map_sigma_m per axis: the pose (t, w) fitted to them has the covariance
        # s^2 (sum_k D_k^T D_k)^-1, D_k = [I, -[X_k - c]x] (a coded target's centre: s^2 I, position only)
        arm = self.points[:, :4] - self.points[:, 4:5]
        D = np.concatenate([np.broadcast_to(np.eye(3), arm.shape[:2] + (3, 3)), -skew(arm)], -1)
        info = np.einsum("mkai,mkaj->mij", D, D)
        self.prior = cfg.map_sigma_m ** 2 * np.linalg.inv(info)
        # how each point (corners, centre) moves with the marker's (t, w): (M, 5, 3, 6)
        self.rigid = np.concatenate([D, np.broadcast_to(np.eye(3, 6), (M, 1, 3, 6))], axis=1)
        for i, mk in enumerate(self.markers):
            if is_coded(mk.family):
                self.prior[i] = np.diag([cfg.map_sigma_m ** 2] * 3 + [0.0] * 3)

    def _iterate(self, pf, pm, R, C, N_wo, ok, X, iterations: int = 2):
        """More Gauss-Newton steps of the poses without each marker (in place), from the first one; returns the
        information at the last linearization. A frame that other markers hardly fix moves far when one marker
        leaves, and one step from the pose with it is then not yet the pose without it."""
        order = np.argsort(self.fi, kind="stable")
        bounds = np.searchsorted(self.fi[order], np.arange(len(self.located) + 1))
        pairs_p, pairs_k = [], []
        for p in np.flatnonzero(ok):
            k = order[bounds[pf[p]]:bounds[pf[p] + 1]]
            k = k[self.mi[k] != pm[p]]
            pairs_p.append(np.full(len(k), p))
            pairs_k.append(k)
        if not pairs_p:
            return N_wo
        ep, ek = np.concatenate(pairs_p), np.concatenate(pairs_k)
        Xk, obs, w = X[ek], self.obs[ek], self.w[ek]
        for _ in range(iterations):
            N, g = _normal_equations(self.K4, R[ep], C[ep], Xk, obs, w, ep, len(N_wo))
            N_wo[ok] = N[ok]
            st = np.linalg.solve(N[ok], g[ok][..., None])[..., 0]
            C[ok] += st[:, :3]
            R[ok] = R[ok] @ rotation_exp(-st[:, 3:])
        return N_wo

    def shared(self, fit, frames: NDArray, Ninv: NDArray, own: int) -> NDArray[np.float64]:
        """The covariance the other markers' survey errors give a fit, through every frame's pose at once.

        ``d_err = sum_f A_f e_f``, ``e_f = N_f^-1 sum_j T_fj e_j`` over the other markers ``j`` (not ``own``),
        each off by a rigid ``e_j`` with the survey's covariance ``C_j``: ``C = sum_j B_j C_j B_j^T``,
        ``B_j = sum_f A_f N_f^-1 T_fj``, ``T_fj = sum_k w_k J_k^T (duv/dX_k) (dX_k/de_j)`` over its points.
        """
        Z = fit.sensitivity @ Ninv
        idx = self.pair_index[frames]
        fu, j = np.nonzero(idx >= 0)
        keep = j != own
        fu, j, q = fu[keep], j[keep], idx[fu[keep], j[keep]]
        B = np.zeros((len(self.markers), 6, 6))
        B = _sum_by(j, Z[fu] @ (self.pair_T[q] @ self.rigid[j]).sum(axis=1), len(self.markers))
        return (B @ self.prior @ B.transpose(0, 2, 1)).sum(axis=0)

    def verdict(self, m: int, mk: Marker) -> MarkerHealth:
        """The displacement test of map marker ``m`` (``insufficient`` with too few frames)."""
        cfg = self.cfg
        pairs = np.flatnonzero((self.pair_marker == m) & self.pair_ok)
        h = MarkerHealth(mk.family, mk.id, "insufficient", center_map=mk.center.copy())
        if len(pairs) < cfg.min_frames:
            h.frames_used = len(pairs)
            h.note = f"posed without it in {len(pairs)} frames (< {cfg.min_frames})" if len(pairs) else ""
            return h
        blocks = [self.pair_points[p] for p in pairs]
        shape = max({len(b) for b in blocks}, key=lambda n: sum(len(b) == n for b in blocks))
        keep = [i for i, b in enumerate(blocks) if len(b) == shape]
        pairs = pairs[keep]
        idx = np.array([blocks[i] for i in keep])
        pts = self.pi[idx[0]]
        Q = np.column_stack([mk.right, mk.up, mk.normal])
        model = (self.points[m, pts] - mk.center) @ Q
        n_params = 3 if len(pts) == 1 else 6
        fit = adjust_marker(self.K4, self.pair_R[pairs], self.pair_C[pairs], self.pair_cov[pairs], self.obs[idx],
                            mk.center, Q, model, self.sigma_px, n_params=n_params, corner_bias_px=cfg.corner_bias_px)
        used = pairs[fit.used]
        shared = self.shared(fit, self.pair_frame[used], self.pair_Ninv[used], m)
        _, p = displacement_test(fit, shared, self.prior[m], n_params)
        h.frames_used, h.p_value = int(fit.used.sum()), p
        h.status = "moved" if p < cfg.alpha else "suspect" if p < cfg.suspect_alpha else "ok"
        _fill_pose(h, mk, Q, fit, shared)
        if h.status != "ok":
            h.note = f"chi-square {n_params} dof, p = {p:.2g}"
        misfit = fit.chi2 / max(fit.dof, 1)
        if h.status == "moved" and misfit > cfg.max_fit_chi2:  # off, but where to is not known
            h.status, h.marker_now = "suspect", None
            h.note += f"; its observations fit no one pose (chi-square per degree of freedom {misfit:.1f})"
        return h

    def in_view(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Per map marker: located frames in which it was in view, and in which it was in view and detected."""
        cfg, cam = self.cfg, self.camera
        if not self.markers:
            return np.zeros(0), np.zeros(0)
        corners = self.points[:, :4]  # (M, 4, 3)
        Y = np.einsum("fij,fmkj->fmki", self.R, corners[None] - self.C[:, None, None])
        front = np.all(Y[..., 2] > 0.05, axis=2)
        uv = cam.project_camera_points(np.where(Y[..., 2:3] > 0.05, Y, 1.0).reshape(-1, 3)).reshape(Y.shape[:-1] + (2,))
        W, H = cam.image_size or (np.inf, np.inf)
        m = cfg.margin_px
        inside = np.all((uv[..., 0] >= m) & (uv[..., 0] <= W - 1 - m) & (uv[..., 1] >= m) & (uv[..., 1] <= H - 1 - m),
                        axis=2)
        side = np.linalg.norm(uv - np.roll(uv, 1, axis=2), axis=3).mean(axis=2)
        normals = np.array([mk.normal for mk in self.markers])
        centers = self.points[:, 4]
        to_cam = self.C[:, None] - centers[None]
        cosang = np.einsum("fmi,mi->fm", to_cam, normals) / np.linalg.norm(to_cam, axis=2)
        view = front & inside & (side >= cfg.min_side_px) & (cosang >= math.cos(math.radians(cfg.max_view_angle_deg)))
        keys = [mk.key for mk in self.markers]
        det = np.array([[k in e.detected for k in keys] for e in self.located])
        return view.sum(axis=0), (view & det).sum(axis=0)

    def missing_test(self, h: MarkerHealth, seen_in_view: int) -> MarkerHealth:
        """``missing`` when so few detections in view are unlikely for a marker still there."""
        from scipy.special import betainc  # scipy.stats costs a second to import

        cfg, k, n = self.cfg, seen_in_view, h.frames_in_view
        # the binomial P(X <= k | n, detect_rate) = I_{1-rate}(n - k, k + 1)
        p = 1.0 if k >= n else float(betainc(n - k, k + 1, 1 - cfg.detect_rate))
        if p < cfg.alpha and h.frames_seen >= cfg.min_frames:  # found, but not where the map has it
            h.status, h.p_value = "suspect", p
            h.note = (f"detected in {h.frames_seen} frames, but in {seen_in_view} of the {h.frames_in_view} that had "
                      "it in view where the map puts it: moved far? (too few frames posed without it to say where)")
        elif p < cfg.alpha:
            h.status, h.p_value = "missing", p
            h.note = f"detected in {seen_in_view} of {h.frames_in_view} frames that had it in view"
        else:
            h.note = (h.note + "; " if h.note else "") + (
                f"in view in {h.frames_in_view} frames, detected in {seen_in_view}: too few for a verdict")
        return h

    def new_markers(self, frames: list[FrameEvidence], site: SiteMap) -> list[MarkerHealth]:
        """The markers detected in located frames that the map does not hold, with their estimated poses."""
        cfg = self.cfg
        rows: dict = {}
        # frames posed to max_pose_sigma_m, as for the map's markers
        posed = np.all(np.isfinite(self.cov), axis=(1, 2))
        posed[posed] = np.trace(self.cov[posed][:, :3, :3], axis1=1, axis2=2) <= cfg.max_pose_sigma_m ** 2
        for f, e in enumerate(self.located):
            for key, uv in e.others.items():
                if posed[f] and site.get(*key) is None:
                    rows.setdefault(key, []).append((f, uv))
        seen: dict = {}
        for e in frames:
            for key in e.detected:
                if key in rows:
                    seen[key] = seen.get(key, 0) + 1
        out = []
        for key in sorted(rows):
            obs_rows = [r for r in rows[key] if len(r[1]) == len(rows[key][0][1])]
            h = MarkerHealth(key[0], key[1], "insufficient", frames_seen=seen.get(key, 0), frames_used=len(obs_rows))
            size = cfg.new_size_m or _family_size(site, key[0])
            if len(obs_rows) < cfg.min_frames or size is None:
                h.note = (f"not in the map; seen in {len(obs_rows)} located frames (< {cfg.min_frames})"
                          if size is not None else "not in the map; its size is unknown (give --size)")
                out.append(h)
                continue
            f_idx = np.array([r[0] for r in obs_rows])
            obs = np.array([r[1] for r in obs_rows])
            start = _new_start(self.K4, self.R[f_idx], self.C[f_idx], obs, size)
            if start is None:
                h.note = "not in the map; no pose from its detections"
                out.append(h)
                continue
            center, Q, model = start
            n_params = 3 if obs.shape[1] == 1 else 6
            fit = adjust_marker(self.K4, self.R[f_idx], self.C[f_idx], self.cov[f_idx], obs, center, Q, model,
                                self.sigma_px, n_params=n_params, corner_bias_px=cfg.corner_bias_px)
            used = f_idx[fit.used]
            if fit.chi2 > cfg.max_fit_chi2 * max(fit.dof, 1):
                h.note = (f"not in the map; its detections in {len(used)} frames fit no one pose (chi-square per "
                          f"degree of freedom {fit.chi2 / max(fit.dof, 1):.1f})")
                out.append(h)
                continue
            shared = self.shared(fit, used, self.Nf_inv[used], -1)
            h.status, h.frames_used = "new", int(fit.used.sum())
            _fill_pose(h, None, Q, fit, shared, center=center, family=key[0], id=key[1], size=size)
            h.displacement_m = h.rotation_deg = None
            out.append(h)
        return out


def _fill_pose(h: MarkerHealth, mk: Marker | None, Q, fit, shared, *, center=None, family=None, id=None,
               size=None) -> None:
    c0 = mk.center if mk is not None else center
    c_now = c0 + fit.delta[:3]
    Q1 = rotation_exp(fit.delta[3:]) @ Q
    h.center_now = c_now
    h.displacement_m = float(np.linalg.norm(fit.delta[:3]))
    h.rotation_deg = float(np.degrees(np.linalg.norm(fit.delta[3:])))
    cc = (fit.covariance + shared)[:3, :3]
    h.center_sigma_m = float(math.sqrt(max(np.trace(cc), 0.0)))
    try:
        h.marker_now = Marker.from_geometry(mk.id if mk else id, mk.family if mk else family, c_now,
                                            mk.size if mk else size, Q1[:, 2], Q1[:, 1])
    except ValueError:
        h.marker_now = None


def _family_size(site: SiteMap, family: str) -> float | None:
    sizes = [m.size for m in site if m.family == family]
    return float(np.median(sizes)) if sizes else None


def _new_start(K4, R, C, obs, size):
    """A start pose of a new marker: a tag's IPPE pose in the frame where it looks largest (of the best few, the
    one that fits every frame best), a coded target's centre triangulated (facing the cameras)."""
    import cv2

    if obs.shape[1] == 1:
        fx, fy, cx, cy = K4
        rays = np.column_stack([(obs[:, 0, 0] - cx) / fx, (obs[:, 0, 1] - cy) / fy, np.ones(len(obs))])
        d = np.einsum("fji,fj->fi", R, rays)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        P = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
        A, b = P.sum(axis=0), np.einsum("fij,fj->i", P, C)
        if np.linalg.cond(A) > 1e8:
            return None
        X = np.linalg.solve(A, b)
        n = C.mean(axis=0) - X
        n[2] = 0.0 if np.linalg.norm(n[:2]) > 1e-6 else n[2]
        n /= np.linalg.norm(n)
        up = np.array([0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        up -= (up @ n) * n
        up /= np.linalg.norm(up)
        return X, np.column_stack([np.cross(up, n), up, n]), np.zeros((1, 3))
    h = size / 2
    model = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    Kmat = np.array([[K4[0], 0, K4[2]], [0, K4[1], K4[3]], [0, 0, 1.0]])
    d1, d2 = obs[:, 2] - obs[:, 0], obs[:, 3] - obs[:, 1]
    area = 0.5 * np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
    best = None
    for f in np.argsort(-area)[:5]:  # both IPPE solutions of each of the five largest views
        n, rvecs, tvecs, _ = cv2.solvePnPGeneric(model, obs[f], Kmat, None, flags=cv2.SOLVEPNP_IPPE_SQUARE)
        for rvec, tvec in zip(rvecs[:n], tvecs[:n]):
            Q = R[f].T @ cv2.Rodrigues(rvec)[0]
            c = C[f] + R[f].T @ np.asarray(tvec).reshape(3)
            uv, Y, _ = project_ideal(K4, R[:, None], C[:, None], (c + model @ Q.T)[None])
            if np.any(Y[..., 2] <= 0):
                continue
            cost = float(np.median(np.sum((uv - obs) ** 2, axis=(1, 2))))
            if best is None or cost < best[0]:
                best = (cost, c, Q)
    if best is None:
        return None
    return best[1], best[2], model
