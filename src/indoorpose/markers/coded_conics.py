"""Conics and homographies of a circle seen in perspective (the coded targets' black ring).

An ellipse in the image is a conic ``x^T C x = 0``; two concentric circles on a plane give two conics whose
``inv(C1) C2`` has the image of the circles' centre as the eigenvector with the distinct eigenvalue (the
projected centre, free of the eccentricity bias of an ellipse's centre). Homographies map the target plane
(units of the template radius, y up) to the image (pixels, y down). Written here because OpenCV fits ellipses but
has no concentric-conic centre.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["conic_from_ellipse", "centre_from_concentric_conics", "ellipse_from_conic", "sqrtm_inv",
           "homography_from_conic", "jacobian_det", "affine_from_ellipse", "rotation_h", "apply_h"]


def conic_from_ellipse(center: ArrayLike, axes: ArrayLike, angle_deg: float) -> NDArray[np.float64]:
    """3x3 conic matrix of an ellipse given as ``cv2.fitEllipse`` returns it (full axis lengths)."""
    cx, cy = np.asarray(center, dtype=float)
    half = np.asarray(axes, dtype=float) / 2.0
    a, b = half[0], half[1]
    t = math.radians(angle_deg)
    c, s = math.cos(t), math.sin(t)
    Rm = np.array([[c, -s], [s, c]])
    Q = Rm @ np.diag([1 / a**2, 1 / b**2]) @ Rm.T
    x0 = np.array([cx, cy])
    C = np.zeros((3, 3))
    C[:2, :2] = Q
    C[:2, 2] = C[2, :2] = -Q @ x0
    C[2, 2] = x0 @ Q @ x0 - 1.0
    return C


def centre_from_concentric_conics(C_inner: NDArray[np.float64],
                                  C_outer: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Image of the common centre of two concentric circles from their image conics.

    ``inv(C1) C2 = H diag(1, 1, k) H^-1``; the eigenvector of the distinct eigenvalue k is
    ``H e3``, the projected centre.

    Returns
    -------
    ndarray, shape (2,), or None if the pair is degenerate.
    """
    try:
        M = np.linalg.solve(C_inner, C_outer)
        w, V = np.linalg.eig(M)
    except np.linalg.LinAlgError:
        return None
    w = np.real(w)
    d = [abs(w[i] - np.mean(np.delete(w, i))) for i in range(3)]
    k = int(np.argmax(d))
    v = np.real(V[:, k])
    if abs(v[2]) < 1e-12:
        return None
    return v[:2] / v[2]


def ellipse_from_conic(C: NDArray[np.float64]):
    Q = C[:2, :2]
    dvec = C[:2, 2]
    x0 = -np.linalg.solve(Q, dvec)
    k = x0 @ Q @ x0 - C[2, 2]
    return x0, Q / k


def sqrtm_inv(Q: NDArray[np.float64]) -> NDArray[np.float64]:
    w, V = np.linalg.eigh(Q)
    return V @ np.diag(1.0 / np.sqrt(w)) @ V.T


def homography_from_conic(C_outer: NDArray[np.float64], centre: NDArray[np.float64], radius: float):
    """Plane (units of R, y up, unknown rotation) -> image homography from the outer conic and centre."""
    ch = np.array([centre[0], centre[1], 1.0])
    line = C_outer @ ch  # vanishing line: polar of the centre
    line = line / (line @ ch)
    P = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], line])
    Pinv = np.linalg.inv(P)
    Ca = Pinv.T @ C_outer @ Pinv
    x0, Qn = ellipse_from_conic(Ca)
    # points p with |p| = radius land on (x - x0)^T Qn (x - x0) = 1 for x = x0 + L p,
    # L = Qn^(-1/2) F / radius; F = diag(1, -1) turns the plane's y-up into the image's y-down
    A = np.eye(3)
    A[:2, :2] = sqrtm_inv(Qn) @ np.diag([1.0, -1.0]) / radius
    A[:2, 2] = x0
    H = Pinv @ A
    # seen from the front, plane (y up) -> image (y down) reverses orientation: keep det J < 0
    if jacobian_det(H) > 0:
        H = H @ np.diag([1.0, -1.0, 1.0])
    return H


def jacobian_det(H: NDArray[np.float64]) -> float:
    """Determinant of the 2x2 Jacobian of the homography at the plane origin."""
    w = H[2, 2]
    J = (H[:2, :2] * w - np.outer(H[:2, 2], H[2, :2])) / w**2
    return float(np.linalg.det(J))


def affine_from_ellipse(center, axes, angle_deg, radius: float):
    t = math.radians(angle_deg)
    c, s = math.cos(t), math.sin(t)
    Rm = np.array([[c, -s], [s, c]])
    A = np.eye(3)
    A[:2, :2] = Rm @ np.diag([axes[0] / 2.0 / radius, axes[1] / 2.0 / radius]) @ np.diag([1.0, -1.0])
    A[:2, 2] = center
    return A


def rotation_h(beta: float) -> NDArray[np.float64]:
    c, s = math.cos(beta), math.sin(beta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def apply_h(H: NDArray[np.float64], x: NDArray[np.float64], y: NDArray[np.float64]):
    w = H[2, 0] * x + H[2, 1] * y + H[2, 2]
    return (H[0, 0] * x + H[0, 1] * y + H[0, 2]) / w, (H[1, 0] * x + H[1, 1] * y + H[1, 2]) / w
