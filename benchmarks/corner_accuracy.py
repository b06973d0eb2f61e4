"""Corner accuracy of the detectors and corner refinements on rendered BC129 views (ground truth known).

Every candidate sees the same views, at each blur level (noise 3, illumination gradient 0.2).
The radial bias is the mean corner error along the direction from the marker's centre
(negative = corners pulled inwards, as blur rounds them).

    python benchmarks/corner_accuracy.py [--views 12] [--blur 0.5 1 2] [--json OUT]
"""

from __future__ import annotations

import sys

import numpy as np
from _util import parser, single_core, table, write_json


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--views", type=int, default=12)
    p.add_argument("--blur", type=float, nargs="+", default=[0.5, 1.0, 2.0], metavar="PX")
    args = p.parse_args()
    single_core()
    from indoorpose.markers.detector import DetectorConfig, MarkerDetector
    from indoorpose.sim import Renderer, RenderOptions, bc129_site, look_at, seed002_camera

    site, cam = bc129_site(), seed002_camera()
    candidates = [
        ("apriltag3, edge fit (default)", DetectorConfig(backend="apriltag3")),
        ("apriltag3, cornerSubPix", DetectorConfig(backend="apriltag3", corner_refinement="subpix")),
        ("apriltag3, library refine_edges", DetectorConfig(backend="apriltag3", refine_edges=True,
                                                           corner_refinement="none")),
        ("apriltag3, unrefined", DetectorConfig(backend="apriltag3", corner_refinement="none")),
        ("opencv aruco, edge fit", DetectorConfig(backend="opencv")),
        ("opencv aruco, CORNER_REFINE_SUBPIX", DetectorConfig(backend="opencv", corner_refinement="subpix")),
    ]
    detectors = [(name, MarkerDetector(["apriltag_36h11"], cfg)) for name, cfg in candidates]
    walls = lambda S: [[0, S[1], 1.6], [S[0], 0, 1.6], [S[0], 7.1, 1.6], [7.3, S[1], 1.6]]  # noqa: E731
    rows, out = [], []
    for blur in args.blur:
        renderer = Renderer(site, cam, RenderOptions(noise_std=3.0, blur_sigma=blur, gradient=0.2))
        rng = np.random.default_rng(7)
        views = []
        for i in range(args.views):
            S = np.array([rng.uniform(1.5, 6.0), rng.uniform(1.5, 5.5), 1.67])
            views.append(renderer.render(look_at(S, walls(S)[i % 4]), S, rng))
        for name, det in detectors:
            errs, radial, found, visible = [], [], 0, 0
            for v in views:
                visible += len(v.fully_visible(cam.width, cam.height))
                for d in det.detect(v.image):
                    t = v.corners.get((d.family, d.id))
                    if t is None:
                        continue
                    found += 1
                    c = t.mean(axis=0)
                    dirs = (t - c) / np.linalg.norm(t - c, axis=1)[:, None]
                    errs.extend(np.linalg.norm(d.corners - t, axis=1))
                    radial.extend(np.sum((d.corners - t) * dirs, axis=1))
            e = np.array(errs)
            rows.append([f"{blur:g}", name, f"{found}/{visible}", f"{np.sqrt(np.mean(e**2)):.3f}",
                         f"{np.percentile(e, 95):.3f}", f"{np.mean(radial):+.3f}"])
            out.append({"blur_px": blur, "detector": name, "found": found, "visible": visible,
                        "rms_px": float(np.sqrt(np.mean(e**2))), "p95_px": float(np.percentile(e, 95)),
                        "radial_bias_px": float(np.mean(radial))})
    print(f"Corner error against rendered ground truth ({args.views} BC129 views per blur, noise 3, gradient 0.2)")
    print(table(["blur_px", "detector", "found/visible", "rms_px", "p95_px", "radial_bias_px"], rows))
    write_json(args.json, {"rows": out})
    return 0


if __name__ == "__main__":
    sys.exit(main())
