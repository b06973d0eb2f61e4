"""Repairs of an adjusted survey: the markers and images that do not fit, placed again from what does.

After the adjustment of all, a marker on its wrong IPPE branch or an image in a wrong basin shows as a residual far
above the rest (:func:`misfits`). Each repair places the culprits again from the adjusted poses around them and keeps
the result only when it lowers the cost:

- :func:`replace_markers`: each misfit marker from the adjusted cameras that see it (``marker_from_views``);
- :func:`resect_images`: each misfit image from the adjusted markers it sees (``resect``);
- :func:`flip_branch`: a camera placed on an ambiguous single-marker view (a best guess) put on the other IPPE branch,
  and what the chaining placed from it (its subtree of the placement tree) placed again, adjusted locally (the rest
  held): a trial costs its subtree, not a new initialization.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable, Collection, Sequence

import numpy as np
from numpy.typing import NDArray

from indoorpose.camera import Camera
from indoorpose.survey.bundle import BundleConfig, BundleResult, bundle_adjust
from indoorpose.survey.graph import MarkerKey, Observation
from indoorpose.survey.initial import ippe_candidates, marker_from_views, resect

__all__ = ["rms_by", "misfits", "replace_markers", "resect_images", "ancestors", "descendants", "flip_branch",
           "FlipTrial"]

Pose = tuple[NDArray[np.float64], NDArray[np.float64]]


def rms_by(keys: Sequence, residuals_px: NDArray[np.float64], point_keys: Sequence = (),
           point_residuals_px: NDArray[np.float64] | None = None) -> dict:
    """Per key (image or marker): the number of observations and the RMS residual length, px.

    ``keys[k]`` labels corner observation k (``residuals_px`` shape (M, 4, 2)); ``point_keys[k]``
    labels point observation k (``point_residuals_px`` shape (P, 2)). Every corner and every point
    counts once in the RMS.
    """
    sq: dict = {}
    count: dict = {}
    c_sq = np.sum(np.asarray(residuals_px) ** 2, axis=2)  # (M, 4) squared corner residual lengths
    for k, key in enumerate(keys):
        sq.setdefault(key, []).extend(c_sq[k])
        count[key] = count.get(key, 0) + 1
    if len(point_keys):
        p_sq = np.sum(np.asarray(point_residuals_px) ** 2, axis=1)
        for k, key in enumerate(point_keys):
            sq.setdefault(key, []).append(p_sq[k])
            count[key] = count.get(key, 0) + 1
    return {key: (count[key], float(np.sqrt(np.mean(v)))) for key, v in sq.items()}


def misfits(obs: list[Observation], r: BundleResult, sigma_px: float, known, of: str = "image") -> set:
    """The images (``of="image"``) or free markers (``"marker"``) whose RMS residual is far above the others': over
    3 x their median and 2 ``sigma_px``."""
    rms = rms_by([o.image if of == "image" else o.marker for o in obs], r.residuals_px)
    limit = max(3.0 * np.median([v[1] for v in rms.values()]), 2.0 * sigma_px)
    return {j for j, (_, v) in rms.items() if v > limit} - (set(known) if of == "marker" else set())


def replace_markers(obs: list[Observation], sizes, known, config: BundleConfig, ba: BundleResult, bad: set,
                    say: Callable[[str], None]) -> BundleResult:
    """The adjustment again from the markers ``bad`` placed afresh from the adjusted cameras
    (:func:`~indoorpose.survey.initial.marker_from_views`), kept when it lowers the cost."""
    say(f"{len(bad)} marker(s) do not fit ({', '.join(f'{f}:{i}' for f, i in sorted(bad)[:5])}"
        f"{', ...' if len(bad) > 5 else ''}): placing them again from the adjusted cameras")
    mks = dict(ba.markers)
    for k in bad:
        pose = marker_from_views([o for o in obs if o.marker == k], ba.cameras, sizes[k], ba.camera)
        if pose is not None:
            mks[k] = pose
    trial = bundle_adjust(obs, sizes, ba.camera, ba.cameras, mks, known, config)
    return trial if trial.cost < ba.cost else ba


def resect_images(obs: list[Observation], sizes, known, config: BundleConfig, ba: BundleResult, bad: set[int],
                  names: Sequence[str], say: Callable[[str], None]) -> BundleResult:
    """The adjustment again from the images ``bad`` placed afresh from the adjusted markers
    (:func:`~indoorpose.survey.initial.resect`), kept when it lowers the cost."""
    say(f"{len(bad)} image(s) do not fit ({', '.join(names[j] for j in sorted(bad)[:5])}"
        f"{', ...' if len(bad) > 5 else ''}): placing them again from the adjusted markers")
    by_img: dict[int, list[Observation]] = {}
    for o in obs:
        by_img.setdefault(o.image, []).append(o)
    cams = dict(ba.cameras)
    for j in bad:
        pose = resect(by_img[j], ba.markers, sizes, ba.camera)
        if pose is not None:
            cams[j] = pose
    trial = bundle_adjust(obs, sizes, ba.camera, cams, ba.markers, known, config)
    return trial if trial.cost < ba.cost else ba


def ancestors(parents: dict, images: set[int], markers: Collection = ()) -> list[int]:
    """``images`` and the images on the placement tree's paths from them and from ``markers`` up to the controls,
    nearest first (each once). ``parents`` as :func:`~indoorpose.survey.initial.initialize`'s ``parents_out``.

    An image that does not fit may descend from the wrong placement, or only see a marker that does: the markers
    it sees lead to that placement too.
    """
    out: dict[int, int] = {j: 0 for j in images}
    for start in [("image", j) for j in images] + [("marker", k) for k in markers]:
        node, depth = start, 0
        while node in parents:
            node, depth = parents[node], depth + 1
            if node[0] == "image" and node[1] != -1:
                out[node[1]] = min(out.get(node[1], depth), depth)
    return sorted(out, key=lambda j: (out[j], j))


def descendants(parents: dict, image: int) -> list[tuple]:
    """The nodes (``("image", j)``, ``("marker", key)``) placed from camera ``image``, itself first, in an order that
    places every node after its parent (breadth first down the placement tree)."""
    children: dict[tuple, list[tuple]] = {}
    for node, parent in parents.items():
        children.setdefault(parent, []).append(node)
    out, frontier = [("image", image)], [("image", image)]
    while frontier:
        frontier = [c for n in frontier for c in sorted(children.get(n, []), key=repr)]
        out.extend(frontier)
    return out


@dataclass(frozen=True)
class FlipTrial:
    """What :func:`flip_branch` tried: the local problem's cost (half the sum of squared residuals in sigmas) adjusted
    from the poses as they were and from the other branch, and the cameras and markers it freed."""

    cost_before: float
    cost_after: float
    n_cameras: int
    n_markers: int

    @property
    def better(self) -> bool:
        return self.cost_after < self.cost_before


def _other_branch(o: Observation, marker: Pose, size_m: float, camera: Camera, current: Pose) -> Pose | None:
    """Camera pose from its view ``o`` of a placed marker on the IPPE candidate whose rotation differs most from
    ``current``'s (None: the view has one pose)."""
    cands = ippe_candidates(o.corners, size_m, camera)
    if len(cands) < 2:
        return None
    Rm, cm = marker
    # X_c = R_mc R_m^T (X_w - c_m) + t_mc
    poses = [(Rmc @ Rm.T, tmc - Rmc @ Rm.T @ cm) for Rmc, tmc in cands]
    return max(poses, key=lambda p: float(np.linalg.norm(p[0] - current[0])))


def _flipped_camera(obs: list[Observation], sizes, ba: BundleResult, image: int, parents: dict) -> Pose | None:
    """Camera ``image`` on the other IPPE pose of its view of the marker that placed it (None: placed otherwise, or
    the view has one pose)."""
    parent = parents.get(("image", image))
    if parent is None or parent[0] != "marker" or parent[1] not in ba.markers:
        return None
    key = parent[1]
    view = next((o for o in obs if o.image == image and o.marker == key), None)
    if view is None:
        return None
    return _other_branch(view, ba.markers[key], sizes[key], ba.camera, ba.cameras[image])


def _replace_subtree(obs: list[Observation], sizes, ba: BundleResult, image: int, flipped: Pose, tree: list[tuple],
                     tree_cams: set[int], tree_mks: set, by_img: dict[int, list[Observation]],
                     ) -> tuple[dict, dict] | None:
    """The cameras and markers of ``ba`` with camera ``image`` at ``flipped`` and its subtree ``tree`` placed again
    down the tree, each from what is outside it or placed again already (None: some node cannot be placed)."""
    cams, mks = dict(ba.cameras), dict(ba.markers)
    cams[image] = flipped
    done_cams, done_mks = {image}, set()
    by_mk: dict[MarkerKey, list[Observation]] = {}
    for o in obs:
        by_mk.setdefault(o.marker, []).append(o)
    for kind, node in tree[1:]:
        if kind == "marker" and node in tree_mks:
            views = [o for o in by_mk[node] if o.image not in tree_cams or o.image in done_cams]
            pose = marker_from_views(views, cams, sizes[node], ba.camera)
            if pose is None:
                return None
            mks[node] = pose
            done_mks.add(node)
        elif kind == "image":
            seen = [o for o in by_img[node] if o.marker not in tree_mks or o.marker in done_mks]
            cpose = resect(seen, mks, sizes, ba.camera)
            if cpose is None:
                return None
            cams[node] = cpose
            done_cams.add(node)
    return cams, mks


def flip_branch(obs: list[Observation], sizes, known, config: BundleConfig, ba: BundleResult, image: int,
                parents: dict) -> tuple[BundleResult | None, FlipTrial | None]:
    """Camera ``image`` (placed on an ambiguous view of its parent marker) on the other IPPE branch, and its subtree
    placed again and adjusted locally.

    The subtree (:func:`descendants`) is placed again down the tree from the camera's new pose: each marker from
    the views of the cameras outside the subtree or placed again already (:func:`marker_from_views`), each camera
    from the markers outside the subtree or placed again already (:func:`resect`). Then the subtree's cameras, the
    markers they see and the subtree's markers are adjusted with every other camera that sees those markers held,
    once from the poses as they were and once from the new ones; the trial is better when its cost is lower.

    Returns
    -------
    result : BundleResult or None
        ``ba`` with the subtree's and its markers' poses from the trial (not adjusted as a whole; None when the
        view has one pose or the subtree cannot be placed again).
    trial : FlipTrial or None
    """
    flipped = _flipped_camera(obs, sizes, ba, image, parents)
    if flipped is None:
        return None, None
    tree = descendants(parents, image)
    tree_cams = {n[1] for n in tree if n[0] == "image"}
    tree_mks = {n[1] for n in tree if n[0] == "marker"} - set(known)
    by_img: dict[int, list[Observation]] = {}
    for o in obs:
        by_img.setdefault(o.image, []).append(o)
    placed = _replace_subtree(obs, sizes, ba, image, flipped, tree, tree_cams, tree_mks, by_img)
    if placed is None:
        return None, None
    cams, mks = placed
    free_mks = tree_mks | {o.marker for j in tree_cams for o in by_img[j]}
    sub = [o for o in obs if o.marker in free_mks]
    held = {o.image for o in sub} - tree_cams

    def local(c: dict, m: dict) -> BundleResult:
        seen = {o.marker for o in sub} | set(known)
        return bundle_adjust(sub, sizes, ba.camera, {j: c[j] for j in {o.image for o in sub}},
                             {k: v for k, v in m.items() if k in seen}, known, config, with_covariance=False,
                             fixed_cameras=held)

    before, after = local(ba.cameras, ba.markers), local(cams, mks)
    trial = FlipTrial(before.cost, after.cost, len(tree_cams), len(free_mks))
    return replace(ba, cameras={**ba.cameras, **after.cameras}, markers={**ba.markers, **after.markers}), trial
