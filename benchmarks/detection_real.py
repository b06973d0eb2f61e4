"""Detection recall and corner agreement on the shared real AprilTag photos.

Reference: the AprilTag library's own outputs for three NASA Swarmathon photos (47 tags of
tag36h11; shared/data/real/apriltag_test_data). A detection matches a reference tag when its
centre is within 3 px; corners are compared by geometry (nearest reference corner), in the
AprilTag pixel convention. Target (issue 2): recall >= 44 of 47, at most 1 extra, corners
within 1 px.

    python benchmarks/detection_real.py [--shared ../shared/data] [--json OUT]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from _util import parser, single_core, table, write_json


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--shared", default=str(Path(__file__).resolve().parents[2] / "shared" / "data"))
    args = p.parse_args()
    single_core()
    import cv2

    from indoorpose.evaluation.detection import match_to_reference, read_apriltag_reference
    from indoorpose.markers.apriltag import DetectorConfig, MarkerDetector

    folder = Path(args.shared) / "real" / "apriltag_test_data"
    if not folder.is_dir():
        print(f"shared data not found at {folder}", file=sys.stderr)
        return 2
    images = [(cv2.imread(str(j), cv2.IMREAD_GRAYSCALE), [c for _, c in read_apriltag_reference(j.with_suffix(".txt"))])
              for j in sorted(folder.glob("*.jpg"))]
    configs = [
        ("apriltag3 decimate 1, refine_edges off (default)", DetectorConfig(backend="apriltag3", refine_edges=False)),
        ("apriltag3 decimate 1, refine_edges on", DetectorConfig(backend="apriltag3", refine_edges=True)),
        ("apriltag3 decimate 2, refine_edges off", DetectorConfig(backend="apriltag3", quad_decimate=2.0)),
        ("opencv aruco, subpixel refinement (ours)", DetectorConfig(backend="opencv", opencv_subpixel=True)),
        ("opencv aruco, defaults", DetectorConfig(backend="opencv", opencv_subpixel=False)),
    ]
    rows, out = [], []
    for name, cfg in configs:
        det = MarkerDetector(["apriltag_36h11"], cfg)
        total = found = extra = 0
        diffs = []
        t0 = time.perf_counter()
        for img, refs in images:
            m = match_to_reference([d.corners for d in det.detect(img) if d.id == 0], refs)
            total += len(refs)
            found += m.matched
            extra += m.extras
            diffs.extend(m.corner_diffs_px)
        ms = (time.perf_counter() - t0) / len(images) * 1e3
        diffs = np.array(diffs)
        ok = found >= 44 and extra <= 1 and diffs.max() < 1.0
        rows.append([name, f"{found}/{total}", extra, f"{np.median(diffs):.3f}", f"{diffs.max():.3f}", f"{ms:.1f}",
                     "yes" if ok else "no"])
        out.append({"detector": name, "found": found, "reference": total, "extra": extra,
                    "corner_median_px": float(np.median(diffs)), "corner_max_px": float(diffs.max()),
                    "ms_per_image": ms, "meets_target": ok})
    print("Real AprilTag photos (3 images, 799x533, 47 reference tags), one core")
    print(table(["detector", "found", "extra", "corner_med_px", "corner_max_px", "ms/img", "target"], rows))
    write_json(args.json, {"rows": out})
    return 0


if __name__ == "__main__":
    sys.exit(main())
