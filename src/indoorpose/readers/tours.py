"""Recorded omniview tours on disk: ``.npz`` files and odometry CSV (seed 003 [Gross2003]'s teaching and unknown tours).

A tour file is an ``.npz`` with

* ``odometry`` (T, 3): x, y, phi from the wheels (metres, radians, phi counter-clockwise from x);
* ``features`` (T, n_sectors, 3): mean RGB per sector in [0, 1]; sector j covers the bearings
  [j, j + 1) 2 pi / n counter-clockwise from the robot's heading;
* optionally ``truth`` (T, 3) and ``stamps`` (T,).

An odometry CSV has a header with ``x,y,phi`` (and optionally ``stamp``), one row per image.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from indoorpose._io import FileFormatError, OutputFile, csv_header, csv_rows, excerpt
from indoorpose._io.npz_files import load_npz
from indoorpose._io.text_files import read_text

__all__ = ["TourData", "load_tour", "save_tour", "read_odometry_csv"]


@dataclass
class TourData:
    """A tour's arrays (see the module docstring for shapes and units)."""

    odometry: NDArray[np.float64]
    features: NDArray[np.float64]
    truth: NDArray[np.float64] | None = None
    stamps: NDArray[np.float64] | None = None


def save_tour(path: str | os.PathLike, tour: TourData) -> None:
    """Write a tour ``.npz`` atomically."""
    path = Path(path)
    arrays: dict[str, Any] = {"odometry": tour.odometry, "features": tour.features}
    if tour.truth is not None:
        arrays["truth"] = tour.truth
    if tour.stamps is not None:
        arrays["stamps"] = tour.stamps
    with OutputFile(path, binary=True) as fh:
        np.savez_compressed(fh, **arrays)


def load_tour(path: str | os.PathLike) -> TourData:
    """Read and validate a tour ``.npz``.

    Raises
    ------
    FileFormatError
        Naming the file, the array and the problem (missing, wrong shape, non-finite values with
        the first bad step).
    """
    path = Path(path)
    data = {k: v.astype(float) for k, v in load_npz(path, "tour", {"odometry": 2, "features": 3}).items()}
    odo, F = data["odometry"], data["features"]
    if odo.ndim != 2 or odo.shape[1] != 3:
        raise FileFormatError(f"{path}: odometry must have shape (T, 3), got {odo.shape}")
    T = len(odo)
    if T == 0:
        raise FileFormatError(f"{path}: the tour has no steps")
    if F.ndim != 3 or F.shape[0] != T or F.shape[2] != 3:
        raise FileFormatError(f"{path}: features must have shape ({T}, n_sectors, 3), got {F.shape}")
    for k, a in (("odometry", odo), ("features", F)):
        bad = np.flatnonzero(~np.all(np.isfinite(a.reshape(T, -1)), axis=1))
        if len(bad):
            raise FileFormatError(f"{path}: {k} has non-finite values at step {int(bad[0])}")
    truth = data.get("truth")
    if truth is not None and truth.shape != (T, 3):
        raise FileFormatError(f"{path}: truth must have shape ({T}, 3), got {truth.shape}")
    stamps = data.get("stamps")
    if stamps is not None and stamps.shape != (T,):
        raise FileFormatError(f"{path}: stamps must have shape ({T},), got {stamps.shape}")
    return TourData(odo, F, truth, stamps)


def read_odometry_csv(path: str | os.PathLike) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """Odometry poses (T, 3) and optional stamps (T,) from a CSV with header ``x,y,phi[,stamp]``.

    Raises
    ------
    FileFormatError
        Naming the file, the line and the field.
    """
    path = Path(path)
    if not path.exists():
        raise FileFormatError(f"{path}: no such file")
    lines = [ln for ln in read_text(path, "CSV file").splitlines(keepends=True)
             if ln.strip() and not ln.lstrip().startswith("#")]
    rows = csv_rows(lines, str(path))
    fields = csv_header(next(rows, (1, []))[1], str(path))
    missing = [f for f in ("x", "y", "phi") if f not in fields]
    if missing:
        raise FileFormatError(f"{path}: header must name x, y, phi (missing {', '.join(missing)})")
    poses, stamps = [], []
    for lineno, values in rows:
        row = dict(zip(fields, values))
        vals = []
        for f in ("x", "y", "phi", *(["stamp"] if "stamp" in fields else [])):
            try:
                v = float(row[f])
            except (TypeError, ValueError):
                raise FileFormatError(f"{path}: line {lineno}: field {f}: not a number ({excerpt(row[f])})") from None
            if not math.isfinite(v):
                raise FileFormatError(f"{path}: line {lineno}: field {f}: not finite ({excerpt(row[f])})")
            vals.append(v)
        poses.append(vals[:3])
        if len(vals) == 4:
            stamps.append(vals[3])
    if not poses:
        raise FileFormatError(f"{path}: no odometry rows")
    return np.array(poses), (np.array(stamps) if stamps else None)
