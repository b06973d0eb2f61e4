"""YAML files the project reads (site maps, cameras, rigs, configs)."""

from __future__ import annotations

import os
import re
from pathlib import Path

import yaml

from indoorpose._io.errors import FileFormatError, excerpt
from indoorpose._io.text_files import read_text

__all__ = ["load_yaml_file", "MAX_EXPANDED_VALUES", "MAX_YAML_BYTES"]


MAX_YAML_BYTES = 64 * 1024 * 1024
MAX_EXPANDED_VALUES = 100_000


def _expanded_size(node, memo: dict, limit: int) -> int:
    """Values in ``node`` counted as if every alias were expanded (linear time: shared nodes memoized)."""
    key = id(node)
    if key in memo:
        return memo[key]
    n = 1
    if isinstance(node, yaml.SequenceNode):
        n += sum(_expanded_size(c, memo, limit) for c in node.value)
    elif isinstance(node, yaml.MappingNode):
        n += sum(_expanded_size(k, memo, limit) + _expanded_size(v, memo, limit) for k, v in node.value)
    memo[key] = n
    if n > limit:
        raise yaml.constructor.ConstructorError(
            None, None, f"expands to more than {limit} values through aliases (&anchor / *alias)", node.start_mark)
    return n


#: libyaml's parser where PyYAML was built with it (10x faster on a site map; the same nodes, marks and errors), else
#: PyYAML's own; the construction is the safe loader's either way
_SafeBase = yaml.CSafeLoader if getattr(yaml, "__with_libyaml__", False) else yaml.SafeLoader


class _Loader(_SafeBase):  # type: ignore[misc, valid-type]
    """PyYAML's safe loader, refusing duplicate keys and accepting OpenCV's ``!!opencv-matrix``."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            first: dict = {}
            for key_node, _ in node.value:
                if not isinstance(key_node, yaml.ScalarNode) or key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                if key in first:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"key {excerpt(key, 40)} appears twice (first on line {first[key] + 1})",
                        key_node.start_mark)
                first[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep)


def _matrix(loader, node):
    return loader.construct_mapping(node, deep=True)


_Loader.add_constructor("tag:yaml.org,2002:opencv-matrix", _matrix)

# YAML 1.2's floats: ``1e3`` and ``1E-6`` are numbers (PyYAML follows YAML 1.1, where an exponent needs a dot and
# ``1e3`` is the string "1e3")
_FLOAT_12 = re.compile(r"^[-+]?(?:[0-9][0-9_]*)?(?:\.[0-9_]*)?[eE][-+]?[0-9]+$")
_Loader.yaml_implicit_resolvers = {k: list(v) for k, v in _SafeBase.yaml_implicit_resolvers.items()}
for _first in "-+0123456789.":
    _Loader.yaml_implicit_resolvers.setdefault(_first, []).insert(0, ("tag:yaml.org,2002:float", _FLOAT_12))


def load_yaml_file(path: str | os.PathLike) -> object:
    """Parse a YAML file safely; every problem is a :class:`FileFormatError` naming the file and line.

    Only plain data is built (PyYAML's safe loader: no tags that construct objects). A key that
    appears twice in one mapping is refused (the last one would silently win), and so is a document
    that expands to more than ``MAX_EXPANDED_VALUES`` values through aliases (an alias bomb of a
    few hundred bytes), a file over ``MAX_YAML_BYTES`` and nesting too deep to parse. OpenCV
    FileStorage files start with ``%YAML:1.0`` and tag matrices ``!!opencv-matrix``; both are
    accepted.
    """
    path = Path(path)
    text = read_text(path, "YAML file", MAX_YAML_BYTES)
    if text.startswith("%YAML:1.0"):
        text = "%YAML 1.1" + text[len("%YAML:1.0"):]
        if not text.splitlines()[1:2] or text.splitlines()[1].strip() != "---":
            first, _, rest = text.partition("\n")
            text = first + "\n---\n" + rest
    loader = _Loader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _expanded_size(node, {}, MAX_EXPANDED_VALUES)
        return loader.construct_document(node)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        raise FileFormatError(f"{path}:{where} invalid YAML: {getattr(exc, 'problem', exc)}") from exc
    except RecursionError:
        raise FileFormatError(f"{path}: invalid YAML: nested too deeply") from None
    finally:
        loader.dispose()
