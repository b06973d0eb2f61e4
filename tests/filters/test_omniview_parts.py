"""The omniview filter's parts, each through its own public interface, and each one turned off on its own."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from indoorpose.filters.appearance import ReferenceGraph
from indoorpose.filters.omniview import (
    AdaptiveErrorScale,
    AugmentedRecovery,
    ErrorScaleConfig,
    GainConfig,
    GainTracker,
    HintConfig,
    LockCheck,
    LockCheckConfig,
    MCLConfig,
    NodeProposal,
    OmniviewMCL,
    ProposalConfig,
    RecoveryConfig,
    draw_around,
    run_tour,
)


@pytest.fixture(scope="module")
def corridor():
    """A 30 m corridor of 60 nodes with distinct random views, and a tour along it seen through those views."""
    rng = np.random.default_rng(0)
    x = np.linspace(0.0, 30.0, 61)
    poses = np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])
    graph = ReferenceGraph(poses, rng.uniform(0.1, 0.9, (len(x), 16, 3)))
    t = np.arange(0, 120)
    truth = np.column_stack([5.0 + 0.15 * t, np.zeros(len(t)), np.zeros(len(t))])
    features = graph.expected(truth, exact=True) + rng.normal(0, 0.01, (len(t), 16, 3))
    return graph, truth, np.clip(features, 0, 1)


def test_error_scale_follows_its_running_rms_formula():
    scale = AdaptiveErrorScale(ErrorScaleConfig(adapt_rate=0.1, start_factor=0.5, start_weight_steps=2))
    assert scale.value == 1.0 and not scale.started
    scale.start(np.array([0.08, 0.04, np.nan]))
    assert scale.rms == pytest.approx(0.02)  # half the smallest finite error
    scale.update(0.05)  # a = max(0.1, 1 / 3)
    assert scale.rms == pytest.approx(math.sqrt(2 / 3 * 0.02 ** 2 + 1 / 3 * 0.05 ** 2))
    assert scale.value == pytest.approx(scale.rms / 0.14)
    before = scale.rms
    scale.update(float("nan"))
    assert scale.rms == before
    assert AdaptiveErrorScale(ErrorScaleConfig.off()).value == 1.0
    assert AdaptiveErrorScale(ErrorScaleConfig(), applies=False).value == 1.0
    with pytest.raises(ValueError, match="adapt_rate"):
        ErrorScaleConfig(adapt_rate=0.0)


@given(st.floats(0.9, 1.1), st.floats(0.9, 1.1), st.floats(0.9, 1.1))
@settings(max_examples=25, deadline=None)
def test_gain_tracker_converges_to_a_constant_gain_and_stays_in_its_limits(r, g, b):
    rng = np.random.default_rng(1)
    expected = rng.uniform(0.2, 0.8, (16, 3))
    truth = np.array([r, g, b])
    tracker = GainTracker(GainConfig(rate=0.2, limit=0.08))
    for _ in range(200):
        tracker.update(expected, tracker.correct(expected * truth), "coc", 0.01)
    clipped = np.clip(truth, 1 / 1.08, 1.08)
    np.testing.assert_allclose(tracker.gain, clipped, rtol=1e-6)
    off = GainTracker(GainConfig.off())
    off.update(expected, expected * truth, "soc", 0.01)
    assert not off.active and np.array_equal(off.gain, np.ones(3))


def test_recovery_shares_follow_the_two_averages():
    rec = AugmentedRecovery(RecoveryConfig(alpha_slow=0.1, alpha_fast=0.5, min_fraction=0.05))
    assert rec.share(1.0) == 0.0  # the first step only starts the averages
    assert rec.share(1.0) == 0.0  # steady: fast == slow
    share = rec.share(0.2)  # a sudden drop: the fast average falls below the slow one
    w_slow, w_fast = 1.0 + 0.1 * (0.2 - 1.0), 1.0 + 0.5 * (0.2 - 1.0)
    assert share == pytest.approx(1.0 - w_fast / w_slow)
    assert not RecoveryConfig().active and RecoveryConfig.resetting().active
    with pytest.raises(ValueError, match="alpha_slow < alpha_fast"):
        RecoveryConfig(alpha_slow=0.5, alpha_fast=0.1)


def test_hints_draw_equally_around_each_hint_and_unknown_headings_are_uniform():
    rng = np.random.default_rng(2)
    hints = np.array([[1.0, 2.0, 0.5], [10.0, -3.0, np.nan]])
    drawn = draw_around(hints, 4000, HintConfig(jitter_m=0.2, jitter_rad=0.05), rng)
    first, second = drawn[::2], drawn[1::2]
    np.testing.assert_allclose(first[:, :2].mean(axis=0), [1.0, 2.0], atol=0.02)
    assert first[:, :2].std(axis=0) == pytest.approx([0.2, 0.2], rel=0.1)
    assert abs(first[:, 2].mean() - 0.5) < 0.01 and second[:, 2].std() > 1.5
    with pytest.raises(ValueError, match="share"):
        HintConfig(share=1.5)


def test_lock_check_is_due_every_n_steps_and_never_when_off():
    on, off = LockCheck(LockCheckConfig(every=4)), LockCheck(LockCheckConfig.off())
    assert [s for s in range(1, 13) if on.due(s)] == [4, 8, 12]
    assert not any(off.due(s) for s in range(1, 100))


def test_node_proposal_draws_where_the_view_fits(corridor):
    graph, truth, features = corridor
    proposal = NodeProposal(graph, "soc", 0.01, 0.8, ProposalConfig(jitter_m=0.1))
    E = proposal.node_errors(features[30], every=4)
    assert E.shape == (len(graph), graph.ROTATION_STEPS // 4)
    drawn = proposal.draw(E.ravel(), 500, 4, lambda e: np.exp(-0.5 * (e / 0.02) ** 2), np.random.default_rng(3))
    assert np.median(np.abs(drawn[:, 0] - truth[30, 0])) < 0.5
    assert proposal.draw(E.ravel(), 10, 4, lambda e: np.zeros_like(e), np.random.default_rng(3)) is None


def _run(graph, truth, features, **parts):
    mcl = OmniviewMCL(graph, MCLConfig(n_samples=800, n_grounded=20, **parts), np.random.default_rng(5))
    result = run_tour(mcl, truth, features, truth)
    return mcl, result


def test_the_filter_with_every_part_localizes_the_corridor_tour(corridor):
    graph, truth, features = corridor
    mcl, result = _run(graph, truth, features)
    assert np.median(result.errors_m[20:]) < 0.5
    assert mcl.scale.started and mcl.lock.n_track == len(truth)


@pytest.mark.parametrize("part, off, inert", [
    ("scale", ErrorScaleConfig.off(), lambda mcl: mcl.error_scale == 1.0 and mcl.scale.rms is None),
    ("lock", LockCheckConfig.off(), lambda mcl: mcl.lock.last_ratio is None and mcl.lock.n_resets == 0),
    ("gain", GainConfig.off(), lambda mcl: np.array_equal(mcl.gain, np.ones(3))),
    ("recovery", RecoveryConfig(), lambda mcl: mcl.recovery.w_slow is None),
    ("proposal", ProposalConfig(start="uniform"), lambda mcl: mcl.n_steps > 0),
])
def test_each_part_turns_off_on_its_own(corridor, part, off, inert):
    """With one part off, that part does nothing and the others still run (the ablation's premise)."""
    graph, truth, features = corridor
    mcl, result = _run(graph, truth, features, **{part: off})
    assert inert(mcl)
    if part != "scale":
        assert mcl.scale.started  # the adaptive scale still ran
    if part != "lock":
        assert mcl.lock.last_ratio is not None  # the lock check still ran
    if part != "gain":
        assert not np.array_equal(mcl.gain, np.ones(3))  # the gain tracker still ran
    assert np.all(np.isfinite(result.poses))


def test_a_uniform_start_spends_its_first_step_weighting_not_drawing(corridor):
    graph, truth, features = corridor
    uniform = OmniviewMCL(graph, MCLConfig(n_samples=500, proposal=ProposalConfig(start="uniform")),
                          np.random.default_rng(6))
    observed = OmniviewMCL(graph, MCLConfig(n_samples=500), np.random.default_rng(6))
    before = uniform.particles.copy()
    s_u = uniform.step(truth[0], truth[0], features[0])
    s_o = observed.step(truth[0], truth[0], features[0])
    # the observation start draws its samples with uniform importance weights: n_eff is the sample count
    assert s_o.n_eff == pytest.approx(500) and s_u.n_eff < 500
    assert not np.array_equal(before, uniform.particles)


def test_the_seed_filter_is_ours_with_every_addition_off():
    seed = MCLConfig.seed_filter()
    assert (seed.n_samples, seed.n_grounded) == (6000, 200)
    assert seed.proposal.start == "uniform" and seed.scale.fixed == 1.0
    assert seed.lock.every == 0 and seed.gain.rate == 0 and not seed.recovery.active
    ours = MCLConfig()
    assert ours.proposal.start == "observation" and ours.scale.fixed is None and ours.lock.every > 0
