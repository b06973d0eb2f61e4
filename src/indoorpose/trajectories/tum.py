"""TUM trajectories (``t tx ty tz qx qy qz qw``, space separated, ``#`` comments; the camera-to-world pose, as the
TUM RGB-D benchmark and evo write them): reader and writers."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from indoorpose._io import atomic_write_text
from indoorpose._io.text_files import read_text
from indoorpose.trajectories._rows import check_quaternions, data_lines, numbers
from indoorpose.trajectories.pose_track import PoseTrack, poses_to_write, stamp_notes

__all__ = ["TUM_HEADER", "tum_line", "read_tum", "read_tum_rows", "write_tum", "write_planar_tum"]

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
    t, p, R = poses_to_write(path, timestamps, positions, R_world_to_cam)
    ok = np.all(np.isfinite(p), axis=1) & np.all(np.isfinite(R.reshape(len(R), -1)), axis=1)
    lines = [TUM_HEADER]
    if np.any(ok):
        from scipy.spatial.transform import Rotation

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
    from scipy.spatial.transform import Rotation

    R_body_to_world = Rotation.from_euler("z", np.asarray(phi, float).reshape(-1, 1)).as_matrix()
    pos = np.column_stack([p, np.zeros(len(p))])
    return write_tum(path, timestamps, pos, np.transpose(R_body_to_world, (0, 2, 1)))


def read_tum_rows(path, stamps_file=None) -> tuple[NDArray, NDArray, NDArray, NDArray, tuple[str, ...]]:
    """Stamps (N,), positions (N, 3), quaternions x y z w (N, 4), line numbers (N,) and notes of a TUM file."""
    rows, lines = [], []
    for n, s in data_lines(path, read_text(path, "trajectory file")):
        rows.append(numbers(path, n, s, None, 8, "t x y z qx qy qz qw"))
        lines.append(n)
    a = np.array(rows, float).reshape(-1, 8)
    ln = np.array(lines, np.int64)
    check_quaternions(path, a[:, 4:8], ln, "qx qy qz qw", "TUM order is t x y z qx qy qz qw")
    return a[:, 0], a[:, 1:4], a[:, 4:8], ln, ()




def read_tum(path: str | os.PathLike, name: str | None = None) -> PoseTrack:
    """Read a TUM trajectory file.

    Raises
    ------
    FileFormatError
        Naming the file and line of a malformed row (not 8 numbers, not finite, a quaternion of norm far from 1).
    """
    t, p, q, lines, notes = read_tum_rows(path)
    return PoseTrack(name or Path(path).stem, t, p, q, str(path), notes + stamp_notes(path, t, lines))
