"""What one frame tells the map check: its camera pose and covariance, each mapped marker's observations with the
weight the resection gave them, and the markers detected that the map does not hold.

Built from a :class:`~indoorpose.localization.localize.LocateResult` (``track``, ``locate``, the demo) or from a
JSON-lines
record of an earlier ``track`` run (which carries the frame's detections).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from indoorpose.camera import Camera
from indoorpose.geometry import pose_covariance_ros_from_pok
from indoorpose.localization.localize import LocateResult
from indoorpose.markers.detection import Detection
from indoorpose.markers.families import is_coded

__all__ = ["FrameEvidence", "evidence_from_result", "evidence_from_record", "POINT_NAMES"]

#: the observation names of a marker's points, in the order of its corners
POINT_NAMES = ("TL", "TR", "BR", "BL")


@dataclass
class FrameEvidence:
    """One frame, as the map check uses it.

    Attributes
    ----------
    index : int
        The frame's index in its source.
    name : str
    ok : bool
        A pose was found.
    full_search : bool
        The whole image was searched (a marker anywhere in view could have been found), not only regions
        around the map's predicted markers.
    R_world_to_cam : ndarray, shape (3, 3)
    camera_center : ndarray, shape (3,)
        World metres.
    covariance : ndarray, shape (6, 6)
        Of the pose, ROS ``PoseWithCovariance`` order (world position m, rotation about the world axes rad).
    keys : list of (family, id)
        The marker of each resection observation.
    points : list of str
        Which point of it (``TL`` ... ``BL``, ``center``).
    observed : ndarray, shape (n, 2)
        The observations, ideal pixels (distortion removed).
    weights : ndarray, shape (n,)
        The resection's final weight of each.
    detected : set of (family, id)
        Every marker detected in the frame, mapped or not.
    others : dict
        ``(family, id) -> ndarray (4, 2)`` corners, or ``(1, 2)`` centre for a coded target, ideal pixels: the
        detections the resection did not use (markers the map does not hold, or every marker of a failed frame).
    """

    index: int
    name: str
    ok: bool
    full_search: bool
    R_world_to_cam: NDArray[np.float64] = field(default_factory=lambda: np.full((3, 3), np.nan))
    camera_center: NDArray[np.float64] = field(default_factory=lambda: np.full(3, np.nan))
    covariance: NDArray[np.float64] = field(default_factory=lambda: np.full((6, 6), np.nan))
    keys: list = field(default_factory=list)
    points: list = field(default_factory=list)
    observed: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))
    weights: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    detected: set = field(default_factory=set)
    others: dict = field(default_factory=dict)


def evidence_from_result(result: LocateResult, camera: Camera, index: int = 0, full_search: bool = True
                         ) -> FrameEvidence:
    """The evidence of one localized frame (resection method).

    Parameters
    ----------
    result : LocateResult
    camera : Camera
        The camera the detections were made with (their pixels are undistorted through it).
    index : int
    full_search : bool
        False for a frame whose markers were searched only around their predicted places (tracking).
    """
    res = result.resection if result.ok and result.ranging is None else None
    if res is None:
        return _evidence(index, result.image, False, full_search, result.detections, camera, None, None, None, [],
                         None)
    return _evidence(index, result.image, True, full_search, result.detections, camera, res.R_world_to_cam,
                     res.camera_center, result.pose_covariance(), result.observation_labels, res.weights)


def evidence_from_record(record: dict, camera: Camera, where: str = "record") -> FrameEvidence:
    """The evidence of one JSON-lines record of ``indoorpose track --out run.jsonl``.

    Raises
    ------
    ValueError
        When the record lacks what the check needs (its detections: a run of an older version), naming ``where``.
    """
    if "detections" not in record:
        raise ValueError(f"{where}: no 'detections' (a track run of indoorpose before 0.35 did not record them; "
                         "track the source again, or give the source itself)")
    try:
        dets = [Detection(str(d["family"]), int(d["id"]), np.asarray(d["corners"], float).reshape(4, 2),
                          np.asarray(d["center"], float).reshape(2), "record") for d in record["detections"]]
        ok = record.get("status") == "ok" and record.get("method", "resection") == "resection"
        R = C = cov = w = None
        labels: list = []
        if ok:
            R = np.asarray(record["R_world_to_cam"], float).reshape(3, 3)
            C = np.asarray(record["camera_center"], float).reshape(3)
            cov = pose_covariance_ros_from_pok(np.asarray(record["covariance"], float).reshape(6, 6),
                                               np.asarray(record["angles_phi_omega_kappa"], float))
            obs = record["observations"]
            labels = [(str(o["family"]), int(o["id"]), str(o["point"])) for o in obs]
            w = np.array([float(o["weight"]) for o in obs])
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{where}: not a track record with a pose and its detections ({exc})") from None
    return _evidence(int(record.get("frame", 0)), str(record.get("image", where)), ok,
                     record.get("detection", "full") != "tracked", dets, camera, R, C, cov, labels, w)


def _evidence(index, name, ok, full_search, detections, camera, R, C, cov, labels, weights) -> FrameEvidence:
    by_key: dict = {}
    for d in detections:
        by_key.setdefault((d.family, d.id), d)
    ev = FrameEvidence(index, name, bool(ok and cov is not None and np.all(np.isfinite(cov))), full_search)
    ev.detected = set(by_key)
    pixels, where = [], []
    if ev.ok:
        for fam, mid, pt in labels:
            d = by_key.get((fam, mid))
            if d is None:
                continue
            pixels.append(d.center if pt == "center" else d.corners[POINT_NAMES.index(pt)])
            where.append(("used", (fam, mid), pt))
    mapped = {(f, i) for f, i, _ in labels}
    for key, d in by_key.items():
        if key not in mapped:
            if is_coded(key[0]):
                pixels.append(d.center)
                where.append(("new", key, "center"))
            else:
                pixels.extend(d.corners)
                where.extend(("new", key, p) for p in POINT_NAMES)
    ideal = camera.undistort_points(np.asarray(pixels, float).reshape(-1, 2)) if pixels else np.zeros((0, 2))
    if ev.ok:
        ev.R_world_to_cam = np.asarray(R, float)
        ev.camera_center = np.asarray(C, float)
        ev.covariance = np.asarray(cov, float)
        n = sum(1 for w in where if w[0] == "used")
        ev.keys = [w[1] for w in where[:n]]
        ev.points = [w[2] for w in where[:n]]
        ev.observed = ideal[:n]
        wt = {lab: float(x) for lab, x in zip(labels, np.asarray(weights, float))}
        ev.weights = np.array([wt[(k[0], k[1], p)] for k, p in zip(ev.keys, ev.points)])
    rows: dict = {}
    for (kind, key, _), uv in zip(where, ideal):
        if kind == "new":
            rows.setdefault(key, []).append(uv)
    ev.others = {k: np.asarray(v, float) for k, v in rows.items()}
    return ev
