"""Every figure is readable without its code: labelled axes with units, a legend outside the data that
names every series, equal axes where geometry is drawn (matplotlib's objects are inspected, not pixels).

The figures of the commands and experiments are checked where those run (test_cli, test_survey,
test_fusion, test_evaluate, test_calibration, through the ``figures`` fixture); here the plot functions are
called directly on known inputs, and the check itself is shown to catch a bad figure."""

from __future__ import annotations

import numpy as np
import pytest

from indoorpose.evaluation.plots import MarkerNote, plot_error_cdf, plot_fused_top, plot_residuals, plot_trajectory_top
from indoorpose.experiments._figures import bar_figure, line_figure
from indoorpose.figures import finish, subplots


def test_the_check_catches_an_unreadable_figure(tmp_path, figures):
    fig, ax = subplots()
    ax.plot([0, 1], [0, 1], label="a")
    ax.plot([0, 1], [1, 0], label="b")
    ax.set_xlabel("time")  # no unit, no y label, a legend inside the data, no title
    ax.legend(loc="center")
    finish(fig, tmp_path / "bad.png")
    faults = figures.problems(figures.named("bad.png"))
    assert any("no title" in f for f in faults)
    assert any("'time' has no unit" in f for f in faults)
    assert any("no y label" in f for f in faults)
    assert any("legend over the data" in f for f in faults)
    fig, ax = subplots()
    ax.plot([0, 1], [0, 1], label="a")
    ax.plot([0, 1], [1, 0], label="b")
    ax.set(xlabel="t [s]", ylabel="e [m]", title="no legend")
    finish(fig, tmp_path / "nolegend.png")
    assert any("no legend" in f for f in figures.problems(figures.named("nolegend.png")))


def test_a_twin_axis_legend_goes_beyond_the_right_axis_ticks(tmp_path, figures):
    from indoorpose.figures import legend_outside

    for name, place in (("old.png", lambda ax2, h, lab: ax2.legend(h, lab, loc="upper left", bbox_to_anchor=(1.02, 1))),
                        ("new.png", lambda ax2, h, lab: legend_outside(ax2, h, lab))):
        fig, ax = subplots(figsize=(6, 3))
        ax.bar([0, 1, 2], [1.0, 2.0, 1.5], label="|v| / m0")
        ax2 = ax.twinx()
        ax2.plot([0, 1, 2], [0.9, 0.2, 1.0], "o", label="weight")
        ax.set(xlabel="observation [index]", ylabel="|v| / m0 [1]", title="twin")
        ax2.set_ylabel("weight P [1]")
        h1, l1 = ax.get_legend_handles_labels()
        h2, l2 = ax2.get_legend_handles_labels()
        place(ax2, h1 + h2, l1 + l2)
        finish(fig, tmp_path / name)
    assert any("legend over the y axis's ticks" in f for f in figures.problems(figures.named("old.png")))
    assert figures.problems(figures.named("new.png")) == []


def test_trajectory_top_view_names_moved_and_rejected_markers(tmp_path, figures):
    t = np.linspace(0, 2 * np.pi, 50)
    truth = np.column_stack([3 + np.cos(t), 2 + np.sin(t), np.full_like(t, 1.5)])
    est = truth + np.random.default_rng(1).normal(0, 0.02, truth.shape)
    est[5] = np.nan  # a failed frame
    notes = [MarkerNote("tag 7", (0.0, 2.0), "moved 0.12 m", "moved", (0.0, 2.12)),
             MarkerNote("tag 9", (6.0, 1.0), "rejected in 3 frames", "rejected")]
    fig = plot_trajectory_top(tmp_path / "top.png", truth, {"tukey": est}, np.array([[0, 2], [6, 1], [3, 4]]),
                              (6.0, 4.0), notes=notes)
    figures.check()
    ax = fig.axes[0]
    assert ax.get_aspect() == 1.0
    legend = [x.get_text() for x in ax.get_legend().get_texts()]
    assert "tukey (49 of 50 frames)" in legend and "start" in legend
    assert "moved: tag 7" in legend and "rejected: tag 9" in legend
    assert {"tag 7\nmoved 0.12 m", "tag 9\nrejected in 3 frames"} <= {x.get_text() for x in ax.texts}


def test_a_marker_note_keeps_off_the_stations_and_inside_the_axes(tmp_path, figures):
    """The note of a marker on the left wall, with a station just right of it: the note goes where it covers
    neither the station nor its label, and is not cut by the axes."""
    t = np.linspace(0, 1, 30)
    truth = np.column_stack([0.6 + 3 * t, 2 + 0 * t, np.full_like(t, 1.5)])
    stations = np.array([[0.7, 2.0, 1.5], [0.7, 2.3, 1.5], [3.5, 2.0, 1.5]])
    notes = [MarkerNote("tag 120", (0.0, 2.1), "moved 0.12 m; rejected in 14 frames", "moved", (0.0, 2.22))]
    fig = plot_trajectory_top(tmp_path / "top.png", truth, {"tukey": truth}, np.array([[0, 2.1], [4, 1]]),
                              (4.0, 4.0), stations, notes=notes)
    figures.check()
    ax = fig.axes[0]
    fig.canvas.draw()
    note = next(x for x in ax.texts if x.get_text().startswith("tag 120"))
    box = note.get_window_extent()
    for p in ax.transData.transform(stations[:, :2]):
        assert not box.contains(*p)
    axes_box = ax.get_window_extent()
    assert axes_box.x0 <= box.x0 and box.x1 <= axes_box.x1 and axes_box.y0 <= box.y0 and box.y1 <= axes_box.y1


def test_residual_plot_names_points_and_marks_weight_zero(tmp_path, figures):
    rng = np.random.default_rng(2)
    labels = [f"{i}:{c}" for i in (3, 8, 120) for c in ("TL", "TR", "BR", "BL")]
    res = rng.normal(0, 0.3, (12, 2))
    res[8:] = 9.0  # tag 120 moved: large residuals, weight 0
    w = np.r_[np.ones(8), np.zeros(4)]
    fig = plot_residuals(tmp_path / "r.png", {"unit": {"residuals_px": res, "weights": np.ones(12), "sigma0_px": 2.0,
                                                       "labels": labels},
                                              "tukey": {"residuals_px": res, "weights": w, "sigma0_px": 0.3,
                                                        "labels": labels}})
    figures.check()
    main_axes = [ax for ax in fig.axes if ax.get_xlabel()]  # not the twin weight axes
    assert len(main_axes) == 2
    for ax in main_axes:
        assert [x.get_text() for x in ax.get_xticklabels()] == labels
        assert ax.get_xlabel().startswith("image point (marker id : corner")
    assert "weight 0: 4 points" in main_axes[1].get_title()
    assert {x.get_text() for x in fig.legends[0].get_texts()} == {"|v_x| / m0", "|v_y| / m0", "1, 2, 3 m0", "weight"}


def test_error_cdf_counts_failed_frames(tmp_path, figures):
    fig = plot_error_cdf(tmp_path / "c.png", {"a": [0.01, 0.02, np.nan], "b": [0.03, 0.01, 0.02]})
    figures.check()
    assert [x.get_text() for x in fig.axes[0].get_legend().get_texts()] == ["a (1 failed)", "b"]


def test_fused_top_view_has_start_end_and_ellipses(tmp_path, figures):
    t = np.linspace(0, 1, 30)
    X = np.column_stack([5 * t, 2 * t])
    P = np.tile(np.diag([0.04, 0.01]), (30, 1, 1))
    fig = plot_fused_top(tmp_path / "f.png", X, P, X[::3] + 0.05, {"A": (0, 0, 2), "B": (5, 0, 2)}, n_ellipses=4)
    figures.check()
    ax = fig.axes[0]
    from matplotlib.patches import Ellipse

    ell = [p for p in ax.patches if isinstance(p, Ellipse)]
    assert len(ell) == 4 and all(e.width == pytest.approx(0.8) and e.height == pytest.approx(0.4) for e in ell)
    assert {"start", "end", "2-sigma position",
            "UWB anchors (2)"} <= {x.get_text() for x in ax.get_legend().get_texts()}


def test_experiment_figures_keep_coinciding_series_visible(tmp_path, figures):
    line_figure(tmp_path / "l.png", [0, 10, 20], {"unit": [1, 2, 3], "tukey": [1, 2, 3], "opencv": [1, 2, 3],
                                                  "ransac": [2, 3, 4], "ransac+lm": [2, 3, 4]},
                "outliers [%]", "error [cm]", "equal series", seed={"seed unit": [1, 2, 2]})
    bar_figure(tmp_path / "b.png", ["1", "2"], {"ls": [1, 2]}, "RMSE [cm]", "bars", seed={"seed ls": [2, 3]},
               xlabel="station")
    figures.check()
    lines = [ln for ln in figures.named("l.png").axes[0].get_lines()][:5]
    # equal values, and still distinguishable lines: different markers and dash patterns, two by two as well
    patterns = [str(ln._dash_pattern) for ln in lines]  # (offset, on-off sequence) as drawn
    assert len({ln.get_marker() for ln in lines}) == 5 and len(set(patterns)) == 5
    # dashed with hollow squares is the seed's printed values' style, and only theirs
    seed_line = figures.named("l.png").axes[0].get_lines()[5]
    assert seed_line.get_marker() == "s" and str(seed_line._dash_pattern) not in patterns
    assert all(ln.get_marker() != "s" for ln in lines)
    # a series on another's values says so in the legend
    assert [ln.get_label() for ln in lines] == ["unit", "tukey (on unit)", "opencv (on unit)", "ransac",
                                                "ransac+lm (on ransac)"]
    assert figures.named("b.png").axes[0].get_xlabel() == "station"


def test_a_bar_figure_says_where_a_value_is_missing(tmp_path, figures):
    bar_figure(tmp_path / "m.png", ["0", "200"], {"median steps": [None, 12]}, "recovery [filter steps]", "recovery",
               horizontal=True, xlabel="grounded samples", missing="not recovered", values=True)
    figures.check()
    texts = [t.get_text() for t in figures.named("m.png").axes[0].texts]
    assert sorted(texts) == ["", "12", "not recovered"]  # the value at the bar's end, none for the missing one
