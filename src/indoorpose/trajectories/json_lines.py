"""JSON-lines trajectories (ours, ``indoorpose track --out x.jsonl``): each record's ``t``, ``camera_center`` (null
when the frame failed) and ``quaternion_xyzw`` (the locate record, ``data/locate_record.schema.json``)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from indoorpose._io import FileFormatError, excerpt
from indoorpose._io.json_files import json_line
from indoorpose._io.text_files import read_text

__all__ = ["read_jsonl_rows"]


def read_jsonl_rows(path, stamps_file=None) -> tuple[NDArray, NDArray, NDArray | None, None, tuple[str, ...]]:
    """Stamps, positions, quaternions (None when no record has one), no line numbers, no notes."""
    t, p, q = [], [], []
    for n, line in enumerate(read_text(path, "trajectory file").splitlines(), 1):
        if not line.strip():
            continue
        rec: Any = json_line(line, str(path), n)  # a record is a dict; anything else fails below, named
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
    return (np.array(t, float), np.array(p, float).reshape(-1, 3), (quats if np.any(np.isfinite(quats)) else None),
            None, ())
