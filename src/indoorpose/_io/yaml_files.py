"""YAML files the project reads (site maps, cameras, rigs, configs)."""

from __future__ import annotations

import os
from pathlib import Path

import yaml

from indoorpose._io.errors import FileFormatError

__all__ = ["load_yaml_file"]


def load_yaml_file(path: str | os.PathLike) -> object:
    """Parse a YAML file, turning parser errors into :class:`FileFormatError` naming the line.

    OpenCV FileStorage files start with ``%YAML:1.0`` and tag matrices ``!!opencv-matrix``;
    both are accepted.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise FileFormatError(f"{path}: cannot read ({exc.strerror or exc})") from exc
    if text.startswith("%YAML:1.0"):
        text = "%YAML 1.1" + text[len("%YAML:1.0"):]
        if not text.splitlines()[1:2] or text.splitlines()[1].strip() != "---":
            first, _, rest = text.partition("\n")
            text = first + "\n---\n" + rest
    loader = yaml.SafeLoader
    try:
        return yaml.load(text, Loader=_opencv_loader(loader))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        raise FileFormatError(f"{path}:{where} invalid YAML: {getattr(exc, 'problem', exc)}") from exc


def _opencv_loader(base):
    class _Loader(base):  # type: ignore[misc, valid-type]
        pass

    def _matrix(loader, node):
        return loader.construct_mapping(node, deep=True)

    _Loader.add_constructor("tag:yaml.org,2002:opencv-matrix", _matrix)
    return _Loader
