"""Issue 9 performance: a survey of 80 images x 20 markers (chaining, incremental and final bundle
adjustment), target under 30 s on 2 cores; beside it the final adjustment alone from the truth.

A 6 x 5 m room with 20 tags of 0.15 m on three walls and 2 on the floor; 80 photos of a 12 MP camera
from a walk through it; projected corners + 1 px noise; 3 control tags.

    python benchmarks/survey_speed.py [--json OUT]
"""

from __future__ import annotations

import sys
import time

import numpy as np
from _util import parser, table, write_json


def scene(rng):
    from indoorpose.sitemap import Marker, SiteMap

    ms, k = [], 0
    for i in range(7):  # wall y = 0
        ms.append(Marker.from_geometry(k, "apriltag_36h11", [0.6 + 0.8 * i, 0.0, 1.2 + 0.35 * (i % 3)], 0.15,
                                       [0, 1, 0], [0, 0, 1]))
        k += 1
    for i in range(6):  # wall x = 6
        ms.append(Marker.from_geometry(k, "apriltag_36h11", [6.0, 0.5 + 0.8 * i, 1.3 + 0.3 * (i % 2)], 0.15,
                                       [-1, 0, 0], [0, 0, 1]))
        k += 1
    for i in range(5):  # wall x = 0
        ms.append(Marker.from_geometry(k, "apriltag_36h11", [0.0, 0.8 + 0.8 * i, 1.1 + 0.4 * (i % 2)], 0.15,
                                       [1, 0, 0], [0, 0, 1]))
        k += 1
    for p in ([2.0, 2.0, 0.0], [4.0, 3.0, 0.0]):  # floor
        ms.append(Marker.from_geometry(k, "apriltag_36h11", p, 0.15, [0, 0, 1], [0, 1, 0]))
        k += 1
    return SiteMap(ms)


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    args = p.parse_args()
    from indoorpose.sim.render import look_at
    from indoorpose.sim.survey_photos import project_detections, survey_camera
    from indoorpose.sitemap import SiteMap
    from indoorpose.survey import Observation, SurveyConfig, bundle_adjust, marker_pose, survey_detections

    rng = np.random.default_rng(4)
    site = scene(rng)
    cam = survey_camera()
    poses = []
    for k in range(80):
        a = 2 * np.pi * k / 80
        S = np.array([3.0 + 1.4 * np.cos(a), 2.6 + 1.1 * np.sin(a), 1.5 + 0.1 * np.sin(3 * a)])
        tgt = np.array([3.0 + 3.5 * np.cos(a + 2.6 + 0.4 * np.sin(5 * a)), 2.6 + 3.0 * np.sin(a + 2.6), 1.0])
        poses.append((look_at(S, tgt), S))
    dets = project_detections(site, cam, poses, rng, 1.0)
    control = SiteMap([site.markers[i] for i in (0, 9, 15)])
    truth = {m.id: m.center for m in site}
    t0 = time.perf_counter()
    res = survey_detections(dets, [str(k) for k in range(80)], cam, control, config=SurveyConfig(default_size_m=0.15))
    t_all = time.perf_counter() - t0
    e = np.array([np.linalg.norm(m.center - truth[m.key[1]]) for m in res.markers if not m.control])
    obs = [Observation(i, (d.family, d.id), d.corners) for i, ds in enumerate(dets) for d in ds]
    cams0 = {i: (poses[i][0], -poses[i][0] @ poses[i][1]) for i in {o.image for o in obs}}
    mks0 = {m.key: marker_pose(m) for m in site}
    t0 = time.perf_counter()
    bundle_adjust(obs, {m.key: m.size for m in site}, cam, cams0, mks0, {m.key: marker_pose(m) for m in control})
    t_ba = time.perf_counter() - t0
    rows = [["survey (chaining + adjustments)", len(obs), len(res.markers), f"{t_all:.2f}",
             f"{1000 * np.sqrt(np.mean(e ** 2)):.2f}"],
            ["final adjustment alone, from the truth", len(obs), len(site), f"{t_ba:.2f}", "-"]]
    print(f"survey speed: 80 images x {len(site)} markers ({len(obs)} observations), 12 MP camera, 1 px noise; "
          "target < 30 s on 2 cores")
    print(table(["run", "observations", "markers", "seconds", "centre RMS mm"], rows))
    write_json(args.json, {"rows": rows, "seconds": t_all})
    return 0


if __name__ == "__main__":
    sys.exit(main())
