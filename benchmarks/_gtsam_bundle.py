"""The survey's bundle adjustment as a GTSAM factor graph: the engine ``indoorpose.survey.bundle`` was measured
against (``benchmarks/survey_engines.py``) and is cross-checked with (``tests/survey/test_gtsam_crosscheck.py``).

The same problem, in GTSAM's own factors (all C++, none in Python): a Pose3 per camera (camera -> world) and per
marker (marker -> world); each marker corner a Point3 held to the marker's pose by a stiff
``ReferenceFrameFactorPoint3Pose3`` (``corner = T_marker * local corner``, sigma 1 um) against 4 local corners per
marker size, themselves fixed by stiff priors; each observed corner a ``GenericProjectionFactorCal3DS2`` (the OpenCV
radial-tangential model k1, k2, p1, p2) with a Huber kernel on its 2-vector in sigmas, as the survey's loss; each
weighted control a ``PriorFactorPose3`` with the centre sigma and the rotation sigma of a corner's displacement
(``control_sigma / (size / 2)`` rad). Solved by GTSAM's Levenberg-Marquardt (sparse multifrontal Cholesky, COLAMD).
"""

from __future__ import annotations

import numpy as np

STIFF_M = 1e-6  # the rigid-square factors' sigma, metres


def gtsam_graph(observations, sizes, camera, cameras0, markers0, controls, sigma_px: float = 1.0,
                control_sigma_m: float = 0.001, huber: float = 3.0):
    """The factor graph and its values at the given poses: ``(graph, values, camera keys, marker keys)``."""
    import gtsam

    d = tuple(camera.dist) + (0.0,) * 5
    if len(camera.dist) > 5 or d[4] != 0.0:
        raise ValueError("Cal3DS2 has k1, k2, p1, p2 only: k3 must be 0")
    K = gtsam.Cal3DS2(camera.fx, camera.fy, 0.0, camera.cx, camera.cy, d[0], d[1], d[2], d[3])
    X = {j: gtsam.symbol("x", i) for i, j in enumerate(sorted(cameras0))}
    keys = sorted({o.marker for o in observations})
    M = {k: gtsam.symbol("m", i) for i, k in enumerate(keys)}
    C = {k: [gtsam.symbol("c", 4 * i + q) for q in range(4)] for i, k in enumerate(keys)}
    size_ids = {s: n for n, s in enumerate(sorted({sizes[k] for k in keys}))}
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    stiff3 = gtsam.noiseModel.Isotropic.Sigma(3, STIFF_M)
    for s, n in size_ids.items():
        h = s / 2.0
        for q, L in enumerate(([-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0])):  # TL, TR, BR, BL
            key = gtsam.symbol("l", 4 * n + q)
            values.insert(key, np.array(L))
            graph.add(gtsam.PriorFactorPoint3(key, np.array(L), stiff3))
    for j, (R, t) in cameras0.items():
        values.insert(X[j], gtsam.Pose3(gtsam.Rot3(R.T), -R.T @ t))
    for k in keys:
        R, c = markers0[k]
        T = gtsam.Pose3(gtsam.Rot3(R), np.asarray(c, float))
        values.insert(M[k], T)
        n = size_ids[sizes[k]]
        for q in range(4):
            lk = gtsam.symbol("l", 4 * n + q)
            values.insert(C[k][q], T.transformFrom(values.atPoint3(lk)))
            graph.add(gtsam.ReferenceFrameFactorPoint3Pose3(lk, M[k], C[k][q], stiff3))  # T_m * local = corner
        if k in controls:
            Rc, cc = controls[k]
            if control_sigma_m == 0:
                sig = np.full(6, STIFF_M)
            else:
                sig = np.r_[np.full(3, control_sigma_m / (sizes[k] / 2)), np.full(3, control_sigma_m)]
            graph.add(gtsam.PriorFactorPose3(M[k], gtsam.Pose3(gtsam.Rot3(Rc), np.asarray(cc, float)),
                                             gtsam.noiseModel.Diagonal.Sigmas(sig)))
    pix = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(huber),
                                         gtsam.noiseModel.Isotropic.Sigma(2, sigma_px))
    for o in observations:
        for q in range(4):
            graph.add(gtsam.GenericProjectionFactorCal3DS2(np.asarray(o.corners[q], float), pix, X[o.image],
                                                           C[o.marker][q], K))
    return graph, values, X, M


def gtsam_bundle_adjust(observations, sizes, camera, cameras0, markers0, controls, sigma_px: float = 1.0,
                        control_sigma_m: float = 0.001, huber: float = 3.0, max_iterations: int = 100,
                        relative_tol: float = 1e-6):
    """Adjust as :func:`indoorpose.survey.bundle.bundle_adjust` does (its arguments; huber loss), with GTSAM.

    Returns
    -------
    cameras : dict image -> (R, t)
        World -> camera.
    markers : dict key -> (R, c)
        Marker -> world.
    iterations : int
    """
    import gtsam

    graph, values, X, M = gtsam_graph(observations, sizes, camera, cameras0, markers0, controls, sigma_px,
                                      control_sigma_m, huber)
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    params.setRelativeErrorTol(relative_tol)
    opt = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    out = opt.optimize()
    cams = {}
    for j in cameras0:
        P = out.atPose3(X[j])
        Rwc = P.rotation().matrix()
        cams[j] = (Rwc.T, -Rwc.T @ P.translation())
    mks = {k: (out.atPose3(key).rotation().matrix(), out.atPose3(key).translation()) for k, key in M.items()}
    return cams, mks, int(opt.iterations())
