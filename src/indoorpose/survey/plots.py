"""Survey figure: markers and camera stations in 3D (matplotlib, PNG)."""

from __future__ import annotations

import os

import numpy as np
from indoorpose._io import save_figure

__all__ = ["plot_survey"]


def plot_survey(path: str | os.PathLike, result, title: str = "survey: markers and camera stations") -> None:
    """Markers as their outlines (squares; coded targets as circles of their diameter; controls red,
    unreliable orange, others blue, with ids) and camera stations with their viewing directions.

    Parameters
    ----------
    path : path-like
        PNG file to write.
    result : SurveyResult
    title : str
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from indoorpose.markers.families import is_coded
    from indoorpose.survey.graph import square_corners

    a = np.linspace(0.0, 2 * np.pi, 25)
    unit_circle = np.column_stack([np.cos(a), np.sin(a), np.zeros_like(a)]) / 2

    fig = plt.figure(figsize=(8, 7), dpi=110)
    ax = fig.add_subplot(projection="3d")
    for m in result.markers:
        if is_coded(m.key[0]):
            C = (m.size * unit_circle) @ m.R.T + m.center
        else:
            C = square_corners(m.size) @ m.R.T + m.center
            C = np.vstack([C, C[:1]])
        col = "tab:red" if m.control else ("tab:blue" if m.reliable else "tab:orange")
        ax.plot(C[:, 0], C[:, 1], C[:, 2], color=col, lw=1.2)
        ax.text(*m.center, str(m.key[1]), fontsize=6, color=col)
    S = np.array([-R.T @ t for R, t in result.camera_poses.values()])
    D = np.array([R[2] for R, _ in result.camera_poses.values()])
    if len(S):
        ax.scatter(S[:, 0], S[:, 1], S[:, 2], s=8, color="k", label=f"{len(S)} camera stations")
        for s, d in zip(S, D):
            ax.plot(*np.column_stack([s, s + 0.3 * d]), color="0.5", lw=0.6)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    pts = np.vstack([S] + [m.center[None] for m in result.markers]) if len(S) else np.array([m.center for m in result.markers])
    span = np.ptp(pts, axis=0).max() / 2 or 1.0
    mid = pts.mean(axis=0)
    ax.set_xlim(mid[0] - span, mid[0] + span)
    ax.set_ylim(mid[1] - span, mid[1] + span)
    ax.set_zlim(mid[2] - span, mid[2] + span)
    ax.set_title(f"{title}\nred: controls, blue: surveyed, orange: unreliable (under 2 images or sigma over 2 cm)", fontsize=9)
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
