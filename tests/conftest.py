"""Shared fixtures: the shared data folder (skipped where absent) and rendered scenes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"

#: test files whose tests run in one process, in order (`-n auto --dist loadgroup`): the README's blocks read what
#: the earlier ones wrote; the DDS participants of the ROS 2 tests would find each other's across processes
ONE_PROCESS = ("tests/cli/test_readme.py", "tests/ros2/test_ros2.py")
# tests kept in the process of one of those files: the ROS 2 page's commands run DDS participants on the loopback
# interface, which must not meet the ROS 2 tests' own running at the same time in another process
WITH_ONE_PROCESS = {"tests/test_docs.py::test_a_pages_shell_blocks_run_as_written_and_print_what_it_shows[ros2.md]":
                    "tests/ros2/test_ros2.py"}


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_make_scheduler(config, log):
    """``--dist loadgroup``: every test on its own, except the files of :data:`ONE_PROCESS`, each kept whole (with
    the tests :data:`WITH_ONE_PROCESS` joins to one of them).

    pytest-xdist's own ``xdist_group`` marks do not reach its 3.8 scheduler under pytest 9 (it renames node ids
    that pytest 9 no longer reads), so the grouping is made here, from the test's file.
    """
    if config.getoption("dist") != "loadgroup":
        return None
    from xdist.scheduler import LoadScopeScheduling

    class OneProcessFiles(LoadScopeScheduling):
        def _split_scope(self, nodeid: str) -> str:
            if nodeid in WITH_ONE_PROCESS:
                return WITH_ONE_PROCESS[nodeid]
            path = nodeid.split("::", 1)[0]
            return path if path in ONE_PROCESS else nodeid

    return OneProcessFiles(config, log)


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``../shared/data`` next to the checkout; tests using it skip where it is absent."""
    if not SHARED.is_dir():
        pytest.skip(f"shared data not found at {SHARED} (CI has it; a user's clone does not)")
    return SHARED


@pytest.fixture(scope="session")
def bc129_view():
    """One rendered BC129 view with its truth, the site and the camera."""
    from indoorpose.sim import Renderer, RenderOptions, bc129_site, look_at, seed002_camera

    site = bc129_site()
    cam = seed002_camera()
    S = np.array([2.6, 3.3, 1.67])
    R = look_at(S, [0.0, 3.3, 1.6])
    view = Renderer(site, cam, RenderOptions(noise_std=2.0, blur_sigma=0.5)).render(R, S, np.random.default_rng(3))
    return site, cam, view


# property tests draw the same examples on every run (CI must not find a new edge case at random;
# `--hypothesis-seed` or HYPOTHESIS_PROFILE=explore searches afresh)
from hypothesis import settings as _hypothesis_settings  # noqa: E402

_hypothesis_settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
_hypothesis_settings.register_profile("explore", deadline=None)
_hypothesis_settings.load_profile(__import__("os").environ.get("HYPOTHESIS_PROFILE", "ci"))


class FigureLog:
    """The figures written while a test runs (every ``Figure.savefig``), and what a reader would miss in them."""

    def __init__(self):
        self.figures = []

    def named(self, suffix: str):
        """The figure whose label (the path :func:`indoorpose.figures.finish` gave it) ends with ``suffix``."""
        hits = [f for f in self.figures if str(f.get_label()).endswith(suffix)]
        assert hits, f"no figure {suffix!r} among {[f.get_label() for f in self.figures]}"
        return hits[-1]

    @staticmethod
    def problems(fig) -> list[str]:
        """Readability faults of one figure: unlabelled axes, numeric axes without a unit in brackets,
        labelled artists missing from every legend, a legend over an axes' data area or cut by the edge."""
        import re

        from matplotlib.ticker import LogFormatter, ScalarFormatter

        def numeric(axis) -> bool:  # categories (tick labels set by name) need no unit
            return isinstance(axis.get_major_formatter(), (ScalarFormatter, LogFormatter))

        from matplotlib.backends.backend_agg import FigureCanvasAgg

        name = fig.get_label() or "figure"
        canvas = FigureCanvasAgg(fig)  # a closed figure has lost its canvas: lay it out again, as when saved
        canvas.draw()
        renderer = canvas.get_renderer()
        out = []
        axes = [ax for ax in fig.axes if ax.get_visible() and (ax.has_data() or ax.get_ylabel())]
        titles = [fig._suptitle.get_text() if fig._suptitle else ""] + [ax.get_title() for ax in axes]
        if not any(titles):
            out.append(f"{name}: no title")
        labelled = []
        for i, ax in enumerate(axes):
            names = ("x", "y", "z") if hasattr(ax, "get_zlabel") else ("x", "y")
            for a in names:
                label = getattr(ax, f"get_{a}label")()
                if not label and a in "xy":
                    shared = getattr(ax, f"get_shared_{a}_axes")().get_siblings(ax)
                    label = next((getattr(s, f"get_{a}label")() for s in shared if getattr(s, f"get_{a}label")()), "")
                if not label:
                    out.append(f"{name}: axes {i} has no {a} label")
                elif a != "z" and not re.search(r"\[.+\]", label) and numeric(getattr(ax, f"{a}axis")):
                    out.append(f"{name}: axes {i} {a} label {label!r} has no unit in brackets")
            labelled += ax.get_legend_handles_labels()[1]
        legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None] + list(fig.legends)
        entries = {t.get_text() for leg in legends for t in leg.get_texts()}
        missing = [lab for lab in labelled if lab not in entries]
        if missing:
            out.append(f"{name}: not in any legend: {missing}")
        if len(labelled) >= 2 and not legends:
            out.append(f"{name}: {len(labelled)} labelled series and no legend")
        for leg in legends:
            box = leg.get_window_extent(renderer)
            if box.x0 < -1 or box.y0 < -1 or box.x1 > fig.bbox.x1 + 1 or box.y1 > fig.bbox.y1 + 1:
                out.append(f"{name}: legend cut by the figure's edge")
            for i, ax in enumerate(axes):
                if box.overlaps(ax.get_window_extent(renderer)):
                    out.append(f"{name}: legend over the data of axes {i}")
                for a in (ax.xaxis, ax.yaxis):  # nor over the ticks and labels of an axis (a twin's on the right)
                    ticks = a.get_tightbbox(renderer) if a.get_visible() else None
                    if ticks is not None and ticks.width > 0 and box.overlaps(ticks):
                        out.append(f"{name}: legend over the {a.axis_name} axis's ticks of axes {i}")
        return out

    def check(self) -> None:
        """Fail with every fault of every figure written."""
        assert self.figures, "no figure was written"
        faults = [p for f in self.figures for p in self.problems(f)]
        assert not faults, "\n".join(faults)


@pytest.fixture
def figures(monkeypatch):
    """A :class:`FigureLog` of the figures the test writes (the files are still written)."""
    from matplotlib.figure import Figure

    log = FigureLog()
    save = Figure.savefig

    def recording_savefig(self, *args, **kwargs):
        if self not in log.figures:
            log.figures.append(self)
        return save(self, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", recording_savefig)
    return log


@pytest.fixture(scope="session")
def locate_record():
    """Checks a locate record (``locate --format json``, a rig frame's, a ``track`` JSON line) against the shipped
    JSON Schema, and that it carries every key of ``RECORD_KEYS`` in order (the track/rig keys after or around)."""
    import json
    from importlib.resources import files

    import jsonschema

    from indoorpose.solvers.result import RECORD_KEYS

    schema = json.loads(files("indoorpose").joinpath("data/locate_record.schema.json").read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    validator = jsonschema.Draft202012Validator(schema)

    def check(record: dict) -> dict:
        errors = sorted(validator.iter_errors(record), key=lambda e: list(e.path))
        assert not errors, "; ".join(f"{list(e.path)}: {e.message}" for e in errors[:5])
        keys = [k for k in record if k in RECORD_KEYS]
        assert keys == list(RECORD_KEYS)
        return record

    return check
