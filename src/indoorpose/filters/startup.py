"""Start-up without a person (seed 004 [Yan2024], sections 4.1-4.2): the pose document and the UWB check.

The *pose document* holds the robot's map pose, written periodically while it runs and at shutdown.
It is written atomically - to a temporary file in the same folder, flushed and ``fsync``-ed, then
renamed over the old one (and the folder synced) - so a crash mid-write leaves the previous
document, never a corrupt or empty one. Format: JSON ``{"format": "indoorpose-pose-1", "stamp": s,
"x": m, "y": m, "phi": rad, "cov": [[3 x 3]]}`` (phi counter-clockwise from the map's x axis).

At start (:func:`startup_pose`), as the seed: compare the documented position with the UWB position;
more than 10 cm apart means the robot was moved while off - trust UWB and spread the particles around
it with the seed's covariance (0.5^2, 0.5^2, (pi/12)^2); otherwise start from the document. Beyond the
seed: a document older than ``max_age_s`` or with a position covariance above ``max_cov_m2`` is not
trusted; UWB alone (no usable document) gives the position but no heading (uniform heading); with
neither source, global localization.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from indoorpose._io import FileFormatError, atomic_write_text
from indoorpose._io.json_files import load_json_file

__all__ = ["SEED_STARTUP_COV", "PoseRecordDoc", "write_pose_document", "read_pose_document", "PoseWriter",
           "StartupConfig", "StartupDecision", "startup_pose"]

#: the seed's initial covariance (its amcl_node.cpp change): 0.5 m, 0.5 m, pi/12
SEED_STARTUP_COV = np.diag([0.5 ** 2, 0.5 ** 2, (math.pi / 12) ** 2])


@dataclass(frozen=True)
class PoseRecordDoc:
    """A documented pose: time stamp (s), pose (x, y, phi) and its 3 x 3 covariance."""

    stamp: float
    pose: tuple
    cov: tuple


def write_pose_document(path: str | os.PathLike, stamp: float, pose, cov) -> None:
    """Write the pose document atomically (temp file, fsync, rename, fsync of the folder)."""
    pose = [float(v) for v in pose]
    cov = np.asarray(cov, float).reshape(3, 3)
    if len(pose) != 3 or not (np.all(np.isfinite(pose)) and np.all(np.isfinite(cov)) and math.isfinite(stamp)):
        raise ValueError("pose document: stamp, pose (x, y, phi) and covariance must be finite")
    text = json.dumps({"format": "indoorpose-pose-1", "stamp": float(stamp), "x": pose[0], "y": pose[1],
                       "phi": pose[2], "cov": cov.tolist()})
    atomic_write_text(path, text)


def read_pose_document(path: str | os.PathLike) -> PoseRecordDoc:
    """Read and validate a pose document; a missing, corrupt or incomplete one raises FileFormatError."""
    src = os.fspath(path)
    if not os.path.exists(src):
        raise FileFormatError(f"{src}: no pose document")
    d = load_json_file(src, "pose document")
    if d.get("format") != "indoorpose-pose-1":
        raise FileFormatError(f"{src}: field format: expected 'indoorpose-pose-1'")
    try:
        pose = (float(d["x"]), float(d["y"]), float(d["phi"]))
        cov = np.asarray(d["cov"], float).reshape(3, 3)
        stamp = float(d["stamp"])
    except (KeyError, TypeError, ValueError) as e:
        raise FileFormatError(f"{src}: missing or bad field ({e})") from None
    if not (np.all(np.isfinite(pose)) and np.all(np.isfinite(cov)) and math.isfinite(stamp)):
        raise FileFormatError(f"{src}: non-finite values")
    return PoseRecordDoc(stamp, pose, tuple(map(tuple, cov)))


class PoseWriter:
    """Writes the pose document every ``period_s`` seconds and at :meth:`close` (shutdown)."""

    def __init__(self, path: str | os.PathLike, period_s: float = 1.0) -> None:
        self.path = os.fspath(path)
        self.period_s = float(period_s)
        self._last_write = -math.inf
        self._latest: tuple[float, Any, Any] | None = None
        self.n_writes = 0

    def update(self, stamp: float, pose, cov) -> bool:
        """Record the current pose; write if ``period_s`` has passed. Returns whether it wrote."""
        self._latest = (stamp, pose, cov)
        if stamp - self._last_write >= self.period_s:
            write_pose_document(self.path, stamp, pose, cov)
            self._last_write = stamp
            self.n_writes += 1
            return True
        return False

    def close(self) -> None:
        """Write the latest pose (shutdown)."""
        if self._latest is not None:
            write_pose_document(self.path, *self._latest)
            self.n_writes += 1


@dataclass(frozen=True)
class StartupConfig:
    """Start-up rules.

    Attributes
    ----------
    moved_threshold_m : float
        Seed: 10 cm between documented and UWB positions means the robot was moved.
    max_age_s : float
        An older document is not trusted.
    max_cov_m2 : float
        A document whose position covariance (trace of the 2 x 2 block) is larger is not trusted.
    """

    moved_threshold_m: float = 0.10
    max_age_s: float = 7 * 24 * 3600.0
    max_cov_m2: float = 0.25


@dataclass(frozen=True)
class StartupDecision:
    """Where the filter starts.

    Attributes
    ----------
    source : {"document", "uwb", "global"}
    pose : ndarray, shape (3,) or None
        None for a global start; phi is NaN when only the position is known.
    cov : ndarray, shape (3, 3) or None
    reason : str
    """

    source: str
    pose: NDArray[np.float64] | None
    cov: NDArray[np.float64] | None
    reason: str


def startup_pose(document: PoseRecordDoc | None, uwb_xy: NDArray | None, now: float,
                 config: StartupConfig | None = None) -> StartupDecision:
    """Decide the start (see the module notes).

    Parameters
    ----------
    document : PoseRecordDoc or None
        The pose document (None if missing or unreadable).
    uwb_xy : ndarray, shape (2,), or None
        The UWB position now (None if no fix).
    now : float
        Current time (s, the document's clock).
    config : StartupConfig
    """
    cfg = config or StartupConfig()
    doc_ok, why = document is not None, "no pose document"
    if document is not None:
        age = now - document.stamp
        pos_cov = float(np.trace(np.asarray(document.cov, float)[:2, :2]))
        if age > cfg.max_age_s:
            doc_ok, why = False, f"pose document {age / 3600:.1f} h old (limit {cfg.max_age_s / 3600:.1f} h)"
        elif age < 0:
            doc_ok, why = False, "pose document stamped in the future"
        elif pos_cov > cfg.max_cov_m2:
            doc_ok, why = False, f"pose document too uncertain (position variance {pos_cov:.2f} m^2)"
    uwb = None if uwb_xy is None else np.asarray(uwb_xy, float)
    if uwb is not None and not np.all(np.isfinite(uwb)):
        uwb = None
    usable = document if doc_ok else None
    if usable is not None and uwb is not None:
        d = float(np.hypot(*(uwb - np.asarray(usable.pose[:2]))))
        if d > cfg.moved_threshold_m:
            return StartupDecision("uwb", np.array([uwb[0], uwb[1], usable.pose[2]]), SEED_STARTUP_COV.copy(),
                                   f"moved while off: UWB {d:.2f} m from the documented position")
        return StartupDecision("document", np.array(usable.pose, float), np.asarray(usable.cov, float),
                               f"UWB agrees with the document ({d:.2f} m)")
    if usable is not None:
        return StartupDecision("document", np.array(usable.pose, float), np.asarray(usable.cov, float),
                               "no UWB fix; the documented pose is used")
    if uwb is not None:
        cov = SEED_STARTUP_COV.copy()
        cov[2, 2] = np.inf
        return StartupDecision("uwb", np.array([uwb[0], uwb[1], np.nan]), cov, f"{why}; UWB position, heading unknown")
    return StartupDecision("global", None, None, f"{why} and no UWB fix: global localization")
