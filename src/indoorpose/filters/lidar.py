"""Adaptive Monte Carlo localization with a 2-D LIDAR on an occupancy grid (seed 004 [Yan2024], sections 4.1-4.3).

As ROS AMCL: the odometry motion model (alpha1-4, :func:`indoorpose.filters.particles.sample_motion_odometry`),
the likelihood-field laser model, KLD-sampling of the particle count (Fox 2003), and random-particle
recovery driven by the slow and fast averages of the measurement likelihood. Vectorized over
particles and beams.

Likelihood field: a beam's end point at distance d from the nearest obstacle has likelihood
``z_hit exp(-d^2 / (2 sigma_hit^2)) + z_rand / max_range``; max-range returns are skipped; as AMCL,
the per-beam likelihoods are combined as ``1 + sum p^3`` (a tempered product: beams are not
independent) over ``beam_skip``-subsampled beams.

Seed 004 section 4.3: ROS AMCL updates only after the robot has moved; with ``update_when_still``
the filter also updates from LIDAR while the robot stands. The seed prints the condition as "the
covariance of the robot's position is less than 0.001"; an update allowed only once the filter has
converged cannot correct a wrong start, which is what the rule is for, so ours updates while the
trace of the position covariance is *above* ``still_cov_threshold`` (m^2) and stops once it is
settled (``still_rule="above"``). ``still_rule="below"`` is the condition as printed;
``indoorpose experiment lidar-mcl`` measures both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.stats import norm

from indoorpose.filters.occupancy import OccupancyGrid
from indoorpose.filters.particles import largest_cluster, sample_motion_odometry, systematic_resample
from indoorpose.kernels import compiled_kernels

__all__ = ["LidarMCLConfig", "LidarMCL", "kld_sample_count", "beam_log_likelihood"]


@dataclass(frozen=True)
class LidarMCLConfig:
    """Settings (defaults as ROS AMCL's where it has them).

    ``update_when_still``, ``still_rule`` and ``still_cov_threshold`` are seed 004's update while
    standing (module docstring): with the robot still, update while the trace of the position
    covariance (m^2) is above (ours) or below (as printed) the threshold.
    """

    min_particles: int = 500
    max_particles: int = 5000
    global_particles: int = 20000
    kld_err: float = 0.01
    kld_z: float = 0.99
    bin_m: float = 0.5
    bin_rad: float = math.radians(10)
    alphas: tuple = (0.2, 0.2, 0.2, 0.2)
    z_hit: float = 0.95
    z_rand: float = 0.05
    sigma_hit: float = 0.2
    max_range_m: float = 12.0
    beam_skip: int = 1
    recovery_alpha_slow: float = 0.001
    recovery_alpha_fast: float = 0.1
    update_when_still: bool = True
    still_cov_threshold: float = 0.001
    still_rule: Literal["above", "below"] = "above"
    still_jitter_m: float = 0.02
    still_jitter_rad: float = 0.01
    update_min_d: float = 0.05
    update_min_a: float = math.radians(5)

    def __post_init__(self) -> None:
        if not 1 <= self.min_particles <= self.max_particles:
            raise ValueError("need 1 <= min_particles <= max_particles")
        if not (0 <= self.recovery_alpha_slow <= self.recovery_alpha_fast <= 1):
            raise ValueError("need 0 <= recovery_alpha_slow <= recovery_alpha_fast <= 1")
        if self.still_rule not in ("above", "below"):
            raise ValueError(f"still_rule must be 'above' or 'below', got {self.still_rule!r}")


def kld_sample_count(k: NDArray | int, err: float = 0.01, z: float = 0.99) -> NDArray:
    """Samples needed for k occupied bins (Fox 2003): ``(k-1)/(2 err) (1 - 2/(9(k-1)) + sqrt(2/(9(k-1))) z_q)^3``."""
    k = np.asarray(k, float)
    zq = norm.ppf(z)
    km = np.maximum(k - 1, 1e-9)
    a = 2.0 / (9.0 * km)
    n = km / (2 * err) * (1 - a + np.sqrt(a) * zq) ** 3
    return np.where(k <= 1, 1.0, n)


def _p3_field(grid: OccupancyGrid, cfg: LidarMCLConfig) -> tuple[NDArray[np.float32], int]:
    """Per-cell ``p^3`` of a beam ending there, padded all round by the off-map value.

    The pad is one beam's maximum range wide (plus 2 cells), so that every end point of a beam from
    a particle inside the map falls inside the table: no per-beam bounds checks. Returns the table
    and the pad width in cells.
    """
    d = grid.distance.astype(np.float64)
    p = cfg.z_hit * np.exp(-d * d / (2 * cfg.sigma_hit ** 2)) + cfg.z_rand / cfg.max_range_m
    pad = int(math.ceil(cfg.max_range_m / grid.resolution)) + 2
    out = np.full((grid.shape[0] + 2 * pad, grid.shape[1] + 2 * pad), (cfg.z_rand / cfg.max_range_m) ** 3,
                  np.float32)
    out[pad:pad + grid.shape[0], pad:pad + grid.shape[1]] = (p ** 3).astype(np.float32)
    return out, pad


def beam_log_likelihood(grid: OccupancyGrid, particles: NDArray, ranges: NDArray, bearings: NDArray,
                        cfg: LidarMCLConfig, field: tuple[NDArray[np.float32], int] | None = None
                        ) -> NDArray[np.float64]:
    """AMCL's likelihood-field score ``log(1 + sum_beams p^3)`` for particles (P, 3) (shape (P,)).

    The per-cell ``p^3`` is tabled once (``field``, see :func:`_p3_field`); a beam end point is
    then two multiply-adds, a cell index and a table look-up: no trigonometry or exponential per
    particle and beam (``cos(phi + b) = cos phi cos b - sin phi sin b``). One loop compiled by Numba when the
    process runs compiled kernels (:mod:`indoorpose.kernels`; the same cells, the sums to rounding).
    """
    r = np.asarray(ranges, np.float64)[::cfg.beam_skip]
    b = np.asarray(bearings, np.float64)[::cfg.beam_skip]
    use = r < cfg.max_range_m - 1e-3
    r, b = r[use], b[use]
    if len(r) == 0:
        return np.zeros(len(particles))
    f, pad = _p3_field(grid, cfg) if field is None else field
    P = np.asarray(particles, np.float64)
    inv = 1.0 / grid.resolution
    H, W = grid.shape
    # beam end points in the robot frame, in cells
    bx = (r * np.cos(b) * inv).astype(np.float32)
    by = (r * np.sin(b) * inv).astype(np.float32)
    c, s = np.cos(P[:, 2]).astype(np.float32), np.sin(P[:, 2]).astype(np.float32)
    # particles are kept on the map (a stray one is scored from the nearest edge); the pad then holds
    # every end point, and truncation equals floor because all cell coordinates are positive
    ox = (np.clip((P[:, 0] - grid.origin[0]) * inv, 0, W) + pad).astype(np.float32)[:, None]
    oy = (np.clip((P[:, 1] - grid.origin[1]) * inv, 0, H) + pad).astype(np.float32)[:, None]
    if compiled_kernels():
        from indoorpose.filters._lidar_compiled import scores

        return scores(f.ravel(), f.shape[1], ox[:, 0], oy[:, 0], c, s, bx, by)
    # end point cells: x = ox + c bx - s by, y = oy + s bx + c by (in place, float32)
    t1 = np.multiply(c[:, None], bx)
    t1 -= np.multiply(s[:, None], by)
    t1 += ox
    col = t1.astype(np.int32)
    np.multiply(s[:, None], bx, out=t1)
    t1 += np.multiply(c[:, None], by)
    t1 += oy
    row = t1.astype(np.int32)
    row *= np.int32(f.shape[1])
    row += col
    vals = np.take(f.ravel(), row)
    return np.log1p(vals.sum(axis=1, dtype=np.float64))


class LidarMCL:
    """The filter.

    Parameters
    ----------
    grid : OccupancyGrid
    config : LidarMCLConfig
    rng : numpy.random.Generator
    bearings : ndarray, shape (B,)
        Beam bearings relative to the heading.
    """

    def __init__(self, grid: OccupancyGrid, config: LidarMCLConfig | None = None,
                 rng: np.random.Generator | None = None, bearings: NDArray | None = None) -> None:
        self.grid = grid
        self.config = config or LidarMCLConfig()
        self.rng = rng or np.random.default_rng()
        self.bearings = np.arange(360) * (2 * math.pi / 360) if bearings is None else np.asarray(bearings, float)
        self._free = grid.free_points()
        self._field = _p3_field(grid, self.config)
        self.w_slow = self.w_fast = 0.0
        self.n_updates = 0
        self.n_random = 0
        self.global_init()

    def uniform(self, n: int) -> NDArray[np.float64]:
        """``n`` poses uniform over the free cells, headings uniform."""
        i = self.rng.integers(0, len(self._free), n)
        xy = self._free[i] + self.rng.uniform(-0.5, 0.5, (n, 2)) * self.grid.resolution
        return np.column_stack([xy, self.rng.uniform(-math.pi, math.pi, n)])

    def global_init(self) -> None:
        """Global localization: ``global_particles`` uniform over the free space (KLD then cuts them down)."""
        self.particles = self.uniform(max(self.config.global_particles, self.config.max_particles))
        self.weights = np.full(len(self.particles), 1.0 / len(self.particles))
        self._moved = True

    def init_pose(self, pose: NDArray, cov: NDArray) -> None:
        """Particles from a Gaussian around a pose (x, y, phi) with covariance (3, 3) (AMCL's initialpose)."""
        n = self.config.max_particles
        self.particles = self.rng.multivariate_normal(np.asarray(pose, float), np.asarray(cov, float), n)
        self.weights = np.full(n, 1.0 / n)
        self._moved = True

    def init_position(self, xy: NDArray, cov_xy: NDArray) -> None:
        """Particles around a position (2,) with covariance (2, 2), headings uniform (e.g. a UWB fix)."""
        n = self.config.max_particles
        p = self.rng.multivariate_normal(np.asarray(xy, float), np.asarray(cov_xy, float), n)
        self.particles = np.column_stack([p, self.rng.uniform(-math.pi, math.pi, n)])
        self.weights = np.full(n, 1.0 / n)
        self._moved = True

    def start(self, decision) -> None:
        """Initialize from a :class:`indoorpose.filters.startup.StartupDecision`."""
        if decision.pose is None:
            self.global_init()
        elif not np.isfinite(decision.pose[2]):
            self.init_position(decision.pose[:2], decision.cov[:2, :2])
        else:
            self.init_pose(decision.pose, decision.cov)

    def position_cov(self) -> NDArray[np.float64]:
        """Weighted covariance of the particle positions (2, 2)."""
        w = self.weights / self.weights.sum()
        m = w @ self.particles[:, :2]
        d = self.particles[:, :2] - m
        return (d * w[:, None]).T @ d

    def estimate(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Pose of the heaviest particle cluster (as AMCL reports) and the covariance of (x, y, phi) within it."""
        pose, _, _ = largest_cluster(self.particles, self.weights, 1.0)
        near = np.hypot(*(self.particles[:, :2] - pose[:2]).T) <= 1.5
        w = np.where(near, self.weights, 0.0)
        w = w / w.sum()
        m = w @ self.particles[:, :2]
        ph = math.atan2(float(w @ np.sin(self.particles[:, 2])), float(w @ np.cos(self.particles[:, 2])))
        d = np.column_stack([self.particles[:, :2] - m, np.angle(np.exp(1j * (self.particles[:, 2] - ph)))])
        return np.array([m[0], m[1], ph]), (d * w[:, None]).T @ d

    def at_rest(self) -> None:
        """Forget any motion since the last update: the next update waits for motion (or the standing rule)."""
        self._moved = False

    def predict(self, odo_prev: NDArray, odo_now: NDArray) -> None:
        """Move the particles by an odometry increment (x, y, phi poses)."""
        odo_prev, odo_now = np.asarray(odo_prev, float), np.asarray(odo_now, float)
        dd = math.hypot(*(odo_now[:2] - odo_prev[:2]))
        da = abs(math.atan2(math.sin(odo_now[2] - odo_prev[2]), math.cos(odo_now[2] - odo_prev[2])))
        if dd > 1e-9 or da > 1e-9:
            self.particles = sample_motion_odometry(self.particles, odo_prev, odo_now, self.config.alphas, self.rng)
        self._moved = self._moved or dd >= self.config.update_min_d or da >= self.config.update_min_a

    def update(self, ranges: NDArray) -> bool:
        """Weight by a scan and resample (KLD); returns whether an update was made.

        Updates when the robot has moved enough since the last update (AMCL), or - with
        ``update_when_still`` - while it stands, if the trace of the position covariance is above
        (``still_rule="above"``) or below (``"below"``, as seed 004 section 4.3 prints it)
        ``still_cov_threshold``.
        """
        cfg = self.config
        spread = float(np.trace(self.position_cov()))
        unsure = spread > cfg.still_cov_threshold
        still_ok = cfg.update_when_still and (unsure if cfg.still_rule == "above" else not unsure)
        if not (self._moved or still_ok):
            return False
        moving = self._moved
        self._moved = False
        logl = beam_log_likelihood(self.grid, self.particles, ranges, self.bearings, cfg, self._field)
        w = self.weights * np.exp(logl - logl.max())
        total = float(w.sum())
        if not (math.isfinite(total) and total > 0):
            w = np.ones(len(w))
            total = float(len(w))
        # average likelihood for recovery (in the scale of exp(logl))
        w_avg = float(np.mean(np.exp(logl)))
        if self.n_updates == 0:
            self.w_slow = self.w_fast = w_avg
        else:
            # w_slow += a_slow (w_avg - w_slow);  w_fast += a_fast (w_avg - w_fast)
            self.w_slow += cfg.recovery_alpha_slow * (w_avg - self.w_slow)
            self.w_fast += cfg.recovery_alpha_fast * (w_avg - self.w_fast)
        self.n_updates += 1
        self.weights = w / total
        self._resample()
        if not moving:
            # standing: no motion noise spreads the copies, so jitter them (or the set collapses
            # onto the best of the initial samples)
            n = len(self.particles)
            self.particles[:, :2] += self.rng.normal(0, cfg.still_jitter_m, (n, 2))
            self.particles[:, 2] += self.rng.normal(0, cfg.still_jitter_rad, n)
        return True

    def _resample(self) -> None:
        cfg = self.config
        n_max = cfg.max_particles
        idx = systematic_resample(self.weights, n_max, self.rng)
        self.rng.shuffle(idx)
        cand = self.particles[idx]
        p_rand = max(0.0, 1.0 - self.w_fast / self.w_slow) if self.w_slow > 0 else 0.0
        n_rand = int(self.rng.binomial(n_max, min(p_rand, 1.0))) if p_rand > 0 else 0
        if n_rand:
            cand[:n_rand] = self.uniform(n_rand)
            self.n_random += n_rand
        # KLD: the smallest prefix m with m >= n_kld(bins occupied by the first m samples)
        ix = np.floor(cand[:, 0] / cfg.bin_m).astype(np.int64)
        iy = np.floor(cand[:, 1] / cfg.bin_m).astype(np.int64)
        ia = np.floor((np.angle(np.exp(1j * cand[:, 2])) + math.pi) / cfg.bin_rad).astype(np.int64)
        ix -= ix.min()
        iy -= iy.min()
        key = (ix * (iy.max() + 1) + iy) * (int(2 * math.pi / cfg.bin_rad) + 2) + ia  # one integer per bin
        _, first = np.unique(key, return_index=True)
        k_of_m = np.searchsorted(np.sort(first), np.arange(1, n_max + 1), side="left")  # bins among first m
        need = kld_sample_count(k_of_m, cfg.kld_err, cfg.kld_z)
        ok = np.flatnonzero(np.arange(1, n_max + 1) >= np.maximum(need, cfg.min_particles))
        m = int(ok[0]) + 1 if len(ok) else n_max
        self.particles = cand[:m]
        self.weights = np.full(m, 1.0 / m)
