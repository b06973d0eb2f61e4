"""Occupancy grids (ROS map_server), the simulated LIDAR, and LIDAR AMCL (seed 004 sections 4.1-4.3)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from indoorpose._io import FileFormatError
from indoorpose.filters.lidar import LidarMCL, LidarMCLConfig, _p3_field, beam_log_likelihood, kld_sample_count
from indoorpose.filters.occupancy import FREE, OCCUPIED, Lidar2D, OccupancyGrid, office_map


def _room(res=0.05):
    """A 10 x 6 m room with 0.1 m walls and a 1 x 1 m box at (7, 2)."""
    H, W = int(6 / res), int(10 / res)
    c = np.full((H, W), FREE, np.uint8)
    c[:2], c[-2:], c[:, :2], c[:, -2:] = OCCUPIED, OCCUPIED, OCCUPIED, OCCUPIED
    c[int(2 / res):int(3 / res), int(7 / res):int(8 / res)] = OCCUPIED
    return OccupancyGrid(c, res, (0.0, 0.0))


def test_map_round_trip_and_validation(tmp_path):
    g = _room()
    g.save(tmp_path / "room.yaml")
    h = OccupancyGrid.load(tmp_path / "room.yaml")
    assert np.array_equal(h.cells, g.cells) and h.resolution == g.resolution
    assert h.is_free(np.array([[5.0, 3.0]]))[0] and not h.is_free(np.array([[7.5, 2.5]]))[0]
    text = (tmp_path / "room.yaml").read_text()
    for bad, msg in [(text.replace("resolution: 0.05", "resolution: -1"), "field resolution: must be positive"),
                     (text.replace("free_thresh: 0.196", "free_thresh: 0.9"), "need 0 <= free < occupied"),
                     (text.replace("image: room.pgm", "image: missing.pgm"), "field image: .*missing.pgm: no such "
                                                                             "file"),
                     (text.replace("origin: [0.0, 0.0, 0.0]", "origin: [0.0, 0.0, 0.5]"), "rotated map"),
                     ("\n".join(ln for ln in text.splitlines() if not ln.startswith("origin")), "missing field "
                                                                                                "origin")]:
        (tmp_path / "bad.yaml").write_text(bad)
        with pytest.raises(FileFormatError, match=msg):
            OccupancyGrid.load(tmp_path / "bad.yaml")


def test_raycast_known_distances():
    g = _room()
    # from (5, 2.5) looking +x: the box face at x = 7; looking -x: the wall face at 0.1
    d = g.raycast(np.array([[5.0, 2.5]]), np.array([[0.0, math.pi, math.pi / 2]]), 12.0)[0]
    assert d[0] == pytest.approx(2.0, abs=0.03) and d[1] == pytest.approx(4.9, abs=0.03)
    assert d[2] == pytest.approx(3.4, abs=0.03)  # the top wall's face at y = 5.9
    scan = Lidar2D(noise_m=0.0, dropout=0.0).scan(g, np.array([5.0, 2.5, 0.0]), np.random.default_rng(0))
    assert scan.shape == (360,) and scan[0] == pytest.approx(2.0, abs=0.03)


def _raycast_step_by_step(grid: OccupancyGrid, origins, angles, max_range):
    """The ray march one half-cell step at a time for every ray, stopping when all have hit (the reference)."""
    step = 0.5 * grid.resolution
    out = np.full(angles.shape, max_range)
    hit = np.zeros(angles.shape, bool)
    for k in range(1, int(math.ceil(max_range / step)) + 1):
        d = k * step
        r, c, ok = grid.cell_of(np.stack([origins[:, None, 0] + d * np.cos(angles),
                                          origins[:, None, 1] + d * np.sin(angles)], axis=-1))
        blocked = ~ok
        blocked[ok] = grid.cells[r[ok], c[ok]] == OCCUPIED
        out[blocked & ~hit] = d
        hit |= blocked
        if hit.all():
            break
    return np.minimum(out, max_range)


@pytest.mark.parametrize("points", [None, 500])  # as built, and with the origins split into chunks of 2
def test_raycast_in_blocks_gives_the_step_by_step_ranges_to_the_bit(points, monkeypatch):
    import indoorpose.filters.occupancy as occupancy

    if points is not None:
        monkeypatch.setattr(occupancy, "_RAY_POINTS", points)
    rng = np.random.default_rng(4)
    grid = office_map(np.random.default_rng(0))
    # origins in free cells, in walls and off the map; ranges that end inside and past the block size
    origins = np.vstack([grid.free_points()[rng.integers(len(grid.free_points()), size=5)],
                         [[-1.0, 3.0], [0.01, 0.01]]])
    angles = rng.uniform(-math.pi, math.pi, (len(origins), 8))
    for max_range in (0.3, 1.55, 12.0, 40.0):
        got = grid.raycast(origins, angles, max_range)
        assert got.shape == angles.shape
        assert np.array_equal(got, _raycast_step_by_step(grid, origins, angles, max_range)), max_range
    assert np.all(grid.raycast(origins[5:], angles[5:], 12.0) == 0.5 * grid.resolution)  # off the map: blocked
    assert grid.raycast(np.zeros((0, 2)), np.zeros((0, 360)), 12.0).shape == (0, 360)


def test_vectorized_likelihood_equals_a_per_particle_loop():
    g = _room()
    rng = np.random.default_rng(1)
    cfg = LidarMCLConfig()
    lidar = Lidar2D()
    scan = lidar.scan(g, np.array([4.0, 3.0, 0.3]), rng)
    P = np.column_stack([rng.uniform(0.5, 9.5, 50), rng.uniform(0.5, 5.5, 50), rng.uniform(-3, 3, 50)])
    fast = beam_log_likelihood(g, P, scan, lidar.bearings, cfg)
    field, pad = _p3_field(g, cfg)
    for i, (x, y, ph) in enumerate(P):
        tot = 1.0
        for r, b in zip(scan, lidar.bearings):
            if r >= cfg.max_range_m - 1e-3:
                continue
            ex, ey = x + r * math.cos(ph + b), y + r * math.sin(ph + b)
            col, row = math.floor(ex / g.resolution), math.floor(ey / g.resolution)
            if 0 <= row < g.shape[0] and 0 <= col < g.shape[1]:
                d = float(g.distance[row, col])
                p = cfg.z_hit * math.exp(-d * d / (2 * cfg.sigma_hit ** 2)) + cfg.z_rand / cfg.max_range_m
            else:
                p = cfg.z_rand / cfg.max_range_m
            tot += p ** 3
        # float32 end points can land in the neighbouring cell right at a cell edge: a few beams of 360
        assert fast[i] == pytest.approx(math.log(tot), abs=0.02)
    assert field.shape == (g.shape[0] + 2 * pad, g.shape[1] + 2 * pad) and pad * g.resolution >= cfg.max_range_m
    # the true pose scores best
    assert beam_log_likelihood(g, np.array([[4.0, 3.0, 0.3]]), scan, lidar.bearings, cfg)[0] > fast.max()


def test_kld_sample_count():
    # Fox 2003: n = chi2_{k-1, 1-delta} / (2 err), by the Wilson-Hilferty approximation
    from scipy.stats import chi2

    for k in (2, 10, 100, 1000):
        assert kld_sample_count(k, 0.05, 0.99) == pytest.approx(chi2.ppf(0.99, k - 1) / 0.1, rel=0.01)
    n = kld_sample_count(np.array([1, 10, 100, 1000]))
    assert n[0] == 1 and np.all(np.diff(n) > 0)


def test_kld_resampling_adapts_the_particle_count():
    g = _room()
    cfg = LidarMCLConfig(min_particles=100, max_particles=5000, global_particles=5000)
    mcl = LidarMCL(g, cfg, np.random.default_rng(0))
    mcl._resample()  # a cloud over the whole room: many bins, the maximum is needed
    assert len(mcl.particles) == 5000
    mcl.particles = np.column_stack([np.full(5000, 5.25), np.full(5000, 3.25), np.full(5000, 0.087)]) + \
        np.random.default_rng(1).normal(0, [0.05, 0.05, 0.01], (5000, 3))
    mcl.weights = np.full(5000, 1 / 5000)
    mcl._resample()  # a tight cloud inside one 0.5 m x 0.5 m x 10 deg bin: the minimum
    assert len(mcl.particles) == 100


def _tour(mcl: LidarMCL, odo: np.ndarray, scans: list) -> np.ndarray:
    """The filter's estimates (T, 3) over a tour: moved by the odometry (T, 3) between scans, updated by each."""
    poses = []
    for k, scan in enumerate(scans):
        if k:
            mcl.predict(odo[k - 1], odo[k])
        mcl.update(scan)
        poses.append(mcl.estimate()[0])
    return np.array(poses)


def test_tracking_global_start_and_standing_still():
    rng = np.random.default_rng(2)
    g = office_map(rng)
    from indoorpose.experiments.lidar_experiment import SEED_COV, corridor_run

    lidar = Lidar2D()
    truth, odo = corridor_run(g, rng, 12.0)
    cfg = LidarMCLConfig(max_particles=2000, global_particles=8000)
    mcl = LidarMCL(g, cfg, np.random.default_rng(3))
    mcl.init_pose(truth[0], SEED_COV)
    poses = _tour(mcl, odo, [lidar.scan(g, p, rng) for p in truth])
    errs = list(np.hypot(*(poses[:, :2] - truth[:, :2]).T))
    assert np.median(errs[20:]) < 0.08
    # standing still, started 0.8 m off: only our update-when-still rule converges; the seed's condition as
    # printed (covariance below 0.001) never updates from a start this uncertain, as AMCL without the rule
    pose = truth[0]
    final = {}
    scans = [lidar.scan(g, pose, rng) for _ in range(20)]
    for rule, kw in (("above", {}), ("below", {"still_rule": "below"}), ("off", {"update_when_still": False})):
        mcl = LidarMCL(g, LidarMCLConfig(max_particles=2000, **kw), np.random.default_rng(4))
        mcl.init_pose(pose + np.array([0.8, 0.0, 0.1]), SEED_COV)
        mcl.at_rest()
        updates = sum(bool(mcl.update(ranges)) for ranges in scans)
        final[rule] = (np.hypot(*(mcl.estimate()[0][:2] - pose[:2])), updates)
    assert final["above"][0] < 0.4 and final["above"][1] > 0
    for rule in ("below", "off"):
        assert final[rule][1] == 0 and final[rule][0] > 0.6
    # settled (covariance below the threshold), the printed rule updates and ours stops
    for rule, expect in (("above", False), ("below", True)):
        mcl = LidarMCL(g, LidarMCLConfig(max_particles=2000, still_rule=rule), np.random.default_rng(5))
        mcl.init_pose(pose, np.diag([1e-5, 1e-5, 1e-5]))
        mcl.at_rest()
        assert mcl.update(scans[0]) is expect
    with pytest.raises(ValueError, match="still_rule"):
        LidarMCLConfig(still_rule="never")  # type: ignore[arg-type]


def test_wheel_dead_reckoning_integrates_an_arc():
    from indoorpose.filters.fused_amcl import WheelDeadReckoning
    from indoorpose.measurements import ImuYawRate, WheelOdometry

    dr = WheelDeadReckoning([1.0, 2.0, 0.3])
    v, w = 0.5, 0.2
    for k in range(200):  # 10 s at 20 Hz; an IMU reading is ignored
        dr.add(WheelOdometry(k * 0.05, v, w))
        dr.add(ImuYawRate(k * 0.05, 9.0))
    p = dr.pose_at(10.0)
    # a circle of radius v / w from (1, 2) heading 0.3: the closed form after 10 s (the first reading is at t = 0)
    th = 0.3 + w * 10.0
    expect = np.array([1.0 + v / w * (math.sin(th) - math.sin(0.3)), 2.0 - v / w * (math.cos(th) - math.cos(0.3))])
    np.testing.assert_allclose(p[:2], expect, atol=1e-3)
    assert p[2] == pytest.approx(th, abs=1e-9)


def test_the_ekf_pose_at_a_time_leaves_the_filter_unchanged():
    from indoorpose.filters.fusion import PlanarFusion, unicycle_step
    from indoorpose.measurements import WheelOdometry

    f = PlanarFusion(np.array([0.0, 0.0, 0.1, 0.0, 0.0]), np.eye(5) * 0.01)
    f.add(WheelOdometry(0.5, 1.0, 0.3))
    x, P, t = f.x.copy(), f.P.copy(), f.t
    got = f.pose_at(1.5)
    np.testing.assert_allclose(got, unicycle_step(x, 1.0)[0][:3])
    np.testing.assert_array_equal(f.x, x)
    np.testing.assert_array_equal(f.P, P)
    assert f.t == t
    np.testing.assert_array_equal(f.pose_at(0.0), x[:3])  # before the filter's time: the current pose


def test_amcl_moves_by_the_odometry_sources_increments():
    from indoorpose.filters.fused_amcl import AmclOnOdometry, WheelDeadReckoning
    from indoorpose.measurements import WheelOdometry

    rng = np.random.default_rng(2)
    g = office_map(rng)
    lidar = Lidar2D()
    from indoorpose.experiments.lidar_experiment import corridor_run

    truth, _ = corridor_run(g, rng, 3.0)
    start = truth[0]
    mcl = LidarMCL(g, LidarMCLConfig(max_particles=1000, min_particles=1000, alphas=(0.0, 0.0, 0.0, 0.0)),
                   np.random.default_rng(3))
    mcl.init_pose(start, np.diag([1e-4, 1e-4, 1e-5]))
    amcl = AmclOnOdometry(mcl, WheelDeadReckoning(start))
    amcl.scan(0.0, lidar.scan(g, start, rng))
    before = amcl.estimate()[0]
    # 1 s at 1 m/s straight ahead: noise-free motion moves every particle by 1 m along its heading
    amcl.add(WheelOdometry(0.0, 1.0, 0.0))
    moved = start + np.array([math.cos(start[2]), math.sin(start[2]), 0.0])
    amcl.scan(1.0, lidar.scan(g, moved, rng))
    after = amcl.estimate()[0]
    np.testing.assert_allclose(after[:2] - before[:2], moved[:2] - start[:2], atol=0.05)


def test_the_compiled_likelihood_is_the_array_codes_and_a_tour_runs_the_same(monkeypatch):
    from indoorpose import kernels
    from indoorpose.experiments.lidar_experiment import SEED_COV, corridor_run

    rng = np.random.default_rng(2)
    g = office_map(rng)
    lidar = Lidar2D()
    truth, odo = corridor_run(g, rng, 6.0)
    scans = [lidar.scan(g, p, rng) for p in truth]
    cfg = LidarMCLConfig(max_particles=2000, global_particles=8000)
    P = np.column_stack([rng.uniform(0, 30, 3000), rng.uniform(0, 20, 3000), rng.uniform(-4, 4, 3000)])
    out = {}
    for compiled in (False, True):
        monkeypatch.setitem(kernels._CHOICE, "compiled", compiled)
        score = beam_log_likelihood(g, P, scans[0], lidar.bearings, cfg)
        mcl = LidarMCL(g, cfg, np.random.default_rng(3))
        mcl.init_pose(truth[0], SEED_COV)
        out[compiled] = score, _tour(mcl, odo, scans)
    # the same cells: the scores differ only by the order of the sums; the tour by nothing
    np.testing.assert_allclose(out[True][0], out[False][0], rtol=1e-12, atol=0)
    np.testing.assert_allclose(out[True][1], out[False][1], rtol=0, atol=1e-9)
