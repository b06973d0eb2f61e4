"""Survey figure: markers and camera stations in 3D and from above, to scale (matplotlib, PNG)."""

from __future__ import annotations

import os

import numpy as np

from indoorpose.figures import finish, pyplot

__all__ = ["plot_survey"]

_COLOURS = {"control": "tab:red", "surveyed": "tab:blue", "unreliable": "tab:orange"}


def plot_survey(path: str | os.PathLike, result, title: str = "survey: markers and camera stations"):
    """Markers as their outlines (squares; coded targets as circles of their diameter; controls red,
    unreliable orange, others blue, named by id) and camera stations with their viewing directions: a 3D view
    with equal scales on the three axes, and a top view with equal axes.

    Parameters
    ----------
    path : path-like
        PNG file to write.
    result : SurveyResult
    title : str

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator

    from indoorpose.markers.families import is_coded
    from indoorpose.survey.graph import square_corners

    a = np.linspace(0.0, 2 * np.pi, 25)
    unit_circle = np.column_stack([np.cos(a), np.sin(a), np.zeros_like(a)]) / 2

    fig = pyplot().figure(figsize=(13, 6.5), dpi=110, layout="constrained")
    fig.get_layout_engine().set(wspace=0.12)  # room between the 3D view's z label and the plan's y label
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    top = fig.add_subplot(1, 2, 2)
    counts = dict.fromkeys(_COLOURS, 0)
    for m in result.markers:
        if is_coded(m.key[0]):
            C = (m.size * unit_circle) @ m.R.T + m.center
        else:
            C = square_corners(m.size) @ m.R.T + m.center
            C = np.vstack([C, C[:1]])
        kind = "control" if m.control else ("surveyed" if m.reliable else "unreliable")
        counts[kind] += 1
        col = _COLOURS[kind]
        ax.plot(C[:, 0], C[:, 1], C[:, 2], color=col, lw=1.2)
        ax.text(*m.center, str(m.key[1]), fontsize=6, color=col)
        top.plot(C[:, 0], C[:, 1], color=col, lw=2)
        top.annotate(str(m.key[1]), m.center[:2], xytext=(3, 3), textcoords="offset points", fontsize=6, color=col)
    S = np.array([-R.T @ t for R, t in result.camera_poses.values()]).reshape(-1, 3)
    D = np.array([R[2] for R, _ in result.camera_poses.values()]).reshape(-1, 3)
    if len(S):
        ax.scatter(S[:, 0], S[:, 1], S[:, 2], s=8, color="k")
        top.scatter(S[:, 0], S[:, 1], s=8, color="k")
        for s, d in zip(S, D):
            ax.plot(*np.column_stack([s, s + 0.3 * d]), color="0.5", lw=0.6)
            top.plot([s[0], s[0] + 0.3 * d[0]], [s[1], s[1] + 0.3 * d[1]], color="0.5", lw=0.6)
    pts = np.vstack([S] + [m.center[None] for m in result.markers])
    lo, hi = pts.min(axis=0) - 0.2, pts.max(axis=0) + 0.2
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(hi - lo))  # one metre is as long on every axis
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.zaxis.set_major_locator(MaxNLocator(3))  # the height is short at equal scale: few ticks stay legible
    ax.set_title("3D view (equal scales)", fontsize=9)
    top.set_xlabel("x [m]")
    top.set_ylabel("y [m]")
    top.set_aspect("equal", adjustable="datalim")
    top.grid(alpha=0.3)
    top.set_title("top view", fontsize=9)
    handles = [Line2D([], [], color=_COLOURS[k], lw=2, label=f"{k} markers ({counts[k]})") for k in _COLOURS]
    handles += [Line2D([], [], ls="", marker="o", ms=3, color="k", label=f"camera stations ({len(S)})"),
                Line2D([], [], color="0.5", lw=0.8, label="viewing direction (0.3 m)")]
    fig.legend(handles=handles, loc="outside right upper", fontsize=8,
               title="unreliable: under 2 images\nor sigma over 2 cm", title_fontsize=7)
    fig.suptitle(title, fontsize=10)
    return finish(fig, path)
