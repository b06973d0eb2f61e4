"""Background frame readers: reading ahead while the last frame is processed, and live cameras
processed at their own rate.

Decoding a frame (``cv2.imread``, a video codec, a bag message) releases the interpreter lock for
most of its time, as do the detector and solver, so a reader thread runs on the second core.

- :class:`ReadAhead` keeps every frame, in order, a few frames ahead of the consumer.
- :class:`LatestFrame` serves a consumer slower than its source without lag: the reader keeps only
  the newest frame, and each one replaced before the consumer took it is counted as dropped. A
  recorded source (files, a bag) is replayed at the rate of its stamps, as a camera would deliver it.
"""

from __future__ import annotations

import itertools
import math
import threading
import time
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import replace
from typing import Iterator

from indoorpose.readers.sources import Frame, FrameSource

__all__ = ["ReadAhead", "LatestFrame", "MAX_PACE_GAP_S"]

MAX_PACE_GAP_S = 2.0
"""A paced replay waits at most this long between two frames; a larger step of the stamps (or one backwards) is
replayed at once."""


class _Reader(threading.Thread):
    """Runs ``source`` in a thread and hands its frames to ``put``; keeps the exception it ended with."""

    def __init__(self, source: FrameSource, put, stop: threading.Event, pace: bool) -> None:
        super().__init__(name="indoorpose-frame-reader", daemon=True)
        self.source, self.put, self.stop, self.pace = source, put, stop, pace
        self.error: BaseException | None = None
        self.jumps = 0

    def run(self) -> None:
        try:
            t_wall = t_stamp = 0.0
            t_prev: float | None = None
            for frame in self.source:
                if self.stop.is_set():
                    break
                if self.pace and math.isfinite(frame.stamp_s):
                    gap = None if t_prev is None else frame.stamp_s - t_prev
                    if gap is None or not 0 <= gap <= MAX_PACE_GAP_S:
                        # first frame, or a jump in the stamps (a pause in the recording, a clock reset): the replay
                        # goes on from here instead of sleeping through the gap
                        if gap is not None:
                            self.jumps += 1
                        t_wall, t_stamp = time.monotonic(), frame.stamp_s
                    t_prev = frame.stamp_s
                    wait = (frame.stamp_s - t_stamp) - (time.monotonic() - t_wall)
                    if wait > 0 and self.stop.wait(wait):
                        break
                if not self.put(frame):
                    break
        except BaseException as exc:  # handed to the consumer, raised there
            self.error = exc
        finally:
            self.put(None)


def _serve(source: FrameSource, put, take, stop: threading.Event, pace: bool) -> Iterator[Frame]:
    """Read ``source`` on a thread into ``put``; yield what ``take`` returns until the end (None).

    The reader's exception is raised here at the end; a consumer that stops early stops the reader.
    """
    reader = _Reader(source, put, stop, pace)
    reader.start()
    try:
        while (item := take()) is not None:
            yield item
        if reader.error is not None:
            raise reader.error
    finally:
        stop.set()
        reader.join(timeout=5.0)


class ReadAhead(FrameSource):
    """Every frame of ``source``, read up to ``depth`` frames ahead in background threads.

    A source that can decode its frames out of order (image files: :meth:`FrameSource.decode_jobs`) is decoded by
    ``decoders`` threads at once, the frames handed on in order: a 1296 x 730 PNG takes 6-8 ms to decode, more than
    tracking a frame (about 4 ms), so one reader thread would set the pace. Other sources are read by one thread.

    Parameters
    ----------
    source : FrameSource
    depth : int
        Frames held ready.
    decoders : int
        Threads decoding image files at once.
    """

    def __init__(self, source: FrameSource, depth: int = 4, decoders: int = 2) -> None:
        if depth < 1 or decoders < 1:
            raise ValueError(f"depth and decoders must be at least 1, got {depth} and {decoders}")
        self.source, self.depth, self.decoders = source, int(depth), int(decoders)
        self.description = source.description

    def __len__(self) -> int:
        return len(self.source)

    def __iter__(self) -> Iterator[Frame]:
        return self.frames()

    def frames(self, decode_from: int = 0, stop: int | None = None) -> Iterator[Frame]:
        """The source's own :meth:`~indoorpose.readers.sources.FrameSource.frames` (undecoded before ``decode_from``),
        read ahead from ``decode_from`` on (the stamps before it are cheap: handing each to this thread through the
        queue cost about a millisecond on busy cores, more than reading it)."""
        jobs = self.source.decode_jobs(decode_from, stop) if self.decoders > 1 else None
        if jobs is not None:
            yield from self._decoded(jobs)
            return
        frames = self.source.frames(decode_from, stop)
        for f in frames:
            if f.index >= decode_from:
                yield from self._ahead(itertools.chain([f], frames))
                return
            yield f

    def _decoded(self, jobs) -> Iterator[Frame]:
        """The frames of ``jobs`` (:meth:`FrameSource.decode_jobs`) in order, up to ``depth`` of them decoding at once
        on ``decoders`` threads."""
        pool = ThreadPoolExecutor(self.decoders, thread_name_prefix="indoorpose-frame-decoder")
        pending: deque = deque()
        try:
            for frame, job in jobs:
                pending.append((frame, None if job is None else pool.submit(job)))
                while len(pending) > self.depth:
                    yield self._finished(*pending.popleft())
            while pending:
                yield self._finished(*pending.popleft())
        finally:
            pool.shutdown(wait=True, cancel_futures=True)

    @staticmethod
    def _finished(frame: Frame, future: Future | None) -> Frame:
        """``frame`` with the image its decoding job gave (as it was, when it had none)."""
        if future is None:
            return frame
        image, error = future.result()
        return replace(frame, image=image, error=error)

    def _ahead(self, frames) -> Iterator[Frame]:
        import queue

        q: queue.Queue = queue.Queue(maxsize=self.depth)
        stop = threading.Event()

        def put(item) -> bool:
            while not stop.is_set():
                try:
                    q.put(item, timeout=0.05)
                    return True
                except queue.Full:
                    continue
            return False

        yield from _serve(frames, put, q.get, stop, pace=False)


class LatestFrame(FrameSource):
    """The newest frame of ``source`` whenever the consumer asks; older ones are dropped and counted.

    Parameters
    ----------
    source : FrameSource
        A live camera or stream (read as fast as it delivers), or a recorded source.
    pace : bool
        Deliver a recorded source at the rate of its stamps (as a camera would), not as fast as
        it can be read.

    Attributes
    ----------
    delivered : int
        Frames the source produced.
    dropped : int
        Frames replaced by a newer one before the consumer took them.
    """

    def __init__(self, source: FrameSource, pace: bool) -> None:
        self.source, self.pace = source, bool(pace)
        self.description = source.description + (" (replayed at its stamps' rate)" if pace else "")
        self.delivered = 0
        self.dropped = 0

    def __len__(self) -> int:
        return len(self.source)

    def __iter__(self) -> Iterator[Frame]:
        cond = threading.Condition()
        slot: list = []  # the newest frame not yet taken; [None] marks the end
        stop = threading.Event()
        self.delivered = self.dropped = 0

        def put(item) -> bool:
            with cond:
                if item is not None:
                    self.delivered += 1
                    if slot and slot[-1] is not None:
                        self.dropped += 1
                        slot.clear()
                slot.append(item)
                cond.notify()
            return not stop.is_set()

        def take():
            with cond:
                while not slot:
                    cond.wait()
                return slot.pop(0)

        yield from _serve(self.source, put, take, stop, pace=self.pace)
