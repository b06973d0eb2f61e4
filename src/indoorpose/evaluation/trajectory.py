"""Trajectories as TUM text files (``timestamp tx ty tz qx qy qz qw``) and EuRoC CSV files, readable by evo."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from indoorpose._io import FileFormatError, atomic_write_text, excerpt
from indoorpose._io.text_files import read_text

__all__ = ["Trajectory", "write_tum", "write_planar_tum", "write_euroc", "read_tum", "tum_line", "TUM_HEADER",
           "EUROC_HEADER"]


@dataclass(frozen=True)
class Trajectory:
    """Camera poses over time.

    Attributes
    ----------
    timestamps : ndarray, shape (N,)
        Seconds.
    positions : ndarray, shape (N, 3)
        Camera centres, world metres.
    R_world_to_cam : ndarray, shape (N, 3, 3)
    """

    timestamps: NDArray[np.float64]
    positions: NDArray[np.float64]
    R_world_to_cam: NDArray[np.float64]


TUM_HEADER = "# timestamp tx ty tz qx qy qz qw (camera to world)"


def tum_line(timestamp: float, position: ArrayLike, quaternion_xyzw: ArrayLike) -> str:
    """One TUM row: seconds, camera centre (m) and the camera-to-world quaternion (x y z w)."""
    return " ".join(f"{v:.9f}" for v in (timestamp, *np.ravel(position), *np.ravel(quaternion_xyzw)))


def write_tum(path: str | os.PathLike, timestamps: ArrayLike, positions: ArrayLike, R_world_to_cam: ArrayLike) -> int:
    """Write poses in TUM format (the camera's pose in the world, quaternion x y z w), atomically.

    Rows with a non-finite position (failed frames) are skipped; a non-finite timestamp is an error
    (evo and every TUM reader would reject the file).

    Parameters
    ----------
    path : path-like
    timestamps : array_like, shape (N,)
        Seconds.
    positions : array_like, shape (N, 3)
        Camera centres, world metres.
    R_world_to_cam : array_like, shape (N, 3, 3)

    Returns
    -------
    int
        Number of poses written.
    """
    t = np.asarray(timestamps, float).ravel()
    p = np.asarray(positions, float).reshape(-1, 3)
    R = np.asarray(R_world_to_cam, float).reshape(-1, 3, 3)
    if not (len(t) == len(p) == len(R)):
        raise ValueError(f"write_tum: {len(t)} timestamps, {len(p)} positions, {len(R)} rotations")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise ValueError(f"{path}: timestamps must be finite, row {int(bad[0])} is {t[bad[0]]} "
                         f"({bad.size} such row(s)); nothing written")
    ok = np.all(np.isfinite(p), axis=1) & np.all(np.isfinite(R.reshape(len(R), -1)), axis=1)
    lines = [TUM_HEADER]
    if np.any(ok):
        q = Rotation.from_matrix(np.transpose(R[ok], (0, 2, 1))).as_quat()
        lines += [tum_line(ti, pi, qi) for ti, pi, qi in zip(t[ok], p[ok], q)]
    atomic_write_text(path, "\n".join(lines) + "\n")
    return int(np.count_nonzero(ok))


def write_planar_tum(path: str | os.PathLike, timestamps: ArrayLike, xy: ArrayLike, phi: ArrayLike) -> int:
    """Write planar robot poses in TUM format (z = 0, rotation about z), atomically.

    Parameters
    ----------
    path : path-like
    timestamps : array_like, shape (N,)
        Seconds.
    xy : array_like, shape (N, 2)
        Positions, metres.
    phi : array_like, shape (N,)
        Headings, radians counter-clockwise from the x axis.

    Returns
    -------
    int
        Number of poses written.
    """
    p = np.asarray(xy, float).reshape(-1, 2)
    R_body_to_world = Rotation.from_euler("z", np.asarray(phi, float).reshape(-1, 1)).as_matrix()
    pos = np.column_stack([p, np.zeros(len(p))])
    return write_tum(path, timestamps, pos, np.transpose(R_body_to_world, (0, 2, 1)))


#: the first columns of EuRoC's ``state_groundtruth_estimate0/data.csv`` (the velocity and bias columns left out)
EUROC_HEADER = "#timestamp [ns], p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z []"


def write_euroc(path: str | os.PathLike, timestamps: ArrayLike, positions: ArrayLike, R_world_to_cam: ArrayLike) -> int:
    """Write poses in EuRoC's ground-truth CSV layout (nanosecond stamps, quaternion w first), atomically.

    Parameters
    ----------
    path : path-like
    timestamps : array_like, shape (N,)
        Seconds (written as integer nanoseconds).
    positions : array_like, shape (N, 3)
        Metres.
    R_world_to_cam : array_like, shape (N, 3, 3)
        Written as the body-to-world quaternion ``q_RS`` (w x y z).

    Returns
    -------
    int
        Number of poses written.
    """
    from indoorpose._io.bags import stamp_ns

    t = np.asarray(timestamps, float).ravel()
    p = np.asarray(positions, float).reshape(-1, 3)
    R = np.asarray(R_world_to_cam, float).reshape(-1, 3, 3)
    if not (len(t) == len(p) == len(R)) or not np.all(np.isfinite(t)):
        raise ValueError(f"{path}: {len(t)} stamps, {len(p)} positions, {len(R)} rotations; stamps must be finite")
    q = Rotation.from_matrix(np.transpose(R, (0, 2, 1))).as_quat() if len(R) else np.zeros((0, 4))
    rows = [EUROC_HEADER] + [",".join([str(stamp_ns(ti)), *(f"{v:.9f}" for v in pi),
                                       *(f"{v:.9f}" for v in (qi[3], qi[0], qi[1], qi[2]))])
                             for ti, pi, qi in zip(t, p, q)]
    atomic_write_text(path, "\n".join(rows) + "\n")
    return len(rows) - 1


def read_tum(path: str | os.PathLike) -> Trajectory:
    """Read a TUM trajectory file.

    Raises
    ------
    FileFormatError
        Naming the file and line of a malformed row.
    """
    rows = []
    text = read_text(path, "trajectory file")
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        try:
            vals = [float(v) for v in line.split()]
        except ValueError:
            raise FileFormatError(f"{path}: line {n}: not numbers") from None
        if len(vals) != 8:
            raise FileFormatError(f"{path}: line {n}: expected 8 values, got {len(vals)}")
        if not all(math.isfinite(v) for v in vals):
            raise FileFormatError(f"{path}: line {n}: values must be finite, got {excerpt(line.strip(), 120, False)}")
        norm = math.sqrt(sum(v * v for v in vals[4:8]))
        if not 0.5 < norm < 2.0:
            raise FileFormatError(f"{path}: line {n}: quaternion qx qy qz qw has norm {norm:.3g}; a rotation's is 1 "
                                  "(TUM order is t x y z qx qy qz qw)")
        rows.append(vals)
    a = np.array(rows, float).reshape(-1, 8)
    R_cam_to_world = Rotation.from_quat(a[:, 4:8]).as_matrix() if len(a) else np.zeros((0, 3, 3))
    return Trajectory(a[:, 0], a[:, 1:4], np.transpose(R_cam_to_world, (0, 2, 1)))
