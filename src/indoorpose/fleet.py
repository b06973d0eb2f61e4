"""Many recordings at once (``indoorpose track RUN1.bag RUN2.mp4 DIR3 ... --out-dir DIR``): one task per source on
the execution layer (:mod:`indoorpose.execution`), one trajectory per source in ``DIR``.

Each task opens its source where it runs (the workers read it by its path: on a remote scheduler the sources must
be on a filesystem the workers share), tracks it exactly as ``track SOURCE --out FILE`` does, and writes its
trajectory atomically. A source that cannot be read (a corrupt bag, a missing topic) fails alone, named; the
others finish.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from indoorpose.camera import Camera
from indoorpose.localize import Localizer, LocateConfig
from indoorpose.sitemap import SiteMap
from indoorpose.sources import BagSource, open_source
from indoorpose.track import TrackConfig, TrajectoryWriter, track_frames

__all__ = ["SourceRun", "track_source", "output_names", "SUFFIXES"]

SUFFIXES = {"tum": ".tum", "csv": ".csv", "jsonl": ".jsonl", "bag": ".mcap"}


@dataclass(frozen=True)
class SourceRun:
    """What tracking one source did.

    Attributes
    ----------
    source, out : str
    frames, located : int
    poses : int
        Poses written.
    seconds : float
    """

    source: str
    out: str
    frames: int
    located: int
    poses: int
    seconds: float


def output_names(sources: Sequence[str], out_dir: str | os.PathLike, fmt: str) -> list[Path]:
    """One output file per source in ``out_dir``, named after the source (``run1.bag`` -> ``run1.tum``); sources
    of one name get ``_2``, ``_3``..."""
    out, seen = [], {}
    for s in sources:
        p = Path(str(s).rstrip("/"))
        stem = p.stem if p.suffix else p.name
        stem = stem or "source"
        n = seen.get(stem, 0) + 1
        seen[stem] = n
        out.append(Path(out_dir) / f"{stem}{'' if n == 1 else f'_{n}'}{SUFFIXES[fmt]}")
    return out


def track_source(source: str, site: SiteMap, camera: Camera | None, locate: LocateConfig | None,
                 track: TrackConfig | None, topic: str | None, fps: float | None, max_pixels: int,
                 out: str, fmt: str) -> SourceRun:
    """Track one source into ``out`` (a task; as ``track SOURCE --out OUT``).

    ``camera`` None: the bag's CameraInfo. Raises for a source that cannot be read, which the execution layer
    reports by the source's name.
    """
    t0 = time.perf_counter()
    opened = open_source(source, topic, fps, max_pixels)
    if camera is None:
        if not isinstance(opened, BagSource):
            raise ValueError(f"{source}: --camera is needed (only a bag with a CameraInfo topic gives it)")
        camera = opened.camera_info()
    localizer = Localizer(site, camera, locate)
    if fmt == "bag":
        from indoorpose.pose_bag import PoseBagWriter

        writer = PoseBagWriter(out, site, camera)
    else:
        writer = TrajectoryWriter(out, fmt, inputs=[source])
    n = located = 0
    try:
        for tf in track_frames(opened, localizer, track):
            writer.write(tf)
            n += 1
            located += tf.result.ok
    except BaseException:
        writer.abort()
        raise
    writer.close()
    return SourceRun(str(source), str(out), n, located, writer.n_written, time.perf_counter() - t0)
