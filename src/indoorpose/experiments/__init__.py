"""Reproductions of the seeds' tables: ``indoorpose experiment NAME``."""

from indoorpose.experiments._base import Experiment, ExperimentResult
from indoorpose.experiments.coded_experiments import CODED_EXP1, CODED_EXP2, CODED_TRACK
from indoorpose.experiments.corner_room import CORNER_ROOM
from indoorpose.experiments.resection_outliers import RESECTION_OUTLIERS

EXPERIMENTS: dict[str, Experiment] = {
    e.name: e for e in (RESECTION_OUTLIERS, CORNER_ROOM, CODED_EXP1, CODED_EXP2, CODED_TRACK)
}

__all__ = ["EXPERIMENTS", "Experiment", "ExperimentResult"]
