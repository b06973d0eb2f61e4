"""A ROS 2 participant on DDS: publish and subscribe by ROS topic name and message type, with ROS 2's QoS.

One Cyclone DDS ``DomainParticipant`` in the domain ``ROS_DOMAIN_ID`` (default 0); topics and types are named as
rmw does (:mod:`~indoorpose.dds.names`), messages are rosbags message objects converted by
:class:`~indoorpose.dds.messages.MessageTypes`. ``loopback=True`` (the ``--loopback`` option) uses the shipped
one-machine configuration (``data/cyclonedds-loopback.xml``: the loopback interface, unicast discovery) unless
``CYCLONEDDS_URI`` is set.
"""

from __future__ import annotations

import os
import time
from importlib import resources

from indoorpose.dds.messages import MessageTypes
from indoorpose.dds.names import check_topic, dds_topic
from indoorpose.dds.qos import QosProfile, cyclone_qos

__all__ = ["Bus", "domain_id", "loopback_config", "Received"]


def domain_id(value: str | int | None = None) -> int:
    """The DDS domain: ``value``, else ``ROS_DOMAIN_ID``, else 0.

    Raises
    ------
    ValueError
        Not an integer 0-232 (the range ROS 2 allows), naming where it came from.
    """
    where = "--domain"
    if value is None:
        value, where = os.environ.get("ROS_DOMAIN_ID", "0") or "0", "ROS_DOMAIN_ID"
    try:
        d = int(str(value).strip())
    except ValueError:
        raise ValueError(f"{where}={value!r} is not a domain id (an integer 0-232)") from None
    if not 0 <= d <= 232:
        raise ValueError(f"{where}={d} is outside ROS 2's domain ids 0-232")
    return d


def loopback_config() -> str:
    """The path of the shipped one-machine Cyclone DDS configuration."""
    return str(resources.files("indoorpose") / "data" / "cyclonedds-loopback.xml")


class Received:
    """One message taken from a topic: ``msg`` (rosbags object), ``source_ns`` (the writer's source timestamp, ns),
    ``received_ns`` (this machine's clock when taken, ns)."""

    __slots__ = ("msg", "source_ns", "received_ns")

    def __init__(self, msg, source_ns: int, received_ns: int) -> None:
        self.msg, self.source_ns, self.received_ns = msg, source_ns, received_ns


class _Publisher:
    def __init__(self, bus: "Bus", topic: str, msgtype: str, qos: QosProfile) -> None:
        from cyclonedds.pub import DataWriter
        from cyclonedds.topic import Topic

        self.topic, self.msgtype, self.qos = topic, msgtype, qos
        self._types = bus.types
        t = bus._topic(topic, msgtype, Topic)
        self._writer = DataWriter(bus.open_participant(), t, qos=cyclone_qos(qos))
        self.count = 0

    def publish(self, msg, source_ns: int | None = None) -> None:
        """Write a rosbags message object (``source_ns``: the DDS source timestamp, default now)."""
        self._writer.write(self._types.wire_sample(msg, self.msgtype), timestamp=source_ns)
        self.count += 1

    def matched(self) -> int:
        """Subscriptions matched so far."""
        return len(self._writer.get_matched_subscriptions())

    def flush(self, timeout_s: float = 1.0) -> bool:
        """Wait until every reliable subscriber has acknowledged what was written (at most ``timeout_s``)."""
        from cyclonedds.util import duration

        try:
            return bool(self._writer.wait_for_acks(duration(seconds=timeout_s)))
        except Exception:  # a best-effort writer, or no subscriber: nothing to wait for
            return True


class _Subscription:
    def __init__(self, bus: "Bus", topic: str, msgtype: str, qos: QosProfile) -> None:
        from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState, WaitSet
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        self.topic, self.msgtype = topic, msgtype
        self._types = bus.types
        t = bus._topic(topic, msgtype, Topic)
        self._reader = DataReader(bus.open_participant(), t, qos=cyclone_qos(qos))
        self._cond = ReadCondition(self._reader, SampleState.Any | ViewState.Any | InstanceState.Any)
        self._waitset = WaitSet(bus.open_participant())
        self._waitset.attach(self._cond)
        self.count = 0

    def take(self, timeout_s: float = 0.0, n: int = 64) -> list[Received]:
        """The messages waiting (at most ``n``), waiting up to ``timeout_s`` for the first."""
        from cyclonedds.util import duration

        samples = self._reader.take(N=n)
        if not samples and timeout_s > 0:
            self._waitset.wait(duration(seconds=timeout_s))
            samples = self._reader.take(N=n)
        now = time.time_ns()
        out = []
        for s in samples:
            info = getattr(s, "sample_info", None)
            if info is not None and not info.valid_data:
                continue
            out.append(Received(s.msg, int(info.source_timestamp) if info is not None else now, now))
        self.count += len(out)
        return out

    def matched(self) -> int:
        """Publications matched so far."""
        return len(self._reader.get_matched_publications())


class Bus:
    """A DDS participant speaking ROS 2.

    Parameters
    ----------
    domain : int or str, optional
        Default: ``ROS_DOMAIN_ID`` or 0.
    loopback : bool
        Use the one-machine configuration (unless ``CYCLONEDDS_URI`` is set).
    types : MessageTypes, optional

    Raises
    ------
    ValueError
        cyclonedds is not installed, or the domain is invalid.
    """

    def __init__(self, domain: int | str | None = None, loopback: bool = False,
                 types: MessageTypes | None = None) -> None:
        self.types = types or MessageTypes()
        self.domain = domain_id(domain)
        if loopback and not os.environ.get("CYCLONEDDS_URI"):
            # Cyclone DDS reads its configuration from the environment when the first participant is created
            os.environ["CYCLONEDDS_URI"] = "file://" + loopback_config()
        from cyclonedds.domain import DomainParticipant

        self.participant: DomainParticipant | None = DomainParticipant(self.domain)
        self._topics: dict[str, tuple[object, str]] = {}
        self._publishers: list[_Publisher] = []

    def open_participant(self):
        """The domain participant; RuntimeError once :meth:`close` has left the domain."""
        if self.participant is None:
            raise RuntimeError(f"the DDS bus of domain {self.domain} is closed")
        return self.participant

    def _topic(self, topic: str, msgtype: str, Topic):
        topic = check_topic(topic)
        if topic in self._topics:
            t, known = self._topics[topic]
            if known != msgtype:
                raise ValueError(f"{topic} carries {known}; it cannot also carry {msgtype}")
            return t
        t = Topic(self.open_participant(), dds_topic(topic), self.types.struct(msgtype))
        self._topics[topic] = (t, msgtype)
        return t

    def publisher(self, topic: str, msgtype: str, qos: QosProfile) -> _Publisher:
        """A writer of ``msgtype`` on the ROS topic ``topic``."""
        pub = _Publisher(self, topic, msgtype, qos)
        self._publishers.append(pub)
        return pub

    def subscription(self, topic: str, msgtype: str, qos: QosProfile) -> _Subscription:
        """A reader of ``msgtype`` on the ROS topic ``topic``."""
        return _Subscription(self, topic, msgtype, qos)

    def close(self, flush_s: float = 1.0) -> None:
        """Leave the domain: first wait (up to ``flush_s`` in all) until reliable subscribers have everything
        written (the last pose of a run is not lost on exit), then delete the participant's entities."""
        end = time.monotonic() + flush_s
        for pub in self._publishers:
            if pub.qos.reliability == "reliable":
                pub.flush(max(end - time.monotonic(), 0.0))
        self._publishers.clear()
        self.participant = None
        self._topics.clear()

    def __enter__(self) -> "Bus":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
