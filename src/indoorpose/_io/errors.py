"""The error type for input a user can fix, and bounded excerpts of bad values for its messages."""

from __future__ import annotations

__all__ = ["FileFormatError", "excerpt"]


class FileFormatError(ValueError):
    """A user file (camera, site map, rig, output path) cannot be used; the message names file and field."""


def excerpt(value: object, limit: int = 60, quote: bool = True) -> str:
    """A short, bounded ``repr`` of a bad value for an error message.

    ``reprlib`` limits nesting depth and the number of items shown, so a value built from YAML
    aliases (shared, exponentially deep) or a 200 kB field costs nothing to describe.

    Parameters
    ----------
    value : object
    limit : int
        Characters at most, before the note of how long the value is.
    quote : bool
        ``repr`` (strings in quotes); False: a string as it is (for labels such as a marker id).

    Returns
    -------
    str
    """
    import reprlib

    r = reprlib.Repr()  # (keyword arguments only from Python 3.12)
    r.maxlevel = 2
    r.maxtuple = r.maxlist = r.maxarray = r.maxdict = r.maxset = r.maxfrozenset = r.maxdeque = 4
    r.maxstring = r.maxlong = r.maxother = limit
    text = r.repr(value) if quote or not isinstance(value, str) else value
    if len(text) > limit:
        text = text[:limit] + "..."
    if isinstance(value, (str, bytes)) and len(value) > limit:
        text += f" ({len(value)} characters)"
    return text
