"""Issue 37: the survey tests' scenarios surveyed by one source tree, to compare two versions side by side.

The room of ``tests/survey/test_survey.py`` (0.5 px noise; fixed and weighted controls; 2 % wrong intrinsics, plain
and refined), BC129 with its corner photos (1 px), and the corridor of ``survey_scale.py`` (100 x 20, 300 x 60):
each one's marker-centre RMS and largest error against the truth (mm) and its seconds.

    python benchmarks/survey_cases.py [--src OTHER/src] [--json OUT]

``--src`` surveys with another checkout's package (its tests' room and its benchmarks' corridor too), e.g. a
worktree of an earlier commit: ``git worktree add /tmp/old COMMIT``, then ``--src /tmp/old/src``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--src", default=str(Path(__file__).resolve().parents[1] / "src"))
    p.add_argument("--json", metavar="OUT")
    args = p.parse_args()
    root = Path(args.src).resolve().parent
    sys.path[:0] = [str(root / "src"), str(root / "tests" / "survey"), str(root / "benchmarks")]
    import numpy as np
    import survey_scale
    import test_survey as T

    from indoorpose.camera import Camera
    from indoorpose.experiments.survey_experiment import _with_noise
    from indoorpose.sim.sites import BC129_EXTENT_M, bc129_site
    from indoorpose.sim.survey_photos import CONTROL_IDS, FAMILY, survey_camera, survey_photo_poses
    from indoorpose.sitemap import SiteMap
    from indoorpose.survey import BundleConfig, SurveyConfig, survey_detections

    out: dict[str, tuple] = {}
    site = T.scene(np.random.default_rng(0))
    control = SiteMap([site.markers[i] for i in (0, 9, 15)])
    cam, names = T.CAM, [str(k) for k in range(40)]

    def run(name, dets, camera, cfg, site=site, control=control, names=names):
        t0 = time.perf_counter()
        res = survey_detections(dets, names, camera, control, config=cfg)
        _, e = T._errors(res, site)
        out[name] = (1000 * float(np.sqrt(np.mean(e ** 2))), 1000 * float(e.max()), time.perf_counter() - t0)
        print(f"survey cases: {name} ...", file=sys.stderr, flush=True)

    def room(seed, noise):
        return T.project_detections(site, cam, T._poses(), np.random.default_rng(seed), noise_px=noise)

    run("room, 0.5 px", room(2, 0.5), cam, SurveyConfig(default_size_m=0.15, bundle=BundleConfig(sigma_px=0.5)))
    d3 = room(3, 0.5)
    run("room, fixed controls", d3, cam,
        SurveyConfig(default_size_m=0.15, bundle=BundleConfig(control_sigma_m=0.0, sigma_px=0.5)))
    run("room, weighted controls", d3, cam,
        SurveyConfig(default_size_m=0.15, bundle=BundleConfig(control_sigma_m=0.001, sigma_px=0.5)))
    d4 = room(4, 0.3)
    wrong = Camera(cam.fx * 1.02, cam.fy * 1.02, cam.cx + 4, cam.cy - 3, cam.dist, cam.width, cam.height)
    run("room, wrong intrinsics", d4, wrong, SurveyConfig(default_size_m=0.15))
    run("room, intrinsics refined", d4, wrong,
        SurveyConfig(default_size_m=0.15, bundle=BundleConfig(refine_intrinsics=True, sigma_px=0.3)))
    bsite, bcam = bc129_site(), survey_camera()
    poses = survey_photo_poses(BC129_EXTENT_M, 20, 40, pan_rad=0.9, per_corner=4, site=bsite, camera=bcam)
    base = T.project_detections(bsite, bcam, poses, np.random.default_rng(5), noise_px=0.0)
    run("BC129 corner photos, 1 px", _with_noise(base, np.random.default_rng(6), 1.0), bcam,
        SurveyConfig(default_size_m=0.1), site=bsite, control=SiteMap([bsite.get(FAMILY, i) for i in CONTROL_IDS]),
        names=[f"p{k}" for k in range(len(poses))])
    for n, m in ((100, 20), (300, 60)):
        r = survey_scale.run(n, m, 0)
        out[f"corridor {n} x {m}"] = (r["rms_mm"], float("nan"), r["seconds"])
    print(f"survey cases: {args.src}")
    print(f"{'scenario':28s} {'RMS mm':>9s} {'max mm':>9s} {'s':>6s}")
    for k, (rms, mx, s) in out.items():
        print(f"{k:28s} {rms:9.4f} {mx:9.4f} {s:6.2f}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
