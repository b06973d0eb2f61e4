"""Seed 003: panorama features, the reference graph, SOC/COC, the particle filter, the store simulator."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from indoorpose._io import FileFormatError
from indoorpose.filters.appearance import OmniCamera, ReferenceGraph, Unwrapper, rotate_features, sector_features
from indoorpose.filters.omniview import (
    EmpiricalModel,
    ErrorScaleConfig,
    GainConfig,
    GaussianModel,
    LockCheckConfig,
    MCLConfig,
    OmniviewMCL,
    ProposalConfig,
    RecoveryConfig,
    coc_error,
    run_tour,
    soc_error,
)
from indoorpose.filters.particles import odometry_move, sample_motion_odometry, systematic_resample
from indoorpose.sim.store import (
    People,
    StoreConfig,
    Viewing,
    make_store,
    make_tour,
    omni_image_from_panorama,
    render_panoramas,
)


@pytest.fixture(scope="module")
def small_world():
    rng = np.random.default_rng(3)
    plan = make_store(rng, StoreConfig(width_m=24.0, height_m=18.0, cross_aisles=3, open_blocks=1))
    teach = make_tour(plan, rng, 150.0, cover=True, recalibrate_every_m=150.0, odometry_noise=(0.002, 0.0003))
    F = sector_features(render_panoramas(plan, teach.truth, Viewing(), rng), 16)
    graph = ReferenceGraph.teach(teach.odometry, F)
    return plan, teach, graph, rng


def test_unwrap_recovers_the_panorama_features():
    rng = np.random.default_rng(0)
    plan = make_store(rng)
    pano = render_panoramas(plan, np.array([[5.0, 1.2, 0.3]]), Viewing(pixel_noise=0.0), rng)[0]
    omni = omni_image_from_panorama(pano)
    un = Unwrapper(OmniCamera(), cols=pano.shape[1], rows=pano.shape[0])
    back = un(omni)
    # sector means agree to 2 % of full scale (bilinear resampling, 8-bit quantization)
    np.testing.assert_allclose(sector_features(back, 16), sector_features(pano, 16), atol=0.02)
    np.testing.assert_allclose(un.ring_mean_rgb(omni), [1, 1, 1], atol=0.01)


def test_unwrap_bad_images_are_named():
    un = Unwrapper(OmniCamera())
    with pytest.raises(ValueError, match="frame.png: image is 320x240 but the omni camera is 640x480"):
        un(np.zeros((240, 320, 3), np.uint8), name="frame.png")
    with pytest.raises(ValueError, match="no white reference ring"):
        un(np.zeros((480, 640, 3), np.uint8), name="black.png")
    with pytest.raises(ValueError, match="colour image"):
        un(np.zeros((480, 640), np.uint8))


def test_omni_camera_file_round_trip_and_errors(tmp_path):
    cam = OmniCamera(cx=321.0, cy=239.5, r_inner=50.0, r_outer=190.0)
    cam.save(tmp_path / "omni.yaml")
    assert OmniCamera.load(tmp_path / "omni.yaml") == cam
    (tmp_path / "bad.yaml").write_text("omni: {cx: 1, cy: 2, r_inner: 10}\n")
    with pytest.raises(FileFormatError, match="omni.r_outer is missing"):
        OmniCamera.load(tmp_path / "bad.yaml")
    (tmp_path / "bad2.yaml").write_text("omni: {cx: 1, cy: 2, r_inner: 10, r_outer: 5}\n")
    with pytest.raises(FileFormatError, match="r_inner < r_outer"):
        OmniCamera.load(tmp_path / "bad2.yaml")


def test_rotate_features_integer_and_fractional_shifts():
    rng = np.random.default_rng(1)
    F = rng.uniform(0, 1, (16, 3))
    np.testing.assert_allclose(rotate_features(F, np.array(3.0)), np.roll(F, -3, axis=0), atol=1e-12)
    np.testing.assert_allclose(rotate_features(F, np.array(16.0)), F, atol=1e-12)
    np.testing.assert_allclose(rotate_features(F, np.array(-1.0)), np.roll(F, 1, axis=0), atol=1e-12)
    half = rotate_features(F, np.array(0.5))
    np.testing.assert_allclose(half, 0.5 * (F + np.roll(F, -1, axis=0)), atol=1e-12)


def _expected_loop(graph: ReferenceGraph, pose) -> np.ndarray:
    """Straightforward per-particle reference of the expected observation (seed 003 II-2)."""
    n = graph.n_sectors
    d = np.hypot(graph.poses[:, 0] - pose[0], graph.poses[:, 1] - pose[1])
    i0, i1 = np.argsort(d)[:2]
    out = []
    for i in (i0, i1):
        s = (pose[2] - graph.poses[i, 2]) * n / (2 * math.pi)
        v = np.empty((n, 3))
        for j in range(n):
            f = j + s
            lo = math.floor(f)
            t = f - lo
            v[j] = (1 - t) * graph.features[i, lo % n] + t * graph.features[i, (lo + 1) % n]
        out.append(v)
    w0 = d[i1] / (d[i0] + d[i1])
    return w0 * out[0] + (1 - w0) * out[1]


def test_expected_observation_vectorized_equals_loop(small_world):
    _, _, graph, _ = small_world
    rng = np.random.default_rng(2)
    P = np.column_stack([rng.uniform(1, 23, 200), rng.uniform(1, 17, 200), rng.uniform(-7, 7, 200)])
    exact = graph.expected(P, exact=True)
    ref = np.array([_expected_loop(graph, p) for p in P])
    np.testing.assert_allclose(exact, ref, atol=1e-6)
    # the rotation table quantizes the heading to 1/64 turn: within a 1/8-sector interpolation step
    table = graph.expected(P)
    step = np.abs(np.diff(np.concatenate([graph.features, graph.features[:, :1]], axis=1), axis=1)).max()
    assert np.abs(table - exact).max() <= step / 8 + 1e-6
    # at a node's own pose the expected observation is the node's view
    np.testing.assert_allclose(graph.expected(graph.poses[:5], exact=True), graph.features[:5], atol=1e-6)


def test_graph_teaching_spacing_and_round_trip(small_world, tmp_path):
    _, teach, graph, _ = small_world
    assert 50 < len(graph) < len(teach.truth)
    d, _ = graph.tree.query(teach.odometry[:, :2])
    assert d.max() <= 0.5 + 1e-9  # every tour pose has a node within the position threshold
    graph.save(tmp_path / "g.npz")
    back = ReferenceGraph.load(tmp_path / "g.npz")
    np.testing.assert_array_equal(back.poses, graph.poses)
    np.testing.assert_array_equal(back.features, graph.features)
    assert back.metadata["nodes"] == len(graph)
    with pytest.raises(FileFormatError, match="no such file"):
        ReferenceGraph.load(tmp_path / "missing.npz")
    np.savez(tmp_path / "one.npz", poses=np.zeros((1, 3)), features=np.zeros((1, 16, 3)))
    with pytest.raises(FileFormatError, match="at least 2 nodes"):
        ReferenceGraph.load(tmp_path / "one.npz")


def test_soc_readings_on_clean_and_occluded_views():
    """The layout-lost formula: with a plain sum k = 1 always wins; with the mean SOC keeps the clean sectors."""
    rng = np.random.default_rng(4)
    clean = rng.uniform(0.01, 0.03, 16)
    occluded = clean.copy()
    occluded[:5] = rng.uniform(0.3, 0.5, 5)  # 5 of 16 sectors covered by a person
    for e in (clean, occluded):
        _, k_sum = soc_error(e, reading="sum", return_k=True)
        assert k_sum == 1
    E_clean, k_clean = soc_error(clean, return_k=True)
    E_occ, k_occ = soc_error(occluded, return_k=True)
    assert k_clean == 16 and k_occ == 11
    # SOC ignores the occluded sectors: its error stays near the clean one, COC's does not
    assert E_occ < 1.5 * E_clean
    assert coc_error(np.repeat(occluded[:, None], 3, axis=1)) > 5 * E_clean
    # on a clean view with equal sector errors SOC equals COC (the same scale for sigma)
    flat = np.full(16, 0.02)
    assert soc_error(flat) == pytest.approx(coc_error(np.repeat(flat[:, None], 3, axis=1)))


@given(st.lists(st.floats(0.0, 10.0), min_size=1, max_size=50), st.integers(1, 500), st.integers(0, 2**31))
def test_systematic_resample_counts(weights, n, seed):
    w = np.asarray(weights)
    if w.sum() <= 0:
        w = np.ones_like(w)
    idx = systematic_resample(w, n, np.random.default_rng(seed))
    counts = np.bincount(idx, minlength=len(w))
    assert counts.sum() == n
    # each sample is drawn floor or ceil of its expected count (the property of systematic resampling)
    assert np.all(np.abs(counts - n * w / w.sum()) < 1.0 + 1e-9)


def test_filter_localizes_on_an_unknown_tour(small_world):
    plan, _, graph, rng = small_world
    tour = make_tour(plan, rng, 60.0)
    F = sector_features(render_panoramas(plan, tour.truth, Viewing(luminance=1.02, pixel_noise=0.03), rng), 16)
    for start in ("observation", "uniform"):
        mcl = OmniviewMCL(graph, MCLConfig(n_samples=2000, proposal=ProposalConfig(start=start)),
                          np.random.default_rng(0))
        r = run_tour(mcl, tour.odometry, F, tour.truth)
        # global localization from no prior, then tracking
        tail = r.errors_m[int(0.4 * len(r.errors_m)):]
        assert np.median(tail) < 0.6 and np.quantile(tail, 0.9) < 2.0, start
        assert mcl.scale.rms is not None and 0.005 < mcl.scale.rms < 0.1


def test_observation_start_puts_samples_at_the_true_pose(small_world):
    """The data-driven start draws far more samples near the true pose than a uniform start does."""
    plan, teach, graph, _ = small_world
    rng = np.random.default_rng(5)
    truth = teach.truth[rng.choice(len(teach.truth), 6, replace=False)]
    F = sector_features(render_panoramas(plan, truth, Viewing(pixel_noise=0.03), rng), 16)
    free_area = len(graph) * 0.5  # a crude bound: under 1 m^2 of free space per node
    for pose, obs in zip(truth, F):
        mcl = OmniviewMCL(graph, MCLConfig(n_samples=3000), np.random.default_rng(1))
        drawn = mcl.sample_observation(obs, 3000)
        dpos = np.hypot(*(drawn[:, :2] - pose[:2]).T)
        dphi = np.abs(np.angle(np.exp(1j * (drawn[:, 2] - pose[2]))))
        near = np.mean((dpos < 1.0) & (dphi < 0.3))
        uniform = math.pi * 1.0 / free_area * (0.6 / (2 * math.pi))  # expected share of a uniform start
        assert near > 20 * uniform, (pose, near, uniform)
        # the scale starts from this view's best node errors (raw mean absolute units)
        assert mcl.scale.rms is not None and 0.0 < mcl.scale.rms < 0.05


def test_adaptive_error_scale_widens_under_occlusion(small_world):
    plan, _, graph, _ = small_world
    rng = np.random.default_rng(11)
    tour = make_tour(plan, rng, 40.0)
    rms = {}
    for occ in (0.0, 50.0):
        F = sector_features(render_panoramas(plan, tour.truth, Viewing(pixel_noise=0.03, occlusion_pct=occ),
                                             np.random.default_rng(2)), 16)
        mcl = OmniviewMCL(graph, MCLConfig(n_samples=1500), np.random.default_rng(0))
        run_tour(mcl, tour.odometry, F, tour.truth)
        rms[occ] = mcl.scale.rms
        assert mcl.error_scale == pytest.approx(mcl.scale.rms / ErrorScaleConfig().rms_seed_units)
    assert rms[50.0] > 1.5 * rms[0.0]
    fixed = OmniviewMCL(graph, MCLConfig(n_samples=100, scale=ErrorScaleConfig(fixed=0.3)), np.random.default_rng(0))
    fixed.step(np.zeros(3), np.zeros(3), F[0])
    assert fixed.error_scale == 0.3 and fixed.scale.rms is None
    with pytest.raises(ValueError, match="error scale"):
        ErrorScaleConfig(fixed=0.0)
    with pytest.raises(ValueError, match="start"):
        ProposalConfig(start="prior")


@pytest.mark.slow
def test_sensor_resetting_recovers_a_kidnapped_robot_faster(small_world):
    """Carried to another aisle mid-tour: augmented MCL's resetting recovers sooner than grounded samples alone."""
    plan, _, graph, _ = small_world
    rng = np.random.default_rng(21)
    a = make_tour(plan, rng, 45.0)
    b = make_tour(plan, rng, 40.0)
    while np.hypot(*(b.truth[0, :2] - a.truth[-1, :2])) < 8.0:  # carried at least 8 m away
        b = make_tour(plan, rng, 40.0)
    view = Viewing(pixel_noise=0.03)
    Fa = sector_features(render_panoramas(plan, a.truth, view, rng), 16)
    Fb = sector_features(render_panoramas(plan, b.truth, view, rng), 16)
    # odometry sees no jump: tour b's increments continue from tour a's last odometry pose
    inc = np.diff(b.odometry, axis=0)
    c, s_ = math.cos(a.odometry[-1, 2] - b.odometry[0, 2]), math.sin(a.odometry[-1, 2] - b.odometry[0, 2])
    odo_b = a.odometry[-1] + np.vstack([np.zeros(3), np.cumsum(np.column_stack(
        [inc[:, 0] * c - inc[:, 1] * s_, inc[:, 0] * s_ + inc[:, 1] * c, inc[:, 2]]), axis=0)])
    odo = np.vstack([a.odometry, odo_b])
    truth = np.vstack([a.truth, b.truth])
    F = np.vstack([Fa, Fb])
    t0 = len(a.truth)
    recovered = {}
    for name, alpha in (("grounded", 0.0), ("resetting", 0.01)):
        steps = []
        for seed in range(3):
            mcl = OmniviewMCL(graph, MCLConfig(n_samples=1500, n_grounded=30,
                                               recovery=RecoveryConfig(alpha_slow=alpha, alpha_fast=0.2)),
                              np.random.default_rng(seed))
            e = run_tour(mcl, odo, F, truth).errors_m
            assert np.median(e[t0 - 20:t0]) < 1.0, e[t0 - 20:t0]  # localized before the kidnapping
            ok = np.flatnonzero(np.convolve(e[t0:] < 1.5, np.ones(10), "valid") == 10)
            steps.append(int(ok[0]) if len(ok) else len(e) - t0)
            if alpha:
                assert mcl.n_injected > 0
        recovered[name] = np.median(steps)
    # measured: 1 step with resetting, 16 with 30 grounded samples alone (seeds 0-2)
    assert recovered["resetting"] <= 3 and recovered["resetting"] < recovered["grounded"], recovered


def test_lock_check_leaves_a_wrong_place(small_world):
    """Samples started at the wrong place (no grounded samples): the lock check re-draws them where the view fits."""
    plan, _, graph, _ = small_world
    rng = np.random.default_rng(31)
    tour = make_tour(plan, rng, 30.0)
    F = sector_features(render_panoramas(plan, tour.truth, Viewing(pixel_noise=0.03), rng), 16)
    far = graph.poses[np.argmax(np.hypot(*(graph.poses[:, :2] - tour.truth[0, :2]).T))]
    tails = {}
    for every in (0, 4):
        mcl = OmniviewMCL(graph, MCLConfig(n_samples=1500, n_grounded=0, proposal=ProposalConfig(start="uniform"),
                                           lock=LockCheckConfig(every=every)),
                          np.random.default_rng(2))
        mcl.particles = mcl.draw_around(far[None], 1500)  # a confident, wrong start
        e = run_tour(mcl, tour.odometry, F, tour.truth).errors_m
        tails[every] = float(np.median(e[-30:]))
        if every:
            assert mcl.lock.n_resets >= 1
    assert tails[4] < 1.0 < tails[0], tails


@given(st.lists(st.floats(-5, 5), min_size=6, max_size=6), st.integers(0, 2**32 - 1))
def test_odometry_move_is_the_noise_free_motion_model_and_inverts(ab, seed):
    a = np.array([ab[0], ab[1], ab[2] % (2 * math.pi) - math.pi])
    b = np.array([ab[3], ab[4], ab[5] % (2 * math.pi) - math.pi])
    poses = np.random.default_rng(seed).uniform([-10, -10, -math.pi], [10, 10, math.pi], (20, 3))
    moved = odometry_move(poses, a, b)
    # the odometry model with zero noise is the same rigid motion (rot1, trans, rot2)
    ref = sample_motion_odometry(poses, a, b, (0.0, 0.0, 0.0, 0.0), np.random.default_rng(0))
    assert np.allclose(moved[:, :2], ref[:, :2], atol=1e-9)
    assert np.allclose(np.angle(np.exp(1j * (moved[:, 2] - ref[:, 2]))), 0, atol=1e-9)
    back = odometry_move(moved, b, a)
    assert np.allclose(back[:, :2], poses[:, :2], atol=1e-9)
    assert np.allclose(np.angle(np.exp(1j * (back[:, 2] - poses[:, 2]))), 0, atol=1e-9)
    # the distance travelled is the odometry's, whatever the pose
    assert np.allclose(np.hypot(*(moved[:, :2] - poses[:, :2]).T), math.hypot(*(b[:2] - a[:2])), atol=1e-9)


def test_lock_check_wants_one_place_over_several_views(small_world):
    """The lock statistic: a place that explains 3 views along the odometry is a lock; a different
    look-alike at every check is not, though each view alone says "elsewhere" just as loudly."""
    plan, _, graph, _ = small_world
    checks = [20, 24, 28]
    locked, stray, near = [], [], []
    for seed in range(41, 47):
        rng = np.random.default_rng(seed)
        tour = make_tour(plan, rng, 30.0)
        view = Viewing(pixel_noise=0.03)
        true_views = sector_features(render_panoramas(plan, tour.truth[checks], view, rng), 16)
        # views taken at unrelated far nodes, one per check: each fits somewhere, never along the odometry
        far = graph.poses[np.argsort(np.hypot(*(graph.poses[:, :2] - tour.truth[24, :2]).T))[-30:]]
        stray_views = sector_features(render_panoramas(plan, far[rng.choice(30, 3, replace=False)], view, rng), 16)
        wrong = tour.truth[checks].copy()
        wrong[:, 0] += 6.0  # the filter believes it is elsewhere

        def run(views, obs, est, ratio=1e9, tracked=100):
            mcl = OmniviewMCL(graph, MCLConfig(n_samples=3000, n_grounded=0,
                                               lock=LockCheckConfig(views=views, ratio=ratio)),
                              np.random.default_rng(4))
            mcl.scale.rms = 0.03  # a running filter's scale (clean views)
            mcl.lock.n_track = tracked  # steps since the global start
            new = mcl.particles.copy()
            for t, o, x in zip(checks, obs, est):
                mcl.n_injected += mcl.lock.check(new, float(mcl.errors(x[None], o)[0]), o, tour.odometry[t],
                                                 mcl.proposal, mcl.errors, mcl.likelihood_of_errors, mcl.rng)
            return mcl, new

        locked.append([run(v, true_views, wrong)[0].lock.last_ratio for v in (1, 3)])
        stray.append([run(v, stray_views, tour.truth[checks])[0].lock.last_ratio for v in (1, 3)])
        # the default threshold re-draws 30 % of the samples in the locked case, where the 3 views fit
        mcl, new = run(3, true_views, wrong, LockCheckConfig().ratio)
        assert mcl.lock.n_resets == 1 and mcl.n_injected == 900
        redrawn = np.any(new != run(3, true_views, wrong)[1], axis=1)
        one_view = mcl.proposal.draw(mcl.node_errors(true_views[-1], 4).ravel(), 900, 4, mcl.likelihood_of_errors,
                                     mcl.rng)
        # stray views re-draw only early after a global start (check_start_steps), from today's view
        default = LockCheckConfig().ratio
        late = run(3, stray_views, tour.truth[checks], default)[0]
        assert late.lock.n_resets == int(late.lock.last_ratio > default)
        assert run(3, stray_views, tour.truth[checks], default, tracked=10)[0].lock.n_resets == 1
        near.append([np.mean(np.hypot(*(p[:, :2] - tour.truth[28, :2]).T) < 1.5) for p in (new[redrawn], one_view)])
    locked, stray, near = np.array(locked), np.array(stray), np.array(near)
    # measured (seeds 41-46): locked 3.5-7.8 with one view, 3.6-6.8 with three; stray 10-37 and 1.3-4.2
    assert np.all(locked[:, 1] > 3.0) and np.all(locked[:, 1] > 0.6 * locked[:, 0]), locked
    assert np.all(stray[:, 1] < 0.3 * stray[:, 0]) and np.median(stray[:, 1]) < 2.5, stray
    # re-drawn within 1.5 m of the truth: 10-50 % from three views, 6-33 % from today's alone
    assert np.all(near[:, 0] >= near[:, 1]) and near[:, 0].sum() > 1.2 * near[:, 1].sum(), near
    with pytest.raises(ValueError, match="views >= 1"):
        LockCheckConfig(views=0)


def test_filter_never_returns_nan_weights(small_world):
    _, _, graph, _ = small_world
    mcl = OmniviewMCL(graph, MCLConfig(n_samples=500, n_grounded=50), np.random.default_rng(1),
                      GaussianModel(1e-6))  # every likelihood underflows to 0
    s = mcl.step(np.zeros(3), np.array([0.1, 0, 0]), np.full((16, 3), 0.5))
    assert s.degenerate and np.all(np.isfinite(s.pose)) and mcl.n_degenerate == 1
    assert np.all(np.isfinite(mcl.particles))
    with pytest.raises(ValueError, match="observation must have shape"):
        mcl.step(np.zeros(3), np.zeros(3), np.zeros((8, 3)))
    with pytest.raises(ValueError, match="odometry: non-finite"):
        mcl.step(np.zeros(3), np.array([np.nan, 0, 0]), np.zeros((16, 3)))
    with pytest.raises(ValueError, match="non-finite pose at step 2"):
        run_tour(mcl, np.array([[0, 0, 0], [1, 0, 0], [np.nan, 0, 0]]), np.zeros((3, 16, 3)))


def test_empirical_model_is_monotone_and_validated():
    rng = np.random.default_rng(5)
    m = EmpiricalModel.fit(np.abs(rng.normal(0.03, 0.01, 2000)))
    E = np.linspace(0, 0.5, 200)
    p = m.likelihood(E)
    assert p.max() == pytest.approx(1.0) and np.all(np.diff(p) <= 1e-12) and np.all(p > 0)
    # large errors still rank: twice as far beyond the histogram is less likely
    assert m.likelihood(np.array(0.4)) < m.likelihood(np.array(0.3))
    with pytest.raises(ValueError, match="at least 20"):
        EmpiricalModel.fit([0.1, 0.2])
    with pytest.raises(ValueError, match="sigma"):
        GaussianModel(0.0)


def test_cli_features_teach_localize(tmp_path, small_world, capsys):
    import cv2

    from indoorpose.cli.main import main
    from indoorpose.readers.tours import TourData, load_tour, save_tour

    plan, teach, graph, rng = small_world
    OmniCamera().save(tmp_path / "omni.yaml")
    # 12 omni images along the teaching tour, one corrupt
    idx = np.arange(0, 120, 10)
    pan = render_panoramas(plan, teach.truth[idx], Viewing(rows=32), rng)
    (tmp_path / "imgs").mkdir()
    for k in range(len(idx)):
        cv2.imwrite(str(tmp_path / "imgs" / f"{k:03d}.png"), omni_image_from_panorama(pan[k]))
    (tmp_path / "imgs" / "005.png").write_bytes(b"garbage")
    odo = tmp_path / "odo.csv"
    odo.write_text("x,y,phi\n" + "".join(f"{p[0]},{p[1]},{p[2]}\n" for p in teach.odometry[idx]))
    args = ["omniview", "features", str(tmp_path / "imgs"), "--camera", str(tmp_path / "omni.yaml"),
            "--odometry", str(odo), "--out", str(tmp_path / "t.npz")]
    assert main(args + ["--strict"]) == 1  # --strict: a skipped image fails the run
    capsys.readouterr()
    code = main(args)  # by default the tour is written from the other 11 and the skipped one is listed
    err = capsys.readouterr().err
    assert code == 0 and "005.png: not a readable image" in err
    tour = load_tour(tmp_path / "t.npz")
    assert tour.features.shape == (11, 16, 3) and np.all((tour.features >= 0) & (tour.features <= 1))
    # a full teaching tour (direct features) -> graph -> localize an unknown tour with truth
    save_tour(tmp_path / "teach.npz", TourData(teach.odometry, sector_features(
        render_panoramas(plan, teach.truth, Viewing(), rng), 16), teach.truth))
    assert main(["omniview", "teach", str(tmp_path / "teach.npz"), "--out", str(tmp_path / "g.npz")]) == 0
    ut = make_tour(plan, rng, 30.0)
    save_tour(tmp_path / "ut.npz", TourData(ut.odometry, sector_features(
        render_panoramas(plan, ut.truth, Viewing(), rng), 16), ut.truth))
    assert main(["omniview", "localize", str(tmp_path / "ut.npz"), "--graph", str(tmp_path / "g.npz"),
                 "--samples", "1500", "--out", str(tmp_path / "est.csv")]) == 0
    out = capsys.readouterr().out
    assert "mean error m" in out and "losses" in out
    rows = (tmp_path / "est.csv").read_text().strip().splitlines()
    assert rows[0] == "step,x,y,phi,spread_m" and len(rows) == len(ut.truth) + 1
    assert "error scale auto, final" in out
    gains = [float(g) for g in out.split("teaching tour): ")[1].splitlines()[0].split(" / ")]
    assert len(gains) == 3 and all(abs(g - 1) < 0.03 for g in gains)  # same illumination as the teaching tour
    # a fixed scale, the seed's uniform start and sensor resetting are options
    assert main(["omniview", "localize", str(tmp_path / "ut.npz"), "--graph", str(tmp_path / "g.npz"),
                 "--samples", "500", "--error-scale", "0.5", "--global-start", "uniform", "--resetting",
                 "--gain-rate", "0", "--out", str(tmp_path / "est2.csv")]) == 0
    out = capsys.readouterr().out
    assert "error scale 0.5," in out and "illumination residual" not in out
    assert main(["omniview", "localize", str(tmp_path / "ut.npz"), "--graph", str(tmp_path / "g.npz"),
                 "--error-scale", "-1", "--out", str(tmp_path / "est3.csv")]) == 2
    assert "expected 'auto' or a positive number, got '-1'" in capsys.readouterr().err


def test_cli_bad_tour_and_odometry(tmp_path, capsys):
    from indoorpose.cli.main import main

    np.savez(tmp_path / "bad.npz", odometry=np.array([[0, 0, 0], [np.nan, 0, 0]]), features=np.zeros((2, 16, 3)))
    assert main(["omniview", "teach", str(tmp_path / "bad.npz"), "--out", str(tmp_path / "g.npz")]) == 2
    assert "odometry has non-finite values at step 1" in capsys.readouterr().err
    np.savez(tmp_path / "one.npz", odometry=np.zeros((1, 3)), features=np.zeros((1, 16, 3)))
    assert main(["omniview", "teach", str(tmp_path / "one.npz"), "--out", str(tmp_path / "g.npz")]) == 2
    assert "one.npz: a reference graph needs at least 2 nodes, got 1" in capsys.readouterr().err
    (tmp_path / "odo.csv").write_text("x,y,phi\n0,0,0\n1,zero,0\n")
    OmniCamera().save(tmp_path / "omni.yaml")
    assert main(["omniview", "features", str(tmp_path), "--camera", str(tmp_path / "omni.yaml"),
                 "--odometry", str(tmp_path / "odo.csv"), "--out", str(tmp_path / "t.npz")]) == 2
    assert "line 3: field y: not a number" in capsys.readouterr().err
    assert main(["experiment", "omniview-kidnap", "--quick", "--workers", "0"]) == 2
    assert "argument --workers: must be from 1 to 4096, got 0" in capsys.readouterr().err
    assert main(["experiment", "omniview-kidnap", "--quick", "--jobs", "0"]) == 2  # the old spelling keeps the check
    assert "argument --jobs: must be from 1 to 4096, got 0" in capsys.readouterr().err


@pytest.mark.slow
def test_illumination_control_keeps_features_stable():
    from indoorpose.experiments.illumination_experiment import run_illumination
    from indoorpose.imaging.illumination import rgb_to_yuv

    np.testing.assert_allclose(rgb_to_yuv(np.array([0.9, 0.9, 0.9])), [0.9, 0.0, 0.0], atol=1e-12)
    rows = {r["window"]: r for r in run_illumination(seed=0).rows}
    # PID on the reference ring: settled within 10 frames of a 55 % luminance step, tracks a colour ramp
    assert rows["after step (40-59)"]["pid"] < 0.01 and rows["colour ramp (60-110)"]["pid"] < 0.01
    assert rows["settled (150-)"]["pid"] < 0.005
    # without control the features move by a third of full scale
    assert rows["after step (40-59)"]["none"] > 0.2
    # the image-based fallback is fine until the ring saturates, then it cannot recover
    assert rows["after step (40-59)"]["image"] < 0.01 and rows["settled (150-)"]["image"] > 0.05


@given(st.integers(0, 2**31), st.integers(1, 5))
def test_largest_cluster_finite_for_sparse_weights(seed, k):
    from indoorpose.filters.particles import largest_cluster

    rng = np.random.default_rng(seed)
    P = np.column_stack([rng.uniform(0, 50, 300), rng.uniform(0, 45, 300), rng.uniform(-3, 3, 300)])
    w = np.zeros(300)
    hot = rng.integers(300, size=k)
    w[hot] = rng.uniform(1e-300, 1.0, k)
    pose, spread, share = largest_cluster(P, w, 1.0)
    assert np.all(np.isfinite(pose)) and np.isfinite(spread) and 0 < share <= 1 + 1e-12
    # the estimate sits on one of the weighted samples' cluster
    assert np.min(np.hypot(*(P[hot, :2] - pose[:2]).T)) < 2.2


def _largest_cluster_reference(particles, weights, cell_m):
    """largest_cluster written plainly, as the filter's results were fixed with it: (P, 2) products summed along
    axis 0, the grid padded with np.pad."""
    total = float(weights.sum())
    w = weights / total if total > 0 and math.isfinite(total) else np.full(len(weights), 1.0 / len(weights))
    xy, x, y = particles[:, :2], particles[:, 0], particles[:, 1]
    lo = np.array([x.min(), y.min()])
    i, j = np.floor((x - lo[0]) / cell_m).astype(int), np.floor((y - lo[1]) / cell_m).astype(int)
    shape = np.array([i.max(), j.max()]) + 3
    grid = np.bincount((i + 1) * shape[1] + j + 1, weights=w, minlength=int(shape[0] * shape[1])).reshape(shape)
    g, box = np.pad(grid, 1), np.zeros_like(grid)
    for a in (-1, 0, 1):
        for b in (-1, 0, 1):
            box += g[1 + a:1 + a + grid.shape[0], 1 + b:1 + b + grid.shape[1]]
    bi, bj = np.unravel_index(int(np.argmax(box)), box.shape)
    center = lo + (np.array([bi, bj]) - 1 + 0.5) * cell_m
    sel = (np.abs(x - center[0]) <= 1.5 * cell_m) & (np.abs(y - center[1]) <= 1.5 * cell_m)
    for _ in range(2):
        ws = w[sel]
        m = (xy[sel] * ws[:, None]).sum(axis=0) / ws.sum()
        new = np.hypot(x - m[0], y - m[1]) <= 1.5 * cell_m
        if float(w[new].sum()) > 0:
            sel = new
    ws = w[sel]
    m = (xy[sel] * ws[:, None]).sum(axis=0) / ws.sum()
    ph = math.atan2(float(ws @ np.sin(particles[sel, 2])), float(ws @ np.cos(particles[sel, 2])))
    spread = math.sqrt(float(ws @ np.sum((xy[sel] - m) ** 2, axis=1)) / float(ws.sum()))
    return np.array([m[0], m[1], ph]), spread, float(ws.sum())


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31), st.integers(1, 6000), st.integers(1, 4), st.sampled_from([0.5, 1.0, 2.0]))
def test_largest_cluster_gives_the_plain_formulas_bits(seed, n, modes, cell):
    # the filter's estimate to the last bit (the tours' results depend on it through the error scale)
    from indoorpose.filters.particles import largest_cluster

    rng = np.random.default_rng(seed)
    centres = rng.uniform(0, 50, (modes, 2))
    P = np.column_stack([centres[rng.integers(0, modes, n)] + rng.normal(0, rng.uniform(0.05, 3), (n, 2)),
                         rng.uniform(-3.2, 3.2, n)])
    w = rng.uniform(0, 1, n) ** rng.uniform(1, 20)
    pose, spread, share = largest_cluster(P, w, cell)
    ref_pose, ref_spread, ref_share = _largest_cluster_reference(P, w, cell)
    assert np.array_equal(pose, ref_pose) and spread == ref_spread and share == ref_share


def test_largest_cluster_ignores_a_lighter_second_mode():
    from indoorpose.filters.particles import largest_cluster

    rng = np.random.default_rng(0)
    a = np.column_stack([rng.normal(10, 0.2, (600, 2)), rng.normal(0.5, 0.05, 600)])
    b = np.column_stack([rng.normal(30, 0.2, (400, 2)), rng.normal(-1.0, 0.05, 400)])
    pose, spread, share = largest_cluster(np.vstack([a, b]), np.ones(1000), 1.0)
    np.testing.assert_allclose(pose[:2], [10, 10], atol=0.1)
    assert pose[2] == pytest.approx(0.5, abs=0.05) and share == pytest.approx(0.6, abs=0.01) and spread < 0.5


def test_observation_proposal_is_uniform_over_space_not_over_nodes():
    """Nodes packed four times denser on the left half of a corridor must not draw four times the samples
    there when every view fits equally: the proposal weights each node by the free space it stands for."""
    x = np.r_[np.arange(0.0, 10.0, 0.25), np.arange(10.0, 20.01, 1.0)]
    poses = np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])
    feats = np.full((len(x), 16, 3), 0.5)
    mcl = OmniviewMCL(ReferenceGraph(poses, feats), MCLConfig(n_samples=10, n_grounded=0),
                      np.random.default_rng(3))
    area = mcl.proposal.node_area()
    assert area.shape == (len(x),) and abs(area.sum() - 1.0) < 1e-12
    drawn = mcl.sample_observation(np.full((16, 3), 0.5), 20000)
    left = float(np.mean(drawn[:, 0] < 10.0))
    assert abs(left - 0.5) < 0.05, left  # per node it would be 40 / 51 = 0.78


def test_people_never_stand_inside_the_robot():
    """A person placed on or next to the camera is rendered at the clearance distance on the same bearing."""
    plan = make_store(np.random.default_rng(4), StoreConfig(width_m=24.0, height_m=18.0, cross_aisles=3))
    pose = np.array([[plan.junctions[0, 0] + 3.0, plan.junctions[0, 1], 0.0]])
    view = Viewing(pixel_noise=0.0)
    color = np.array([[0.9, 0.1, 0.9]])

    def covered(offset):
        ppl = People(pose[None, :, :2] + np.asarray(offset, float)[None, None], 0.25, color)
        pano = render_panoramas(plan, pose, view, np.random.default_rng(0), ppl)[0]
        return np.all(np.abs(pano - color[0]) < 0.02, axis=(0, 2))  # columns covered top to bottom (shaded)

    at_clearance = covered([0.0, 0.55])
    assert 10 <= at_clearance.sum() <= 30  # a person 0.55 m away spans ~54 deg of the 128 columns
    np.testing.assert_array_equal(covered([0.0, 0.2]), at_clearance)  # pushed out along its bearing
    np.testing.assert_array_equal(covered([0.0, 0.0]), covered([0.55, 0.0]))  # on the camera: in front
    assert covered([0.0, 1.5]).sum() < at_clearance.sum()  # further people are left where they are


def test_filter_tracks_the_illumination_residual(small_world):
    """Views 4 % brighter and warmer than the teaching tour's: the gain estimate finds the residual."""
    plan, _, graph, _ = small_world
    rng = np.random.default_rng(41)
    tour = make_tour(plan, rng, 60.0)
    L, tau = 1.04, 0.02
    F = sector_features(render_panoramas(plan, tour.truth, Viewing(luminance=L, color_temperature=tau,
                                                                   pixel_noise=0.03), rng), 16)
    truth_gain = L * np.array([1 + tau, 1.0, 1 - tau])
    mcl = OmniviewMCL(graph, MCLConfig(n_samples=1500), np.random.default_rng(0))
    r = run_tour(mcl, tour.odometry, F, tour.truth)
    assert np.median(r.errors_m[len(F) // 2:]) < 0.6
    # 20 steps of memory: within 1.5 % per channel by the end (measured: 0.1-0.35 %, filter seeds 0-3)
    np.testing.assert_allclose(mcl.gain, truth_gain, rtol=0.015)
    off = OmniviewMCL(graph, MCLConfig(n_samples=1500, gain=GainConfig.off()), np.random.default_rng(0))
    run_tour(off, tour.odometry[:20], F[:20], tour.truth[:20])
    np.testing.assert_array_equal(off.gain, np.ones(3))
    with pytest.raises(ValueError, match="0 <= rate <= 1"):
        GainConfig(rate=-0.1)


def test_error_scale_starts_at_the_best_fit_and_moves_slowly(small_world):
    """Half the first view's smallest node error starts the running RMS, worth start_weight_steps (5) steps."""
    plan, teach, graph, _ = small_world
    obs = sector_features(render_panoramas(plan, teach.truth[40:41], Viewing(pixel_noise=0.03),
                                           np.random.default_rng(3)), 16)[0]
    mcl = OmniviewMCL(graph, MCLConfig(n_samples=1000, gain=GainConfig.off()), np.random.default_rng(0))
    r0 = 0.5 * float(mcl.node_errors(obs).min())  # start_scale_factor 0.5
    s = mcl.step(np.zeros(3), np.zeros(3), obs)
    e0 = float(mcl.errors(s.pose[None], obs)[0])
    # r_1^2 = (1 - a) r_0^2 + a e_0^2 with a = max(adapt_rate, 1 / (5 + 1)), not e_0 alone
    assert mcl.scale.rms == pytest.approx(math.sqrt(5 / 6 * r0 ** 2 + 1 / 6 * e0 ** 2), rel=1e-9)


def test_experiment_runs_are_the_same_over_workers(small_world):
    """``--workers``: the omniview experiments' filter runs give identical errors in this process and on a
    LocalCluster of two workers (each tour carries its seed)."""
    from indoorpose.execution import ExecutionConfig
    from indoorpose.experiments.omniview_experiments import StoreWorld, _repeat

    plan, teach, graph, _ = small_world
    world = StoreWorld(plan, teach, graph)
    configs = {"soc": ("soc", 0.1), "coc": ("coc", 0.2)}
    one = _repeat(world, np.random.default_rng(8), 2, 12.0, configs, samples=400,
                  execution=ExecutionConfig("serial"))
    two = _repeat(world, np.random.default_rng(8), 2, 12.0, configs, samples=400,
                  execution=ExecutionConfig("local", 2))
    for k in configs:
        assert len(one[k]) == 2
        for a, b in zip(one[k], two[k]):
            np.testing.assert_array_equal(a, b)


def test_cli_simulate_store_tours_round_trip(tmp_path, capsys):
    """``simulate store`` writes tours that ``omniview teach / localize / features`` read back."""
    from indoorpose.cli.main import main
    from indoorpose.readers.tours import load_tour

    out = tmp_path / "store"
    assert main(["simulate", "store", "--out", str(out), "--store", "small", "--length", "20", "--images", "6",
                 "--seed", "2"]) == 0
    cap = capsys.readouterr()
    assert "teach.npz" in cap.out
    # what it is doing, before each long step
    assert "simulate store: building the small store and driving its teaching tour ..." in cap.err
    assert "simulate store: unknown tour 1 of 1 (20 m) ..." in cap.err
    teach, ut = load_tour(out / "teach.npz"), load_tour(out / "ut1.npz")
    assert teach.truth is not None and ut.truth is not None and ut.features.shape[1:] == (16, 3)
    assert np.all((ut.features >= 0) & (ut.features <= 1)) and len(ut.odometry) >= 80  # >= 20 m of 0.25 m steps
    assert main(["omniview", "features", str(out / "omni_frames"), "--camera", str(out / "omni.yaml"),
                 "--odometry", str(out / "odo.csv"), "--out", str(tmp_path / "f.npz")]) == 0
    f = load_tour(tmp_path / "f.npz")
    np.testing.assert_allclose(f.odometry, ut.odometry[:6], atol=1e-4)
    # the images are the tour's own views: unwrapped, 8-bit, within a level or two of its features
    assert np.mean(np.abs(f.features - ut.features[:6])) < 0.01
    assert main(["simulate", "store", "--out", str(out), "--tours", "0"]) == 2
    assert "argument --tours: must be from 1 to 100, got 0" in capsys.readouterr().err


def test_a_tour_runs_the_same_with_numpy_or_compiled_kernels(small_world, monkeypatch):
    """The compiled SOC (filter step and lock check) and nearest-node loops give the array code's errors to the bit:
    a whole tour, lock checks and all, gives the same poses."""
    from indoorpose import kernels

    plan, _, graph, _ = small_world
    rng = np.random.default_rng(11)
    tour = make_tour(plan, rng, 30.0)
    F = sector_features(render_panoramas(plan, tour.truth, Viewing(pixel_noise=0.03, occlusion_pct=20), rng), 16)
    poses = {}
    for compiled in (False, True):
        monkeypatch.setitem(kernels._CHOICE, "compiled", compiled)
        mcl = OmniviewMCL(graph, MCLConfig(n_samples=3000), np.random.default_rng(0))
        poses[compiled] = run_tour(mcl, tour.odometry, F, tour.truth).poses
        assert mcl.lock.n_track > 0
    np.testing.assert_array_equal(poses[True], poses[False])
