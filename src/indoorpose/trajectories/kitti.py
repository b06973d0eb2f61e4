"""KITTI poses: 12 numbers a row, the 3 x 4 matrix ``[R | t]`` row by row (camera to world); stamps from a separate
file with one number a row (KITTI's ``times.txt``), else the row numbers 0, 1, 2, ... (two KITTI files are then
paired row by row, as evo's ``kitti`` command pairs them)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from indoorpose._io import FileFormatError
from indoorpose._io.text_files import read_text
from indoorpose.trajectories._rows import data_lines, numbers

__all__ = ["read_kitti_rows"]


def read_kitti_rows(path, stamps_file=None) -> tuple[NDArray, NDArray, NDArray, NDArray, tuple[str, ...]]:
    """Stamps, positions, quaternions x y z w, line numbers and notes of a KITTI file."""
    rows, lines = [], []
    for n, s in data_lines(path, read_text(path, "trajectory file")):
        rows.append(numbers(path, n, s, None, 12, "the 3 x 4 matrix [R | t] row by row"))
        lines.append(n)
    a = np.array(rows, float).reshape(-1, 3, 4)
    ln = np.array(lines, np.int64)
    R = a[:, :, :3]
    dev = np.abs(np.einsum("nij,nkj->nik", R, R) - np.eye(3)).max(axis=(1, 2)) if len(R) else np.zeros(0)
    bad = np.flatnonzero(~(dev < 1e-2))
    if len(bad):
        raise FileFormatError(f"{path}: line {int(ln[bad[0]])}: the left 3 x 3 block is not a rotation "
                              f"(|R R^T - I| = {dev[bad[0]]:.3g}); KITTI rows are [R | t] row by row")
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(R).as_quat() if len(R) else np.zeros((0, 4))
    if stamps_file is None:
        t = np.arange(len(a), dtype=float)
        notes: tuple[str, ...] = (
            f"{path}: KITTI poses without a stamps file: the row numbers 0-{len(a) - 1} are the stamps (the poses "
            "pair row by row with another file's; give the stamps with --stamps / --truth-stamps)",)
    else:
        vals, slines = [], []
        for n, s in data_lines(stamps_file, read_text(stamps_file, "stamps file")):
            vals.append(numbers(stamps_file, n, s, None, 1, "one time stamp in seconds")[0])
            slines.append(n)
        if len(vals) != len(a):
            raise FileFormatError(f"{stamps_file}: {len(vals)} stamps for the {len(a)} poses of {path}")
        t, notes = np.array(vals, float), ()
    return t, a[:, :, 3], q, ln, notes
