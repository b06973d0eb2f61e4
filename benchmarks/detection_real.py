"""The detector candidates, measured side by side: real photos (recall, false detections, corners) and noisy renders
(time).

Real photos: the AprilTag library's own outputs for three NASA Swarmathon photos (47 tags of
tag36h11; shared/data/real/apriltag_test_data). A detection matches a reference tag when its
centre is within 3 px; corners are compared by geometry (nearest reference corner), in the
AprilTag pixel convention. The reference is AprilTag 3 at decimate 1 without edge refinement,
so a refinement that moves corners is measured against unrefined corners, not the truth.

Renders (ground truth known): 1280x720 frames with ten 0.16 m tags at 2.5-4 m and noise 2, and
frames of a walk around BC129 (1296x730, lens distortion, noise 2-4): time per frame on one core,
tags found of those fully in view, false detections, corner RMS error.

Targets (issue 18): the default keeps AprilTag 3's recall on the real photos (at least 46 of 47,
at most one false detection, corners within 1 px of the reference), reaches OpenCV's corner
accuracy, at a fraction of AprilTag 3's time on noisy frames. A candidate that adds false
detections on the real photos is out.

    python benchmarks/detection_real.py [--shared ../shared/data] [--frames 20] [--json OUT]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from _util import parser, single_core, table, write_json


def _library(**kw):
    """AprilTag 3 as pupil_apriltags runs it (contrast threshold 5, sharpening int(0.25) = 0)."""
    from indoorpose.markers.detector import DetectorConfig

    base = dict(backend="apriltag3", min_white_black_diff=5, decode_sharpening=0.0, corner_refinement="none")
    return DetectorConfig(**{**base, **kw})


class _OpenCVThenAT3:
    """OpenCV's ArucoDetector first; AprilTag 3 (library settings) in regions around the candidates
    OpenCV could not decode (``rejected_only``) or around all its candidates (AT3 decides)."""

    def __init__(self, rejected_only: bool) -> None:
        import cv2

        from indoorpose.markers.detector import MarkerDetector

        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        self.cv = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11), params)
        self.at3 = MarkerDetector(["apriltag_36h11"], _library())
        self.rejected_only = rejected_only

    def detect(self, img):
        from indoorpose.markers.detection import Detection, quad_center

        corners, ids, rejected = self.cv.detectMarkers(img)
        accepted = [] if ids is None else [np.asarray(c, float).reshape(4, 2) for c in corners]
        cands = [np.asarray(c, float).reshape(4, 2) for c in rejected] + ([] if self.rejected_only else accepted)
        regions = []
        for c in cands:
            lo, hi = c.min(axis=0), c.max(axis=0)
            pad = max(8.0, 0.5 * float((hi - lo).max()))
            regions.append((int(lo[0] - pad), int(lo[1] - pad), int(hi[0] + pad) + 1, int(hi[1] + pad) + 1))
        out = self.at3.detect_regions(img, regions)
        if self.rejected_only and ids is not None:
            for c, i in zip(accepted, np.asarray(ids).ravel()):
                if not any(d.id == int(i) and np.linalg.norm(d.center - quad_center(c)) < 3 for d in out):
                    out.append(Detection("apriltag_36h11", int(i), c, quad_center(c), "opencv"))
        return out


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--shared", default=str(Path(__file__).resolve().parents[2] / "shared" / "data"))
    p.add_argument("--frames", type=int, default=20, help="rendered frames of each kind")
    args = p.parse_args()
    single_core()
    import cv2

    from indoorpose.camera import Camera
    from indoorpose.evaluation.detection import match_to_reference, read_apriltag_reference
    from indoorpose.markers.detector import DetectorConfig, MarkerDetector
    from indoorpose.sim import Renderer, RenderOptions, look_at
    from indoorpose.sim.sequences import bc129_walk
    from indoorpose.sitemap import Marker, SiteMap

    folder = Path(args.shared) / "real" / "apriltag_test_data"
    if not folder.is_dir():
        print(f"shared data not found at {folder}", file=sys.stderr)
        return 2
    photos = [(cv2.imread(str(j), cv2.IMREAD_GRAYSCALE), [c for _, c in read_apriltag_reference(j.with_suffix(".txt"))])
              for j in sorted(folder.glob("*.jpg"))]
    markers = [Marker.from_geometry(i, "apriltag_36h11", [0.0, 0.5 * (i % 5) - 1.0, 1.2 + 0.5 * (i // 5)], 0.16,
                                    [1, 0, 0], [0, 0, 1]) for i in range(10)]
    cam = Camera(1000.0, 1000.0, 639.5, 359.5, (), 1280, 720)
    renderer = Renderer(SiteMap(markers), cam, RenderOptions(noise_std=2.0, blur_sigma=0.5))
    rng = np.random.default_rng(0)
    wall = []
    while len(wall) < args.frames:
        S = np.array([rng.uniform(2.5, 4.0), rng.uniform(-0.4, 0.4), rng.uniform(1.3, 1.6)])
        v = renderer.render(look_at(S, [0.0, 0.0, 1.45] + rng.normal(0, 0.05, 3)), S, rng)
        if len(v.fully_visible(cam.width, cam.height)) == 10:
            wall.append((v.image, v.corners, set(v.fully_visible(cam.width, cam.height))))
    _, wcam, walk = bc129_walk(4 * args.frames, np.random.default_rng(1))
    walk = [(f.image, f.corners, set(f.visible)) for f in walk[::4]]

    def build(cfg):
        return MarkerDetector(["apriltag_36h11"], cfg)

    candidates = [
        ("apriltag3 library settings, decimate 1 (was the default)", build(_library())),
        ("apriltag3 library settings, decimate 2", build(_library(quad_decimate=2.0))),
        ("apriltag3 decimate 2 + edge fit at full "
         "resolution", build(_library(quad_decimate=2.0, corner_refinement="edge"))),
        ("apriltag3 decimate 2 + cornerSubPix at full "
         "resolution", build(_library(quad_decimate=2.0, corner_refinement="subpix"))),
        ("apriltag3 library settings, quad_sigma 0.8", build(_library(quad_sigma=0.8))),
        ("apriltag3 library settings, nthreads 2", build(_library(nthreads=2))),
        ("apriltag3 library settings, refine_edges on", build(_library(refine_edges=True))),
        ("opencv aruco, CORNER_REFINE_SUBPIX", build(DetectorConfig(backend="opencv", corner_refinement="subpix"))),
        ("opencv, then apriltag3 on what it could not decode", _OpenCVThenAT3(True)),
        ("opencv candidates, all decoded by apriltag3", _OpenCVThenAT3(False)),
        ("apriltag3, automatic contrast, sharpening 0.25, unrefined", build(DetectorConfig(corner_refinement="none"))),
        ("apriltag3, automatic contrast, sharpening 0.25, edge fit (default)", build(DetectorConfig())),
        ("default, nthreads 2", build(DetectorConfig(nthreads=2))),
    ]
    for _, det in candidates:  # compile the kernels before timing
        det.detect(wall[0][0])
    rows, out = [], []
    for name, det in candidates:
        found = extra = 0
        diffs = []
        t0 = time.perf_counter()
        for img, refs in photos:
            dets = det.detect(img)
            m = match_to_reference([d.corners for d in dets if d.id == 0], refs)
            found += m.matched
            extra += m.extras + sum(d.id != 0 for d in dets)
            diffs.extend(m.corner_diffs_px)
        ms_real = (time.perf_counter() - t0) / len(photos) * 1e3
        diffs = np.array(diffs) if diffs else np.array([np.nan])
        render = {}
        for kind, frames in (("wall", wall), ("walk", walk)):
            t_frames, errs, hit, vis, false = [], [], 0, 0, 0
            for img, truth, visible in frames:
                t0 = time.perf_counter()
                dets = det.detect(img)
                t_frames.append(time.perf_counter() - t0)
                vis += len(visible)
                keys = {("apriltag_36h11", d.id) for d in dets}
                hit += len(keys & visible)
                false += sum(1 for d in dets if ("apriltag_36h11", d.id) not in truth)
                errs.extend(np.linalg.norm(d.corners - truth[("apriltag_36h11", d.id)], axis=1).tolist()
                            for d in dets if ("apriltag_36h11", d.id) in visible)
            e = np.concatenate([np.ravel(x) for x in errs]) if errs else np.array([np.nan])
            render[kind] = (1e3 * float(np.median(t_frames)), hit, vis, false, float(np.sqrt(np.mean(e**2))))
        ok_real = found >= 46 and extra <= 1 and np.nanmax(diffs) < 1.0
        rows.append([name, f"{found}/47", extra, f"{np.nanmedian(diffs):.2f}", f"{np.nanmax(diffs):.2f}",
                     f"{ms_real:.1f}",
                     f"{render['wall'][0]:.1f}", f"{render['wall'][1]}/{render['wall'][2]}", f"{render['wall'][4]:.3f}",
                     f"{render['walk'][0]:.1f}", f"{render['walk'][1]}/{render['walk'][2]}",
                     render["wall"][3] + render["walk"][3], "yes" if ok_real else "no"])
        out.append({"detector": name, "real_found": found, "real_reference": 47, "real_extra": extra,
                    "real_corner_median_px": float(np.nanmedian(diffs)), "real_corner_max_px": float(np.nanmax(diffs)),
                    "real_ms_per_image": ms_real,
                    **{f"{k}_{f}": v for k, r in render.items()
                       for f, v in zip(("ms_per_frame", "found", "fully_visible", "false", "corner_rms_px"), r)},
                    "real_photo_targets_met": bool(ok_real)})
    print(f"Detector candidates, one core. Real: 3 photos (799x533, 47 reference tags). Wall: {len(wall)} renders "
          f"1280x720, noise 2. Walk: {len(walk)} BC129 walk frames 1296x730, noise 2-4, lens distortion")
    print(table(["detector", "real found", "extra", "corner med", "corner max", "real ms", "wall ms", "wall found",
                 "wall rms px", "walk ms", "walk found", "false (renders)", "real targets"], rows))
    write_json(args.json, {"rows": out})
    return 0


if __name__ == "__main__":
    sys.exit(main())
