"""Speed of ``resect`` against ``cv2.solvePnP`` on the same inputs, measured side by side.

40 points on 2-3 walls, 0.3-1 px noise, 10 % gross errors, a distorted lens; one core. Target (issue 38): Tukey
resect per solve <= 2x ``cv2.solvePnP`` ITERATIVE. The warm-started rows start from the true pose moved by
2 cm and 1 degree (what the previous frame gives in tracking) instead of the closed-form start. The planar rows:
what a tracked frame often holds, the 16 corners of 4 tags of 0.16 m on one wall seen from 1.5-4 m, 0.5 px noise,
one corner off by 3-30 px; resect then also adjusts from IPPE's second pose where the view is weak.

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


def _planar_scene(rng, cam):
    """4 tags of 0.16 m (16 corners) on the wall x = 0 and a camera 1.5-4 m in front, turned up to 35 degrees away
    from facing it; 0.5 px noise, one corner moved by 3-30 px. Returns world (16, 3), pixels (16, 2), centre (3,)."""
    from indoorpose.sim.render import look_at

    sq = 0.08 * np.array([[-1, 1], [1, 1], [1, -1], [-1, -1]])
    corners = np.concatenate([sq + c for c in ((-0.3, 0.25), (0.3, 0.25), (-0.3, -0.25), (0.3, -0.25))])
    world = np.column_stack([np.zeros(16), corners[:, 0], 1.5 + corners[:, 1]])
    while True:
        d, yaw = rng.uniform(1.5, 4.0), rng.uniform(-0.6, 0.6)
        C = np.array([d * np.cos(yaw), d * np.sin(yaw), 1.5 + rng.uniform(-0.3, 0.3)])
        R = look_at(C, np.array([0.0, 0.0, 1.5]) + rng.normal(0, 0.1, 3), roll=rng.normal(0, 0.05))
        px = cam.project(world, R, C)
        w, h = cam.known_size()
        if np.all(np.isfinite(px)) and np.all((px >= 0) & (px < [w, h])):
            break
    px = px + rng.normal(0, 0.5, px.shape)
    ang = rng.uniform(0, 2 * np.pi)
    px[rng.integers(16)] += rng.uniform(3, 30) * np.array([np.cos(ang), np.sin(ang)])
    return world, px, C


def _center(solved) -> np.ndarray:
    """The camera centre of a resect result or of ``cv2.solvePnP``'s ``(ok, rvec, tvec)``."""
    import cv2

    if hasattr(solved, "camera_center"):
        return solved.camera_center if solved.ok else np.full(3, np.nan)
    R, _ = cv2.Rodrigues(solved[1])
    return -R.T @ solved[2].reshape(3)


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
    planar, centres = [], []
    for _ in range(args.scenes):
        w, px, C = _planar_scene(rng, cam)
        planar.append((w, px))
        centres.append(C)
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
    planar_methods = {
        "planar: resect tukey": lambda w, px: resect(w, px, cam, weighting="tukey"),
        "planar: cv2.solvePnP ITERATIVE": lambda w, px: cv2.solvePnP(w, px, K, dist, flags=cv2.SOLVEPNP_ITERATIVE),
        "planar: cv2.solvePnP IPPE": lambda w, px: cv2.solvePnP(w, px, K, dist, flags=cv2.SOLVEPNP_IPPE),
    }
    for w, px in scenes[:2]:
        resect(w, px, cam)  # compile the IRLS loop before timing
    times = {m: [] for m in [*methods, *planar_methods]}
    for _ in range(args.repeat):
        for group, data in ((methods, scenes), (planar_methods, planar)):
            for name, fn in group.items():  # interleaved: every method sees the same machine state
                t0 = time.perf_counter()
                for w, px in data:
                    fn(w, px)
                times[name].append((time.perf_counter() - t0) / len(data))
    med = {m: float(np.median(t)) * 1e6 for m, t in times.items()}
    base, pbase = med["cv2.solvePnP ITERATIVE"], med["planar: cv2.solvePnP ITERATIVE"]
    rows = [[m, f"{v:.0f}", f"{v / (pbase if m.startswith('planar') else base):.2f}x"] for m, v in med.items()]
    print(f"Per solve, 40 points (planar: 16), median of {args.repeat} rounds over {args.scenes} scenes, one core")
    print(table(["method", "us/solve", "vs ITERATIVE"], rows))
    ratio = med["resect tukey"] / base
    warm = med["resect tukey, warm start"] / base
    # the warm start must reach the same solution as the closed-form start
    gap = max(float(np.linalg.norm(resect(w, px, cam).camera_center
                                   - resect(w, px, cam, initial_pose=starts[id(w)]).camera_center)) for w, px in scenes)
    print(f"resect tukey / solvePnP ITERATIVE = {ratio:.2f}x (target <= 2x): {'met' if ratio <= 2 else 'NOT met'}")
    print(f"resect tukey, warm start / solvePnP ITERATIVE = {warm:.2f}x; largest distance from the cold-start "
          f"solution: {gap:.2e} m")
    planar_ratio = med["planar: resect tukey"] / pbase
    err = {name: float(np.median([np.linalg.norm(_center(fn(w, px)) - C) for (w, px), C in zip(planar, centres)]))
           for name, fn in planar_methods.items()}
    print(f"planar: resect tukey / solvePnP ITERATIVE = {planar_ratio:.2f}x; median camera-centre error "
          + ", ".join(f"{k.removeprefix('planar: ')} {v * 1000:.1f} mm" for k, v in err.items()))
    write_json(args.json, {"us_per_solve": med, "tukey_ratio": ratio, "tukey_warm_ratio": warm,
                           "warm_vs_cold_max_m": gap, "planar_tukey_ratio": planar_ratio,
                           "planar_median_center_error_m": err})
    return 0


if __name__ == "__main__":
    sys.exit(main())
