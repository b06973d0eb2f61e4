"""``indoorpose ros2 node``: a ROS 2 participant that localizes the camera of a running robot.

It subscribes to the camera's ``sensor_msgs/Image`` or ``CompressedImage`` (sensor-data QoS) and ``CameraInfo``,
optionally ``/tf`` for odometry and ``/tf_static`` for the camera's mounting, and runs the frames through the same
tracking code as ``indoorpose track`` (:class:`~indoorpose.pipeline.track.TrackingRun` over a :class:`DdsImageSource`,
the
newest frame taken and the others counted as dropped, as ``track --realtime``, into a :class:`DdsPoseSink`). It
publishes:

=============================  ===========================================  ======================================
topic                          type                                         QoS
=============================  ===========================================  ======================================
``/indoorpose/pose``           geometry_msgs/msg/PoseWithCovarianceStamped  reliable, volatile, depth 10; stamp =
                                                                            the image's
``/tf``                        tf2_msgs/msg/TFMessage                       reliable, volatile, depth 100
``/tf_static``                 tf2_msgs/msg/TFMessage                       reliable, transient local (base ->
                                                                            camera from the robot file)
``/indoorpose/markers``        visualization_msgs/msg/MarkerArray           reliable, transient local
``/diagnostics``               diagnostic_msgs/msg/DiagnosticArray          reliable, volatile, 1 Hz
``/initialpose``               geometry_msgs/msg/PoseWithCovarianceStamped  reliable, transient local; once, with
                                                                            ``initialpose``
=============================  ===========================================  ======================================

``/initialpose`` follows seed 004's start-up rule (:mod:`indoorpose.filters.startup`), which trusts a position
source when two agree within 10 cm (``StartupConfig.moved_threshold_m``): here the pose is settled when
``settle_frames`` consecutive fixes lie within that distance of their mean; it is sent once, with the fix's own
covariance.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Iterator

import numpy as np

from indoorpose._io.bags import MessageBuilder
from indoorpose.camera import Camera
from indoorpose.dds.bus import Bus
from indoorpose.dds.qos import DEFAULT, LATCHED, SENSOR_DATA, TF, TF_STATIC, QosProfile
from indoorpose.filters.startup import StartupConfig
from indoorpose.localization.localize import Localizer, LocateConfig
from indoorpose.pipeline.track import TrackConfig, TrackingRun
from indoorpose.readers.sources import Frame, FrameSource, camera_from_info, decode_ros_image
from indoorpose.robot_frames import Pose, RobotFrames, fix_output, static_transforms
from indoorpose.ros_messages import QuaternionStreams, marker_array, pose_message, tf_message
from indoorpose.sitemap import SiteMap

__all__ = ["NodeConfig", "NodeStats", "DdsImageSource", "DdsPoseSink", "run_node", "diagnostics_message", "NODE_TOPICS"]

NODE_TOPICS = {"pose": "/indoorpose/pose", "tf": "/tf", "tf_static": "/tf_static", "markers": "/indoorpose/markers",
               "diagnostics": "/diagnostics", "initialpose": "/initialpose"}


@dataclass(frozen=True)
class NodeConfig:
    """What the node listens to and publishes.

    Parameters
    ----------
    image_topic, camera_info_topic : str
        ``/compressed`` at the end of the image topic: ``sensor_msgs/CompressedImage``.
    frames : RobotFrames
    tf_mode : {"map-odom", "map-base", "none"}, optional
        None: ``map-odom`` once ``odom -> base`` arrives on ``/tf`` (with a mounting), else ``map-base``.
    initialpose : bool
        Publish ``/initialpose`` once when the pose is settled.
    max_frames : int, optional
        Stop after this many frames tracked.
    duration_s : float, optional
        Stop after this many seconds.
    camera_info_timeout_s : float
        Say (diagnostics and log) that no CameraInfo has arrived after this long.
    settle_frames, settle_m : int, float
        The ``/initialpose`` rule (``settle_m``: seed 004's 10 cm).
    """

    image_topic: str = "/camera/image_raw"
    camera_info_topic: str = "/camera/camera_info"
    frames: RobotFrames = field(default_factory=RobotFrames)
    tf_mode: str | None = None
    initialpose: bool = False
    max_frames: int | None = None
    duration_s: float | None = None
    camera_info_timeout_s: float = 2.0
    settle_frames: int = 5
    settle_m: float = StartupConfig().moved_threshold_m


@dataclass
class NodeStats:
    """Counters of a run (also published on ``/diagnostics``)."""

    received: int = 0
    tracked: int = 0
    located: int = 0
    dropped: int = 0
    rejected: int = 0
    markers_seen: int = 0
    markers_rejected: int = 0
    poses: int = 0
    initialpose_sent: bool = False
    latency_ms: deque = field(default_factory=lambda: deque(maxlen=300))
    last_reason: str = ""


class DdsImageSource(FrameSource):
    """A live source: the images of a DDS topic, newest first (the ones that arrive while a frame is tracked are
    dropped and counted).

    Parameters
    ----------
    bus : Bus
    topic : str
    stop : callable
        Returns True when the run should end (checked between takes).
    stats : NodeStats
    on_idle : callable, optional
        Called about every 0.1 s while waiting (diagnostics, CameraInfo, /tf).
    """

    live = True

    def __init__(self, bus: Bus, topic: str, stop: Callable[[], bool], stats: NodeStats,
                 on_idle: Callable[[], None] | None = None, max_pixels: int = 50_000_000) -> None:
        self.msgtype = "sensor_msgs/msg/CompressedImage" if topic.endswith("/compressed") else "sensor_msgs/msg/Image"
        self.topic = topic
        self.description = f"ROS 2 topic {topic} ({self.msgtype})"
        # best effort (as sensor data) with a deep history, so that frames arriving while one is tracked are seen
        # and counted as dropped rather than overwritten unseen in the reader
        self._sub = bus.subscription(topic, self.msgtype, QosProfile("best_effort", "volatile", 256))
        self._stop, self.stats, self._idle = stop, stats, on_idle or (lambda: None)
        self.max_pixels = max_pixels
        self.frame_id = ""
        self.receive_ns: dict[int, int] = {}

    def drain(self, timeout_s: float = 0.0) -> int:
        """Take and drop what is waiting (before the camera is known); returns how many."""
        return len(self._sub.take(timeout_s=timeout_s, n=256))

    def __iter__(self) -> Iterator[Frame]:
        i = 0
        while not self._stop():
            got = self._sub.take(timeout_s=0.1, n=256)
            self._idle()
            if not got:
                continue
            self.stats.received += len(got)
            self.stats.dropped += len(got) - 1
            r = got[-1]
            msg = r.msg
            self.frame_id = self.frame_id or str(msg.header.frame_id)
            st = msg.header.stamp
            ns = int(st.sec) * 1_000_000_000 + int(st.nanosec) if (st.sec or st.nanosec) else int(r.source_ns)
            img, err = decode_ros_image(msg, self.msgtype, self.max_pixels)
            if img is None:
                self.stats.rejected += 1
                self.stats.last_reason = err
            self.receive_ns[i] = r.received_ns
            yield Frame(i, ns * 1e-9, img, f"{self.topic}#{i}", err, ns)
            self.receive_ns.pop(i - 50, None)
            i += 1


class _Odometry:
    """``odom -> base`` transforms from ``/tf``, looked up at a stamp (nearest within 0.2 s)."""

    def __init__(self, bus: Bus, frames: RobotFrames) -> None:
        self.frames = frames
        self._sub = bus.subscription("/tf", "tf2_msgs/msg/TFMessage", TF)
        self._static = bus.subscription("/tf_static", "tf2_msgs/msg/TFMessage", TF_STATIC)
        self.history: deque = deque(maxlen=2000)
        self.mount: tuple[str, Pose] | None = None

    def poll(self, camera_frame: str) -> None:
        for r in self._sub.take(n=512):
            for t in r.msg.transforms:
                if t.header.frame_id == self.frames.odom_frame and t.child_frame_id == self.frames.base_frame:
                    s = t.header.stamp
                    self.history.append((s.sec + s.nanosec * 1e-9, _pose_of(t.transform)))
        for r in self._static.take(n=64):
            for t in r.msg.transforms:
                if t.header.frame_id == self.frames.base_frame and t.child_frame_id == camera_frame:
                    self.mount = (camera_frame, _pose_of(t.transform))

    def at(self, stamp_s: float) -> Pose | None:
        if not self.history:
            return None
        best = min(self.history, key=lambda h: abs(h[0] - stamp_s))
        return best[1] if abs(best[0] - stamp_s) <= 0.2 else None


def _pose_of(transform) -> Pose:
    tr, q = transform.translation, transform.rotation
    return Pose.from_quaternion([tr.x, tr.y, tr.z], [q.x, q.y, q.z, q.w])


class DdsPoseSink:
    """The node's outputs as a :class:`~indoorpose.pipeline.track.PoseSink`: each located frame becomes the pose,
    ``/tf`` (by the TF mode), once ``/tf_static`` and, with ``initialpose``, one ``/initialpose`` when settled.

    Parameters
    ----------
    bus : Bus
    site : SiteMap
        Published once as the (latched) MarkerArray.
    config : NodeConfig
    stats : NodeStats
    odometry : _Odometry
        ``odom -> base`` at a stamp, and the mounting from ``/tf_static``.
    camera_frame : callable
        The camera's frame (the images' header.frame_id once known).
    log : callable
    """

    def __init__(self, bus: Bus, site: SiteMap, config: NodeConfig, stats: NodeStats, odometry: "_Odometry",
                 camera_frame: Callable[[], str], log: Callable[[str], None]) -> None:
        self.config, self.stats, self.odom, self.log = config, stats, odometry, log
        self.frames = config.frames
        self.camera_frame = camera_frame
        self.b = MessageBuilder(bus.types.typestore, where="DDS")
        pose_type = "geometry_msgs/msg/PoseWithCovarianceStamped"
        self.pubs = {
            "pose": bus.publisher(NODE_TOPICS["pose"], pose_type, DEFAULT),
            "tf": bus.publisher(NODE_TOPICS["tf"], "tf2_msgs/msg/TFMessage", TF),
            "tf_static": bus.publisher(NODE_TOPICS["tf_static"], "tf2_msgs/msg/TFMessage", TF_STATIC),
            "markers": bus.publisher(NODE_TOPICS["markers"], "visualization_msgs/msg/MarkerArray", LATCHED),
        }
        if config.initialpose:
            self.pubs["initialpose"] = bus.publisher(NODE_TOPICS["initialpose"], pose_type, LATCHED)
        self.pubs["markers"].publish(marker_array(self.b, site, time.time(), self.frames.map_frame))
        self._static_sent = False
        self._recent: deque = deque(maxlen=config.settle_frames)
        self._signs = QuaternionStreams()  # each stream's quaternions in one hemisphere

    def _send_static(self, stamp_s: float, cam_frame: str) -> None:
        if self.frames.base_to_camera is None and self.odom.mount is not None:  # the mounting from /tf_static
            f = self.frames
            self.frames = RobotFrames(f.map_frame, f.odom_frame, f.base_frame, cam_frame, self.odom.mount[1],
                                      "/tf_static")
            return  # it is on /tf_static already
        static = static_transforms(self.frames, cam_frame)
        if static:
            self.pubs["tf_static"].publish(tf_message(self.b, stamp_s, static))

    def write(self, tf) -> None:
        """Publish one :class:`~indoorpose.pipeline.track.TrackedFrame`."""
        res, stats = tf.result, self.stats
        stats.markers_seen += len(res.detections)
        stats.markers_rejected += sum(not m.used for m in res.markers)
        cam_frame = self.frames.camera(self.camera_frame())
        if not self._static_sent:
            self._send_static(tf.stamp_s, cam_frame)
            self._static_sent = True
        if not res.ok:
            self._recent.clear()
            return
        stats.located += 1
        base_in_odom = self.odom.at(tf.stamp_s)
        mounted = self.frames.base_to_camera is not None
        mode = self.config.tf_mode or ("map-odom" if base_in_odom is not None and mounted else "map-base")
        if mode == "map-odom" and (base_in_odom is None or not mounted):
            mode = "none"  # nothing to publish map -> odom against at this stamp
            stats.last_reason = (f"no odom -> {self.frames.base_frame} on /tf near {tf.stamp_s:.3f} s" if mounted
                                 else "--tf map-odom: no camera mounting (--robot or /tf_static)")
        out = fix_output(Pose(np.asarray(res.camera_center, float), np.asarray(res.R_world_to_cam, float).T),
                         res.pose_covariance(), self.frames, cam_frame, mode, base_in_odom)
        msg = pose_message(self.b, out, tf.stamp_s, self.frames.map_frame, exact_ns=tf.stamp_ns, streams=self._signs)
        self.pubs["pose"].publish(msg)
        stats.poses += 1
        if out.transforms:
            self.pubs["tf"].publish(tf_message(self.b, tf.stamp_s, out.transforms, exact_ns=tf.stamp_ns,
                                               streams=self._signs))
        self._recent.append(out.pose.t)
        # seed 004's start-up threshold on the fixes: settle_frames consecutive fixes within settle_m of their mean
        settled = (len(self._recent) == self.config.settle_frames and np.max(np.linalg.norm(
            np.asarray(self._recent) - np.mean(self._recent, axis=0), axis=1)) <= self.config.settle_m)
        if self.config.initialpose and not stats.initialpose_sent and settled:
            self.pubs["initialpose"].publish(msg)
            stats.initialpose_sent = True
            p = out.pose.t
            self.log(f"ros2 node: /initialpose sent: {out.body} at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m in "
                     f"{self.frames.map_frame}")

    def close(self) -> None:
        """Nothing to finish: every message is on the wire."""

    def abort(self) -> None:
        """Nothing to keep."""
        return None


class _CameraInfo:
    """The camera from the first usable CameraInfo (or the one given), and the "none yet" notice."""

    def __init__(self, bus: Bus, config: NodeConfig, camera: Camera | None, stats: NodeStats,
                 log: Callable[[str], None]) -> None:
        self.camera, self.config, self.stats, self.log = camera, config, stats, log
        self._sub = None if camera is not None else bus.subscription(config.camera_info_topic,
                                                                     "sensor_msgs/msg/CameraInfo", SENSOR_DATA)
        self._said = False

    def poll(self, elapsed_s: float) -> None:
        if self.camera is not None or self._sub is None:
            return
        cfg = self.config
        for r in self._sub.take(n=8):
            try:
                cam, warn = camera_from_info(r.msg, cfg.image_topic, cfg.camera_info_topic)
            except Exception as exc:  # a calibration this camera model cannot hold: said, another awaited
                self.stats.last_reason = f"CameraInfo on {cfg.camera_info_topic}: {exc}"
                self.log(f"ros2 node: {self.stats.last_reason}")
                continue
            if warn:
                self.log(f"ros2 node: warning: {warn}")
            self.camera = cam
            self.stats.last_reason = ""
            self.log(f"ros2 node: camera from {cfg.camera_info_topic}: fx {cam.fx:.1f}, fy {cam.fy:.1f}, "
                     f"{len(cam.dist)} distortion coefficients")
            return
        if not self._said and elapsed_s > cfg.camera_info_timeout_s:
            self._said = True
            self.stats.last_reason = (f"no CameraInfo on {cfg.camera_info_topic} after {cfg.camera_info_timeout_s:g} "
                                      "s; frames are not tracked (give --camera)")
            self.log(f"ros2 node: {self.stats.last_reason}")


def run_node(site: SiteMap, camera: Camera | None, config: NodeConfig, locate: LocateConfig | None = None,
             track: TrackConfig | None = None, bus: Bus | None = None, stop: threading.Event | None = None,
             log: Callable[[str], None] = print, on_pose: Callable | None = None) -> NodeStats:
    """Run the node until ``stop`` is set, ``max_frames`` frames are tracked or ``duration_s`` has passed.

    The frames go through :class:`~indoorpose.pipeline.track.TrackingRun`, as in ``indoorpose track``: only the source
    (:class:`DdsImageSource`) and the sink (:class:`DdsPoseSink`) differ.

    Parameters
    ----------
    site : SiteMap
    camera : Camera, optional
        None: from the first CameraInfo on ``config.camera_info_topic``.
    config : NodeConfig
    locate, track : LocateConfig, TrackConfig, optional
        As for ``indoorpose track``.
    bus : Bus, optional
        Default: a new participant (ROS_DOMAIN_ID).
    stop : threading.Event, optional
        Set by a signal handler to end the run cleanly.
    log : callable
        One line per event (no CameraInfo yet, an unusable one, the initial pose sent).
    on_pose : callable, optional
        Called with each :class:`~indoorpose.pipeline.track.TrackedFrame` (for tests and the benchmark).

    Returns
    -------
    NodeStats
    """
    bus = bus or Bus()
    stop = stop or threading.Event()
    stats = NodeStats()
    t_start = time.monotonic()
    diag = bus.publisher(NODE_TOPICS["diagnostics"], "diagnostic_msgs/msg/DiagnosticArray", DEFAULT)
    b = MessageBuilder(bus.types.typestore, where="DDS")
    info = _CameraInfo(bus, config, camera, stats, log)
    odom = _Odometry(bus, config.frames)
    frame_times: deque = deque(maxlen=60)
    last_diag = [0.0]

    def done() -> bool:
        if stop.is_set():
            return True
        if config.duration_s is not None and time.monotonic() - t_start >= config.duration_s:
            return True
        return config.max_frames is not None and stats.tracked >= config.max_frames

    source: DdsImageSource

    def idle() -> None:  # between takes: CameraInfo, /tf, the 1 Hz diagnostics
        now = time.monotonic()
        odom.poll(config.frames.camera(source.frame_id))
        info.poll(now - t_start)
        if now - last_diag[0] >= 1.0:
            last_diag[0] = now
            diag.publish(diagnostics_message(b, stats, info.camera is not None, frame_times, config, time.time()))

    # ready before the first frame arrives, so that none is dropped for first use: with the camera, or before the
    # CameraInfo with a nominal one (the compiled kernels and the detector's first use do not depend on it)
    localizer = Localizer(site, camera, locate) if camera is not None else None
    (localizer or Localizer(site, Camera(1000.0, 1000.0, 640.0, 360.0, width=1280, height=720), locate)).warm_up()
    source = DdsImageSource(bus, config.image_topic, done, stats, idle)
    sink = DdsPoseSink(bus, site, config, stats, odom, lambda: source.frame_id, log)
    log(f"ros2 node: listening to {source.description} on domain {bus.domain}")
    while info.camera is None and not done():  # frames before the camera is known cannot be tracked
        idle()
        got = source.drain(timeout_s=0.1)
        stats.received += got
        stats.dropped += got
    if info.camera is None:
        return stats

    def on_frame(tf) -> None:
        stats.tracked += 1
        rec = source.receive_ns.get(tf.index)
        if rec is not None:
            stats.latency_ms.append((time.time_ns() - rec) / 1e6)
        frame_times.append(time.monotonic())
        if on_pose is not None:
            on_pose(tf)

    if localizer is None:
        localizer = Localizer(site, info.camera, locate)
    TrackingRun(source, localizer, track, [sink], on_frame=on_frame).run()
    idle()
    return stats


def diagnostics_message(b, stats: NodeStats, camera_known: bool, frame_times, config: NodeConfig, now_s: float):
    """``diagnostic_msgs/DiagnosticArray`` of the node: one status (OK tracking, WARN frames rejected, ERROR no
    camera) with the frame rate, latency and counters as key-value pairs."""
    t = frame_times
    rate = (len(t) - 1) / (t[-1] - t[0]) if len(t) > 1 and t[-1] > t[0] else 0.0
    lat = float(np.median(stats.latency_ms)) if stats.latency_ms else float("nan")
    level = 2 if not camera_known else (1 if stats.rejected else 0)
    message = stats.last_reason or ("tracking" if camera_known else "waiting for CameraInfo")
    values = {"frame rate (Hz)": f"{rate:.2f}", "latency median (ms)": f"{lat:.1f}",
              "frames received": stats.received, "frames tracked": stats.tracked, "frames located": stats.located,
              "frames dropped": stats.dropped, "frames rejected": stats.rejected,
              "markers seen": stats.markers_seen, "markers rejected": stats.markers_rejected,
              "image topic": config.image_topic}
    kv = [b.message("diagnostic_msgs/msg/KeyValue", key=k, value=str(v)) for k, v in values.items()]
    status = b.message("diagnostic_msgs/msg/DiagnosticStatus", level=level, name="indoorpose: localization",
                       message=message, hardware_id=config.image_topic, values=kv)
    return b.message("diagnostic_msgs/msg/DiagnosticArray", header=b.header(now_s, ""), status=[status])
