"""The ROS messages indoorpose publishes, built over a :class:`~indoorpose._io.bags.MessageBuilder`: one definition
for the bags (:mod:`indoorpose.outputs.pose_bag`) and the live DDS node (:mod:`indoorpose.ros2_node`).

Covariances are in ROS order (x, y, z, then rotations about the fixed axes of the parent frame); a variance the
solver does not give (the orientation of the ranging methods) is written as :data:`UNKNOWN_VARIANCE` (a value ROS
filters read as "unknown").
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from indoorpose.camera import Camera
from indoorpose.geometry import Hemisphere
from indoorpose.robot_frames import FixOutput
from indoorpose.sitemap import SiteMap

__all__ = ["UNKNOWN_VARIANCE", "ros_covariance", "QuaternionStreams", "pose_message", "tf_message", "marker_array",
           "camera_info"]

#: written for a variance the solver does not give
UNKNOWN_VARIANCE = 1e6


def ros_covariance(cov: NDArray[np.float64]) -> NDArray[np.float64]:
    """A (6, 6) covariance as the 36 numbers of ``PoseWithCovariance`` (row-major), unknown blocks filled.

    An unknown variance (NaN on the diagonal) becomes ``UNKNOWN_VARIANCE`` with its row and column 0; an unknown
    cross term between known variances becomes 0.
    """
    c = np.array(cov, float).reshape(6, 6)
    unknown = ~np.isfinite(np.diag(c))
    c[unknown, :] = 0.0
    c[:, unknown] = 0.0
    c[~np.isfinite(c)] = 0.0
    c[unknown, unknown] = UNKNOWN_VARIANCE
    return c.ravel()


class QuaternionStreams:
    """The quaternions of a publisher's streams, each kept in one hemisphere (:class:`~indoorpose.geometry.Hemisphere`
    per topic and frame pair): ``q`` and ``-q`` are the same rotation, and a plot of a pose topic's components or
    a consumer that interpolates them needs no sign flips between messages."""

    def __init__(self) -> None:
        self._streams: dict[object, Hemisphere] = {}

    def follow(self, key: object, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """``q`` (4,) or ``-q``, in the hemisphere of the last quaternion of stream ``key``."""
        return self._streams.setdefault(key, Hemisphere()).follow(q)


def _quaternion(q: NDArray[np.float64], key: object, streams: QuaternionStreams | None) -> NDArray[np.float64]:
    return q if streams is None else streams.follow(key, q)


def pose_message(b, out: FixOutput, stamp_s: float, map_frame: str, seq: int = 0, exact_ns: int | None = None,
                 streams: QuaternionStreams | None = None):
    """``geometry_msgs/PoseWithCovarianceStamped`` of a fix (:func:`~indoorpose.robot_frames.fix_output`);
    ``exact_ns``: the image's stamp in nanoseconds, carried unchanged; ``streams``: the publisher's quaternion
    signs (None: ``w >= 0``)."""
    q = _quaternion(out.pose.quaternion, ("pose", map_frame), streams)
    return b.message("geometry_msgs/msg/PoseWithCovarianceStamped",
                     header=b.header(stamp_s, map_frame, seq=seq, exact_ns=exact_ns),
                     pose=b.message("geometry_msgs/msg/PoseWithCovariance", pose=b.pose(out.pose.t, q),
                                    covariance=ros_covariance(out.covariance)))


def tf_message(b, stamp_s: float, transforms, seq: int = 0, exact_ns: int | None = None,
               streams: QuaternionStreams | None = None):
    """A ``tf2_msgs/TFMessage`` of ``(parent, child, Pose)`` transforms at ``stamp_s`` (``exact_ns``, ``streams``:
    as :func:`pose_message`, one stream per frame pair)."""
    return b.message("tf2_msgs/msg/TFMessage", transforms=[
        b.message("geometry_msgs/msg/TransformStamped", header=b.header(stamp_s, parent, seq=seq, exact_ns=exact_ns),
                  child_frame_id=child, transform=b.transform(p.t, _quaternion(p.quaternion, (parent, child), streams)))
        for parent, child, p in transforms])


def marker_array(b, site: SiteMap, stamp_s: float, map_frame: str):
    """The site map as a ``visualization_msgs/MarkerArray``: per marker a thin plate (CUBE, its side, facing its
    normal) and its label."""
    header = b.header(stamp_s, map_frame)
    colour = b.message("std_msgs/msg/ColorRGBA", r=0.92, g=0.92, b=0.92, a=0.9)
    label_colour = b.message("std_msgs/msg/ColorRGBA", r=1.0, g=0.75, b=0.1, a=1.0)
    out = []
    for k, m in enumerate(site):
        z = np.asarray(m.normal, float) / np.linalg.norm(m.normal)
        y = np.asarray(m.up, float) - np.dot(m.up, z) * z
        y /= np.linalg.norm(y)
        q = Rotation.from_matrix(np.column_stack([np.cross(y, z), y, z])).as_quat()
        size = float(m.size)
        plate = b.message("visualization_msgs/msg/Marker", header=header, ns="indoorpose/markers", id=2 * k,
                          type=1, action=0, pose=b.pose(m.center, q), color=colour,
                          scale=b.message("geometry_msgs/msg/Vector3", x=size, y=size, z=0.004))
        label = b.message("visualization_msgs/msg/Marker", header=header, ns="indoorpose/labels",
                          id=2 * k + 1, type=9, action=0, text=f"{m.family} {m.id}", color=label_colour,
                          pose=b.pose(np.asarray(m.center) + 0.05 * z + 0.6 * size * y, [0, 0, 0, 1]),
                          scale=b.message("geometry_msgs/msg/Vector3", x=0.0, y=0.0, z=0.08))
        out += [plate, label]
    return b.message("visualization_msgs/msg/MarkerArray", markers=out)


def camera_info(b, camera: Camera, header, width: int, height: int):
    """``sensor_msgs/CameraInfo`` of a camera (plumb_bob or rational_polynomial).

    ``P``: :meth:`~indoorpose.camera.Camera.rectified_projection`.
    """
    model, d = camera.ros_distortion()
    fields = {"k": camera.K.ravel(), "d": np.array(d, float), "r": np.eye(3).ravel(),
              "p": camera.rectified_projection(width, height).ravel()}
    if b.ros1:
        fields = {k.upper(): v for k, v in fields.items()}
    return b.message("sensor_msgs/msg/CameraInfo", header=header, width=int(width), height=int(height),
                     distortion_model=model, **fields)
