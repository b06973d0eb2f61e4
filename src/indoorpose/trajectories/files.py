"""Which format a trajectory file is in (:func:`sniff_format`) and reading any of them (:func:`read_poses`)."""

from __future__ import annotations

import os
from pathlib import Path

from indoorpose._io import FileFormatError, excerpt
from indoorpose.trajectories.csv_poses import read_csv_rows
from indoorpose.trajectories.euroc import read_euroc_rows
from indoorpose.trajectories.json_lines import read_jsonl_rows
from indoorpose.trajectories.kitti import read_kitti_rows
from indoorpose.trajectories.pose_track import PoseTrack, stamp_notes
from indoorpose.trajectories.tum import read_tum_rows

__all__ = ["POSE_FORMATS", "BAG_SUFFIXES", "sniff_format", "read_poses"]

POSE_FORMATS = ("tum", "euroc", "kitti", "csv", "jsonl", "bag")
BAG_SUFFIXES = (".bag", ".db3", ".mcap")
#: each text format's reader: (path, stamps_file) -> (stamps, positions, quaternions, line numbers, notes)
_ROW_READERS = {"tum": read_tum_rows, "euroc": read_euroc_rows, "kitti": read_kitti_rows, "csv": read_csv_rows,
                "jsonl": read_jsonl_rows}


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
        from indoorpose.trajectories.bags import read_bag_poses

        return read_bag_poses(path, topic, name)
    t, p, q, lines, notes = _ROW_READERS[fmt](path, stamps_file)
    notes = notes + stamp_notes(path, t, lines)
    return PoseTrack(name or path.stem, t, p, q, str(path), notes)
