"""CSV trajectories with a header (ours, ``indoorpose track --out x.csv``): a time column, ``x y z`` (or ``x_m y_m
z_m``, ``tx ty tz``) and optionally ``qx qy qz qw``; empty positions are frames that failed."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from indoorpose._io import FileFormatError, csv_header, csv_rows, excerpt
from indoorpose._io.text_files import read_text

__all__ = ["TRACK_CSV_HEADER", "read_csv_rows"]

#: the columns ``track --out x.csv`` writes
TRACK_CSV_HEADER = ["t", "frame", "name", "status", "reason", "x_m", "y_m", "z_m", "qx", "qy", "qz", "qw",
                    "std_x_m", "std_y_m", "std_z_m", "n_markers"]
_TIME_COLUMNS = ("t", "timestamp", "time", "stamp", "t_s")
_XYZ_COLUMNS = (("x", "y", "z"), ("x_m", "y_m", "z_m"), ("tx", "ty", "tz"))


def _columns(names: list[str], path) -> tuple[str, list[str], list[str] | None]:
    """The time column, the position columns and the quaternion columns (None) of a CSV header."""
    tcol = next((c for c in _TIME_COLUMNS if c in names), None)
    xyz = next((list(c) for c in _XYZ_COLUMNS if all(k in names for k in c)), None)
    qcols = ["qx", "qy", "qz", "qw"] if all(k in names for k in ("qx", "qy", "qz", "qw")) else None
    if tcol is None or xyz is None:
        raise FileFormatError(f"{path}: CSV needs a time column ({', '.join(_TIME_COLUMNS)}) and x, y, z (or "
                              f"x_m, y_m, z_m or tx, ty, tz); it has {', '.join(names) or 'no header'} (EuRoC files "
                              "start with '#timestamp [ns], p_RS_R_x [m], ...')")
    return tcol, xyz, qcols


def _pose(row: dict, path, n: int, xyz: list[str], qcols: list[str] | None) -> tuple[list[float], list[float]]:
    """A row's position and quaternion (NaN for a failed frame's empty position, or a missing quaternion)."""
    vals: list[Any] = [row.get(c) for c in xyz]
    if all(v in ("", None) for v in vals):
        return [np.nan] * 3, [np.nan] * 4  # a failed frame
    try:
        p = [float(v) for v in vals]
    except (TypeError, ValueError):
        raise FileFormatError(f"{path}: line {n}: position {vals} is not three numbers") from None
    qv: list[Any] = [row.get(c) for c in qcols] if qcols else []
    try:
        q = [float(v) for v in qv] if qv and all(v not in ("", None) for v in qv) else [np.nan] * 4
    except (TypeError, ValueError):
        raise FileFormatError(f"{path}: line {n}: quaternion {qv} is not four numbers") from None
    return p, q


def read_csv_rows(path, stamps_file=None) -> tuple[NDArray, NDArray, NDArray | None, None, tuple[str, ...]]:
    """Stamps, positions, quaternions (None without qx qy qz qw), no line numbers, no notes, of a CSV file."""
    f = read_text(path, "trajectory file").splitlines(keepends=True)
    rows = csv_rows((line for line in f if not line.lstrip().startswith("#")), str(path))
    names = csv_header(next(rows, (1, []))[1], str(path))
    tcol, xyz, qcols = _columns(names, path)
    t, p, q = [], [], []
    for n, values in rows:
        row = dict(zip(names, values))
        try:
            t.append(float(row[tcol]))
        except (TypeError, ValueError, KeyError):
            raise FileFormatError(f"{path}: line {n}: field {tcol}: not a number: {excerpt(row.get(tcol))}") from None
        pi, qi = _pose(row, path, n, xyz, qcols)
        p.append(pi)
        q.append(qi)
    quats = np.array(q, float).reshape(-1, 4) if qcols else None
    return np.array(t, float), np.array(p, float).reshape(-1, 3), quats, None, ()
