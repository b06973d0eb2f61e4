"""The compiled SOC loops against the array code, bit for bit: the block kernels of any sector count and the
16-sector kernels that sort in registers (the lock check's, the filter step's and the plain one)."""

from __future__ import annotations

import ast
import inspect

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("numba")

from indoorpose.filters.omniview import _soc16_compiled as soc16  # noqa: E402
from indoorpose.filters.omniview._soc_compiled import blended_soc_errors, soc_errors, sorting_network  # noqa: E402
from indoorpose.filters.omniview.observation import soc_error  # noqa: E402


def array_code(expected: np.ndarray, observed: np.ndarray, c: float) -> np.ndarray:
    """SOC as :func:`~indoorpose.filters.omniview.observation.observation_errors` computes it without Numba."""
    with np.errstate(invalid="ignore"):  # inf - inf in the views with infinite channels: NaN, as in the filter
        a = np.abs(expected - observed.astype(expected.dtype)[None])
        return soc_error((a[..., 0] + a[..., 1] + a[..., 2]) * (1.0 / 3.0), c)


def blend(table: np.ndarray, rows: np.ndarray, w0: np.ndarray) -> np.ndarray:
    """The views ``g1 + w0 (g0 - g1)`` (P, n, 3) of rows (P, 2) of a table (R, n * 3), as the filter step makes
    them in float32 (:meth:`~indoorpose.filters.appearance.ReferenceGraph.expected`)."""
    g0, g1 = (table[rows[:, k]].reshape(len(rows), -1, 3) for k in (0, 1))
    with np.errstate(invalid="ignore"):
        return g1 + w0[:, None, None] * (g0 - g1)


def views(rng: np.random.Generator, m: int, n: int, kind: str) -> np.ndarray:
    """``m`` float32 views of ``n`` sectors: uniform, a few levels only (ties), or uniform with NaN and inf."""
    if kind == "levels":
        return (rng.integers(0, 4, (m, n, 3)) / 4).astype(np.float32)
    v = rng.uniform(0, 1, (m, n, 3)).astype(np.float32)
    if kind == "special":
        flat = v.reshape(-1)
        flat[rng.integers(0, flat.size, max(1, flat.size // 97))] = np.nan
        flat[rng.integers(0, flat.size, max(1, flat.size // 89))] = np.inf
    return v


def test_the_unrolled_network_is_batchers_for_16_sectors_line_for_line():
    # the source's compare-exchanges, read back: "xP, xQ = (xP, xQ) if xP < xQ else (xQ, xP)" in the printed order
    tree = ast.parse(inspect.getsource(soc16._sorted_soc16).strip())
    pairs = []
    for node in ast.walk(tree):
        swap = isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Tuple)
        if swap and isinstance(node.value, ast.IfExp):
            a, b = (int(t.id[1:]) for t in node.targets[0].elts)
            test = node.value.test
            assert (test.left.id, test.comparators[0].id) == (f"x{a}", f"x{b}")
            assert [t.id for t in node.value.body.elts] == [f"x{a}", f"x{b}"]
            assert [t.id for t in node.value.orelse.elts] == [f"x{b}", f"x{a}"]
            pairs.append((a, b))
    first, second, size = sorting_network(16)
    assert size == 16 and len(pairs) == 63
    assert pairs == list(zip(first.tolist(), second.tolist()))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), m=st.integers(1, 200), kind=st.sampled_from(["uniform", "levels", "special"]),
       c=st.sampled_from([0.0, 0.01, 0.3]))
def test_the_16_sector_kernels_give_the_array_codes_bits(seed, m, kind, c):
    rng = np.random.default_rng(seed)
    ex = views(rng, m, 16, kind)
    obs = views(rng, 1, 16, "uniform" if kind == "special" else kind)[0]
    want = array_code(ex, obs, c)
    assert np.isnan(want).any() == (kind == "special" and bool(np.isnan(ex).any()))
    np.testing.assert_array_equal(soc16.soc_errors16(ex, obs, c), want)
    np.testing.assert_array_equal(soc16.lane_soc_errors16(soc16.lane_table(ex), obs, c, m), want)
    # blended views g1 + w0 (g0 - g1) of table rows, as the filter step makes them
    table = views(rng, 50, 16, kind).reshape(50, 48)
    rows = rng.integers(0, 50, (m, 2))
    w0 = rng.uniform(0, 1, m).astype(np.float32)
    np.testing.assert_array_equal(soc16.blended_soc_errors16(table, rows, w0, obs, c),
                                  array_code(blend(table, rows, w0), obs, c))


@pytest.mark.parametrize("n", [5, 12, 16, 24])
def test_the_block_kernels_give_the_array_codes_bits_for_any_sector_count(n):
    rng = np.random.default_rng(n)
    for kind in ("uniform", "levels", "special"):
        ex, obs = views(rng, 300, n, kind), views(rng, 1, n, "uniform")[0]
        np.testing.assert_array_equal(soc_errors(ex, obs, 0.01, *sorting_network(n)), array_code(ex, obs, 0.01))
        table = ex.reshape(300, 3 * n)
        rows = rng.integers(0, 300, (257, 2))
        w0 = rng.uniform(0, 1, 257).astype(np.float32)
        np.testing.assert_array_equal(blended_soc_errors(table, rows, w0, obs, 0.01, *sorting_network(n)),
                                      array_code(blend(table, rows, w0), obs, 0.01))


def test_the_lane_table_holds_each_view_in_one_lane_and_pads_with_zeros():
    rng = np.random.default_rng(3)
    ex = views(rng, 70, 16, "uniform")
    lanes = soc16.lane_table(ex)
    assert lanes.shape == (3, 16, 3, soc16.W) and lanes.flags.c_contiguous
    np.testing.assert_array_equal(lanes[1, :, :, 5], ex[soc16.W + 5])
    assert not lanes[2, :, :, 70 - 2 * soc16.W:].any()
