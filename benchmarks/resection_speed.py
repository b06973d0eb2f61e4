"""Speed of ``resect`` against ``cv2.solvePnP`` on the same inputs, measured side by side.

40 points, 0.5 px noise, 10 % gross errors; one core. Target (issue 18): Tukey resect per
solve <= 2x ``cv2.solvePnP`` ITERATIVE. The warm-started rows start from the true pose moved by
2 cm and 1 degree (what the previous frame gives in tracking) instead of the closed-form start.

    python benchmarks/resection_speed.py [--scenes 50] [--repeat 20] [--json OUT]
"""

from __future__ import annotations

import sys
import time

import numpy as np
from _util import parser, single_core, table, write_json


def _numpy_kernels(resect, w, px, cam):
    """``resect`` with the NumPy kernels (what a process that has not asked for compiled ones runs)."""
    from indoorpose.kernels import use_compiled_kernels

    use_compiled_kernels(False)
    try:
        return resect(w, px, cam, weighting="tukey")
    finally:
        use_compiled_kernels(True)


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--scenes", type=int, default=50)
    p.add_argument("--repeat", type=int, default=20)
    args = p.parse_args()
    single_core()
    import cv2

    from indoorpose.camera import Camera
    from indoorpose.experiments.resection_outliers import random_scene
    from indoorpose.kernels import use_compiled_kernels
    from indoorpose.solvers.resection import resect

    use_compiled_kernels()  # a stream of solves (as track runs them); "NumPy kernels" is the one-photo locate's

    cam = Camera(1000.0, 1000.0, 639.5, 359.5, (-0.05, 0.01, 0.0, 0.0), 1280, 720)
    rng = np.random.default_rng(0)
    from scipy.spatial.transform import Rotation

    scenes, starts = [], {}
    while len(scenes) < args.scenes:
        w, px, R, C, _ = random_scene(rng, cam, 0.1)
        if len(w) < 40:
            continue  # a scene of fewer points: draw another
        scenes.append((w[:40].copy(), px[:40].copy()))
        dR = Rotation.from_rotvec(rng.normal(size=3) * (np.radians(1.0) / np.sqrt(3))).as_matrix()
        starts[id(scenes[-1][0])] = (dR @ R, C + rng.normal(size=3) * (0.02 / np.sqrt(3)))
    K, dist = cam.K, cam.dist_coeffs
    methods = {
        "resect tukey": lambda w, px: resect(w, px, cam, weighting="tukey"),
        "resect tukey, warm start": lambda w, px: resect(w, px, cam, weighting="tukey", initial_pose=starts[id(w)]),
        "resect unit": lambda w, px: resect(w, px, cam, weighting="unit"),
        "resect tukey, NumPy kernels": lambda w, px: _numpy_kernels(resect, w, px, cam),
        "cv2.solvePnP ITERATIVE": lambda w, px: cv2.solvePnP(w, px, K, dist, flags=cv2.SOLVEPNP_ITERATIVE),
        "cv2.solvePnP SQPNP + RefineLM": lambda w, px: cv2.solvePnPRefineLM(
            w, px, K, dist, *cv2.solvePnP(w, px, K, dist, flags=cv2.SOLVEPNP_SQPNP)[1:]),
        "cv2.solvePnPRansac": lambda w, px: cv2.solvePnPRansac(w, px, K, dist),
    }
    for w, px in scenes[:2]:
        resect(w, px, cam)  # compile the IRLS loop before timing
    times = {m: [] for m in methods}
    for _ in range(args.repeat):
        for name, fn in methods.items():  # interleaved: every method sees the same machine state
            t0 = time.perf_counter()
            for w, px in scenes:
                fn(w, px)
            times[name].append((time.perf_counter() - t0) / len(scenes))
    med = {m: float(np.median(t)) * 1e6 for m, t in times.items()}
    base = med["cv2.solvePnP ITERATIVE"]
    rows = [[m, f"{v:.0f}", f"{v / base:.2f}x"] for m, v in med.items()]
    print(f"Per solve, 40 points, median of {args.repeat} rounds over {args.scenes} scenes, one core")
    print(table(["method", "us/solve", "vs ITERATIVE"], rows))
    ratio = med["resect tukey"] / base
    warm = med["resect tukey, warm start"] / base
    # the warm start must reach the same solution as the closed-form start
    gap = max(float(np.linalg.norm(resect(w, px, cam).camera_center
                                   - resect(w, px, cam, initial_pose=starts[id(w)]).camera_center)) for w, px in scenes)
    print(f"resect tukey / solvePnP ITERATIVE = {ratio:.2f}x (target <= 2x): {'met' if ratio <= 2 else 'NOT met'}")
    print(f"resect tukey, warm start / solvePnP ITERATIVE = {warm:.2f}x; largest distance from the cold-start "
          f"solution: {gap:.2e} m")
    write_json(args.json, {"us_per_solve": med, "tukey_ratio": ratio, "tukey_warm_ratio": warm,
                           "warm_vs_cold_max_m": gap})
    return 0


if __name__ == "__main__":
    sys.exit(main())
