"""The grid's two nearest nodes are the KD-tree's, to the last bit, wherever the points are."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from indoorpose.filters.appearance import ReferenceGraph
from indoorpose.filters.nearest_nodes import NearestTwo


def _path_nodes(rng, n=600):
    """Nodes every ~0.5 m along a few aisles of a 30 x 25 m store (as a taught graph has them)."""
    aisles = [np.column_stack([np.linspace(1, 29, n // 4), np.full(n // 4, y)]) for y in (2.0, 8.0, 14.0)]
    cross = np.column_stack([np.full(n // 4, 15.0), np.linspace(2, 23, n // 4)])
    return np.vstack([*aisles, cross]) + rng.normal(0, 0.05, (n, 2))


@pytest.mark.parametrize("compiled", [False, True], ids=["numpy", "compiled"])
@pytest.mark.parametrize("layout", ["aisles", "uniform", "clustered"])
def test_the_grid_gives_the_trees_distances_and_indices_exactly(layout, compiled, monkeypatch):
    from indoorpose import kernels

    monkeypatch.setitem(kernels._CHOICE, "compiled", compiled)
    rng = np.random.default_rng(5)
    nodes = {"aisles": _path_nodes(rng),
             "uniform": rng.uniform([0, 0], [50, 45], (3500, 2)),
             "clustered": np.vstack([rng.normal(c, 0.3, (200, 2)) for c in ([0, 0], [40, 5], [10, 30])])}[layout]
    nn = NearestTwo(nodes)
    tree = cKDTree(nodes)
    lo, hi = nodes.min(axis=0), nodes.max(axis=0)
    # near the nodes, anywhere in the extent, and far outside it (the tree answers those)
    points = np.vstack([nodes[rng.integers(0, len(nodes), 20000)] + rng.normal(0, 0.8, (20000, 2)),
                        rng.uniform(lo - 10, hi + 10, (20000, 2)),
                        rng.uniform(lo - 500, hi + 500, (500, 2))])
    d, idx = nn.query(points)
    d_ref, idx_ref = tree.query(points, k=2)
    np.testing.assert_array_equal(d, d_ref)
    np.testing.assert_array_equal(idx, idx_ref)
    if layout != "clustered":  # the grid, not the tree, answers the points near the nodes (a dense cluster: the tree)
        ij = np.floor((points[:20000] - nn.lo) / nn.cell_m).astype(int)
        assert nn.usable[ij[:, 0] * nn.shape[1] + ij[:, 1]].mean() > 0.95
    assert d.shape == (len(points), 2) and idx.dtype.kind == "i"


@given(st.lists(st.tuples(st.floats(-20, 20), st.floats(-20, 20)), min_size=2, max_size=40, unique=True),
       st.integers(0, 2**32 - 1))
def test_any_nodes_any_points(nodes, seed):
    """Any nodes, points around and beyond them: the tree's answer, but where two candidates are tied (the same
    squared distance: then either order is right)."""
    from indoorpose import kernels

    xy = np.array(nodes, float)
    tree = cKDTree(xy)
    points = np.random.default_rng(seed).uniform(-30, 30, (300, 2))
    nn = NearestTwo(xy, tree)
    answers = []
    for compiled in (False, True):  # the two kernels give the same answer, ties included
        kernels.use_compiled_kernels(compiled)
        try:
            answers.append(nn.query(points))
        finally:
            kernels._CHOICE.clear()
    np.testing.assert_array_equal(answers[0][0], answers[1][0])
    np.testing.assert_array_equal(answers[0][1], answers[1][1])
    d, idx = answers[0]
    d_ref, idx_ref = tree.query(points, k=min(3, len(xy)))
    np.testing.assert_array_equal(d, d_ref[:, :2])
    tie_01 = d_ref[:, 0] == d_ref[:, 1]
    tie_12 = d_ref[:, 1] == d_ref[:, 2] if len(xy) > 2 else np.zeros(len(points), bool)
    np.testing.assert_array_equal(idx[~tie_01 & ~tie_12], idx_ref[~tie_01 & ~tie_12, :2])
    np.testing.assert_array_equal(idx[~tie_01, 0], idx_ref[~tie_01, 0])
    # a tie still names nodes at the distance given
    dxy = xy[idx] - points[:, None]
    np.testing.assert_array_equal(np.sqrt(dxy[..., 0] * dxy[..., 0] + dxy[..., 1] * dxy[..., 1]), d)


def test_a_graphs_expected_views_are_the_same_from_the_grid_and_the_tree(monkeypatch):
    """The filter's expected views for many poses (the grid) equal those from the tree alone."""
    rng = np.random.default_rng(2)
    nodes = _path_nodes(rng, 400)
    poses = np.column_stack([nodes, rng.uniform(-np.pi, np.pi, len(nodes))])
    graph = ReferenceGraph(poses, rng.uniform(0, 1, (len(nodes), 16, 3)))
    P = np.column_stack([nodes[rng.integers(0, len(nodes), 3000)] + rng.normal(0, 1.0, (3000, 2)),
                         rng.uniform(-np.pi, np.pi, 3000)])
    fast, fast_exact = graph.expected(P), graph.expected(P, exact=True)
    assert graph._nearest is not None  # built and used
    monkeypatch.setattr(ReferenceGraph, "GRID_FROM", 10**9)  # the tree alone
    np.testing.assert_array_equal(graph.expected(P), fast)
    np.testing.assert_array_equal(graph.expected(P, exact=True), fast_exact)


def test_bad_nodes_are_refused():
    with pytest.raises(ValueError, match="shape"):
        NearestTwo(np.zeros((1, 2)))
    with pytest.raises(ValueError, match="shape"):
        NearestTwo(np.zeros((5, 3)))


def test_a_pickled_graph_leaves_its_grid_behind_and_answers_the_same():
    import pickle

    rng = np.random.default_rng(3)
    nodes = _path_nodes(rng, 200)
    graph = ReferenceGraph(np.column_stack([nodes, np.zeros(len(nodes))]), rng.uniform(0, 1, (len(nodes), 16, 3)))
    P = np.column_stack([nodes[rng.integers(0, len(nodes), 500)] + rng.normal(0, 0.5, (500, 2)), np.zeros(500)])
    before = graph.expected(P)
    assert graph._nearest is not None
    again = pickle.loads(pickle.dumps(graph))
    assert again._nearest is None and graph._nearest is not None
    np.testing.assert_array_equal(again.expected(P), before)


@pytest.mark.parametrize("spread", [0.0, 5.0, 40.0])
def test_the_compiled_table_rows_are_the_array_codes_to_the_bit(spread, monkeypatch):
    """One compiled loop (grid cell, two nearest nodes, table rows, weight) against the array code, for poses near
    the nodes, at the nodes themselves and far outside the grid (where the tree answers)."""
    pytest.importorskip("numba")
    from indoorpose import kernels

    rng = np.random.default_rng(int(spread))
    n = 400
    nodes = np.column_stack([rng.uniform(0, 20, n), rng.uniform(0, 15, n), rng.uniform(-np.pi, np.pi, n)])
    graph = ReferenceGraph(nodes, rng.uniform(0, 1, (n, 16, 3)))
    P = np.column_stack([rng.uniform(-spread, 20 + spread, 3000), rng.uniform(-spread, 15 + spread, 3000),
                         rng.uniform(-8, 8, 3000)])
    P[::5, :2] = nodes[rng.integers(0, n, len(P[::5])), :2]  # exactly at a node: weight 1
    P[1::97, 2] = nodes[0, 2] + (np.arange(len(P[1::97])) + 0.5) * (2 * np.pi / 64)  # headings half a step off
    rows, w = {}, {}
    for compiled in (False, True):
        monkeypatch.setitem(kernels._CHOICE, "compiled", compiled)
        rows[compiled], w[compiled] = graph.table_rows(P)
    np.testing.assert_array_equal(rows[True], rows[False])
    np.testing.assert_array_equal(w[True], w[False])
    assert w[True].dtype == np.float32 and np.any(w[True] == 1.0)
