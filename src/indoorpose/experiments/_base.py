"""Experiment records."""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterable, Iterator, TypeVar

from indoorpose.execution import ExecutionConfig

if TYPE_CHECKING:
    from indoorpose.execution import Executor

T = TypeVar("T")

__all__ = ["Experiment", "ExperimentResult", "Ticks", "ProgressFn", "executor_for", "parallel_map"]

#: ``progress(done, total)``: called by an experiment after each unit of its work (a repetition, a tour)
ProgressFn = Callable[[int, int], None]


class Ticks:
    """Counts an experiment's units of work and reports ``(done, total)`` to a progress callback.

    Parameters
    ----------
    progress : callable or None
        ``progress(done, total)``; None reports nothing.
    total : int
        Units the whole run does (repetitions times configurations, as the experiment counts them).
    """

    def __init__(self, progress: ProgressFn | None, total: int) -> None:
        self.progress, self.total, self.done = progress, int(total), 0.0

    def __call__(self, n: float = 1) -> None:
        """``n`` more units done."""
        self.done += n
        if self.progress is not None:
            self.progress(int(min(self.done, self.total)), self.total)

    def over(self, items: Iterable[T], weight: float = 1) -> Iterator[T]:
        """Yield ``items``; each counts as ``weight`` units done when the loop body using it has finished."""
        for x in items:
            yield x
            self(weight)


@dataclass
class ExperimentResult:
    """What an experiment prints and writes.

    Attributes
    ----------
    text : str
        The printed table(s), seed's numbers beside ours.
    rows : list of dict
        Machine-readable rows (``--json``).
    summary : dict
    extra : dict
        More top-level keys of the ``--json`` file (e.g. bc129's ``positions``).
    figures : list of str
        PNG files written (with an output folder).
    """

    text: str
    rows: list[dict] = field(default_factory=list)
    summary: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)
    figures: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class Experiment:
    """A named, seeded, deterministic experiment (its title is the catalogue's, in ``experiments/__init__``)."""

    name: str
    function: Callable[..., ExperimentResult]
    plot: Callable[[ExperimentResult, Path], list[str]] | None = None

    @property
    def title(self) -> str:
        """What it reproduces, as the catalogue (and ``indoorpose experiment --help``) names it."""
        from indoorpose.experiments import CATALOGUE

        return CATALOGUE[self.name][2]

    @property
    def parallel(self) -> bool:
        """Whether the experiment's runs are tasks that can go to workers (``execution``)."""
        import inspect

        return "execution" in inspect.signature(self.function).parameters

    def own_figures(self, folder: Path) -> list[Path]:
        """The PNGs in ``folder`` named after this experiment (``NAME*.png``, dashes as underscores), without those
        of another experiment whose name starts with this one's (``corner-room`` is not ``corner-room-ranging``)."""
        from indoorpose.experiments import CATALOGUE

        stem = self.name.replace("-", "_")
        longer = [n.replace("-", "_") for n in CATALOGUE if n != self.name and n.startswith(self.name + "-")]
        return [p for p in sorted(folder.glob(stem + "*.png")) if not any(p.name.startswith(o) for o in longer)]

    def run(self, seed: int = 0, quick: bool = False, out_dir: str | None = None,
            execution: ExecutionConfig | None = None, progress: ProgressFn | None = None) -> ExperimentResult:
        """Run with a seed; ``quick`` keeps it under a minute; figures go to ``out_dir`` if given.

        The figures are named after the experiment (``omniview-sigma`` -> ``omniview_sigma*.png``).
        ``execution``: where the runs go, for the experiments whose runs are tasks (:attr:`parallel`; an
        ``ExecutionConfig``, or an ``Executor`` that serves every batch of runs; None: this process); the results
        do not depend on it. ``progress(done, total)`` is called after each repetition.
        """
        import inspect

        params = inspect.signature(self.function).parameters
        kwargs: dict[str, object] = {"seed": seed, "quick": quick}
        if out_dir is not None and "out_dir" in params:
            kwargs["out_dir"] = out_dir
        if progress is not None and "progress" in params:
            kwargs["progress"] = progress
        if execution is not None and "execution" in params:
            with executor_for(execution) as ex:  # one cluster for every batch of runs, however many there are
                result = self.function(**kwargs, execution=ex)
        else:
            result = self.function(**kwargs)
        if out_dir is not None:
            folder = Path(out_dir)
            folder.mkdir(parents=True, exist_ok=True)
            if self.plot is not None:
                result.figures += self.plot(result, folder)
            result.figures += [str(p) for p in self.own_figures(folder) if str(p) not in result.figures]
        return result


@contextmanager
def executor_for(execution=None) -> Iterator["Executor"]:
    """An :class:`~indoorpose.execution.Executor` for ``execution``: the executor itself, or one started for a
    config (None: this process) and closed at the end of the ``with`` block; for an experiment that shares a value
    among its tasks (:meth:`~indoorpose.execution.Executor.share`)."""
    from indoorpose.execution import Executor

    if isinstance(execution, Executor):
        yield execution
        return
    ex = Executor(execution or ExecutionConfig("serial"))
    try:
        yield ex
    finally:
        ex.close()


def parallel_map(fn, tasks: list[tuple], execution=None, tick: Ticks | None = None) -> list:
    """``[fn(*t) for t in tasks]`` where ``execution`` says, results in task order; ``tick()`` after each result.
    Each task carries its own seed, so the results do not depend on the workers.

    Parameters
    ----------
    execution : ExecutionConfig or Executor, optional
        A config starts (and closes) its own cluster for these tasks; an :class:`~indoorpose.execution.Executor`
        is used as it is, so that one cluster and one summary serve every batch of an experiment. None: this
        process.

    Raises
    ------
    RuntimeError
        A task raised (an experiment's task failing is a bug): the first failure, named.
    """
    tick = tick or Ticks(None, len(tasks))
    names = [f"{getattr(fn, '__name__', 'task')} #{k}" for k in range(len(tasks))]
    with executor_for(execution) as ex:
        before = len(ex.summary.failed)
        saved = ex.progress
        ex.progress = lambda done, total: tick(1)
        try:
            out = ex.map(fn, tasks, names)
        finally:
            ex.progress = saved
        failed = ex.summary.failed[before:]
    if failed:
        f = failed[0]
        raise RuntimeError(f"{f.name} failed ({len(failed)} of {len(tasks)} tasks): {f.error}\n{f.detail}")
    return out
