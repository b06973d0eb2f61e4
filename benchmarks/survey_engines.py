"""Issue 37: the survey's final adjustment on two engines, ours (``indoorpose.survey.bundle``: an analytic sparse
Jacobian, Levenberg-Marquardt with a sparse LU per step, the covariances from the Schur complement of the cameras)
against GTSAM (``pip gtsam``: the same problem in its own C++ factors, :mod:`_gtsam_bundle`, Levenberg-Marquardt with
sparse multifrontal Cholesky).

The generated building (:func:`indoorpose.sim.building.building`, 0.5 px corner noise, 12 MP camera); both engines
start from the same poses, the truth moved by 1 cm and 10 mrad (each camera and free marker, ``default_rng(seed)``),
and adjust with the same Huber loss (3 sigma), corner sigma and weighted controls (1 mm).

    python benchmarks/survey_engines.py [--sizes 100x20,500x100,1000x200] [--json OUT]

Prints per size: each engine's seconds (ours without, then with, the markers' covariances; GTSAM without, then with
its marginals of the markers), their ratio, the Huber cost each reaches (in sigmas squared, our residuals), the
markers' centre RMS against the truth, the largest difference between the two engines' centres (um) and between their
centre sigmas (our covariance over sigma0^2 against GTSAM's marginals, %).
"""

from __future__ import annotations

import sys
import time

import numpy as np
from _util import parser, table, write_json


def problem(n_bays: int, seed: int):
    """(observations, sizes, camera, start cameras, start markers, controls, true centres) of a building."""
    from indoorpose.geometry import rotation_exp
    from indoorpose.sim.building import building
    from indoorpose.sim.survey_photos import project_detections, survey_camera
    from indoorpose.survey import Observation, marker_pose

    b = building(n_bays)
    cam = survey_camera()
    rng = np.random.default_rng(seed)
    dets = project_detections(b.site, cam, b.poses, rng, 0.5, walls=b.walls)
    obs = [Observation(i, (d.family, d.id), d.corners) for i, ds in enumerate(dets) for d in ds]
    controls = {m.key: marker_pose(m) for m in b.control_site}
    cams0 = {}
    for i in sorted({o.image for o in obs}):
        R, S = b.poses[i]
        R1 = rotation_exp(rng.normal(0, 0.01 / np.sqrt(3), 3)) @ R
        cams0[i] = (R1, -R1 @ (S + rng.normal(0, 0.01 / np.sqrt(3), 3)))
    mks0 = {}
    for m in b.site:
        R, c = marker_pose(m)
        mks0[m.key] = (R, c) if m.key in controls else (rotation_exp(rng.normal(0, 0.01 / np.sqrt(3), 3)) @ R,
                                                         c + rng.normal(0, 0.01 / np.sqrt(3), 3))
    return obs, {m.key: m.size for m in b.site}, cam, cams0, mks0, controls, {m.key: m.center for m in b.site}


def huber_cost(obs, sizes, camera, cameras, markers, sigma_px: float = 0.5, k: float = 3.0) -> float:
    """Sum over corners of Huber's rho of the residual length in sigmas (k^2 / 2 units as SciPy: 0.5 u^2 inside)."""
    from indoorpose.survey.graph import square_corners

    Rc = np.array([cameras[o.image][0] for o in obs])
    tc = np.array([cameras[o.image][1] for o in obs])
    X = np.array([square_corners(sizes[o.marker]) @ markers[o.marker][0].T + markers[o.marker][1] for o in obs])
    Xc = np.einsum("nij,nkj->nki", Rc, X) + tc[:, None, :]
    r = (camera.project_camera_points(Xc.reshape(-1, 3)).reshape(-1, 4, 2) - np.array([o.corners for o in obs]))
    u = np.linalg.norm(r, axis=2) / sigma_px
    return float(np.sum(np.where(u <= k, 0.5 * u ** 2, k * u - 0.5 * k ** 2)))


def run(n_bays: int, seed: int) -> dict:
    from _gtsam_bundle import gtsam_bundle_adjust

    from indoorpose.survey import BundleConfig, bundle_adjust

    obs, sizes, cam, cams0, mks0, controls, truth = problem(n_bays, seed)
    cfg = BundleConfig(sigma_px=0.5)
    t0 = time.perf_counter()
    ours = bundle_adjust(obs, sizes, cam, cams0, mks0, controls, cfg, with_covariance=False)
    t_ours = time.perf_counter() - t0
    t0 = time.perf_counter()
    ours_cov = bundle_adjust(obs, sizes, cam, cams0, mks0, controls, cfg)
    t_ours_cov = time.perf_counter() - t0
    t0 = time.perf_counter()
    g_cams, g_mks, iters = gtsam_bundle_adjust(obs, sizes, cam, cams0, mks0, controls, sigma_px=0.5)
    t_gtsam = time.perf_counter() - t0
    t0 = time.perf_counter()
    g_sd = _gtsam_sigmas(obs, sizes, cam, g_cams, g_mks, controls)
    t_marg = time.perf_counter() - t0
    free = [k for k in mks0 if k not in controls]

    def rms(mk):
        return 1000 * float(np.sqrt(np.mean([np.sum((mk[k][1] - truth[k]) ** 2) for k in free])))

    # ours is sigma0^2 (J^T J)^-1; GTSAM's marginals are the a-priori (J^T J)^-1
    sd_ours = {k: np.sqrt(np.trace(ours_cov.marker_covariance[k][:3, :3])) / ours_cov.sigma0 for k in free}
    return {"bays": n_bays, "photos": 100 * n_bays, "markers": 20 * n_bays, "observations": len(obs),
            "ours_s": t_ours, "ours_with_covariance_s": t_ours_cov, "gtsam_s": t_gtsam,
            "gtsam_with_marginals_s": t_gtsam + t_marg, "gtsam_iterations": iters,
            "ours_cost": huber_cost(obs, sizes, cam, ours.cameras, ours.markers),
            "gtsam_cost": huber_cost(obs, sizes, cam, g_cams, g_mks),
            "ours_rms_mm": rms(ours.markers), "gtsam_rms_mm": rms(g_mks),
            "max_centre_difference_um": 1e6 * max(float(np.linalg.norm(ours.markers[k][1] - g_mks[k][1]))
                                                  for k in free),
            "max_sigma_difference_pct": 100 * max(abs(sd_ours[k] / g_sd[k] - 1) for k in free)}


def _gtsam_sigmas(obs, sizes, cam, cams, mks, controls) -> dict:
    """Each free marker's centre sigma (root of the trace of its world covariance), from GTSAM's marginals at the
    given solution (the graph rebuilt there, 0 iterations)."""
    import gtsam
    from _gtsam_bundle import gtsam_graph

    graph, values, _, M = gtsam_graph(obs, sizes, cam, cams, mks, controls, sigma_px=0.5)
    marg = gtsam.Marginals(graph, values)
    out = {}
    for k, key in M.items():
        if k in controls:
            continue
        R = values.atPose3(key).rotation().matrix()
        S = marg.marginalCovariance(key)[3:, 3:]  # (rotation, translation) in the marker's frame
        out[k] = float(np.sqrt(np.trace(R @ S @ R.T)))
    return out


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--sizes", default="100x20,500x100,1000x200", help="photos x markers (100 photos, 20 markers a bay)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    results = []
    for s in args.sizes.split(","):
        n_photos, n_markers = (int(v) for v in s.split("x"))
        print(f"survey engines: {n_photos} x {n_markers} ...", file=sys.stderr, flush=True)
        results.append(run(n_markers // 20, args.seed))
    print("survey engines: the final adjustment of the generated building, the same start (truth + 1 cm, 10 mrad)")
    print(table(["photos x markers", "observations", "ours s", "ours + covariance s", "GTSAM s",
                 "GTSAM + marginals s", "GTSAM / ours"],
                [[f"{r['photos']} x {r['markers']}", r["observations"], f"{r['ours_s']:.2f}",
                  f"{r['ours_with_covariance_s']:.2f}", f"{r['gtsam_s']:.2f}", f"{r['gtsam_with_marginals_s']:.2f}",
                  f"{r['gtsam_with_marginals_s'] / r['ours_with_covariance_s']:.2f}"] for r in results]))
    print()
    print(table(["photos x markers", "Huber cost ours", "GTSAM", "centre RMS mm ours", "GTSAM",
                 "max centre diff um", "max sigma diff %"],
                [[f"{r['photos']} x {r['markers']}", f"{r['ours_cost']:.1f}", f"{r['gtsam_cost']:.1f}",
                  f"{r['ours_rms_mm']:.3f}", f"{r['gtsam_rms_mm']:.3f}", f"{r['max_centre_difference_um']:.1f}",
                  f"{r['max_sigma_difference_pct']:.2f}"] for r in results]))
    write_json(args.json, {"rows": results})
    return 0


if __name__ == "__main__":
    sys.exit(main())
