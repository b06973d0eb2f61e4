"""Experiment records."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

__all__ = ["Experiment", "ExperimentResult"]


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
    """

    text: str
    rows: list[dict] = field(default_factory=list)
    summary: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Experiment:
    """A named, seeded, deterministic experiment."""

    name: str
    title: str
    function: Callable[..., ExperimentResult]

    def run(self, seed: int = 0, quick: bool = False, out_dir: str | None = None) -> ExperimentResult:
        """Run with a seed; ``quick`` keeps it under a minute; figures go to ``out_dir`` if given."""
        import inspect

        if out_dir is not None and "out_dir" in inspect.signature(self.function).parameters:
            return self.function(seed=seed, quick=quick, out_dir=out_dir)
        return self.function(seed=seed, quick=quick)
