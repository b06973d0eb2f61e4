"""Our bundle adjustment against GTSAM's on the same problem (``benchmarks/_gtsam_bundle.py``: the engine measured
against, kept as the cross-check): the same minimum, and our markers' covariance equal to GTSAM's marginals."""

import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("gtsam")
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from _gtsam_bundle import gtsam_bundle_adjust  # noqa: E402
from survey_engines import _gtsam_sigmas, huber_cost, problem  # noqa: E402

from indoorpose.survey import BundleConfig, bundle_adjust  # noqa: E402


@pytest.fixture(scope="module")
def building_problem():
    return problem(1, seed=3)


def test_ours_and_gtsam_reach_the_same_minimum_from_the_same_start(building_problem):
    obs, sizes, cam, cams0, mks0, controls, truth = building_problem
    ours = bundle_adjust(obs, sizes, cam, cams0, mks0, controls, BundleConfig(sigma_px=0.5))
    g_cams, g_mks, iterations = gtsam_bundle_adjust(obs, sizes, cam, cams0, mks0, controls, sigma_px=0.5,
                                                    relative_tol=1e-10)
    assert iterations < 100
    c_ours, c_gtsam = huber_cost(obs, sizes, cam, ours.cameras, ours.markers), huber_cost(obs, sizes, cam, g_cams,
                                                                                            g_mks)
    start = huber_cost(obs, sizes, cam, cams0, mks0)
    assert c_ours < 0.01 * start and abs(c_ours - c_gtsam) <= 1e-4 * c_gtsam
    free = [k for k in mks0 if k not in controls]
    for k in free:  # the same centres to 50 um (each engine's tolerance), 4 mm RMS from the truth
        assert np.linalg.norm(ours.markers[k][1] - g_mks[k][1]) < 5e-5
    assert np.sqrt(np.mean([np.sum((ours.markers[k][1] - truth[k]) ** 2) for k in free])) < 0.006
    for j in cams0:
        assert np.linalg.norm(-ours.cameras[j][0].T @ ours.cameras[j][1] + g_cams[j][0].T @ g_cams[j][1]) < 2e-4
    # the covariance: ours is sigma0^2 (J^T J)^-1 from the Schur complement of the cameras, GTSAM's the marginals of
    # its information matrix (its kernels' weights at the solution)
    g_sd = _gtsam_sigmas(obs, sizes, cam, ours.cameras, ours.markers, controls)
    for k in free:
        sd = np.sqrt(np.trace(ours.marker_covariance[k][:3, :3])) / ours.sigma0
        assert sd == pytest.approx(g_sd[k], rel=0.01)
