"""Optional live 3D view with rerun (``pip install indoorpose[viz]``): the site's markers, the camera
frustum and the trajectory, as frames come in."""

from __future__ import annotations

import numpy as np

from indoorpose.camera import Camera
from indoorpose.sitemap import SiteMap

__all__ = ["RerunView"]


class RerunView:
    """Log a tracking run to a rerun viewer (spawned) or to a ``.rrd`` file.

    Parameters
    ----------
    site : SiteMap
        Drawn once: each marker as its outline with its id.
    camera : Camera
        For the frustum (pinhole with the camera's intrinsics and image size).
    save : str, optional
        Write the recording to this ``.rrd`` file instead of spawning a viewer.
    """

    def __init__(self, site: SiteMap, camera: Camera, save: str | None = None) -> None:
        try:
            import rerun as rr
        except ImportError:
            raise ValueError("--viz needs rerun: pip install 'indoorpose[viz]' (or pip install rerun-sdk)") from None
        self.rr = rr
        self.rec = rr.RecordingStream("indoorpose")
        if save:
            self.rec.save(save)
        else:
            self.rec.spawn()
        self.camera = camera
        self.path: list[np.ndarray] = []
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        strips = [np.vstack([m.corners, m.corners[:1]]) for m in site]
        self.rec.log("world/markers", rr.LineStrips3D(strips, labels=[f"{m.family} {m.id}" for m in site],
                                                      colors=[[230, 230, 230]] * len(strips)), static=True)

    def log(self, tracked) -> None:
        """Log one :class:`~indoorpose.pipeline.track.TrackedFrame` (the camera and path only when located)."""
        rr, rec = self.rr, self.rec
        rec.set_time("frame", sequence=int(tracked.index))
        rec.set_time("time", duration=float(tracked.stamp_s))
        res = tracked.result
        if not res.ok:
            rec.log("log", rr.TextLog(f"frame {tracked.index}: failed: {res.reason}", level="WARN"))
            return
        R = res.resection.R_world_to_cam if res.ranging is None else res.ranging.R_world_to_cam
        C = res.camera_center
        if not (np.all(np.isfinite(R)) and np.all(np.isfinite(C))):
            return
        self.path.append(C)
        rec.log("world/camera", rr.Transform3D(translation=C, mat3x3=np.asarray(R).T))
        size = self.camera.image_size or (int(2 * self.camera.cx + 1), int(2 * self.camera.cy + 1))
        rec.log("world/camera/image", rr.Pinhole(image_from_camera=self.camera.K, resolution=list(size),
                                                 camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=0.3))
        rec.log("world/trajectory", rr.LineStrips3D([np.array(self.path)], colors=[[40, 160, 255]]))

    def write(self, tracked) -> None:
        """The sink interface of :class:`~indoorpose.pipeline.track.TrackingRun`: :meth:`log`."""
        self.log(tracked)

    def close(self) -> None:
        """Flush the recording."""
        self.rec.flush()

    def abort(self) -> None:
        """An interrupted run: the recording so far is flushed (a live view keeps it)."""
        self.rec.flush()
