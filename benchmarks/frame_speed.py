"""Detection + resection per 1280x720 frame with 10 markers in view, one core.

Target (issue 2): <= 15 ms median per frame.

    python benchmarks/frame_speed.py [--frames 30] [--json OUT]
"""

from __future__ import annotations

import sys
import time

import numpy as np

from _util import parser, single_core, table, write_json


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=30)
    args = p.parse_args()
    single_core()
    from indoorpose.camera import Camera
    from indoorpose.localize import LocateConfig, Localizer
    from indoorpose.markers.apriltag import DetectorConfig
    from indoorpose.sim import Renderer, RenderOptions, look_at
    from indoorpose.sitemap import Marker, SiteMap

    # ten 0.16 m tags on a wall (x = 0) in a 5 x 2 grid, a 1280x720 camera 2.5-4 m away
    markers = [Marker.from_geometry(i, "apriltag_36h11", [0.0, 0.5 * (i % 5) - 1.0, 1.2 + 0.5 * (i // 5)], 0.16,
                                    [1, 0, 0], [0, 0, 1]) for i in range(10)]
    site = SiteMap(markers)
    cam = Camera(1000.0, 1000.0, 639.5, 359.5, (), 1280, 720)
    renderer = Renderer(site, cam, RenderOptions(noise_std=2.0, blur_sigma=0.5))
    rng = np.random.default_rng(0)
    frames = []
    while len(frames) < args.frames:
        S = np.array([rng.uniform(2.5, 4.0), rng.uniform(-0.4, 0.4), rng.uniform(1.3, 1.6)])
        v = renderer.render(look_at(S, [0.0, 0.0, 1.45] + rng.normal(0, 0.05, 3)), S, rng)
        if len(v.fully_visible(cam.width, cam.height)) == 10:
            frames.append(v)
    rows, out = [], {}
    for name, det in [("apriltag3 decimate 1 (default)", DetectorConfig()),
                      ("apriltag3 decimate 2", DetectorConfig(quad_decimate=2.0)),
                      ("opencv aruco", DetectorConfig(backend="opencv"))]:
        loc = Localizer(site, cam, LocateConfig(detector=det))
        t_det, t_all, errs, n_ok, n_false = [], [], [], 0, 0
        for v in frames:
            t0 = time.perf_counter()
            dets = loc.detector.detect(v.image)
            t1 = time.perf_counter()
            res = loc.locate_detections(dets)
            t2 = time.perf_counter()
            n_false += sum(1 for d in dets if site.get(d.family, d.id) is None)
            t_det.append(t1 - t0)
            t_all.append(t2 - t0)
            if res.ok:
                n_ok += 1
                errs.append(np.linalg.norm(res.camera_center - v.camera_center))
        md, ma = np.median(t_det) * 1e3, np.median(t_all) * 1e3
        rows.append([name, f"{md:.1f}", f"{ma - md:.2f}", f"{ma:.1f}", f"{n_ok}/{len(frames)}",
                     f"{1000 * np.median(errs):.1f}", n_false, "met" if ma <= 15 else "NOT met"])
        out[name] = {"detect_ms": md, "total_ms": ma, "ok": n_ok, "median_error_mm": 1000 * float(np.median(errs)),
                      "false_detections": n_false}
    print(f"Per 1280x720 frame, 10 markers of 0.16 m at 2.5-4 m, median of {len(frames)} frames, one core")
    print(table(["detector", "detect_ms", "resect_ms", "total_ms", "located", "median_err_mm", "false_dets",
                 "<=15 ms"], rows))
    write_json(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
