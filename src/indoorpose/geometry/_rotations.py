"""Rotation conventions.

Photogrammetric convention (seed 000 [CodingImages2020], eqs. 5-8)
-----------------------------------------------
The rotation matrix ``M`` of the phi-omega-kappa system (primary axis Y) is
``M = R_Y(phi) @ R_X(omega) @ R_Z(kappa)`` with rows ``[a1 a2 a3; b1 b2 b3; c1 c2 c3]``
(seed 000 eq. 6; the seed prints ``c1`` with a typo: the correct entry is
``sin(phi) cos(kappa) + cos(phi) sin(omega) sin(kappa)``). The photogrammetric camera
coordinates of a world point ``P`` are ``[Xbar, Ybar, Zbar] = M.T @ (P - S)`` (eq. 7) and
the image coordinates, relative to the principal point, x right and y *up*, are
``x = -f Xbar / Zbar``, ``y = -f Ybar / Zbar`` (eq. 8). The camera looks along -Zbar.

OpenCV convention
-----------------
Camera frame x right, y down, z forward: ``X_cam = R_world_to_cam @ P + tvec``. The two
camera frames differ by a rotation of pi about x, ``R_CV_FROM_PHOTO = diag(1, -1, -1)``, so
``R_world_to_cam = R_CV_FROM_PHOTO @ M.T`` and ``tvec = -R_world_to_cam @ S``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "R_CV_FROM_PHOTO",
    "matrix_from_angles_pok",
    "matrix_derivatives_pok",
    "matrix_and_derivatives_pok",
    "angles_from_matrix_pok",
    "world_rotation_jacobian_pok",
    "pose_covariance_ros_from_pok",
    "skew",
    "so3_left_jacobian",
    "so3_left_jacobian_inverse",
    "rotation_exp",
    "rotation_log",
    "opencv_from_photogrammetric",
    "photogrammetric_from_opencv",
    "rvec_tvec_from_pose",
    "pose_from_rvec_tvec",
    "quaternion_from_matrix",
    "matrix_from_quaternion",
    "continuous_quaternions",
    "Hemisphere",
    "planar_heading",
]

R_CV_FROM_PHOTO: NDArray[np.float64] = np.diag([1.0, -1.0, -1.0])
R_CV_FROM_PHOTO.setflags(write=False)


def _sines_cosines(angles) -> tuple[float, float, float, float, float, float]:
    phi, omega, kappa = angles[0], angles[1], angles[2]
    return math.cos(phi), math.sin(phi), math.cos(omega), math.sin(omega), math.cos(kappa), math.sin(kappa)


def _matrix_rows(cp, sp, co, so, ck, sk) -> list:
    # seed 000 eq. 6 (c1 corrected: sin(phi) cos(kappa) + cos(phi) sin(omega) sin(kappa))
    return [
        [cp * ck - sp * so * sk, -cp * sk - sp * so * ck, -sp * co],
        [co * sk, co * ck, -so],
        [sp * ck + cp * so * sk, -sp * sk + cp * so * ck, cp * co],
    ]


def _derivative_rows(cp, sp, co, so, ck, sk) -> list:
    return [
        [  # d/d phi
            [-sp * ck - cp * so * sk, sp * sk - cp * so * ck, -cp * co],
            [0.0, 0.0, 0.0],
            [cp * ck - sp * so * sk, -cp * sk - sp * so * ck, -sp * co],
        ],
        [  # d/d omega
            [-sp * co * sk, -sp * co * ck, sp * so],
            [-so * sk, -so * ck, -co],
            [cp * co * sk, cp * co * ck, -cp * so],
        ],
        [  # d/d kappa
            [-cp * sk - sp * so * ck, -cp * ck + sp * so * sk, 0.0],
            [co * ck, -co * sk, 0.0],
            [-sp * sk + cp * so * ck, -sp * ck - cp * so * sk, 0.0],
        ],
    ]


def matrix_from_angles_pok(angles: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation matrix ``M`` of the phi-omega-kappa system (seed 000 eq. 6).

    Parameters
    ----------
    angles : array_like, shape (3,)
        ``(phi, omega, kappa)`` in radians.

    Returns
    -------
    M : ndarray, shape (3, 3)
        ``M = R_Y(phi) R_X(omega) R_Z(kappa)``; rows ``[a1 a2 a3], [b1 b2 b3], [c1 c2 c3]``.
        Photogrammetric camera coordinates are ``M.T @ (P - S)``.
    """
    return np.array(_matrix_rows(*_sines_cosines(angles)))


def matrix_derivatives_pok(angles: NDArray[np.float64]) -> NDArray[np.float64]:
    """Partial derivatives of ``M`` with respect to phi, omega and kappa.

    Parameters
    ----------
    angles : array_like, shape (3,)
        ``(phi, omega, kappa)`` in radians.

    Returns
    -------
    dM : ndarray, shape (3, 3, 3)
        ``dM[k]`` is ``dM / d angles[k]``.
    """
    return np.array(_derivative_rows(*_sines_cosines(angles)))


def matrix_and_derivatives_pok(angles: NDArray[np.float64]) -> NDArray[np.float64]:
    """``M`` and its three partial derivatives from one evaluation of the sines and cosines.

    Parameters
    ----------
    angles : array_like, shape (3,)
        ``(phi, omega, kappa)`` in radians.

    Returns
    -------
    ndarray, shape (4, 3, 3)
        ``[M, dM/dphi, dM/domega, dM/dkappa]`` (as :func:`matrix_from_angles_pok` and
        :func:`matrix_derivatives_pok`).
    """
    t = _sines_cosines(angles)
    return np.array([_matrix_rows(*t), *_derivative_rows(*t)])


def angles_from_matrix_pok(M: NDArray[np.float64]) -> NDArray[np.float64]:
    """Inverse of :func:`matrix_from_angles_pok`.

    Parameters
    ----------
    M : array_like, shape (3, 3)
        Rotation matrix of the phi-omega-kappa system.

    Returns
    -------
    angles : ndarray, shape (3,)
        ``(phi, omega, kappa)`` in radians, ``omega`` in [-pi/2, pi/2]. At ``omega = +-pi/2``
        (gimbal lock) ``kappa`` is set to 0.
    """
    (m00, m01, m02), (m10, m11, m12), (_, _, m22) = np.asarray(M, dtype=float).tolist()
    # (scalar math: NumPy's functions on one number cost microseconds each, and give the same bits)
    # b3 = -sin(omega); a3 = -sin(phi) cos(omega); c3 = cos(phi) cos(omega)
    # b1 = cos(omega) sin(kappa); b2 = cos(omega) cos(kappa)
    omega = math.asin(min(max(-m12, -1.0), 1.0))
    if math.hypot(m10, m11) < 1e-12:
        kappa = 0.0
        # with cos(omega) = 0, M[0,0] = cos(phi)cos(kappa) - sin(phi) sin(omega) sin(kappa)
        sign = (-m12 > 0) - (-m12 < 0)
        phi = math.atan2(-m01 * sign, m00)
    else:
        phi = math.atan2(-m02, m22)
        kappa = math.atan2(m10, m11)
    return np.array([phi, omega, kappa])


def world_rotation_jacobian_pok(angles: NDArray[np.float64]) -> NDArray[np.float64]:
    """How a change of (phi, omega, kappa) turns the camera in the world frame.

    The camera-to-world rotation (either camera frame) is ``R = M D`` with ``D`` fixed, so a small change
    ``d angles`` turns it by the world-frame rotation vector ``dtheta`` with
    ``[dtheta]_x = dR R^T = sum_k dM_k M^T d angles_k``: ``dtheta = J d angles``. A covariance of the angles
    becomes ``J C J^T``, the rotation block of ROS's ``PoseWithCovariance`` (rotations about the fixed x, y, z
    axes of the header frame).

    Parameters
    ----------
    angles : array_like, shape (3,)
        ``(phi, omega, kappa)`` in radians.

    Returns
    -------
    J : ndarray, shape (3, 3)
        Column k is ``dtheta / d angles[k]`` (rad / rad).
    """
    Md = matrix_and_derivatives_pok(angles)
    M = Md[0]
    J = np.empty((3, 3))
    for k in range(3):
        S = Md[k + 1] @ M.T  # skew-symmetric: the vee map takes (S21, S02, S10)
        J[:, k] = (S[2, 1], S[0, 2], S[1, 0])
    return J


def pose_covariance_ros_from_pok(covariance: NDArray[np.float64], angles: NDArray[np.float64]) -> NDArray[np.float64]:
    """A resection's (X, Y, Z, phi, omega, kappa) covariance in ROS ``PoseWithCovariance`` order.

    Parameters
    ----------
    covariance : array_like, shape (6, 6)
        Over the camera centre (m) and the angles (rad).
    angles : array_like, shape (3,)
        ``(phi, omega, kappa)`` of the pose, radians.

    Returns
    -------
    ndarray, shape (6, 6)
        Position x, y, z (m), then the rotation about the world's fixed x, y, z axes (rad).
    """
    T = np.eye(6)
    T[3:, 3:] = world_rotation_jacobian_pok(angles)
    # C_ros = T C T^T, T = blockdiag(I, J): the position rows stay, the angles become world rotations
    return T @ np.asarray(covariance, float) @ T.T


def skew(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Cross-product matrices ``[v]x``, shape (..., 3, 3), of vectors of shape (..., 3)."""
    v = np.asarray(v, float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    out[..., 1, 0], out[..., 2, 0], out[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return out


def so3_left_jacobian(w: NDArray[np.float64]) -> NDArray[np.float64]:
    """The left Jacobians of SO(3), shape (N, 3, 3), at rotation vectors ``w`` (N, 3), rad.

    ``exp(w + d) = exp(J_l(w) d) exp(w)`` to first order, so ``d(exp(w) v)/dw = -[exp(w) v]x J_l(w)``.
    """
    w = np.asarray(w, float).reshape(-1, 3)
    th = np.linalg.norm(w, axis=1)
    small = th < 1e-6
    t = np.where(small, 1.0, th)
    # J_l = I + (1 - cos t)/t^2 [w]x + (t - sin t)/t^3 [w]x^2 (series 1/2 and 1/6 near 0)
    a = np.where(small, 0.5 - th ** 2 / 24, (1 - np.cos(t)) / t ** 2)
    b = np.where(small, 1 / 6 - th ** 2 / 120, (t - np.sin(t)) / t ** 3)
    W = skew(w)
    return np.eye(3) + a[:, None, None] * W + b[:, None, None] * (W @ W)


def so3_left_jacobian_inverse(w: NDArray[np.float64]) -> NDArray[np.float64]:
    """The inverses of :func:`so3_left_jacobian`, shape (N, 3, 3), at rotation vectors ``w`` (N, 3) under pi."""
    w = np.asarray(w, float).reshape(-1, 3)
    th = np.linalg.norm(w, axis=1)
    small = th < 1e-6
    t = np.where(small, 1.0, th)
    # J_l^-1 = I - [w]x / 2 + (1/t^2 - (1 + cos t) / (2 t sin t)) [w]x^2 (series 1/12 near 0)
    c = np.where(small, 1 / 12 + th ** 2 / 720, 1 / t ** 2 - (1 + np.cos(t)) / (2 * t * np.sin(t)))
    W = skew(w)
    return np.eye(3) - 0.5 * W + c[:, None, None] * (W @ W)


def world_to_body_from_yaw(yaw_rad: float) -> NDArray[np.float64]:
    """``R_world_to_body`` (3, 3) of a level body (a rig, a robot) turned by ``yaw_rad`` about the world z axis."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    # R_body_to_world = Rz(yaw); its transpose maps world vectors into the body
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T


def rotation_exp(w: NDArray[np.float64]) -> NDArray[np.float64]:
    """The rotation matrices ``exp([w]x)``, shape (3, 3) or (N, 3, 3), of rotation vectors (3,) or (N, 3) (rad).

    Rodrigues' formula in NumPy (SciPy's ``Rotation`` gives the same to 1e-15 and costs every command that turns a
    vector 0.5 s of import).
    """
    w = np.asarray(w, float)
    theta2 = np.einsum("...i,...i->...", w, w)[..., None, None]
    theta = np.sqrt(theta2)
    small = theta2 < 1e-8
    with np.errstate(invalid="ignore", divide="ignore"):
        # exp([w]x) = I + (sin t / t) [w]x + ((1 - cos t) / t^2) [w]x^2, t = |w|; Taylor series near 0
        a = np.where(small, 1.0 - theta2 / 6.0 + theta2 ** 2 / 120.0, np.sin(theta) / theta)
        b = np.where(small, 0.5 - theta2 / 24.0 + theta2 ** 2 / 720.0, (1.0 - np.cos(theta)) / theta2)
    K = skew(w)
    return np.eye(3) + a * K + b * (K @ K)


def rotation_log(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """The rotation vector (3,), rad, of a (3, 3) rotation: ``exp([w]x) = R`` with ``|w| <= pi``.

    Through the quaternion (:func:`quaternion_from_matrix`), so that it is exact near a half turn as well as near
    the identity (``cv2.Rodrigues`` loses about 1e-5 near pi).
    """
    q = quaternion_from_matrix(R)
    n = math.hypot(q[0], q[1], q[2])
    angle = 2.0 * math.atan2(n, q[3])
    # w = angle / sin(angle / 2) * q_xyz; the series 2 + angle^2 / 12 + 7 angle^4 / 2880 near 0
    scale = 2.0 + angle ** 2 / 12.0 + 7.0 * angle ** 4 / 2880.0 if angle < 1e-3 else angle / math.sin(angle / 2.0)
    return scale * q[:3]


def opencv_from_photogrammetric(
    camera_center: NDArray[np.float64], angles_pok: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Convert a photogrammetric exterior orientation to OpenCV's ``(rvec, tvec)``.

    Parameters
    ----------
    camera_center : array_like, shape (3,)
        Projection centre ``S`` in world metres.
    angles_pok : array_like, shape (3,)
        ``(phi, omega, kappa)`` in radians.

    Returns
    -------
    rvec : ndarray, shape (3,)
        Rodrigues vector of ``R_world_to_cam`` (OpenCV camera frame).
    tvec : ndarray, shape (3,)
        Translation in metres, ``X_cam = R_world_to_cam @ P + tvec``.
    """
    R = R_CV_FROM_PHOTO @ matrix_from_angles_pok(angles_pok).T
    S = np.asarray(camera_center, dtype=float).reshape(3)
    return rvec_tvec_from_pose(R, S)


def photogrammetric_from_opencv(
    rvec: NDArray[np.float64], tvec: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Convert OpenCV's ``(rvec, tvec)`` to a photogrammetric exterior orientation.

    Parameters
    ----------
    rvec, tvec : array_like, shape (3,)
        OpenCV's pose of the world in the camera frame (radians, metres).

    Returns
    -------
    camera_center : ndarray, shape (3,)
        Projection centre in world metres.
    angles_pok : ndarray, shape (3,)
        ``(phi, omega, kappa)`` in radians.
    """
    R, S = pose_from_rvec_tvec(rvec, tvec)
    M = (R_CV_FROM_PHOTO @ R).T
    return S, angles_from_matrix_pok(M)


def rvec_tvec_from_pose(
    R_world_to_cam: NDArray[np.float64], camera_center: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """OpenCV's ``(rvec, tvec)`` from a rotation world->camera and a camera centre.

    Parameters
    ----------
    R_world_to_cam : array_like, shape (3, 3)
    camera_center : array_like, shape (3,)
        Metres, world frame.

    Returns
    -------
    rvec, tvec : ndarray, shape (3,)
    """
    R = np.asarray(R_world_to_cam, dtype=float)
    S = np.asarray(camera_center, dtype=float).reshape(3)
    rvec = rotation_log(R)  # not cv2.Rodrigues: OpenCV's conversion loses ~1e-5 near rotations of pi
    return rvec, -R @ S


def pose_from_rvec_tvec(
    rvec: ArrayLike, tvec: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Rotation world->camera and camera centre from OpenCV's ``(rvec, tvec)``.

    Parameters
    ----------
    rvec, tvec : array_like, shape (3,)

    Returns
    -------
    R_world_to_cam : ndarray, shape (3, 3)
    camera_center : ndarray, shape (3,)
        Metres, world frame: ``-R.T @ tvec``.
    """
    R = rotation_exp(np.asarray(rvec, dtype=float).reshape(3))
    t = np.asarray(tvec, dtype=float).reshape(3)
    return R, -R.T @ t


def quaternion_from_matrix(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """The unit quaternion ``x, y, z, w`` (``w >= 0``) of a (3, 3) rotation, by Shepperd's method (the largest of
    ``w, x, y, z`` first, so no division by a small number).

    Written here for the per-frame outputs (a pose and a TF message each frame): scipy's ``Rotation.from_matrix``
    does the same in about 0.4 ms per call, this in about 10 microseconds.
    """
    m = np.asarray(R, dtype=float)
    t = m[0, 0] + m[1, 1] + m[2, 2]
    if t > max(m[0, 0], m[1, 1], m[2, 2]):
        s = math.sqrt(t + 1.0) * 2.0  # s = 4 w
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] >= m[1, 1] and m[0, 0] >= m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2.0  # s = 4 x
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] >= m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2.0  # s = 4 y
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2.0  # s = 4 z
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    out = np.array(q)
    out /= np.linalg.norm(out)
    return -out if out[3] < 0 else out


def matrix_from_quaternion(q) -> NDArray[np.float64]:
    """The (3, 3) rotation of a quaternion ``x, y, z, w`` (normalized first)."""
    x, y, z, w = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def continuous_quaternions(q: ArrayLike) -> NDArray[np.float64]:
    """Quaternions (N, 4) ``x, y, z, w`` of a trajectory with their signs chosen so that each is in the hemisphere
    of the one before (``q_k . q_{k-1} >= 0``; the first as given): ``q`` and ``-q`` are the same rotation, but a
    plot of the components, an interpolation or a filter that averages them needs one sign along the track. NaN
    rows (no orientation) are kept and skipped: the next row follows the last finite one."""
    Q = np.array(q, dtype=float).reshape(-1, 4)
    keep = Hemisphere()
    for k in range(len(Q)):
        Q[k] = keep.follow(Q[k])
    return Q


class Hemisphere:
    """Keeps a stream of quaternions in one hemisphere: each returned with the sign closer to the last one
    (:func:`continuous_quaternions` for a stream whose rows come one at a time: a tracker's frames, a topic's
    messages). One per stream (per topic and frame pair)."""

    def __init__(self) -> None:
        self._last: NDArray[np.float64] | None = None

    def follow(self, q: ArrayLike) -> NDArray[np.float64]:
        """``q`` (4,) or ``-q``, whichever has the larger dot product with the last finite quaternion followed."""
        out = np.array(q, dtype=float).reshape(4)
        if not np.all(np.isfinite(out)):
            return out
        # q and -q are the same rotation: keep the sign of the previous one (a flip is a 360 degree jump in 4D)
        if self._last is not None and float(out @ self._last) < 0:
            out = -out
        self._last = out
        return out


def planar_heading(R_world_to_body: ArrayLike, axis: int = 2, min_horizontal: float = 0.17) -> float:
    """The heading (rad, counter-clockwise from the map's +x, in (-pi, pi]) of a body axis projected on the map's
    x-y plane: for a camera (OpenCV optical frame) ``axis=2``, the viewing direction; for a REP 103 base frame
    ``axis=0``, forward. NaN when the axis is within ``asin(min_horizontal)`` (10 degrees) of vertical: a camera
    looking straight down or up has no heading."""
    d = np.asarray(R_world_to_body, dtype=float)[axis]  # row `axis` of R_world_to_body: that body axis in the map
    if not (np.all(np.isfinite(d)) and math.hypot(d[0], d[1]) >= min_horizontal * float(np.linalg.norm(d))):
        return math.nan
    return math.atan2(d[1], d[0])
