"""A small extended Kalman filter core: predict with a Jacobian, Joseph-form update, Mahalanobis gate.

No I/O and no sensor knowledge: :mod:`indoorpose.filters.fusion` builds the robot's models on it.
With linear models it is the plain Kalman filter (the tests check this to 1e-12).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import chi2

__all__ = ["EKF", "UpdateResult", "gate_threshold"]


def gate_threshold(dof: int, probability: float = 0.997) -> float:
    """Chi-square quantile: a measurement whose squared Mahalanobis distance exceeds it is rejected."""
    return float(chi2.ppf(probability, dof))


@dataclass
class UpdateResult:
    """What one measurement update did.

    Attributes
    ----------
    accepted : bool
    nis : float
        Normalized innovation squared ``y^T S^-1 y`` (the squared Mahalanobis distance).
    threshold : float
        The gate (inf when gating is off).
    innovation : ndarray, shape (m,)
    """

    accepted: bool
    nis: float
    threshold: float
    innovation: NDArray[np.float64]


class EKF:
    """State ``x`` (n,) and covariance ``P`` (n, n).

    Parameters
    ----------
    x0 : ndarray, shape (n,)
    P0 : ndarray, shape (n, n)
        Symmetric positive definite.
    """

    def __init__(self, x0: NDArray, P0: NDArray) -> None:
        x0 = np.asarray(x0, float).copy()
        P0 = np.asarray(P0, float).copy()
        if x0.ndim != 1 or P0.shape != (len(x0), len(x0)):
            raise ValueError(f"x0 must be (n,) and P0 (n, n), got {x0.shape} and {P0.shape}")
        if not (np.all(np.isfinite(x0)) and np.all(np.isfinite(P0))):
            raise ValueError("x0 and P0 must be finite")
        self.x = x0
        self.P = 0.5 * (P0 + P0.T)

    def predict(self, f: Callable[[NDArray], NDArray] | None, F: NDArray, Q: NDArray) -> None:
        """``x <- f(x)`` (or ``F x`` when f is None), ``P <- F P F^T + Q``.

        Parameters
        ----------
        f : callable or None
            The (nonlinear) transition; None for the linear ``F x``.
        F : ndarray, shape (n, n)
            Its Jacobian at the current x.
        Q : ndarray, shape (n, n)
            Process noise over the step.
        """
        F = np.asarray(F, float)
        self.x = F @ self.x if f is None else np.asarray(f(self.x), float)
        # P = F P F^T + Q
        P = F @ self.P @ F.T + np.asarray(Q, float)
        self.P = 0.5 * (P + P.T)

    def update(self, z: ArrayLike, hx: ArrayLike, H: ArrayLike, R: ArrayLike, *, gate: float | None = None,
               residual: Callable[[NDArray, NDArray], NDArray] | None = None) -> UpdateResult:
        """Measurement update.

        Parameters
        ----------
        z : ndarray, shape (m,)
            The measurement.
        hx : ndarray, shape (m,)
            The predicted measurement h(x) at the current state.
        H : ndarray, shape (m, n)
            Jacobian of h at the current state.
        R : ndarray, shape (m, m)
            Measurement noise covariance.
        gate : float, optional
            Reject when the squared Mahalanobis distance exceeds this (see :func:`gate_threshold`).
        residual : callable, optional
            ``residual(z, hx)`` for quantities that wrap (angles); default ``z - hx``.

        Returns
        -------
        UpdateResult
        """
        z, hx = np.atleast_1d(np.asarray(z, float)), np.atleast_1d(np.asarray(hx, float))
        H, R = np.atleast_2d(np.asarray(H, float)), np.atleast_2d(np.asarray(R, float))
        y = residual(z, hx) if residual is not None else z - hx
        # S = H P H^T + R
        S = H @ self.P @ H.T + R
        S = 0.5 * (S + S.T)
        Sinv_y = np.linalg.solve(S, y)
        nis = float(y @ Sinv_y)
        thr = float("inf") if gate is None else float(gate)
        if not np.isfinite(nis) or nis > thr:
            return UpdateResult(False, nis, thr, y)
        # K = P H^T S^-1  (solve, not invert)
        K = np.linalg.solve(S, H @ self.P).T
        self.x = self.x + K @ y
        # Joseph form: P = (I - K H) P (I - K H)^T + K R K^T   (stays symmetric positive definite)
        I_KH = np.eye(len(self.x)) - K @ H
        P = I_KH @ self.P @ I_KH.T + K @ R @ K.T
        self.P = 0.5 * (P + P.T)
        return UpdateResult(True, nis, thr, y)
