"""Frame sources for ``indoorpose track``: image folders, video files, cameras and streams
(``cv2.VideoCapture``), and ROS 1 / ROS 2 bags (``.bag``, ``.db3``, ``.mcap``, read with rosbags).

Every source yields :class:`Frame` records in order, with a time stamp in seconds; a frame that
cannot be decoded is yielded with ``image=None`` and the reason, so a batch never stops on one bad
frame.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterator, Literal, Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

from indoorpose._io.errors import FileFormatError
from indoorpose._io.images import IMAGE_SUFFIXES, MAX_PIXELS, image_size, list_images, read_image, to_8bit
from indoorpose._io.inputs import note_input

if TYPE_CHECKING:
    from indoorpose.camera import Camera

__all__ = ["Frame", "FrameSource", "MemorySource", "FolderSource", "VideoSource", "BagSource", "open_source",
           "decode_ros_image",
           "camera_from_info", "is_rectified_topic", "VIDEO_SUFFIXES", "BAG_SUFFIXES", "IMAGE_MSGTYPES",
               "CAMERA_INFO_MSGTYPE"]

VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".wmv")
BAG_SUFFIXES = (".bag", ".db3", ".mcap")
IMAGE_MSGTYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
CAMERA_INFO_MSGTYPE = "sensor_msgs/msg/CameraInfo"


@dataclass(frozen=True)
class Frame:
    """One frame of a source.

    Attributes
    ----------
    index : int
        Position in the source (0-based, before ``every``/``start``/``end`` selection).
    stamp_s : float
        Time stamp, seconds (bag header stamps, video positions, file-name stamps, or index / fps).
    image : ndarray (H, W) uint8 or None
        Grey image; None when it could not be decoded.
    name : str
        File name, or ``source#index`` / ``topic#index``.
    error : str
        Why the image is None.
    stamp_ns : int or None
        The stamp exactly, in integer nanoseconds, when the source has one (a ROS message header): outputs carry it
        unchanged (a float of seconds since 1970 resolves only about 0.24 microseconds).
    """

    index: int
    stamp_s: float
    image: NDArray[np.uint8] | None
    name: str
    error: str = ""
    stamp_ns: int | None = None


class FrameSource(ABC):
    """Base class: iterate frames; ``len()`` is the frame count when known (else 0).

    ``live`` is True for cameras and streams, which deliver frames at their own rate (a recorded
    source is read as fast as it is asked for).
    """

    description = "frames"
    live = False

    @abstractmethod
    def __iter__(self) -> Iterator[Frame]:
        """The frames in order."""

    def __len__(self) -> int:
        return 0

    def frames(self, decode_from: int = 0, stop: int | None = None) -> Iterator[Frame]:
        """The frames of index ``< stop`` in order; those before ``decode_from`` may come without their image
        (``image`` None), for their stamps: sources that can skip decoding do so."""
        for f in self:
            if stop is not None and f.index >= stop:
                return
            yield f if f.index >= decode_from else Frame(f.index, f.stamp_s, None, f.name, "not decoded", f.stamp_ns)

    def decode_jobs(self, decode_from: int = 0, stop: int | None = None
                    ) -> Iterator[tuple[Frame, Callable[[], tuple[NDArray[np.uint8] | None, str]] | None]] | None:
        """The frames of :meth:`frames` without their images, each with the job that decodes it (``() -> (image,
        error)``; None when there is nothing to decode), for readers that decode several frames at once
        (:class:`~indoorpose.readers.frame_readers.ReadAhead`); None instead of an iterator when the source can
        only decode in order (a video, a bag, a stream)."""
        return None

    @property
    def rate_hz(self) -> float | None:
        """Frames per second of the source as recorded (None when unknown)."""
        return None



class MemorySource(FrameSource):
    """Frames already in memory (a rendered sequence, a test's images), in order.

    Parameters
    ----------
    images : sequence of ndarray (H, W) uint8
    stamps_s : sequence of float
        Seconds, one per image.
    names : sequence of str, optional
        Default ``#index``.
    """

    description = "frames in memory"

    def __init__(self, images, stamps_s, names=None) -> None:
        if len(images) != len(stamps_s) or (names is not None and len(names) != len(images)):
            raise ValueError(f"MemorySource: {len(images)} images, {len(stamps_s)} stamps"
                             + ("" if names is None else f", {len(names)} names"))
        self._images, self._stamps = list(images), [float(t) for t in stamps_s]
        self._names = list(names) if names is not None else [f"#{i}" for i in range(len(self._images))]

    def __iter__(self) -> Iterator[Frame]:
        for i, (img, t, name) in enumerate(zip(self._images, self._stamps, self._names)):
            yield Frame(i, t, img, name)

    def __len__(self) -> int:
        return len(self._images)

class FolderSource(FrameSource):
    """Image files, stamped from their names when every name is a number, else by position at ``fps``.

    Number names are seconds (``1700000000.033.png``, as TUM RGB-D datasets) or, as integers of 16 digits or
    more, nanoseconds (``1403636579763555584.png``, as EuRoC); the frames are then taken in stamp order (a warning
    says so when that is not the name order). Other names are taken in natural order (``2.png`` before
    ``10.png``). A name that is a number but not a finite one (``nan.png``) is a failed frame with the reason.

    Attributes
    ----------
    paths : list of str
        In the order the frames are taken.
    stamps : list of float
        Seconds, one per path (``nan`` for a name that is not a finite number).
    warnings : list of str
        What the user should know about the stamps.
    """

    def __init__(self, paths: Sequence[str], fps: float = 30.0, max_pixels: int = MAX_PIXELS) -> None:
        self.paths = list(paths)
        self.fps = fps
        self.max_pixels = max_pixels
        self.warnings: list[str] = []
        stems = [Path(p).stem for p in self.paths]
        try:
            values = [float(s) for s in stems]
        except ValueError:
            values = None
        if values is not None:
            nanoseconds = all(s.isdigit() and len(s) >= 16 for s in stems)
            if nanoseconds:  # integer nanoseconds: divided exactly, not through a float of 1e18
                values = [int(s) // 1_000_000_000 + (int(s) % 1_000_000_000) / 1e9 for s in stems]
            order = sorted(range(len(values)), key=lambda i: (not np.isfinite(values[i]),
                                                              values[i] if np.isfinite(values[i]) else 0.0))
            if order != list(range(len(values))):
                self.warnings.append("the file names are not in stamp order; the frames are taken in stamp order")
            self.paths = [self.paths[i] for i in order]
            self.stamps = [values[i] for i in order]
            self.stamp_origin = "file names, nanoseconds" if nanoseconds else "file names"
            bad = sum(not np.isfinite(v) for v in values)
            if bad:
                self.warnings.append(f"{bad} file name(s) are not finite numbers (nan, inf); those frames are "
                                     "skipped")
        else:
            self.stamps = [i / fps for i in range(len(self.paths))]
            self.stamp_origin = f"frame index / {fps:g} fps"
        self.description = f"{len(self.paths)} images (stamps from {self.stamp_origin})"

    def __len__(self) -> int:
        return len(self.paths)

    def __iter__(self) -> Iterator[Frame]:
        return self.frames()

    def frames(self, decode_from: int = 0, stop: int | None = None) -> Iterator[Frame]:
        for frame, job in self.decode_jobs(decode_from, stop):
            if job is not None:
                img, err = job()
                frame = replace(frame, image=img, error=err)
            yield frame

    def decode_jobs(self, decode_from: int = 0, stop: int | None = None):
        """Each image file's frame and the job that reads it (:meth:`FrameSource.decode_jobs`)."""
        for i, (p, t) in enumerate(zip(self.paths[:stop], self.stamps[:stop])):
            if not np.isfinite(t):
                yield Frame(i, t, None, p, f"{p}: the file name is not a finite time stamp; frame skipped"), None
            elif i < decode_from:
                yield Frame(i, t, None, p, "not decoded"), None
            else:
                yield Frame(i, t, None, p), partial(read_image, p, max_pixels=self.max_pixels)

    @property
    def rate_hz(self) -> float | None:
        finite = [t for t in self.stamps if np.isfinite(t)]
        span = finite[-1] - finite[0] if finite else 0.0
        return (len(finite) - 1) / span if span > 0 else self.fps


class VideoSource(FrameSource):
    """A video file, camera index or stream URL through ``cv2.VideoCapture``.

    Video files are stamped by their position (``CAP_PROP_POS_MSEC``); live cameras and streams by
    the wall clock at capture.
    """

    def __init__(self, target: str | int, fps: float | None = None) -> None:
        self.target = target
        self.live = isinstance(target, int) or "://" in str(target)
        if isinstance(target, str) and "://" not in target:
            note_input(target)
        cap = cv2.VideoCapture(target)
        if not cap.isOpened():
            kind = "camera" if isinstance(target, int) else ("stream" if self.live else "video file")
            raise ValueError(f"{target}: cannot open the {kind} (cv2.VideoCapture)")
        self.cap = cap
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        self.count = 0 if self.live else max(n, 0)
        self.fps = fps or float(cap.get(cv2.CAP_PROP_FPS) or 0.0) or 30.0
        self.description = (f"{'camera' if isinstance(target, int) else 'stream'} {target}" if self.live
                            else f"video {target} ({self.count} frames, {self.fps:g} fps)")

    def __len__(self) -> int:
        return self.count

    def __iter__(self) -> Iterator[Frame]:
        return self.frames()

    @property
    def rate_hz(self) -> float | None:
        return None if self.live else self.fps

    def frames(self, decode_from: int = 0, stop: int | None = None) -> Iterator[Frame]:
        i = 0
        try:
            while stop is None or i < stop:
                if i < decode_from:  # only its position: grab without converting the image
                    if not self.cap.grab():
                        break
                    ms = float(self.cap.get(cv2.CAP_PROP_POS_MSEC) or 0.0)
                    yield Frame(i, ms / 1000.0 if ms > 0 or i == 0 else i / self.fps, None, f"{self.target}#{i}",
                                "not decoded")
                    i += 1
                    continue
                ok, img = self.cap.read()
                if not ok:
                    break
                if self.live:
                    t = time.time()
                else:
                    ms = float(self.cap.get(cv2.CAP_PROP_POS_MSEC) or 0.0)
                    t = ms / 1000.0 if ms > 0 or i == 0 else i / self.fps
                gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
                yield Frame(i, t, np.asarray(gray, dtype=np.uint8), f"{self.target}#{i}")
                i += 1
        finally:
            self.cap.release()


def decode_ros_image(msg, msgtype: str, max_pixels: int = MAX_PIXELS) -> tuple[NDArray[np.uint8] | None, str]:
    """A grey uint8 image from a sensor_msgs Image or CompressedImage message.

    Image encodings: mono8, mono16 (scaled by 1/256), rgb8, bgr8, rgba8, bgra8, and the 8-bit Bayer
    patterns (bayer_rggb8, bayer_bggr8, bayer_gbrg8, bayer_grbg8; demosaiced). Returns
    ``(None, reason)`` for anything else, or for a message whose data does not match its size.
    """
    if msgtype.endswith("CompressedImage"):
        data = np.frombuffer(bytes(msg.data), np.uint8)
        size = image_size(data) if data.size else None
        if size is not None and size[0] * size[1] > max_pixels:
            return None, f"CompressedImage of {size[0]}x{size[1]} pixels is over the limit of {max_pixels}"
        img = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE) if data.size else None
        if img is None:
            return None, f"CompressedImage ({msg.format}) could not be decoded"
        return np.asarray(img, dtype=np.uint8), ""
    enc = str(msg.encoding).lower()
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.frombuffer(bytes(msg.data), np.uint8)
    chans = {"mono8": 1, "8uc1": 1, "rgb8": 3, "bgr8": 3, "8uc3": 3, "rgba8": 4, "bgra8": 4, "mono16": 2,
             "16uc1": 2, "bayer_rggb8": 1, "bayer_bggr8": 1, "bayer_gbrg8": 1, "bayer_grbg8": 1}
    if enc not in chans:
        return None, (f"image encoding {msg.encoding!r} is not supported (mono8, mono16, rgb8, bgr8, rgba8, bgra8, "
                      "bayer_*8)")
    bpp = chans[enc]
    if h * w > max_pixels:
        return None, f"image of {w}x{h} pixels is over the limit of {max_pixels}"
    if h <= 0 or w <= 0 or step < w * bpp or data.size < h * step:
        return None, f"image data ({data.size} bytes) does not match {w}x{h}, step {step}, {enc}"
    rows = data[:h * step].reshape(h, step)[:, :w * bpp]
    if bpp == 2:
        order: Literal[">", "<"] = ">" if int(getattr(msg, "is_bigendian", 0)) else "<"
        v = rows.copy().view(np.dtype(np.uint16).newbyteorder(order)).reshape(h, w)
        return to_8bit(v), ""
    img = rows.reshape(h, w, bpp) if bpp > 1 else rows.reshape(h, w)
    if enc.startswith("bayer_"):
        code = {"bayer_rggb8": cv2.COLOR_BayerRG2GRAY, "bayer_bggr8": cv2.COLOR_BayerBG2GRAY,
                "bayer_gbrg8": cv2.COLOR_BayerGB2GRAY, "bayer_grbg8": cv2.COLOR_BayerGR2GRAY}[enc]
        return np.asarray(cv2.cvtColor(np.ascontiguousarray(img), code), dtype=np.uint8), ""
    conv = {"rgb8": cv2.COLOR_RGB2GRAY, "bgr8": cv2.COLOR_BGR2GRAY, "8uc3": cv2.COLOR_BGR2GRAY,
            "rgba8": cv2.COLOR_RGBA2GRAY, "bgra8": cv2.COLOR_BGRA2GRAY}
    if enc in conv:
        return np.asarray(cv2.cvtColor(np.ascontiguousarray(img), conv[enc]), dtype=np.uint8), ""
    return np.ascontiguousarray(img), ""


def is_rectified_topic(topic: str) -> bool:
    """Whether an image topic carries rectified images (image_proc's names: ``image_rect``, ``image_rect_color``,
    their ``/compressed``)."""
    parts = [p for p in str(topic).split("/") if p and p != "compressed"]
    return bool(parts) and parts[-1].startswith("image_rect")


def camera_from_info(msg, image_topic: str, source: str) -> tuple[Camera, str]:
    """The camera of an image topic from its ``sensor_msgs/CameraInfo`` (ROS 2 ``k``/``d``/``p`` or ROS 1
    ``K``/``D``/``P`` fields), and a warning ("" when none).

    A rectified topic (:func:`is_rectified_topic`) is already undistorted: its camera is ``P``'s left 3x3 with no
    distortion, as image_proc defines it (using the raw ``K`` and ``D`` on it would undistort twice).
    """
    from indoorpose.camera import Camera

    K, D, P = ((msg.k, msg.d, msg.p) if hasattr(msg, "k") else (msg.K, msg.D, msg.P))
    P = np.asarray(P, float).reshape(3, 4)
    if is_rectified_topic(image_topic):
        if not (P[0, 0] > 0 and P[1, 1] > 0):
            raise FileFormatError(f"{source}: {image_topic} is rectified but the CameraInfo's P is not a projection "
                                  f"matrix ({P.ravel().tolist()}); give the camera with --camera")
        warn = ""
        if np.any(np.asarray(D, float) != 0):
            warn = (f"{image_topic} is rectified: its camera is the CameraInfo's P (fx {P[0, 0]:.1f}, fy "
                    f"{P[1, 1]:.1f}) with no distortion; the raw image's distortion in D is not applied again")
        return Camera.from_camera_info(P[:, :3].ravel(), [], "plumb_bob", msg.width, msg.height, source), warn
    return Camera.from_camera_info(K, D, msg.distortion_model, msg.width, msg.height, source), ""


class BagSource(FrameSource):
    """Image messages of one topic of a ROS 1 (``.bag``) or ROS 2 (folder, ``.db3``, ``.mcap``) bag.

    Stamps are the messages' ``header.stamp`` (the bag's receive time when the header is zero).
    """

    def __init__(self, path: str | Path, topic: str | None = None, max_pixels: int = MAX_PIXELS) -> None:
        self.max_pixels = max_pixels
        try:
            from rosbags.highlevel import AnyReader
            from rosbags.typesys import Stores, get_typestore
        except ImportError:
            raise ValueError(f"{path}: reading ROS bags needs the bags extra: pip install 'indoorpose[bags]'") from None
        p = Path(path)
        if not p.exists():
            raise ValueError(f"{p}: no such bag")
        if p.is_file() and p.suffix.lower() in (".db3", ".mcap") and (p.parent / "metadata.yaml").exists():
            p = p.parent  # a ROS 2 bag is the folder with metadata.yaml
        self.path = p
        self.warnings: list[str] = []
        note_input(p)  # a bag folder too: no output of this command may land in it
        # the typestore is used only for bags without message definitions (older ROS 2 bags)
        self._typestore = get_typestore(Stores.ROS2_HUMBLE)
        try:
            with AnyReader([p], default_typestore=self._typestore) as reader:
                topics = {c.topic: c.msgtype for c in reader.connections}
                images = sorted(t for t, m in topics.items() if m in IMAGE_MSGTYPES)
                if topic is None:
                    if len(images) != 1:
                        raise ValueError(f"{path}: " + (f"{len(images)} image topics ({', '.join(images)}); choose one "
                                                        "with --topic" if images else "no image topics; it has "
                                                        + _topic_list(topics)))
                    topic = images[0]
                if topic not in topics:
                    raise ValueError(f"{path}: no topic {topic}; the bag has " + _topic_list(topics))
                if topics[topic] not in IMAGE_MSGTYPES:
                    raise ValueError(f"{path}: topic {topic} is {topics[topic]}, not sensor_msgs/Image or "
                                     f"CompressedImage; image topics: {', '.join(images) or 'none'}")
                self.count = sum(c.msgcount for c in reader.connections if c.topic == topic)
                span_s = (reader.end_time - reader.start_time) * 1e-9
                self._rate = (self.count - 1) / span_s if self.count > 1 and span_s > 0 else None
        except ValueError:
            raise
        except Exception as exc:  # rosbags raises its own reader errors for corrupt or foreign files
            raise ValueError(f"{path}: cannot read the bag ({type(exc).__name__}: {exc})") from exc
        self.topic = topic
        self.description = f"bag {path}, topic {topic} ({self.count} messages, {topics[topic]})"

    def __len__(self) -> int:
        return self.count

    def camera_info(self) -> Camera:
        """The camera of the image topic, from the bag's ``sensor_msgs/CameraInfo`` (its first message).

        The topic is the image topic's sibling ``camera_info`` (``/cam/image_raw`` -> ``/cam/camera_info``), else
        the bag's only CameraInfo topic.

        Raises
        ------
        ValueError
            No CameraInfo topic, or several and none beside the image topic (they are listed).
        FileFormatError
            A calibration this camera model cannot hold (the bag and topic named).
        """
        from rosbags.highlevel import AnyReader


        with AnyReader([self.path], default_typestore=self._typestore) as reader:
            infos = sorted({c.topic for c in reader.connections if c.msgtype == CAMERA_INFO_MSGTYPE})
            ns = self.topic.rsplit("/", 1)[0] if "/" in self.topic.strip("/") else ""
            sibling = [t for t in infos if t == f"{ns}/camera_info"]
            if not infos:
                raise ValueError(f"{self.path}: no sensor_msgs/CameraInfo topic; give the camera with --camera")
            if not sibling and len(infos) > 1:
                raise ValueError(f"{self.path}: several CameraInfo topics ({', '.join(infos)}) and none beside "
                                 f"{self.topic}; give the camera with --camera")
            topic = (sibling or infos)[0]
            conns = [c for c in reader.connections if c.topic == topic]
            for conn, _, raw in reader.messages(connections=conns):
                m = reader.deserialize(raw, conn.msgtype)
                camera, warning = camera_from_info(m, self.topic, f"{self.path} {topic}")
                if warning:
                    self.warnings.append(warning)
                return camera
        raise ValueError(f"{self.path}: {topic} has no messages; give the camera with --camera")

    def __iter__(self) -> Iterator[Frame]:
        return self.frames()

    @property
    def rate_hz(self) -> float | None:
        return self._rate

    @property
    def frame_id(self) -> str:
        """The ``header.frame_id`` of the topic's first image ("" when the bag has none or it cannot be read)."""
        from rosbags.highlevel import AnyReader

        try:
            with AnyReader([self.path], default_typestore=self._typestore) as reader:
                conns = [c for c in reader.connections if c.topic == self.topic]
                for conn, _, raw in reader.messages(connections=conns):
                    msg: Any = reader.deserialize(raw, conn.msgtype)
                    return str(msg.header.frame_id)
        except Exception:  # a damaged bag is reported by frames(); the frame name falls back to the default
            return ""
        return ""

    def frames(self, decode_from: int = 0, stop: int | None = None) -> Iterator[Frame]:
        from rosbags.highlevel import AnyReader

        i = -1
        try:
            with AnyReader([self.path], default_typestore=self._typestore) as reader:
                conns = [c for c in reader.connections if c.topic == self.topic]
                for i, (conn, bag_ns, raw) in enumerate(reader.messages(connections=conns)):
                    if stop is not None and i >= stop:
                        return
                    yield from self._frame(reader, i, conn, bag_ns, raw, decode=i >= decode_from)
        except (GeneratorExit, KeyboardInterrupt):
            raise
        except Exception as exc:  # a truncated or damaged bag: name it and where it broke
            from indoorpose._io import FileFormatError

            raise FileFormatError(f"{self.path}: the bag cannot be read past message {i + 1} of {self.topic} "
                                  f"({type(exc).__name__}: {exc})") from exc

    def _frame(self, reader, i: int, conn, bag_ns: int, raw, decode: bool = True) -> Iterator[Frame]:
        name = f"{self.topic}#{i}"
        try:
            msg = reader.deserialize(raw, conn.msgtype)
        except Exception as exc:  # a damaged message: report it, go on
            yield Frame(i, bag_ns * 1e-9, None, name, f"{self.path}: message {i} of {self.topic} could not be "
                                                       f"deserialized ({exc})")
            return
        st = msg.header.stamp
        ns = int(st.sec) * 1_000_000_000 + int(st.nanosec) if (st.sec or st.nanosec) else int(bag_ns)
        t = ns * 1e-9
        if not decode:
            yield Frame(i, t, None, name, "not decoded", ns)
            return
        img, err = decode_ros_image(msg, conn.msgtype, self.max_pixels)
        yield Frame(i, t, img, name, f"{self.path}: message {i} of {self.topic}: {err}" if err else "", ns)


def _topic_list(topics: dict[str, str]) -> str:
    return ", ".join(f"{t} ({m})" for t, m in sorted(topics.items())) or "no topics"


def open_source(source: str, topic: str | None = None, fps: float | None = None,
                max_pixels: int = MAX_PIXELS) -> FrameSource:
    """Open a frame source from what the user typed.

    Parameters
    ----------
    source : str
        A folder of images, an image file, a video file, a camera index (``0``), a stream URL
        (``rtsp://...``), or a bag (``.bag``; ROS 2 folder with ``metadata.yaml``, ``.db3``, ``.mcap``).
    topic : str, optional
        Bag image topic (needed when the bag has several).
    fps : float, optional
        Frame rate for stamping image folders (default 30) or overriding a video's.
    max_pixels : int
        Image files and bag images with more pixels are failed frames, unread.
    """
    s = str(source)
    if s.isdigit():
        return VideoSource(int(s), fps)
    if "://" in s:
        return VideoSource(s, fps)
    p = Path(s)
    if p.is_dir():
        if (p / "metadata.yaml").exists():
            return BagSource(p, topic, max_pixels)
        files = list_images(p)
        if not files:
            raise ValueError(f"{p}: no images in the folder (and no metadata.yaml of a ROS 2 bag)")
        return FolderSource(files, fps or 30.0, max_pixels)
    if not p.exists():
        raise ValueError(f"{p}: no such file or folder")
    suf = p.suffix.lower()
    if suf in BAG_SUFFIXES:
        return BagSource(p, topic, max_pixels)
    if suf in VIDEO_SUFFIXES:
        return VideoSource(s, fps)
    if suf in IMAGE_SUFFIXES:
        return FolderSource([s], fps or 30.0, max_pixels)
    raise ValueError(f"{p}: not a folder, image, video ({', '.join(VIDEO_SUFFIXES)}) or bag "
                     f"({', '.join(BAG_SUFFIXES)})")
