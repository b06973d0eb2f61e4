"""Reproductions of the seeds' tables: ``indoorpose experiment NAME``.

The catalogue names each experiment, its module and its title without importing it, so that the command
line's help (and ``indoorpose --help``) does not load the simulator, OpenCV and every experiment;
:func:`get_experiment` imports one. ``EXPERIMENTS`` (every experiment, imported) is built on first use.
"""

from __future__ import annotations

from importlib import import_module

from indoorpose.experiments._base import Experiment, ExperimentResult

__all__ = ["CATALOGUE", "EXPERIMENTS", "Experiment", "ExperimentResult", "get_experiment"]

# name -> (module in this package, the Experiment object in it, its title)
CATALOGUE: dict[str, tuple[str, str, str]] = {
    "resection-outliers": ("resection_outliers", "RESECTION_OUTLIERS",
        "unit vs Tukey vs OpenCV under gross errors (seed 000 2.2)"),
    "corner-room": ("corner_room", "CORNER_ROOM",
        "seed 002 Table 3 (corner room, ten positions): our resection and the seed's LS, in simulation"),
    "coded-exp1": ("coded_experiments", "CODED_EXP1",
        "seed 000 Table 2 (22 coded targets, 4 positions) in simulation"),
    "coded-exp2": ("coded_experiments", "CODED_EXP2",
        "seed 000 Table 3 (U-shaped wall, 12 stations) in simulation"),
    "coded-track": ("coded_experiments", "CODED_TRACK",
        "seed 000 experiment 3 (51-image straight track, CDF) in simulation"),
    "coded-weights": ("coded_studies", "CODED_WEIGHTS",
        "seed 000 Figs. 10/11 (residuals and Tukey weights of group 1), the seed's and ours"),
    "coded-blunders": ("coded_studies", "CODED_BLUNDERS",
        "when Tukey beats unit weight: each kind of error of seed 000's setting, paired"),
    "corner-room-ranging": ("ranging_experiments", "CORNER_ROOM_RANGING",
        "seed 002 Table 4 (corner room, 6 tags: MDS, MDS+SMACOF, SRLS, LS) in simulation"),
    "bc129": ("ranging_experiments", "BC129_RIG",
        "seed 002 Tables 6-9 (three-camera rig in BC129: LS, MDS, SRLS, joint) in simulation"),
    "omniview-sigma": ("omniview_experiments", "OMNIVIEW_SIGMA",
        "seed 003 Table I (observation-model sigma, SOC vs COC; ours and the seed's filter) in a simulated store"),
    "omniview-occlusion": ("omniview_experiments", "OMNIVIEW_OCCLUSION",
        "seed 003 Fig. 6 (occlusion 0-80 %, SOC vs COC; ours and the seed's filter) in a simulated store"),
    "omniview-kidnap": ("omniview_experiments", "OMNIVIEW_KIDNAP",
        "kidnapping recovery with and without grounded samples (seed 003 III-C)"),
    "omniview-tours": ("omniview_tours", "OMNIVIEW_TOURS",
        "seed 003 Table II and Fig. 5 (tours UT1, UT2, UT4, the reference point), ours and the seed's filter"),
    "omniview-samples": ("omniview_samples", "OMNIVIEW_SAMPLES",
        "seed 003 III-C: error and time per step against 4000-10000 regular, 200-500 grounded samples"),
    "omniview-ablation": ("omniview_ablation", "OMNIVIEW_ABLATION",
        "seed 003's filter and each of our additions off on its own, on the same tours"),
    "omniview-illumination": ("illumination_experiment", "OMNIVIEW_ILLUMINATION",
        "seed 003 III-A: features under illumination steps and ramps, PID on the reference ring"),
    "retrieval": ("retrieval_experiments", "RETRIEVAL",
        "seed 004 GIRC vs plain baselines: recall and query time on store views"),
    "retrieval-global": ("retrieval_experiments", "RETRIEVAL_GLOBAL",
        "global localization with and without GIRC pre-retrieval"),
    "lidar-mcl": ("lidar_experiment", "LIDAR_MCL",
        "LIDAR AMCL on a simulated office: tracking, global start, update when still"),
    "lidar-fusion": ("lidar_fusion_experiment", "LIDAR_FUSION",
        "seed 004: LIDAR AMCL on raw wheel odometry vs on the EKF's fused odometry vs the EKF alone, wheel slip"),
    "startup": ("startup_experiment", "STARTUP",
        "start-up after the robot was moved while off: seed scheme vs AMCL vs global"),
    "calibration-convergence": ("calibration_experiment", "CALIBRATION_CONVERGENCE",
        "seed 002 7.1 (intrinsics vs number of calibration images)"),
    "survey-bc129": ("survey_experiment", "SURVEY_BC129",
        "survey BC129 from photos by bundle adjustment (3 control tags)"),
}


def get_experiment(name: str) -> Experiment:
    """The experiment called ``name`` (its module is imported on this call).

    Raises
    ------
    KeyError
        ``name`` is not in :data:`CATALOGUE`.
    """
    module, attribute, _ = CATALOGUE[name]
    return getattr(import_module(f"{__name__}.{module}"), attribute)


def __getattr__(name: str):
    if name == "EXPERIMENTS":
        return {key: get_experiment(key) for key in CATALOGUE}
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
