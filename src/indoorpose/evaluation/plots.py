"""Figures of trajectories and errors: top views, error over time, error CDF, resection residuals.

Drawn with matplotlib through :mod:`indoorpose.figures` (labelled axes with units, legends outside the
data, equal axes for top views); each function writes a PNG and returns the closed figure.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from indoorpose.evaluation.metrics import error_cdf
from indoorpose.figures import SERIES_STYLES, finish, legend_outside, series_colour, subplots

__all__ = ["MarkerNote", "plot_trajectory_top", "plot_error_cdf", "plot_evaluation", "plot_residuals"]


@dataclass(frozen=True)
class MarkerNote:
    """A marker a top view points out (moved after the survey, or rejected by the robust weighting).

    Attributes
    ----------
    name : str
        Shown beside the marker, e.g. ``"tag 120"``.
    xy : (float, float)
        Where the site map has it, metres.
    note : str
        Why it is marked, e.g. ``"moved 0.12 m"``.
    kind : str
        ``"moved"`` (drawn as a red ring) or ``"rejected"`` (an orange cross).
    xy_true : (float, float), optional
        Where it really is, for a moved marker (an arrow from the map position to it).
    """

    name: str
    xy: tuple[float, float]
    note: str
    kind: str = "moved"
    xy_true: tuple[float, float] | None = None


def plot_trajectory_top(
    path: str | os.PathLike,
    truth: ArrayLike,
    estimates: dict[str, ArrayLike],
    markers_xy: ArrayLike | None = None,
    room_extent: tuple[float, float] | None = None,
    stations: ArrayLike | None = None,
    title: str = "Camera path, top view",
    notes: Sequence[MarkerNote] = (),
):
    """Top view (x, y) of the true path and the estimated positions, to scale.

    Parameters
    ----------
    path : path-like
        PNG file to write.
    truth : array_like, shape (N, 3)
        True camera centres, metres.
    estimates : dict of str -> array_like (N, 3)
        One series per method; NaN rows (failed frames) are skipped.
    markers_xy : array_like, shape (M, 2), optional
        Marker positions of the site map, metres.
    room_extent : (float, float), optional
        Room size in x and y, metres, drawn as the walls.
    stations : array_like, shape (K, 3), optional
        Highlighted positions (seed 002's stations), numbered from 1.
    title : str
    notes : list of MarkerNote
        Markers to point out by name (moved ones, rejected ones).

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = subplots(figsize=(9, 6.5))
    gt = np.asarray(truth, float)
    if room_extent is not None:
        w, h = room_extent
        ax.plot([0, w, w, 0, 0], [0, 0, h, h, 0], color="0.3", lw=2, label="walls")
    if markers_xy is not None:
        m = np.asarray(markers_xy, float)
        ax.scatter(m[:, 0], m[:, 1], marker="s", s=14, color="k", label=f"markers ({len(m)})")
    ax.plot(gt[:, 0], gt[:, 1], "-", color="tab:green", lw=1.5, label="true path")
    ax.plot(gt[:1, 0], gt[:1, 1], "o", ms=9, mfc="none", mec="tab:green", mew=2, label="start")
    for k, (name, est) in enumerate(estimates.items()):
        e = np.asarray(est, float)
        ok = np.all(np.isfinite(e), axis=1)
        mk = ("o", "x", "^", "+")[k % 4]
        ax.scatter(e[ok, 0], e[ok, 1], marker=mk, s=22, color=series_colour(name, k),
                   facecolor="none" if mk in "o^" else None, label=f"{name} ({ok.sum()} of {len(e)} frames)")
    if stations is not None:
        s = np.asarray(stations, float)
        ax.scatter(s[:, 0], s[:, 1], marker="*", s=120, facecolor="none", edgecolor="tab:green",
                   label="seed 002 stations")
        for i, p in enumerate(s, 1):
            ax.annotate(str(i), p[:2], xytext=(5, 5), textcoords="offset points", fontsize=8, color="tab:green")
    notes_placed: list = []
    for kind, style in (("moved", dict(marker="o", s=160, facecolor="none", edgecolor="tab:red", lw=1.8)),
                        ("rejected", dict(marker="x", s=90, color="tab:orange", lw=1.8))):
        sel = [n for n in notes if n.kind == kind]
        if not sel:
            continue
        xy = np.array([n.xy for n in sel], float)
        ax.scatter(xy[:, 0], xy[:, 1], label=f"{kind}: " + ", ".join(n.name for n in sel), **style)
        for n in sel:
            note = ax.annotate(f"{n.name}\n{n.note}", n.xy, xytext=(12, 0), textcoords="offset points", fontsize=7,
                               va="center", color=style.get("edgecolor", style.get("color")),
                               bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="none", alpha=0.8))
            notes_placed.append(note)
            if n.xy_true is not None and np.hypot(*np.subtract(n.xy_true, n.xy)) > 1e-3:
                ax.annotate("", n.xy_true, n.xy, arrowprops=dict(arrowstyle="->", color="tab:red", lw=1.2))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.set_title(title)
    legend_outside(ax)
    if notes_placed:  # each note where it covers least, measured on the laid-out figure
        fig.canvas.draw()
        avoid = np.zeros((0, 2))
        if stations is not None:  # each station's star and its number (5 points up and right of it)
            at = ax.transData.transform(np.asarray(stations, float)[:, :2])
            avoid = np.vstack([at, at + 8 * fig.dpi / 72])
        for note in notes_placed:
            _place_note(ax, note, avoid)
    return finish(fig, path)


#: where a marker's note may go, in points from the marker: right or left, level, above or below
_NOTE_OFFSETS = ((12, 0, "left"), (-12, 0, "right"), (12, 20, "left"), (-12, 20, "right"), (12, -20, "left"),
                 (-12, -20, "right"), (0, 32, "center"), (0, -32, "center"), (12, 40, "left"), (12, -40, "left"),
                 (-12, 40, "right"), (-12, -40, "right"))


def _place_note(ax, note, avoid: NDArray[np.float64]) -> None:
    """Move annotation ``note`` to the offset of :data:`_NOTE_OFFSETS` where its text, measured as drawn, lies
    inside the axes and farthest from the display points ``avoid`` (K, 2) (the stations, the notes placed)."""
    renderer = ax.figure.canvas.get_renderer()
    frame = ax.get_window_extent(renderer)
    best, score = _NOTE_OFFSETS[0], -np.inf
    for dx, dy, ha in _NOTE_OFFSETS:
        note.set_position((dx, dy))
        note.set_ha(ha)
        box = note.get_window_extent(renderer)
        inside = frame.x0 <= box.x0 and box.x1 <= frame.x1 and frame.y0 <= box.y0 and box.y1 <= frame.y1
        if len(avoid):  # distance from each point to the box (0 inside it)
            gx = np.maximum(np.maximum(box.x0 - avoid[:, 0], avoid[:, 0] - box.x1), 0)
            gy = np.maximum(np.maximum(box.y0 - avoid[:, 1], avoid[:, 1] - box.y1), 0)
            d = float(np.min(np.hypot(gx, gy))) - 8 * ax.figure.dpi / 72  # a star's radius
        else:
            d = 0.0
        if d + (0 if inside else -1e6) > score:
            best, score = (dx, dy, ha), d + (0 if inside else -1e6)
    note.set_position(best[:2])
    note.set_ha(best[2])


def plot_error_cdf(path: str | os.PathLike, errors: dict[str, ArrayLike], title: str = "Position error CDF",
                   xlabel: str = "camera-centre error [cm]"):
    """Empirical CDF of errors, one curve per method.

    Parameters
    ----------
    path : path-like
        PNG file to write.
    errors : dict of str -> array_like (N,)
        Errors in metres (drawn in centimetres); NaNs (failed frames) are dropped and counted in the legend.
    title : str
    xlabel : str

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = subplots(figsize=(8, 4.2))
    for k, (name, e) in enumerate(errors.items()):
        e = np.asarray(e, float)
        x, p = error_cdf(e)
        failed = int(np.sum(~np.isfinite(e)))
        label = name + (f" ({failed} failed)" if failed else "")
        ax.step(np.concatenate([[0], x * 100]), np.concatenate([[0], p]), where="post",
                ls=SERIES_STYLES[k % len(SERIES_STYLES)][1], color=series_colour(name, k), label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("fraction of frames [0-1]")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.set_title(title)
    legend_outside(ax)
    return finish(fig, path)


def plot_evaluation(out_dir: str | os.PathLike, evaluations, truth_positions: ArrayLike,
                    title: str = "") -> list[str]:
    """The figures of ``indoorpose evaluate``: top-view trajectories, error over time, error CDF.

    Parameters
    ----------
    out_dir : path-like
        Folder for ``trajectories.png``, ``errors.png`` and ``cdf.png``.
    evaluations : sequence of Evaluation
    truth_positions : array_like, shape (M, 3)
        The whole true path (drawn as a line), metres.
    title : str
        Prefix of the figure titles.

    Returns
    -------
    list of str
        The files written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    gt = np.asarray(truth_positions, float)
    files = []
    fig, ax = subplots(figsize=(9, 6.5))
    ok = np.all(np.isfinite(gt), axis=1)
    ax.plot(gt[ok, 0], gt[ok, 1], "-", color="0.25", lw=1.5, label="truth")
    if ok.any():
        ax.plot(*gt[ok][0, :2], "o", ms=9, color="0.25", mfc="none", mec="0.25", mew=2, label="start")
    for k, ev in enumerate(evaluations):
        mk, ls = SERIES_STYLES[k % len(SERIES_STYLES)]
        ax.plot(ev.estimate[:, 0], ev.estimate[:, 1], marker=mk, ls=ls, ms=3, lw=0.6, color=series_colour(ev.name, k),
                label=f"{ev.name} (RMSE {ev.stats.get('rmse_m', float('nan')):.3f} m)")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    legend_outside(ax)
    ax.set_title(f"{title}trajectories, top view".strip())
    files.append(str(out / "trajectories.png"))
    finish(fig, files[-1])

    rot = any(getattr(ev, "rot_errors_deg", None) is not None for ev in evaluations)
    fig, axes = subplots(2 if rot else 1, 1, figsize=(9, 6.4 if rot else 3.8), sharex=True, squeeze=False)
    stamps = [np.min(ev.stamps) for ev in evaluations if len(ev.stamps)]
    t0 = min(stamps) if stamps else 0.0
    for k, ev in enumerate(evaluations):
        order = np.argsort(ev.stamps, kind="stable")  # pairs come in evo's order; plot them in time
        ls = SERIES_STYLES[k % len(SERIES_STYLES)][1]
        colour = series_colour(ev.name, k)
        axes[0, 0].plot(ev.stamps[order] - t0, ev.errors_m[order], ls=ls, lw=0.9, color=colour, label=ev.name)
        if rot and ev.rot_errors_deg is not None:
            axes[1, 0].plot(ev.stamps[order] - t0, ev.rot_errors_deg[order], ls=ls, lw=0.9, color=colour,
                            label=ev.name)
    axes[-1, 0].set_xlabel("time since the first pose [s]")
    axes[0, 0].set_ylabel("position error [m]")
    if rot:
        axes[1, 0].set_ylabel("rotation error [deg]")
    for ax in axes[:, 0]:
        ax.grid(alpha=0.3)
        legend_outside(ax)
    axes[0, 0].set_title(f"{title}error over time".strip())
    files.append(str(out / "errors.png"))
    finish(fig, files[-1])

    files.append(str(out / "cdf.png"))
    plot_error_cdf(files[-1], {ev.name: ev.errors_m for ev in evaluations}, title=f"{title}position error CDF".strip())
    return files


#: above this many image points the residual figure draws dots without point names instead of named bars
MAX_BAR_POINTS = 400


def plot_residuals(path: str | os.PathLike, results: dict[str, dict], title: str = ""):
    """Seed 000 Fig. 10/11: each image point's residual over m0 (x and y side by side) and its weight, one
    panel per result, the points named by marker and corner on the x axis.

    Parameters
    ----------
    path : path-like
        PNG file to write.
    results : dict of str -> dict
        Per label (e.g. ``unit``, ``tukey``): ``residuals_px`` (N, 2), ``weights`` (N,), ``sigma0_px``
        (m0, the a-posteriori sigma of one image coordinate, pixels) and ``labels`` (N,) point names such as
        ``"120:TL"`` (marker id and corner).

    title : str
        Prefix of the panel titles.

    Returns
    -------
    matplotlib.figure.Figure
    """
    n = len(results)
    n_pts = max(len(np.asarray(r["weights"]).reshape(-1)) for r in results.values())
    many = n_pts > MAX_BAR_POINTS
    fig, axes = subplots(n, 1, figsize=(min(24.0, max(9.0, 0.13 * min(n_pts, MAX_BAR_POINTS) + 3)), 3.4 * n),
                         squeeze=False)
    cap = 6.0  # gross errors would flatten the rest: clip the bars and print their values
    for ax, (name, r) in zip(axes[:, 0], results.items()):
        v = np.abs(np.asarray(r["residuals_px"], float)).reshape(-1, 2)
        w = np.asarray(r["weights"], float).reshape(-1)
        m0 = float(r["sigma0_px"])
        k = np.arange(len(w))
        ratio = v / m0
        if many:  # thousands of bars and labels take minutes to draw and cannot be read: dots, no names
            ax.plot(k, np.minimum(ratio[:, 0], cap), ".", ms=2, color="tab:blue", label="|v_x| / m0")
            ax.plot(k, np.minimum(ratio[:, 1], cap), ".", ms=2, color="tab:orange", label="|v_y| / m0")
        else:
            ax.bar(k - 0.2, np.minimum(ratio[:, 0], cap), width=0.4, color="tab:blue", alpha=0.8, label="|v_x| / m0")
            ax.bar(k + 0.2, np.minimum(ratio[:, 1], cap), width=0.4, color="tab:orange", alpha=0.8, label="|v_y| / m0")
            for (kk, rr) in zip(np.repeat(k, 2) + np.tile([-0.2, 0.2], len(k)), ratio.reshape(-1)):
                if rr > cap:  # the clipped bar's value above it, level, on white
                    ax.text(kk, cap * 1.02, f"{rr:.0f}", ha="center", va="bottom", fontsize=7,
                            bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="0.6", lw=0.5))
        ax.set_ylim(0, cap * 1.25 if ratio.max() > cap else max(ratio.max() * 1.1, 3.2))
        ax.axhline(1, color="0.5", lw=0.6, ls=":", label="1, 2, 3 m0")
        for level in (2, 3):
            ax.axhline(level, color="0.5", lw=0.6, ls=":")
        ax.set_ylabel(f"|v| / m0 [-] (clipped at {cap:g})" if ratio.max() > cap else "|v| / m0 [-]")
        if many:
            ax.set_xlim(-0.7, len(k) - 0.3)
            ax.set_xlabel(f"image point, in the record's order ({len(k)} points: too many to name each)")
        else:
            labels = [str(s) for s in r.get("labels", k)]
            ax.set_xticks(k, labels, rotation=90, fontsize=6 if len(k) > 40 else 7)
            ax.set_xlim(-0.7, len(k) - 0.3)
            ax.set_xlabel("image point (marker id : corner, or centre of a coded target)")
        ax2 = ax.twinx()
        ax2.plot(k, w, ".", color="tab:red", ms=1 if many else 3, label="weight")
        ax2.set_ylim(-0.05, 1.1)
        ax2.set_ylabel("weight [0-1]", color="tab:red")
        share = [np.mean(v < m0), np.mean((v >= m0) & (v < 2 * m0)), np.mean(v >= 2 * m0)]
        ax.set_title(f"{title}{name}: m0 = {m0:.3f} px; |v| < m0 {100 * share[0]:.0f} %, 1-2 m0 "
                     f"{100 * share[1]:.0f} %, > 2 m0 {100 * share[2]:.0f} %; weight 0: {int(np.sum(w == 0))} "
                     "points", fontsize=9)
    h1, l1 = axes[0, 0].get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    # one legend for the panels, right of the twin axis' label (constrained layout makes room for it)
    fig.legend(h1 + h2, l1 + l2, loc="outside right upper", fontsize=8)
    return finish(fig, path)


def plot_fused_top(path: str | os.PathLike, positions: ArrayLike, covariances: ArrayLike | None = None,
                   fixes_xy: ArrayLike | None = None, anchors_xy: dict[str, ArrayLike] | None = None,
                   title: str = "fused trajectory, top view", n_ellipses: int = 12):
    """Top view of a fused trajectory, to scale: the path with its start and end, 2-sigma position
    ellipses along it, the position fixes it used and the UWB anchors by name.

    Parameters
    ----------
    path : path-like
        PNG file to write.
    positions : array_like, shape (N, 2)
        Fused x, y per time stamp, metres.
    covariances : array_like, shape (N, 2, 2), optional
        Their position covariances, m^2 (ellipses at ``n_ellipses`` evenly spaced poses).
    fixes_xy : array_like, shape (K, 2), optional
        Position or pose fixes (UWB positions, visual fixes), metres.
    anchors_xy : dict of str -> array_like (2,) or (3,), optional
        UWB anchor positions by id, metres.
    title : str
    n_ellipses : int

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.patches import Ellipse

    fig, ax = subplots(figsize=(9, 6.5))
    X = np.asarray(positions, float).reshape(-1, 2)
    fx = np.zeros((0, 2)) if fixes_xy is None else np.asarray(fixes_xy, float).reshape(-1, 2)
    if len(fx):
        ax.plot(fx[:, 0], fx[:, 1], ".", ms=3, alpha=0.5, color="tab:gray", label=f"position fixes ({len(fx)})")
    ax.plot(X[:, 0], X[:, 1], "-", lw=1.5, color="tab:blue", label=f"fused ({len(X)} poses)")
    if len(X):
        ax.plot(*X[0], "o", ms=9, mfc="none", mec="tab:green", mew=2, label="start")
        ax.plot(*X[-1], "s", ms=8, mfc="none", mec="tab:red", mew=2, label="end")
    if covariances is not None and len(X):
        P = np.asarray(covariances, float).reshape(-1, 2, 2)
        for j, i in enumerate(np.unique(np.linspace(0, len(X) - 1, n_ellipses).astype(int))):
            # axes of the 2-sigma ellipse: 2 sqrt(eigenvalues) along the eigenvectors of the 2x2 covariance
            w, V = np.linalg.eigh(P[i])
            ang = np.degrees(np.arctan2(V[1, 1], V[0, 1]))
            ax.add_patch(Ellipse(X[i], 4 * np.sqrt(max(w[1], 0.0)), 4 * np.sqrt(max(w[0], 0.0)), angle=ang,
                                 fill=False, color="tab:purple", lw=0.8, label="2-sigma position" if j == 0 else None))
    if anchors_xy:
        A = np.array([np.asarray(v, float)[:2] for v in anchors_xy.values()])
        ax.plot(A[:, 0], A[:, 1], "k^", label=f"UWB anchors ({len(A)})")
        for name, p in zip(anchors_xy, A):
            ax.annotate(str(name), p, xytext=(4, 4), textcoords="offset points", fontsize=7)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.set_title(title)
    legend_outside(ax)
    return finish(fig, path)


__all__ += ["plot_fused_top"]
