"""The error type for input a user can fix."""

from __future__ import annotations

__all__ = ["FileFormatError"]


class FileFormatError(ValueError):
    """A user file (camera, site map, rig, output path) cannot be used; the message names file and field."""
