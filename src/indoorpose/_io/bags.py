"""ROS bags written atomically (rosbags): a ROS 1 ``.bag``, a ROS 2 ``.mcap`` or ``.db3`` file, or a ROS 2 bag folder.

The bag is written into a temporary folder beside the target and moved into place by :meth:`BagWriter.commit`;
:meth:`BagWriter.abort` (an interrupted or failed run) leaves the target as it was and keeps what was written
as ``STEM.partial.SUFFIX`` (``run.partial.mcap``: a bag a user can still open). A ``.mcap`` or ``.db3`` target is
the single storage file of a ROS 2 bag (rosbags, ``ros2 bag`` and Foxglove read it without its
``metadata.yaml``); a target without a suffix is a ROS 2 bag folder (MCAP storage, with ``metadata.yaml``).

Messages are rosbags message objects of :attr:`BagWriter.typestore` (ROS 1 Noetic's types for ``.bag``, ROS 2
Humble's otherwise): ``writer.types["geometry_msgs/msg/PoseStamped"](...)``.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from pathlib import Path

__all__ = ["BagWriter", "bag_kind", "stamp_ns", "BAG_OUT_SUFFIXES"]

BAG_OUT_SUFFIXES = (".bag", ".mcap", ".db3")


def stamp_ns(stamp_s: float) -> int:
    """Seconds as integer nanoseconds, exact for stamps with at most 9 decimals (``1700000000.25`` ->
    ``1700000000250000000``; ``round(t * 1e9)`` would give ``...249999872``)."""
    sec = math.floor(stamp_s)
    return int(sec) * 1_000_000_000 + int(round((stamp_s - sec) * 1e9))


def bag_kind(path: str | os.PathLike) -> str:
    """``ros1`` (``.bag``), ``mcap`` / ``db3`` (a ROS 2 storage file), or ``folder`` (a ROS 2 bag folder, no suffix).

    Raises
    ------
    ValueError
        Another suffix.
    """
    suf = Path(path).suffix.lower()
    if suf == ".bag":
        return "ros1"
    if suf in (".mcap", ".db3"):
        return suf[1:]
    if suf == "":
        return "folder"
    raise ValueError(f"{path}: a bag is .bag (ROS 1), .mcap or .db3 (ROS 2), or a folder name without a suffix")


class BagWriter:
    """Write messages to a bag that lands complete or not at all.

    Parameters
    ----------
    path : path-like
        ``.bag``, ``.mcap``, ``.db3`` or a folder name.

    Attributes
    ----------
    typestore : rosbags Typestore
    types : dict
        Message classes by name (``typestore.types``).
    counts : dict
        Messages written per topic.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        try:
            from rosbags.typesys import Stores, get_typestore
        except ImportError:
            raise ValueError(f"{path}: writing ROS bags needs the bags extra: pip install 'indoorpose[bags]'") from None
        self.path = Path(path)
        self.kind = bag_kind(self.path)
        parent = self.path.resolve().parent
        if not parent.is_dir():
            raise ValueError(f"{self.path}: the folder {parent} does not exist")
        if self.path.is_dir() and self.kind != "folder":
            raise ValueError(f"{self.path} is a folder; a {self.path.suffix} bag is a file")
        self.ros1 = self.kind == "ros1"
        self.typestore = get_typestore(Stores.ROS1_NOETIC if self.ros1 else Stores.ROS2_HUMBLE)
        if self.ros1 and "tf2_msgs/msg/TFMessage" not in self.typestore.types:
            from rosbags.typesys import get_types_from_msg

            # Noetic's store in rosbags lacks tf2_msgs; its definition is one line over geometry_msgs
            self.typestore.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                                       "tf2_msgs/msg/TFMessage"))
        self.types = self.typestore.types
        self._work = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.", dir=parent))
        self._tmp = self._work / ("bag.bag" if self.ros1 else "bag")
        if self.ros1:
            from rosbags.rosbag1 import Writer as Ros1Writer

            self._writer = Ros1Writer(self._tmp)
        else:
            from rosbags.rosbag2 import StoragePlugin
            from rosbags.rosbag2 import Writer as Ros2Writer

            plugin = StoragePlugin.SQLITE3 if self.kind == "db3" else StoragePlugin.MCAP
            self._writer = Ros2Writer(self._tmp, version=9, storage_plugin=plugin)
        self._writer.open()
        self._conns: dict[str, tuple[object, str]] = {}
        self.counts: dict[str, int] = {}
        self._open = True

    def add_topic(self, topic: str, msgtype: str, latched: bool = False) -> None:
        """Declare a topic of ``msgtype`` (``pkg/msg/Name``); ``latched``: for late subscribers (the site map)."""
        if topic in self._conns:
            raise ValueError(f"topic {topic} added twice")
        if self.ros1:
            conn = self._writer.add_connection(topic, msgtype, typestore=self.typestore, latching=1 if latched else None)
        else:
            conn = self._writer.add_connection(topic, msgtype, typestore=self.typestore)
        self._conns[topic] = (conn, msgtype)
        self.counts[topic] = 0

    def message(self, msgtype: str, **fields):
        """A message of ``msgtype`` with ``fields`` set and every other field zero, empty or its type's default.

        Raises
        ------
        TypeError
            A field the type does not have.
        """
        import numpy as np

        _, defs = self.typestore.fielddefs[msgtype]
        names = {name for name, _ in defs}
        unknown = set(fields) - names
        if unknown:
            raise TypeError(f"{msgtype} has no field {', '.join(sorted(unknown))}")
        dtypes = {"bool": bool, "byte": np.uint8, "char": np.uint8, "int8": np.int8, "uint8": np.uint8,
                  "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32,
                  "int64": np.int64, "uint64": np.uint64, "float32": np.float32, "float64": np.float64}

        def default(node):
            kind, arg = node
            if kind.name == "NAME":
                return self.message(arg)
            if kind.name == "BASE":
                base = arg[0]
                return "" if base == "string" else (False if base == "bool" else
                                                    (0.0 if base.startswith("float") else 0))
            inner, n = arg  # ARRAY (fixed n) or SEQUENCE (n = 0 or its bound)
            if inner[0].name == "BASE" and inner[1][0] != "string":
                return np.zeros(n if kind.name == "ARRAY" else 0, dtypes[inner[1][0]])
            return [default(inner) for _ in range(n)] if kind.name == "ARRAY" else []

        values = {name: fields[name] if name in fields else default(node) for name, node in defs}
        return self.types[msgtype](**values)

    def stamp(self, stamp_s: float):
        """A message time of ``stamp_s`` seconds (``sec`` and ``nanosec``, rounded to the nanosecond)."""
        ns = stamp_ns(float(stamp_s))
        return self.types["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def header(self, stamp_s: float, frame_id: str, seq: int = 0):
        """A ``std_msgs/Header`` (ROS 1's has ``seq`` too)."""
        H = self.types["std_msgs/msg/Header"]
        if self.ros1:
            return H(seq=seq, stamp=self.stamp(stamp_s), frame_id=frame_id)
        return H(stamp=self.stamp(stamp_s), frame_id=frame_id)

    def pose(self, position, quaternion_xyzw):
        """A ``geometry_msgs/Pose`` from a position (3,) in metres and a quaternion x y z w."""
        x, y, z = (float(v) for v in position)
        qx, qy, qz, qw = (float(v) for v in quaternion_xyzw)
        return self.types["geometry_msgs/msg/Pose"](
            position=self.types["geometry_msgs/msg/Point"](x=x, y=y, z=z),
            orientation=self.types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw))

    def transform(self, position, quaternion_xyzw):
        """A ``geometry_msgs/Transform`` (the child frame's pose in the parent frame)."""
        x, y, z = (float(v) for v in position)
        qx, qy, qz, qw = (float(v) for v in quaternion_xyzw)
        return self.types["geometry_msgs/msg/Transform"](
            translation=self.types["geometry_msgs/msg/Vector3"](x=x, y=y, z=z),
            rotation=self.types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw))

    def write(self, topic: str, stamp_ns: int, msg) -> None:
        """Append one message, received at ``stamp_ns`` (nanoseconds, the bag's time)."""
        conn, msgtype = self._conns[topic]
        raw = (self.typestore.serialize_ros1(msg, msgtype) if self.ros1
               else self.typestore.serialize_cdr(msg, msgtype))
        self._writer.write(conn, int(stamp_ns), raw)
        self.counts[topic] += 1

    def _close(self) -> Path:
        if self._open:
            self._writer.close()
            self._open = False
        if self.kind in ("mcap", "db3"):
            return next(self._tmp.glob(f"*.{self.kind}"))
        return self._tmp

    def commit(self) -> None:
        """Finish the bag and move it into place."""
        try:
            done = self._close()
            if self.path.is_dir() and self.kind == "folder":
                shutil.rmtree(self.path)
            os.replace(done, self.path)
        finally:
            shutil.rmtree(self._work, ignore_errors=True)

    def abort(self) -> Path | None:
        """Leave ``path`` as it was; keep what was written as ``STEM.partial.SUFFIX`` (None if nothing was)."""
        try:
            done = self._close()
            if not sum(self.counts.values()):
                return None
            # the suffix stays last, so that bag readers still know the storage format
            partial = self.path.with_name(f"{self.path.stem}.partial{self.path.suffix}")
            if partial.is_dir():
                shutil.rmtree(partial)
            os.replace(done, partial)
            return partial
        except Exception:  # a bag that cannot even be closed: nothing to keep
            return None
        finally:
            shutil.rmtree(self._work, ignore_errors=True)

    def discard(self) -> None:
        """Leave ``path`` as it was and keep nothing of what was written."""
        try:
            if self._open:
                self._writer.close()
                self._open = False
        except Exception:  # nothing of it is kept anyway
            pass
        finally:
            shutil.rmtree(self._work, ignore_errors=True)

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.abort()
