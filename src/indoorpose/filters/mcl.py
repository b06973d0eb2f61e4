"""Omniview Monte Carlo localization (seed 003): SIR particle filter, COC/SOC, grounded samples.

One step (seed 003 section II-2): move every sample by the odometry increment with noise
(``sample_motion_model_odometry`` with AMCL's alpha1-4), compute each sample's expected
observation from the reference graph, its error ``E`` against the current observation, its
weight ``p = f(E)``; estimate the pose from the weighted cloud's largest cluster; resample
(systematic, vectorized) from the regular and the grounded samples together, and roughen the
copies (low-weight samples are thus re-placed next to high-weight ones).

Observation errors, all in the units of the features ([0, 1] per channel):

* COC (complete observation comparison): the L1 norm of the whole difference vector divided by
  its length (mean absolute difference), or the L2 norm divided by its root length (RMS).
* SOC (selective observation comparison, section III-B): per-sector errors ``e_j`` (mean absolute
  difference over the channels), sorted ascending, and ``E = min_k (c + (1/k) sum_{j<=k} e_j)
  sqrt(n/k) - c``. The printed formula lost its layout; read with a plain sum, ``(c + sum_{j<=k}
  e_j) sqrt(n/k)`` grows like ``sqrt(k)`` and is minimal at ``k = 1`` for nearly every view, which
  contradicts the seed ("to compensate a preferring of a small number of segments, a penalty
  function is introduced"). With the mean of the k smallest errors the penalty ``sqrt(n/k)``
  balances the growing mean: clean views keep all sectors, occluded views drop the occluded ones
  (``tests/test_mcl.py`` shows both readings). With the normalization above, SOC's and COC's errors
  are on one scale (both equal the mean absolute error for a clean view), so the seed's sigma = 0.1
  operating point applies to both.

Observation models: Gaussian ``p = exp(-E^2 / (2 sigma^2))`` (seed Table I) or an empirical
model learned from repeated snapshots at reference nodes (seed Fig. 4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from indoorpose.filters.appearance import ReferenceGraph

__all__ = [
    "seed_error_scale", "MCLConfig", "MCLStep", "OmniviewMCL", "soc_error", "coc_error", "observation_errors",
    "GaussianModel", "EmpiricalModel", "systematic_resample", "sample_motion_odometry", "largest_cluster",
    "odometry_move",
]


def coc_error(diff: NDArray[np.float64], norm: Literal["l1", "l2"] = "l1") -> NDArray[np.float64]:
    """COC: the norm of the whole difference vector, per element (shape (..., n, 3) -> (...))."""
    a = np.abs(diff)
    if norm == "l1":
        return a.mean(axis=(-1, -2))
    return np.sqrt(np.mean(a * a, axis=(-1, -2)))


def soc_error(
    sector_errors: NDArray[np.float64], c: float = 0.01, reading: Literal["mean", "sum"] = "mean",
    return_k: bool = False,
):
    """SOC total error from per-sector errors (seed 003 section III-B).

    Parameters
    ----------
    sector_errors : ndarray, shape (..., n)
        ``e_j >= 0``.
    c : float
        Small offset constant.
    reading : {"mean", "sum"}
        ``mean``: ``E = min_k (c + mean of the k smallest) sqrt(n/k) - c`` (used); ``sum``: the
        literal layout-lost reading with the sum of the k smallest (kept to show why not).
    return_k : bool
        Also return the minimizing k (shape (...)).

    Returns
    -------
    E : ndarray, shape (...)
    k : ndarray of int, shape (...), if ``return_k``
    """
    e = np.sort(np.asarray(sector_errors, float), axis=-1)
    n = e.shape[-1]
    k = np.arange(1, n + 1)
    cs = np.cumsum(e, axis=-1)
    part = cs / k if reading == "mean" else cs
    total = (c + part) * np.sqrt(n / k) - c
    j = np.argmin(total, axis=-1)
    E = np.take_along_axis(total, j[..., None], axis=-1)[..., 0]
    return (E, j + 1) if return_k else E


def observation_errors(expected: NDArray, observed: NDArray, method: str = "soc", c: float = 0.01) -> NDArray:
    """Errors between expected (P, n, 3) and one observed (n, 3) view: SOC, COC-L1 or COC-L2 (shape (P,))."""
    diff = expected - observed.astype(expected.dtype)[None]
    if method == "soc":
        # per-sector error: mean absolute difference over the channels
        return soc_error(np.abs(diff).sum(axis=-1) * (1.0 / 3.0), c)
    if method in ("coc", "coc-l1"):
        return coc_error(diff, "l1")
    if method == "coc-l2":
        return coc_error(diff, "l2")
    raise ValueError(f"method must be soc, coc (= coc-l1) or coc-l2, got {method!r}")


@dataclass(frozen=True)
class GaussianModel:
    """``p = exp(-E^2 / (2 sigma^2))`` (seed 003 III-D.1, sigma = 0.1)."""

    sigma: float = 0.1

    def __post_init__(self) -> None:
        if not self.sigma > 0:
            raise ValueError(f"sigma must be positive, got {self.sigma}")

    def likelihood(self, E: NDArray[np.float64]) -> NDArray[np.float64]:
        """Likelihood of errors (any shape)."""
        return np.exp(-0.5 * (np.asarray(E) / self.sigma) ** 2)


@dataclass(frozen=True)
class EmpiricalModel:
    """An observation model learned from errors of snapshots at their true poses (seed 003 Fig. 4).

    The error density is estimated by a histogram, smoothed, made non-increasing beyond its mode
    (a larger error is never more likely) and scaled to a maximum of 1. Beyond the histogram it
    decays exponentially (e-folding over a quarter of the histogram's range), so that large
    errors - occluded or wrong views - still rank: a flat floor would make every bad sample
    equally likely and blind the filter.

    Attributes
    ----------
    edges : ndarray, shape (B + 1,)
    values : ndarray, shape (B,)
    tail : float
        E-folding length of the decay beyond ``edges[-1]``.
    """

    edges: NDArray[np.float64]
    values: NDArray[np.float64]
    tail: float = 0.01

    @classmethod
    def fit(cls, errors: NDArray[np.float64], bins: int = 40) -> "EmpiricalModel":
        """Learn the model from errors (shape (N,), N >= 20)."""
        e = np.asarray(errors, float).ravel()
        e = e[np.isfinite(e)]
        if len(e) < 20:
            raise ValueError(f"need at least 20 finite errors to learn an observation model, got {len(e)}")
        hi = float(np.quantile(e, 0.995)) * 1.5 + 1e-6
        hist, edges = np.histogram(e, bins=bins, range=(0.0, hi), density=True)
        k = np.array([1.0, 2.0, 3.0, 2.0, 1.0])
        h = np.convolve(np.pad(hist, 2, mode="edge"), k / k.sum(), mode="valid")
        m = int(np.argmax(h))
        h = h / h[m]
        h[m:] = np.minimum.accumulate(np.maximum(h[m:], 1e-3))
        h[:m] = 1.0  # errors below the typical one are as likely as it
        # continue the last bins' decay smoothly below the histogram's floor
        return cls(edges, h, tail=hi / 4.0)

    def likelihood(self, E: NDArray[np.float64]) -> NDArray[np.float64]:
        """Likelihood of errors (any shape), in (0, 1]."""
        E = np.asarray(E, float)
        idx = np.clip(np.searchsorted(self.edges, E, side="right") - 1, 0, len(self.values) - 1)
        inside = self.values[idx]
        beyond = self.values[-1] * np.exp(-(E - self.edges[-1]) / self.tail)
        return np.where(E > self.edges[-1], beyond, inside)


def seed_error_scale(snapshot_errors: NDArray[np.float64], sigma_seed: float = 0.1) -> float:
    """The error scale that makes ``sigma_seed`` the Gaussian fitted to a camera's snapshot errors.

    Seed 003 (Fig. 4) approximated the empirical observation model, learned from snapshots at
    reference nodes, by a Gaussian of sigma 0.1 in its own error units. A Gaussian likelihood halves
    at ``1.177 sigma``; with ``E_half`` the error at which the learned model halves, errors divided by
    ``E_half / 1.177 / sigma_seed`` put that Gaussian at ``sigma_seed``.

    Parameters
    ----------
    snapshot_errors : ndarray, shape (N,)
    sigma_seed : float

    Returns
    -------
    float
    """
    m = EmpiricalModel.fit(snapshot_errors)
    centers = 0.5 * (m.edges[:-1] + m.edges[1:])
    half = float(centers[np.flatnonzero(m.values <= 0.5)[0]]) if np.any(m.values <= 0.5) else float(m.edges[-1])
    return half / math.sqrt(2 * math.log(2)) / sigma_seed


@dataclass(frozen=True)
class MCLConfig:
    """Settings of :class:`OmniviewMCL`.

    Attributes
    ----------
    n_samples : int
        Regular samples (seed: 6000).
    n_grounded : int
        Grounded samples with fixed poses spread over the free space (seed: 200).
    method : {"soc", "coc", "coc-l2"}
    soc_c : float
    alphas : tuple of 4 floats
        AMCL's odometry noise: rotation from rotation, rotation from translation, translation from
        translation, translation from rotation.
    roughen_m, roughen_rad : float
        Jitter of resampled copies (re-placement in the neighbourhood of high-weight samples).
    free_radius_m : float
        The free space is where the graph is: within this distance of a node.
    cluster_cell_m : float
        Cell size of the histogram that finds the largest cluster.
    exact_rotation : bool
        Rotate expected observations at the exact heading instead of the graph's 1/64-turn table.
    error_scale : float or None
        Observation errors are divided by this before the observation model. None (default):
        adaptive, ``rms / OmniviewMCL.RMS_SEED_UNITS`` (0.14) where ``rms`` is a running
        root-mean-square of the error at the filter's estimate (exponential, weight
        ``adapt_rate`` per step); with the seed's sigma = 0.1 the Gaussian's width is then the
        error the current views actually show at the robot's pose, which is the seed's
        definition (Fig. 4: the Gaussian fitted to the errors at true poses), and it widens by
        itself under occlusion and narrows in clean views. It starts from ``start_scale_factor``
        times the first view's smallest error anywhere (the best any place explains it, over
        every node and tabled heading, or over the samples for a uniform start), which counts as
        ``start_weight_steps`` steps: sharp while the cloud condenses onto the few places that
        fit, and one early estimate at a wrong place cannot widen it at once. A number fixes the scale: 1 keeps the
        errors as mean absolute differences in [0, 1]. Applies to :class:`GaussianModel`; an
        :class:`EmpiricalModel` is in raw error units and is used with scale 1 unless one is given.
    adapt_rate : float
        Weight of the newest step in the adaptive scale once ``1 / adapt_rate`` steps are seen.
    start_scale_factor, start_weight_steps : float, int
        The adaptive scale's start as a multiple of the first view's smallest error, and how many
        steps of the running average it counts as. The factor was chosen on a validation store
        (``build_world(5)``, 30 unknown tours of the ``omniview-sigma`` protocol, SOC, sigma 0.1,
        start worth 20 steps): losses 0.34 % of the steps at 1.0, 0.27 % at 0.8, 0.20 % at 0.6
        and at 0.4. Worth 20 steps, the sharp start held too long under heavy occlusion
        (``omniview-occlusion`` at 60 %: 1.07 m mean error); worth 5 steps, 0.87 m there, and
        0.33 m, 0.39 % losses in ``omniview-sigma``'s SOC sigma 0.10 cell (0.37 m, 0.49 % at 20
        steps) - measured on the experiments' own store and tours.
    start : {"observation", "uniform"}
        How global localization begins (no prior pose either way). ``uniform``: the seed's
        samples spread uniformly over the free space and headings. ``observation``: the first
        view is compared with every node's reference view at every tabled heading and the
        samples are drawn in proportion to that likelihood (a data-driven proposal, as in
        sensor-resetting / mixture MCL), so that the few poses that can explain the view start
        with samples instead of waiting for random ones to land there.
    proposal_jitter_m : float
        Position spread (standard deviation, m) of samples drawn around a node by the
        observation proposal.
    recovery_alpha_slow, recovery_alpha_fast : float
        Sensor resetting as AMCL's augmented MCL (Thrun et al., Probabilistic Robotics 8.3.5):
        slow and fast running averages of the mean sample likelihood; when the fast one falls
        below the slow one, a share ``1 - w_fast / w_slow`` of the resampled set is drawn from the
        observation proposal (where the current view fits). ``recovery_alpha_slow = 0`` (the
        default, as AMCL's) turns it off and leaves recovery to the grounded samples (the seed's
        mechanism); AMCL suggests 0.001 and 0.1 at its rates.
    recovery_min_fraction : float
        Shares below this are not injected (the node comparison costs more than a filter step).
    hint_share : float
        Share of the samples re-drawn around external pose hints passed to :meth:`OmniviewMCL.step`
        (a mixture proposal: image pre-retrieval, UWB), before weighting.
    hint_jitter_rad : float
        Heading spread of samples around a hint (positions use ``proposal_jitter_m``).
    check_every, check_ratio, check_share : int, float, float
        The lock check: every ``check_every`` steps (0: never) the view is compared with every
        node at 16 headings. The ``check_candidates`` best (node, heading) poses are moved back
        along the odometry to the last ``check_views - 1`` checks and scored by their RMS error
        over those views; when the RMS error of the filter's estimates at the same checks
        exceeds ``check_ratio`` times the best candidate's, the filter is taken to be locked onto
        a look-alike place and ``check_share`` of the samples are drawn from the candidates in
        proportion to that likelihood. The grounded samples recover from such a lock too, but
        slowly (tens of steps; ``indoorpose experiment omniview-kidnap``); the adaptive error
        scale would otherwise widen to fit the wrong place.
    check_views, check_candidates : int
        Views a lock-check candidate must explain along the odometry (1: today's view only) and
        how many of today's best node poses are candidates. Scored on today's view alone, a view
        the true place explains badly for a while (people around, a lane 0.6 m beside the
        teaching tour's) found a different look-alike at each check and the re-drawn samples
        took the robot there (``omniview-occlusion``'s 0 % tours, 20 tours of 100 m: 0.92 % of
        the steps lost with one view, 0.32 % with three; the kidnapped robot recovered in 15
        steps (median) with one, 19 with three).
    check_start_steps : int
        For this many steps after a global start, a check also re-draws when today's view alone
        fits the estimate ``check_ratio`` times worse than the best node anywhere (geometric mean
        over the last 3 checks), from that view's likelihood over every node: before a track has
        gathered evidence, re-drawing costs little, and under heavy occlusion the first fix
        needs it (``omniview-occlusion`` at 60 %: 0.86 m mean error with 50 steps, 1.03 m with 0;
        the 0 % tours are unchanged).
    gain_rate, gain_limit : float
        Illumination residual tracking. The luminance and colour control (seed III-A) leaves a
        per-channel gain between today's views and the teaching tour's (a few per cent; a camera
        without controls leaves more). The filter keeps a running estimate ``g`` (R, G, B) and
        compares ``o / g`` with the expected views: each step, at the estimate, the mean log
        ratio of observed to expected features over the sectors SOC keeps (all sectors for
        COC; occluded sectors do not bias it) moves ``log g`` by ``gain_rate`` of itself, and
        ``g`` stays within ``[1 / (1 + gain_limit), 1 + gain_limit]``. One gain for all samples:
        fitting a gain per sample instead lets wrong places fit as well and was measured to
        lose the robot more often. ``gain_rate = 0`` keeps ``g = 1`` (the seed's comparison).
    """

    n_samples: int = 6000
    n_grounded: int = 200
    method: Literal["soc", "coc", "coc-l2"] = "soc"
    soc_c: float = 0.01
    alphas: tuple = (0.05, 0.01, 0.05, 0.01)
    roughen_m: float = 0.05
    roughen_rad: float = 0.02
    free_radius_m: float = 0.8
    cluster_cell_m: float = 1.0
    exact_rotation: bool = False
    error_scale: float | None = None
    adapt_rate: float = 0.05
    start_scale_factor: float = 0.5
    start_weight_steps: int = 5
    start: Literal["observation", "uniform"] = "observation"
    proposal_jitter_m: float = 0.3
    recovery_alpha_slow: float = 0.0
    recovery_alpha_fast: float = 0.1
    recovery_min_fraction: float = 0.05
    hint_share: float = 0.1
    hint_jitter_rad: float = 0.2
    check_every: int = 4
    check_ratio: float = 2.0
    check_share: float = 0.3
    check_views: int = 3
    check_candidates: int = 512
    check_start_steps: int = 50
    gain_rate: float = 0.05
    gain_limit: float = 0.1

    def __post_init__(self) -> None:
        if self.error_scale is not None and not self.error_scale > 0:
            raise ValueError(f"error_scale must be positive or None (adaptive), got {self.error_scale}")
        if not (self.start_scale_factor > 0 and self.start_weight_steps >= 0):
            raise ValueError("need start_scale_factor > 0 and start_weight_steps >= 0, got "
                             f"{self.start_scale_factor}, {self.start_weight_steps}")
        if not 0 < self.adapt_rate <= 1:
            raise ValueError(f"adapt_rate must be in (0, 1], got {self.adapt_rate}")
        if self.n_samples < 1 or self.n_grounded < 0:
            raise ValueError(f"n_samples must be >= 1 and n_grounded >= 0, got {self.n_samples}, {self.n_grounded}")
        if self.method not in ("soc", "coc", "coc-l1", "coc-l2"):
            raise ValueError(f"method must be soc, coc or coc-l2, got {self.method!r}")
        if not (0 <= self.recovery_alpha_slow < self.recovery_alpha_fast <= 1):
            raise ValueError("need 0 <= recovery_alpha_slow < recovery_alpha_fast <= 1, got "
                             f"{self.recovery_alpha_slow}, {self.recovery_alpha_fast}")
        if self.check_every < 0 or not self.check_ratio > 1 or not 0 <= self.check_share <= 1:
            raise ValueError("need check_every >= 0, check_ratio > 1 and 0 <= check_share <= 1, got "
                             f"{self.check_every}, {self.check_ratio}, {self.check_share}")
        if self.check_views < 1 or self.check_candidates < 1 or self.check_start_steps < 0:
            raise ValueError("need check_views >= 1, check_candidates >= 1 and check_start_steps >= 0, got "
                             f"{self.check_views}, {self.check_candidates}, {self.check_start_steps}")
        if not (0 <= self.gain_rate <= 1 and self.gain_limit >= 0):
            raise ValueError(f"need 0 <= gain_rate <= 1 and gain_limit >= 0, got {self.gain_rate}, {self.gain_limit}")
        if not 0 <= self.hint_share <= 1:
            raise ValueError(f"hint_share must be in [0, 1], got {self.hint_share}")
        if self.start not in ("observation", "uniform"):
            raise ValueError(f"start must be 'observation' or 'uniform', got {self.start!r}")


@dataclass
class MCLStep:
    """One filter step's output.

    Attributes
    ----------
    pose : ndarray, shape (3,)
        Estimate (x, y, phi) from the largest cluster.
    spread_m : float
        Weighted RMS distance of the cluster's samples from the estimate.
    cluster_weight : float
        Share of the total weight in the cluster.
    n_eff : float
        Effective sample size of the regular weights.
    degenerate : bool
        All likelihoods were zero or non-finite; uniform weights were used.
    gain : ndarray, shape (3,) or None
        The illumination residual's per-channel (R, G, B) gain estimate after this step
        (``MCLConfig.gain_rate``).
    """

    pose: NDArray[np.float64]
    spread_m: float
    cluster_weight: float
    n_eff: float
    degenerate: bool = False
    gain: NDArray[np.float64] | None = None


def systematic_resample(weights: NDArray[np.float64], n: int, rng: np.random.Generator) -> NDArray[np.int64]:
    """Indices of ``n`` draws by systematic resampling (weights need not be normalized)."""
    w = np.asarray(weights, float)
    top = float(w.max(initial=0.0))
    if top > 0.0:
        w = w / top  # subnormal weights would put the draws on a coarse grid (c[-1] / n underflows)
    c = np.cumsum(w)
    u = (rng.random() + np.arange(n)) * (c[-1] / n)
    return np.minimum(np.searchsorted(c, u, side="right"), len(w) - 1)


def sample_motion_odometry(
    particles: NDArray[np.float64], odo_prev: NDArray[np.float64], odo_now: NDArray[np.float64],
    alphas: tuple, rng: np.random.Generator,
) -> NDArray[np.float64]:
    """Move particles (P, 3) by an odometry increment with noise (Thrun et al., AMCL's odometry model)."""
    dx, dy = odo_now[0] - odo_prev[0], odo_now[1] - odo_prev[1]
    trans = math.hypot(dx, dy)
    rot1 = math.atan2(dy, dx) - odo_prev[2] if trans > 1e-6 else 0.0
    rot2 = (odo_now[2] - odo_prev[2]) - rot1
    rot1 = math.atan2(math.sin(rot1), math.cos(rot1))
    rot2 = math.atan2(math.sin(rot2), math.cos(rot2))
    a1, a2, a3, a4 = alphas
    P = len(particles)
    r1 = rot1 - rng.normal(0, 1, P) * math.sqrt(a1 * rot1 * rot1 + a2 * trans * trans)
    tr = trans - rng.normal(0, 1, P) * math.sqrt(a3 * trans * trans + a4 * (rot1 * rot1 + rot2 * rot2))
    r2 = rot2 - rng.normal(0, 1, P) * math.sqrt(a1 * rot2 * rot2 + a2 * trans * trans)
    out = particles.copy()
    h = particles[:, 2] + r1
    out[:, 0] += tr * np.cos(h)
    out[:, 1] += tr * np.sin(h)
    out[:, 2] = particles[:, 2] + r1 + r2
    return out


def odometry_move(poses: NDArray[np.float64], odo_from: NDArray[np.float64],
                  odo_to: NDArray[np.float64]) -> NDArray[np.float64]:
    """Poses (P, 3) moved by the exact odometry increment from ``odo_from`` to ``odo_to`` (no noise).

    The increment is taken in ``odo_from``'s frame and applied in each pose's frame:
    ``x' = x (+) (odo_from^-1 (+) odo_to)``. Moving by ``odo_now -> odo_then`` takes poses back in time.

    Parameters
    ----------
    poses : ndarray, shape (P, 3)
        x, y (m), phi (rad).
    odo_from, odo_to : ndarray, shape (3,)
        Odometry poses at the two times.

    Returns
    -------
    ndarray, shape (P, 3)
        The moved poses, headings wrapped to (-pi, pi].
    """
    c, s = math.cos(odo_from[2]), math.sin(odo_from[2])
    dx, dy = odo_to[0] - odo_from[0], odo_to[1] - odo_from[1]
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    out = np.array(poses, float, copy=True)
    cp, sp = np.cos(out[:, 2]), np.sin(out[:, 2])
    out[:, 0] += cp * lx - sp * ly
    out[:, 1] += sp * lx + cp * ly
    out[:, 2] = np.angle(np.exp(1j * (out[:, 2] + odo_to[2] - odo_from[2])))
    return out


def largest_cluster(particles: NDArray[np.float64], weights: NDArray[np.float64], cell_m: float):
    """Pose and spread of the heaviest cluster of a weighted cloud (not the mean of a multi-modal one).

    Weights are summed on a grid of ``cell_m`` cells; the heaviest 3 x 3 block of cells holds the
    cluster; its weighted mean (circular for phi), refined once over the samples within 1.5 cells.

    Returns
    -------
    pose : ndarray (3,), spread_m : float, cluster_weight : float
    """
    total = float(weights.sum())
    w = weights / total if total > 0 and math.isfinite(total) else np.full(len(weights), 1.0 / len(weights))
    xy = particles[:, :2]
    lo = xy.min(axis=0)
    ij = np.floor((xy - lo) / cell_m).astype(int)
    shape = ij.max(axis=0) + 3
    grid = np.bincount((ij[:, 0] + 1) * shape[1] + ij[:, 1] + 1, weights=w,
                       minlength=int(shape[0] * shape[1])).reshape(shape[0], shape[1])
    # 3 x 3 box sums
    g = np.pad(grid, 1)
    box = sum(g[1 + a:1 + a + grid.shape[0], 1 + b:1 + b + grid.shape[1]] for a in (-1, 0, 1) for b in (-1, 0, 1))
    bi, bj = np.unravel_index(int(np.argmax(box)), box.shape)
    center = lo + (np.array([bi, bj]) - 1 + 0.5) * cell_m
    # the heaviest 3 x 3 block itself (it carries the box's weight, which is the largest, so > 0)
    sel = np.all(np.abs(xy - center) <= 1.5 * cell_m, axis=1)
    if not float(w[sel].sum()) > 0:  # pragma: no cover - only if every weight underflowed to 0
        sel = np.zeros(len(w), bool)
        sel[int(np.argmax(w))] = True
        w = np.where(sel, 1.0, w)
    for _ in range(2):
        ws = w[sel]
        m = (xy[sel] * ws[:, None]).sum(axis=0) / ws.sum()
        new = np.hypot(*(xy - m).T) <= 1.5 * cell_m
        if float(w[new].sum()) > 0:  # keep the previous selection if the refined one carries no weight
            sel = new
    ws = w[sel]
    m = (xy[sel] * ws[:, None]).sum(axis=0) / ws.sum()
    ph = math.atan2(float(ws @ np.sin(particles[sel, 2])), float(ws @ np.cos(particles[sel, 2])))
    spread = math.sqrt(float(ws @ np.sum((xy[sel] - m) ** 2, axis=1)) / float(ws.sum()))
    return np.array([m[0], m[1], ph]), spread, float(ws.sum())


class OmniviewMCL:
    """The particle filter over (x, y, phi) on a reference graph.

    Parameters
    ----------
    graph : ReferenceGraph
    config : MCLConfig
    rng : numpy.random.Generator
    model : GaussianModel or EmpiricalModel, optional
        Default ``GaussianModel(0.1)``.

    Attributes
    ----------
    particles : ndarray, shape (n_samples, 3)
    grounded : ndarray, shape (n_grounded, 3)
        Fixed poses, weighted every step, able to seed the resampled set.
    n_degenerate : int
        Steps whose likelihoods were all zero (uniform weights were used).
    error_rms : float or None
        The adaptive scale's running RMS error at the estimate (None before the first step).
    """

    #: the running RMS error at the estimate in seed units: errors are divided by rms / RMS_SEED_UNITS.
    #: One constant for SOC and COC, chosen on a 10-tour pilot so that the seed's operating point
    #: sigma = 0.1 is near this simulation's SOC optimum (the full ``indoorpose experiment
    #: omniview-sigma`` finds SOC flat between 0.10 and 0.15); at sigma = 0.1 the Gaussian's width
    #: is 0.7 x the RMS error at the estimate.
    RMS_SEED_UNITS = 0.14

    def __init__(self, graph: ReferenceGraph, config: MCLConfig | None = None,
                 rng: np.random.Generator | None = None, model=None) -> None:
        self.graph = graph
        self.config = config or MCLConfig()
        self.rng = rng or np.random.default_rng()
        self.model = model or GaussianModel()
        self.grounded = self.sample_free(self.config.n_grounded)
        self.particles = self.sample_free(self.config.n_samples)
        self.n_degenerate = 0
        self.error_rms: float | None = None
        self._tables: dict[int, NDArray[np.float32]] = {}
        self._n_adapt = 0
        self._fresh = self.config.start == "observation"
        self.gain = np.ones(3)
        self._w_slow = self._w_fast = None
        self.n_injected = 0
        self._n_steps = 0
        self._checks: list[tuple] = []  # (odometry, view, error at the estimate) at the last lock checks
        self._ratios: list[float] = []  # log(error at the estimate / best error anywhere), today's view
        self._n_track = 0  # steps since the last global start
        self.n_lock_resets = 0
        #: the last lock check's ratio of the estimate's RMS error to the best candidate's (None before one)
        self.lock_ratio: float | None = None
        self._area: NDArray[np.float64] | None = None

    @property
    def error_scale(self) -> float:
        """The divisor applied to observation errors this step (see ``MCLConfig.error_scale``)."""
        if self.config.error_scale is not None:
            return float(self.config.error_scale)
        if not isinstance(self.model, GaussianModel) or self.error_rms is None:
            return 1.0
        return self.error_rms / self.RMS_SEED_UNITS

    def sample_free(self, n: int, rng: np.random.Generator | None = None) -> NDArray[np.float64]:
        """``n`` poses uniform over the free space (within ``free_radius_m`` of a node), headings uniform.

        Draws from ``rng`` (default: the filter's generator).
        """
        rng = rng or self.rng
        if n == 0:
            return np.zeros((0, 3))
        nodes = self.graph.poses[:, :2]
        out = np.empty((0, 2))
        r = self.config.free_radius_m
        lo, hi = nodes.min(axis=0) - r, nodes.max(axis=0) + r
        while len(out) < n:
            cand = rng.uniform(lo, hi, (2 * n, 2))
            d, _ = self.graph.tree.query(cand, k=1)
            out = np.vstack([out, cand[d <= r]])
        return np.column_stack([out[:n], rng.uniform(-math.pi, math.pi, n)])

    def reset_global(self) -> None:
        """Forget the pose (global localization): the next step starts as configured by ``start``."""
        self.particles = self.sample_free(self.config.n_samples)
        self._fresh = self.config.start == "observation"
        self._checks, self._ratios, self._n_track = [], [], 0

    def errors(self, poses: NDArray[np.float64], observation: NDArray[np.float64]) -> NDArray[np.float64]:
        """Raw observation errors E (mean absolute units) of poses (P, 3) for one view (n, 3) (shape (P,))."""
        expected = self.graph.expected(poses, exact=self.config.exact_rotation)
        return observation_errors(expected, observation, self.config.method, self.config.soc_c)

    def likelihood(self, poses: NDArray[np.float64], observation: NDArray[np.float64]) -> NDArray[np.float64]:
        """``p(o | x)`` for poses (P, 3) and one observation (n, 3) at the current error scale (shape (P,))."""
        return self.model.likelihood(self.errors(poses, observation) / self.error_scale)

    def node_errors(self, observation: NDArray[np.float64], every: int = 1) -> NDArray[np.float64]:
        """Raw errors of a view at every node and tabled heading.

        Parameters
        ----------
        observation : ndarray, shape (n_sectors, 3)
        every : int
            Use every ``every``-th tabled heading (1: all ``ROTATION_STEPS``).

        Returns
        -------
        ndarray, shape (N, ROTATION_STEPS // every)
            Entry (i, k): the error at node i's position with heading
            ``phi_i + k every 2 pi / ROTATION_STEPS``.
        """
        g = self.graph
        table = self._tables.get(every)
        if table is None:  # the strided copy is made once, not at every lock check
            table = g._rotation_table().reshape(len(g), g.ROTATION_STEPS, g.n_sectors, 3)[:, ::every]
            table = self._tables[every] = np.ascontiguousarray(table.reshape(-1, g.n_sectors, 3))
        E = np.empty(len(table))
        for a in range(0, len(table), 32768):  # bounded temporaries
            E[a:a + 32768] = observation_errors(table[a:a + 32768], observation, self.config.method,
                                                self.config.soc_c)
        return E.reshape(len(g), -1)

    def node_likelihood(self, observation: NDArray[np.float64]) -> NDArray[np.float64]:
        """``p(o | x)`` at every node and tabled heading (shape (N, ROTATION_STEPS)), current scale."""
        return self.model.likelihood(self.node_errors(observation) / self.error_scale)

    def sample_observation(self, observation: NDArray[np.float64], n: int,
                           every: int = 1) -> NDArray[np.float64] | None:
        """``n`` poses drawn in proportion to the view's likelihood over nodes and headings.

        Each draw is a node and a tabled heading (every ``every``-th), moved by
        ``proposal_jitter_m`` in position and up to half a heading step in angle. Before the
        adaptive scale has seen a step, it starts from this view's smallest node error
        (``MCLConfig.error_scale``, ``start_scale_factor``). Returns None when every likelihood is zero.
        """
        E = self.node_errors(observation, every).ravel()
        if self.config.error_scale is None and self.error_rms is None:
            self._start_scale(E)
        return self._draw_nodes(E, n, every)

    def node_area(self) -> NDArray[np.float64]:
        """Share of the free space nearest to each node (shape (N,), sums to 1).

        The teaching tour puts nodes densely where the view changes fast or where it passed
        twice, sparsely along plain aisles; a proposal drawn per node in proportion to the
        likelihood alone would favour the dense places. ``q(x) ~ p(o | x)`` over the free space
        weights each node by the area it stands for: its Voronoi cell within the free space,
        estimated from 40 uniform free-space points per node (computed once).
        """
        if self._area is None:
            g = self.graph
            # its own fixed generator: the same graph always gets the same areas
            pts = self.sample_free(max(40 * len(g), 20000), np.random.default_rng(0))[:, :2]
            _, near = g.tree.query(pts, k=1)
            counts = np.bincount(near, minlength=len(g)).astype(float) + 0.5  # no node gets nothing
            self._area = counts / counts.sum()
        return self._area

    def _draw_nodes(self, E: NDArray[np.float64], n: int, every: int) -> NDArray[np.float64] | None:
        """``n`` poses drawn from ``p(o | x)`` over the free space, given node errors E (N * steps / every,)."""
        g = self.graph
        steps = g.ROTATION_STEPS // every
        # q(node, heading) ~ p(o | node, heading) * area(node)
        L = self.model.likelihood(E / self.error_scale) * np.repeat(self.node_area(), steps)
        total = float(L.sum())
        if not (math.isfinite(total) and total > 0):
            return None
        return self._jitter(self._node_poses(systematic_resample(L, n, self.rng), every), every)

    def _node_poses(self, index: NDArray[np.int64], every: int) -> NDArray[np.float64]:
        """Poses (k, 3) of flat (node, tabled heading) indices into :meth:`node_errors` ``.ravel()``."""
        g = self.graph
        steps = g.ROTATION_STEPS // every
        node, k = np.divmod(np.asarray(index), steps)
        return np.column_stack([g.poses[node, :2], g.poses[node, 2] + k * (2 * math.pi / steps)])

    def _jitter(self, poses: NDArray[np.float64], every: int) -> NDArray[np.float64]:
        """Node poses spread by ``proposal_jitter_m`` and up to half a heading step (in place)."""
        n = len(poses)
        steps = self.graph.ROTATION_STEPS // every
        poses[:, :2] += self.rng.normal(0, self.config.proposal_jitter_m, (n, 2))
        poses[:, 2] = np.angle(np.exp(1j * (poses[:, 2] + self.rng.uniform(-0.5, 0.5, n) * (2 * math.pi / steps))))
        return poses

    def _lock_check(self, new: NDArray[np.float64], e_est: float, obs: NDArray[np.float64],
                    odo: NDArray[np.float64]) -> None:
        """Re-draw a share of the samples when another place explains the last views much better.

        A place must fit the last ``check_views`` checks' views along the odometry's track, not
        only today's view: a view the estimate explains badly for a while (people around, a
        lane far from the teaching tour's) finds some look-alike somewhere at every check, but
        not the same one moved as the robot moved. Early after a global start, today's view
        alone also triggers (``MCLConfig.check_start_steps``).
        """
        cfg = self.config
        hist = self._checks
        self._checks = (hist + [(np.array(odo, float), obs, e_est)])[-(cfg.check_views - 1):] if cfg.check_views > 1 else []
        E = self.node_errors(obs, every=4).ravel()
        self._ratios = (self._ratios + [math.log(max(e_est, 1e-6) / max(float(E.min()), 1e-6))])[-3:]
        if len(hist) < cfg.check_views - 1:
            return
        k = min(cfg.check_candidates, len(E))
        top = np.argpartition(E, k - 1)[:k]
        cand = self._node_poses(top, 4)
        # each candidate's RMS error over the views, moved back along the odometry to each view's time
        sq, sq_est = E[top] ** 2, e_est * e_est
        for odo_then, obs_then, e_then in hist:
            sq = sq + self.errors(odometry_move(cand, odo, odo_then), obs_then) ** 2
            sq_est += e_then * e_then
        rms, rms_est = np.sqrt(sq / (len(hist) + 1)), math.sqrt(sq_est / (len(hist) + 1))
        self.lock_ratio = rms_est / max(float(rms.min()), 1e-6)
        m = int(round(cfg.check_share * len(new)))
        if self.lock_ratio > cfg.check_ratio:
            # q(candidate) ~ p(views | candidate) * area(node), as the observation proposal
            L = self.model.likelihood(rms / self.error_scale) * self.node_area()[top // (self.graph.ROTATION_STEPS // 4)]
            drawn = (self._jitter(cand[systematic_resample(L, m, self.rng)], 4)
                     if m and math.isfinite(float(L.sum())) and L.sum() > 0 else None)
        elif (self._n_track <= cfg.check_start_steps and len(self._ratios) == 3
              and math.exp(sum(self._ratios) / 3) > cfg.check_ratio):
            drawn = self._draw_nodes(E, m, 4) if m else None  # today's view, over every node
        else:
            return
        if drawn is not None:
            new[self.rng.choice(len(new), m, replace=False)] = drawn
            self.n_injected += m
            self.n_lock_resets += 1
            self._checks, self._ratios = [], []

    def _recover(self, new: NDArray[np.float64], w_avg: float, obs: NDArray[np.float64]) -> None:
        """Augmented MCL: replace a share of the resampled set by draws where the view fits."""
        cfg = self.config
        if self._w_slow is None:
            self._w_slow = self._w_fast = w_avg
            return
        # w_slow += a_slow (w_avg - w_slow);  w_fast += a_fast (w_avg - w_fast)
        self._w_slow += cfg.recovery_alpha_slow * (w_avg - self._w_slow)
        self._w_fast += cfg.recovery_alpha_fast * (w_avg - self._w_fast)
        share = 1.0 - self._w_fast / self._w_slow if self._w_slow > 0 else 0.0
        if share < cfg.recovery_min_fraction:
            return
        m = int(round(min(share, 1.0) * len(new)))
        drawn = self.sample_observation(obs, m, every=4)
        if drawn is not None:
            new[self.rng.choice(len(new), m, replace=False)] = drawn
            self.n_injected += m

    def _start_scale(self, E: NDArray[np.float64]) -> None:
        """Start the running RMS from the smallest error, worth ``start_weight_steps`` steps (``MCLConfig.error_scale``)."""
        finite = E[np.isfinite(E)]
        best = float(finite.min()) if len(finite) else 1.0
        self.error_rms = max(self.config.start_scale_factor * best, 1e-4)
        self._n_adapt = int(self.config.start_weight_steps)

    def _adapt_scale(self, e: float) -> None:
        """Running RMS of the error at the estimate (the seed's error at the true pose, Fig. 4)."""
        if not math.isfinite(e):
            return
        self._n_adapt += 1
        # r_t^2 = (1 - a_t) r_{t-1}^2 + a_t e_t^2,  a_t = max(adapt_rate, 1 / t)
        a = max(self.config.adapt_rate, 1.0 / self._n_adapt)
        prev = self.error_rms if self.error_rms is not None else e
        self.error_rms = max(math.sqrt((1 - a) * prev * prev + a * e * e), 1e-4)

    def draw_around(self, hints: NDArray[np.float64], n: int) -> NDArray[np.float64]:
        """``n`` samples spread around pose hints (k, 3), equally many per hint.

        A NaN heading means unknown: uniform. Positions get ``proposal_jitter_m``, headings
        ``hint_jitter_rad`` of Gaussian spread.
        """
        H = np.atleast_2d(np.asarray(hints, float))
        if H.ndim != 2 or H.shape[1] != 3 or not np.all(np.isfinite(H[:, :2])):
            raise ValueError(f"hints must be finite poses of shape (k, 3), got shape {H.shape}")
        pick = H[np.arange(n) % len(H)]
        out = pick.copy()
        out[:, :2] += self.rng.normal(0, self.config.proposal_jitter_m, (n, 2))
        unknown = ~np.isfinite(pick[:, 2])
        out[unknown, 2] = self.rng.uniform(-math.pi, math.pi, int(unknown.sum()))
        out[~unknown, 2] += self.rng.normal(0, self.config.hint_jitter_rad, int((~unknown).sum()))
        return out

    def step(self, odo_prev: NDArray, odo_now: NDArray, observation: NDArray,
             hints: NDArray | None = None) -> MCLStep:
        """Predict with the odometry increment, weight with the observation, estimate, resample.

        Parameters
        ----------
        odo_prev, odo_now : ndarray, shape (3,)
            Odometry poses before and after the motion.
        observation : ndarray, shape (n_sectors, 3)
        hints : ndarray, shape (k, 3), optional
            Poses suggested for this view by another source (image pre-retrieval, UWB): a share
            ``hint_share`` of the samples is re-drawn around them after the motion update and
            weighted with the others.

        Returns
        -------
        MCLStep
        """
        obs = np.asarray(observation, float)
        if obs.shape != (self.graph.n_sectors, 3):
            raise ValueError(f"observation must have shape ({self.graph.n_sectors}, 3), got {obs.shape}")
        if not (np.all(np.isfinite(odo_prev)) and np.all(np.isfinite(odo_now))):
            raise ValueError("odometry: non-finite pose")
        if not np.all(np.isfinite(obs)):
            raise ValueError("observation: non-finite features")
        cfg = self.config
        obs = obs / self.gain  # today's illumination residual taken out (MCLConfig.gain_rate)
        adaptive = cfg.error_scale is None and isinstance(self.model, GaussianModel)
        drawn = None
        if self._fresh:
            # global localization, data-driven: the samples start where the first view fits
            self._fresh = False
            drawn = self.sample_observation(obs, cfg.n_samples)
        if drawn is not None:
            # drawn in proportion to p(o | x): the importance weights p(o | x) / q(x) are uniform
            # (weighting them by p(o | x) again would count this view twice)
            self.particles = allp = drawn
            w = np.ones(len(drawn))
            degenerate = False
        else:
            self.particles = sample_motion_odometry(self.particles, np.asarray(odo_prev, float),
                                                    np.asarray(odo_now, float), cfg.alphas, self.rng)
            if hints is not None and len(hints) and cfg.hint_share > 0:
                m = int(round(cfg.hint_share * len(self.particles)))
                if m:
                    self.particles[self.rng.choice(len(self.particles), m, replace=False)] = self.draw_around(hints, m)
            allp = np.vstack([self.particles, self.grounded]) if len(self.grounded) else self.particles
            E = self.errors(allp, obs)
            if adaptive and self.error_rms is None:
                self._start_scale(E)
            w = self.model.likelihood(E / self.error_scale)
            total = float(w.sum())
            degenerate = not (np.isfinite(total) and total > 0)
            if degenerate:
                self.n_degenerate += 1
                w = np.ones(len(allp))
        wr = w[:len(self.particles)]
        s_w, q_w = float(wr.sum()), float(wr @ wr)
        n_eff = s_w * s_w / q_w if q_w > 0 else 0.0
        pose, spread, cw = largest_cluster(self.particles, wr if wr.sum() > 0 else np.ones(len(wr)),
                                           cfg.cluster_cell_m)
        self._n_steps += 1
        self._n_track += 1
        check = cfg.check_every > 0 and drawn is None and self._n_steps % cfg.check_every == 0
        track = cfg.gain_rate > 0 and not degenerate
        # the expected view at the estimate, computed once for the scale, the lock check and the gain
        exp_est = self.graph.expected(pose[None], exact=cfg.exact_rotation) if (adaptive or check or track) else None
        e_est = (float(observation_errors(exp_est, obs, cfg.method, cfg.soc_c)[0]) if (adaptive or check)
                 else math.nan)
        if adaptive:
            self._adapt_scale(e_est)
        if track:
            self._track_gain(exp_est[0].astype(float), obs)
        idx = systematic_resample(w, cfg.n_samples, self.rng)
        new = allp[idx].copy()
        new[:, :2] += self.rng.normal(0, cfg.roughen_m, (cfg.n_samples, 2))
        new[:, 2] += self.rng.normal(0, cfg.roughen_rad, cfg.n_samples)
        if cfg.recovery_alpha_slow > 0 and drawn is None and not degenerate:
            self._recover(new, float(wr.mean()), obs)
        if check and not degenerate:
            self._lock_check(new, e_est, obs, odo_now)  # copied there
        self.particles = new
        return MCLStep(pose, spread, cw, n_eff, degenerate, self.gain.copy())

    def _track_gain(self, expected: NDArray[np.float64], obs: NDArray[np.float64]) -> None:
        """Move the gain towards the ratio of the view (n, 3) to the expected view at the estimate (n, 3)."""
        cfg = self.config
        e = np.abs(expected - obs).mean(axis=-1)
        k = int(soc_error(e, cfg.soc_c, return_k=True)[1]) if cfg.method == "soc" else len(e)
        kept = np.argsort(e)[:k]  # SOC's sectors: an occluded sector does not bias the gain
        ratio = np.log(np.maximum(obs[kept], 1e-3) / np.maximum(expected[kept], 1e-3)).mean(axis=0)
        # log g_t = clip(log g_{t-1} + rate * mean_j log(o_j / (g_{t-1} o^_j)), +-log(1 + limit))
        lim = math.log1p(cfg.gain_limit)
        self.gain = np.exp(np.clip(np.log(self.gain) + cfg.gain_rate * ratio, -lim, lim))


@dataclass
class RunResult:
    """A filter run over a tour: estimates, and errors when the truth is known."""

    poses: NDArray[np.float64]
    spread_m: NDArray[np.float64]
    errors_m: NDArray[np.float64] | None = None
    n_degenerate: int = 0
    extra: dict = field(default_factory=dict)

    def summary(self, loss_m: float = 2.5) -> dict:
        """Mean error, its sigma, % losses (error > ``loss_m``), as the seed's tables."""
        if self.errors_m is None:
            return {"steps": int(len(self.poses))}
        e = self.errors_m
        return {"steps": int(len(e)), "mean_error_m": float(e.mean()), "sd_error_m": float(e.std()),
                "loss_pct": float(100.0 * np.mean(e > loss_m)), "median_error_m": float(np.median(e))}


def run_tour(mcl: OmniviewMCL, odometry: NDArray, features: NDArray, truth: NDArray | None = None,
             hints=None) -> RunResult:
    """Run the filter over a tour (the first step only weights: no motion before it).

    Parameters
    ----------
    mcl : OmniviewMCL
    odometry : ndarray, shape (T, 3)
    features : ndarray, shape (T, n, 3)
    truth : ndarray, shape (T, 3), optional
    hints : sequence of (ndarray (k, 3) or None), length T, optional
        Pose hints per step (see :meth:`OmniviewMCL.step`).

    Returns
    -------
    RunResult
    """
    odo = np.asarray(odometry, float)
    F = np.asarray(features, float)
    if len(odo) != len(F):
        raise ValueError(f"odometry has {len(odo)} steps but features {len(F)}")
    bad = np.flatnonzero(~np.all(np.isfinite(odo), axis=1))
    if len(bad):
        raise ValueError(f"odometry: non-finite pose at step {int(bad[0])}")
    if hints is not None and len(hints) != len(odo):
        raise ValueError(f"hints has {len(hints)} entries but the tour {len(odo)} steps")
    poses, spread = np.empty((len(odo), 3)), np.empty(len(odo))
    for t in range(len(odo)):
        s = mcl.step(odo[max(t - 1, 0)], odo[t], F[t], None if hints is None else hints[t])
        poses[t], spread[t] = s.pose, s.spread_m
    err = None if truth is None else np.hypot(*(poses[:, :2] - np.asarray(truth, float)[:, :2]).T)
    return RunResult(poses, spread, err, mcl.n_degenerate)


__all__ += ["RunResult", "run_tour"]
