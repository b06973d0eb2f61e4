"""Pose topics of ROS 1 and ROS 2 bags (and of the ROS 2 channels of other MCAP files, such as ``track
--foxglove-mcap`` recordings) as :class:`~indoorpose.trajectories.PoseTrack` (read with rosbags).

Message types, as evo reads them (the stamp is the message's ``header.stamp``):

- ``geometry_msgs/PoseStamped``, ``geometry_msgs/PoseWithCovarianceStamped``, ``nav_msgs/Odometry``
  (``pose.pose``), ``geometry_msgs/TransformStamped`` (``transform``);
- a TF transform between two frames, named as evo names it: ``/tf:PARENT.CHILD`` (``/tf_static`` is read too when
  the bag has it; ``/tf:PARENT.CHILD:/other_static`` names another static topic). The chain from PARENT to CHILD
  may pass through other frames, up and down the tree. Poses are given at the stamps of the moving links'
  messages, inside the time all of them cover (no extrapolation); a moving link is interpolated between its
  messages (position linearly, rotation by slerp), as tf2 does. evo instead samples the chain at a fixed rate
  (its ``tf_cache_lookup_frequency``, 10 Hz), so its TF trajectories have other stamps.

The TF chain is written here: evo's TF reader needs a ROS installation (``tf2_py``) and rosbags has none.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation, Slerp

from indoorpose._io import FileFormatError, excerpt
from indoorpose.trajectories.pose_track import PoseTrack, stamp_notes

__all__ = ["POSE_MSGTYPES", "TF_MSGTYPE", "read_bag_poses", "bag_topics", "split_tf_id"]

POSE_MSGTYPES = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PoseWithCovarianceStamped",
                 "nav_msgs/msg/Odometry", "geometry_msgs/msg/TransformStamped")
TF_MSGTYPE = "tf2_msgs/msg/TFMessage"


class _Connection:
    def __init__(self, topic: str, msgtype: str, channel_id: int) -> None:
        self.topic, self.msgtype, self.channel_id = topic, msgtype, channel_id


class _McapRos2Channels:
    """The ROS 2 channels (schema ``ros2msg``, messages ``cdr``) of an MCAP file that is not a ROS 2 bag (a Foxglove
    recording, whose other channels are protobuf or JSON), with rosbags' reader interface (``connections``,
    ``messages``, ``deserialize``). rosbags refuses such files whole; the mcap library reads them."""

    def __init__(self, path: Path, typestore) -> None:
        from mcap.reader import make_reader

        self.path, self.typestore = path, typestore
        self._f = open(path, "rb")
        self._reader = make_reader(self._f)
        summary = self._reader.get_summary()
        schemas = summary.schemas if summary else {}
        self.connections = []
        for cid, ch in (summary.channels.items() if summary else []):
            sc = schemas.get(ch.schema_id)
            if ch.message_encoding == "cdr" and sc is not None and sc.encoding == "ros2msg":
                if sc.name not in typestore.fielddefs:
                    from rosbags.typesys import get_types_from_msg

                    typestore.register(get_types_from_msg(sc.data.decode(), sc.name))
                self.connections.append(_Connection(ch.topic, sc.name, cid))

    def messages(self, connections=None):
        want = {c.channel_id: c for c in (connections if connections is not None else self.connections)}
        for _, channel, message in self._reader.iter_messages(topics=sorted({c.topic for c in want.values()})):
            if channel.id in want:
                yield want[channel.id], message.log_time, message.data

    def deserialize(self, raw, msgtype: str):
        return self.typestore.deserialize_cdr(bytes(raw), msgtype)

    def __enter__(self) -> "_McapRos2Channels":
        return self

    def __exit__(self, *exc) -> None:
        self._f.close()


def _mcap_profile(path: Path) -> str | None:
    """The profile in an MCAP file's header (None when it cannot be read)."""
    try:
        from mcap.reader import make_reader

        with open(path, "rb") as f:
            return make_reader(f).get_header().profile
    except Exception:  # not an MCAP file: the bag reader names the problem
        return None


def _open(path: Path):
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise ValueError(f"{path}: reading ROS bags needs the bags extra: pip install 'indoorpose[bags]'") from None
    p = path
    if p.is_file() and p.suffix.lower() in (".db3", ".mcap") and (p.parent / "metadata.yaml").exists():
        p = p.parent  # a ROS 2 bag is the folder with metadata.yaml
    elif p.is_file() and p.suffix.lower() == ".mcap" and _mcap_profile(p) not in (None, "ros2"):
        return _McapRos2Channels(p, get_typestore(Stores.ROS2_HUMBLE))  # a Foxglove recording
    return AnyReader([p], default_typestore=get_typestore(Stores.ROS2_HUMBLE))


def bag_topics(path: str | os.PathLike) -> dict[str, str]:
    """``{topic: message type}`` of a bag (types as ``pkg/msg/Name``)."""
    path = Path(path)
    try:
        with _open(path) as reader:
            return {c.topic: c.msgtype for c in reader.connections}
    except (ValueError, FileFormatError):
        raise
    except Exception as exc:  # rosbags raises its own errors for corrupt or foreign files
        raise FileFormatError(f"{path}: cannot read the bag ({type(exc).__name__}: {exc})") from exc


def _topic_list(topics: dict[str, str]) -> str:
    return ", ".join(f"{t} ({m})" for t, m in sorted(topics.items())) or "no topics"


def split_tf_id(identifier: str) -> tuple[str, str, str, str]:
    """``/tf:PARENT.CHILD[:/STATIC]`` as (topic, parent, child, static topic), as evo splits it.

    Raises
    ------
    ValueError
        The string is not of that form.
    """
    topic, _, rest = identifier.partition(":")
    static = "/tf_static"
    if ":" in rest:
        rest, _, static = rest.rpartition(":")
    parent, _, child = rest.partition(".")
    if not topic.startswith("/") or not parent or not child:
        raise ValueError(f"{excerpt(identifier)} is not a TF transform; write it as /tf:PARENT.CHILD, e.g. "
                         "/tf:map.camera")
    return topic, parent, child, static


def _stamp(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def _pose_of(msg, msgtype: str) -> tuple[float, list[float], list[float]]:
    if msgtype == "geometry_msgs/msg/TransformStamped":
        tr, q = msg.transform.translation, msg.transform.rotation
    else:
        pose = msg.pose if msgtype == "geometry_msgs/msg/PoseStamped" else msg.pose.pose
        tr, q = pose.position, pose.orientation
    return _stamp(msg.header), [tr.x, tr.y, tr.z], [q.x, q.y, q.z, q.w]


def read_bag_poses(path: str | os.PathLike, topic: str | None, name: str | None = None) -> PoseTrack:
    """The poses of one topic (or one TF transform) of a bag.

    Parameters
    ----------
    path : path-like
        ROS 1 ``.bag``; ROS 2 folder, ``.db3`` or ``.mcap``.
    topic : str
        A topic of one of :data:`POSE_MSGTYPES`, or ``/tf:PARENT.CHILD``.
    name : str, optional

    Raises
    ------
    FileFormatError
        No topic given or the bag lacks it (the message lists the topics and types it has), a message type
        that cannot be a pose (named), TF frames that are not connected (the frames the bag has are listed),
        or a bag that cannot be read.
    """
    path = Path(path)
    topics = bag_topics(path)
    poses = sorted(t for t, m in topics.items() if m in POSE_MSGTYPES)
    tfs = sorted(t for t, m in topics.items() if m == TF_MSGTYPE)
    if topic is None:
        if len(poses) == 1 and not tfs:
            topic = poses[0]
        else:
            raise FileFormatError(f"{path}: a bag needs --topic (or --truth-topic): pose topics "
                                  f"{', '.join(poses) or 'none'}" + (f"; TF topics {', '.join(tfs)} (as "
                                                                      f"{tfs[0]}:PARENT.CHILD)" if tfs else "")
                                  + f"; all topics: {_topic_list(topics)}")
    label = name or f"{path.stem}{topic}"
    if topic not in topics and ":" in topic:
        try:
            tf_topic, parent, child, static = split_tf_id(topic)
        except ValueError as exc:
            raise FileFormatError(f"{path}: {exc}") from None
        if tf_topic not in topics:
            raise FileFormatError(f"{path}: no topic {tf_topic}; the bag has {_topic_list(topics)}")
        if topics[tf_topic] != TF_MSGTYPE:
            raise FileFormatError(f"{path}: topic {tf_topic} is {topics[tf_topic]}, not {TF_MSGTYPE}")
        t, p, q = _tf_chain(path, tf_topic, static if static in topics else None, parent, child)
        return PoseTrack(label, t, p, q, f"{path} {topic}", stamp_notes(f"{path} {topic}", t))
    if topic not in topics:
        raise FileFormatError(f"{path}: no topic {topic}; the bag has {_topic_list(topics)}")
    msgtype = topics[topic]
    if msgtype == TF_MSGTYPE:
        raise FileFormatError(f"{path}: {topic} is {TF_MSGTYPE}, which holds many transforms; name one as "
                              f"{topic}:PARENT.CHILD")
    if msgtype not in POSE_MSGTYPES:
        raise FileFormatError(f"{path}: topic {topic} is {msgtype}, which cannot be a pose; pose messages are "
                              f"{', '.join(POSE_MSGTYPES)} and {TF_MSGTYPE} (as /tf:PARENT.CHILD)")
    ts: list[float] = []
    ps: list = []
    qs: list = []
    try:
        with _open(path) as reader:
            conns = [c for c in reader.connections if c.topic == topic]
            for conn, _, raw in reader.messages(connections=conns):
                s, xyz, quat = _pose_of(reader.deserialize(raw, conn.msgtype), msgtype)
                ts.append(s)
                ps.append(xyz)
                qs.append(quat)
    except Exception as exc:  # a truncated or damaged bag: name it and where it broke
        raise FileFormatError(f"{path}: {topic} cannot be read past message {len(ts)} ({type(exc).__name__}: "
                              f"{exc})") from exc
    src = f"{path} {topic}"
    t_a, p_a, q_a = np.array(ts, float), np.array(ps, float).reshape(-1, 3), np.array(qs, float).reshape(-1, 4)
    _check_messages(src, p_a, q_a)
    return PoseTrack(label, t_a, p_a, q_a, src, stamp_notes(src, t_a))


def _check_messages(src: str, p: NDArray, q: NDArray) -> None:
    """Refuse non-finite positions and quaternions that are not rotations, naming the bag, topic and message."""
    norm = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(~(np.all(np.isfinite(p), axis=1) & np.isfinite(norm) & (norm > 0.5) & (norm < 2.0)))
    if len(bad):
        k = int(bad[0])
        what = (f"quaternion {q[k].tolist()} has norm {norm[k]:.3g}; a rotation's is 1" if np.isfinite(p[k]).all()
                else f"position {p[k].tolist()} is not finite")
        raise FileFormatError(f"{src}: message {k + 1}: {what} ({len(bad)} such message(s))")


def _tf_messages(path: Path, topics: list[str]) -> dict[tuple[str, str], list[tuple[float, list, list, bool]]]:
    edges: dict[tuple[str, str], list] = {}
    static_topic = topics[1] if len(topics) > 1 else None
    try:
        with _open(path) as reader:
            conns = [c for c in reader.connections if c.topic in topics]
            for conn, _, raw in reader.messages(connections=conns):
                msg = reader.deserialize(raw, conn.msgtype)
                for tf in msg.transforms:
                    tr, q = tf.transform.translation, tf.transform.rotation
                    key = (tf.header.frame_id.strip("/"), tf.child_frame_id.strip("/"))
                    edges.setdefault(key, []).append((_stamp(tf.header), [tr.x, tr.y, tr.z],
                                                      [q.x, q.y, q.z, q.w], conn.topic == static_topic))
    except Exception as exc:  # a damaged bag
        raise FileFormatError(f"{path}: the TF topics {', '.join(topics)} cannot be read ({type(exc).__name__}: "
                              f"{exc})") from exc
    for (a, b), rows in edges.items():
        _check_messages(f"{path} {topics[0]} ({a} -> {b})", np.array([r[1] for r in rows], float).reshape(-1, 3),
                        np.array([r[2] for r in rows], float).reshape(-1, 4))
    return edges


def _tf_chain(path: Path, topic: str, static: str | None, parent: str, child: str
              ) -> tuple[NDArray, NDArray, NDArray]:
    edges = _tf_messages(path, [topic] + ([static] if static else []))
    parent, child = parent.strip("/"), child.strip("/")
    up: dict[str, str] = {}  # child frame -> its parent frame
    for (a, b) in edges:
        if b in up and up[b] != a:
            raise FileFormatError(f"{path}: frame {b} has two parents in TF ({up[b]} and {a})")
        up[b] = a
    frames = sorted(set(up) | set(up.values()))
    for f in (parent, child):
        if f not in frames:
            raise FileFormatError(f"{path}: no TF frame {f}; the bag's TF frames are {', '.join(frames) or 'none'}")

    def to_root(f: str) -> list[str]:
        chain = [f]
        while chain[-1] in up:
            nxt = up[chain[-1]]
            if nxt in chain:  # TF is a tree: a loop has no root and no single transform between its frames
                loop = chain[chain.index(nxt):] + [nxt]
                raise FileFormatError(f"{path}: the TF frames form a cycle ({' -> '.join(reversed(loop))}); TF must be "
                                      "a tree (each frame one parent, one root)")
            chain.append(nxt)
        return chain

    up_parent, up_child = to_root(parent), to_root(child)
    common = next((f for f in up_parent if f in up_child), None)
    if common is None:
        trees = sorted({to_root(f)[-1] for f in frames})
        raise FileFormatError(f"{path}: TF frames {parent} and {child} are not connected (trees rooted at "
                              f"{', '.join(trees)}); the bag's TF frames are {', '.join(frames)}")
    # T_parent_child = inv(T_common_parent) T_common_child; T_common_x is the product of the links down to x
    down_parent = [(up[f], f) for f in up_parent[:up_parent.index(common)]][::-1]
    down_child = [(up[f], f) for f in up_child[:up_child.index(common)]][::-1]
    links = down_parent + down_child
    moving = [k for k in links if not all(m[3] for m in edges[k])]
    if not moving:
        raise FileFormatError(f"{path}: the transform {parent} -> {child} is static (only {static} links); "
                              "it has no trajectory")
    lo = max(min(m[0] for m in edges[k]) for k in moving)
    hi = min(max(m[0] for m in edges[k]) for k in moving)
    stamps = np.unique(np.concatenate([[m[0] for m in edges[k]] for k in moving]))
    stamps = stamps[(stamps >= lo) & (stamps <= hi)]
    if len(stamps) == 0:
        raise FileFormatError(f"{path}: the moving links of {parent} -> {child} never overlap in time")

    def link(k) -> tuple[NDArray, Rotation]:
        msgs = edges[k]
        if all(m[3] for m in msgs):
            t, q = msgs[-1][1], msgs[-1][2]
            return np.tile(t, (len(stamps), 1)), Rotation.from_quat(np.tile(q, (len(stamps), 1)))
        s = np.array([m[0] for m in msgs if not m[3]])
        order = np.argsort(s, kind="stable")
        s = s[order]
        keep = np.r_[np.diff(s) > 0, True]  # a stamp sent twice: the later message
        s = s[keep]
        tr = np.array([m[1] for m in msgs if not m[3]])[order][keep]
        qq = np.array([m[2] for m in msgs if not m[3]])[order][keep]
        if len(s) == 1:
            return np.tile(tr[0], (len(stamps), 1)), Rotation.from_quat(np.tile(qq[0], (len(stamps), 1)))
        pos = np.column_stack([np.interp(stamps, s, tr[:, j]) for j in range(3)])
        return pos, Slerp(s, Rotation.from_quat(qq))(stamps)

    def compose(chain) -> tuple[NDArray, Rotation]:
        t = np.zeros((len(stamps), 3))
        R = Rotation.identity(len(stamps))
        for k in chain:
            tk, Rk = link(k)
            t = t + R.apply(tk)
            R = R * Rk
        return t, R

    tp, Rp = compose(down_parent)
    tc, Rc = compose(down_child)
    Rinv = Rp.inv()
    return stamps, Rinv.apply(tc - tp), (Rinv * Rc).as_quat()
