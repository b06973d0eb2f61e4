"""A tracked frame's image with what localization made of it: the detections, coloured by their use, and the
mapped markers reprojected with the pose found (for the bag's image topic and the Foxglove view).

Colours: used (weight at least 0.5) green, down-weighted orange, rejected (weight 0) red, detected but not in
the map grey, in the map but in a frame that failed white; the map's markers reprojected with the estimated
pose in cyan; the status in the top-left corner.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from indoorpose.camera import Camera
from indoorpose.localization.localize import LocateResult
from indoorpose.sitemap import SiteMap

__all__ = ["annotate_frame", "marker_use", "USE_COLORS_BGR", "AnnotatedPhotos"]

#: BGR colour of each use of a detected marker
USE_COLORS_BGR = {"used": (60, 200, 60), "down-weighted": (0, 160, 255), "rejected": (40, 40, 230),
                  "not in map": (160, 160, 160), "in map": (255, 255, 255)}
_REPROJECTED_BGR = (230, 210, 40)
_OTHER_BGR = (230, 60, 230)


def marker_use(result: LocateResult) -> dict[tuple[str, int], str]:
    """``{(family, id): use}`` for each detected marker: used, down-weighted, rejected, not in map, or in map
    (a frame that failed)."""
    out = {}
    for m in result.markers:
        if not m.used:
            use = "not in map"
        elif not result.ok:
            use = "in map"  # the frame failed: in the map, but no pose weighed it
        elif not np.isfinite(m.weight) or m.weight >= 0.5:
            use = "used"  # (the ranging methods give no weights)
        else:
            use = "down-weighted" if m.weight > 0 else "rejected"
        out[(m.family, int(m.id))] = use
    return out


def _panel(out: np.ndarray, x0: int, y0: int, x1: int, y1: int) -> None:
    """Darken ``out[y0:y1, x0:x1]`` in place (to 30 %), the ground for text that must read on any photo."""
    h, w = out.shape[:2]
    y0, y1, x0, x1 = max(0, y0), min(h, y1), max(0, x0), min(w, x1)
    out[y0:y1, x0:x1] = (out[y0:y1, x0:x1].astype(np.uint16) * 3 // 10).astype(np.uint8)


def annotate_frame(image: NDArray, result: LocateResult, camera: Camera | None = None,
                   site: SiteMap | None = None, legend: bool = False, others=()) -> NDArray[np.uint8]:
    """A colour copy of ``image`` with the detections, the reprojected map markers and the status drawn.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, 3), uint8
    result : LocateResult
    camera, site : optional
        Both given and the frame located: the map's markers are reprojected with the pose found.
    legend : bool
        Also draw the colours' key in the bottom-left corner (a photo a user looks at; a video's frames go
        without).
    others : sequence of Detection
        Markers of families the map does not have (``indoorpose check``), drawn in magenta with their family.

    Returns
    -------
    ndarray, shape (H, W, 3), uint8 (BGR)
    """
    img = np.asarray(image)
    out = np.asarray(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img[..., :3].copy(), dtype=np.uint8)
    h = out.shape[0]
    thick = max(1, int(round(h / 360)))
    font = 0.4 * thick + 0.1
    use = marker_use(result)
    if result.ok:
        n_used = sum(u == "used" for u in use.values())
        n_bad = sum(u in ("rejected", "down-weighted") for u in use.values())
        s0 = result.resection.sigma0 if result.resection is not None and result.ranging is None else float("nan")
        text = f"ok: {n_used} markers used, {n_bad} rejected" + (f", sigma0 {s0:.2f} px" if np.isfinite(s0) else "")
    else:
        text = f"failed: {result.reason}"
    text = text[:90]
    keys = [*((k if k != "in map" else "in map, no pose", c) for k, c in USE_COLORS_BGR.items()),
            ("map marker reprojected", _REPROJECTED_BGR), *([("another family", _OTHER_BGR)] if others else [])]
    step = int(18 * thick)
    # the text's grounds first, so that what is drawn over them (a marker in a corner) keeps its colour
    size, base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, font * 1.2, thick)
    _panel(out, 0, 0, size[0] + 16, size[1] + base + 12)
    if legend:
        width = max(cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, font, thick)[0][0] for label, _ in keys)
        _panel(out, 0, h - 10 - len(keys) * step - 2, 24 + step // 2 + width + 8, h)
    if result.ok and camera is not None and site is not None:
        R, C = result.R_world_to_cam, result.camera_center
        if np.all(np.isfinite(R)) and np.all(np.isfinite(C)):
            for m in site:
                uv = camera.project(m.corners, R, C)
                if np.all(np.isfinite(uv)) and np.all(np.abs(uv) < 1e5):  # (not behind or far off the image)
                    cv2.polylines(out, [np.round(uv).astype(np.int32)], True, _REPROJECTED_BGR, 1, cv2.LINE_AA)
    for d in result.detections:
        colour = USE_COLORS_BGR[use.get((d.family, int(d.id)), "not in map")]
        cv2.polylines(out, [np.round(d.corners).astype(np.int32)], True, colour, thick + 1, cv2.LINE_AA)
        x, y = np.round(d.corners.min(axis=0)).astype(int)
        cv2.putText(out, str(int(d.id)), (int(x), max(int(y) - 4, 10)), cv2.FONT_HERSHEY_SIMPLEX, font, colour,
                    thick, cv2.LINE_AA)
    for d in others:
        cv2.polylines(out, [np.round(d.corners).astype(np.int32)], True, _OTHER_BGR, thick + 1, cv2.LINE_AA)
        x, y = np.round(d.corners.min(axis=0)).astype(int)
        cv2.putText(out, f"{d.family} {int(d.id)}", (int(x), max(int(y) - 4, 10)), cv2.FONT_HERSHEY_SIMPLEX, font,
                    _OTHER_BGR, thick, cv2.LINE_AA)
    cv2.putText(out, text, (8, 6 + size[1]), cv2.FONT_HERSHEY_SIMPLEX, font * 1.2,
                (255, 255, 255) if result.ok else (40, 40, 230), thick, cv2.LINE_AA)
    if legend:
        for k, (label, colour) in enumerate(keys):
            y = h - 10 - (len(keys) - 1 - k) * step
            cv2.rectangle(out, (8, y - step // 2 - 4), (8 + step // 2 + 4, y), colour, -1)
            cv2.putText(out, label, (16 + step // 2, y), cv2.FONT_HERSHEY_SIMPLEX, font, (255, 255, 255), thick,
                        cv2.LINE_AA)
    return out


class AnnotatedPhotos:
    """``locate --annotate DIR``: each photo drawn with :func:`annotate_frame` (and its legend) as
    ``DIR/<photo's stem>.png``, written atomically; a second photo of the same stem (another folder) gets
    ``-2``, ``-3``, ... The folder is made when missing.

    Parameters
    ----------
    folder : path-like
    camera : Camera
    site : SiteMap
    """

    def __init__(self, folder, camera: Camera, site: SiteMap) -> None:
        from pathlib import Path

        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.camera, self.site = camera, site
        self.written: list = []
        self._names: set[str] = set()

    @staticmethod
    def write_one(path, image: NDArray, result: LocateResult, camera: Camera, site: SiteMap, others=()) -> None:
        """One photo (already read, BGR or grey) drawn with its legend into ``path`` (atomically)."""
        from indoorpose._io.output import write_image

        write_image(path, annotate_frame(image, result, camera, site, legend=True, others=others))

    def write(self, photo, result: LocateResult) -> str:
        """Draw ``result`` on the photo file ``photo`` (re-read in colour); returns the file written, or "" when the
        photo cannot be read (the result says why already)."""
        from pathlib import Path

        from indoorpose._io.images import read_image
        from indoorpose._io.output import write_image

        image, _ = read_image(photo, color=True)
        if image is None:
            return ""
        stem = Path(str(photo)).stem
        name, k = f"{stem}.png", 1
        while name in self._names:
            k += 1
            name = f"{stem}-{k}.png"
        self._names.add(name)
        path = self.folder / name
        write_image(path, annotate_frame(image, result, self.camera, self.site, legend=True))
        self.written.append(path)
        return str(path)
