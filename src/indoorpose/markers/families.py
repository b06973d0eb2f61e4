"""Marker family names: OpenCV's predefined dictionaries, lower case, and the AprilTag 3 names."""

from __future__ import annotations

import functools
from collections.abc import Mapping
from types import MappingProxyType

import cv2

__all__ = ["known_families", "opencv_dictionary_id", "apriltag3_family", "bits_per_side", "family_size",
           "CODED_FAMILY", "is_coded"]

CODED_FAMILY = "coded24"


def is_coded(family: str) -> bool:
    """True for the circular coded targets of seed 000 (``coded24``)."""
    return family == CODED_FAMILY


@functools.cache  # (read for every marker of every rendered frame: 8,000 times in a 180-frame walk)
def _family_table() -> Mapping[str, int]:
    """OpenCV's predefined dictionaries by family name (read-only)."""
    table: dict[str, int] = {}
    for attr in dir(cv2.aruco):
        if not attr.startswith("DICT_"):
            continue
        rest = attr[len("DICT_"):]
        if rest.startswith("APRILTAG_") or rest.startswith("ARUCO_"):
            name = rest.lower()
        else:
            name = "aruco_" + rest.lower()
        table.setdefault(name, int(getattr(cv2.aruco, attr)))
    return MappingProxyType(table)


def known_families() -> list[str]:
    """All family names accepted in a site map, sorted (``apriltag_36h11``, ``aruco_6x6_250``, ``coded24``...)."""
    return sorted([*_family_table(), CODED_FAMILY])


def opencv_dictionary_id(family: str) -> int:
    """OpenCV predefined-dictionary constant for a family name.

    Parameters
    ----------
    family : str
        Lower-case family name such as ``apriltag_36h11`` or ``aruco_6x6_250``.

    Raises
    ------
    ValueError
        If the family is unknown; the message lists the known ones.
    """
    table = _family_table()
    if family == CODED_FAMILY:
        raise ValueError("coded24 (seed 000 ring codes) is not an OpenCV dictionary")
    if family not in table:
        raise ValueError(f"unknown marker family {family!r}; known: {', '.join(known_families())}")
    return table[family]


_APRILTAG3 = {"apriltag_16h5": "tag16h5", "apriltag_25h9": "tag25h9", "apriltag_36h11": "tag36h11"}


def apriltag3_family(family: str) -> str | None:
    """The AprilTag 3 library's name for a family (``tag36h11``), or None if it has none."""
    return _APRILTAG3.get(family)


@functools.lru_cache(maxsize=None)
def family_size(family: str) -> int:
    """How many ids the family has (ids run from 0 to ``family_size - 1``): the dictionary's codes, or 2^24 ring
    codes for ``coded24``.

    Raises
    ------
    ValueError
        If the family is unknown.
    """
    if family == CODED_FAMILY:
        return 1 << 24
    dictionary = cv2.aruco.getPredefinedDictionary(opencv_dictionary_id(family))
    return int(dictionary.bytesList.shape[0])


def bits_per_side(family: str) -> int:
    """Number of cells across the black square (data bits plus the one-cell black border)."""
    dictionary = cv2.aruco.getPredefinedDictionary(opencv_dictionary_id(family))
    return int(dictionary.markerSize) + 2
