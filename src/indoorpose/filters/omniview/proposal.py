"""The observation proposal: poses drawn where a view fits, over every node of the reference graph.

A view is compared with every node's reference view at every tabled heading (the graph's rotation table); poses
are drawn in proportion to ``q(node, heading) ~ p(o | node, heading) * area(node)`` and spread around the node.
This is the data-driven proposal of sensor-resetting / mixture MCL (Thrun et al., Probabilistic Robotics 8.3.5).
The filter uses it for the observation start (the first view places the samples), augmented-MCL recovery and
the lock check; seed 003 [Gross2003] starts from uniform samples instead (``ProposalConfig(start="uniform")``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Literal

import numpy as np
from numpy.typing import NDArray

from indoorpose.filters.appearance import ReferenceGraph
from indoorpose.filters.omniview.observation import observation_errors
from indoorpose.filters.particles import systematic_resample
from indoorpose.kernels import compiled_kernels

__all__ = ["ProposalConfig", "NodeProposal", "sample_free"]


@dataclass(frozen=True)
class ProposalConfig:
    """Settings of the observation proposal and of the global start.

    Attributes
    ----------
    start : {"observation", "uniform"}
        How global localization begins (no prior pose either way). ``uniform``: the seed's samples spread
        uniformly over the free space and headings. ``observation``: the samples are drawn from the first view's
        proposal, so that the few poses that can explain the view start with samples.
    jitter_m : float
        Position spread (standard deviation, m) of poses drawn around a node.
    """

    start: Literal["observation", "uniform"] = "observation"
    jitter_m: float = 0.3

    def __post_init__(self) -> None:
        if self.start not in ("observation", "uniform"):
            raise ValueError(f"start must be 'observation' or 'uniform', got {self.start!r}")
        if not self.jitter_m >= 0:
            raise ValueError(f"jitter_m must be >= 0, got {self.jitter_m}")


def sample_free(graph: ReferenceGraph, n: int, radius_m: float, rng: np.random.Generator) -> NDArray[np.float64]:
    """``n`` poses uniform over the free space (within ``radius_m`` of a node), headings uniform.

    Returns
    -------
    ndarray, shape (n, 3)
    """
    if n == 0:
        return np.zeros((0, 3))
    nodes = graph.poses[:, :2]
    out = np.empty((0, 2))
    lo, hi = nodes.min(axis=0) - radius_m, nodes.max(axis=0) + radius_m
    while len(out) < n:
        cand = rng.uniform(lo, hi, (2 * n, 2))
        d, _ = graph.tree.query(cand, k=1)
        out = np.vstack([out, cand[d <= radius_m]])
    return np.column_stack([out[:n], rng.uniform(-math.pi, math.pi, n)])


class NodeProposal:
    """Node errors of a view over the whole graph, and poses drawn from them.

    Parameters
    ----------
    graph : ReferenceGraph
    method : {"soc", "coc", "coc-l2"}
    soc_c : float
    free_radius_m : float
        The free space: within this distance of a node.
    config : ProposalConfig
    """

    def __init__(self, graph: ReferenceGraph, method: str, soc_c: float, free_radius_m: float,
                 config: ProposalConfig) -> None:
        self.graph = graph
        self.method = method
        self.soc_c = soc_c
        self.free_radius_m = free_radius_m
        self.config = config
        self._tables: dict[tuple[int, bool], NDArray[np.float32]] = {}
        self._area: NDArray[np.float64] | None = None

    def steps(self, every: int) -> int:
        """Tabled headings per node when every ``every``-th is used."""
        return self.graph.ROTATION_STEPS // every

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
            Entry (i, k): the error at node i's position with heading ``phi_i + k every 2 pi / ROTATION_STEPS``.
        """
        g = self.graph
        lanes = self.method == "soc" and g.n_sectors == 16 and compiled_kernels()
        table = self._tables.get((every, lanes))
        if table is None:  # the strided copy is made once, not at every lock check
            table = g.rotation_table().reshape(len(g), g.ROTATION_STEPS, g.n_sectors, 3)[:, ::every]
            table = np.ascontiguousarray(table.reshape(-1, g.n_sectors, 3))
            if lanes:
                from indoorpose.filters.omniview._soc16_compiled import lane_table

                table = lane_table(table)
            self._tables[(every, lanes)] = table
        n_views = len(g) * self.steps(every)
        if lanes:  # one compiled loop over the views in SIMD lanes (the same errors)
            from indoorpose.filters.omniview._soc16_compiled import lane_soc_errors16

            obs = np.ascontiguousarray(observation, dtype=np.float32)
            return lane_soc_errors16(table, obs, float(self.soc_c), n_views).reshape(len(g), -1)
        E = np.empty(len(table))
        for a in range(0, len(table), 32768):  # bounded temporaries
            E[a:a + 32768] = observation_errors(table[a:a + 32768], observation, self.method, self.soc_c)
        return E.reshape(len(g), -1)

    def node_area(self) -> NDArray[np.float64]:
        """Share of the free space nearest to each node (shape (N,), sums to 1).

        The teaching tour puts nodes densely where the view changes fast or where it passed twice, sparsely
        along plain aisles; a proposal drawn per node in proportion to the likelihood alone would favour the
        dense places. ``q(x) ~ p(o | x)`` over the free space weights each node by the area it stands for: its
        Voronoi cell within the free space, estimated from 40 uniform free-space points per node (computed once).
        """
        if self._area is None:
            g = self.graph
            # its own fixed generator: the same graph always gets the same areas
            pts = sample_free(g, max(40 * len(g), 20000), self.free_radius_m, np.random.default_rng(0))[:, :2]
            _, near = g.tree.query(pts, k=1)
            counts = np.bincount(near, minlength=len(g)).astype(float) + 0.5  # no node gets nothing
            self._area = counts / counts.sum()
        return self._area

    def node_poses(self, index: NDArray[np.int64], every: int) -> NDArray[np.float64]:
        """Poses (k, 3) of flat (node, tabled heading) indices into :meth:`node_errors` ``.ravel()``."""
        g = self.graph
        steps = self.steps(every)
        node, k = np.divmod(np.asarray(index), steps)
        return np.column_stack([g.poses[node, :2], g.poses[node, 2] + k * (2 * math.pi / steps)])

    def jitter(self, poses: NDArray[np.float64], every: int, rng: np.random.Generator) -> NDArray[np.float64]:
        """Node poses spread by ``jitter_m`` and up to half a heading step (in place; returned)."""
        n = len(poses)
        steps = self.steps(every)
        poses[:, :2] += rng.normal(0, self.config.jitter_m, (n, 2))
        poses[:, 2] = np.angle(np.exp(1j * (poses[:, 2] + rng.uniform(-0.5, 0.5, n) * (2 * math.pi / steps))))
        return poses

    def draw(self, E: NDArray[np.float64], n: int, every: int,
             likelihood: Callable[[NDArray[np.float64]], NDArray[np.float64]],
             rng: np.random.Generator) -> NDArray[np.float64] | None:
        """``n`` poses drawn from ``p(o | x)`` over the free space, given node errors ``E`` (flat).

        Parameters
        ----------
        E : ndarray, shape (N * ROTATION_STEPS // every,)
        n : int
        every : int
        likelihood : callable
            Raw errors -> ``p(o | x)`` at the filter's current error scale.
        rng : numpy.random.Generator

        Returns
        -------
        ndarray, shape (n, 3), or None when every likelihood is zero.
        """
        # q(node, heading) ~ p(o | node, heading) * area(node)
        L = likelihood(E) * np.repeat(self.node_area(), self.steps(every))
        total = float(L.sum())
        if not (math.isfinite(total) and total > 0):
            return None
        return self.jitter(self.node_poses(systematic_resample(L, n, rng), every), every, rng)
