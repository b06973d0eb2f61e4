"""Trajectories: one type (:class:`PoseTrack`, body-to-world poses over time) and one module per file format
with its reader and writer, read as evo reads them.

Formats (told apart by suffix and content, :func:`sniff_format`):

- **TUM** (``t x y z qx qy qz qw``, space separated, ``#`` comments): the TUM RGB-D benchmark's and evo's.
  Stamps are kept in file order, repeated or going back in time as they are (the benchmark's own ground
  truth has both); :class:`PoseTrack.notes` says how many, and the association handles them as evo's does.
- **EuRoC** CSV (``#timestamp [ns], p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [],
  q_RS_z [], ...``): nanoseconds, quaternion w first; the columns after the eighth (velocities, biases) are
  ignored, as evo ignores them.
- **KITTI** poses (12 numbers a row: the 3 x 4 matrix ``[R | t]``, row by row, camera to world): stamps from a
  separate file with one number a row (KITTI's ``times.txt``), else the row numbers 0, 1, 2, ... (two KITTI
  files are then paired row by row, as evo's ``kitti`` command pairs them).
- **CSV** with a header (ours, ``indoorpose track --out x.csv``): a time column (``t``, ``timestamp``, ``time``,
  ``stamp``, ``t_s``), ``x y z`` / ``x_m y_m z_m`` / ``tx ty tz``, and optionally ``qx qy qz qw``; empty
  positions are frames that failed.
- **JSON lines** (ours): ``t``, ``camera_center`` (null when the frame failed), ``quaternion_xyzw``.
- **ROS bags** (:mod:`indoorpose.trajectories.bags`).

Quaternions are x y z w, the body's (camera's) orientation in the world: a TUM row is the camera-to-world pose.
"""

from indoorpose.trajectories.euroc import EUROC_HEADER, write_euroc
from indoorpose.trajectories.files import BAG_SUFFIXES, POSE_FORMATS, read_poses, sniff_format
from indoorpose.trajectories.pose_track import PoseTrack, stamp_notes
from indoorpose.trajectories.tum import TUM_HEADER, read_tum, tum_line, write_planar_tum, write_tum

__all__ = ["PoseTrack", "read_poses", "sniff_format", "stamp_notes", "POSE_FORMATS", "BAG_SUFFIXES", "read_tum",
           "write_tum", "write_planar_tum", "tum_line", "TUM_HEADER", "write_euroc", "EUROC_HEADER"]
