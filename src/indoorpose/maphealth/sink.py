"""The map check during a run: a :class:`~indoorpose.pipeline.track.PoseSink` that keeps each frame's evidence (a few
dozen numbers, not the image) and checks the map when the run ends (``track --map-health``, the demo)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

from indoorpose.camera import Camera
from indoorpose.maphealth.check import MapCheckConfig, MapHealth, check_map
from indoorpose.maphealth.evidence import FrameEvidence, evidence_from_result
from indoorpose.maphealth.report import plot_health, write_report, write_updated_map
from indoorpose.sitemap import SiteMap

__all__ = ["MapHealthSink"]


class MapHealthSink:
    """Gathers the evidence of every tracked frame; on :meth:`close`, checks the map and writes the outputs.

    Parameters
    ----------
    site : SiteMap
    camera : Camera
    report : path
        ``health.json``.
    config : MapCheckConfig, optional
    out, plot : path, optional
        The updated site map (YAML) and the plan view.
    say : callable, optional
        Called with the printed table when the check is done.

    Attributes
    ----------
    evidence : list of FrameEvidence
    health : MapHealth or None
        After :meth:`close`.
    """

    def __init__(self, site: SiteMap, camera: Camera, report: str | os.PathLike | None,
                 config: MapCheckConfig | None = None, out: str | os.PathLike | None = None,
                 plot: str | os.PathLike | None = None, say: Callable[[MapHealth], None] | None = None) -> None:
        self.site, self.camera, self.config = site, camera, config or MapCheckConfig()
        self.report, self.out, self.plot, self.say = report, out, plot, say
        self.evidence: list[FrameEvidence] = []
        self.health: MapHealth | None = None

    def write(self, tracked) -> None:
        """Keep a tracked frame's evidence (a :class:`~indoorpose.pipeline.track.TrackedFrame`)."""
        self.evidence.append(evidence_from_result(tracked.result, self.camera, tracked.index,
                                                  tracked.detection != "tracked"))

    def close(self) -> None:
        """Check the map; write the report (and the updated map and plot when asked for)."""
        self.health = check_map(self.evidence, self.site, self.camera, self.config)
        if self.report is not None:
            write_report(self.health, self.report)
        if self.out is not None:
            write_updated_map(self.health, self.site, self.out)
        if self.plot is not None:
            plot_health(self.health, self.site, self.plot)
        if self.say is not None:
            self.say(self.health)

    def abort(self) -> Path | None:
        """A stopped run checks nothing (its report is left as it was)."""
        return None
