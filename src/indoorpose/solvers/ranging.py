"""Position from ranges to known anchors: SRLS (exact global solution) and classical MDS.

Seed 002 section 6.3 localizes the camera from its distances to AprilTags with classical
multidimensional scaling (c-MDS, its refs. 17-18) and squared-range least squares (SRLS,
Beck, Stoica and Li 2008, its ref. 19). Both live here as pure NumPy/SciPy functions; the
same :func:`srls` serves UWB anchors.

SRLS minimizes ``sum_i w_i (|s - x_i|^2 - r_i^2)^2``. With ``y = (s, |s|^2)`` it becomes
``min |A y - b|^2 s.t. y^T D y + 2 f^T y = 0``, ``A_i = (-2 x_i^T, 1)``, ``b_i = r_i^2 - |x_i|^2``,
``D = diag(I_d, 0)``, ``f = (0, -1/2)``; the global minimizer is ``y(lambda) = (A^T A +
lambda D)^-1 (A^T b - lambda f)`` at the unique root of ``phi(lambda) = y^T D y + 2 f^T y`` on
the interval where ``A^T A + lambda D`` is positive definite (``phi`` is strictly decreasing
there). We diagonalize the pencil once (``V^T A^T A V = I``, ``V^T D V = diag(mu)``), so that
``phi`` is a sum of ``d + 1`` scalar terms and the root is bracketed and found by Brent's method.
Degenerate anchor sets are solved exactly too: when the anchors span only ``k < d``
dimensions (coplanar in 3D, collinear in 2D) the cost depends on the offset ``h`` from their
span only through ``|h|^2``, the problem in ``(p, |p|^2 + |h|^2)`` is convex, and the two mirror
positions ``+-h`` are both returned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from indoorpose.solvers.result import Result

__all__ = [
    "RangingFix", "srls", "srls_cost", "classical_mds", "smacof", "mds_locate", "range_weights", "procrustes",
]

_RANK_TOL = 1e-7
_NEAR_FLAT = 1e-3
_EPS4 = 4 * float(np.finfo(float).eps)


@dataclass(kw_only=True)
class RangingFix(Result):
    """A position from ranges (status, reason and warnings as every :class:`Result`).

    Behaves as its position array: ``np.asarray(fix)`` is ``fix.position``.

    Attributes
    ----------
    method : {"srls", "mds"}
    position : ndarray, shape (d,)
        The estimate (the first of ``candidates``), anchor-frame units (metres); NaN when failed.
    candidates : ndarray, shape (m, d)
        All positions that minimize the cost equally (m = 2 for the mirror ambiguity of
        coplanar/collinear anchors, else 1).
    ambiguous : bool
        True when ``candidates`` holds more than one position; the caller must choose (e.g. the
        side of the wall the camera looks from) or report both.
    cost : float
        The SRLS cost ``sum w (|s - x|^2 - r^2)^2`` at ``position`` (m^4).
    range_residuals_m : ndarray, shape (n,)
        ``|s - x_i| - r_i``.
    covariance : ndarray, shape (d, d)
        From the range residuals at the solution (see :func:`_position_covariance`; NaN without
        redundancy). Computed when first read.
    multiplier : float
        The Lagrange multiplier lambda (SRLS), NaN otherwise.
    """

    method: str = "srls"
    position: NDArray[np.float64] = field(default_factory=lambda: np.full(3, np.nan))
    candidates: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    ambiguous: bool = False
    cost: float = float("nan")
    range_residuals_m: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    _covariance: NDArray[np.float64] | None = field(default=None, repr=False)
    multiplier: float = float("nan")
    _covariance_inputs: tuple | None = field(default=None, repr=False)

    @property
    def covariance(self) -> NDArray[np.float64]:
        """Position covariance, shape (d, d), m^2 (NaN when not available)."""
        if self._covariance is None:
            if self._covariance_inputs is not None:
                self._covariance = _position_covariance(*self._covariance_inputs)
            else:
                self._covariance = np.full((len(self.position),) * 2, np.nan)
        return self._covariance

    @property
    def position_covariance(self) -> NDArray[np.float64]:
        """The position covariance, shape (d, d), m^2: the whole covariance (a fix has no orientation)."""
        return self.covariance

    def __array__(self, dtype=None, copy=None):
        return np.asarray(self.position, dtype=dtype)


def _validate(anchors: ArrayLike, ranges: ArrayLike, weights: ArrayLike | None, min_anchors_extra: int = 1):
    X = np.asarray(anchors, dtype=float)
    if X.ndim != 2 or X.shape[1] not in (2, 3):
        raise ValueError(f"anchors must have shape (n, 2) or (n, 3), got {X.shape}")
    n, d = X.shape
    if not np.isfinite(X).all():
        raise ValueError("anchors must be finite")
    r = np.asarray(ranges, dtype=float)
    if r.shape != (n,):
        raise ValueError(f"ranges must have shape ({n},) to match anchors, got {r.shape}")
    if not np.isfinite(r).all():
        bad = np.flatnonzero(~np.isfinite(r))
        raise ValueError(f"ranges must be finite (index {bad[0]} is {r[bad[0]]})")
    if r.min() < 0:
        bad = np.flatnonzero(r < 0)
        raise ValueError(f"ranges must be non-negative (index {bad[0]} is {r[bad[0]]})")
    if n < d + min_anchors_extra:
        raise ValueError(
            f"anchors: {n} given, at least {d + min_anchors_extra} needed in {d}D "
            f"({d + 2} for a redundant answer)"
        )
    if weights is None:
        w = np.ones(n)
    else:
        w = np.asarray(weights, dtype=float)
        if w.shape != (n,):
            raise ValueError(f"weights must have shape ({n},) to match anchors, got {w.shape}")
        if not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ValueError("weights must be finite and non-negative")
        if np.count_nonzero(w > 0) < d + 1:
            raise ValueError(f"weights: fewer than {d + 1} anchors have a positive weight")
    return X, r, w


def srls_cost(position: ArrayLike, anchors: ArrayLike, ranges: ArrayLike, weights: ArrayLike | None = None) -> float:
    """The SRLS cost ``sum_i w_i (|s - x_i|^2 - r_i^2)^2`` (seed 002 section 6.3).

    Parameters
    ----------
    position : array_like, shape (d,) or (m, d)
    anchors : array_like, shape (n, d)
    ranges : array_like, shape (n,)
    weights : array_like, shape (n,), optional

    Returns
    -------
    float or ndarray, shape (m,)
    """
    X = np.asarray(anchors, float)
    r = np.asarray(ranges, float)
    w = np.ones(len(X)) if weights is None else np.asarray(weights, float)
    s = np.asarray(position, float)
    e = np.sum((s[..., None, :] - X) ** 2, axis=-1) - r**2
    return np.sum(w * e**2, axis=-1)


def range_weights(ranges: ArrayLike, range_sigma_m: ArrayLike) -> NDArray[np.float64]:
    """SRLS weights for ranges with standard deviation ``range_sigma_m``.

    ``var(r^2) ~ 4 r^2 sigma^2``, so ``w_i = 1 / (4 r_i^2 sigma_i^2)`` (normalized to mean 1).

    Parameters
    ----------
    ranges : array_like, shape (n,)
    range_sigma_m : float or array_like, shape (n,)

    Returns
    -------
    ndarray, shape (n,)
    """
    r = np.asarray(ranges, float)
    s = np.broadcast_to(np.asarray(range_sigma_m, float), r.shape)
    if np.any(~np.isfinite(s)) or np.any(s <= 0):
        raise ValueError("range_sigma_m must be positive and finite")
    w = 1.0 / (4.0 * np.maximum(r, 1e-12 * max(float(r.max(initial=0.0)), 1.0)) ** 2 * s**2)
    return w / w.mean()


def _polish(s: NDArray[np.float64], X, r, w, iters: int = 8) -> NDArray[np.float64]:
    """Newton steps on the quartic cost, accepted only when they lower it."""
    d = X.shape[1]
    r2 = r * r
    gscale = 4.0 * float(w @ (r2 + 1.0)) * (1.0 + float(np.abs(s).max()))
    c = None
    for _ in range(iters):
        u = s - X
        e = np.einsum("ij,ij->i", u, u) - r2
        we = w * e
        g = 4.0 * we @ u
        if float(np.abs(g).max()) <= 1e-13 * gscale:
            break  # stationary to rounding
        if c is None:
            c = float(we @ e)
        H = 4.0 * (float(we.sum()) * np.eye(d) + 2.0 * (u * w[:, None]).T @ u)
        evals, evecs = np.linalg.eigh(H)
        # Newton on the positive-definite part (a gradient step along negative curvature)
        floor = max(float(evals.max()), 1e-300) * 1e-12
        step = evecs @ ((evecs.T @ g) / np.maximum(np.abs(evals), floor))
        t, ct = s - step, np.inf
        for _ in range(30):  # backtracking
            ct = float(srls_cost(t, X, r, w))
            if ct < c:
                break
            step *= 0.5
            t = s - step
        if not ct < c:
            break
        done = np.linalg.norm(step) <= 1e-15 * (1.0 + np.linalg.norm(s))
        s, c = t, ct
        if done:
            break
    return s


def _residuals_cost(s, X, r, w) -> tuple[NDArray[np.float64], float]:
    """Range residuals ``|s - x_i| - r_i`` and the SRLS cost at ``s``."""
    u = s - X
    dist2 = np.einsum("ij,ij->i", u, u)
    e = dist2 - r * r
    return np.sqrt(dist2) - r, float((w * e) @ e)


def _position_covariance(s, X, r, w, weighted: bool) -> NDArray[np.float64]:
    """The position covariance of an SRLS/MDS fix at ``s``.

    Linearized, ``|s - x_i|^2 - r_i^2 ~ 2 d_i (J_i ds - eps_i)``, so SRLS weights the range errors
    by ``v_i = w_i d_i^2``. The range variances are modelled as ``sigma0^2 m_i`` with ``m_i = 1``
    (unit weights: equal range precision) or ``m_i = 1 / v_i`` (weights given: they are read as
    inverse variances, see :func:`range_weights`); the covariance is the sandwich
    ``sigma0^2 N^-1 (J^T V M V J) N^-1`` with ``N = J^T V J`` (``sigma0^2 N^-1`` when weighted).
    """
    u = s - X
    dist2 = np.einsum("ij,ij->i", u, u)
    res = np.sqrt(dist2) - r
    n, d = X.shape
    if n <= d or not dist2.min() > 1e-24:
        return np.full((d, d), np.nan)
    v = w * dist2
    v *= n / float(v.sum())
    N = (u * (v / dist2)[:, None]).T @ u  # sum v_i J_i J_i^T with J_i = u_i / d_i
    # singular when the anchors and the sensor are (nearly) in one line/plane seen from s
    if not abs(np.linalg.det(N)) > 1e-12 * float(np.trace(N)) ** d:
        return np.full((d, d), np.nan)
    Ninv = np.linalg.inv(N)
    if weighted:
        return float(v @ (res * res)) / (n - d) * Ninv
    B = (u * (v * v / dist2)[:, None]).T @ u  # sum v_i^2 J_i J_i^T
    return float(res @ res) / (n - d) * (Ninv @ B @ Ninv)


def _secular_solve(P: NDArray[np.float64], r: NDArray[np.float64], w: NDArray[np.float64], scatter=None):
    """Global minimizer of ``sum w (|s - p_i|^2 - r_i^2)^2`` for anchors spanning their space.

    ``P`` (n, k) must be centred on the weighted centroid (``w @ P = 0``). Then ``A^T W A`` for
    ``A_i = (-2 p_i^T, 1)`` is block diagonal, ``diag(4 C, sum w)`` with the scatter
    ``C = P^T W P = E diag(l) E^T``, and ``V = diag(E l^(-1/2) / 2, (sum w)^(-1/2))`` satisfies
    ``V^T A^T W A V = I`` and ``V^T D V = diag(mu)``, ``mu = (1 / (4 l), 0)``: the pencil is
    diagonal without a second decomposition.

    ``scatter``: ``(l, E)`` if already computed. Returns a list of minimizers (one, or two
    equal-cost ones in the hard case) and lambda.
    """
    wsum = float(w.sum())
    lam_c, E = scatter if scatter is not None else np.linalg.eigh((P * w[:, None]).T @ P)
    wb = w * (r * r - np.einsum("ij,ij->i", P, P))
    sq = np.sqrt(lam_c)
    # alpha = V^T A^T W b, beta = V^T f with f = (0, ..., 0, -1/2)
    a_s = -(E.T @ (P.T @ wb)) / sq
    a_q = float(wb.sum()) / np.sqrt(wsum)
    b_q = -0.5 / np.sqrt(wsum)
    mu_s = 0.25 / lam_c
    mmax = float(mu_s.max())
    ms, as_ = mu_s.tolist(), a_s.tolist()

    def position(lam: float, c_s=None) -> NDArray[np.float64]:
        # y = V c: s = E l^(-1/2) c_s / 2 with c_s = alpha_s / (1 + lambda mu_s)
        if c_s is None:
            c_s = a_s / (1.0 + lam * mu_s)
        return E @ (c_s / (2.0 * sq))

    def phi(lam: float) -> tuple[float, float]:
        # phi = y^T D y + 2 f^T y = sum mu c^2 + 2 beta c;  phi' = -2 sum (beta + mu alpha)^2 / (1 + lambda mu)^3
        # strictly decreasing and convex on (-1/mu_max, inf)
        c_q = a_q - lam * b_q
        p = 2.0 * b_q * c_q
        dp = -2.0 * b_q * b_q
        for m, a in zip(ms, as_):
            den = 1.0 + lam * m
            c = a / den
            p += m * c * c
            g = m * a
            dp -= 2.0 * g * g / (den * den * den)
        return p, dp

    lo_edge = -1.0 / mmax
    x, (p, dp) = 0.0, phi(0.0)
    lo = 0.0 if p > 0 else None
    hi = 0.0 if p < 0 else None
    if p < 0 and dp < 0:
        # one Newton step from the right overshoots to the left of the root (convexity): a
        # good left start if it stays inside the interval
        xn = -p / dp
        if xn > lo_edge:
            pn, dn = phi(xn)
            if pn > 0:
                lo, x, p, dp = xn, xn, pn, dn
    if lo is None and p < 0:
        for j in range(1, 17):
            lam = lo_edge * (1.0 - 10.0**-j)
            pj, dj = phi(lam)
            if pj > 0:
                lo, x, p, dp = lam, lam, pj, dj
                break
    if lo is not None or p == 0.0:
        # Newton from the left of the root: by convexity each step stays left of it (monotone,
        # quadratic convergence); bisection against the right bracket guards against rounding
        for _ in range(300):
            if p == 0.0 or not dp < 0:
                break
            xn = x - p / dp
            if hi is not None and not xn < hi:
                xn = 0.5 * (x + hi)
            if abs(xn - x) <= _EPS4 * (1.0 + abs(x)):
                x = xn
                break
            pn, dn = phi(xn)
            if pn > 0:
                x, p, dp = xn, pn, dn
            elif pn < 0:
                hi = xn
            else:
                x = xn
                break
        if 1.0 + x * mmax < 1e-6:
            # next to the pole: a near hard case (e.g. anchors symmetric about a plane), where the
            # component along the mu_max eigenvector is fixed by rounding only; offer its mirror
            c_s = a_s / (1.0 + x * mu_s)
            jm = int(np.argmax(mu_s))
            c_m = c_s.copy()
            c_m[jm] = -c_m[jm]
            return [position(x, c_s), position(x, c_m)], x
        return [position(x)], x
    # hard case (no root left of the pole): lambda* = -1/mu_max; alpha vanishes along the
    # eigenvectors of mu_max, whose components are free on a sphere of equal cost
    lam = lo_edge
    J = np.isclose(mu_s, mmax, rtol=1e-9)
    c_s = np.where(J, 0.0, a_s / np.where(J, 1.0, 1.0 + lam * mu_s))
    c_q = a_q - lam * b_q
    rho = float(np.sum(mu_s * c_s**2) + 2.0 * b_q * c_q)
    # mu_max |t|^2 + rho = 0 (alpha_J = 0): |t| = sqrt(-rho / mu_max)
    rad = np.sqrt(max(-rho / mmax, 0.0))
    out = []
    for sgn in (1.0, -1.0):
        cc = c_s.copy()
        cc[np.flatnonzero(J)[0]] = sgn * rad
        out.append(position(lam, cc))
    return out, lam


def srls(
    anchors: ArrayLike,
    ranges: ArrayLike,
    weights: ArrayLike | None = None,
) -> RangingFix:
    """Squared-range least squares: the global minimizer of ``sum_i w_i (|s - x_i|^2 - r_i^2)^2``.

    The exact method of Beck, Stoica and Li (2008) as seed 002 section 6.3 sets it out; see the
    module docstring.

    Parameters
    ----------
    anchors : array_like, shape (n, d), d = 2 or 3
        Anchor (tag, UWB beacon) positions, metres.
    ranges : array_like, shape (n,)
        Measured distances from the sensor to each anchor, metres (>= 0).
    weights : array_like, shape (n,), optional
        Weights of the squared-range residuals (see :func:`range_weights` to make them from
        range standard deviations).

    Returns
    -------
    RangingFix
        ``ambiguous`` with two ``candidates`` when the anchors are coplanar (3D) or collinear (2D);
        ``status == "failed"`` when the anchors cannot fix a position even up to a mirror
        (all coincident, or collinear in 3D).

    Raises
    ------
    ValueError
        Fewer than d + 1 anchors, non-finite or negative ranges, mismatched lengths.
    """
    X, r, w = _validate(anchors, ranges, weights)
    n, d = X.shape
    warnings: list[str] = []
    if n == d + 1:
        warnings.append(f"only {n} anchors in {d}D: no redundancy, a range error cannot be detected")
    from indoorpose.solvers._ranging_core import srls_regular

    # writable C-ordered arrays: one compiled signature whatever views the caller passed
    X, r, w = (np.require(a, float, ("C", "W", "A")) for a in (X, r, w))
    ok, pos, multiplier, cost, res = srls_regular(X, r, w, _RANK_TOL, _NEAR_FLAT)
    if ok:  # the compiled regular case; everything else below
        return RangingFix(status="ok", method="srls", position=pos, candidates=pos[None], ambiguous=False, cost=cost,
                          range_residuals_m=res, multiplier=multiplier, warnings=warnings,
                          _covariance_inputs=(pos, X, r, w, weights is not None))
    return _srls_general(X, r, w, warnings, weights is not None)


def _srls_general(X, r, w, warnings: list[str], weighted: bool) -> RangingFix:
    """:func:`srls` in every case (the reference of :mod:`indoorpose.solvers._ranging_core`)."""
    n, d = X.shape
    # normalize: centre on the weighted centroid, unit spread (the cost is translation invariant)
    wsum = float(w.sum())
    c0 = (w @ X) / wsum
    Xc = X - c0
    scale = float(np.sqrt((w @ np.einsum("ij,ij->i", Xc, Xc)) / wsum)) or 1.0
    Xs, rs = Xc * (1.0 / scale), r * (1.0 / scale)
    # the anchors' weighted scatter: its rank is their affine dimension
    ev, evec = np.linalg.eigh((Xs * w[:, None]).T @ Xs)
    sv = [math.sqrt(max(v, 0.0)) for v in reversed(ev.tolist())]  # descending "singular values"
    k = sum(v > _RANK_TOL * max(sv[0], 1e-300) for v in sv)
    multiplier = float("nan")
    if k < d or sv[-1] < _NEAR_FLAT * sv[0]:
        Vt = evec[:, ::-1].T
    if k == d:
        cands, multiplier = _srls_full_rank(Xs, rs, w, (ev, evec), Vt if sv[-1] < _NEAR_FLAT * sv[0] else None,
                                            warnings, float(sv[-1] / np.sqrt(wsum) * scale))
    elif k == d - 1 and k >= 1:
        cands = _srls_degenerate(Xs, rs, w, Vt[:k].T, Vt[k:].T)
    else:
        what = "coincide" if k == 0 else "are collinear in 3D (the position is free on a circle about their line)"
        return RangingFix(status="failed", reason=f"degenerate geometry: the anchors {what}", method="srls",
                          position=np.full(d, np.nan), candidates=np.zeros((0, d)), warnings=warnings)
    keep = _equal_cost_candidates(cands, Xs, rs, w)
    pos = keep[0] * scale + c0
    allc = pos[None] if len(keep) == 1 else np.array([s * scale + c0 for s in keep])
    ambiguous = len(keep) > 1
    if ambiguous:
        shape = ("coplanar" if d == 3 else "collinear") if k < d else "placed symmetrically about a " + (
            "plane" if d == 3 else "line")
        warnings.append(
            f"mirror ambiguity: the anchors are {shape}; two positions "
            f"{np.linalg.norm(allc[0] - allc[1]):.3f} m apart fit equally"
        )
    res, cost = _residuals_cost(pos, X, r, w)
    return RangingFix(status="ok", method="srls", position=pos, candidates=allc, ambiguous=ambiguous, cost=cost,
                      range_residuals_m=res,
                          multiplier=multiplier / scale**2 if np.isfinite(multiplier) else multiplier,
                      warnings=warnings, _covariance_inputs=(pos, X, r, w, weighted))


def _srls_full_rank(Xs, rs, w, eig, Vt, warnings: list[str], thickness_m: float):
    """SRLS candidates for anchors spanning their space (normalized): the secular solution, polished by Newton where
    the pencil is ill-conditioned or a near hard case offers two; with nearly flat anchors (``Vt`` given: the
    scatter's axes, flattest last) also the two mirror solutions of the flattened problem, and a warning.
    Returns ``(candidates, multiplier)``."""
    d = Xs.shape[1]
    ys, multiplier = _secular_solve(Xs, rs, w, eig)
    # the secular solution is exact; Newton polishing only where the pencil is ill-conditioned
    # (nearly flat anchors) or a near hard case offers two candidates
    cands = ys if len(ys) == 1 and Vt is None else [_polish(y, Xs, rs, w, iters=50) for y in ys]
    if Vt is not None:
        # nearly coplanar/collinear: the pencil is ill-conditioned, so also start from the two
        # mirror solutions of the flattened problem and keep whichever the true cost prefers
        Bk, Nk = Vt[: d - 1].T, Vt[d - 1:].T
        flat = Xs @ Bk @ Bk.T
        for s0 in _srls_degenerate(flat, rs, w, Bk, Nk):
            cands.append(_polish(s0, Xs, rs, w, iters=50))
        warnings.append(
            f"anchors nearly {'coplanar' if d == 3 else 'collinear'} (RMS {thickness_m:.3g} m off their "
            f"{'plane' if d == 3 else 'line'}): the offset from it is weakly determined"
        )
    return cands, multiplier


def _equal_cost_candidates(cands: list, Xs, rs, w) -> list:
    """The candidates of (numerically) equal lowest cost, distinct ones only, best first."""
    if len(cands) <= 1:
        return cands
    costs = np.array([srls_cost(s, Xs, rs, w) for s in cands])
    order = np.argsort(costs)
    cands = [cands[i] for i in order]
    costs = costs[order]
    keep = [cands[0]]
    for s, cst in zip(cands[1:], costs[1:]):
        if cst <= costs[0] * (1 + 1e-9) + 1e-15 and np.linalg.norm(s - keep[0]) > 1e-9:
            keep.append(s)
    return keep


def _srls_degenerate(Xs, rs, w, B, N) -> list[NDArray[np.float64]]:
    """SRLS for anchors spanning a hyperplane through the origin (columns of B; normal N).

    With s = B p + N h: |s - x_i|^2 = |p - p_i|^2 + h^2, so in (p, q = |p|^2 + h^2) the cost is a
    convex quadratic on the convex set q >= |p|^2.
    """
    k = B.shape[1]
    P = Xs @ B
    sw = np.sqrt(w)
    A = np.column_stack([-2.0 * P, np.ones(len(P))]) * sw[:, None]
    b = (rs**2 - np.sum(P**2, axis=1)) * sw
    y, *_ = np.linalg.lstsq(A, b, rcond=None)
    p, q = y[:k], y[k]
    h2 = q - p @ p
    if h2 > 0:
        h = np.sqrt(h2)
        return [B @ p + N[:, 0] * h, B @ p - N[:, 0] * h]
    # the constraint is active: h = 0 and the k-dimensional equality-constrained SRLS
    ys, _ = _secular_solve(P, rs, w)
    return [B @ _polish(yy, P, rs, w) for yy in ys]


def classical_mds(D_squared: ArrayLike, dim: int) -> NDArray[np.float64]:
    """Classical multidimensional scaling of a Euclidean distance matrix (seed 002 section 6.3).

    ``L = I - 1 1^T / n``; the eigendecomposition of ``G = -1/2 L D L`` gives
    ``X = U_dim Sigma_dim^(1/2)`` (negative eigenvalues of a noisy ``D`` clipped to 0).

    Parameters
    ----------
    D_squared : array_like, shape (n, n)
        Squared distances ``d_ij = |x_i - x_j|^2`` (symmetric, zero diagonal, non-negative).
    dim : int
        Embedding dimension, 1 <= dim < n.

    Returns
    -------
    X : ndarray, shape (n, dim)
        Centred configuration, defined up to an orthogonal transform (rotation and reflection).
    """
    D = np.asarray(D_squared, dtype=float)
    if D.ndim != 2 or D.shape[0] != D.shape[1]:
        raise ValueError(f"D_squared must be a square matrix, got shape {D.shape}")
    n = D.shape[0]
    if not isinstance(dim, (int, np.integer)) or not 1 <= dim < n:
        raise ValueError(f"dim must be an integer in [1, {n - 1}], got {dim!r}")
    if not np.all(np.isfinite(D)):
        raise ValueError("D_squared must be finite")
    scale = max(float(np.max(np.abs(D))), 1e-300)
    if np.any(D < -1e-12 * scale):
        raise ValueError("D_squared must be non-negative (squared distances)")
    if np.max(np.abs(D - D.T)) > 1e-9 * scale:
        raise ValueError("D_squared must be symmetric")
    if np.max(np.abs(np.diag(D))) > 1e-9 * scale:
        raise ValueError("D_squared must have a zero diagonal")
    L = np.eye(n) - np.full((n, n), 1.0 / n)
    # G = -1/2 L D L: the Gram matrix of the centred points
    G = -0.5 * L @ D @ L
    G = 0.5 * (G + G.T)
    evals, evecs = np.linalg.eigh(G)
    idx = np.argsort(evals)[::-1][:dim]
    return evecs[:, idx] * np.sqrt(np.clip(evals[idx], 0.0, None))


def smacof(distances: ArrayLike, init: ArrayLike, weights: ArrayLike | None = None, *, max_iter: int = 500,
           tol: float = 1e-10) -> tuple[NDArray[np.float64], float]:
    """Metric MDS by stress majorization (SMACOF, de Leeuw 1977), from a start configuration.

    Minimises the raw stress ``sigma(X) = sum_{i<j} w_ij (d_ij(X) - delta_ij)^2`` by the Guttman
    transform ``X <- V^+ B(X) X``, with ``V = sum_{i<j} w_ij (e_i - e_j)(e_i - e_j)^T`` and
    ``B_ij = -w_ij delta_ij / d_ij(X)`` (0 where ``d_ij(X) = 0``), ``B_ii = -sum_{j != i} B_ij``; the
    stress never increases. Written here (25 lines) rather than taken from scikit-learn, which
    is not a dependency and whose ``smacof`` takes no weights.

    Parameters
    ----------
    distances : array_like, shape (n, n)
        Target distances ``delta_ij`` (not squared), symmetric, zero diagonal.
    init : array_like, shape (n, dim)
        Start (e.g. :func:`classical_mds`).
    weights : array_like, shape (n, n), optional
        ``w_ij >= 0``, symmetric; 1 everywhere by default.
    max_iter : int
    tol : float
        Stop when the stress decreases by less than ``tol`` times itself.

    Returns
    -------
    X : ndarray, shape (n, dim)
    stress : float
        ``sigma(X)`` at the returned configuration.
    """
    delta = np.asarray(distances, float)
    X = np.array(init, dtype=float)
    n = delta.shape[0]
    if delta.shape != (n, n) or X.ndim != 2 or X.shape[0] != n:
        raise ValueError(f"distances (n, n) and init (n, dim) must agree, got {delta.shape} and {X.shape}")
    W = np.ones((n, n)) if weights is None else np.asarray(weights, float)
    W = W * (1.0 - np.eye(n))
    V = -W + np.diag(W.sum(axis=1))
    V_pinv = np.linalg.pinv(V)

    def stress(Y):
        d = np.sqrt(np.sum((Y[:, None, :] - Y[None, :, :]) ** 2, axis=-1))
        return 0.5 * float(np.sum(W * (d - delta) ** 2)), d

    s_old, d = stress(X)
    for _ in range(max_iter):
        with np.errstate(divide="ignore", invalid="ignore"):
            B = np.where(d > 0, -W * delta / d, 0.0)
        np.fill_diagonal(B, 0.0)
        np.fill_diagonal(B, -B.sum(axis=1))
        X = V_pinv @ B @ X
        s_new, d = stress(X)
        if s_old - s_new <= tol * max(s_old, 1e-300):
            s_old = s_new
            break
        s_old = s_new
    return X, s_old


def procrustes(
    source: ArrayLike, target: ArrayLike, *, allow_reflection: bool = True
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Orthogonal Procrustes with translation: ``target ~ source @ Q.T + t`` (no scale).

    Parameters
    ----------
    source, target : array_like, shape (n, d)
    allow_reflection : bool
        MDS embeddings are defined up to a reflection, so by default ``det Q = -1`` is allowed.

    Returns
    -------
    Q : ndarray, shape (d, d)
    t : ndarray, shape (d,)
    """
    A = np.asarray(source, float)
    B = np.asarray(target, float)
    ca, cb = A.mean(axis=0), B.mean(axis=0)
    U, _, Vt = np.linalg.svd((A - ca).T @ (B - cb))
    if not allow_reflection:
        dg = np.ones(A.shape[1])
        dg[-1] = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
        Q = Vt.T @ np.diag(dg) @ U.T
    else:
        Q = Vt.T @ U.T
    return Q, cb - Q @ ca


def mds_locate(anchors: ArrayLike, ranges: ArrayLike, *, stress: bool = False) -> RangingFix:
    """The sensor position by MDS of the anchors' and the sensor's distance matrix.

    The (n + 1) x (n + 1) squared-distance matrix holds the anchors' mutual distances (from their
    known positions) and the measured ranges; its c-MDS configuration (optionally refined by
    SMACOF, which minimises the stress of the distances themselves: the seed's "stress function
    to minimize result errors") is aligned to the anchors by Procrustes (rotation, reflection,
    translation), which places the sensor (seed 002 sections 6.3 and 7.3). Coplanar (3D) or
    collinear (2D) anchors admit two alignments that fit them equally: both sensor positions are
    returned.

    Parameters
    ----------
    anchors : array_like, shape (n, d)
    ranges : array_like, shape (n,)
    stress : bool
        Refine the classical configuration by :func:`smacof` (``method == "mds-smacof"``).

    Returns
    -------
    RangingFix
        ``method == "mds"`` (``"mds-smacof"`` with ``stress``); ``cost`` is the SRLS cost at the MDS
        position (for comparison).
    """
    method = "mds-smacof" if stress else "mds"
    X, r, w = _validate(anchors, ranges, None)
    n, d = X.shape
    warnings: list[str] = []
    c = X.mean(axis=0)
    Xc = X - c
    sv = np.linalg.svd(Xc, compute_uv=False)
    k = int(np.count_nonzero(sv > _RANK_TOL * max(float(sv[0]), 1e-300)))
    if k < d - 1 or k == 0:
        return RangingFix(status="failed", reason="degenerate geometry: the anchors " + (
            "coincide" if k == 0 else "are collinear in 3D"), method=method, position=np.full(d, np.nan),
            candidates=np.zeros((0, d)))
    D = np.zeros((n + 1, n + 1))
    D[:n, :n] = np.sum((Xc[:, None, :] - Xc[None, :, :]) ** 2, axis=-1)
    D[:n, n] = D[n, :n] = r**2
    Y = classical_mds(D, d)
    if stress:
        Y, _ = smacof(np.sqrt(D), Y)
    Q, t = procrustes(Y[:n], Xc)
    s = Q @ Y[n] + t
    cands = [s]
    if k == d - 1:
        # mirror through the anchors' plane/line fits the anchors equally
        _, _, Vt = np.linalg.svd(Xc, full_matrices=False)
        nrm = Vt[-1] if Vt.shape[0] == d else np.linalg.svd(Xc)[2][-1]
        mirrored = s - 2.0 * (s @ nrm) * nrm
        if np.linalg.norm(mirrored - s) > 1e-9:
            cands.append(mirrored)
            warnings.append(
                "mirror ambiguity: the anchors are " + ("coplanar" if d == 3 else "collinear")
                + f"; two positions {np.linalg.norm(mirrored - s):.3f} m apart fit equally"
            )
    allc = np.array(cands) + c
    pos = allc[0]
    res, cost = _residuals_cost(pos, X, r, w)
    return RangingFix(status="ok", method=method, position=pos, candidates=allc, ambiguous=len(cands) > 1, cost=cost,
                      range_residuals_m=res, warnings=warnings, _covariance_inputs=(pos, X, r, w, False))
