"""Trajectory files for ``indoorpose evaluate``, read as evo reads them.

Formats (told apart by suffix and content, :func:`sniff_format`):

- **TUM** (``t x y z qx qy qz qw``, space separated, ``#`` comments): the TUM RGB-D benchmark's and evo's.
  Stamps are kept in file order, repeated or going back in time as they are (the benchmark's own ground
  truth has both); :class:`PoseTrack.notes` says how many, and the association handles them as evo's does.
- **EuRoC** CSV (``#timestamp [ns], p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [],
  q_RS_z [], ...``): nanoseconds, quaternion w first; the columns after the eighth (velocities, biases) are
  ignored, as evo ignores them.
- **KITTI** poses (12 numbers a row: the 3 x 4 matrix ``[R | t]``, row by row, camera to world): stamps from a
  separate file with one number a row (KITTI's ``times.txt``), else the row numbers 0, 1, 2, ... (two KITTI
  files are then paired row by row, as evo's ``kitti`` command pairs them).
- **CSV** with a header (ours, ``indoorpose track --out x.csv``): a time column (``t``, ``timestamp``, ``time``,
  ``stamp``, ``t_s``), ``x y z`` / ``x_m y_m z_m`` / ``tx ty tz``, and optionally ``qx qy qz qw``; empty
  positions are frames that failed.
- **JSON lines** (ours): ``t``, ``camera_center`` (null when the frame failed), ``quaternion_xyzw``.
- **ROS bags** (:mod:`indoorpose.evaluation.bag_poses`).

Quaternions are x y z w, the body's (camera's) orientation in the world: a TUM row is the camera-to-world pose.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from indoorpose._io import FileFormatError, csv_header, csv_rows, excerpt
from indoorpose._io.json_files import json_line
from indoorpose._io.text_files import read_text

__all__ = ["PoseTrack", "POSE_FORMATS", "BAG_SUFFIXES", "sniff_format", "read_poses", "stamp_notes"]

POSE_FORMATS = ("tum", "euroc", "kitti", "csv", "jsonl", "bag")
BAG_SUFFIXES = (".bag", ".db3", ".mcap")
_TIME_COLUMNS = ("t", "timestamp", "time", "stamp", "t_s")
_XYZ_COLUMNS = (("x", "y", "z"), ("x_m", "y_m", "z_m"), ("tx", "ty", "tz"))


@dataclass(frozen=True)
class PoseTrack:
    """Time-stamped poses of one file or topic, in the file's order.

    Attributes
    ----------
    name : str
    stamps : ndarray, shape (N,)
        Seconds, in file order (not necessarily increasing: see ``notes``).
    positions : ndarray, shape (N, 3)
        Metres; NaN rows are frames without a pose (failed).
    quaternions_xyzw : ndarray, shape (N, 4), or None
        The body's orientation in the world (body to world), x y z w; None when the file has none (a CSV
        without ``qx qy qz qw``); NaN rows where a frame has a position but no orientation.
    source : str
        The file (and topic) it came from.
    notes : tuple of str
        What the reader did that a user should know (repeated stamps, stamps from row numbers).
    """

    name: str
    stamps: NDArray[np.float64]
    positions: NDArray[np.float64]
    quaternions_xyzw: NDArray[np.float64] | None = None
    source: str = ""
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        n = len(self.stamps)
        if self.positions.shape != (n, 3):
            raise ValueError(f"{self.name}: {n} stamps but positions of shape {self.positions.shape}")
        if self.quaternions_xyzw is not None and self.quaternions_xyzw.shape != (n, 4):
            raise ValueError(f"{self.name}: {n} stamps but quaternions of shape {self.quaternions_xyzw.shape}")

    @property
    def n_failed(self) -> int:
        """Frames without a pose."""
        return int(np.count_nonzero(~self.has_pose))

    @property
    def has_pose(self) -> NDArray[np.bool_]:
        """(N,) frames with a finite position."""
        return np.all(np.isfinite(self.positions), axis=1)

    @property
    def has_orientation(self) -> bool:
        """Whether every frame with a position also has an orientation."""
        q = self.quaternions_xyzw
        return q is not None and bool(np.all(np.isfinite(q[self.has_pose])))

    def rotations(self) -> NDArray[np.float64]:
        """(N, 3, 3) body-to-world rotation matrices (NaN where there is no orientation).

        Raises
        ------
        ValueError
            The track has no orientations.
        """
        if self.quaternions_xyzw is None:
            raise ValueError(f"{self.name}: no orientations in {self.source or 'the track'}")
        q = self.quaternions_xyzw
        out = np.full((len(q), 3, 3), np.nan)
        ok = np.all(np.isfinite(q), axis=1)
        if np.any(ok):
            out[ok] = Rotation.from_quat(q[ok]).as_matrix()
        return out

    def select(self, index: NDArray[np.int64]) -> "PoseTrack":
        """The poses at ``index`` (in that order)."""
        q = None if self.quaternions_xyzw is None else self.quaternions_xyzw[index]
        return PoseTrack(self.name, self.stamps[index], self.positions[index], q, self.source, self.notes)


def stamp_notes(path, stamps: NDArray[np.float64], lines: NDArray[np.int64] | None = None) -> tuple[str, ...]:
    """Say how many stamps repeat the one before and how many go back in time (the first of each by line).

    Raises
    ------
    FileFormatError
        No poses, or a stamp that is not finite.
    """
    if len(stamps) == 0:
        raise FileFormatError(f"{path}: no poses")
    bad = np.flatnonzero(~np.isfinite(stamps))
    if len(bad):
        where = f"line {int(lines[bad[0]])}" if lines is not None else f"row {int(bad[0]) + 1}"
        raise FileFormatError(f"{path}: {where}: the time stamp is not a finite number")
    d = np.diff(stamps)
    notes = []
    for what, idx in (("repeat the stamp before them", np.flatnonzero(d == 0)),
                      ("go back in time", np.flatnonzero(d < 0))):
        if len(idx):
            where = f"line {int(lines[idx[0] + 1])}" if lines is not None else f"row {int(idx[0]) + 2}"
            notes.append(f"{path}: {len(idx)} of {len(stamps)} poses {what} (the first at {where}); kept in file "
                         "order and associated as evo does")
    return tuple(notes)


def sniff_format(path: str | os.PathLike) -> str:
    """The pose format of ``path``: ``bag`` by suffix or folder, ``jsonl`` by suffix, else by content.

    Raises
    ------
    FileFormatError
        The content fits no format: the message names the first data line.
    """
    p = Path(path)
    if p.is_dir() or p.suffix.lower() in BAG_SUFFIXES:
        return "bag"
    if p.suffix.lower() in (".jsonl", ".json"):
        return "jsonl"
    if not p.is_file():
        raise FileFormatError(f"{p}: no such file")
    with open(p, "rb") as f:
        head = f.read(65536).decode("utf-8", errors="replace").lstrip("\ufeff").splitlines()
    for n, line in enumerate(head, 1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            low = s.lower()
            if "," in s and ("timestamp" in low or "p_rs_r_x" in low):
                return "euroc"
            continue
        fields = s.split(",") if "," in s else s.split()
        try:
            [float(v) for v in fields]
        except ValueError:
            return "csv"  # a header line with names
        if "," in s:
            if len(fields) >= 8:
                return "euroc"
            break
        if len(fields) == 8:
            return "tum"
        if len(fields) == 12:
            return "kitti"
        raise FileFormatError(f"{p}: line {n}: {len(fields)} numbers; a TUM row has 8 (t x y z qx qy qz qw), a "
                              "KITTI row 12 (the 3 x 4 pose matrix)")
    raise FileFormatError(f"{p}: no poses (not TUM, KITTI, EuRoC or a CSV with a header)")


def _numbers(path, n: int, line: str, sep: str | None, count: int, what: str) -> list[float]:
    fields = line.split(sep)
    try:
        vals = [float(v) for v in fields]
    except ValueError:
        raise FileFormatError(f"{path}: line {n}: not numbers: {excerpt(line.strip(), 80, False)}") from None
    if len(vals) < count or (sep is None and len(vals) != count):
        raise FileFormatError(f"{path}: line {n}: expected {count} values ({what}), got {len(vals)}")
    if not all(math.isfinite(v) for v in vals[:count]):
        raise FileFormatError(f"{path}: line {n}: values must be finite, got {excerpt(line.strip(), 120, False)}")
    return vals[:count]


def _check_quaternions(path, q: NDArray[np.float64], lines: NDArray[np.int64], names: str, layout: str) -> None:
    norm = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(~((norm > 0.5) & (norm < 2.0)))
    if len(bad):
        raise FileFormatError(f"{path}: line {int(lines[bad[0]])}: quaternion {names} has norm {norm[bad[0]]:.3g}; "
                              f"a rotation's is 1 ({layout})")


def _data_lines(path, text: str):
    for n, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if s and not s.startswith("#"):
            yield n, s


def _read_tum(path) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    rows, lines = [], []
    for n, s in _data_lines(path, read_text(path, "trajectory file")):
        rows.append(_numbers(path, n, s, None, 8, "t x y z qx qy qz qw"))
        lines.append(n)
    a = np.array(rows, float).reshape(-1, 8)
    ln = np.array(lines, np.int64)
    _check_quaternions(path, a[:, 4:8], ln, "qx qy qz qw", "TUM order is t x y z qx qy qz qw")
    return a[:, 0], a[:, 1:4], a[:, 4:8], ln


def _read_euroc(path) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    rows, lines = [], []
    for n, s in _data_lines(path, read_text(path, "trajectory file")):
        rows.append(_numbers(path, n, s, ",", 8, "t[ns], x, y, z, qw, qx, qy, qz"))
        lines.append(n)
    a = np.array(rows, float).reshape(-1, 8)
    ln = np.array(lines, np.int64)
    _check_quaternions(path, a[:, 4:8], ln, "q_RS_w q_RS_x q_RS_y q_RS_z",
                       "EuRoC order is t[ns], x, y, z, qw, qx, qy, qz")
    # EuRoC: nanoseconds and w first (evo divides by 1e9 and rolls the quaternion the same way)
    return a[:, 0] / 1e9, a[:, 1:4], np.roll(a[:, 4:8], -1, axis=1), ln


def _read_kitti(path, stamps_file) -> tuple[NDArray, NDArray, NDArray, NDArray, tuple[str, ...]]:
    rows, lines = [], []
    for n, s in _data_lines(path, read_text(path, "trajectory file")):
        rows.append(_numbers(path, n, s, None, 12, "the 3 x 4 matrix [R | t] row by row"))
        lines.append(n)
    a = np.array(rows, float).reshape(-1, 3, 4)
    ln = np.array(lines, np.int64)
    R = a[:, :, :3]
    dev = np.abs(np.einsum("nij,nkj->nik", R, R) - np.eye(3)).max(axis=(1, 2)) if len(R) else np.zeros(0)
    bad = np.flatnonzero(~(dev < 1e-2))
    if len(bad):
        raise FileFormatError(f"{path}: line {int(ln[bad[0]])}: the left 3 x 3 block is not a rotation "
                              f"(|R R^T - I| = {dev[bad[0]]:.3g}); KITTI rows are [R | t] row by row")
    q = Rotation.from_matrix(R).as_quat() if len(R) else np.zeros((0, 4))
    if stamps_file is None:
        t = np.arange(len(a), dtype=float)
        notes = (f"{path}: KITTI poses without a stamps file: the row numbers 0-{len(a) - 1} are the stamps "
                 "(the poses pair row by row with another file's; give the stamps with --stamps / --truth-stamps)",)
    else:
        vals, slines = [], []
        for n, s in _data_lines(stamps_file, read_text(stamps_file, "stamps file")):
            vals.append(_numbers(stamps_file, n, s, None, 1, "one time stamp in seconds")[0])
            slines.append(n)
        if len(vals) != len(a):
            raise FileFormatError(f"{stamps_file}: {len(vals)} stamps for the {len(a)} poses of {path}")
        t, notes = np.array(vals, float), ()
    return t, a[:, :, 3], q, ln, notes


def _read_csv(path) -> tuple[NDArray, NDArray, NDArray | None]:
    f = read_text(path, "trajectory file").splitlines(keepends=True)
    rows = csv_rows((line for line in f if not line.lstrip().startswith("#")), str(path))
    names = csv_header(next(rows, (1, []))[1], str(path))
    tcol = next((c for c in _TIME_COLUMNS if c in names), None)
    xyz = next((list(c) for c in _XYZ_COLUMNS if all(k in names for k in c)), None)
    qcols = ["qx", "qy", "qz", "qw"] if all(k in names for k in ("qx", "qy", "qz", "qw")) else None
    if tcol is None or xyz is None:
        raise FileFormatError(f"{path}: CSV needs a time column ({', '.join(_TIME_COLUMNS)}) and x, y, z (or "
                              f"x_m, y_m, z_m or tx, ty, tz); it has {', '.join(names) or 'no header'} (EuRoC files "
                              "start with '#timestamp [ns], p_RS_R_x [m], ...')")
    t, p, q = [], [], []
    for n, values in rows:
        row = dict(zip(names, values))
        try:
            t.append(float(row[tcol]))
        except (TypeError, ValueError, KeyError):
            raise FileFormatError(f"{path}: line {n}: field {tcol}: not a number: {excerpt(row.get(tcol))}") from None
        vals = [row.get(c) for c in xyz]
        if all(v in ("", None) for v in vals):
            p.append([np.nan] * 3)  # a failed frame
            q.append([np.nan] * 4)
            continue
        try:
            p.append([float(v) for v in vals])
        except (TypeError, ValueError):
            raise FileFormatError(f"{path}: line {n}: position {vals} is not three numbers") from None
        qv = [row.get(c) for c in qcols] if qcols else []
        try:
            q.append([float(v) for v in qv] if qv and all(v not in ("", None) for v in qv) else [np.nan] * 4)
        except (TypeError, ValueError):
            raise FileFormatError(f"{path}: line {n}: quaternion {qv} is not four numbers") from None
    quats = np.array(q, float).reshape(-1, 4) if qcols else None
    return np.array(t, float), np.array(p, float).reshape(-1, 3), quats


def _read_jsonl(path) -> tuple[NDArray, NDArray, NDArray | None]:
    t, p, q = [], [], []
    for n, line in enumerate(read_text(path, "trajectory file").splitlines(), 1):
        if not line.strip():
            continue
        rec = json_line(line, str(path), n)
        try:
            t.append(float(rec["t"]))
        except (ValueError, KeyError, TypeError):
            raise FileFormatError(f"{path}: line {n}: not a JSON record with a time stamp 't'") from None
        c, qr = rec.get("camera_center"), rec.get("quaternion_xyzw")
        try:
            p.append([np.nan] * 3 if c is None else [float(v) for v in c])
            q.append([np.nan] * 4 if c is None or qr is None else [float(v) for v in qr])
        except (TypeError, ValueError):
            raise FileFormatError(f"{path}: line {n}: camera_center {excerpt(c)} or quaternion_xyzw {excerpt(qr)} "
                                  "is not a list of numbers") from None
        if len(p[-1]) != 3 or len(q[-1]) != 4:
            raise FileFormatError(f"{path}: line {n}: camera_center needs 3 numbers and quaternion_xyzw 4")
    quats = np.array(q, float).reshape(-1, 4)
    return np.array(t, float), np.array(p, float).reshape(-1, 3), (quats if np.any(np.isfinite(quats)) else None)


def read_poses(path: str | os.PathLike, name: str | None = None, *, topic: str | None = None,
               stamps_file: str | os.PathLike | None = None, fmt: str | None = None) -> PoseTrack:
    """Read a trajectory: TUM, EuRoC, KITTI, CSV, JSON lines or a ROS bag topic.

    Parameters
    ----------
    path : path-like
    name : str, optional
        Default: the file's stem (and the topic for a bag).
    topic : str, optional
        For a bag: the pose topic, or a TF transform as ``/tf:PARENT.CHILD``. Refused for other files.
    stamps_file : path-like, optional
        For KITTI poses: one stamp (s) a row. Refused for other files.
    fmt : {"tum", "euroc", "kitti", "csv", "jsonl", "bag"}, optional
        Default: :func:`sniff_format`.

    Raises
    ------
    FileFormatError
        Naming the file and the line of a malformed row, a bag without the topic (with the topics it has),
        or an option that does not apply to the file.
    """
    path = Path(path)
    if not path.exists():
        raise FileFormatError(f"{path}: no such file")
    fmt = fmt or sniff_format(path)
    if fmt not in POSE_FORMATS:
        raise ValueError(f"pose format must be one of {', '.join(POSE_FORMATS)}, got {excerpt(fmt)}")
    if topic is not None and fmt != "bag":
        raise FileFormatError(f"{path}: a topic ({topic}) was given but this is a {fmt} file, not a bag")
    if stamps_file is not None and fmt != "kitti":
        raise FileFormatError(f"{path}: a stamps file ({stamps_file}) was given but this is a {fmt} file; only "
                              "KITTI poses take one")
    if fmt == "bag":
        from indoorpose.evaluation.bag_poses import read_bag_poses

        return read_bag_poses(path, topic, name)
    notes: tuple[str, ...] = ()
    lines = None
    if fmt == "tum":
        t, p, q, lines = _read_tum(path)
    elif fmt == "euroc":
        t, p, q, lines = _read_euroc(path)
    elif fmt == "kitti":
        t, p, q, lines, notes = _read_kitti(path, stamps_file)
    elif fmt == "csv":
        t, p, q = _read_csv(path)
    else:
        t, p, q = _read_jsonl(path)
    notes = notes + stamp_notes(path, t, lines)
    return PoseTrack(name or path.stem, t, p, q, str(path), notes)
