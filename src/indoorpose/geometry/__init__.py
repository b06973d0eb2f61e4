"""Rotations and pose conventions (photogrammetric phi-omega-kappa and OpenCV)."""

from indoorpose.geometry._rotations import (
    R_CV_FROM_PHOTO,
    angles_from_matrix_pok,
    matrix_and_derivatives_pok,
    matrix_derivatives_pok,
    matrix_from_angles_pok,
    matrix_from_quaternion,
    opencv_from_photogrammetric,
    photogrammetric_from_opencv,
    pose_covariance_ros_from_pok,
    pose_from_rvec_tvec,
    quaternion_from_matrix,
    rotation_exp,
    rvec_tvec_from_pose,
    skew,
    world_rotation_jacobian_pok,
    world_to_body_from_yaw,
)

__all__ = [
    "R_CV_FROM_PHOTO",
    "angles_from_matrix_pok",
    "matrix_and_derivatives_pok",
    "matrix_derivatives_pok",
    "matrix_from_angles_pok",
    "opencv_from_photogrammetric",
    "photogrammetric_from_opencv",
    "rvec_tvec_from_pose",
    "pose_from_rvec_tvec",
    "world_rotation_jacobian_pok",
    "quaternion_from_matrix",
    "matrix_from_quaternion",
    "pose_covariance_ros_from_pok",
    "skew",
    "rotation_exp",
    "world_to_body_from_yaw",
]
