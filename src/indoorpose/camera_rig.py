"""A multi-camera rig: calibrated cameras with fixed extrinsics in a rig frame, and its YAML file.

The rig frame is x forward, y left, z up, metres; its origin is the point to be localized (e.g. the rig centre).
The file format is given in :mod:`indoorpose.localization.rig`, which localizes a rig; the simulator
(:mod:`indoorpose.sim.sites`) builds seed 002's three-camera rig [LCAV2017] from this module alone.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from numpy.typing import NDArray

from indoorpose._io import FileFormatError, atomic_write_text, load_yaml_file
from indoorpose.camera import Camera

__all__ = ["RigCamera", "CameraRig", "R_rig_to_cam_from_angles"]

# OpenCV camera axes (x right, y down, z forward) of a camera looking along rig +x with rig z up
_R_CAM_FROM_RIG_FORWARD = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


def R_rig_to_cam_from_angles(yaw_deg: float, pitch_deg: float = 0.0, roll_deg: float = 0.0) -> NDArray[np.float64]:
    """Rotation rig -> OpenCV camera frame for a camera looking at ``yaw`` (about z from x), ``pitch`` up.

    Parameters
    ----------
    yaw_deg, pitch_deg, roll_deg : float
        Degrees; roll turns the image about the optical axis (clockwise as seen by the camera).

    Returns
    -------
    ndarray, shape (3, 3)
    """
    y, p, r = (math.radians(v) for v in (yaw_deg, pitch_deg, roll_deg))
    Rz = np.array([[math.cos(y), -math.sin(y), 0.0], [math.sin(y), math.cos(y), 0.0], [0.0, 0.0, 1.0]])
    Ry = np.array([[math.cos(p), 0.0, -math.sin(p)], [0.0, 1.0, 0.0], [math.sin(p), 0.0, math.cos(p)]])
    Rroll = np.array([[math.cos(r), -math.sin(r), 0.0], [math.sin(r), math.cos(r), 0.0], [0.0, 0.0, 1.0]])
    # camera axes in the rig frame: forward-looking camera, then pitched up, then yawed
    R_cam_to_rig = Rz @ Ry @ _R_CAM_FROM_RIG_FORWARD.T
    return Rroll @ R_cam_to_rig.T


@dataclass(frozen=True)
class RigCamera:
    """One camera of a rig.

    Attributes
    ----------
    name : str
    camera : Camera
    R_rig_to_cam : ndarray, shape (3, 3)
    center_rig : ndarray, shape (3,)
        Camera centre in the rig frame, metres.
    """

    name: str
    camera: Camera
    R_rig_to_cam: NDArray[np.float64]
    center_rig: NDArray[np.float64]

    def pose_world(self, R_world_to_rig: NDArray[np.float64], rig_center: NDArray[np.float64]):
        """This camera's ``(R_world_to_cam (3, 3), camera_center_world (3,))`` for a rig pose."""
        return self.R_rig_to_cam @ R_world_to_rig, rig_center + R_world_to_rig.T @ self.center_rig

    def to_rig(self, points_cam: NDArray[np.float64]) -> NDArray[np.float64]:
        """Camera-frame points (N, 3) to the rig frame (N, 3)."""
        return points_cam @ self.R_rig_to_cam + self.center_rig


@dataclass(frozen=True)
class CameraRig:
    """Cameras with fixed extrinsics in a common rig frame.

    Attributes
    ----------
    cameras : tuple of RigCamera
    name : str
    """

    cameras: tuple
    name: str = "rig"

    def __post_init__(self) -> None:
        if not self.cameras:
            raise ValueError("a rig needs at least one camera")
        names = [c.name for c in self.cameras]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"camera names must be unique; repeated: {', '.join(sorted(dup))}")

    def __len__(self) -> int:
        return len(self.cameras)

    def __iter__(self):
        return iter(self.cameras)

    @property
    def names(self) -> list[str]:
        """Camera names in rig order."""
        return [c.name for c in self.cameras]

    def to_dict(self) -> dict:
        """The rig file's content, cameras inline."""
        return {
            "name": self.name,
            "cameras": [
                {"name": c.name, "camera": c.camera.to_dict(), "position": [float(v) for v in c.center_rig],
                 "R_rig_to_cam": [[float(v) for v in row] for row in c.R_rig_to_cam]}
                for c in self.cameras
            ],
        }

    def save(self, path: str | os.PathLike) -> None:
        """Write the rig file (cameras inline), atomically."""
        atomic_write_text(path, yaml.safe_dump(self.to_dict(), sort_keys=False))

    @classmethod
    def load(cls, path: str | os.PathLike) -> "CameraRig":
        """Read a rig file (see the module docstring).

        Raises
        ------
        FileFormatError
            Naming the file, the camera entry and the bad field.
        """
        path = Path(path)
        return cls.from_dict(load_yaml_file(path), str(path), base=path.parent)

    @classmethod
    def from_dict(cls, data: object, source: str = "rig", base: Path | None = None) -> "CameraRig":
        """Build a rig from parsed YAML; ``base`` resolves relative camera-file paths."""
        if not isinstance(data, dict) or not isinstance(data.get("cameras"), list) or not data["cameras"]:
            raise FileFormatError(f"{source}: expected a mapping with a non-empty 'cameras' list")
        cams = []
        for i, entry in enumerate(data["cameras"]):
            where = f"{source}: cameras[{i}]"
            if not isinstance(entry, dict):
                raise FileFormatError(f"{where}: expected a mapping")
            name = str(entry.get("name", f"cam{i}"))
            where = f"{where} ({name})"
            cam_node = entry.get("camera")
            try:
                if isinstance(cam_node, str):
                    cpath = Path(cam_node)
                    if not cpath.is_absolute() and base is not None:
                        cpath = base / cpath
                    camera = Camera.load(cpath)
                elif isinstance(cam_node, dict):
                    camera = Camera(cam_node["fx"], cam_node["fy"], cam_node["cx"], cam_node["cy"],
                                    tuple(cam_node.get("dist") or ()), cam_node.get("width"), cam_node.get("height"))
                    camera.check_distortion()
                else:
                    raise FileFormatError(f"{where}: field camera: expected a camera file path or a mapping")
            except KeyError as exc:
                raise FileFormatError(f"{where}: field camera: missing {exc.args[0]}") from exc
            except FileFormatError as exc:
                raise FileFormatError(f"{where}: field camera: {exc}") from exc
            except (ValueError, TypeError) as exc:
                raise FileFormatError(f"{where}: field camera: {exc}") from exc
            try:
                pos = np.asarray(entry.get("position", [0.0, 0.0, 0.0]), dtype=float)
            except (ValueError, TypeError) as exc:
                raise FileFormatError(f"{where}: field position: {exc}") from exc
            if pos.shape != (3,) or not np.all(np.isfinite(pos)):
                raise FileFormatError(f"{where}: field position: expected 3 finite numbers")
            if "R_rig_to_cam" in entry:
                try:
                    R = np.asarray(entry["R_rig_to_cam"], dtype=float)
                except (ValueError, TypeError) as exc:
                    raise FileFormatError(f"{where}: field R_rig_to_cam: {exc}") from exc
                if R.shape != (3, 3) or not np.all(np.isfinite(R)):
                    raise FileFormatError(f"{where}: field R_rig_to_cam: expected a 3 x 3 matrix")
                if np.max(np.abs(R @ R.T - np.eye(3))) > 1e-6 or np.linalg.det(R) < 0:
                    raise FileFormatError(f"{where}: field R_rig_to_cam: not a rotation matrix")
            else:
                try:
                    R = R_rig_to_cam_from_angles(float(entry.get("yaw_deg", 0.0)), float(entry.get("pitch_deg", 0.0)),
                                                 float(entry.get("roll_deg", 0.0)))
                except (ValueError, TypeError) as exc:
                    raise FileFormatError(f"{where}: yaw_deg/pitch_deg/roll_deg must be numbers ({exc})") from exc
            cams.append(RigCamera(name, camera, R, pos))
        try:
            return cls(tuple(cams), str(data.get("name", "rig")))
        except ValueError as exc:
            raise FileFormatError(f"{source}: {exc}") from exc
