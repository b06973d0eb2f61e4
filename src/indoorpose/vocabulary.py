"""The names and defaults that more than one layer uses: method vocabularies and the defaults the command line shows.

Written once here, so that a config's ``Literal`` type, its check and the command line's ``choices`` and
``default`` cannot drift apart. The module imports nothing heavy: the command line reads it to build ``--help``
without loading the estimators.
"""

from __future__ import annotations

from typing import Literal, get_args

__all__ = [
    "LocateMethod", "RangingMethod", "RigMethod", "ComparisonMethod", "LOCATE_METHODS", "RANGING_METHODS",
    "RIG_METHODS", "DISTANCE_METHODS", "COMPARISON_METHODS", "COMPARISON_ALIASES", "TUKEY_C", "FOXGLOVE_PORT",
    "one_of",
]

#: ranging: from each marker's pose in the camera frame (seed 002)
RangingMethod = Literal["ls", "srls", "mds", "mds-smacof"]
#: a single camera: the resection (seed 000) or ranging
LocateMethod = Literal["resection", "ls", "srls", "mds", "mds-smacof"]
#: a rig: the joint resection, the seed's average of single resections, or ranging
RigMethod = Literal["resection", "average", "ls", "srls", "mds", "mds-smacof"]
#: omniview's view comparison (seed 003): sector-wise (SOC) or cross-sector (COC, L1 or L2)
ComparisonMethod = Literal["soc", "coc", "coc-l2"]

RANGING_METHODS: tuple[str, ...] = get_args(RangingMethod)
LOCATE_METHODS: tuple[str, ...] = get_args(LocateMethod)
RIG_METHODS: tuple[str, ...] = get_args(RigMethod)
#: the ranging methods that use distances only (a known height solves them in 2D)
DISTANCE_METHODS = ("srls", "mds", "mds-smacof")
COMPARISON_METHODS: tuple[str, ...] = get_args(ComparisonMethod)
#: other spellings accepted for a comparison: "coc-l1" is "coc"
COMPARISON_ALIASES = {"coc-l1": "coc"}

#: Tukey's regression factor c (seed 000 eq. 26: 6-12, 8 used)
TUKEY_C = 8.0
#: the Foxglove WebSocket server's port (Foxglove's own default)
FOXGLOVE_PORT = 8765


def one_of(value: str, allowed: tuple[str, ...], what: str) -> str:
    """``value`` when it is in ``allowed``; else a ValueError naming ``what`` and the allowed values."""
    if value not in allowed:
        raise ValueError(f"{what} must be {', '.join(allowed[:-1])} or {allowed[-1]}, got {value!r}")
    return value
