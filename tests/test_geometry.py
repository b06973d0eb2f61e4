import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from indoorpose.geometry import (
    R_CV_FROM_PHOTO,
    angles_from_matrix_pok,
    matrix_derivatives_pok,
    matrix_from_angles_pok,
    opencv_from_photogrammetric,
    photogrammetric_from_opencv,
)

angle = st.floats(-3.0, 3.0)
half = st.floats(-1.5, 1.5)


def test_matrix_matches_seed_eq6_entries():
    phi, omega, kappa = 0.3, -0.2, 0.7
    M = matrix_from_angles_pok(np.array([phi, omega, kappa]))
    cp, sp, co, so, ck, sk = np.cos(phi), np.sin(phi), np.cos(omega), np.sin(omega), np.cos(kappa), np.sin(kappa)
    a1 = cp * ck - sp * so * sk
    a2 = -cp * sk - sp * so * ck
    a3 = -sp * co
    b1, b2, b3 = co * sk, co * ck, -so
    c1 = sp * ck + cp * so * sk  # the seed prints -sin(phi) sin(kappa) + ...: a typo
    c2 = -sp * sk + cp * so * ck
    c3 = cp * co
    np.testing.assert_allclose(M, [[a1, a2, a3], [b1, b2, b3], [c1, c2, c3]], atol=1e-15)
    np.testing.assert_allclose(M @ M.T, np.eye(3), atol=1e-14)
    assert np.isclose(np.linalg.det(M), 1.0)


@given(angle, half, angle)
def test_angles_round_trip(phi, omega, kappa):
    M = matrix_from_angles_pok(np.array([phi, omega, kappa]))
    back = angles_from_matrix_pok(M)
    np.testing.assert_allclose(matrix_from_angles_pok(back), M, atol=1e-9)


def test_gimbal_lock_gives_same_matrix():
    for omega in (np.pi / 2, -np.pi / 2):
        M = matrix_from_angles_pok(np.array([0.4, omega, 0.3]))
        np.testing.assert_allclose(matrix_from_angles_pok(angles_from_matrix_pok(M)), M, atol=1e-9)


@given(angle, half, angle)
@settings(max_examples=50)
def test_derivatives_match_finite_differences(phi, omega, kappa):
    a = np.array([phi, omega, kappa])
    dM = matrix_derivatives_pok(a)
    h = 1e-6
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        fd = (matrix_from_angles_pok(a + e) - matrix_from_angles_pok(a - e)) / (2 * h)
        np.testing.assert_allclose(dM[k], fd, atol=1e-8)


@given(angle, half, angle, st.tuples(*[st.floats(-10, 10)] * 3))
def test_opencv_photogrammetric_round_trip(phi, omega, kappa, center):
    S = np.array(center)
    rvec, tvec = opencv_from_photogrammetric(S, np.array([phi, omega, kappa]))
    S2, ang2 = photogrammetric_from_opencv(rvec, tvec)
    np.testing.assert_allclose(S2, S, atol=1e-9)
    np.testing.assert_allclose(matrix_from_angles_pok(ang2), matrix_from_angles_pok([phi, omega, kappa]), atol=1e-9)


def test_conventions_project_the_same_point():
    # x = -f Xbar/Zbar (seed eq. 8) equals OpenCV's u - cx; y = -(v - cy)
    rng = np.random.default_rng(0)
    ang = np.array([0.2, -0.1, 0.3])
    S = np.array([1.0, 2.0, 3.0])
    M = matrix_from_angles_pok(ang)
    P = S + (M @ np.array([0.3, -0.2, -4.0]))[None] + rng.normal(0, 0.5, (10, 3))
    q = (P - S) @ M
    f = 800.0
    x, y = -f * q[:, 0] / q[:, 2], -f * q[:, 1] / q[:, 2]
    rvec, tvec = opencv_from_photogrammetric(S, ang)
    uv, _ = cv2.projectPoints(P, rvec, tvec, np.array([[f, 0, 0], [0, f, 0], [0, 0, 1.0]]), None)
    np.testing.assert_allclose(uv.reshape(-1, 2), np.column_stack([x, -y]), atol=1e-9)
    assert np.allclose(R_CV_FROM_PHOTO @ M.T @ M @ R_CV_FROM_PHOTO, np.eye(3))


_VECTORS = st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).map(np.array)


@settings(max_examples=200, deadline=None)
@given(_VECTORS, st.sampled_from([0.0, 1e-9, 1e-5, 1e-3, 0.5, 2.0, np.pi - 1e-6, np.pi]))
def test_rotation_exp_and_log_are_scipys_at_every_angle(axis, angle):
    from scipy.spatial.transform import Rotation

    from indoorpose.geometry import rotation_exp, rotation_log

    n = np.linalg.norm(axis)
    w = angle * axis / n if n > 1e-6 else np.zeros(3)
    R = rotation_exp(w)
    np.testing.assert_allclose(R, Rotation.from_rotvec(w).as_matrix(), atol=2e-15)
    # the log inverts it (at pi the sign of the axis is either)
    back = rotation_log(R)
    assert np.allclose(back, w, atol=1e-12) or (angle >= np.pi - 1e-6 and np.allclose(-back, w, atol=2e-6))
    np.testing.assert_allclose(rotation_exp(back), R, atol=1e-12)
    # batches are the rows one by one
    np.testing.assert_allclose(rotation_exp(np.stack([w, 0.5 * w, np.zeros(3)])),
                               np.stack([R, rotation_exp(0.5 * w), np.eye(3)]), atol=1e-15)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 80), step=st.floats(0.01, 0.5))
def test_continuous_quaternions_follow_a_path_without_flips_and_keep_each_rotation(seed, n, step):
    from indoorpose.geometry import continuous_quaternions, matrix_from_quaternion, quaternion_from_matrix, rotation_exp

    rng = np.random.default_rng(seed)
    # a path of small turns (each under 0.87 rad): neighbours' quaternions are within 25 degrees of each other
    R = [rotation_exp(rng.normal(0, 1, 3))]
    for _ in range(n - 1):
        R.append(R[-1] @ rotation_exp(rng.normal(0, step, 3).clip(-0.5, 0.5)))
    raw = np.array([quaternion_from_matrix(r) for r in R])
    assert np.all(raw[:, 3] >= 0)
    Q = continuous_quaternions(raw)
    assert np.all(np.sum(Q[1:] * Q[:-1], axis=1) > 0)
    np.testing.assert_allclose(np.abs(np.sum(Q * raw, axis=1)), 1.0, atol=1e-12)  # +-q: the same rotation
    np.testing.assert_allclose(Q[0], raw[0])
    for q, r in zip(Q, R):
        np.testing.assert_allclose(matrix_from_quaternion(q), r, atol=1e-9)


def test_a_hemisphere_skips_rows_without_an_orientation():
    from indoorpose.geometry import Hemisphere, continuous_quaternions

    q = np.array([0.0, 0.0, 0.7071, 0.7071])
    Q = continuous_quaternions([q, [np.nan] * 4, -q, q])
    np.testing.assert_allclose(Q[[0, 2, 3]], [q, q, q])
    assert np.all(np.isnan(Q[1]))
    h = Hemisphere()
    np.testing.assert_allclose(h.follow(-q), -q)  # the first one as given
    np.testing.assert_allclose(h.follow(q), -q)


@given(yaw=st.floats(-3.1, 3.1), pitch=st.floats(-1.3, 1.3))
def test_planar_heading_of_a_base_frame_and_of_a_camera(yaw, pitch):
    from indoorpose.geometry import planar_heading, world_to_body_from_yaw

    assert abs(planar_heading(world_to_body_from_yaw(yaw), axis=0) - yaw) < 1e-12
    # a camera looking along (cos yaw cos pitch, sin yaw cos pitch, sin pitch), its image x axis level
    z = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), np.sin(pitch)])
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    R_world_to_cam = np.vstack([x, np.cross(z, x), z])
    assert abs(planar_heading(R_world_to_cam) - yaw) < 1e-9
    nadir = np.diag([1.0, -1.0, -1.0])  # looking straight down: no heading
    assert np.isnan(planar_heading(nadir)) and np.isnan(planar_heading(nadir @ world_to_body_from_yaw(yaw).T))
