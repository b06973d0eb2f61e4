"""The shape every solver and localization result shares, and the JSON rounding of their numbers.

Every result (:class:`~indoorpose.solvers.resection.Resection`, :class:`~indoorpose.solvers.rig_resection.RigResection`,
:class:`~indoorpose.solvers.rigid.RigidFit`, :class:`~indoorpose.solvers.ranging.RangingFix`,
:class:`~indoorpose.localization.tag_ranging.RangingLocate`, :class:`~indoorpose.localization.rig.RigLocateResult`) is
built with keywords and
carries ``status`` (``"ok"`` or ``"failed"``), a ``reason`` when it failed, and ``warnings`` (non-fatal doubts).

Covariance order, in every result that has one: the position first (x, y, z in metres, world frame), then the
orientation (radians: phi, omega, kappa for :class:`Resection`, the rotation vector of a left perturbation for
:class:`RigResection`), the order of ROS's ``PoseWithCovariance``. ``position_covariance`` is always the (3, 3)
(or (d, d)) position block, and ``position_std_m`` the root of its diagonal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Result", "CovarianceResult", "json_number", "json_array", "STATUSES", "RECORD_KEYS", "pose_record"]

STATUSES = ("ok", "failed")


@dataclass(kw_only=True)
class Result:
    """Status, reason and warnings of a result.

    Attributes
    ----------
    status : {"ok", "failed"}
    reason : str
        Empty when ok; otherwise why it failed.
    warnings : list of str
        Non-fatal doubts about an ok result (a weak geometry, an unresolved ambiguity).
    """

    status: str
    reason: str = ""
    warnings: list = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"status must be 'ok' or 'failed', got {self.status!r}")

    @property
    def ok(self) -> bool:
        """True when the result holds an estimate."""
        return self.status == "ok"

    @property
    def position_covariance(self) -> NDArray[np.float64]:
        """The position covariance, m^2, shape (3, 3): NaN here, where no covariance is estimated; a
        :class:`CovarianceResult` gives its covariance's position block."""
        return np.full((3, 3), np.nan)

    @property
    def position_std_m(self) -> NDArray[np.float64]:
        """Standard deviations of the position, metres (NaN where unknown)."""
        return np.sqrt(np.clip(np.diag(self.position_covariance), 0.0, None))


@dataclass(kw_only=True)
class CovarianceResult(Result):
    """A result with a covariance, the position first.

    Attributes
    ----------
    covariance : ndarray, shape (d, d)
        Position (metres) first, then the orientation when estimated (radians, the subclass says in which
        parameters); NaN where unknown.
    """

    covariance: NDArray[np.float64] = field(default_factory=lambda: np.full((3, 3), np.nan))

    @property
    def position_covariance(self) -> NDArray[np.float64]:
        """The position block of the covariance, m^2 (the first 3 rows and columns)."""
        return np.asarray(self.covariance, float)[:3, :3]


def json_number(value: Any, digits: int) -> float | None:
    """``value`` rounded to ``digits`` decimals for JSON; None for NaN or infinity (JSON has neither)."""
    v = float(value)
    return round(v, digits) if math.isfinite(v) else None


def json_array(values: ArrayLike, digits: int) -> list:
    """A (nested) list of :func:`json_number` values, the array's shape kept."""
    a = np.asarray(values, float)
    if a.ndim == 0:
        return json_number(a, digits)  # type: ignore[return-value]
    return [json_array(v, digits) for v in a]


#: the keys of every locate record (``locate --format json``, the rig's, and ``track``'s JSON lines, which add
#: their own), in the order written; ``data/locate_record.schema.json`` is their JSON Schema
RECORD_KEYS = (
    "image", "status", "reason", "method", "camera_center", "camera_center_std_m", "R_world_to_cam",
    "quaternion_xyzw", "planar_x_y_yaw", "position_covariance", "pose_covariance", "covariance",
    "angles_phi_omega_kappa", "sigma0_px", "iterations", "weighting", "candidates", "warnings", "n_points",
    "markers", "observations",
)


def pose_record(head: dict[str, Any], *, center: ArrayLike | None = None, R_world_to_cam: ArrayLike | None = None,
                pose_covariance: ArrayLike | None = None, heading_axis: int = 2, **specific: Any) -> dict:
    """A locate record: every key of :data:`RECORD_KEYS`, None where the method estimates nothing of the kind.

    Parameters
    ----------
    head : dict
        ``image``, ``status``, ``reason``, ``method``, ``warnings`` (list of str), ``n_points`` (int) and
        ``markers`` (list of dict), as the record shows them.
    center : array_like, shape (3,), optional
        The located body's origin in the map, metres: the camera centre (a rig's origin for a rig). None when
        failed.
    R_world_to_cam : array_like, shape (3, 3), optional
        World-to-body rotation (OpenCV's ``X_cam = R (X_map - C)``); NaN or None when the method gives no
        orientation. The record's ``quaternion_xyzw`` is its inverse, body-to-map, ``w >= 0``; its
        ``planar_x_y_yaw`` the centre's x, y (m) and the heading (rad, counter-clockwise from the map's +x) of the
        body axis ``heading_axis``, for ground robots (yaw None where that axis is within 10 degrees of vertical).
    pose_covariance : array_like, shape (6, 6), optional
        ROS ``PoseWithCovariance`` order: x, y, z (m), then rotations about the map's x, y, z axes (rad); NaN
        where unknown (the orientation block of the ranging methods). ``position_covariance`` is its (3, 3)
        block and ``camera_center_std_m`` the root of that block's diagonal.
    **specific
        The method's own keys of :data:`RECORD_KEYS` (``angles_phi_omega_kappa``, ``sigma0_px``, ...).

    Returns
    -------
    dict
    """
    from indoorpose.geometry import planar_heading, quaternion_from_matrix

    unknown = (set(specific) | set(head)) - set(RECORD_KEYS)
    if unknown:
        raise ValueError(f"pose_record: not record keys: {sorted(unknown)}")
    rec: dict = dict.fromkeys(RECORD_KEYS)
    rec.update(head)
    rec.update(warnings=list(head["warnings"]), n_points=int(head["n_points"]))
    if center is not None:
        rec["camera_center"] = json_array(center, 6)
        R = None if R_world_to_cam is None else np.asarray(R_world_to_cam, float)
        yaw = None
        if R is not None and np.all(np.isfinite(R)):
            rec["R_world_to_cam"] = json_array(R, 9)
            rec["quaternion_xyzw"] = json_array(quaternion_from_matrix(R.T), 9)
            yaw = json_number(planar_heading(R, heading_axis), 9)
        rec["planar_x_y_yaw"] = [*rec["camera_center"][:2], yaw]
        cov = np.full((6, 6), np.nan) if pose_covariance is None else np.asarray(pose_covariance, float)
        rec["pose_covariance"] = json_array(cov, 12)
        rec["position_covariance"] = json_array(cov[:3, :3], 12)
        rec["camera_center_std_m"] = json_array(np.sqrt(np.clip(np.diag(cov[:3, :3]), 0.0, None)), 6)
    rec.update(specific)
    return rec
