"""``indoorpose ros2 play`` and ``ros2 echo``: a recorded bag onto DDS at its recorded rate, and a topic's messages
as JSON lines, so that a live camera (and a check by hand) needs no ROS install.

Bags are read with rosbags (ROS 1 ``.bag``, ROS 2 folders, ``.db3`` and ``.mcap``); each topic is published with
the QoS of its kind (images and camera info: sensor data; ``/tf_static`` and topics recorded as latched or transient
local: transient local; the rest reliable).
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Callable

from indoorpose._io.inputs import note_input
from indoorpose.dds.bus import Bus
from indoorpose.dds.qos import DEFAULT, LATCHED, SENSOR_DATA, TF, TF_STATIC, QosProfile

__all__ = ["play_bag", "echo_topic", "PlayStats", "qos_for", "LATCHED_TOPICS", "KNOWN_TOPIC_TYPES"]

#: the types of indoorpose's topics and the usual camera topics (``ros2 echo`` without ``--type``)
KNOWN_TOPIC_TYPES = {"/indoorpose/pose": "geometry_msgs/msg/PoseWithCovarianceStamped",
                     "/initialpose": "geometry_msgs/msg/PoseWithCovarianceStamped", "/tf": "tf2_msgs/msg/TFMessage",
                     "/tf_static": "tf2_msgs/msg/TFMessage",
                         "/indoorpose/markers": "visualization_msgs/msg/MarkerArray",
                     "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
                         "/camera/image_raw": "sensor_msgs/msg/Image",
                     "/camera/image_raw/compressed": "sensor_msgs/msg/CompressedImage",
                     "/camera/camera_info": "sensor_msgs/msg/CameraInfo"}
#: the topics published transient local (echo asks for their last message)
LATCHED_TOPICS = ("/tf_static", "/indoorpose/markers", "/initialpose")
_SENSOR_TYPES = {"sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/CameraInfo"}


def qos_for(topic: str, msgtype: str, latched: bool = False) -> QosProfile:
    """The QoS a topic is replayed with."""
    if topic == "/tf_static" or latched:
        return TF_STATIC if topic == "/tf_static" else LATCHED
    if topic == "/tf":
        return TF
    return SENSOR_DATA if msgtype in _SENSOR_TYPES else DEFAULT


class PlayStats:
    """Messages published per topic (``counts``) and passes over the bag (``loops``)."""

    def __init__(self) -> None:
        self.counts: dict[str, int] = {}
        self.loops = 0


def _latched(conn) -> bool:
    ext = getattr(conn, "ext", None)
    if ext is None:
        return False
    if getattr(ext, "latching", 0):
        return True
    qos = getattr(ext, "offered_qos_profiles", None) or []
    return any(getattr(q.durability, "name", "") == "TRANSIENT_LOCAL" for q in qos)


def play_bag(path: str | Path, bus: Bus, topics: list[str] | None = None, rate: float = 1.0, loop: bool = False,
             stop: threading.Event | None = None, wait_s: float = 0.5,
             on_message: Callable[[str, int], None] | None = None) -> PlayStats:
    """Publish a bag's messages at their recorded rate (times ``rate``).

    Parameters
    ----------
    path : path-like
    bus : Bus
    topics : list of str, optional
        Only these (default: all); a topic the bag does not have is an error naming the ones it has.
    rate : float
        Playback speed (2: twice as fast).
    loop : bool
        Start again at the end until ``stop`` is set.
    stop : threading.Event, optional
    wait_s : float
        Wait this long after creating the writers, for subscribers to be discovered, before the first message.

    Raises
    ------
    ValueError
        Not a bag, a topic it lacks, a type with no definition, or ``rate`` not positive.
    """
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    if not rate > 0:
        raise ValueError(f"--rate must be positive, got {rate}")
    stop = stop or threading.Event()
    p = Path(path)
    if not p.exists():
        raise ValueError(f"{p}: no such bag")
    if p.is_file() and p.suffix.lower() in (".db3", ".mcap") and (p.parent / "metadata.yaml").exists():
        p = p.parent
    note_input(p)
    stats = PlayStats()
    with AnyReader([p], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        have = {c.topic: c.msgtype for c in reader.connections}
        missing = [t for t in (topics or []) if t not in have]
        if missing:
            raise ValueError(f"{p}: no topic {', '.join(missing)}; it has "
                             + ", ".join(f"{t} ({m})" for t, m in sorted(have.items())))
        conns = [c for c in reader.connections if not topics or c.topic in topics]
        pubs = _publishers(p, bus, conns, stats)
        time.sleep(wait_s)
        while not stop.is_set():
            _play_once(reader, conns, pubs, rate, stop, stats, on_message)
            stats.loops += 1
            if not loop:
                break
    return stats


def _publishers(p: Path, bus: Bus, conns: list, stats: PlayStats) -> dict:
    """A writer per topic of ``conns`` (its QoS as a ROS 2 tool's); a type without a definition is refused."""
    pubs = {}
    for c in conns:
        if c.topic in pubs:
            continue
        if not bus.types.known(c.msgtype):
            raise ValueError(f"{p}: {c.topic} is {c.msgtype}, a type without a ROS 2 Humble definition here; "
                             "leave it out with --topic")
        pubs[c.topic] = bus.publisher(c.topic, c.msgtype, qos_for(c.topic, c.msgtype, _latched(c)))
        stats.counts[c.topic] = 0
    return pubs


def _play_once(reader, conns: list, pubs: dict, rate: float, stop: threading.Event, stats: PlayStats,
               on_message: Callable[[str, int], None] | None) -> None:
    """Publish the bag's messages once through, each at its recorded time from the first (divided by ``rate``)."""
    t0_bag = t0_wall = None
    for conn, bag_ns, raw in reader.messages(connections=conns):
        if stop.is_set():
            return
        if t0_bag is None:
            t0_bag, t0_wall = bag_ns, time.monotonic()
        due = t0_wall + (bag_ns - t0_bag) * 1e-9 / rate
        delay = due - time.monotonic()
        if delay > 0 and stop.wait(delay):
            return
        pubs[conn.topic].publish(reader.deserialize(raw, conn.msgtype))
        stats.counts[conn.topic] += 1
        if on_message:
            on_message(conn.topic, bag_ns)


def echo_topic(bus: Bus, topic: str, msgtype: str | None = None, count: int | None = None,
               timeout_s: float | None = None, write: Callable[[str], None] = print,
               stop: threading.Event | None = None, best_effort: bool = False) -> int:
    """Print a topic's messages as JSON lines (``{"topic", "type", "received_ns", "msg"}``); returns how many.

    ``msgtype`` None: the type of one of :data:`KNOWN_TOPIC_TYPES` (DDS's built-in discovery topics are not read:
    Cyclone DDS's Python binding crashes taking them here). Subscribes reliable and volatile,
    transient local for the latched topics (``/tf_static``, ``/indoorpose/markers``, ``/initialpose``: their last
    message arrives), or best effort with ``best_effort`` (which also receives sensor-data publishers).
    """
    stop = stop or threading.Event()
    if msgtype is None:
        msgtype = KNOWN_TOPIC_TYPES.get(topic)
        if msgtype is None:
            raise ValueError(f"the type of {topic} is not known here; give it with --type (e.g. --type "
                             "sensor_msgs/msg/Image); known: " + ", ".join(sorted(KNOWN_TOPIC_TYPES)))
    if not bus.types.known(msgtype):
        raise ValueError(f"--type {msgtype}: no such ROS 2 message type (package/msg/Name, as in Humble)")
    latched = topic in LATCHED_TOPICS
    qos = (QosProfile("best_effort", "volatile", 10) if best_effort else
           QosProfile("reliable", "transient_local" if latched else "volatile", 10))
    sub = bus.subscription(topic, msgtype, qos)
    n = 0
    t0 = time.monotonic()
    while not stop.is_set() and (count is None or n < count):
        if timeout_s is not None and time.monotonic() - t0 > timeout_s:
            break
        for r in sub.take(timeout_s=0.1):
            write(json.dumps({"topic": topic, "type": msgtype, "received_ns": r.received_ns,
                              "msg": bus.types.to_plain(r.msg, msgtype)}, default=float))
            n += 1
            if count is not None and n >= count:
                break
    return n
