"""What every figure of the package shares (matplotlib, Agg backend, written atomically).

The conventions: every axis labelled, with its unit in brackets (``x [m]``); the legend outside the
axes, right of the data, so that it never covers a point; equal axes where geometry is drawn; a title
that says what is shown. Plot functions create their figure with :func:`subplots` (constrained layout, so
an outside legend gets its room), place legends with :func:`legend_outside` and write with
:func:`finish`, which returns the closed figure: its axes, labels and legend entries stay readable for
a caller or a test after the file is written.

Nothing here is drawn by hand that matplotlib does; the module only fixes the choices.
"""

from __future__ import annotations

import os

from indoorpose._io import save_figure

__all__ = ["pyplot", "subplots", "legend_outside", "finish", "SERIES_STYLES", "series_colour"]

#: (marker, line style) per series, in order: distinct shapes as well as colours, so that series that
#: coincide stay visible (a line drawn over another still shows its markers).
SERIES_STYLES = (("o", "-"), ("s", "--"), ("^", "-."), ("D", ":"), ("v", "-"), ("P", "--"), ("X", "-."))


#: the default colour cycle (matplotlib's tab10), written out so that a colour never depends on what else an axes drew
_CYCLE = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:gray",
          "tab:olive", "tab:cyan")


def series_colour(name: str, k: int) -> str:
    """The colour of series ``name``, the ``k``-th of its figure, the same in every figure of a run: a weighting
    named in it keeps its colour everywhere (Tukey blue, unit weight orange, as the demo's and evaluate's figures
    draw them), any other series the ``k``-th colour of the cycle."""
    low = name.lower()
    if "unit" in low:
        return "tab:orange"
    if "tukey" in low:
        return "tab:blue"
    return _CYCLE[k % len(_CYCLE)]


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend (no display needed); the backend is chosen on first use."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def subplots(nrows: int = 1, ncols: int = 1, figsize: tuple[float, float] = (7.5, 4.5), **kw):
    """``plt.subplots`` with constrained layout at 110 dpi.

    Returns
    -------
    fig : matplotlib.figure.Figure
    axes : Axes or ndarray of Axes
        As ``plt.subplots`` returns them (``squeeze`` may be passed).
    """
    kw.setdefault("dpi", 110)
    return pyplot().subplots(nrows, ncols, figsize=figsize, layout="constrained", **kw)


def legend_outside(ax, handles=None, labels=None, title: str | None = None, ncol: int = 1, fontsize: float = 8):
    """A legend to the right of ``ax``, outside its data area.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    handles, labels : list, optional
        As for ``Axes.legend`` (default: the labelled artists of ``ax``).
    title : str, optional
    ncol : int
    fontsize : float

    Returns
    -------
    matplotlib.legend.Legend
    """
    args = () if handles is None else ((handles,) if labels is None else (handles, labels))
    # an axis on the right (a twin's) has its ticks and label there: the legend goes beyond them
    x = 1.02
    if ax.yaxis.get_label_position() == "right" and ax.yaxis.get_visible():
        right = ax.yaxis.get_tightbbox()  # (the figure's own renderer, whatever its canvas)
        box = ax.get_window_extent()
        if right is not None and box.width > 0:
            x = (right.x1 - box.x0) / box.width + 0.02
    return ax.legend(*args, loc="upper left", bbox_to_anchor=(x, 1.0), borderaxespad=0.0, title=title,
                     ncol=ncol, fontsize=fontsize, title_fontsize=fontsize)


def finish(fig, path: str | os.PathLike, **savefig_kw):
    """Write ``fig`` to ``path`` (format from the suffix, atomically) and close it.

    Returns
    -------
    matplotlib.figure.Figure
        The closed figure, labelled with ``path`` (its artists can still be inspected).
    """
    fig.set_label(os.fspath(path))  # names the figure for whoever inspects it later
    save_figure(fig, path, **savefig_kw)
    pyplot().close(fig)
    return fig
