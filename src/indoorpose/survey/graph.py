"""Survey observations and the view graph (which markers are seen together)."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["MarkerKey", "Observation", "PointObservation", "square_corners", "components", "ControlReach",
           "control_reach"]

MarkerKey = tuple[str, int]


def square_corners(size_m: float) -> NDArray[np.float64]:
    """A square marker's corners in its own frame (x right, y up, z out of the wall), TL, TR, BR, BL.

    This is the order of the detector, of the site map and of ``cv2.SOLVEPNP_IPPE_SQUARE``.

    Returns
    -------
    ndarray, shape (4, 3), metres
    """
    h = size_m / 2.0
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


@dataclass(frozen=True)
class Observation:
    """One marker seen in one image.

    Attributes
    ----------
    image : int
        Index of the image.
    marker : MarkerKey
        ``(family, id)``.
    corners : ndarray, shape (4, 2)
        Detected pixels, TL, TR, BR, BL.
    """

    image: int
    marker: MarkerKey
    corners: NDArray[np.float64]


@dataclass(frozen=True)
class PointObservation:
    """A coded target's centre seen in one image (a point: no pose, no corners).

    Attributes
    ----------
    image : int
    marker : MarkerKey
    uv : ndarray, shape (2,)
        Detected centre, distorted pixels.
    """

    image: int
    marker: MarkerKey
    uv: NDArray[np.float64]


def components(observations: list[Observation]) -> list[tuple[set[int], set[MarkerKey]]]:
    """Connected components of the bipartite image-marker graph (union-find).

    Returns
    -------
    list of (images, markers)
        Largest first.
    """
    parent: dict = {}

    def find(a):
        parent.setdefault(a, a)
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for o in observations:
        a, b = find(("img", o.image)), find(("mk", o.marker))
        if a != b:
            parent[a] = b
    groups: dict = {}
    for node in list(parent):
        groups.setdefault(find(node), []).append(node)
    out = []
    for nodes in groups.values():
        imgs = {n[1] for n in nodes if n[0] == "img"}
        mks = {n[1] for n in nodes if n[0] == "mk"}
        out.append((imgs, mks))
    out.sort(key=lambda c: (-len(c[1]), -len(c[0])))
    return out


@dataclass(frozen=True)
class ControlReach:
    """How far the surveyed markers are from the control: where drift between control points can grow.

    Attributes
    ----------
    links : dict key -> int
        Per marker, the fewest photos that chain it to a control (0 for a control, 1 when a photo sees it with a
        control, ...); a marker not linked is absent.
    distance_m : dict key -> float
        Per marker, the distance to the nearest control's centre, metres.
    largest_gap_m : float
        The longest edge of the shortest tree joining the control centres (the widest stretch between control
        points), metres; 0 with one control.
    gap_between : tuple of MarkerKey, or None
        The two controls at its ends.
    """

    links: dict
    distance_m: dict
    largest_gap_m: float
    gap_between: tuple | None

    def farthest(self) -> MarkerKey | None:
        """The marker the most links from a control (the farther in metres first among equals)."""
        if not self.links:
            return None
        return max(self.links, key=lambda k: (self.links[k], self.distance_m.get(k, 0.0), k))


def control_reach(observations: list[Observation], centres: dict, controls: set) -> ControlReach:
    """The links (breadth first through the image-marker graph) and distances from each marker to the controls,
    and the largest gap between control points (the longest edge of their minimum spanning tree).

    Parameters
    ----------
    observations : list of Observation
    centres : dict key -> ndarray (3,)
        The surveyed markers' centres, metres (controls included).
    controls : set of MarkerKey
    """
    from scipy.sparse.csgraph import minimum_spanning_tree

    by_marker: dict = {}
    by_image: dict = {}
    for o in observations:
        by_marker.setdefault(o.marker, set()).add(o.image)
        by_image.setdefault(o.image, set()).add(o.marker)
    links = {k: 0 for k in controls if k in centres}
    queue = deque(links)
    seen_images: set = set()
    while queue:  # marker -> the images that see it -> their markers, one link further
        k = queue.popleft()
        for j in by_marker.get(k, ()):
            if j in seen_images:
                continue
            seen_images.add(j)
            for q in by_image[j]:
                if q not in links:
                    links[q] = links[k] + 1
                    queue.append(q)
    ctrl = sorted(k for k in controls if k in centres)
    C = np.array([centres[k] for k in ctrl], float).reshape(-1, 3)
    distance = {k: float(np.min(np.linalg.norm(C - np.asarray(centres[k]), axis=1))) for k in centres} if len(C) \
        else {}
    gap, between = 0.0, None
    if len(ctrl) > 1:
        D = np.linalg.norm(C[:, None] - C[None], axis=2)
        T = minimum_spanning_tree(np.maximum(D, 1e-12)).tocoo()  # a zero weight would be no edge
        e = int(np.argmax(T.data))
        gap, between = float(T.data[e]), (ctrl[T.row[e]], ctrl[T.col[e]])
    return ControlReach(links, distance, gap, between)
