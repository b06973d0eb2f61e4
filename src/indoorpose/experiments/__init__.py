"""Reproductions of the seeds' tables: ``indoorpose experiment NAME``."""

from indoorpose.experiments._base import Experiment, ExperimentResult
from indoorpose.experiments.calibration_experiment import CALIBRATION_CONVERGENCE
from indoorpose.experiments.coded_experiments import CODED_EXP1, CODED_EXP2, CODED_TRACK
from indoorpose.experiments.corner_room import CORNER_ROOM
from indoorpose.experiments.illumination_experiment import OMNIVIEW_ILLUMINATION
from indoorpose.experiments.lidar_experiment import LIDAR_MCL
from indoorpose.experiments.omniview_experiments import (
    OMNIVIEW_KIDNAP,
    OMNIVIEW_OCCLUSION,
    OMNIVIEW_SIGMA,
)
from indoorpose.experiments.ranging_experiments import BC129_RIG, CORNER_ROOM_RANGING
from indoorpose.experiments.resection_outliers import RESECTION_OUTLIERS
from indoorpose.experiments.retrieval_experiments import RETRIEVAL, RETRIEVAL_GLOBAL
from indoorpose.experiments.startup_experiment import STARTUP
from indoorpose.experiments.survey_experiment import SURVEY_BC129

EXPERIMENTS: dict[str, Experiment] = {
    e.name: e for e in (
        RESECTION_OUTLIERS, CORNER_ROOM, CODED_EXP1, CODED_EXP2, CODED_TRACK, CORNER_ROOM_RANGING, BC129_RIG,
        OMNIVIEW_SIGMA, OMNIVIEW_OCCLUSION, OMNIVIEW_KIDNAP, OMNIVIEW_ILLUMINATION, RETRIEVAL, RETRIEVAL_GLOBAL,
        LIDAR_MCL, STARTUP, CALIBRATION_CONVERGENCE, SURVEY_BC129,
    )
}

__all__ = ["EXPERIMENTS", "Experiment", "ExperimentResult"]
