"""Figures: top-view trajectory and error CDF (matplotlib, Agg backend, written to PNG)."""

from __future__ import annotations

import os

import numpy as np
from numpy.typing import ArrayLike

from indoorpose._io import save_figure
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
    save_figure(fig, path)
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
    save_figure(fig, path)
    plt.close(fig)


def plot_evaluation(out_dir: str | os.PathLike, evaluations, truth_positions: ArrayLike,
                    title: str = "") -> list[str]:
    """The figures of ``indoorpose evaluate``: top-view trajectories, error over time, error CDF.

    Parameters
    ----------
    out_dir : path-like
        Folder for ``trajectories.png``, ``errors.png`` and ``cdf.png``.
    evaluations : sequence of Evaluation
    truth_positions : array_like, shape (M, 3)
        The whole true path (drawn as a line).
    title : str
        Prefix of the figure titles.

    Returns
    -------
    list of str
        The files written.
    """
    from pathlib import Path

    plt = _figure()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    gt = np.asarray(truth_positions, float)
    files = []
    fig, ax = plt.subplots(figsize=(7, 6.5), dpi=110)
    ok = np.all(np.isfinite(gt), axis=1)
    ax.plot(gt[ok, 0], gt[ok, 1], "-", color="0.25", lw=1.5, label="truth")
    for ev in evaluations:
        ax.plot(ev.estimate[:, 0], ev.estimate[:, 1], ".-", ms=3, lw=0.6,
                label=f"{ev.name} (RMSE {ev.stats.get('rmse_m', float('nan')):.3f} m)")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{title}trajectories, top view".strip())
    fig.tight_layout()
    files.append(str(out / "trajectories.png"))
    save_figure(fig, files[-1])
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7.5, 3.8), dpi=110)
    t0 = min(ev.stamps[0] for ev in evaluations if len(ev.stamps)) if any(len(ev.stamps) for ev in evaluations) else 0
    for ev in evaluations:
        ax.plot(ev.stamps - t0, ev.errors_m, lw=0.9, label=ev.name)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position error [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{title}error over time".strip())
    fig.tight_layout()
    files.append(str(out / "errors.png"))
    save_figure(fig, files[-1])
    plt.close(fig)

    files.append(str(out / "cdf.png"))
    plot_error_cdf(files[-1], {ev.name: ev.errors_m for ev in evaluations}, title=f"{title}position error CDF".strip())
    return files


__all__ += ["plot_evaluation"]


def plot_residuals(path: str | os.PathLike, results: dict[str, dict], title: str = "") -> None:
    """Seed 000 Fig. 10/11: each image coordinate's residual over m0 and its weight, one panel per result.

    Parameters
    ----------
    path : path-like
        PNG file to write.
    results : dict of str -> dict
        Per label (e.g. ``unit``, ``tukey``): ``residuals_px`` (N, 2), ``weights`` (N,), ``sigma0_px``
        (m0, the a-posteriori sigma of one image coordinate) and ``labels`` (N,) point names.
    title : str
    """
    plt = _figure()
    n = len(results)
    fig, axes = plt.subplots(n, 1, figsize=(9, 3.0 * n), dpi=110, squeeze=False)
    for ax, (name, r) in zip(axes[:, 0], results.items()):
        v = np.abs(np.asarray(r["residuals_px"], float)).reshape(-1)  # x, y of each point in turn
        w = np.repeat(np.asarray(r["weights"], float), 2)
        m0 = float(r["sigma0_px"])
        k = np.arange(1, len(v) + 1)
        ratio = v / m0
        cap = 6.0  # gross errors would flatten the rest: clip the bars and print their values
        ax.bar(k, np.minimum(ratio, cap), color="tab:blue", alpha=0.75, label="|v| / m0")
        for kk, rr in zip(k, ratio):
            if rr > cap:
                ax.text(kk, cap, f"{rr:.0f}", ha="center", va="bottom", fontsize=6, rotation=90)
        ax.set_ylim(0, cap * 1.25 if ratio.max() > cap else max(ratio.max() * 1.1, 3.2))
        for level in (1, 2, 3):
            ax.axhline(level, color="0.5", lw=0.6, ls=":")
        ax.set_ylabel("|v| / m0")
        ax.set_xlabel("observation (image x, y of each point)")
        ax2 = ax.twinx()
        ax2.plot(k, w, "o-", color="tab:red", ms=3, lw=1, label="weight")
        ax2.set_ylim(-0.05, 1.1)
        ax2.set_ylabel("weight", color="tab:red")
        share = [np.mean(v < m0), np.mean((v >= m0) & (v < 2 * m0)), np.mean(v >= 2 * m0)]
        ax.set_title(f"{title}{name}: m0 = {m0:.3f} px; |v| < m0 {100 * share[0]:.0f} %, 1-2 m0 "
                     f"{100 * share[1]:.0f} %, > 2 m0 {100 * share[2]:.0f} %; weight 0: {int(np.sum(w == 0) // 2)} "
                     "points", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


__all__ += ["plot_residuals"]
