"""Figure helpers for the experiments: ours solid, the seed's dashed or hatched in the same colour.

Built on :mod:`indoorpose.figures` (labelled axes, legend outside the data). Series that coincide stay
visible: each line has its own marker and dash pattern, and the markers of later series are drawn
smaller, so a line under another still shows.
"""

from __future__ import annotations

import os
from typing import Mapping, Sequence

import numpy as np

from indoorpose.figures import finish, legend_outside, pyplot, subplots

__all__ = ["line_figure", "bar_figure"]


#: (marker, line style) of the series run here, each pattern its own so that two series on the same values stay
#: two lines: never plain dashed, which is the seed's printed values' style alone
_OURS_STYLES = (("o", "-"), ("^", "-."), ("D", ":"), ("v", (0, (1, 1))), ("P", (0, (3, 1, 1, 1, 1, 1))),
                ("X", (0, (8, 2, 1, 2))), ("*", (0, (6, 1))))


def _num(v) -> float:
    return float("nan") if v is None else float(v)


def line_figure(path: str | os.PathLike, x: Sequence[float], series: Mapping[str, Sequence[float | None]], xlabel: str,
                ylabel: str, title: str, seed: Mapping[str, Sequence[float | None]] | None = None,
                seed_x: Sequence[float] | None = None, logy: bool = False, hline: float | None = None,
                hline_label: str | None = None) -> str:
    """Lines of y against x for each series; the seed's series dashed (same label order, same colours).

    Parameters
    ----------
    path : path-like
        PNG file to write.
    x : sequence of float, length N
    series : dict of str -> sequence of float (N,)
        Ours; None or NaN leaves a gap.
    xlabel, ylabel : str
        Axis labels, with units in brackets.
    title : str
    seed : dict of str -> sequence of float, optional
        The seed's values, drawn dashed with hollow squares.
    seed_x : sequence of float, optional
        Their x (default ``x``).
    logy : bool
    hline : float, optional
        A reference level (dotted), named ``hline_label`` in the legend.
    hline_label : str, optional

    Returns
    -------
    str
        The file written.
    """
    fig, ax = subplots(figsize=(8.5, 4.2))
    colours = pyplot().rcParams["axes.prop_cycle"].by_key()["color"]
    drawn: list[tuple[str, np.ndarray]] = []
    for k, (name, y) in enumerate(series.items()):
        mk, ls = _OURS_STYLES[k % len(_OURS_STYLES)]
        vals = np.array([_num(v) for v in y])
        # a series on another's values (within 2 %) is one line on the plot: the legend says which
        same = next((n for n, v in drawn if np.array_equal(np.isnan(v), np.isnan(vals))
                     and np.allclose(v[~np.isnan(v)], vals[~np.isnan(vals)], rtol=0.02, atol=0)), None)
        drawn.append((name, vals))
        ax.plot(x, vals, marker=mk, ls=ls, ms=max(3.0, 7.0 - k), mfc="none" if k % 2 else None,
                color=colours[k % len(colours)], label=name if same is None else f"{name} (on {same})",
                zorder=3 + k)
    for k, (name, y) in enumerate((seed or {}).items()):
        ax.plot(seed_x if seed_x is not None else x, [_num(v) for v in y], "--s", ms=3, mfc="none",
                color=colours[k % len(colours)], label=name)
    if hline is not None:
        ax.axhline(hline, color="0.5", lw=0.8, ls=":", label=hline_label)
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    legend_outside(ax)
    finish(fig, path)
    return str(path)


def bar_figure(path: str | os.PathLike, groups: Sequence[str], series: Mapping[str, Sequence[float | None]],
               ylabel: str, title: str, seed: Mapping[str, Sequence[float | None]] | None = None, logy: bool = False,
               horizontal: bool = False, xlabel: str = "", missing: str = "none", values: bool = False) -> str:
    """Grouped bars: one group per entry of ``groups``, one bar per series; the seed's hatched.

    Parameters
    ----------
    path : path-like
        PNG file to write.
    groups : sequence of str, length N
        The category of each group (tick labels).
    series : dict of str -> sequence of float (N,)
        Ours; None or NaN draws no bar.
    ylabel : str
        The value axis' label, with its unit in brackets.
    title : str
    seed : dict of str -> sequence of float (N,), optional
        The seed's values, hatched, coloured as the series in the same position.
    logy : bool
        Logarithmic value axis.
    horizontal : bool
        Bars along x (long group names).
    xlabel : str
        What the groups are (e.g. ``"station"``); the category axis' label.
    missing : str
        Written where a value is None or NaN (no bar), so that it does not read as 0.
    values : bool
        Write each bar's value at its end.

    Returns
    -------
    str
        The file written.
    """
    allser = list(series.items()) + [(k, v) for k, v in (seed or {}).items()]
    n, m = len(groups), max(len(allser), 1)
    width = 0.8 / m
    size = ((min(12.0, max(7.5, 0.3 * n * m + 4)), 4.2) if not horizontal else (9.5, max(3.5, 0.32 * n * m + 1)))
    fig, ax = subplots(figsize=size)
    colours = pyplot().rcParams["axes.prop_cycle"].by_key()["color"]
    pos = np.arange(n)
    for k, (name, vals) in enumerate(allser):
        is_seed = seed is not None and name in seed and k >= len(series)
        col = colours[(list(seed or {}).index(name) if is_seed else k) % len(colours)]
        v = [_num(x) for x in vals]
        off = pos - 0.4 + width * (k + 0.5)
        kw = dict(color="white" if is_seed else col, edgecolor=col, hatch="///" if is_seed else None, label=name)
        bars = ax.barh(off, v, height=width, **kw) if horizontal else ax.bar(off, v, width=width, **kw)
        if values:  # each bar's value at its end (a bar of 0 has no length to see)
            ax.bar_label(bars, labels=[f"{x:g}" if np.isfinite(x) else "" for x in v], fontsize=7, padding=2,
                         color=col)
        for o, value in zip(off, v):  # no bar is not a bar of 0: say so where it would be
            if not np.isfinite(value):
                xy = (0, o) if horizontal else (o, 0)
                ax.annotate(missing, xy, xytext=(3, 0) if horizontal else (0, 3), textcoords="offset points",
                            ha="left" if horizontal else "center", va="center" if horizontal else "bottom",
                            fontsize=7, color=col, rotation=0 if horizontal else 90)
    if horizontal:
        ax.set_yticks(pos, groups, fontsize=8)
        ax.invert_yaxis()
        ax.set_xlabel(ylabel)
        ax.set_ylabel(xlabel)
        if logy:
            ax.set_xscale("log")
    else:
        ax.set_xticks(pos, groups, rotation=20 if max(len(g) for g in groups) > 6 else 0, fontsize=8)
        ax.set_ylabel(ylabel)
        ax.set_xlabel(xlabel)
        if logy:
            ax.set_yscale("log")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3, axis="x" if horizontal else "y")
    legend_outside(ax)
    finish(fig, path)
    return str(path)
