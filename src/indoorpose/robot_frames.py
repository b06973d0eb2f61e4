"""The robot's frames as REP 105 names them (``map -> odom -> base_link -> camera_optical_frame``), the robot file
(``--robot robot.yaml``) that says where the camera sits on the base, and the transforms between a camera fix and
what a ROS robot publishes.

A camera fix is the optical frame's pose in the map (x right, y down, z forward: REP 103's ``_optical``
convention). With a robot file it becomes base_link's pose in the map, the covariance carried through the
transform (:func:`base_pose`); with odometry (``odom -> base_link`` on ``/tf``) the transform to publish is
``map -> odom`` (:func:`map_to_odom`), so that ``map -> odom -> base_link`` composes to the fix, as AMCL does.

Covariances are 6x6 in ROS order: x, y, z (m), then the rotation about the map's fixed x, y, z axes (rad), a small
rotation applied on the left of the body-to-map rotation.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from indoorpose._io.errors import FileFormatError
from indoorpose._io.yaml_files import load_yaml_file
from indoorpose.geometry import matrix_from_quaternion, quaternion_from_matrix

__all__ = ["RobotFrames", "Pose", "FixOutput", "fix_output", "static_transforms", "base_pose", "map_to_odom",
           "compose", "invert", "TF_MODES"]

#: --tf: publish map -> odom (odometry on /tf), map -> base (no odometry), or no transform
TF_MODES = ("map-odom", "map-base", "none")
_KEYS = {"map_frame", "odom_frame", "base_frame", "camera_frame", "base_to_camera"}


@dataclass(frozen=True)
class Pose:
    """A rigid transform: the child frame's pose in the parent frame (``p_parent = R @ p_child + t``).

    Attributes
    ----------
    t : ndarray, shape (3,)
        Metres.
    R : ndarray, shape (3, 3)
    """

    t: NDArray[np.float64]
    R: NDArray[np.float64]

    @property
    def quaternion(self) -> NDArray[np.float64]:
        """x, y, z, w."""
        return quaternion_from_matrix(self.R)

    @classmethod
    def from_quaternion(cls, t: ArrayLike, q: ArrayLike) -> "Pose":
        """From a translation (3,) and a quaternion x, y, z, w."""
        return cls(np.asarray(t, float).reshape(3), matrix_from_quaternion(q))


def compose(a: Pose, b: Pose) -> Pose:
    """``a * b``: b's child in a's parent."""
    return Pose(a.R @ b.t + a.t, a.R @ b.R)


def invert(a: Pose) -> Pose:
    """The inverse transform."""
    return Pose(-a.R.T @ a.t, a.R.T)


@dataclass(frozen=True)
class RobotFrames:
    """The frame names and the camera's mounting.

    Parameters
    ----------
    map_frame, odom_frame, base_frame : str
        REP 105 names (defaults ``map``, ``odom``, ``base_link``).
    camera_frame : str, optional
        The camera's optical frame; None: the image's ``header.frame_id`` when there is one, else
        ``camera_optical_frame``.
    base_to_camera : Pose, optional
        The camera (optical frame) pose in the base frame; None: no robot file (poses are the optical frame's),
        or live, from ``/tf_static``.
    source : str
        Where the frames came from (the robot file, or "defaults").
    """

    map_frame: str = "map"
    odom_frame: str = "odom"
    base_frame: str = "base_link"
    camera_frame: str | None = None
    base_to_camera: Pose | None = field(default=None, compare=False)
    source: str = "defaults"

    def __post_init__(self) -> None:
        names = [self.map_frame, self.odom_frame, self.base_frame] + ([self.camera_frame] if self.camera_frame else [])
        for n in names:
            if not isinstance(n, str) or not n or n.startswith("/") or " " in n:
                raise ValueError(f"{self.source}: frame name {n!r} is not a tf2 frame id (no leading /, no spaces)")
        if len(set(names)) != len(names):
            raise ValueError(f"{self.source}: frame names must differ, got {names}")

    def camera(self, header_frame: str = "") -> str:
        """The camera's frame: ``camera_frame``, else the image's ``header_frame``, else ``camera_optical_frame``."""
        return self.camera_frame or header_frame or "camera_optical_frame"

    @classmethod
    def load(cls, path: str | os.PathLike) -> "RobotFrames":
        """Read a robot file (YAML: the frame names and ``base_to_camera: {translation: [x, y, z], rotation:
        [x, y, z, w]}``, the camera's optical frame in the base frame).

        Raises
        ------
        FileFormatError
            Unknown keys, a translation or rotation of the wrong length or not finite, a zero quaternion: the file
            and the field named.
        """
        data = load_yaml_file(path)
        if not isinstance(data, dict):
            raise FileFormatError(f"{path}: a robot file is a mapping of {', '.join(sorted(_KEYS))}")
        unknown = set(data) - _KEYS
        if unknown:
            raise FileFormatError(f"{path}: unknown field(s) {', '.join(sorted(map(str, unknown)))} (known: "
                                  f"{', '.join(sorted(_KEYS))})")
        mount = None
        if data.get("base_to_camera") is not None:
            b = data["base_to_camera"]
            if not isinstance(b, dict) or set(b) - {"translation", "rotation"} or "translation" not in b:
                raise FileFormatError(f"{path}: field base_to_camera: give {{translation: [x, y, z], rotation: "
                                      "[x, y, z, w]}}")
            t = _vector(b["translation"], 3, f"{path}: field base_to_camera.translation")
            q = _vector(b.get("rotation", [0, 0, 0, 1]), 4, f"{path}: field base_to_camera.rotation")
            n = np.linalg.norm(q)
            if abs(n - 1) > 1e-3:
                raise FileFormatError(f"{path}: field base_to_camera.rotation: a quaternion x y z w of norm 1, got "
                                      f"norm {n:.6g}")
            mount = Pose.from_quaternion(t, q)
        kw = {k: data[k] for k in ("map_frame", "odom_frame", "base_frame", "camera_frame") if data.get(k) is not None}
        for k, v in kw.items():
            if not isinstance(v, str):
                raise FileFormatError(f"{path}: field {k}: a frame name, got {v!r}")
        try:
            return cls(base_to_camera=mount, source=str(path), **kw)
        except ValueError as exc:
            raise FileFormatError(str(exc)) from None


def _vector(value, n: int, where: str) -> NDArray[np.float64]:
    try:
        v = np.asarray(value, float)
    except (TypeError, ValueError):
        raise FileFormatError(f"{where}: {n} numbers, got {value!r}") from None
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise FileFormatError(f"{where}: {n} finite numbers, got {value!r}")
    return v


def base_pose(camera_in_map: Pose, covariance: ArrayLike, base_to_camera: Pose) -> tuple[Pose, NDArray[np.float64]]:
    """base_link's pose in the map from the camera's, and its covariance.

    ``T_map_base = T_map_cam T_cam_base``. A left perturbation (dp, dth) of the camera pose moves the base by
    ``dp + dth x (p_base - p_cam)`` and turns it by ``dth``, so ``C_base = J C_cam J^T`` with
    ``J = [[I, -[p_base - p_cam]x], [0, I]]``.

    Parameters
    ----------
    camera_in_map : Pose
    covariance : array_like, shape (6, 6)
        ROS order; NaN entries (unknown) stay unknown where they reach.
    base_to_camera : Pose

    Returns
    -------
    Pose, ndarray (6, 6)
    """
    base = compose(camera_in_map, invert(base_to_camera))
    a = base.t - camera_in_map.t
    J = np.eye(6)
    # skew(a): skew(a) @ w = a x w; the base moves by dth x a = -a x dth
    J[:3, 3:] = -np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    C = np.asarray(covariance, float).reshape(6, 6)
    return base, J @ C @ J.T


def map_to_odom(base_in_map: Pose, base_in_odom: Pose) -> Pose:
    """The ``map -> odom`` transform that makes ``map -> odom -> base_link`` equal the fix:
    ``T_map_odom = T_map_base T_odom_base^-1``."""
    return compose(base_in_map, invert(base_in_odom))


@dataclass(frozen=True)
class FixOutput:
    """What one camera fix becomes on a robot's topics.

    Attributes
    ----------
    pose : Pose
        ``body``'s pose in the map (base_link's with a mounting, else the optical frame's).
    covariance : ndarray, shape (6, 6)
        Of ``pose``, ROS order.
    body : str
        The frame ``pose`` is of.
    transforms : list of (parent, child, Pose)
        For ``/tf``: ``map -> odom`` (mode ``map-odom``), ``map -> body`` (``map-base``), none (``none``).
    """

    pose: Pose
    covariance: NDArray[np.float64]
    body: str
    transforms: list


def fix_output(camera_in_map: Pose, covariance: ArrayLike, frames: RobotFrames, camera_frame: str,
               tf_mode: str = "map-base", base_in_odom: Pose | None = None) -> FixOutput:
    """The pose, covariance and transforms to publish for one camera fix.

    Parameters
    ----------
    camera_in_map : Pose
        The optical frame in the map.
    covariance : array_like, shape (6, 6)
    frames : RobotFrames
        With ``base_to_camera``: the fix is base_link's; without: the optical frame's (``camera_frame``).
    camera_frame : str
    tf_mode : {"map-odom", "map-base", "none"}
    base_in_odom : Pose, optional
        ``odom -> base_link`` at the image's stamp; needed for ``map-odom``.

    Raises
    ------
    ValueError
        An unknown mode, or ``map-odom`` without a mounting or without ``base_in_odom``.
    """
    if tf_mode not in TF_MODES:
        raise ValueError(f"--tf must be one of {', '.join(TF_MODES)}, got {tf_mode!r}")
    C = np.asarray(covariance, float).reshape(6, 6)
    if frames.base_to_camera is not None:
        pose, C = base_pose(camera_in_map, C, frames.base_to_camera)
        body = frames.base_frame
    else:
        pose, body = camera_in_map, camera_frame
    transforms = []
    if tf_mode == "map-odom":
        if frames.base_to_camera is None or base_in_odom is None:
            raise ValueError("--tf map-odom needs the camera's mounting (--robot, or base -> camera on /tf_static) "
                             "and odom -> base on /tf")
        transforms.append((frames.map_frame, frames.odom_frame, map_to_odom(pose, base_in_odom)))
    elif tf_mode == "map-base":
        transforms.append((frames.map_frame, body, pose))
    return FixOutput(pose, C, body, transforms)


def static_transforms(frames: RobotFrames, camera_frame: str) -> list:
    """``/tf_static``: ``base_link -> camera`` from the mounting (none without one)."""
    if frames.base_to_camera is None:
        return []
    return [(frames.base_frame, camera_frame, frames.base_to_camera)]
