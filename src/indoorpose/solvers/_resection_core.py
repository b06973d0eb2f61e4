"""The Gauss-Newton / Tukey IRLS loop of :func:`indoorpose.solvers.resection.resect`, compiled.

A 40-point resection runs about eight IRLS iterations; written with NumPy each iteration is some
sixty array calls on (40, 2, 6) arrays, and the call overhead (1-3 us each) is most of the time.
This module runs the same iterations as :func:`indoorpose.solvers.irls.irls` on the collinearity model
(``resection._adjust``, the readable reference the tests check it against) in scalar loops compiled by Numba: the
collinearity model and Jacobian (seed 000 [CodingImages2020] eqs. 7-12, derived anew; see ``resection.py``), the
weights (eqs. 25-27), the normal equations (eq. 19) solved by Cholesky, and step halving.

Compiled on first use and cached on disk (``cache=True``): the first call in a fresh
environment takes a few seconds.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["irls", "spread", "normal_matrix"]

CONVERGED, TOO_FEW_INLIERS, HALVING_FAILED, NO_CONVERGENCE = 0, 1, 2, 3


@numba.njit(cache=True, fastmath=False)
def _model(params, P, fx, fy, xy, J, Zb):
    """Fill ``xy`` (n, 2), ``J`` (n, 2, 6) and the depths ``Zb`` (n,) at ``params``; False if a depth is zero."""
    phi, omega, kappa = params[3], params[4], params[5]
    cp, sp = math.cos(phi), math.sin(phi)
    co, so = math.cos(omega), math.sin(omega)
    ck, sk = math.cos(kappa), math.sin(kappa)
    # M (seed 000 eq. 6, c1 corrected) and its derivatives, as geometry.matrix_and_derivatives_pok
    M = np.empty((4, 3, 3))
    M[0, 0, 0] = cp * ck - sp * so * sk
    M[0, 0, 1] = -cp * sk - sp * so * ck
    M[0, 0, 2] = -sp * co
    M[0, 1, 0] = co * sk
    M[0, 1, 1] = co * ck
    M[0, 1, 2] = -so
    M[0, 2, 0] = sp * ck + cp * so * sk
    M[0, 2, 1] = -sp * sk + cp * so * ck
    M[0, 2, 2] = cp * co
    M[1, 0, 0] = -sp * ck - cp * so * sk
    M[1, 0, 1] = sp * sk - cp * so * ck
    M[1, 0, 2] = -cp * co
    M[1, 1, 0] = 0.0
    M[1, 1, 1] = 0.0
    M[1, 1, 2] = 0.0
    M[1, 2, 0] = cp * ck - sp * so * sk
    M[1, 2, 1] = -cp * sk - sp * so * ck
    M[1, 2, 2] = -sp * co
    M[2, 0, 0] = -sp * co * sk
    M[2, 0, 1] = -sp * co * ck
    M[2, 0, 2] = sp * so
    M[2, 1, 0] = -so * sk
    M[2, 1, 1] = -so * ck
    M[2, 1, 2] = -co
    M[2, 2, 0] = cp * co * sk
    M[2, 2, 1] = cp * co * ck
    M[2, 2, 2] = -cp * so
    M[3, 0, 0] = -cp * sk - sp * so * ck
    M[3, 0, 1] = -cp * ck + sp * so * sk
    M[3, 0, 2] = 0.0
    M[3, 1, 0] = co * ck
    M[3, 1, 1] = -co * sk
    M[3, 1, 2] = 0.0
    M[3, 2, 0] = -sp * sk + cp * so * ck
    M[3, 2, 1] = -sp * ck - cp * so * sk
    M[3, 2, 2] = 0.0
    q = np.empty((4, 3))
    for i in range(P.shape[0]):
        d0, d1, d2 = P[i, 0] - params[0], P[i, 1] - params[1], P[i, 2] - params[2]
        # q = M^T d (m = 0) and dq / d angle_k = dM_k^T d (m = k + 1)
        for m in range(4):
            for c in range(3):
                q[m, c] = d0 * M[m, 0, c] + d1 * M[m, 1, c] + d2 * M[m, 2, c]
        Zb[i] = q[0, 2]
        if q[0, 2] == 0.0:
            return False
        iz = 1.0 / q[0, 2]
        u0, u1 = q[0, 0] * iz, q[0, 1] * iz
        xy[i, 0] = -fx * u0
        xy[i, 1] = -fy * u1
        gx, gy = -fx * iz, -fy * iz
        # x = -fx Xbar/Zbar: dx = -fx / Zbar (dXbar - (Xbar/Zbar) dZbar); dq/dS = -M^T
        for j in range(3):
            J[i, 0, j] = gx * (u0 * M[0, j, 2] - M[0, j, 0])
            J[i, 1, j] = gy * (u1 * M[0, j, 2] - M[0, j, 1])
        for k in range(3):
            J[i, 0, 3 + k] = gx * (q[k + 1, 0] - u0 * q[k + 1, 2])
            J[i, 1, 3 + k] = gy * (q[k + 1, 1] - u1 * q[k + 1, 2])
    return True


@numba.njit(cache=True)
def _weighted_cost(obs, xy, w):
    c = 0.0
    for i in range(obs.shape[0]):
        a, b = obs[i, 0] - xy[i, 0], obs[i, 1] - xy[i, 1]
        c += w[i] * (a * a + b * b)
    return c


@numba.njit(cache=True)
def _median(x):
    s = np.sort(x)
    k = s.shape[0] // 2
    return s[k] if s.shape[0] % 2 else 0.5 * (s[k - 1] + s[k])


@numba.njit(cache=True)
def _solve_normal(J, r, w, N, step):
    """``N = A^T P A``, ``step = N^-1 A^T P L`` (seed 000 eqs. 19-20); Cholesky, else least squares."""
    n = J.shape[0]
    b = np.zeros(6)
    for a in range(6):
        for c in range(6):
            N[a, c] = 0.0
    for i in range(n):
        wi = w[i]
        if wi == 0.0:
            continue
        for rr in range(2):
            res = r[i, rr]
            for a in range(6):
                ja = wi * J[i, rr, a]
                b[a] += ja * res
                for c in range(a, 6):
                    N[a, c] += ja * J[i, rr, c]
    for a in range(6):
        for c in range(a):
            N[a, c] = N[c, a]
    L = np.zeros((6, 6))
    ok = True
    for a in range(6):
        s = N[a, a]
        for k in range(a):
            s -= L[a, k] * L[a, k]
        if not s > 0.0:
            ok = False
            break
        L[a, a] = math.sqrt(s)
        for c in range(a + 1, 6):
            t = N[c, a]
            for k in range(a):
                t -= L[c, k] * L[a, k]
            L[c, a] = t / L[a, a]
    if ok:
        y = np.empty(6)
        for a in range(6):
            t = b[a]
            for k in range(a):
                t -= L[a, k] * y[k]
            y[a] = t / L[a, a]
        for a in range(5, -1, -1):
            t = y[a]
            for k in range(a + 1, 6):
                t -= L[k, a] * step[k]
            step[a] = t / L[a, a]
        return
    sw = np.sqrt(np.repeat(w, 2))
    A = J.reshape(n * 2, 6) * sw.reshape(-1, 1)
    step[:] = np.linalg.lstsq(A, r.reshape(-1) * sw)[0]


@numba.njit(cache=True)
def _point_weights(rn2, tukey_c, min_scale_px, w):
    """Tukey weights per point into ``w`` from the squared residual lengths ``rn2`` (eqs. 25-27); returns how many
    keep a non-zero weight."""
    scale = max(tukey_c * math.sqrt(_median(rn2)), min_scale_px)
    inv = 1.0 / (scale * scale)
    n_in = 0
    for i in range(rn2.shape[0]):
        # eq. 25 with u^2 = |v|^2 / (c MAD)^2
        t = 1.0 - min(rn2[i] * inv, 1.0)
        w[i] = t * t
        n_in += w[i] != 0.0
    return n_in


@numba.njit(cache=True)
def _predicted_decrease(step, N):
    """``X^T N X``: the cost decrease the Gauss-Newton step ``X`` predicts."""
    pred = 0.0
    for a in range(6):
        for c in range(6):
            pred += step[a] * N[a, c] * step[c]
    return pred


@numba.njit(cache=True)
def irls(params0, P, obs, fx, fy, tukey, tukey_c, min_scale_px, tol_position_m, tol_angle_rad,
         max_iterations, max_reweightings):
    """Run ``resection._adjust`` (per-point weights); returns ``(params, weights, iterations, status, xy, J, Zb)``.

    ``status`` is ``CONVERGED``, ``TOO_FEW_INLIERS``, ``HALVING_FAILED`` or ``NO_CONVERGENCE``;
    ``xy`` (n, 2), ``J`` (n, 2, 6) and the depths ``Zb`` (n,) are the model at the returned ``params``.
    """
    n = P.shape[0]
    params = params0.copy()
    w = np.ones(n)
    w_prev = w.copy()
    xy = np.empty((n, 2))
    J = np.empty((n, 2, 6))
    xy_t = np.empty((n, 2))
    J_t = np.empty((n, 2, 6))
    Zb = np.empty(n)
    Zb_t = np.empty(n)
    N = np.empty((6, 6))
    step = np.zeros(6)
    r = np.empty((n, 2))
    rn2 = np.empty(n)
    _model(params, P, fx, fy, xy, J, Zb)
    limit = max_reweightings if tukey else max_iterations
    for it in range(1, limit + 1):
        for i in range(n):
            r[i, 0] = obs[i, 0] - xy[i, 0]
            r[i, 1] = obs[i, 1] - xy[i, 1]
            rn2[i] = r[i, 0] * r[i, 0] + r[i, 1] * r[i, 1]
        frozen = tukey and it > max_reweightings // 2
        if tukey and not frozen and _point_weights(rn2, tukey_c, min_scale_px, w) < 4:
            return params, w, it, TOO_FEW_INLIERS, xy, J, Zb
        _solve_normal(J, r, w, N, step)
        change = 0.0
        for i in range(n):
            change = max(change, abs(w[i] - w_prev[i]))
        settled = (not tukey) or frozen or change < 1e-5
        cost = 0.0
        n_pos = 0
        for i in range(n):
            cost += w[i] * rn2[i]
            n_pos += w[i] != 0.0
        dof = max(2 * n_pos - 6, 1)
        pred = _predicted_decrease(step, N)
        small = (max(abs(step[0]), abs(step[1]), abs(step[2])) < tol_position_m
                 and max(abs(step[3]), abs(step[4]), abs(step[5])) < tol_angle_rad)
        if (small or pred <= 1e-6 * cost / dof) and settled:
            params = params + step
            _model(params, P, fx, fy, xy, J, Zb)
            return params, w, it, CONVERGED, xy, J, Zb
        t_step = 1.0
        while True:
            trial = params + t_step * step
            finite = _model(trial, P, fx, fy, xy_t, J_t, Zb_t)
            cost_t = _weighted_cost(obs, xy_t, w) if finite else np.inf
            if np.isfinite(cost_t) and cost_t <= cost * (1 + 1e-12) + 1e-300:
                break
            t_step *= 0.5
            if t_step < 1e-6:
                if settled or change < 1e-3:
                    return params, w, it, CONVERGED, xy, J, Zb
                return params, w, it, HALVING_FAILED, xy, J, Zb
        params = trial
        xy, xy_t = xy_t, xy
        J, J_t = J_t, J
        Zb, Zb_t = Zb_t, Zb
        w_prev[:] = w
    return params, w, limit, NO_CONVERGENCE, xy, J, Zb


@numba.njit(cache=True)
def normal_matrix(J, w):
    """``A^T P A`` (6, 6) for the Jacobian ``J`` (n, 2, 6) and per-point weights ``w`` (n,)."""
    N = np.zeros((6, 6))
    for i in range(J.shape[0]):
        wi = w[i]
        if wi == 0.0:
            continue
        for rr in range(2):
            for a in range(6):
                ja = wi * J[i, rr, a]
                for c in range(a, 6):
                    N[a, c] += ja * J[i, rr, c]
    for a in range(6):
        for c in range(a):
            N[a, c] = N[c, a]
    return N


@numba.njit(cache=True)
def spread(points):
    """Singular values (descending) of the centred points (n, k): roots of their scatter's eigenvalues."""
    n, k = points.shape
    mean = np.zeros(k)
    for i in range(n):
        for a in range(k):
            mean[a] += points[i, a]
    mean /= n
    S = np.zeros((k, k))
    for i in range(n):
        for a in range(k):
            da = points[i, a] - mean[a]
            for c in range(a, k):
                S[a, c] += da * (points[i, c] - mean[c])
    for a in range(k):
        for c in range(a):
            S[a, c] = S[c, a]
    ev = np.linalg.eigvalsh(S)[::-1]
    return np.sqrt(np.maximum(ev, 0.0))
