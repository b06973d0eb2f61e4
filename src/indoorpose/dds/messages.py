"""ROS 2 message types on Cyclone DDS: IDL structs built from rosbags' message definitions (Humble's set), with
rosbags' CDR codec on the wire.

ROS 2 puts a message on the wire as a *final* IDL struct of the mangled type name
(:func:`~indoorpose.dds.names.dds_type`) in plain CDR (XCDR1, little endian, encapsulation ``00 01 00 00``).
:class:`MessageTypes` builds such a struct for any type rosbags knows: Cyclone DDS announces it in discovery (type
name and XTypes type information) and matches readers and writers by it. The samples themselves are encoded and
decoded by rosbags (``serialize_cdr`` / ``deserialize_cdr``, NumPy arrays, about 1 ms for a 720p image), not by the
binding's per-element Python codec (about a second for the same image). :meth:`MessageTypes.cyclone_bytes` is
that binding codec, kept as the independent encoder the tests compare rosbags' bytes with, so that what goes on
the wire is what the announced type says.

Written here because no library maps ROS 2 message definitions onto Cyclone DDS's Python types without a ROS install
(rclpy's typesupport needs one).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from indoorpose.dds.names import dds_type

__all__ = ["MessageTypes"]


class _Taken:
    """A sample taken from a reader: the rosbags message (``msg``); the reader sets ``sample_info``."""

    __slots__ = ("msg", "sample_info")

    def __init__(self, msg) -> None:
        self.msg = msg

_BASE = {"bool": "bool", "byte": "uint8", "char": "uint8", "octet": "uint8", "int8": "int8", "uint8": "uint8",
         "int16": "int16", "uint16": "uint16", "int32": "int32", "uint32": "uint32", "int64": "int64",
         "uint64": "uint64", "float32": "float32", "float64": "float64"}
_NUMPY = {"bool": np.bool_, "uint8": np.uint8, "int8": np.int8, "int16": np.int16, "uint16": np.uint16,
          "int32": np.int32, "uint32": np.uint32, "int64": np.int64, "uint64": np.uint64, "float32": np.float32,
          "float64": np.float64}


class MessageTypes:
    """IDL structs for ROS 2 message types, made on first use.

    Parameters
    ----------
    typestore : rosbags Typestore, optional
        Default: rosbags' ROS 2 Humble store.

    Raises
    ------
    ValueError
        cyclonedds or rosbags is not installed (the ``ros2`` extra).
    """

    def __init__(self, typestore=None) -> None:
        try:
            import cyclonedds.idl  # noqa: F401
            from rosbags.typesys import Stores, get_typestore
        except ImportError:
            raise ValueError("ROS 2 over DDS needs the ros2 extra: pip install 'indoorpose[ros2]'") from None
        self.typestore = typestore or get_typestore(Stores.ROS2_HUMBLE)
        self._structs: dict[str, type] = {}

    def known(self, msgtype: str) -> bool:
        """Whether ``msgtype`` (``pkg/msg/Name``) has a definition."""
        return msgtype in self.typestore.fielddefs

    def struct(self, msgtype: str) -> type[Any]:
        """The IDL struct class of ``msgtype``.

        Raises
        ------
        ValueError
            A type the store does not define (named).
        """
        if msgtype in self._structs:
            return self._structs[msgtype]
        if not self.known(msgtype):
            raise ValueError(f"unknown ROS 2 message type {msgtype!r}")
        import cyclonedds.idl.types as t
        from cyclonedds.idl import make_idl_struct

        _, defs = self.typestore.fielddefs[msgtype]
        fields: dict[str, Any] = {}
        for name, node in defs:
            fields[name] = self._idl_type(node, t)
        if not fields:  # an empty message: the member ROS 2's IDL adds
            fields["structure_needs_at_least_one_member"] = t.uint8
        # made at run time, its codec replaced below: typed as Any
        cls: type[Any] = make_idl_struct(msgtype.replace("/", "_"), dds_type(msgtype), fields)
        store = self.typestore

        # the wire codec: a sample written is a _Raw carrying rosbags' bytes; a sample taken is decoded by rosbags
        def serialize(sample, *args, **kwargs) -> bytes:
            return sample.raw

        def deserialize(klass, data, has_header: bool = True, use_version_2=None) -> "_Taken":
            return _Taken(store.deserialize_cdr(bytes(data) if has_header else b"\x00\x01\x00\x00" + bytes(data),
                                                msgtype))

        cls.serialize = serialize
        cls.deserialize = classmethod(deserialize)
        self._structs[msgtype] = cls
        return cls

    def wire_sample(self, msg, msgtype: str):
        """A sample of ``msgtype``'s struct that a Cyclone DDS writer puts on the wire as rosbags' CDR of ``msg``."""
        cls: Any = self.struct(msgtype)
        sample = cls.__new__(cls)
        sample.raw = self.serialize(msg, msgtype)
        return sample

    def _idl_type(self, node, t):
        kind, arg = node
        if kind.name == "NAME":
            return self.struct(arg)
        if kind.name == "BASE":
            base, bound = arg
            if base == "string":
                return t.bounded_str[bound] if bound else str
            return float if base == "float64" else getattr(t, _BASE[base]) if base != "bool" else bool
        inner, n = arg
        elem = self._idl_type(inner, t)
        if kind.name == "ARRAY":
            return t.array[elem, n]
        return t.sequence[elem, n] if n else t.sequence[elem]

    def to_dds(self, msg, msgtype: str):
        """The IDL struct instance of a rosbags message object of ``msgtype``."""
        cls = self.struct(msgtype)
        _, defs = self.typestore.fielddefs[msgtype]
        if not defs:
            return cls(structure_needs_at_least_one_member=0)
        return cls(**{name: self._value(getattr(msg, name), node) for name, node in defs})

    def _value(self, v, node):
        kind, arg = node
        if kind.name == "NAME":
            return self.to_dds(v, arg)
        if kind.name == "BASE":
            base = arg[0]
            if base == "string":
                return str(v)
            if base == "bool":
                return bool(v)
            return float(v) if base.startswith("float") else int(v)
        inner, n = arg
        if inner[0].name == "BASE" and inner[1][0] != "string":
            base = inner[1][0]
            return [float(x) for x in v] if base.startswith("float") else [
                bool(x) for x in v] if base == "bool" else [int(x) for x in v]
        return [self._value(x, inner) for x in v]

    def from_dds(self, sample, msgtype: str):
        """The rosbags message object of an IDL struct instance of ``msgtype``."""
        _, defs = self.typestore.fielddefs[msgtype]
        cls = self.typestore.types[msgtype]
        return cls(**{name: self._back(getattr(sample, name), node) for name, node in defs})

    def _back(self, v, node):
        kind, arg = node
        if kind.name == "NAME":
            return self.from_dds(v, arg)
        if kind.name == "BASE":
            return v
        inner, n = arg
        if inner[0].name == "BASE" and inner[1][0] != "string":
            dtype = _NUMPY[_BASE[inner[1][0]]]
            return np.asarray(v, dtype)
        return [self._back(x, inner) for x in v]

    def serialize(self, msg, msgtype: str) -> bytes:
        """The CDR bytes put on the wire for a rosbags message object (rosbags' encoder, encapsulation header
        included)."""
        return bytes(self.typestore.serialize_cdr(msg, msgtype))

    def cyclone_bytes(self, msg, msgtype: str) -> bytes:
        """The same message encoded by Cyclone DDS's own codec for the announced IDL struct (XCDR1): the independent
        encoder :meth:`serialize` is checked against. Slow for large arrays (one Python call per element)."""
        cls = self.struct(msgtype)
        return cls.__idl__.serialize(self.to_dds(msg, msgtype), use_version_2=False)

    def cyclone_decode(self, data: bytes, msgtype: str):
        """Bytes decoded by Cyclone DDS's own codec (the inverse of :meth:`cyclone_bytes`), as a rosbags object."""
        cls = self.struct(msgtype)
        return self.from_dds(cls.__idl__.deserialize(data), msgtype)

    def to_plain(self, msg, msgtype: str) -> dict:
        """A rosbags message object as JSON-ready nested dicts (``ros2 echo``); byte arrays as their length."""
        _, defs = self.typestore.fielddefs[msgtype]
        return {name: self._plain(getattr(msg, name), node) for name, node in defs}

    def _plain(self, v, node):
        kind, arg = node
        if kind.name == "NAME":
            return self.to_plain(v, arg)
        if kind.name == "BASE":
            return v.item() if isinstance(v, np.generic) else v
        inner, _ = arg
        if inner[0].name == "BASE" and _BASE.get(inner[1][0]) == "uint8" and len(v) > 64:
            return f"<{len(v)} bytes>"
        if inner[0].name == "BASE":
            return [x.item() if isinstance(x, np.generic) else x for x in v]
        return [self._plain(x, inner) for x in v]
