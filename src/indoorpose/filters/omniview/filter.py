"""Omniview Monte Carlo localization (seed 003 [Gross2003]): the SIR particle filter on a reference graph.

One step (seed 003 section II-2): move every sample by the odometry increment with noise
(:func:`~indoorpose.filters.particles.sample_motion_odometry`, AMCL's alpha1-4), compute each sample's expected
observation from the reference graph, its error ``E`` against the current observation, its weight ``p = f(E)``;
estimate the pose from the weighted cloud's largest cluster; resample (systematic) from the regular and the
grounded samples together, and roughen the copies (low-weight samples are thus re-placed next to high-weight
ones). That is the seed's filter.

Our additions are parts with their own settings and state, each of which can be turned off:

==========================  ========================================  =====================================
part                        module                                    off
==========================  ========================================  =====================================
observation start           :mod:`~.proposal` (``NodeProposal``)      ``ProposalConfig(start="uniform")``
adaptive error scale        :mod:`~.error_scale`                      ``ErrorScaleConfig.off()`` (scale 1)
lock check                  :mod:`~.lock_check`                       ``LockCheckConfig.off()``
illumination gain tracking  :mod:`~.gain`                             ``GainConfig.off()``
augmented-MCL recovery      :mod:`~.recovery`                         off by default (``alpha_slow = 0``)
pose hints                  :mod:`~.hints`                            no hints given, or ``share = 0``
==========================  ========================================  =====================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from indoorpose.filters.appearance import ReferenceGraph
from indoorpose.filters.omniview.error_scale import AdaptiveErrorScale, ErrorScaleConfig
from indoorpose.filters.omniview.gain import GainConfig, GainTracker
from indoorpose.filters.omniview.hints import HintConfig, draw_around
from indoorpose.filters.omniview.lock_check import LockCheck, LockCheckConfig
from indoorpose.filters.omniview.observation import GaussianModel, observation_errors, table_soc_errors
from indoorpose.filters.omniview.proposal import NodeProposal, ProposalConfig, sample_free
from indoorpose.filters.omniview.recovery import AugmentedRecovery, RecoveryConfig
from indoorpose.filters.particles import largest_cluster, sample_motion_odometry, systematic_resample
from indoorpose.kernels import compiled_kernels
from indoorpose.vocabulary import COMPARISON_ALIASES, COMPARISON_METHODS, ComparisonMethod, one_of

__all__ = ["MCLConfig", "MCLStep", "OmniviewMCL", "RunResult", "run_tour"]


@dataclass(frozen=True)
class MCLConfig:
    """Settings of :class:`OmniviewMCL`: the particle filter's own, and one config per part.

    Attributes
    ----------
    n_samples : int
        Regular samples (seed: 6000).
    n_grounded : int
        Grounded samples with fixed poses spread over the free space (seed: 200).
    method : {"soc", "coc", "coc-l2"}
        The observation comparison (:func:`~indoorpose.filters.omniview.observation.observation_errors`).
    soc_c : float
        SOC's offset constant c.
    alphas : tuple of 4 floats
        AMCL's odometry noise: rotation from rotation, rotation from translation, translation from translation,
        translation from rotation.
    roughen_m, roughen_rad : float
        Jitter of resampled copies (re-placement in the neighbourhood of high-weight samples).
    free_radius_m : float
        The free space is where the graph is: within this distance of a node.
    cluster_cell_m : float
        Cell size of the histogram that finds the largest cluster.
    exact_rotation : bool
        Rotate expected observations at the exact heading instead of the graph's 1/64-turn table.
    proposal : ProposalConfig
        The global start (observation or uniform) and the spread of poses drawn around nodes.
    scale : ErrorScaleConfig
        The error scale (adaptive or fixed).
    lock : LockCheckConfig
    gain : GainConfig
    recovery : RecoveryConfig
    hints : HintConfig
    """

    n_samples: int = 6000
    n_grounded: int = 200
    method: ComparisonMethod = "soc"
    soc_c: float = 0.01
    alphas: tuple = (0.05, 0.01, 0.05, 0.01)
    roughen_m: float = 0.05
    roughen_rad: float = 0.02
    free_radius_m: float = 0.8
    cluster_cell_m: float = 1.0
    exact_rotation: bool = False
    proposal: ProposalConfig = field(default_factory=ProposalConfig)
    scale: ErrorScaleConfig = field(default_factory=ErrorScaleConfig)
    lock: LockCheckConfig = field(default_factory=LockCheckConfig)
    gain: GainConfig = field(default_factory=GainConfig)
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
    hints: HintConfig = field(default_factory=HintConfig)

    @classmethod
    def seed_filter(cls, n_samples: int = 6000, n_grounded: int = 200, method: str = "soc") -> "MCLConfig":
        """Seed 003's plain filter: uniform global start, sigma on the raw errors (error scale 1), no gain
        tracking, no lock check, no recovery but the grounded samples, 6000 + 200 samples."""
        return cls(n_samples=n_samples, n_grounded=n_grounded, method=method,  # type: ignore[arg-type]
                   proposal=ProposalConfig(start="uniform"), scale=ErrorScaleConfig.off(), lock=LockCheckConfig.off(),
                   gain=GainConfig.off(), recovery=RecoveryConfig())

    def __post_init__(self) -> None:
        if self.n_samples < 1 or self.n_grounded < 0:
            raise ValueError(f"n_samples must be >= 1 and n_grounded >= 0, got {self.n_samples}, {self.n_grounded}")
        if self.method in COMPARISON_ALIASES:
            object.__setattr__(self, "method", COMPARISON_ALIASES[self.method])
        one_of(self.method, COMPARISON_METHODS, "method")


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
        The illumination gain estimate (R, G, B) after this step.
    """

    pose: NDArray[np.float64]
    spread_m: float
    cluster_weight: float
    n_eff: float
    degenerate: bool = False
    gain: NDArray[np.float64] | None = None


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
    proposal : NodeProposal
    scale : AdaptiveErrorScale
    lock : LockCheck
    gain_tracker : GainTracker
    recovery : AugmentedRecovery
    n_degenerate : int
        Steps whose likelihoods were all zero (uniform weights were used).
    n_injected : int
        Samples re-drawn by the recovery and the lock check.
    """

    def __init__(self, graph: ReferenceGraph, config: MCLConfig | None = None,
                 rng: np.random.Generator | None = None, model=None) -> None:
        self.graph = graph
        self.config = cfg = config or MCLConfig()
        self.rng = rng or np.random.default_rng()
        self.model = model or GaussianModel()
        self.proposal = NodeProposal(graph, cfg.method, cfg.soc_c, cfg.free_radius_m, cfg.proposal)
        self.scale = AdaptiveErrorScale(cfg.scale, applies=isinstance(self.model, GaussianModel))
        self.lock = LockCheck(cfg.lock)
        self.gain_tracker = GainTracker(cfg.gain)
        self.recovery = AugmentedRecovery(cfg.recovery)
        self.grounded = self.sample_free(cfg.n_grounded)
        self.particles = self.sample_free(cfg.n_samples)
        self.n_degenerate = 0
        self.n_injected = 0
        self._n_steps = 0
        self._fresh = cfg.proposal.start == "observation"

    @property
    def error_scale(self) -> float:
        """The divisor applied to observation errors this step (:class:`ErrorScaleConfig`)."""
        return self.scale.value

    @property
    def n_steps(self) -> int:
        """Steps run so far."""
        return self._n_steps

    @property
    def gain(self) -> NDArray[np.float64]:
        """The illumination gain estimate (R, G, B)."""
        return self.gain_tracker.gain

    def sample_free(self, n: int, rng: np.random.Generator | None = None) -> NDArray[np.float64]:
        """``n`` poses uniform over the free space, headings uniform (default: the filter's generator)."""
        return sample_free(self.graph, n, self.config.free_radius_m, rng or self.rng)

    def errors(self, poses: NDArray[np.float64], observation: NDArray[np.float64]) -> NDArray[np.float64]:
        """Raw observation errors E (mean absolute units) of poses (P, 3) for one view (n, 3) (shape (P,)); SOC from
        the rotation table in one compiled loop when the process runs compiled kernels (the same errors)."""
        cfg = self.config
        if cfg.method == "soc" and not cfg.exact_rotation and compiled_kernels():
            rows, w0 = self.graph.table_rows(poses)
            return table_soc_errors(self.graph.rotation_table(), rows, w0, observation, cfg.soc_c)
        expected = self.graph.expected(poses, exact=self.config.exact_rotation)
        return observation_errors(expected, observation, self.config.method, self.config.soc_c)

    def likelihood_of_errors(self, E: NDArray[np.float64]) -> NDArray[np.float64]:
        """``p(o | x)`` of raw errors at the current error scale (any shape)."""
        return self.model.likelihood(E / self.scale.value)

    def likelihood(self, poses: NDArray[np.float64], observation: NDArray[np.float64]) -> NDArray[np.float64]:
        """``p(o | x)`` for poses (P, 3) and one observation (n, 3) at the current error scale (shape (P,))."""
        return self.likelihood_of_errors(self.errors(poses, observation))

    def node_errors(self, observation: NDArray[np.float64], every: int = 1) -> NDArray[np.float64]:
        """Raw errors of a view at every node and tabled heading (:meth:`NodeProposal.node_errors`)."""
        return self.proposal.node_errors(observation, every)

    def sample_observation(self, observation: NDArray[np.float64], n: int,
                           every: int = 1) -> NDArray[np.float64] | None:
        """``n`` poses drawn in proportion to the view's likelihood over nodes and headings.

        Before the adaptive scale has started, it starts from this view's smallest node error. Returns None
        when every likelihood is zero.
        """
        E = self.proposal.node_errors(observation, every).ravel()
        if self.config.scale.fixed is None and not self.scale.started:
            self.scale.start(E)
        return self.proposal.draw(E, n, every, self.likelihood_of_errors, self.rng)

    def draw_around(self, hints: NDArray[np.float64], n: int) -> NDArray[np.float64]:
        """``n`` samples around pose hints (k, 3) (:func:`~indoorpose.filters.omniview.hints.draw_around`)."""
        return draw_around(hints, n, self.config.hints, self.rng)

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
            ``config.hints.share`` of the samples is re-drawn around them after the motion update and weighted
            with the others.

        Returns
        -------
        MCLStep
        """
        cfg = self.config
        obs = self.gain_tracker.correct(self._checked(odo_prev, odo_now, observation))  # illumination residual out
        drawn = None
        if self._fresh:
            # global localization, data-driven: the samples start where the first view fits
            self._fresh = False
            drawn = self.sample_observation(obs, cfg.n_samples)
        if drawn is not None:
            # drawn in proportion to p(o | x): the importance weights p(o | x) / q(x) are uniform
            # (weighting them by p(o | x) again would count this view twice)
            self.particles = allp = drawn
            w, degenerate = np.ones(len(drawn)), False
        else:
            allp, w, degenerate = self._move_and_weigh(odo_prev, odo_now, obs, hints)
        wr = w[:len(self.particles)]
        s_w, q_w = float(wr.sum()), float(wr @ wr)
        n_eff = s_w * s_w / q_w if q_w > 0 else 0.0
        pose, spread, cw = largest_cluster(self.particles, wr if wr.sum() > 0 else np.ones(len(wr)),
                                           cfg.cluster_cell_m)
        self._n_steps += 1
        self.lock.tick()
        check = drawn is None and self.lock.due(self._n_steps)
        e_est = self._follow_estimate(pose, obs, check, degenerate)
        # resample from the regular and grounded samples together, then roughen the copies
        idx = systematic_resample(w, cfg.n_samples, self.rng)
        new = allp[idx].copy()
        new[:, :2] += self.rng.normal(0, cfg.roughen_m, (cfg.n_samples, 2))
        new[:, 2] += self.rng.normal(0, cfg.roughen_rad, cfg.n_samples)
        if self.recovery.config.active and drawn is None and not degenerate:
            self._recover(new, float(wr.mean()), obs)
        if check and not degenerate:
            self.n_injected += self.lock.check(new, e_est, obs, odo_now, self.proposal, self.errors,
                                               self.likelihood_of_errors, self.rng)
        self.particles = new
        return MCLStep(pose, spread, cw, n_eff, degenerate, self.gain.copy())

    def _checked(self, odo_prev: NDArray, odo_now: NDArray, observation: NDArray) -> NDArray[np.float64]:
        """The observation as floats (n_sectors, 3), after refusing a wrong shape or non-finite values."""
        obs = np.asarray(observation, float)
        if obs.shape != (self.graph.n_sectors, 3):
            raise ValueError(f"observation must have shape ({self.graph.n_sectors}, 3), got {obs.shape}")
        if not (np.all(np.isfinite(odo_prev)) and np.all(np.isfinite(odo_now))):
            raise ValueError("odometry: non-finite pose")
        if not np.all(np.isfinite(obs)):
            raise ValueError("observation: non-finite features")
        return obs

    def _move_and_weigh(self, odo_prev, odo_now, obs: NDArray[np.float64], hints: NDArray | None):
        """The motion update (some samples re-drawn around ``hints``) and the weights of the regular and grounded
        samples: ``(samples, weights, degenerate)``; uniform weights when every likelihood is zero."""
        cfg = self.config
        self.particles = sample_motion_odometry(self.particles, np.asarray(odo_prev, float),
                                                np.asarray(odo_now, float), cfg.alphas, self.rng)
        if hints is not None and len(hints) and cfg.hints.share > 0:
            m = int(round(cfg.hints.share * len(self.particles)))
            if m:
                self.particles[self.rng.choice(len(self.particles), m, replace=False)] = self.draw_around(hints, m)
        allp = np.vstack([self.particles, self.grounded]) if len(self.grounded) else self.particles
        E = self.errors(allp, obs)
        if self.scale.adaptive and not self.scale.started:
            self.scale.start(E)
        w = self.likelihood_of_errors(E)
        total = float(w.sum())
        degenerate = not (np.isfinite(total) and total > 0)
        if degenerate:
            self.n_degenerate += 1
            w = np.ones(len(allp))
        return allp, w, degenerate

    def _follow_estimate(self, pose: NDArray[np.float64], obs: NDArray[np.float64], check: bool,
                         degenerate: bool) -> float:
        """The estimate's error (NaN when nothing needs it), given to the adaptive scale and the gain tracker; the
        expected view at the estimate is computed once for the scale, the lock check and the gain."""
        cfg = self.config
        adaptive = self.scale.adaptive
        track = self.gain_tracker.active and not degenerate
        if not (adaptive or check or track):
            return math.nan
        exp_est = self.graph.expected(pose[None], exact=cfg.exact_rotation)
        e_est = (float(observation_errors(exp_est, obs, cfg.method, cfg.soc_c)[0]) if (adaptive or check)
                 else math.nan)
        if adaptive:
            self.scale.update(e_est)
        if track:
            self.gain_tracker.update(exp_est[0].astype(float), obs, cfg.method, cfg.soc_c)
        return e_est

    def _recover(self, new: NDArray[np.float64], w_avg: float, obs: NDArray[np.float64]) -> None:
        """Augmented MCL: replace a share of the resampled set (in place) by draws where the view fits."""
        share = self.recovery.share(w_avg)
        if share <= 0:
            return
        m = int(round(share * len(new)))
        drawn = self.sample_observation(obs, m, every=4)
        if drawn is not None:
            new[self.rng.choice(len(new), m, replace=False)] = drawn
            self.n_injected += m


@dataclass
class RunResult:
    """A filter run over a tour: estimates, and errors when the truth is known."""

    poses: NDArray[np.float64]
    spread_m: NDArray[np.float64]
    errors_m: NDArray[np.float64] | None = None
    n_degenerate: int = 0
    extra: dict = field(default_factory=dict)

    def errors(self) -> NDArray[np.float64]:
        """The position errors [m], shape (T,); ValueError when the run was given no truth."""
        if self.errors_m is None:
            raise ValueError("this run was given no ground truth: it has no errors")
        return self.errors_m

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
