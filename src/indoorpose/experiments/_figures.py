"""Small figure helpers for the experiments (matplotlib, Agg backend, PNG): ours solid, the seed's dashed
or hatched in the same colour."""

from __future__ import annotations

import os
from typing import Sequence

import numpy as np

__all__ = ["line_figure", "bar_figure"]


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _num(v) -> float:
    return float("nan") if v is None else float(v)


def line_figure(path: str | os.PathLike, x: Sequence[float], series: dict[str, Sequence[float]], xlabel: str,
                ylabel: str, title: str, seed: dict[str, Sequence[float]] | None = None,
                seed_x: Sequence[float] | None = None, logy: bool = False, hline: float | None = None) -> str:
    """Lines of y against x for each series; the seed's series dashed (same label order, same colours).

    Returns
    -------
    str
        The file written.
    """
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=110)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (name, y) in enumerate(series.items()):
        ax.plot(x, [_num(v) for v in y], "-o", ms=4, color=colours[k % len(colours)], label=name)
    for k, (name, y) in enumerate((seed or {}).items()):
        ax.plot(seed_x if seed_x is not None else x, [_num(v) for v in y], "--s", ms=3, mfc="none",
                color=colours[k % len(colours)], label=name)
    if hline is not None:
        ax.axhline(hline, color="0.5", lw=0.8, ls=":")
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return str(path)


def bar_figure(path: str | os.PathLike, groups: Sequence[str], series: dict[str, Sequence[float]], ylabel: str,
               title: str, seed: dict[str, Sequence[float]] | None = None, logy: bool = False,
               horizontal: bool = False) -> str:
    """Grouped bars: one group per entry of ``groups``, one bar per series; the seed's hatched.

    Returns
    -------
    str
        The file written.
    """
    plt = _plt()
    allser = list(series.items()) + [(k, v) for k, v in (seed or {}).items()]
    n, m = len(groups), max(len(allser), 1)
    width = 0.8 / m
    fig, ax = plt.subplots(figsize=(min(11.0, max(6.5, 0.3 * n * m + 2)) if not horizontal else 8,
                                    4.2 if not horizontal else max(3.5, 0.32 * n * m + 1)), dpi=110)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    pos = np.arange(n)
    for k, (name, vals) in enumerate(allser):
        is_seed = seed is not None and name in seed and k >= len(series)
        col = colours[(list(seed).index(name) if is_seed else k) % len(colours)]
        v = [_num(x) for x in vals]
        off = pos - 0.4 + width * (k + 0.5)
        kw = dict(color="white" if is_seed else col, edgecolor=col, hatch="///" if is_seed else None, label=name)
        if horizontal:
            ax.barh(off, v, height=width, **kw)
        else:
            ax.bar(off, v, width=width, **kw)
    if horizontal:
        ax.set_yticks(pos, groups, fontsize=8)
        ax.invert_yaxis()
        ax.set_xlabel(ylabel)
        if logy:
            ax.set_xscale("log")
    else:
        ax.set_xticks(pos, groups, rotation=20 if max(len(g) for g in groups) > 6 else 0, fontsize=8)
        ax.set_ylabel(ylabel)
        if logy:
            ax.set_yscale("log")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3, axis="x" if horizontal else "y")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return str(path)
