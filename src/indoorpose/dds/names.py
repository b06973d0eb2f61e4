"""ROS 2 names as the rmw layer writes them on DDS (rmw_dds_common / rmw_cyclonedds conventions).

A ROS topic ``/camera/image_raw`` is the DDS topic ``rt/camera/image_raw`` (``rq/``, ``rr/`` for service requests
and replies, not used here); the message type ``sensor_msgs/msg/Image`` is the DDS type
``sensor_msgs::msg::dds_::Image_``. Written by hand: they are a few string rules, and the ROS packages that hold
them need a ROS install.
"""

from __future__ import annotations

import re

__all__ = ["dds_topic", "ros_topic", "dds_type", "ros_type", "check_topic"]

_TOPIC = re.compile(r"^/?[A-Za-z_~][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$")
_TYPE = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)/(msg)/([A-Z][A-Za-z0-9]*)$")


def check_topic(topic: str) -> str:
    """``topic`` as an absolute ROS 2 topic name (``image`` -> ``/image``).

    Raises
    ------
    ValueError
        Not a valid ROS 2 topic name (letters, digits and ``_`` in ``/``-separated tokens, none starting with a
        digit), named.
    """
    if not isinstance(topic, str) or not _TOPIC.match(topic) or topic.endswith("/") or "//" in topic:
        raise ValueError(f"{topic!r} is not a ROS 2 topic name (e.g. /camera/image_raw: tokens of letters, digits "
                         "and _, not starting with a digit)")
    return topic if topic.startswith("/") else "/" + topic


def dds_topic(topic: str) -> str:
    """The DDS topic of a ROS 2 topic: ``/tf`` -> ``rt/tf``."""
    return "rt" + check_topic(topic)


def ros_topic(dds_name: str) -> str | None:
    """The ROS 2 topic of a DDS topic name (``rt/tf`` -> ``/tf``), None for names that are not ROS topics."""
    return dds_name[2:] if dds_name.startswith("rt/") else None


def dds_type(msgtype: str) -> str:
    """The DDS type name of a ROS 2 message type: ``geometry_msgs/msg/Pose`` -> ``geometry_msgs::msg::dds_::Pose_``.

    Raises
    ------
    ValueError
        Not ``package/msg/Name``.
    """
    m = _TYPE.match(msgtype)
    if not m:
        raise ValueError(f"{msgtype!r} is not a ROS 2 message type (package/msg/Name)")
    return f"{m.group(1)}::msg::dds_::{m.group(3)}_"


def ros_type(dds_name: str) -> str | None:
    """The ROS 2 message type of a DDS type name (the inverse of :func:`dds_type`), None when not one."""
    m = re.match(r"^([A-Za-z][A-Za-z0-9_]*)::msg::dds_::([A-Za-z0-9]+)_$", dds_name)
    return f"{m.group(1)}/msg/{m.group(2)}" if m else None
