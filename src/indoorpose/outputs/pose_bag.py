"""A tracking run as a ROS bag (``indoorpose track ... --out run.mcap``): the topics a ROS 2 system and Foxglove read.

Topics (frames and conventions: docs/formats.md, "Conventions"):

=============================  ===================================  ==============================================
topic                          type                                 what
=============================  ===================================  ==============================================
``/indoorpose/pose``           geometry_msgs/PoseWithCovarianceStamped  base_link's pose in ``map`` (the optical frame's
                                                                    without a robot file), one per located frame,
                                                                    stamped with the frame's stamp
``/tf``                        tf2_msgs/TFMessage                   the same pose as map -> base_link (``--tf
                                                                    map-base``; none with ``--tf none``)
``/tf_static``                 tf2_msgs/TFMessage                   base_link -> the camera's optical frame, once
                                                                    (with a robot file; latched)
``/indoorpose/markers``        visualization_msgs/MarkerArray       the site map: a plate and a label per marker,
                                                                    once, at the first frame (latched in ROS 1)
``/indoorpose/image/compressed``  sensor_msgs/CompressedImage       with ``images``: each frame (JPEG) with the
                                                                    detections drawn
                                                                    (:mod:`indoorpose.outputs.annotate`)
``/indoorpose/camera_info``    sensor_msgs/CameraInfo               with ``images``: the camera, beside each image
=============================  ===================================  ==============================================

Frames (:mod:`indoorpose.robot_frames`, REP 105): ``map``, ``base_link`` and the camera's optical frame
(``camera_optical_frame`` by default: x right, y down, z forward, REP 103's ``_optical`` convention); the pose
is the body in the map (body to map), its covariance in ROS order (x, y, z, then rotations about the map's
fixed x, y, z axes, :meth:`~indoorpose.localization.localize.LocateResult.pose_covariance`). A variance the solver does
not
give (the orientation of the ranging methods) is written as 1e6 (a value ROS filters read as "unknown").
Frames that failed have no pose message (as in a TUM file); their images are written.
"""

from __future__ import annotations

import os

import cv2
import numpy as np
from numpy.typing import NDArray

from indoorpose._io.bags import BagWriter, stamp_ns
from indoorpose._io.output import write_error
from indoorpose.camera import Camera
from indoorpose.outputs.annotate import annotate_frame
from indoorpose.robot_frames import Pose, RobotFrames, fix_output, static_transforms
from indoorpose.ros_messages import (
    UNKNOWN_VARIANCE,
    QuaternionStreams,
    camera_info,
    marker_array,
    pose_message,
    ros_covariance,
    tf_message,
)
from indoorpose.sitemap import SiteMap

__all__ = ["PoseBagWriter", "BAG_TOPICS", "UNKNOWN_VARIANCE", "ros_covariance"]

BAG_TOPICS = {"pose": "/indoorpose/pose", "tf": "/tf", "tf_static": "/tf_static", "markers": "/indoorpose/markers",
              "image": "/indoorpose/image/compressed", "camera_info": "/indoorpose/camera_info"}
class PoseBagWriter:
    """Stream a tracking run's frames into a bag that lands atomically (:class:`~indoorpose._io.bags.BagWriter`).

    Parameters
    ----------
    path : path-like
        ``.mcap`` / ``.db3`` (ROS 2), ``.bag`` (ROS 1), or a folder name (a ROS 2 bag folder).
    site : SiteMap
        Written once as a MarkerArray.
    camera : Camera
        For the reprojection on the images and the CameraInfo.
    images : bool
        Also write each frame with its detections drawn, and the CameraInfo.
    frames : RobotFrames, optional
        The frame names and the camera's mounting (default: REP 105's names, no mounting: the optical frame's pose).
    tf_mode : {"map-base", "none"}
        What ``/tf`` carries (a bag has no odometry to publish ``map -> odom`` against).
    jpeg_quality : int
        Of the images, 1-100.
    header_frame : str
        The source images' ``header.frame_id`` (the camera frame when the robot file names none).

    Attributes
    ----------
    format : str
        ``"bag"``.
    n_written, n_frames : int
        Poses written, frames seen.
    """

    def __init__(self, path: str | os.PathLike, site: SiteMap, camera: Camera, images: bool = False,
                 frames: RobotFrames | None = None, tf_mode: str = "map-base", jpeg_quality: int = 85,
                 header_frame: str = "") -> None:
        if tf_mode not in ("map-base", "none"):
            raise ValueError(f"a bag has no odometry: --tf map-base or none, got {tf_mode!r}")
        self.path = path
        self.format = "bag"
        self.site, self.camera, self.images = site, camera, images
        self.frames = frames or RobotFrames()
        self.tf_mode = tf_mode
        self.map_frame, self.camera_frame = self.frames.map_frame, self.frames.camera(header_frame)
        self.jpeg_quality = int(jpeg_quality)
        self._bag = BagWriter(path)
        self._bag.add_topic(BAG_TOPICS["pose"], "geometry_msgs/msg/PoseWithCovarianceStamped")
        self._bag.add_topic(BAG_TOPICS["tf"], "tf2_msgs/msg/TFMessage")
        self._static = static_transforms(self.frames, self.camera_frame)
        if self._static:
            self._bag.add_topic(BAG_TOPICS["tf_static"], "tf2_msgs/msg/TFMessage", latched=True)
        self._bag.add_topic(BAG_TOPICS["markers"], "visualization_msgs/msg/MarkerArray", latched=True)
        if images:
            self._bag.add_topic(BAG_TOPICS["image"], "sensor_msgs/msg/CompressedImage")
            self._bag.add_topic(BAG_TOPICS["camera_info"], "sensor_msgs/msg/CameraInfo")
        self._seq = 0
        self._map_written = False
        self._signs = QuaternionStreams()  # each stream's quaternions in one hemisphere
        self.n_written = 0
        self.n_frames = 0

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic."""
        return dict(self._bag.counts)

    def write(self, tracked, image: NDArray | None = None) -> None:
        """Append one :class:`~indoorpose.pipeline.track.TrackedFrame` (and its image, drawn on, when ``images``:
        ``image``, else the frame's own).

        Raises
        ------
        FileFormatError
            The bag cannot be written (a full disk): the message names it.
        """
        try:
            self._write(tracked, image if image is not None else getattr(tracked, "image", None))
        except OSError as exc:
            raise write_error(exc, self.path) from exc

    def _write(self, tracked, image) -> None:
        w = self._bag
        exact = getattr(tracked, "stamp_ns", None)
        ns = exact if exact is not None else stamp_ns(tracked.stamp_s)
        self.n_frames += 1
        if not self._map_written:
            w.write(BAG_TOPICS["markers"], ns, self.marker_array(tracked.stamp_s))
            if self._static:
                w.write(BAG_TOPICS["tf_static"], ns, tf_message(w, tracked.stamp_s, self._static, self._seq))
            self._map_written = True
        res = tracked.result
        R = res.R_world_to_cam
        if res.ok and np.all(np.isfinite(R)) and np.all(np.isfinite(res.camera_center)):
            out = fix_output(Pose(np.asarray(res.camera_center, float), np.asarray(R, float).T),
                             res.pose_covariance(), self.frames, self.camera_frame, self.tf_mode)
            w.write(BAG_TOPICS["pose"], ns, pose_message(w, out, tracked.stamp_s, self.map_frame, self._seq, exact,
                                                         self._signs))
            if out.transforms:
                w.write(BAG_TOPICS["tf"], ns, tf_message(w, tracked.stamp_s, out.transforms, self._seq, exact,
                                                         self._signs))
            self.n_written += 1
        if self.images and image is not None:
            drawn = annotate_frame(image, res, self.camera, self.site)
            ok, buf = cv2.imencode(".jpg", drawn, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
            header = w.header(tracked.stamp_s, self.camera_frame, seq=self._seq, exact_ns=exact)
            w.write(BAG_TOPICS["image"], ns, w.message("sensor_msgs/msg/CompressedImage", header=header,
                                                        format="jpeg", data=buf.ravel()))
            w.write(BAG_TOPICS["camera_info"], ns, self.camera_info(header, drawn.shape[1], drawn.shape[0]))
        self._seq += 1

    def camera_info(self, header, width: int, height: int):
        """``sensor_msgs/CameraInfo`` of the camera (:func:`~indoorpose.ros_messages.camera_info`)."""
        return camera_info(self._bag, self.camera, header, width, height)

    def marker_array(self, stamp_s: float):
        """The site map (:func:`~indoorpose.ros_messages.marker_array`)."""
        return marker_array(self._bag, self.site, stamp_s, self.map_frame)

    def close(self) -> None:
        """Finish the bag and move it into place (the run finished)."""
        self._bag.commit()

    def abort(self):
        """Leave the target as it was; returns where the partial bag was kept (None if nothing was written)."""
        return self._bag.abort()

    def discard(self) -> None:
        """Leave the target as it was and keep nothing."""
        self._bag.discard()
