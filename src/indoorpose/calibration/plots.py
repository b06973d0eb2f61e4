"""Calibration figures (matplotlib, Agg backend, PNG)."""

from __future__ import annotations

import os

from indoorpose.calibration.calibrate import ConvergenceResult

__all__ = ["plot_convergence"]


def plot_convergence(path: str | os.PathLike, conv: ConvergenceResult, title: str = "Intrinsics vs images used",
                     reference: dict[str, float] | None = None) -> None:
    """fx, fy, cx, cy (with one-sigma bands) against the number of images (seed 002 Fig. 10-12).

    Parameters
    ----------
    path : path-like
        PNG file to write.
    conv : ConvergenceResult
    title : str
    reference : dict, optional
        Values drawn as dashed lines (e.g. ``{"fx": 1256, "fy": 1252}``, the seed's, or the truth).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(7, 6), dpi=110, sharex=True)
    n = conv.counts
    for ax, keys in zip(axes, (("fx", "fy"), ("cx", "cy"))):
        for j, (k, col) in enumerate(zip(keys, ("tab:blue", "tab:red"))):
            v = getattr(conv, k)
            s = conv.std[:, ("fx", "fy", "cx", "cy").index(k)]
            ax.plot(n, v, "-o", ms=3, color=col, label=k)
            ax.fill_between(n, v - s, v + s, color=col, alpha=0.2, lw=0)
            if reference and k in reference:
                ax.axhline(reference[k], color=col, ls="--", lw=1)
        ax.set_ylabel("pixels")
        ax.grid(alpha=0.3)
        ax.legend(loc="best")
    if conv.stable_from is not None:
        for ax in axes:
            ax.axvline(conv.stable_from, color="0.4", ls=":", lw=1)
        axes[0].set_title(f"{title}\nfx, fy within {100 * conv.tolerance:g} % of the final value from "
                          f"{conv.stable_from} images on")
    else:
        axes[0].set_title(f"{title}\nfx, fy not yet within {100 * conv.tolerance:g} % of the final value")
    axes[1].set_xlabel("images used")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
