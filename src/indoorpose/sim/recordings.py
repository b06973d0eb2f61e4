"""Rendered frames as the recordings a robot leaves: a video file and a ROS 2 bag of camera images.

So that ``indoorpose track`` and ``evaluate`` can be tried on a video and on a bag without hardware. The bag
holds ``sensor_msgs/msg/Image`` (mono8) messages stamped in their headers, a ``CompressedImage`` topic (PNG)
beside them, the camera's ``sensor_msgs/CameraInfo`` and the true poses (``geometry_msgs/PoseStamped``),
written with rosbags (MCAP storage, the ROS 2 default since Iron).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from indoorpose.camera import Camera

__all__ = ["write_video", "write_ros2_bag", "BAG_TOPIC", "TRUTH_TOPIC"]

#: the image topic of the bags written here
BAG_TOPIC = "/camera/image_raw"
#: the true camera poses in those bags
TRUTH_TOPIC = "/groundtruth/pose"


def write_video(path: str | os.PathLike, images: Sequence[NDArray[np.uint8]], fps: float) -> Path:
    """Write grey frames as an MPEG-4 video (OpenCV's ``mp4v``), atomically.

    Parameters
    ----------
    path : path-like
        Usually ``.mp4``.
    images : sequence of ndarray (H, W) uint8
        One size.
    fps : float

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    OSError
        OpenCV has no MPEG-4 encoder here.
    """
    path = Path(path)
    h, w = images[0].shape[:2]
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix or ".mp4", dir=path.parent)
    os.close(fd)
    try:
        vw = cv2.VideoWriter(tmp, cv2.VideoWriter.fourcc(*"mp4v"), float(fps), (w, h), isColor=True)
        if not vw.isOpened():
            raise OSError(f"{path}: OpenCV cannot write MPEG-4 video here")
        for img in images:
            vw.write(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
        vw.release()
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def write_ros2_bag(path: str | os.PathLike, images: Sequence[NDArray[np.uint8]], stamps_s: Sequence[float],
                   topic: str = BAG_TOPIC, camera: Camera | None = None,
                   truth: tuple[ArrayLike, ArrayLike] | None = None) -> Path:
    """Write frames as a ROS 2 bag folder (``metadata.yaml`` + MCAP), replacing ``path`` whole.

    Parameters
    ----------
    path : path-like
        The bag folder to create.
    images : sequence of ndarray (H, W) uint8
    stamps_s : sequence of float
        Header stamps, seconds (the bag's receive times are the same plus 1 ms).
    topic : str
        ``sensor_msgs/msg/Image`` topic; ``TOPIC/compressed`` holds the same frames as PNG.
    camera : Camera, optional
        Written as ``sensor_msgs/CameraInfo`` on the topic's sibling ``camera_info`` with each frame.
    truth : (positions (N, 3), R_world_to_cam (N, 3, 3)), optional
        The true camera poses, as ``geometry_msgs/PoseStamped`` in ``map`` on :data:`TRUTH_TOPIC`.

    Returns
    -------
    Path
    """
    from scipy.spatial.transform import Rotation

    from indoorpose._io.bags import BagWriter, stamp_ns
    from indoorpose.ros_messages import camera_info

    path = Path(path)
    info_topic = topic.rsplit("/", 1)[0] + "/camera_info"
    with BagWriter(path) as w:
        w.add_topic(topic, "sensor_msgs/msg/Image")
        w.add_topic(topic + "/compressed", "sensor_msgs/msg/CompressedImage")
        if camera is not None:
            w.add_topic(info_topic, "sensor_msgs/msg/CameraInfo")
        if truth is not None:
            w.add_topic(TRUTH_TOPIC, "geometry_msgs/msg/PoseStamped")
            pos = np.asarray(truth[0], float).reshape(-1, 3)
            R_world_to_cam = np.asarray(truth[1], float).reshape(-1, 3, 3)
            quat = Rotation.from_matrix(np.transpose(R_world_to_cam, (0, 2, 1))).as_quat()
        for k, (img, t) in enumerate(zip(images, stamps_s)):
            header = w.header(t, "camera_optical_frame")
            ns = stamp_ns(t) + 1_000_000
            w.write(topic, ns, w.message("sensor_msgs/msg/Image", header=header, height=img.shape[0],
                                         width=img.shape[1], encoding="mono8", is_bigendian=0, step=img.shape[1],
                                         data=np.ascontiguousarray(img).ravel()))
            ok, buf = cv2.imencode(".png", img)
            w.write(topic + "/compressed", ns, w.message("sensor_msgs/msg/CompressedImage", header=header,
                                                         format="png", data=buf.ravel()))
            if camera is not None:
                w.write(info_topic, ns, camera_info(w, camera, header, img.shape[1], img.shape[0]))
            if truth is not None:
                w.write(TRUTH_TOPIC, ns, w.message("geometry_msgs/msg/PoseStamped", header=w.header(t, "map"),
                                                   pose=w.pose(pos[k], quat[k])))
    return path
