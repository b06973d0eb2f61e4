"""Evaluate estimated trajectories against ground truth (``indoorpose evaluate``), with evo's definitions.

Files: :mod:`indoorpose.trajectories` (TUM, EuRoC, KITTI, our CSV and JSON lines) and
:mod:`indoorpose.trajectories.bags` (ROS 1 and 2 bags). Association by time stamp as evo's
(:mod:`indoorpose.evaluation.association`), optional alignment (Umeyama SE(3) or Sim(3) as ``evo_ape -a`` / ``-as``,
or the first poses as ``--align_origin``), then:

- the absolute position error per frame and its statistics, seed 002 [LCAV2017]'s error ratio, seed 000
  [CodingImages2020]'s CDF fractions (5, 10, 15 cm) and seed 003 [Gross2003]'s loss rate (error over 2.5 m);
- the absolute rotation error (degrees, evo's ``rotation_angle_deg``) when both files have orientations;
- the relative pose error over ``delta`` frames or metres (evo_rpe's translation and rotation angle).

Frames without a pose (failed) are left out of the association and counted apart: a failed frame within
``max_diff`` of a truth stamp counts as matched and as a loss.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from indoorpose._io import excerpt
from indoorpose.evaluation.association import associate, matching_time_indices
from indoorpose.evaluation.pose_errors import (
    RPE_UNITS,
    error_statistics,
    relative_pose_errors,
    rotation_angles_deg,
    rpe_pairs,
)
from indoorpose.trajectories import PoseTrack, read_poses

__all__ = ["umeyama", "EvaluationConfig", "Evaluation", "evaluate_poses", "evaluate_files", "CDF_THRESHOLDS_M",
           "ALIGN_MODES", "position_table", "rotation_table", "rpe_table"]

#: seed 000 Fig. 17 reports the fractions of errors under these
CDF_THRESHOLDS_M = (0.05, 0.10, 0.15)
ALIGN_MODES = ("none", "se3", "sim3", "origin")


def umeyama(src: ArrayLike, dst: ArrayLike, with_scale: bool = False) -> tuple[NDArray, NDArray, float]:
    """The similarity ``dst ~ s R src + t`` minimizing squared distances (Umeyama 1991).

    Parameters
    ----------
    src, dst : array_like, shape (N, 3)
    with_scale : bool
        Estimate the scale (Sim(3)); else s = 1 (SE(3)).

    Returns
    -------
    R : ndarray (3, 3), t : ndarray (3,), s : float
    """
    from indoorpose.solvers.rigid import kabsch

    X, Y = np.asarray(src, float), np.asarray(dst, float)
    if len(X) < 3:
        raise ValueError(f"alignment needs at least 3 matched poses, got {len(X)}")
    # Umeyama's rotation is Kabsch's (SVD of the cross-covariance, det +1); the scale that goes with it is
    # s = sum (y_i - my) . R (x_i - mx) / sum |x_i - mx|^2, and t = my - s R mx
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))):
        raise ValueError("alignment needs finite positions")
    mx, my = X.mean(0), Y.mean(0)
    Xc, Yc = X - mx, Y - my
    for name, C in (("estimate", Xc), ("truth", Yc)):
        spread = float(np.sqrt(np.mean(np.sum(C ** 2, axis=1))))
        if not spread > 1e-9 * max(1.0, float(np.abs(X if name == "estimate" else Y).max())):
            raise ValueError(f"cannot align: the {name}'s {len(X)} matched positions do not move (RMS spread "
                             f"{spread:.3g} m), so no rotation{' or scale' if with_scale else ''} fits them; "
                             "evaluate with --align none or origin")
    R, _ = kabsch(X, Y)
    s = float(np.sum(Yc * (Xc @ R.T)) / np.sum(Xc ** 2)) if with_scale else 1.0
    t = my - s * R @ mx
    return R, t, s


@dataclass(frozen=True)
class EvaluationConfig:
    """How to compare.

    Parameters
    ----------
    max_diff_s : float
        Association tolerance, seconds (evo's default 0.01).
    offset_s : float
        Clock offset added to the estimate's stamps.
    align : {"none", "se3", "sim3", "origin"}
        Align the estimate to the truth first: Umeyama SE(3) (evo's ``-a``), Sim(3) (``-as``), or the first
        matched pose onto the truth's (``--align_origin``); "none" for estimates already in the site frame (the
        usual case for marker localization).
    horizontal : bool
        Position errors in x and y only (ground robots); the rotation and relative errors stay 3D.
    loss_m : float
        A position error over this is a loss (seed 003: 2.5 m).
    cdf_thresholds_m : tuple of float
    rpe_delta : float, optional
        Compute the relative pose error over this many frames or metres (``rpe_unit``); None: no RPE.
    rpe_unit : {"frames", "m"}
    rpe_all_pairs : bool
        A pair from every pose (evo's ``--all_pairs``), not consecutive pairs.
    """

    max_diff_s: float = 0.01
    offset_s: float = 0.0
    align: str = "none"
    horizontal: bool = False
    loss_m: float = 2.5
    cdf_thresholds_m: tuple[float, ...] = CDF_THRESHOLDS_M
    rpe_delta: float | None = None
    rpe_unit: str = "frames"
    rpe_all_pairs: bool = False

    def __post_init__(self) -> None:
        if self.align not in ALIGN_MODES:
            raise ValueError(f"align must be one of {', '.join(ALIGN_MODES)}, got {excerpt(self.align)}")
        if not self.max_diff_s >= 0:
            raise ValueError(f"max_diff must be >= 0 s, got {self.max_diff_s}")
        if not self.loss_m > 0:
            raise ValueError(f"loss threshold must be positive, got {self.loss_m}")
        if self.rpe_unit not in RPE_UNITS:
            raise ValueError(f"rpe_unit must be frames or m, got {excerpt(self.rpe_unit)}")
        if self.rpe_delta is not None:
            if not self.rpe_delta > 0:
                raise ValueError(f"--rpe must be positive, got {self.rpe_delta}")
            if self.rpe_unit == "frames" and int(self.rpe_delta) != self.rpe_delta:
                raise ValueError(f"--rpe in frames must be a whole number, got {self.rpe_delta}")


@dataclass
class Evaluation:
    """One estimate against the truth.

    Attributes
    ----------
    name : str
    n_estimate, n_truth, n_matched, n_failed : int
        Frames in the estimate, in the truth, matched by stamp (failed ones included), and matched but
        without a pose.
    stamps : ndarray (K,)
        Matched estimate stamps (frames with a pose), in evo's pair order.
    errors_m : ndarray (K,)
        Absolute position error per matched frame with a pose.
    rot_errors_deg : ndarray (K,) or None
        Absolute rotation error per matched frame; None when a file has no orientations.
    estimate, truth : ndarray (K, 3)
        The matched positions (estimate after alignment).
    stats : dict
        ``rmse_m``, ``mean_m``, ``median_m``, ``std_m``, ``min_m``, ``max_m``; ``rot_rmse_deg`` ... ``rot_max_deg``;
        ``error_ratio`` (mean of error / distance of the truth to the origin), ``under_<x>cm`` fractions,
        ``loss_pct`` (of matched frames, failed ones counted as losses).
    rpe : dict or None
        ``delta``, ``unit``, ``all_pairs``, ``n_pairs``, ``trans_rmse_m`` ... ``trans_max_m``, ``rot_rmse_deg``
        ... ``rot_max_deg``.
    alignment : dict or None
        R, t, s when aligned.
    notes : list of str
        What a user should know (no orientations, so no rotation error).
    """

    name: str
    n_estimate: int
    n_truth: int
    n_matched: int
    n_failed: int
    stamps: NDArray[np.float64]
    errors_m: NDArray[np.float64]
    estimate: NDArray[np.float64]
    truth: NDArray[np.float64]
    stats: dict = field(default_factory=dict)
    alignment: dict | None = None
    rot_errors_deg: NDArray[np.float64] | None = None
    rpe: dict | None = None
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        """JSON-ready summary (per-frame errors included)."""
        frames = [{"t": float(t), "error_m": float(e)} for t, e in zip(self.stamps, self.errors_m)]
        if self.rot_errors_deg is not None:
            for f, r in zip(frames, self.rot_errors_deg):
                f["rot_error_deg"] = float(r)
        return {"name": self.name, "n_estimate": self.n_estimate, "n_truth": self.n_truth,
                "n_matched": self.n_matched, "n_failed": self.n_failed, "stats": self.stats, "rpe": self.rpe,
                "alignment": self.alignment, "notes": self.notes, "frames": frames}


def _align(config: EvaluationConfig, P, RP, Q, RQ):
    """The estimate's positions and rotations moved onto the truth, and the transform as a dict."""
    if config.align == "origin":
        if RP is None:
            raise ValueError("--align origin needs orientations in both files")
        # T = Q_0 P_0^-1: the first estimate pose lands on the first true pose (evo's --align_origin)
        R = RQ[0] @ RP[0].T
        t, s = Q[0] - R @ P[0], 1.0
    else:
        R, t, s = umeyama(P, Q, with_scale=config.align == "sim3")
    P = s * P @ R.T + t
    RP = None if RP is None else np.einsum("ij,njk->nik", R, RP)
    return P, RP, {"R": R.tolist(), "t": t.tolist(), "s": s}


def evaluate_poses(estimate: PoseTrack, truth: PoseTrack, config: EvaluationConfig | None = None) -> Evaluation:
    """Associate by stamp (as evo), optionally align, and compute the absolute and relative errors.

    Raises
    ------
    ValueError
        When no frame matches (the message gives both time ranges: a clock offset or another unit is the
        usual cause), an alignment with fewer than 3 poses, or an RPE delta that gives no pair.
    """
    config = config or EvaluationConfig()
    est = estimate.select(np.flatnonzero(estimate.has_pose))
    gt = truth.select(np.flatnonzero(truth.has_pose))
    i_ref, i_est = associate(gt.stamps, est.stamps, config.max_diff_s, config.offset_s)
    failed_t = estimate.stamps[~estimate.has_pose] + config.offset_s
    n_failed = len(matching_time_indices(failed_t, gt.stamps, config.max_diff_s)[0])
    if len(i_est) == 0 and n_failed == 0:
        te = estimate.stamps + config.offset_s
        raise ValueError(
            f"{estimate.name}: no frame matches the truth within {config.max_diff_s:g} s (estimate "
            f"{te.min():.3f}-{te.max():.3f} s, truth {truth.stamps.min():.3f}-{truth.stamps.max():.3f} s); check the "
            "clocks, --offset or --max-diff")
    notes: list[str] = []
    P, Q = est.positions[i_est], gt.positions[i_ref]
    rotations = est.has_orientation and gt.has_orientation and len(i_est) > 0
    RP = est.rotations()[i_est] if rotations else None
    RQ = gt.rotations()[i_ref] if rotations else None
    if not rotations:
        which = [t.name for t in (estimate, truth) if not t.has_orientation]
        notes.append(f"{estimate.name}: no rotation error or RPE: {' and '.join(which)} without orientations")
    alignment = None
    if config.align != "none" and len(P):
        P, RP, alignment = _align(config, P, RP, Q, RQ)
    d = P - Q
    if config.horizontal:
        d = d[:, :2]
    e = np.linalg.norm(d, axis=1)
    stats: dict = error_statistics(e, "m")
    if len(e):
        dist = np.linalg.norm(Q, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = e / dist
        stats["error_ratio"] = float(np.mean(ratio[np.isfinite(ratio)])) if np.any(np.isfinite(ratio)) else None
        for th in config.cdf_thresholds_m:
            stats[f"under_{th * 100:g}cm"] = float(np.mean(e < th))
    rot = None
    if RP is not None and RQ is not None:
        # APE rotation: the angle of E = P^-1 Q, i.e. of R_P^T R_Q (evo's rotation_angle_deg)
        rot = rotation_angles_deg(RP, RQ)
        stats.update(error_statistics(rot, "deg", "rot_"))
    n_matched = len(i_est) + n_failed
    stats["loss_pct"] = float(100.0 * (np.count_nonzero(e > config.loss_m) + n_failed) / n_matched)
    stats["loss_threshold_m"] = config.loss_m
    rpe = None
    if config.rpe_delta is not None and RP is not None and RQ is not None:
        pairs = rpe_pairs(P, config.rpe_delta, config.rpe_unit, config.rpe_all_pairs)
        if len(pairs) == 0:
            path_m = float(np.sum(np.linalg.norm(np.diff(P, axis=0), axis=1)))
            raise ValueError(f"{estimate.name}: --rpe {config.rpe_delta:g} {config.rpe_unit} gives no pose pair "
                             f"({len(P)} matched poses, {path_m:.2f} m of path); use a smaller delta")
        tr, rr = relative_pose_errors(RQ, Q, RP, P, pairs)
        rpe = {"delta": config.rpe_delta, "unit": config.rpe_unit, "all_pairs": config.rpe_all_pairs,
               "n_pairs": len(pairs), **error_statistics(tr, "m", "trans_"), **error_statistics(rr, "deg", "rot_")}
    return Evaluation(estimate.name, len(estimate.stamps), len(truth.stamps), n_matched, n_failed,
                      est.stamps[i_est], e, P, Q, stats, alignment, rot, rpe, notes)


def evaluate_files(estimates: Sequence[str | os.PathLike], truth: str | os.PathLike,
                   config: EvaluationConfig | None = None, names: Sequence[str] | None = None,
                   topic: str | None = None, truth_topic: str | None = None) -> list[Evaluation]:
    """Read the files (or bag topics) and evaluate each estimate against the truth."""
    gt = read_poses(truth, "truth", topic=truth_topic)
    names = list(names) if names else [Path(p).stem for p in estimates]
    if len(names) != len(estimates):
        raise ValueError(f"{len(names)} labels for {len(estimates)} estimates")
    return [evaluate_poses(read_poses(p, n, topic=topic), gt, config) for p, n in zip(estimates, names)]


def _cell(stats: dict | None, key: str, scale: float = 1.0, fmt: str = "{:.3f}") -> str:
    v = (stats or {}).get(key)
    return "-" if v is None else fmt.format(v * scale)


_STATS = ("rmse", "mean", "median", "std", "max")


def position_table(evaluations: list["Evaluation"], config: EvaluationConfig) -> tuple[list[str], list[list]]:
    """Each estimate's matched and failed frames, position error statistics (m), the shares under the CDF
    thresholds, the loss rate and the error ratio (%): ``(header, rows)``."""
    th = config.cdf_thresholds_m
    rows = [[ev.name, f"{ev.n_matched}/{ev.n_estimate}", ev.n_failed,
             *[_cell(ev.stats, f"{k}_m") for k in _STATS],
             *[_cell(ev.stats, f"under_{t * 100:g}cm", 100, "{:.1f}") for t in th],
             _cell(ev.stats, "loss_pct", 1, "{:.2f}"), _cell(ev.stats, "error_ratio", 100, "{:.2f}")]
            for ev in evaluations]
    header = ["estimate", "matched", "failed", *_STATS, *[f"<{t * 100:g}cm %" for t in th],
              f"loss>{config.loss_m:g}m %", "ratio %"]
    return header, rows


def rotation_table(evaluations: list["Evaluation"]) -> tuple[list[str], list[list]]:
    """Each estimate's rotation error statistics (deg): ``(header, rows)``."""
    return ["estimate", *_STATS], [[ev.name, *[_cell(ev.stats, f"rot_{k}_deg", 1, "{:.2f}") for k in _STATS]]
                                   for ev in evaluations]


def rpe_table(evaluations: list["Evaluation"]) -> tuple[list[str], list[list]]:
    """Each estimate's relative pose error: pairs, translation (m) and rotation (deg) statistics."""
    return (["estimate", "pairs", *[f"t {k}" for k in _STATS], *[f"r {k}" for k in _STATS]],
            [[ev.name, (ev.rpe or {}).get("n_pairs", "-"), *[_cell(ev.rpe, f"trans_{k}_m", 1,
                                                                   "{:.4f}") for k in _STATS],
              *[_cell(ev.rpe, f"rot_{k}_deg", 1, "{:.3f}") for k in _STATS]] for ev in evaluations])
