"""Survey observations and the view graph (which markers are seen together)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["MarkerKey", "Observation", "PointObservation", "square_corners", "components"]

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
