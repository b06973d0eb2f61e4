"""Figures: top-view trajectory and error CDF (matplotlib, Agg backend, written to PNG)."""

from __future__ import annotations

import os

import numpy as np
from numpy.typing import ArrayLike

from indoorpose.evaluation.metrics import error_cdf

__all__ = ["plot_trajectory_top", "plot_error_cdf"]


def _figure():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def plot_trajectory_top(
    path: str | os.PathLike,
    truth: ArrayLike,
    estimates: dict[str, ArrayLike],
    markers_xy: ArrayLike | None = None,
    room_extent: tuple[float, float] | None = None,
    stations: ArrayLike | None = None,
    title: str = "Camera path, top view",
) -> None:
    """Top view (x, y) of the true path and the estimated positions.

    Parameters
    ----------
    path : path-like
        PNG file to write.
    truth : array_like, shape (N, 3)
    estimates : dict of str -> array_like (N, 3)
        One series per method; NaN rows (failed frames) are skipped.
    markers_xy : array_like, shape (M, 2), optional
    room_extent : (float, float), optional
        Room size in x and y, metres, drawn as the walls.
    stations : array_like, shape (K, 3), optional
        Highlighted positions (seed 002's stations).
    title : str
    """
    plt = _figure()
    fig, ax = plt.subplots(figsize=(7, 6.5), dpi=110)
    gt = np.asarray(truth, float)
    if room_extent is not None:
        w, h = room_extent
        ax.plot([0, w, w, 0, 0], [0, 0, h, h, 0], color="0.3", lw=2, label="walls")
    if markers_xy is not None:
        m = np.asarray(markers_xy, float)
        ax.scatter(m[:, 0], m[:, 1], marker="s", s=14, color="k", label="markers")
    ax.plot(gt[:, 0], gt[:, 1], "-", color="tab:green", lw=1.5, label="true path")
    styles = [("o", "tab:blue"), ("x", "tab:red"), ("^", "tab:purple"), ("+", "tab:orange")]
    for (name, est), (mk, col) in zip(estimates.items(), styles):
        e = np.asarray(est, float)
        ok = np.all(np.isfinite(e), axis=1)
        ax.scatter(e[ok, 0], e[ok, 1], marker=mk, s=22, color=col, label=f"{name} ({ok.sum()} frames)")
    if stations is not None:
        s = np.asarray(stations, float)
        ax.scatter(s[:, 0], s[:, 1], marker="*", s=120, facecolor="none", edgecolor="tab:green",
                   label="seed 002 stations")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_title(title)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_error_cdf(path: str | os.PathLike, errors: dict[str, ArrayLike], title: str = "Position error CDF") -> None:
    """Empirical CDF of position errors, one curve per method.

    Parameters
    ----------
    path : path-like
        PNG file to write.
    errors : dict of str -> array_like (N,)
        Errors in metres; NaNs (failed frames) are dropped.
    title : str
    """
    plt = _figure()
    fig, ax = plt.subplots(figsize=(6.5, 4.2), dpi=110)
    for name, e in errors.items():
        x, p = error_cdf(np.asarray(e, float))
        if x.size:
            ax.step(np.concatenate([[0], x * 100]), np.concatenate([[0], p]), where="post", label=name)
    ax.set_xlabel("camera-centre error [cm]")
    ax.set_ylabel("fraction of frames")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.set_title(title)
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
