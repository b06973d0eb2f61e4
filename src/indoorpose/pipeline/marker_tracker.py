"""Marker tracking for image sequences: detect where the map says markers must be, not everywhere.

From the last two poses the camera pose at the next frame's stamp is predicted (constant velocity
on SE(3)); every mapped marker is projected with it, and the detector searches, at full
resolution, only small regions around the markers predicted in view (those entering the image
included). A full-frame detection runs instead:

- on keyframes: every ``full_every``-th frame of the source (by the frame's position, not since the
  last full search), and the first frame. A keyframe is searched in full and solved from no prior
  pose, and the velocity, the failure count and any pause are forgotten there, so everything the
  tracker carries past a keyframe comes from that frame alone (and the frame stamps before it). This
  finds markers that are not in the map and recovers from a map error, and it is what lets a long
  recording be cut at keyframes into windows that are tracked in parallel and stitched into exactly
  the serial trajectory (:func:`indoorpose.pipeline.track.track_frames` with ``first``);
- when there is no trustworthy prediction: after a failed or corrupt frame, a frame without
  markers, or a gap in the stamps over ``max_gap_frames`` typical frame intervals (the median of
  the last ones: a dropped frame, a pause), whatever unit the stamps are in;
- on the same frame, when the regions give fewer than ``min_found_fraction`` of the markers
  predicted in view or fewer than ``min_markers`` (a jump of the camera, a bad prediction).

After a full-frame search forced by failed predictions the velocity is forgotten (the next
prediction is the last pose, searched with ``margin_without_velocity`` times wider margins), so a
jump is not extrapolated. Predictions that keep failing (motion the constant-velocity model cannot
follow) pause the region search for 1, 3, 7, then up to ``max_pause`` frames, so that tracking never
costs more than searching every frame in full; a tracked frame ends the pause. The resection is
warm-started from the prediction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from indoorpose.geometry import rotation_exp, rotation_log
from indoorpose.localization.localize import Localizer, LocateResult
from indoorpose.markers.detector import Detection, Region

__all__ = ["TrackerConfig", "TrackStep", "MarkerTracker"]


@dataclass(frozen=True)
class TrackerConfig:
    """Settings of :class:`MarkerTracker`.

    Attributes
    ----------
    full_every : int
        Every this many frames of the source is a keyframe (searched in full, solved from no prior).
    margin_fraction : float
        Each search region is the predicted marker's bounding box grown by this fraction of the
        box's larger side on every side...
    margin_px : float
        ...and by at least this many pixels.
    min_side_px : float
        Markers predicted smaller than this (shortest side, pixels) are not searched.
    max_gap_frames : float
        A prediction across a gap of more than this many typical frame intervals (the median of
        the last 15) is not trusted.
    min_found_fraction : float
        The regions must give at least this fraction of the markers predicted in view...
    min_markers : int
        ...and at least this many markers (when that many are predicted); otherwise the same
        frame is detected in full.
    margin_without_velocity : float
        Margins are this many times wider when the prediction is the last pose alone (after a
        start or a recovery: the motion is not known yet).
    max_pause : int
        The longest pause of the region search after repeated failed predictions, frames.
    """

    full_every: int = 15
    margin_fraction: float = 0.5
    margin_px: float = 12.0
    min_side_px: float = 8.0
    max_gap_frames: float = 1.5
    min_found_fraction: float = 0.5
    min_markers: int = 2
    margin_without_velocity: float = 3.0
    max_pause: int = 15

    def __post_init__(self) -> None:
        if int(self.full_every) != self.full_every or self.full_every < 1:
            raise ValueError(f"full_every must be a positive integer, got {self.full_every}")
        for name in ("margin_fraction", "margin_px", "min_side_px", "max_gap_frames", "margin_without_velocity"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a non-negative number, got {v}")
        if not 0.0 <= self.min_found_fraction <= 1.0:
            raise ValueError(f"min_found_fraction must be within [0, 1], got {self.min_found_fraction}")
        if int(self.min_markers) != self.min_markers or self.min_markers < 1:
            raise ValueError(f"min_markers must be a positive integer, got {self.min_markers}")
        if int(self.max_pause) != self.max_pause or self.max_pause < 0:
            raise ValueError(f"max_pause must be a non-negative integer, got {self.max_pause}")


@dataclass
class TrackStep:
    """How one frame was detected.

    Attributes
    ----------
    result : LocateResult
    detection : str
        ``"tracked"`` (regions around the predictions) or ``"full"``.
    why_full : str
        Why the whole frame was searched (empty when tracked).
    n_predicted : int
        Mapped markers predicted in view (0 without a prediction).
    n_regions : int
        Regions searched.
    """

    result: LocateResult
    detection: str
    why_full: str = ""
    n_predicted: int = 0
    n_regions: int = 0


def _merge(boxes: list[list[float]]) -> list[list[float]]:
    """Union of overlapping rectangles ``[x0, y0, x1, y1]`` until none overlap."""
    boxes = [b[:] for b in boxes]
    merged = True
    while merged and len(boxes) > 1:
        merged = False
        out: list[list[float]] = []
        for b in boxes:
            for o in out:
                if b[0] < o[2] and o[0] < b[2] and b[1] < o[3] and o[1] < b[3]:
                    o[0], o[1], o[2], o[3] = min(o[0], b[0]), min(o[1], b[1]), max(o[2], b[2]), max(o[3], b[3])
                    merged = True
                    break
            else:
                out.append(b)
        boxes = out
    return boxes


class MarkerTracker:
    """Locates the frames of one sequence, searching where the map predicts the markers.

    Parameters
    ----------
    localizer : Localizer
        Its site map, camera, detector and solver settings are used.
    config : TrackerConfig, optional
    """

    def __init__(self, localizer: Localizer, config: TrackerConfig | None = None) -> None:
        self.localizer = localizer
        self.config = config or TrackerConfig()
        self._markers = [m for m in localizer.site]
        self._corners = np.array([m.corners for m in self._markers])  # (K, 4, 3)
        self._centers = np.array([m.center for m in self._markers])
        self._normals = np.array([m.normal for m in self._markers])
        self._size: tuple[int, int] | None = None
        self._fov = np.zeros(2)
        if localizer.camera.image_size is not None:
            self._set_size(localizer.camera.image_size)
        self._history: list[tuple[float, NDArray[np.float64], NDArray[np.float64]]] = []
        self._intervals: list[float] = []
        self._last_stamp: float | None = None
        self._lost = "start"  # why there is no pose to predict from
        self._failures = 0  # failed predictions in a row
        self._pause = 0  # frames left before the region search is tried again
        self._steps = 0
        self.n_full = 0
        self.n_tracked = 0

    def _set_size(self, size: tuple[int, int]) -> None:
        # the field of view in normalized coordinates: the lens model is only valid inside it (far
        # outside, the distortion polynomial folds points back into the image)
        w, h = size
        edge = np.array([[u, v] for u in np.linspace(0, w - 1, 9) for v in (0, h - 1)]
                        + [[u, v] for u in (0, w - 1) for v in np.linspace(0, h - 1, 9)], float)
        xn = self.localizer.camera.undistort_points(edge, normalized=True)
        self._fov = 1.15 * np.abs(xn).max(axis=0)  # (x, y) bounds, 15 % beyond the image for entering markers
        self._size = (int(w), int(h))

    def skip(self, stamp_s: float) -> None:
        """A frame before the frames to track (a window's warm-up): only its stamp is taken, for the typical
        frame interval, exactly as :meth:`step` would take it."""
        self._note_stamp(stamp_s)
        self._steps += 1

    def _note_stamp(self, stamp_s: float) -> None:
        if self._last_stamp is not None and stamp_s > self._last_stamp:
            self._intervals = [*self._intervals[-14:], float(stamp_s - self._last_stamp)]
        self._last_stamp = float(stamp_s)

    def reset(self, why: str = "reset") -> None:
        """Forget the poses: the next frame is searched in full (``why`` is reported then)."""
        self._history.clear()
        self._lost = why

    # ------------------------------------------------------------ prediction
    def predict(self, stamp_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """The pose ``(R_world_to_cam, camera_center)`` expected at ``stamp_s``, or None.

        Constant velocity from the last two poses (the last pose alone after a full-frame
        detection); None without a pose within ``max_gap_frames`` typical frame intervals.
        """
        if not self._history or not self._intervals:
            return None
        t1, R1, C1 = self._history[-1]
        dt = stamp_s - t1
        if not (0.0 <= dt <= self.config.max_gap_frames * float(np.median(self._intervals))):
            return None
        if len(self._history) < 2:
            return R1, C1
        t0, R0, C0 = self._history[-2]
        span = t1 - t0
        if not span > 0:
            return R1, C1
        a = dt / span
        # camera-frame rotation from frame 0 to frame 1, applied a times again
        step = rotation_log(R1 @ R0.T)
        R = rotation_exp(a * step) @ R1
        return R, C1 + a * (C1 - C0)

    def regions(self, pose, widen: float = 1.0) -> tuple[list[Region], list[tuple[str, int]]]:
        """Search regions around the mapped markers predicted in view from ``pose``.

        Parameters
        ----------
        pose : (R_world_to_cam, camera_center)
        widen : float
            Factor on the margins.

        Returns
        -------
        regions : list of (x0, y0, x1, y1)
            Merged where they overlap, clipped to the image.
        predicted : list of (family, id)
            The markers predicted wholly in view and large enough to be detected.
        """
        R, C = pose
        cam = self.localizer.camera
        if self._size is None:
            raise ValueError("regions() needs the image size: from the camera file or a first frame given to step()")
        w, h = self._size
        cfg = self.config
        facing = np.einsum("kj,kj->k", self._normals, C - self._centers) > 0
        Xc = (self._corners - C) @ R.T  # (K, 4, 3)
        z = Xc[..., 2]
        in_front = np.all(z > 0.05, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            xn = np.abs(Xc[..., :2] / z[..., None])
        in_fov = np.all(xn <= self._fov, axis=(1, 2))
        keep = np.flatnonzero(facing & in_front & in_fov)
        if keep.size == 0:
            return [], []
        px = cam.project_camera_points(Xc[keep].reshape(-1, 3)).reshape(-1, 4, 2)
        lo, hi = px.min(axis=1), px.max(axis=1)  # (k, 2)
        side = np.linalg.norm(np.roll(px, -1, axis=1) - px, axis=2).min(axis=1)
        seen = (np.all(np.isfinite(px), axis=(1, 2)) & (hi[:, 0] >= 0) & (hi[:, 1] >= 0) & (lo[:, 0] <= w - 1)
                & (lo[:, 1] <= h - 1) & (side >= cfg.min_side_px))
        pad = widen * np.maximum(cfg.margin_px, cfg.margin_fraction * (hi - lo).max(axis=1))[:, None]
        boxes = np.hstack([lo - pad, hi + pad + 1])[seen]
        whole = seen & np.all(lo >= 0, axis=1) & (hi[:, 0] <= w - 1) & (hi[:, 1] <= h - 1)
        predicted = [self._markers[k].key for k in keep[whole]]
        regions = [(int(max(b[0], 0)), int(max(b[1], 0)), int(min(math.ceil(b[2]), w)), int(min(math.ceil(b[3]), h)))
                   for b in _merge(boxes.tolist())]
        return [r for r in regions if r[2] > r[0] and r[3] > r[1]], predicted

    # ------------------------------------------------------------------ step
    def _bad_size(self, image: NDArray) -> str:
        """Why ``image`` cannot be tracked here (not the camera's size, or not the sequence's); "" when it can. The
        first frame's size becomes the sequence's."""
        bad = self.localizer.size_mismatch(image)
        if not bad and self._size is not None and (image.shape[1], image.shape[0]) != self._size:
            bad = (f"image is {image.shape[1]}x{image.shape[0]} but the sequence's first frame was "
                   f"{self._size[0]}x{self._size[1]}")
        if not bad and self._size is None:
            self._set_size((image.shape[1], image.shape[0]))
        return bad

    def _why_full(self, k: int, keyframe: bool, pose, stamp_s: float) -> str:
        """Why frame ``k`` is searched in full before any region is tried ("" when regions are tried)."""
        cfg = self.config
        if keyframe:
            return "start" if k == 0 else f"every {cfg.full_every} frames"
        if pose is None:
            if self._history and stamp_s < self._history[-1][0]:
                return "stamps went back"
            if self._history:
                gap = (stamp_s - self._history[-1][0]) / float(np.median(self._intervals))
                return f"a gap of {gap:.1f} frame intervals"
            return self._lost or "no pose to predict from"
        if self._pause > 0:
            self._pause -= 1
            return f"tracking paused after {self._failures} failed prediction{'s' * (self._failures > 1)}"
        return ""

    def _search_regions(self, image: NDArray, pose):
        """Detect in the regions around the predicted markers: ``(detections or None, forced, why, predicted,
        regions)``; None (and a pause that doubles) when too few predicted markers were found."""
        cfg = self.config
        regions, predicted = self.regions(pose, 1.0 if len(self._history) > 1 else cfg.margin_without_velocity)
        dets = self.localizer.detector.detect_regions(image, regions) if regions else []
        found = {(d.family, d.id) for d in dets} & set(predicted)
        need = min(max(math.ceil(cfg.min_found_fraction * len(predicted)), cfg.min_markers), len(predicted))
        if not predicted or len(found) < max(need, 1):
            self._failures += 1
            self._pause = min(2 ** self._failures - 1, cfg.max_pause)
            return None, True, f"{len(found)} of {len(predicted)} predicted markers found", len(predicted), len(regions)
        self._failures = 0
        return dets, False, "", len(predicted), len(regions)

    def _remember(self, res: LocateResult, stamp_s: float) -> None:
        """Keep a located frame's pose for the motion model (the last two); forget the motion after a failure."""
        R = None
        if res.ok and res.method == "resection" and res.resection is not None:
            R = res.resection.R_world_to_cam
        elif res.ok and res.ranging is not None and np.all(np.isfinite(res.ranging.R_world_to_cam)):
            R = res.ranging.R_world_to_cam
        if R is None:
            self.reset("after a failed frame")
        else:
            self._history = [*self._history[-1:], (float(stamp_s), R, res.camera_center)]

    def step(self, image: NDArray | None, stamp_s: float, name: str = "frame", error: str = "",
             index: int | None = None) -> TrackStep:
        """Locate one frame.

        Parameters
        ----------
        image : ndarray (H, W) uint8, or None
            None for a frame that could not be decoded (``error`` says why): a failed result,
            and the next frame is searched in full.
        stamp_s : float
            Seconds; stamps must not decrease (a frame stamped before the last pose is searched
            in full).
        name : str
        error : str
        index : int, optional
            The frame's position in the sequence, which decides the keyframes (default: the frames given to
            :meth:`step` and :meth:`skip` so far).

        Returns
        -------
        TrackStep
        """
        loc = self.localizer
        k = self._steps if index is None else int(index)
        self._steps += 1
        self._note_stamp(stamp_s)
        cfg = self.config
        keyframe = k % cfg.full_every == 0
        if keyframe:  # nothing from before a keyframe is carried past it (see the module docstring)
            self._history.clear()
            self._failures = self._pause = 0
        if image is None:
            self.reset("after a frame without an image")
            return TrackStep(LocateResult(image=name, status="failed", reason=error or "no image"), "none", "no image")
        bad_size = self._bad_size(image)
        if bad_size:
            self.reset("after a frame of another size")
            return TrackStep(LocateResult(image=name, status="failed", reason=bad_size), "none", "image size")
        pose = None if keyframe else self.predict(stamp_s)
        n_pred = n_regions = 0
        dets: list[Detection] | None = None
        forced = False
        why = self._why_full(k, keyframe, pose, stamp_s)
        if not why:
            dets, forced, why, n_pred, n_regions = self._search_regions(image, pose)
        if dets is None:
            dets = loc.detector.detect(image)
            self.n_full += 1
            if forced:
                self._history = self._history[-1:]  # the motion model failed: no velocity across it
        else:
            self.n_tracked += 1
        res = loc.locate_detections(dets, name, initial_pose=pose)
        self._remember(res, stamp_s)
        return TrackStep(res, "full" if why else "tracked", why, n_pred, n_regions)
