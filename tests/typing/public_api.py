"""Uses of the public API, type-checked by mypy (``tests/test_structure.py``); never run.

A signature change that breaks these uses (a renamed keyword, a result that loses a field, a wrong return type)
fails the type check.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from indoorpose import (
    Camera,
    Detection,
    DetectorConfig,
    Localizer,
    LocateConfig,
    LocateResult,
    MarkerDetector,
    RangingFix,
    Resection,
    ResectionConfig,
    RigidFit,
    SiteMap,
    __version__,
    classical_mds,
    detect_markers,
    mds_locate,
    resect,
    rigid_ls,
    srls,
)
from indoorpose.evaluation.evaluate import Evaluation, EvaluationConfig, evaluate_poses
from indoorpose.filters.omniview import LockCheckConfig, MCLConfig, OmniviewMCL, ProposalConfig, run_tour
from indoorpose.localization.rig import RigLocateConfig, RigLocateResult
from indoorpose.solvers.result import Result
from indoorpose.trajectories import PoseTrack, read_poses


def uses(site: SiteMap, image: NDArray[np.uint8]) -> None:
    version: str = __version__
    camera: Camera = Camera(1000.0, 1000.0, 640.0, 360.0, (0.0, 0.0, 0.0, 0.0), 1280, 720)
    config = LocateConfig(resection=ResectionConfig(weighting="unit", tukey_c=6.0), observations="center")
    located: LocateResult = Localizer(site, camera, config).locate(image, "frame")
    centre: NDArray[np.float64] = located.camera_center
    std: NDArray[np.float64] = located.position_std_m
    ros_cov: NDArray[np.float64] = located.pose_covariance()
    truth: PoseTrack = read_poses("truth.tum")
    estimate: PoseTrack = read_poses("run.mcap", "run", topic="/indoorpose/pose")
    ev: Evaluation = evaluate_poses(estimate, truth, EvaluationConfig(align="se3", rpe_delta=1.0, rpe_unit="m"))
    rot_rmse: float = ev.stats["rot_rmse_deg"]
    detections: list[Detection] = MarkerDetector(["apriltag_36h11"], DetectorConfig()).detect(image)
    also: list[Detection] = detect_markers(image, ["apriltag_36h11"])
    world = np.zeros((6, 3))
    pixels = np.zeros((6, 2))
    r: Resection = resect(world, pixels, camera, config=ResectionConfig(weighting="tukey"))
    r_ok: bool = r.ok
    r_cov: NDArray[np.float64] = r.position_covariance
    base: Result = r
    fix: RangingFix = srls(world, np.ones(6))
    fix_mds: RangingFix = mds_locate(world, np.ones(6))
    embedded: NDArray[np.float64] = classical_mds(np.zeros((4, 4)), 3)
    fit: RigidFit = rigid_ls(world, world, model="rigid")
    rig_config = RigLocateConfig(method="average", observations="corners", resection=ResectionConfig(tukey_c=5.0))
    rig_result: RigLocateResult | None = None
    filter_config = MCLConfig(n_samples=100, lock=LockCheckConfig.off(), proposal=ProposalConfig(start="uniform"))
    mcl_type: type[OmniviewMCL] = OmniviewMCL
    runner = run_tour
    del (version, centre, std, ros_cov, rot_rmse, detections, also, r_ok, r_cov, base, fix, fix_mds, embedded, fit,
         rig_config,
         rig_result, filter_config, mcl_type, runner)
