"""Many images at once (``locate`` and ``detect`` over large folders): chunks of images as tasks on the execution
layer (:mod:`indoorpose.execution`), results in input order, a bounded number of chunks in flight so that memory
stays flat whatever the folder's size.

A chunk is read where it runs: the workers open the image files by their paths, so on a remote scheduler the
paths must be on a filesystem the workers share, unless the execution config ships the inputs
(``--ship-inputs``): then each chunk's files are read here as it is submitted (only the chunks in flight are in
memory) and travel with the task as :class:`~indoorpose._io.shipped.ShippedFile` bytes. In this process (one worker,
``--scheduler serial``, or a folder
of one chunk) the images are read ahead on a second thread, as before.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Callable, Iterator, Protocol, Sequence, TypeVar, cast

import numpy as np
from numpy.typing import NDArray

from indoorpose._io.images import MAX_PIXELS, read_image
from indoorpose._io.shipped import ship_file
from indoorpose.camera import Camera
from indoorpose.execution import ExecutionConfig, Executor
from indoorpose.localization.localize import Localizer, LocateConfig, LocateResult
from indoorpose.markers.detector import DetectorConfig, MarkerDetector
from indoorpose.sitemap import SiteMap

if TYPE_CHECKING:
    from indoorpose.localization.rig import CameraRig, RigLocateConfig, RigLocateResult
    from indoorpose.retrieval.girc import ObjectMasks

T = TypeVar("T")
T_co = TypeVar("T_co", covariant=True)

__all__ = ["locate_chunk", "locate_rig_chunk", "locate_rig_frames", "detect_chunk", "image_chunk", "locate_images",
           "detect_images", "map_images",
           "marker_detector", "pattern_detector", "image_describer", "CHUNK"]

#: images per task
CHUNK = 16


def locate_chunk(site: SiteMap, camera: Camera, config: LocateConfig | None, paths: Sequence[str],
                 max_pixels: int = MAX_PIXELS) -> list[LocateResult]:
    """Locate each image of ``paths`` (a task: one localizer for the chunk); unreadable ones are failed results."""
    loc = Localizer(site, camera, config)
    out = []
    for p in paths:
        img, err = read_image(p, max_pixels=max_pixels)
        out.append(loc.locate(img, str(p)) if img is not None else LocateResult(image=str(p), status="failed",
                                                                                reason=err))
    return out


def detect_chunk(families: Sequence[str], config: DetectorConfig | None, paths: Sequence[str],
                 max_pixels: int = MAX_PIXELS) -> list[dict[str, Any]]:
    """``detect``'s record of each image of ``paths``: ``image``, ``status``, ``reason``, ``detections`` (each
    detection's JSON with the ``backend`` that found it)."""
    det = MarkerDetector(list(families), config or DetectorConfig())
    out: list[dict[str, Any]] = []
    for p in paths:
        img, err = read_image(p, max_pixels=max_pixels)
        if img is None:
            out.append({"image": str(p), "status": "failed", "reason": err, "detections": []})
        else:
            found: list[dict] = [{**d.to_dict(), "backend": d.backend} for d in det.detect(img)]
            out.append({"image": str(p), "status": "ok", "reason": "", "detections": found})
    return out


def _chunks(paths: Sequence, size: int) -> list[list]:
    return [list(paths[i:i + size]) for i in range(0, len(paths), size)]


def _shipped(item):
    """A path as the bytes of its file, or each path of a rig frame (a list of paths)."""
    return [ship_file(p) for p in item] if isinstance(item, (list, tuple)) else ship_file(item)


def _label(item) -> str:
    return "; ".join(map(str, item)) if isinstance(item, (list, tuple)) else str(item)


def _flatten(executor: Executor, fn, chunks: list[list], args: tuple) -> Iterator:
    names = [f"{_label(c[0])} .. {_label(c[-1])}" if len(c) > 1 else _label(c[0]) for c in chunks]
    ship = executor.config.ship_inputs
    tasks = ((*args[:-1], [_shipped(p) for p in c] if ship else c, args[-1]) for c in chunks)  # read as submitted
    for chunk, res in zip(chunks, executor.imap(fn, tasks, names, total=len(chunks))):
        if hasattr(res, "error"):  # a chunk that raised (a bug, or a file that broke the reader): each image failed
            yield from (res for _ in chunk)
        else:
            yield from res


def locate_images(site: SiteMap, camera: Camera, config: LocateConfig | None, paths: Sequence[str],
                  executor: Executor | None = None, max_pixels: int = MAX_PIXELS,
                  chunk: int = CHUNK) -> Iterator[LocateResult]:
    """Locate every image, in input order, in chunks where ``executor`` runs them (None: this process).

    Yields
    ------
    LocateResult
        One per path; a chunk that raised gives its :class:`~indoorpose.execution.TaskFailure` for each of its
        images (with ``name`` and ``error``), which callers report.
    """
    chunks = _chunks(paths, chunk)
    executor = executor or Executor(ExecutionConfig("serial"))
    if executor.runs_here(len(chunks)):
        from indoorpose.readers.frame_readers import ReadAhead
        from indoorpose.readers.sources import FolderSource

        loc = Localizer(site, camera, config)
        for frame in ReadAhead(FolderSource(list(paths), max_pixels=max_pixels)):
            yield (loc.locate(frame.image, frame.name) if frame.image is not None
                   else LocateResult(image=frame.name, status="failed", reason=frame.error))
        return
    yield from _flatten(executor, locate_chunk, chunks, (site, camera, config, max_pixels))


def locate_rig_chunk(site: SiteMap, rig: CameraRig, config: RigLocateConfig | None, frames: Sequence[Sequence],
                     max_pixels: int = MAX_PIXELS) -> list[RigLocateResult]:
    """Locate the rig in each frame of ``frames`` (a task: one rig localizer for the chunk); each frame is one image
    per rig camera, in rig order."""
    from indoorpose.localization.rig import RigLocalizer  # (12 ms a one-camera command does not need)

    loc = RigLocalizer(site, rig, config)
    return [loc.locate_images(f, max_pixels) for f in frames]


def locate_rig_frames(site: SiteMap, rig: CameraRig, config: RigLocateConfig | None, frames: Sequence[Sequence[str]],
                      executor: Executor | None = None, max_pixels: int = MAX_PIXELS,
                      chunk: int = CHUNK) -> Iterator[RigLocateResult]:
    """Locate the rig in every frame (one image per camera), in input order, in chunks where ``executor`` runs them.

    Yields
    ------
    RigLocateResult
        One per frame; a chunk that raised gives its :class:`~indoorpose.execution.TaskFailure` for each of its
        frames, as :func:`locate_images` does.
    """
    chunks = _chunks([list(f) for f in frames], chunk)
    executor = executor or Executor(ExecutionConfig("serial"))
    if executor.runs_here(len(chunks)):
        from indoorpose.localization.rig import RigLocalizer

        loc = RigLocalizer(site, rig, config)
        for f in frames:
            yield loc.locate_images(f, max_pixels)
        return
    yield from _flatten(executor, locate_rig_chunk, chunks, (site, rig, config, max_pixels))


def detect_images(families: Sequence[str], config: DetectorConfig | None, paths: Sequence[str],
                  executor: Executor | None = None, max_pixels: int = MAX_PIXELS, chunk: int = CHUNK) -> Iterator[dict]:
    """``detect``'s record of every image, in input order, in chunks where ``executor`` runs them."""
    chunks = _chunks(paths, chunk)
    executor = executor or Executor(ExecutionConfig("serial"))
    if executor.runs_here(len(chunks)):
        for c in chunks:
            yield from detect_chunk(families, config, c, max_pixels)
        return
    yield from _flatten(executor, detect_chunk, chunks, (families, config, max_pixels))


def marker_detector(families: Sequence[str], config: DetectorConfig | None,
                    coded_codes: Sequence[int] | None) -> Callable[[NDArray], list]:
    """The per-image work of ``survey``'s detection stage: ``MarkerDetector(...).detect``."""
    det = MarkerDetector(list(families), config or DetectorConfig(), coded_codes=list(coded_codes or []) or None)
    return det.detect


class _Detects(Protocol[T_co]):
    def detect(self, gray: NDArray[np.uint8]) -> T_co: ...


def pattern_detector(pattern: _Detects[T_co]) -> Callable[[NDArray], T_co]:
    """The per-image work of ``calibrate``: ``pattern.detect`` (None where the pattern is not found)."""
    return pattern.detect


def image_describer(config) -> Callable[[NDArray], ObjectMasks]:
    """The per-image work of ``retrieval index``: the image's rough-set object
    (:func:`~indoorpose.retrieval.girc.describe`)."""
    from indoorpose.retrieval.girc import describe

    return lambda img: describe(img, config)


def image_chunk(make_work: Callable[..., Callable[[NDArray], T]], work_args: tuple, paths: Sequence[str],
                max_pixels: int = MAX_PIXELS) -> list[tuple[str, tuple[int, int] | None, T | None, str]]:
    """``(path, (width, height) or None, work(image), reason)`` of each image (a task): ``work =
    make_work(*work_args)`` is built once per chunk where the chunk runs (detectors hold OpenCV objects that do not
    travel between processes)."""
    work = make_work(*work_args)
    out: list[tuple[str, tuple[int, int] | None, T | None, str]] = []
    for p in paths:
        img, err = read_image(p, max_pixels=max_pixels)
        out.append((str(p), None, None, err) if img is None else (str(p), (img.shape[1], img.shape[0]), work(img), ""))
    return out


def map_images(make_work: Callable[..., Callable[[NDArray], T]], work_args: tuple, paths: Sequence[str],
               executor: Executor | None = None, size: tuple[int, int] | None = None, max_pixels: int = MAX_PIXELS,
               skipped: list[tuple[str, str]] | None = None,
               chunk: int = CHUNK) -> Iterator[tuple[str, tuple[int, int], T]]:
    """``(path, (width, height), work(image))`` of the readable images of one size, in input order, in chunks where
    ``executor``
    runs them (None: this process).

    Parameters
    ----------
    make_work : callable
        A module-level function; ``make_work(*work_args)`` gives the function applied to each grey image.
    size : (int, int), optional
        The size the images must have (a calibrated camera's); None: the first readable image's, decided here
        in input order, so the same whatever ran the chunks.
    skipped : list, optional
        Receives ``(path, reason)`` of each image left out (unreadable, another size, its chunk broke).
    """
    executor = executor or Executor(ExecutionConfig("serial"))
    skipped = skipped if skipped is not None else []
    whose = "the first was" if size is None else "the camera is calibrated for"
    records = _flatten(executor, image_chunk, _chunks(paths, chunk), (make_work, work_args, max_pixels))
    for path, rec in zip(paths, records):
        if hasattr(rec, "error"):  # the chunk broke
            skipped.append((path, rec.error))
            continue
        _, this, value, err = rec
        if this is None:
            skipped.append((path, err.removeprefix(f"{path}: ")))
            continue
        if size is None:
            size = this
        elif this != size:
            skipped.append((path, f"image is {this[0]}x{this[1]}, {whose} {size[0]}x{size[1]}"))
            continue
        yield path, this, cast(T, value)  # a readable image's value: work(image)
