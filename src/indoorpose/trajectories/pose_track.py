"""The one trajectory type: time-stamped body-to-world poses of one file or topic (:class:`PoseTrack`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from indoorpose._io import FileFormatError

__all__ = ["PoseTrack", "stamp_notes", "poses_to_write"]


@dataclass(frozen=True)
class PoseTrack:
    """Time-stamped poses of one file or topic, in the file's order.

    Attributes
    ----------
    name : str
    stamps : ndarray, shape (N,)
        Seconds, in file order (not necessarily increasing: see ``notes``).
    positions : ndarray, shape (N, 3)
        Metres; NaN rows are frames without a pose (failed).
    quaternions_xyzw : ndarray, shape (N, 4), or None
        The body's orientation in the world (body to world), x y z w; None when the file has none (a CSV
        without ``qx qy qz qw``); NaN rows where a frame has a position but no orientation.
    source : str
        The file (and topic) it came from.
    notes : tuple of str
        What the reader did that a user should know (repeated stamps, stamps from row numbers).
    """

    name: str
    stamps: NDArray[np.float64]
    positions: NDArray[np.float64]
    quaternions_xyzw: NDArray[np.float64] | None = None
    source: str = ""
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        n = len(self.stamps)
        if self.positions.shape != (n, 3):
            raise ValueError(f"{self.name}: {n} stamps but positions of shape {self.positions.shape}")
        if self.quaternions_xyzw is not None and self.quaternions_xyzw.shape != (n, 4):
            raise ValueError(f"{self.name}: {n} stamps but quaternions of shape {self.quaternions_xyzw.shape}")

    @property
    def n_failed(self) -> int:
        """Frames without a pose."""
        return int(np.count_nonzero(~self.has_pose))

    @property
    def has_pose(self) -> NDArray[np.bool_]:
        """(N,) frames with a finite position."""
        return np.all(np.isfinite(self.positions), axis=1)

    @property
    def has_orientation(self) -> bool:
        """Whether every frame with a position also has an orientation."""
        q = self.quaternions_xyzw
        return q is not None and bool(np.all(np.isfinite(q[self.has_pose])))

    def rotations(self) -> NDArray[np.float64]:
        """(N, 3, 3) body-to-world rotation matrices (NaN where there is no orientation).

        Raises
        ------
        ValueError
            The track has no orientations.
        """
        if self.quaternions_xyzw is None:
            raise ValueError(f"{self.name}: no orientations in {self.source or 'the track'}")
        q = self.quaternions_xyzw
        out = np.full((len(q), 3, 3), np.nan)
        ok = np.all(np.isfinite(q), axis=1)
        if np.any(ok):
            from scipy.spatial.transform import Rotation

            out[ok] = Rotation.from_quat(q[ok]).as_matrix()
        return out

    def R_world_to_cam(self) -> NDArray[np.float64]:
        """(N, 3, 3) world-to-body rotations (OpenCV's ``X_cam = R (X_world - C)``), the inverse of
        :meth:`rotations`."""
        return np.transpose(self.rotations(), (0, 2, 1))

    def select(self, index: NDArray[np.int64]) -> "PoseTrack":
        """The poses at ``index`` (in that order)."""
        q = None if self.quaternions_xyzw is None else self.quaternions_xyzw[index]
        return PoseTrack(self.name, self.stamps[index], self.positions[index], q, self.source, self.notes)


def poses_to_write(path, timestamps: ArrayLike, positions: ArrayLike,
                   R_world_to_cam: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The writers' inputs as arrays ``(t (N,), p (N, 3), R_world_to_cam (N, 3, 3))``.

    Raises
    ------
    ValueError
        The lengths differ, or a stamp is not finite (every reader would reject the file): naming ``path`` and the
        first such row; nothing is written.
    """
    t = np.asarray(timestamps, float).ravel()
    p = np.asarray(positions, float).reshape(-1, 3)
    R = np.asarray(R_world_to_cam, float).reshape(-1, 3, 3)
    if not (len(t) == len(p) == len(R)):
        raise ValueError(f"{path}: {len(t)} timestamps, {len(p)} positions, {len(R)} rotations; nothing written")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise ValueError(f"{path}: timestamps must be finite, row {int(bad[0])} is {t[bad[0]]} "
                         f"({bad.size} such row(s)); nothing written")
    return t, p, R


def stamp_notes(path, stamps: NDArray[np.float64], lines: NDArray[np.int64] | None = None) -> tuple[str, ...]:
    """Say how many stamps repeat the one before and how many go back in time (the first of each by line).

    Raises
    ------
    FileFormatError
        No poses, or a stamp that is not finite.
    """
    if len(stamps) == 0:
        raise FileFormatError(f"{path}: no poses")
    bad = np.flatnonzero(~np.isfinite(stamps))
    if len(bad):
        where = f"line {int(lines[bad[0]])}" if lines is not None else f"row {int(bad[0]) + 1}"
        raise FileFormatError(f"{path}: {where}: the time stamp is not a finite number")
    d = np.diff(stamps)
    notes = []
    for what, idx in (("repeat the stamp before them", np.flatnonzero(d == 0)),
                      ("go back in time", np.flatnonzero(d < 0))):
        if len(idx):
            where = f"line {int(lines[idx[0] + 1])}" if lines is not None else f"row {int(idx[0]) + 2}"
            notes.append(f"{path}: {len(idx)} of {len(stamps)} poses {what} (the first at {where}); kept in file "
                         "order and associated as evo does")
    return tuple(notes)
