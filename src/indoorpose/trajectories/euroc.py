"""EuRoC ground-truth CSV (``#timestamp [ns], p_RS_R_x [m], ..., q_RS_w [], q_RS_x [], ...``): nanosecond stamps,
the quaternion w first; columns after the eighth (velocities, biases) are ignored, as evo ignores them."""

from __future__ import annotations

import os

import numpy as np
from numpy.typing import ArrayLike, NDArray

from indoorpose._io import atomic_write_text
from indoorpose._io.text_files import read_text
from indoorpose.trajectories._rows import check_quaternions, data_lines, numbers
from indoorpose.trajectories.pose_track import poses_to_write

__all__ = ["EUROC_HEADER", "read_euroc_rows", "write_euroc"]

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

    t, p, R = poses_to_write(path, timestamps, positions, R_world_to_cam)
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(np.transpose(R, (0, 2, 1))).as_quat() if len(R) else np.zeros((0, 4))
    rows = [EUROC_HEADER] + [",".join([str(stamp_ns(ti)), *(f"{v:.9f}" for v in pi),
                                       *(f"{v:.9f}" for v in (qi[3], qi[0], qi[1], qi[2]))])
                             for ti, pi, qi in zip(t, p, q)]
    atomic_write_text(path, "\n".join(rows) + "\n")
    return len(rows) - 1


def read_euroc_rows(path, stamps_file=None) -> tuple[NDArray, NDArray, NDArray, NDArray, tuple[str, ...]]:
    """Stamps (s), positions, quaternions x y z w, line numbers and notes of a EuRoC file."""
    rows, lines = [], []
    for n, s in data_lines(path, read_text(path, "trajectory file")):
        rows.append(numbers(path, n, s, ",", 8, "t[ns], x, y, z, qw, qx, qy, qz"))
        lines.append(n)
    a = np.array(rows, float).reshape(-1, 8)
    ln = np.array(lines, np.int64)
    check_quaternions(path, a[:, 4:8], ln, "q_RS_w q_RS_x q_RS_y q_RS_z",
                       "EuRoC order is t[ns], x, y, z, qw, qx, qy, qz")
    # EuRoC: nanoseconds and w first (evo divides by 1e9 and rolls the quaternion the same way)
    return a[:, 0] / 1e9, a[:, 1:4], np.roll(a[:, 4:8], -1, axis=1), ln, ()
