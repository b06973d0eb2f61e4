"""Live view of a tracking run in Foxglove (``track SOURCE --foxglove``), served by foxglove-sdk's WebSocket server
and optionally recorded to an MCAP file (``--foxglove-mcap``) with the same channels.

Channels (Foxglove's own schemas unless noted; frames as in docs/formats.md, "Conventions"):

================================  =================================  ===========================================
topic                             schema                             what
================================  =================================  ===========================================
``/indoorpose/map``               foxglove.SceneUpdate               the site map: a plate and a label per marker
                                                                     (sent again to each client that subscribes)
``/tf``                           tf2_msgs/msg/TFMessage (CDR)       map -> base_link (the camera's optical frame
                                                                     without a robot file); none with ``--tf none``
``/tf_static``                    tf2_msgs/msg/TFMessage (CDR)       base_link -> the optical frame (with a robot
                                                                     file; sent again to each new subscriber)
``/indoorpose/pose``              geometry_msgs/msg/                 base_link's (or the optical frame's) pose in
                                  PoseWithCovarianceStamped (CDR)    map, with its covariance
``/indoorpose/camera``            foxglove.SceneUpdate               the frustum (in camera) and the path (in map)
``/indoorpose/image``             foxglove.CompressedImage           the frame (JPEG)
``/indoorpose/detections``        foxglove.ImageAnnotations          each detection's outline and id, coloured by
                                                                     its use (:mod:`indoorpose.outputs.annotate`)
``/indoorpose/calibration``       foxglove.CameraCalibration         the camera, for the image and 3D panels
``/indoorpose/health``            JSON                               per frame: located, markers used / rejected /
                                                                     not in the map, sigma0 (px), position std
                                                                     (m), time per frame (ms): Plot panel fields
================================  =================================  ===========================================

``/tf``, ``/tf_static`` and ``/indoorpose/pose`` are ROS 2 messages (schema encoding ``ros2msg``, message encoding
``cdr``), the same types as in the bags (:mod:`indoorpose.outputs.pose_bag`) and on DDS (:mod:`indoorpose.ros2_node`): a
topic
name carries one type everywhere, and ``evaluate`` reads the pose topic of a ``--foxglove-mcap`` recording. Frames:
:mod:`indoorpose.robot_frames` (REP 105).

Messages are only built for channels that have a sink (a connected client that subscribed, or the MCAP file),
so a view nobody watches costs nearly nothing. Written here because no library turns a localization result
into these messages; the server and the encoding are foxglove-sdk's.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from indoorpose._io.bags import MessageBuilder, stamp_ns
from indoorpose.camera import Camera
from indoorpose.outputs.annotate import USE_COLORS_BGR, marker_use
from indoorpose.robot_frames import Pose, RobotFrames, fix_output, static_transforms
from indoorpose.ros_messages import QuaternionStreams, pose_message, tf_message
from indoorpose.sitemap import SiteMap
from indoorpose.vocabulary import FOXGLOVE_PORT

__all__ = ["FoxgloveView", "FOXGLOVE_TOPICS"]

#: the channels (``/tf_static`` too with a camera mounting)
FOXGLOVE_TOPICS = ("/indoorpose/map", "/tf", "/indoorpose/pose", "/indoorpose/camera", "/indoorpose/image",
                   "/indoorpose/detections", "/indoorpose/calibration", "/indoorpose/health")
_HEALTH_SCHEMA = {"type": "object", "properties": {
    k: {"type": t} for k, t in (("t", "number"), ("frame", "integer"), ("located", "boolean"),
                                ("detection", "string"), ("markers_used", "integer"), ("markers_rejected", "integer"),
                                ("markers_not_in_map", "integer"), ("sigma0_px", "number"), ("std_x_m", "number"),
                                ("std_y_m", "number"), ("std_z_m", "number"), ("frame_ms", "number"),
                                ("reason", "string"))}}
_PATH_POINTS = 5000


class FoxgloveView:
    """Publish a tracking run to Foxglove as frames come in.

    Parameters
    ----------
    site : SiteMap
    camera : Camera
    port : int, optional
        Serve the WebSocket protocol on this port (0: any free port); None: no server.
    host : str
        The address to bind (127.0.0.1: this machine only; 0.0.0.0: the network).
    mcap : path-like, optional
        Also record the channels to this MCAP file, moved into place by :meth:`close` (an interrupted run keeps
        it as ``STEM.partial.mcap``).
    jpeg_quality : int
    frames : RobotFrames, optional
        Frame names and the camera's mounting (default: REP 105's names, no mounting).
    tf_mode : {"map-base", "none"}
    header_frame : str
        The source images' ``header.frame_id`` (the camera frame when ``frames`` names none).

    Raises
    ------
    ValueError
        foxglove-sdk is not installed, or the port is in use (named).
    """

    def __init__(self, site: SiteMap, camera: Camera, port: int | None = FOXGLOVE_PORT, host: str = "127.0.0.1",
                 mcap: str | os.PathLike | None = None, jpeg_quality: int = 80, frames: RobotFrames | None = None,
                 tf_mode: str = "map-base", header_frame: str = "") -> None:
        try:
            import foxglove
            from foxglove import channels as ch
            from foxglove import messages as fm
            from foxglove.websocket import ServerListener
        except ImportError:
            raise ValueError("--foxglove needs foxglove-sdk: pip install 'indoorpose[foxglove]'") from None
        if tf_mode not in ("map-base", "none"):
            raise ValueError(f"--tf: map-base or none without odometry, got {tf_mode!r}")
        from rosbags.typesys import Stores, get_typestore

        self.fm, self.site, self.camera = fm, site, camera
        self.frames, self.tf_mode = frames or RobotFrames(), tf_mode
        self.map_frame, self.camera_frame = self.frames.map_frame, self.frames.camera(header_frame)
        self._static = static_transforms(self.frames, self.camera_frame)
        self._store = get_typestore(Stores.ROS2_HUMBLE)
        self._b = MessageBuilder(self._store, where="--foxglove")
        self._signs = QuaternionStreams()  # each stream's quaternions in one hemisphere
        self.jpeg_quality = int(jpeg_quality)
        self.ctx = foxglove.Context()
        self.server = None
        self.mcap_path = Path(mcap) if mcap else None
        self._mcap = None
        self._path: list[NDArray] = []
        self._map_due = True
        self.n_logged = 0
        import time

        self._last_write = time.perf_counter()  # the first frame's time counts from here
        c = self.ctx
        self.ch_map = ch.SceneUpdateChannel("/indoorpose/map", context=c)
        self.ch_tf = self._ros_channel("/tf", "tf2_msgs/msg/TFMessage")
        self.ch_static = self._ros_channel("/tf_static", "tf2_msgs/msg/TFMessage") if self._static else None
        self.ch_pose = self._ros_channel("/indoorpose/pose", "geometry_msgs/msg/PoseWithCovarianceStamped")
        self.ch_camera = ch.SceneUpdateChannel("/indoorpose/camera", context=c)
        self.ch_image = ch.CompressedImageChannel("/indoorpose/image", context=c)
        self.ch_det = ch.ImageAnnotationsChannel("/indoorpose/detections", context=c)
        self.ch_cal = ch.CameraCalibrationChannel("/indoorpose/calibration", context=c)
        self.ch_health = foxglove.Channel("/indoorpose/health", schema=_HEALTH_SCHEMA, context=c)
        if self.mcap_path is not None:
            parent = self.mcap_path.resolve().parent
            if not parent.is_dir():
                raise ValueError(f"--foxglove-mcap {self.mcap_path}: the folder {parent} does not exist")
            self._tmp = parent / f".{self.mcap_path.name}.{os.getpid()}.tmp"
            self._mcap = foxglove.open_mcap(self._tmp, allow_overwrite=True, context=c)
        self.viewer = threading.Event()  # set when a viewer first subscribes to a channel
        if port is not None:
            view = self

            class _Listener(ServerListener):
                def on_subscribe(self, client, channel) -> None:  # a new viewer gets the map again
                    view.viewer.set()
                    if channel.topic in ("/indoorpose/map", "/tf_static"):
                        view._map_due = True

            try:
                self.server = foxglove.start_server(name="indoorpose", host=host, port=int(port), context=c,
                                                    server_listener=_Listener())
            except RuntimeError as exc:
                self._abort_mcap()
                if "in use" in str(exc).lower():
                    raise ValueError(f"--port {port}: the address {host}:{port} is in use (another Foxglove server "
                                     "or program); choose another port with --port") from None
                raise ValueError(f"--foxglove: cannot serve on {host}:{port}: {exc}") from None

    def wait_for_viewer(self, timeout_s: float) -> bool:
        """Block until a viewer subscribes to a channel or ``timeout_s`` passes; whether one did."""
        return self.viewer.wait(timeout_s)

    def _ros_channel(self, topic: str, msgtype: str):
        import foxglove

        text, _ = self._store.generate_msgdef(msgtype, ros_version=2)
        return foxglove.Channel(topic, message_encoding="cdr", context=self.ctx,
                                schema=foxglove.Schema(name=msgtype, encoding="ros2msg", data=text.encode()))

    def _cdr(self, msg, msgtype: str) -> bytes:
        return bytes(self._store.serialize_cdr(msg, msgtype))

    @property
    def port(self) -> int | None:
        """The port served (None without a server)."""
        return None if self.server is None else int(self.server.port)

    def _ts(self, stamp_s: float):
        ns = stamp_ns(stamp_s)
        return self.fm.Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)

    def _pose(self, position, quat_xyzw):
        fm = self.fm
        x, y, z = (float(v) for v in position)
        qx, qy, qz, qw = (float(v) for v in quat_xyzw)
        return fm.Pose(position=fm.Vector3(x=x, y=y, z=z), orientation=fm.Quaternion(x=qx, y=qy, z=qz, w=qw))

    def map_update(self, stamp_s: float):
        """The site map as a SceneUpdate: per marker a plate (facing its normal) and a label."""
        fm = self.fm
        ents = []
        for m in self.site:
            z = np.asarray(m.normal, float) / np.linalg.norm(m.normal)
            y = np.asarray(m.up, float) - np.dot(m.up, z) * z
            y /= np.linalg.norm(y)
            q = Rotation.from_matrix(np.column_stack([np.cross(y, z), y, z])).as_quat()
            s = float(m.size)
            ents.append(fm.SceneEntity(
                timestamp=self._ts(stamp_s), frame_id=self.map_frame, id=f"{m.family}:{m.id}",
                cubes=[fm.CubePrimitive(pose=self._pose(m.center, q), size=fm.Vector3(x=s, y=s, z=0.004),
                                        color=fm.Color(r=0.92, g=0.92, b=0.92, a=0.9))],
                texts=[fm.TextPrimitive(pose=self._pose(np.asarray(m.center) + 0.05 * z + 0.6 * s * y, [0, 0, 0, 1]),
                                        billboard=True, font_size=14, scale_invariant=True, text=f"{m.family} {m.id}",
                                        color=fm.Color(r=1.0, g=0.75, b=0.1, a=1.0))]))
        return fm.SceneUpdate(entities=ents)

    def write(self, tracked) -> None:
        """The sink interface of :class:`~indoorpose.pipeline.track.TrackingRun`: :meth:`log` with the frame's image and
        the time since the previous frame (the first: since the view was opened)."""
        import time

        now = time.perf_counter()
        last, self._last_write = self._last_write, now
        self.log(tracked, tracked.image, now - last)

    def log(self, tracked, image: NDArray | None = None, frame_s: float = float("nan")) -> None:
        """Publish one :class:`~indoorpose.pipeline.track.TrackedFrame`, its image and the time it took
        (``frame_s``)."""
        ns = tracked.stamp_ns if tracked.stamp_ns is not None else stamp_ns(tracked.stamp_s)
        ts = self._ts(tracked.stamp_s)
        res = tracked.result
        if self._map_due and (self.ch_map.has_sinks() or (self.ch_static and self.ch_static.has_sinks())):
            self._log_map(tracked.stamp_s, ns)
        R, C = res.R_world_to_cam, res.camera_center
        located = bool(res.ok and np.all(np.isfinite(R)) and np.all(np.isfinite(C)))
        if located:
            self._log_pose(tracked, ns, ts)
        if image is not None and self.ch_image.has_sinks():
            self._log_image(image, ns, ts)
        use = marker_use(res)
        if self.ch_det.has_sinks():
            self.ch_det.log(self._annotations(ts, res, use), log_time=ns)
        if self.ch_health.has_sinks():
            self.ch_health.log(self._health(tracked, use, located, frame_s), log_time=ns)
        self.n_logged += 1

    def _log_map(self, stamp_s: float, ns: int) -> None:
        """The site map's scene, and the static transforms (once, when the first viewer is there)."""
        self.ch_map.log(self.map_update(stamp_s), log_time=ns)
        if self.ch_static is not None:
            self.ch_static.log(self._cdr(tf_message(self._b, stamp_s, self._static), "tf2_msgs/msg/TFMessage"),
                               log_time=ns)
        self._map_due = False

    def _log_pose(self, tracked, ns: int, ts) -> None:
        """A located frame: the path, the transforms and the pose with its covariance (REP 105), the frustum."""
        res = tracked.result
        C = np.asarray(res.camera_center, float)
        self._path.append(C)
        del self._path[:-_PATH_POINTS]
        if self.ch_tf.has_sinks() or self.ch_pose.has_sinks():
            out = fix_output(Pose(C, np.asarray(res.R_world_to_cam, float).T), res.pose_covariance(), self.frames,
                             self.camera_frame, self.tf_mode)
            if out.transforms and self.ch_tf.has_sinks():
                msg = tf_message(self._b, tracked.stamp_s, out.transforms, exact_ns=tracked.stamp_ns,
                                 streams=self._signs)
                self.ch_tf.log(self._cdr(msg, "tf2_msgs/msg/TFMessage"), log_time=ns)
            if self.ch_pose.has_sinks():
                msg = pose_message(self._b, out, tracked.stamp_s, self.map_frame, exact_ns=tracked.stamp_ns,
                                   streams=self._signs)
                self.ch_pose.log(self._cdr(msg, "geometry_msgs/msg/PoseWithCovarianceStamped"), log_time=ns)
        if self.ch_camera.has_sinks():
            self.ch_camera.log(self._camera_update(ts), log_time=ns)

    def _log_image(self, image: NDArray, ns: int, ts) -> None:
        """The frame as JPEG, and the camera's calibration at its size."""
        ok, buf = cv2.imencode(".jpg", np.asarray(image), [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        self.ch_image.log(self.fm.CompressedImage(timestamp=ts, frame_id=self.camera_frame, data=buf.tobytes(),
                                                  format="jpeg"), log_time=ns)
        if self.ch_cal.has_sinks():
            h, w = np.asarray(image).shape[:2]
            self.ch_cal.log(self._calibration(ts, w, h), log_time=ns)

    @staticmethod
    def _health(tracked, use: dict, located: bool, frame_s: float) -> dict:
        """The frame's health record: stamp, markers used / rejected / not in the map, sigma0, std, time."""
        res = tracked.result
        std = res.position_std_m
        s0 = res.resection.sigma0 if res.ok and res.resection is not None and res.ranging is None else None
        rec = {"t": float(tracked.stamp_s), "frame": int(tracked.index), "located": located,
               "detection": tracked.detection, "markers_used": sum(u == "used" for u in use.values()),
               "markers_rejected": sum(u in ("rejected", "down-weighted") for u in use.values()),
               "markers_not_in_map": sum(u == "not in map" for u in use.values()), "reason": res.reason}
        for k, v in (("sigma0_px", s0), ("std_x_m", std[0]), ("std_y_m", std[1]), ("std_z_m", std[2]),
                     ("frame_ms", 1000.0 * frame_s)):
            if v is not None and np.isfinite(v):
                rec[k] = float(v)
        return rec

    def _camera_update(self, ts):
        fm, cam = self.fm, self.camera
        w, h = cam.image_size or (int(2 * cam.cx + 1), int(2 * cam.cy + 1))
        d = 0.3  # metres: the frustum's depth
        image_corners = ((0, 0), (w, 0), (w, h), (0, h))
        corners = [((u - cam.cx) / cam.fx * d, (v - cam.cy) / cam.fy * d, d) for u, v in image_corners]
        pts = [fm.Point3(x=0.0, y=0.0, z=0.0)]
        pts += [fm.Point3(x=x, y=y, z=z) for x, y, z in corners]
        # LINE_LIST pairs: the apex to each corner, then the rim
        idx = [0, 1, 0, 2, 0, 3, 0, 4, 1, 2, 2, 3, 3, 4, 4, 1]
        frustum = fm.SceneEntity(timestamp=ts, frame_id=self.camera_frame, id="frustum", lines=[fm.LinePrimitive(
            type=fm.LinePrimitiveLineType.LineList, thickness=2, scale_invariant=True, points=pts, indices=idx,
            color=fm.Color(r=0.16, g=0.63, b=1.0, a=1.0))])
        path = fm.SceneEntity(timestamp=ts, frame_id=self.map_frame, id="path", lines=[fm.LinePrimitive(
            type=fm.LinePrimitiveLineType.LineStrip, thickness=2, scale_invariant=True,
            points=[fm.Point3(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in self._path],
            color=fm.Color(r=0.16, g=0.63, b=1.0, a=0.8))])
        return fm.SceneUpdate(entities=[frustum, path])

    def _calibration(self, ts, width: int, height: int):
        cam = self.camera
        model, d = cam.ros_distortion()
        return self.fm.CameraCalibration(
            timestamp=ts, frame_id=self.camera_frame, width=int(width), height=int(height), distortion_model=model,
            D=d, K=[float(v) for v in cam.K.ravel()], R=[float(v) for v in np.eye(3).ravel()],
            P=[float(v) for v in cam.rectified_projection(width, height).ravel()])

    def _annotations(self, ts, res, use):
        fm = self.fm
        points, texts = [], []
        for det in res.detections:
            b, g, r = USE_COLORS_BGR[use.get((det.family, int(det.id)), "not in map")]
            colour = fm.Color(r=r / 255, g=g / 255, b=b / 255, a=1.0)
            points.append(fm.PointsAnnotation(timestamp=ts, type=fm.PointsAnnotationType.LineLoop, thickness=3,
                                              outline_color=colour,
                                              points=[fm.Point2(x=float(u), y=float(v)) for u, v in det.corners]))
            x, y = det.corners.min(axis=0)
            texts.append(fm.TextAnnotation(timestamp=ts, position=fm.Point2(x=float(x), y=float(y) - 4),
                                           text=f"{det.id} {use.get((det.family, int(det.id)), 'not in map')}",
                                           font_size=16, text_color=colour,
                                           background_color=fm.Color(r=0, g=0, b=0, a=0.5)))
        return fm.ImageAnnotations(points=points, texts=texts)

    def _abort_mcap(self) -> Path | None:
        target = self.mcap_path  # set whenever an MCAP is open
        if self._mcap is None or target is None:
            return None
        self._mcap.close()
        self._mcap = None
        if self.n_logged == 0:
            self._tmp.unlink(missing_ok=True)
            return None
        partial = target.with_name(f"{target.stem}.partial{target.suffix}")
        if os.path.isdir(partial):  # never over a folder
            partial = target.with_name(f"{target.stem}.partial-{os.getpid()}{target.suffix}")
        os.replace(self._tmp, partial)
        return partial

    def close(self) -> None:
        """Stop serving and move the MCAP recording into place."""
        if self.server is not None:
            self.server.stop()
            self.server = None
        target = self.mcap_path  # set whenever an MCAP is open
        if self._mcap is not None and target is not None:
            from indoorpose._io.output import land

            self._mcap.close()
            self._mcap = None
            tmp = self._tmp
            land(lambda: os.replace(tmp, target), lambda: tmp.unlink(missing_ok=True))

    def abort(self) -> Path | None:
        """Stop serving; keep what was recorded as ``STEM.partial.mcap`` (None if nothing was)."""
        if self.server is not None:
            self.server.stop()
            self.server = None
        return self._abort_mcap()
