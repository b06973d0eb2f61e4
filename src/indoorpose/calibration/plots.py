"""Calibration figures (matplotlib through :mod:`indoorpose.figures`, PNG)."""

from __future__ import annotations

import os

from indoorpose.calibration.calibrate import ConvergenceResult
from indoorpose.figures import finish, subplots

__all__ = ["plot_convergence"]

_NAMES = {"fx": "focal length fx", "fy": "focal length fy", "cx": "principal point cx", "cy": "principal point cy"}


def plot_convergence(path: str | os.PathLike, conv: ConvergenceResult, title: str = "Intrinsics vs images used",
                     reference: dict[str, float] | None = None, reference_label: str = "reference"):
    """fx, fy, cx, cy against the number of images, each on its own axis, with its one-sigma band
    (seed 002 Fig. 10-12).

    Parameters
    ----------
    path : path-like
        PNG file to write.
    conv : ConvergenceResult
    title : str
    reference : dict, optional
        Values drawn as dashed lines (e.g. ``{"fx": 1256, "fy": 1252}``, the seed's, or the truth), pixels.
    reference_label : str
        What the dashed lines are, for the legend (e.g. ``"truth"``).

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = subplots(2, 2, figsize=(10, 6.2), sharex=True)
    n = conv.counts
    for j, (ax, k) in enumerate(zip(axes.ravel(), ("fx", "fy", "cx", "cy"))):
        v = getattr(conv, k)
        s = conv.std[:, j]
        ax.plot(n, v, "-o", ms=3, color="tab:blue", label="estimate")
        # the band: estimate +- one standard deviation of the calibration's covariance (OpenCV's
        # stdDeviationsIntrinsics)
        ax.fill_between(n, v - s, v + s, color="tab:blue", alpha=0.2, lw=0, label="± 1 sigma (calibration covariance)")
        if reference and k in reference:
            ax.axhline(reference[k], color="tab:red", ls="--", lw=1, label=reference_label)
        if conv.stable_from is not None:
            ax.axvline(conv.stable_from, color="0.4", ls=":", lw=1,
                       label=f"fx, fy within {100 * conv.tolerance:g} % of the final value")
        ax.set_ylabel(f"{_NAMES[k]} [px]")
        ax.set_title(k, fontsize=9)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("images used [count]")
    if conv.stable_from is not None:
        fig.suptitle(f"{title}\nfx, fy within {100 * conv.tolerance:g} % of the final value from "
                     f"{conv.stable_from} images on", fontsize=10)
    else:
        fig.suptitle(f"{title}\nfx, fy not yet within {100 * conv.tolerance:g} % of the final value", fontsize=10)
    fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="outside lower center", ncol=4, fontsize=8)
    return finish(fig, path)
