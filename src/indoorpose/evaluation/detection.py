"""Detection quality against reference outputs (recall, extras, corner agreement)."""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from indoorpose._io import FileFormatError
from indoorpose._io.text_files import read_text

__all__ = ["read_apriltag_reference", "DetectionMatch", "match_to_reference"]

_NUMBER = re.compile(r"[-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?")


def read_apriltag_reference(path: str | os.PathLike) -> list[tuple[int, NDArray[np.float64]]]:
    """Read the AprilTag library's regression outputs: ``id, (x1 y1), (x2 y2), (x3 y3), (x4 y4)`` per line.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    list of (id, corners)
        ``corners`` shape (4, 2), in the AprilTag pixel convention (pixel (0, 0) covers [0, 1]^2).

    Raises
    ------
    FileFormatError
        Naming the file and line of a row without 9 numbers.
    """
    rows = []
    for n, line in enumerate(read_text(path, "detection file").splitlines(), 1):
        if not line.strip():
            continue
        nums = [float(v) for v in _NUMBER.findall(line)]
        if len(nums) != 9:
            raise FileFormatError(f"{path}: line {n}: expected an id and 4 corners (9 numbers), got {len(nums)}")
        rows.append((int(nums[0]), np.array(nums[1:]).reshape(4, 2)))
    return rows


@dataclass
class DetectionMatch:
    """Detections matched to reference tags.

    Attributes
    ----------
    matched : int
        Reference tags found.
    extras : int
        Detections matching no reference tag.
    corner_diffs_px : ndarray, shape (4 * matched,)
        Distance of each detected corner to the nearest reference corner of its tag.
    """

    matched: int
    extras: int
    corner_diffs_px: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))


def match_to_reference(
    corners: list[NDArray[np.float64]], reference: list[NDArray[np.float64]], max_center_px: float = 3.0,
    offset_px: float = 0.5,
) -> DetectionMatch:
    """Match detected quadrilaterals to reference ones by centre distance.

    Parameters
    ----------
    corners : list of ndarray (4, 2)
        Detected corners, OpenCV convention.
    reference : list of ndarray (4, 2)
        Reference corners.
    max_center_px : float
        A detection matches the nearest unused reference whose centre is this close.
    offset_px : float
        Added to the detections to reach the reference convention (AprilTag: +0.5 px).

    Returns
    -------
    DetectionMatch
        Corners are compared by geometry (nearest reference corner), not by index.
    """
    if not reference:
        return DetectionMatch(0, len(corners))
    centres = np.array([r.mean(axis=0) for r in reference])
    used: set[int] = set()
    extras = 0
    diffs = []
    for c in corners:
        c = np.asarray(c, float) + offset_px
        dist = np.linalg.norm(centres - c.mean(axis=0), axis=1)
        j = int(np.argmin(dist))
        if dist[j] < max_center_px and j not in used:
            used.add(j)
            diffs.extend(np.linalg.norm(c[:, None] - reference[j][None], axis=2).min(axis=1))
        else:
            extras += 1
    return DetectionMatch(len(used), extras, np.array(diffs))
