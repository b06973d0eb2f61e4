"""The QoS profiles ROS 2 gives its topics (rmw ``qos_profiles.h``, tf2_ros, nav2), as plain values, and the DDS rule
for whether a subscriber's request matches a publisher's offer.

Kept as plain frozen dataclasses so that the table of what indoorpose offers against what ROS 2 tools request can be
checked without DDS (:data:`ROS_TOOL_REQUESTS`); :func:`cyclone_qos` turns one into Cyclone DDS's ``Qos``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

__all__ = ["QosProfile", "SENSOR_DATA", "DEFAULT", "TF", "TF_STATIC", "LATCHED", "compatible", "cyclone_qos",
           "ROS_TOOL_REQUESTS"]


@dataclass(frozen=True)
class QosProfile:
    """A ROS 2 QoS profile (history keep-last ``depth``).

    Parameters
    ----------
    reliability : {"reliable", "best_effort"}
    durability : {"volatile", "transient_local"}
    depth : int
        Keep-last history depth.
    """

    reliability: Literal["reliable", "best_effort"] = "reliable"
    durability: Literal["volatile", "transient_local"] = "volatile"
    depth: int = 10

    def __post_init__(self) -> None:
        if self.reliability not in ("reliable", "best_effort"):
            raise ValueError(f"reliability must be reliable or best_effort, got {self.reliability!r}")
        if self.durability not in ("volatile", "transient_local"):
            raise ValueError(f"durability must be volatile or transient_local, got {self.durability!r}")
        if int(self.depth) != self.depth or self.depth < 1:
            raise ValueError(f"depth must be a positive integer, got {self.depth}")


#: rmw_qos_profile_sensor_data: camera images
SENSOR_DATA = QosProfile("best_effort", "volatile", 5)
#: rmw_qos_profile_default: poses, diagnostics
DEFAULT = QosProfile("reliable", "volatile", 10)
#: tf2_ros DynamicBroadcasterQoS / DynamicListenerQoS: /tf
TF = QosProfile("reliable", "volatile", 100)
#: tf2_ros StaticBroadcasterQoS: /tf_static (a late listener gets the last message)
TF_STATIC = QosProfile("reliable", "transient_local", 1)
#: a latched topic (the site map, /initialpose): transient local, the last message kept
LATCHED = QosProfile("reliable", "transient_local", 1)


def compatible(offered: QosProfile, requested: QosProfile) -> bool:
    """Whether a subscriber requesting ``requested`` receives from a publisher offering ``offered`` (DDS's
    request-offered rule: reliable needs reliable, transient local needs transient local; history never blocks)."""
    rel = offered.reliability == "reliable" or requested.reliability == "best_effort"
    dur = offered.durability == "transient_local" or requested.durability == "volatile"
    return rel and dur


#: what ROS 2 tools request by default, by topic (the subscriptions a robot's stack makes to indoorpose's topics)
ROS_TOOL_REQUESTS: dict[str, list[tuple[str, QosProfile]]] = {
    "/indoorpose/pose": [("rviz2 PoseWithCovariance display", QosProfile("reliable", "volatile", 5)),
                         ("robot_localization ekf_node pose input", QosProfile("reliable", "volatile", 10)),
                         ("ros2 topic echo / ros2 bag record (reliable)", DEFAULT)],
    "/tf": [("tf2_ros TransformListener", TF), ("rviz2 TF display", TF)],
    "/tf_static": [("tf2_ros TransformListener (static)", QosProfile("reliable", "transient_local", 100))],
    "/indoorpose/markers": [("rviz2 MarkerArray display (default)", QosProfile("reliable", "volatile", 5)),
                            ("rviz2 MarkerArray display, durability Transient Local",
                             QosProfile("reliable", "transient_local", 5))],
    "/diagnostics": [("rqt_robot_monitor / diagnostic_aggregator", QosProfile("reliable", "volatile", 10))],
    "/initialpose": [("nav2 amcl", QosProfile("reliable", "volatile", 10))],
}


def cyclone_qos(profile: QosProfile):
    """The Cyclone DDS ``Qos`` of a profile."""
    from cyclonedds.core import Policy, Qos

    rel = (Policy.Reliability.Reliable(max_blocking_time=100_000_000) if profile.reliability == "reliable"
           else Policy.Reliability.BestEffort)
    dur = Policy.Durability.TransientLocal if profile.durability == "transient_local" else Policy.Durability.Volatile
    return Qos(rel, dur, Policy.History.KeepLast(int(profile.depth)))

