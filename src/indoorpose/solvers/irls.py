"""The one Gauss-Newton / Tukey IRLS loop of every resection (seed 000 [CodingImages2020] eqs. 19-27).

The single-camera resection (:func:`indoorpose.solvers.resect`, in photogrammetric angles) and the joint rig
resection (:func:`indoorpose.solvers.rig_resection.resect_rig_normalized`, a rotation on its left perturbation)
differ only in their model: how the image residuals and their Jacobian follow from the parameters, and how a step
is applied. :func:`irls` takes both as callbacks and runs the same iterations for each, so that the robust scale,
the weights, the convergence test and the step halving are written once. ``_resection_core.irls`` is the same loop
compiled for the single-camera model with per-point weights (the tests check that both agree); it is written by
hand because a 40-point resection is dominated by NumPy's per-call overhead, and no library offers an IRLS with
Tukey's biweight over a user's model at that cost.

Each iteration (``params`` the current estimate, ``r`` (n, 2) the residuals observed - computed, pixels):

1. Tukey weights from the residuals (eq. 25, :func:`tukey_weights`), frozen after ``max_reweightings // 2``
   iterations (a point oscillating about the rejection threshold); unit weights without Tukey;
2. the step ``X = (A^T P A)^-1 A^T P L`` (eq. 19, :func:`weighted_step`);
3. converged when the weights have settled and the step is below the tolerances, or statistically negligible
   (the predicted cost decrease ``X^T N X`` below ``1e-6 sigma0^2``: Gauss-Newton creeps linearly on
   ill-conditioned, non-zero-residual problems);
4. otherwise the step is taken, halved until the weighted cost does not grow; when halving cannot make it
   decrease, the loop stops there (converged if the weights have settled to 1e-3).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = ["IRLSSettings", "IRLSOutcome", "irls", "tukey_weights", "weighted_step", "median", "sq_norms"]

WeightPer = Literal["point", "coordinate"]

#: the model callback: params -> (residuals observed - computed (n, 2), Jacobian of the computed values (n, 2, p),
#: anything the caller wants back at the solution, or None when the model is undefined there)
Model = Callable[[Any], tuple[NDArray[np.float64], NDArray[np.float64], Any]]
#: the retraction: (params, step (p,)) -> params moved by the step
Retract = Callable[[Any, NDArray[np.float64]], Any]


@dataclass(frozen=True)
class IRLSSettings:
    """Settings of :func:`irls` (built from a :class:`~indoorpose.solvers.ResectionConfig` by the resections).

    Attributes
    ----------
    tukey : bool
        Tukey biweight IRLS (eqs. 23-27), else unit weight Gauss-Newton (eq. 21).
    tukey_c : float
        c of eq. 26.
    weight_per : {"point", "coordinate"}
        One weight per point from its residual length, ``u^2 = |v|^2 / (c MAD)^2`` with ``MAD = sqrt(med |v|^2)``;
        or one per image coordinate, ``u = v / (c MAD)`` with ``MAD = med |v|`` over all 2n coordinates.
    min_scale_px : float
        Floor of ``c MAD``, pixels.
    tolerances : tuple of float, length p
        The step is small when ``|step_i| < tolerances[i]`` for every parameter.
    max_iterations : int
        Gauss-Newton iterations with unit weights.
    max_reweightings : int
        IRLS iterations with Tukey weights.
    printed : bool
        Seed 000's iterations as printed instead of steps 1-4 of the module docstring: the weights recomputed at
        every iteration (never frozen), every full step taken (no halving), converged when every correction is
        below its tolerance; a step to where the model is undefined ends the loop unconverged.
    """

    tukey: bool
    tukey_c: float
    weight_per: WeightPer
    min_scale_px: float
    tolerances: tuple[float, ...]
    max_iterations: int
    max_reweightings: int
    printed: bool = False

    @classmethod
    def from_config(cls, config: Any, tukey: bool, tolerances: tuple[float, ...]) -> "IRLSSettings":
        """The settings of a :class:`~indoorpose.solvers.ResectionConfig` (``tolerances`` in parameter order)."""
        return cls(tukey=tukey, tukey_c=float(config.tukey_c), weight_per=config.weight_per,
                   min_scale_px=float(config.min_scale_px), tolerances=tuple(float(t) for t in tolerances),
                   max_iterations=int(config.max_iterations), max_reweightings=int(config.max_reweightings),
                   printed=getattr(config, "iterations", "ours") == "printed")


@dataclass
class IRLSOutcome:
    """What :func:`irls` returns.

    Attributes
    ----------
    params : object
        The estimate (as the callbacks represent it).
    weights : ndarray, shape (n,) per point or (n, 2) per coordinate
    iterations : int
    converged : bool
    reason : str
        Why it did not converge ("" when it did).
    model : object
        The model callback's third output at ``params``.
    """

    params: Any
    weights: NDArray[np.float64]
    iterations: int
    converged: bool
    reason: str
    model: Any


def median(x: NDArray[np.float64]) -> float:
    """The median of ``x`` (1-D); the mean of the two middle values for an even count."""
    srt = np.sort(x)
    k = len(srt) // 2
    return float(srt[k]) if len(srt) % 2 else 0.5 * float(srt[k - 1] + srt[k])


def sq_norms(r: NDArray[np.float64]) -> NDArray[np.float64]:
    """Squared lengths (n,) of the residuals ``r`` (n, 2)."""
    return r[:, 0] * r[:, 0] + r[:, 1] * r[:, 1]


def tukey_weights(r: NDArray[np.float64], tukey_c: float, weight_per: WeightPer,
                  min_scale_px: float) -> NDArray[np.float64]:
    """Tukey biweights (seed 000 eqs. 25-27) of the residuals ``r`` (n, 2): (n,) per point, (n, 2) per coordinate.

    Per point: ``u^2 = |v_i|^2 / (c MAD)^2`` with ``MAD = sqrt(med_i |v_i|^2)``, the median residual
    length (for an even count, the root of the mean of the two middle squares).
    Per coordinate: ``u = v / (c MAD)`` with ``MAD = med |v|`` over all 2n coordinates.
    ``c MAD`` is floored at ``min_scale_px``.
    """
    if weight_per == "coordinate":
        a2 = r * r
        scale = max(tukey_c * median(np.abs(r).reshape(-1)), min_scale_px)
    else:
        a2 = sq_norms(r)
        scale = max(tukey_c * math.sqrt(median(a2)), min_scale_px)
    # eq. 25: w = (1 - u^2)^2 for |u| <= 1, else 0
    t = 1.0 - np.minimum(a2 * (1.0 / (scale * scale)), 1.0)
    return t * t


def weighted_step(J: NDArray[np.float64], r: NDArray[np.float64],
                  w: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Solve the normal equations ``A^T P A X = A^T P L`` (seed 000 eq. 19) for one step.

    Parameters
    ----------
    J : ndarray, shape (n, 2, p)
    r : ndarray, shape (n, 2)
    w : ndarray, shape (n, 2)
        The weight of each coordinate.

    Returns
    -------
    X : ndarray, shape (p,)
    N : ndarray, shape (p, p)
        ``A^T P A``.
    """
    p = J.shape[-1]
    A = J.reshape(-1, p)
    AtP = A.T * w.reshape(-1)
    N = AtP @ A
    b = AtP @ r.reshape(-1)
    ok, x = cv2.solve(N, b.reshape(p, 1), flags=cv2.DECOMP_CHOLESKY)
    if ok:
        return np.asarray(x, float).ravel(), N
    sw = np.sqrt(w.reshape(-1))
    return np.asarray(np.linalg.lstsq(A * sw[:, None], r.reshape(-1) * sw, rcond=None)[0], float), N


def _reweighted(r: NDArray[np.float64], s: IRLSSettings) -> tuple[NDArray[np.float64], str]:
    """Tukey weights of the residuals (n, 2) (eq. 25), and why they leave too few inliers ("" when they do not)."""
    w = tukey_weights(r, s.tukey_c, s.weight_per, s.min_scale_px)
    n_in = int(np.count_nonzero(w.reshape(len(r), -1).max(axis=1)))
    if n_in < 4 or (s.weight_per == "coordinate" and np.count_nonzero(w) < 6):
        return w, f"too few inliers: {n_in} points keep a non-zero Tukey weight"
    return w, ""


def irls(model: Model, retract: Retract, params0: Any, settings: IRLSSettings) -> IRLSOutcome:
    """Gauss-Newton (unit weight) or Tukey IRLS with step halving, on any model (steps in the module docstring).

    Parameters
    ----------
    model : callable
        ``model(params) -> (r, J, extra)``: residuals observed - computed (n, 2) pixels, the Jacobian of the
        computed values (n, 2, p), and what the caller wants back; ``r`` may hold non-finite values where the
        model is undefined (the step is then halved).
    retract : callable
        ``retract(params, step) -> params``.
    params0 : object
        The start.
    settings : IRLSSettings

    Returns
    -------
    IRLSOutcome
    """
    s = settings
    tukey = s.tukey
    tol = np.asarray(s.tolerances, float)
    r, J, extra = model(params0)
    n = len(r)
    params = params0
    per_coordinate = tukey and s.weight_per == "coordinate"
    w = np.ones((n, 2)) if per_coordinate else np.ones(n)
    w_prev = w
    limit = s.max_reweightings if tukey else s.max_iterations

    def weighted_cost(res, weights):
        return float(np.sum(weights * res * res)) if per_coordinate else float(weights @ sq_norms(res))

    if s.printed:
        return _irls_printed(model, retract, params0, s, (r, J, extra))
    for it in range(1, limit + 1):
        frozen = tukey and it > s.max_reweightings // 2
        if tukey and not frozen:
            w, few = _reweighted(r, s)
            if few:
                return IRLSOutcome(params, w, it, False, few, extra)
        w2 = w if per_coordinate else np.repeat(w[:, None], 2, axis=1)
        step, N = weighted_step(J, r, w2)
        # weights that still flip after half the allowed iterations are frozen (then plain GN)
        settled = (not tukey) or frozen or float(np.max(np.abs(w - w_prev))) < 1e-5
        cost = weighted_cost(r, w)
        dof = max(int(np.count_nonzero(w2)) - len(tol), 1)
        # converged when the step is tiny, or statistically negligible: the predicted cost
        # decrease X^T N X is below 1e-6 sigma0^2, i.e. the step is < 1e-3 standard deviations
        negligible = float(step @ N @ step) <= 1e-6 * cost / dof
        if (bool(np.all(np.abs(step) < tol)) or negligible) and settled:
            params = retract(params, step)
            return IRLSOutcome(params, w, it, True, "", model(params)[2])
        t_step = 1.0
        while True:
            trial = retract(params, t_step * step)
            r_t, J_t, extra_t = model(trial)
            cost_t = weighted_cost(r_t, w)
            if np.isfinite(cost_t) and cost_t <= cost * (1 + 1e-12) + 1e-300:
                break
            t_step *= 0.5
            if t_step < 1e-6:
                # the cost cannot decrease: at a minimum within precision if weights settled
                ok = settled or float(np.max(np.abs(w - w_prev))) < 1e-3
                return IRLSOutcome(params, w, it, ok, "" if ok else "step halving failed", extra)
        params, r, J, extra = trial, r_t, J_t, extra_t
        w_prev = w
    return IRLSOutcome(params, w, limit, False, f"no convergence after {limit} iterations", extra)


def _irls_printed(model: Model, retract: Retract, params: Any, s: IRLSSettings, first) -> IRLSOutcome:
    """Seed 000's iterations as printed (:class:`IRLSSettings`, ``printed``): weights (eq. 25) from the last
    residuals, the full step (eq. 19), until every correction is below its tolerance."""
    tol = np.asarray(s.tolerances, float)
    r, J, extra = first
    n = len(r)
    per_coordinate = s.tukey and s.weight_per == "coordinate"
    limit = s.max_reweightings if s.tukey else s.max_iterations
    w = np.ones((n, 2)) if per_coordinate else np.ones(n)
    for it in range(1, limit + 1):
        if s.tukey:
            w, few = _reweighted(r, s)
            if few:
                return IRLSOutcome(params, w, it, False, few, extra)
        w2 = w if per_coordinate else np.repeat(w[:, None], 2, axis=1)
        # X = (A^T P A)^-1 A^T P L (eq. 19), taken whole
        step, _ = weighted_step(J, r, w2)
        params = retract(params, step)
        r, J, extra = model(params)
        if not np.all(np.isfinite(r)):
            return IRLSOutcome(params, w, it, False, "diverged: a full step left the model undefined", extra)
        if bool(np.all(np.abs(step) < tol)):
            return IRLSOutcome(params, w, it, True, "", extra)
    return IRLSOutcome(params, w, limit, False, f"no convergence after {limit} iterations", extra)
