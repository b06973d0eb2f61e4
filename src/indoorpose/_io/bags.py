"""ROS bags written atomically (rosbags): a ROS 1 ``.bag``, a ROS 2 ``.mcap`` or ``.db3`` file, or a ROS 2 bag folder.

The bag is written into a temporary folder beside the target and moved into place by :meth:`BagWriter.commit`;
:meth:`BagWriter.abort` (an interrupted or failed run) leaves the target as it was and keeps what was written
as ``STEM.partial.SUFFIX`` (``run.partial.mcap``: a bag a user can still open; ``run.partial-2.mcap`` and so on
when that name is taken, so nothing already there is replaced or deleted).

Nothing the program did not make is deleted: an existing target folder is replaced only when it is a ROS 2 bag
folder an earlier run wrote (``metadata.yaml`` marked with :data:`MARK_KEY`, and storage files, nothing else), and
then by exchanging it with the complete new bag in
one ``renameat2(RENAME_EXCHANGE)`` step (two renames with Ctrl-C held back where the call is missing) before the
old bag is removed. Any other existing folder (the working directory, an image folder, a user's folder) is
refused before any work, naming it. A ``.mcap`` or ``.db3`` target is
the single storage file of a ROS 2 bag (rosbags, ``ros2 bag`` and Foxglove read it without its
``metadata.yaml``); a target without a suffix is a ROS 2 bag folder (MCAP storage, with ``metadata.yaml``).

Messages are rosbags message objects of :attr:`BagWriter.typestore` (ROS 1 Noetic's types for ``.bag``, ROS 2
Humble's otherwise): ``writer.types["geometry_msgs/msg/PoseStamped"](...)``.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import math
import os
import shutil
import signal
import tempfile
import threading
from pathlib import Path
from typing import Any

from indoorpose._io.errors import FileFormatError
from indoorpose._io.inputs import output_clash

__all__ = ["MessageBuilder", "BagWriter", "bag_kind", "check_bag_target", "stamp_ns", "is_bag_folder",
           "BAG_OUT_SUFFIXES", "MARK_KEY"]

BAG_OUT_SUFFIXES = (".bag", ".mcap", ".db3")


def stamp_ns(stamp_s: float) -> int:
    """Seconds as integer nanoseconds, exact for stamps with at most 9 decimals (``1700000000.25`` ->
    ``1700000000250000000``; ``round(t * 1e9)`` would give ``...249999872``)."""
    sec = math.floor(stamp_s)
    return int(sec) * 1_000_000_000 + int(round((stamp_s - sec) * 1e9))


#: the ``custom_data`` key of ``metadata.yaml`` that marks a ROS 2 bag folder as written by this program
MARK_KEY = "indoorpose.writer"


def is_bag_folder(path: str | os.PathLike) -> bool:
    """True for a ROS 2 bag folder that this program wrote and may replace: ``metadata.yaml`` (with
    :data:`MARK_KEY` in its ``custom_data``) and storage files (``.mcap``, ``.db3`` and its journals), nothing
    else. A recording made by ``ros2 bag record``, or a folder a user added files to, is not one."""
    import yaml

    p = Path(path)
    try:
        names = [e.name for e in os.scandir(p)]
    except OSError:
        return False
    if "metadata.yaml" not in names or p.is_symlink():
        return False
    if not all(n == "metadata.yaml" or n.endswith((".mcap", ".db3", ".db3-wal", ".db3-shm", ".db3-journal"))
               for n in names):
        return False
    try:
        with open(p / "metadata.yaml", "rb") as fh:
            meta = yaml.safe_load(fh.read(1 << 20))
        custom = meta["rosbag2_bagfile_information"].get("custom_data") or {}
    except (OSError, yaml.YAMLError, KeyError, TypeError, AttributeError):
        return False
    return isinstance(custom, dict) and MARK_KEY in custom


def _exchange(a: Path, b: Path) -> bool:
    """Swap two existing paths in one step (Linux ``renameat2(RENAME_EXCHANGE)``); False where unsupported."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    AT_FDCWD, RENAME_EXCHANGE = -100, 2
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    rc = fn(AT_FDCWD, os.fsencode(a), AT_FDCWD, os.fsencode(b), RENAME_EXCHANGE)
    return rc == 0


def _free_partial(path: Path) -> Path:
    """``STEM.partial.SUFFIX``, or ``STEM.partial-2.SUFFIX``... : the first name nothing has (nothing is replaced)."""
    for k in range(1, 10_000):
        tag = "partial" if k == 1 else f"partial-{k}"
        cand = path.with_name(f"{path.stem}.{tag}{path.suffix}")
        if not os.path.lexists(cand):
            return cand
    raise FileFormatError(f"{path}: no free name for the partial bag")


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


def check_bag_target(path: str | os.PathLike) -> Path:
    """Refuse, before any work, a bag output that would replace what is not an earlier bag; returns its folder.

    Raises
    ------
    FileFormatError
        The folder is missing; the target is a folder that is not a ROS 2 bag folder (the working directory, an
        image folder, a user's folder), a folder for a bag file, not a regular file, or an input of the command.
    """
    path = Path(path)
    kind = bag_kind(path)
    parent = path.resolve().parent
    if not parent.is_dir():
        raise FileFormatError(f"{path}: the folder {parent} does not exist")
    if path.is_dir() and kind != "folder":
        raise FileFormatError(f"{path}: is a folder; a {path.suffix} bag is a file")
    if os.path.lexists(path) and kind == "folder" and not is_bag_folder(path):
        what = ("a file, not a bag folder" if not path.is_dir() else
                "a ROS 2 bag that indoorpose did not write (a recording?)" if (path / "metadata.yaml").is_file()
                else "a folder that is not a ROS 2 bag")
        raise FileFormatError(f"{path}: is {what}; refusing to replace it (only a bag folder an earlier run wrote, "
                              "holding nothing else, is replaced): give a new name")
    clash = output_clash(path)
    if clash:
        raise FileFormatError(f"{path}: {clash}; refusing to write over it")
    if kind != "folder" and os.path.lexists(path) and not path.is_file():
        raise FileFormatError(f"{path}: exists and is not a regular file; refusing to replace it")
    return parent


def _ros2_qos(latched: bool):
    """The QoS rosbag2 records as offered: reliable, keep last, transient local when ``latched``."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    forever = QosTime(sec=2147483647, nsec=4294967295)
    return Qos(history=QosHistory.KEEP_LAST, depth=1 if latched else 10, reliability=QosReliability.RELIABLE,
               durability=QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
               deadline=forever, lifespan=forever, liveliness=QosLiveliness.AUTOMATIC,
               liveliness_lease_duration=forever, avoid_ros_namespace_conventions=False)


#: NumPy dtypes of the ROS base types (array fields)
_DTYPES = {"bool": bool, "byte": "uint8", "char": "uint8", "int8": "int8", "uint8": "uint8", "int16": "int16",
           "uint16": "uint16", "int32": "int32", "uint32": "uint32", "int64": "int64", "uint64": "uint64",
           "float32": "float32", "float64": "float64"}


class MessageBuilder:
    """ROS messages of a rosbags typestore with every field defaulted (:meth:`message`), headers, poses and transforms:
    what a bag writer and a DDS publisher both build.

    Parameters
    ----------
    typestore : rosbags Typestore
    ros1 : bool
        ROS 1 headers (with ``seq``).
    where : str
        Named in errors (the bag's path, or the DDS topic).
    """

    def __init__(self, typestore, ros1: bool = False, where: str = "") -> None:
        self.typestore = typestore
        self.types = typestore.types
        self.ros1 = ros1
        self.where = where
        self._specs: dict[str, tuple] = {}

    def message(self, msgtype: str, **fields):
        """A message of ``msgtype`` with ``fields`` set and every other field zero, empty or its type's default.

        Raises
        ------
        TypeError
            A field the type does not have.
        """
        spec = self._specs.get(msgtype)
        if spec is None:  # per type once: its field names and definitions (messages are built per frame)
            _, defs = self.typestore.fielddefs[msgtype]
            spec = self._specs[msgtype] = (frozenset(name for name, _ in defs), defs, self.types[msgtype])
        names, defs, cls = spec
        if not names.issuperset(fields):
            raise TypeError(f"{msgtype} has no field {', '.join(sorted(set(fields) - names))}")
        return cls(**{name: fields[name] if name in fields else self._default(node) for name, node in defs})

    def _default(self, node):
        import numpy as np

        kind, arg = node
        if kind.name == "NAME":
            return self.message(arg)
        if kind.name == "BASE":
            base = arg[0]
            return "" if base == "string" else (False if base == "bool" else (0.0 if base.startswith("float") else 0))
        inner, n = arg  # ARRAY (fixed n) or SEQUENCE (n = 0 or its bound)
        if inner[0].name == "BASE" and inner[1][0] != "string":
            return np.zeros(n if kind.name == "ARRAY" else 0, _DTYPES[inner[1][0]])
        return [self._default(inner) for _ in range(n)] if kind.name == "ARRAY" else []

    def stamp(self, stamp_s: float, exact_ns: int | None = None):
        """A message time of ``stamp_s`` seconds (``sec`` and ``nanosec``, rounded to the nanosecond), or exactly
        ``exact_ns`` nanoseconds when given (a source's own stamp, carried unchanged)."""
        if exact_ns is not None and 0 <= exact_ns < 2**31 * 1_000_000_000:
            return self.types["builtin_interfaces/msg/Time"](sec=int(exact_ns) // 1_000_000_000,
                                                              nanosec=int(exact_ns) % 1_000_000_000)
        if not (math.isfinite(stamp_s) and 0 <= stamp_s < 2**31):
            raise FileFormatError(f"{self.where}: a stamp of {stamp_s!r} s does not fit a ROS time (seconds from 0 to "
                                  f"{2**31 - 1}); are the input's stamps nanoseconds or another clock?")
        ns = stamp_ns(float(stamp_s))
        return self.types["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def header(self, stamp_s: float, frame_id: str, seq: int = 0, exact_ns: int | None = None):
        """A ``std_msgs/Header`` (ROS 1's has ``seq`` too); ``exact_ns``: as :meth:`stamp`."""
        H = self.types["std_msgs/msg/Header"]
        if self.ros1:
            return H(seq=seq, stamp=self.stamp(stamp_s, exact_ns), frame_id=frame_id)
        return H(stamp=self.stamp(stamp_s, exact_ns), frame_id=frame_id)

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


class BagWriter(MessageBuilder):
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
        parent = check_bag_target(self.path)
        ros1 = self.kind == "ros1"
        typestore = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        if ros1 and "tf2_msgs/msg/TFMessage" not in typestore.types:
            from rosbags.typesys import get_types_from_msg

            # Noetic's store in rosbags lacks tf2_msgs; its definition is one line over geometry_msgs
            typestore.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                                  "tf2_msgs/msg/TFMessage"))
        super().__init__(typestore, ros1, str(self.path))
        self._work = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.", dir=parent))
        self._tmp = self._work / ("bag.bag" if self.ros1 else "bag")
        self._writer: Any  # rosbags' ROS 1 or ROS 2 writer: their calls differ, and are made by kind below
        if self.ros1:
            from rosbags.rosbag1 import Writer as Ros1Writer

            self._writer = Ros1Writer(self._tmp)
        else:
            from rosbags.rosbag2 import StoragePlugin
            from rosbags.rosbag2 import Writer as Ros2Writer

            plugin = StoragePlugin.SQLITE3 if self.kind == "db3" else StoragePlugin.MCAP
            # version 8: offered_qos_profiles as the YAML string Humble's rosbag2 reads (9 writes a list Humble takes
            # for a string); Iron and later read both
            self._writer = Ros2Writer(self._tmp, version=8, storage_plugin=plugin)
        self._writer.open()
        if not self.ros1:  # the mark that lets a later run replace this folder (is_bag_folder)
            from importlib.metadata import PackageNotFoundError, version

            try:  # the package's metadata, not `indoorpose.__version__`: this layer imports nothing above it
                mark = f"indoorpose {version('indoorpose')}"
            except PackageNotFoundError:
                mark = "indoorpose"
            self._writer.set_custom_data(MARK_KEY, mark)
        self._conns: dict[str, tuple[object, str]] = {}
        self.counts: dict[str, int] = {}
        self._open = True

    def add_topic(self, topic: str, msgtype: str, latched: bool = False) -> None:
        """Declare a topic of ``msgtype`` (``pkg/msg/Name``); ``latched``: for late subscribers (the site map).

        ROS 1: the connection's ``latching=1``; ROS 2: the offered QoS in ``metadata.yaml`` is reliable and
        transient local for a latched topic (``ros2 bag play`` republishes it so), reliable and volatile otherwise.
        """
        if topic in self._conns:
            raise ValueError(f"topic {topic} added twice")
        if self.ros1:
            conn = self._writer.add_connection(topic, msgtype, typestore=self.typestore,
                                               latching=1 if latched else None)
        else:
            conn = self._writer.add_connection(topic, msgtype, typestore=self.typestore,
                                               offered_qos_profiles=[_ros2_qos(latched)])
        self._conns[topic] = (conn, msgtype)
        self.counts[topic] = 0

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
        """Finish the bag and move it into place: a file by an atomic rename, a folder over an earlier bag folder by
        exchanging the two (the old one is removed only after the new one is in place). Inside
        :func:`~indoorpose._io.output.output_group` the move waits for the group's other outputs."""
        from indoorpose._io.output import land

        try:
            done = self._close()
        except BaseException:
            shutil.rmtree(self._work, ignore_errors=True)
            raise

        def move() -> None:
            try:
                if self.kind == "folder" and os.path.lexists(self.path):
                    if not is_bag_folder(self.path):  # it changed since the check at the start: keep it
                        raise FileFormatError(f"{self.path}: is no longer a ROS 2 bag folder; the new bag is not "
                                              "moved over it")
                    self._replace_folder(done)
                else:
                    os.replace(done, self.path)
            finally:
                shutil.rmtree(self._work, ignore_errors=True)

        land(move, lambda: shutil.rmtree(self._work, ignore_errors=True))

    def _replace_folder(self, done: Path) -> None:
        if not _exchange(done, self.path):
            held = {signal.SIGINT, signal.SIGTERM}
            main = threading.current_thread() is threading.main_thread()
            old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, held) if main else None
            try:
                aside = self._work / "previous"
                os.rename(self.path, aside)
                try:
                    os.rename(done, self.path)
                except BaseException:  # the earlier bag goes back before the work folder is removed
                    os.rename(aside, self.path)
                    raise
            finally:
                if old_mask is not None:
                    signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)

    def abort(self) -> Path | None:
        """Leave ``path`` as it was; keep what was written as ``STEM.partial.SUFFIX`` (None if nothing was)."""
        try:
            done = self._close()
            if not sum(self.counts.values()):
                return None
            # the suffix stays last, so that bag readers still know the storage format
            partial = _free_partial(self.path)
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
