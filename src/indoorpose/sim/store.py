"""A home store for seed 003 [Gross2003]'s omniview localization: a 2D plan, ray-cast panoramas, tours.

Seed 003 (section I, Fig. 3) localizes a robot in a 50 x 45 m home store whose "many similar, long
hallways of equal length, width and geometrical structure" defeat laser localization, but whose
shelves' goods give each hallway a characteristic colour. The simulated store is built the same
way: rows of shelves separated by parallel aisles of equal width, cross aisles at both ends and in
the middle, a few open areas (blocks without shelves), outer walls; every shelf face is split into
1-2.5 m segments whose colours are drawn from one small palette of goods colours shared by all
aisles, so aisles look alike at a glance and differ in detail.

A view is ray cast: for each of ``n_rays`` bearings the first wall or shelf hit gives a goods
colour and a distance; the panorama column at that bearing is floor (grey), the shelf band (its
vertical extent grows as the shelf comes nearer) and ceiling (bright), so the column mean depends
on both colour and distance. Illumination (luminance and colour temperature), pixel noise, people
(moving discs that block rays) and the seed's artificial occlusions (random segments of Gaussian
colour noise covering a set share of the image, section III-D.4) act on the columns.

:func:`render_panoramas` gives panoramas (H x n_rays x 3, float [0, 1]);
:func:`indoorpose.imaging.omni.sector_features` their sector means; :func:`omni_image_from_panorama` warps a panorama
into a 640 x 480
omnidirectional image with the seed's white reference ring (Fig. 2).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from indoorpose.imaging.omni import OmniCamera, sector_features

__all__ = [
    "StoreConfig", "StorePlan", "make_store", "Viewing", "render_panoramas", "sector_features",
    "People", "Tour", "make_tour", "people_along", "omni_image_from_panorama",
]

PALETTE = np.array([  # goods colours (reflectance, RGB in [0, 1])
    [0.80, 0.20, 0.15], [0.15, 0.55, 0.25], [0.20, 0.30, 0.75], [0.85, 0.75, 0.20], [0.60, 0.35, 0.15],
    [0.75, 0.75, 0.70], [0.35, 0.35, 0.40], [0.55, 0.20, 0.55], [0.20, 0.60, 0.65], [0.90, 0.50, 0.20],
])
FLOOR = np.array([0.45, 0.45, 0.42])
CEILING = np.array([0.92, 0.92, 0.90])


@dataclass(frozen=True)
class StoreConfig:
    """Layout parameters of the simulated store.

    Attributes
    ----------
    width_m, height_m : float
        Outer walls (seed: 50 x 45 m).
    aisle_m : float
        Width of every aisle.
    shelf_depth_m : float
    cross_aisles : int
        Vertical aisles across the shelf rows (at both ends and evenly between).
    open_blocks : int
        Shelf blocks left out (open areas).
    segment_m : tuple of float
        Range of a colour segment's length on a shelf face.
    shelf_height_m, camera_height_m : float
        For the vertical extent of the shelf band in the panorama.
    """

    width_m: float = 50.0
    height_m: float = 45.0
    aisle_m: float = 2.4
    shelf_depth_m: float = 1.2
    cross_aisles: int = 4
    open_blocks: int = 3
    segment_m: tuple = (1.0, 2.5)
    shelf_height_m: float = 2.0
    camera_height_m: float = 1.2


@dataclass
class StorePlan:
    """The store: wall segments with colours, free space and the corridor graph.

    Attributes
    ----------
    segments : ndarray, shape (M, 2, 2)
        Wall/shelf faces, metres (each a straight face of a shelf block or an outer wall).
    colors : ndarray, shape (M, K, 3)
        Reflectance along each face, sampled every ``color_step`` metres from its first point.
    color_step : float
    free : ndarray of bool, shape (H, W)
        Free-space grid (``resolution`` m cells; row = y, column = x).
    resolution : float
    junctions : ndarray, shape (J, 2)
        Corridor crossings; ``edges`` (E, 2) index pairs of junctions joined by a straight aisle.
    edges : ndarray, shape (E, 2)
    reference_point : ndarray, shape (2,)
        The re-calibration point of the teaching tour (seed Fig. 3).
    config : StoreConfig
    """

    segments: NDArray[np.float64]
    colors: NDArray[np.float64]
    color_step: float
    free: NDArray[np.bool_]
    resolution: float
    junctions: NDArray[np.float64]
    edges: NDArray[np.int64]
    reference_point: NDArray[np.float64]
    config: StoreConfig

    def is_free(self, xy: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Whether points (N, 2) are in free space."""
        ij = np.floor(np.asarray(xy) / self.resolution).astype(int)
        h, w = self.free.shape
        ok = (ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0) & (ij[:, 1] < h)
        out = np.zeros(len(ij), bool)
        out[ok] = self.free[ij[ok, 1], ij[ok, 0]]
        return out


def _faces(x0, y0, x1, y1):
    """The four sides of a rectangle as segments."""
    return [((x0, y0), (x1, y0)), ((x1, y0), (x1, y1)), ((x1, y1), (x0, y1)), ((x0, y1), (x0, y0))]


def _split(seg, rng, lo, hi):
    (ax, ay), (bx, by) = seg
    L = float(np.hypot(bx - ax, by - ay))
    cuts = [0.0]
    while cuts[-1] < L:
        cuts.append(cuts[-1] + rng.uniform(lo, hi))
    cuts[-1] = L
    t = np.array(cuts) / L
    pts = np.column_stack([ax + t * (bx - ax), ay + t * (by - ay)])
    return [(pts[i], pts[i + 1]) for i in range(len(pts) - 1)]


def make_store(rng: np.random.Generator, config: StoreConfig | None = None) -> StorePlan:
    """Generate a store layout (the random generator decides colours and open areas).

    Parameters
    ----------
    rng : numpy.random.Generator
    config : StoreConfig, optional

    Returns
    -------
    StorePlan
    """
    cfg = config or StoreConfig()
    W, H, a, d = cfg.width_m, cfg.height_m, cfg.aisle_m, cfg.shelf_depth_m
    # horizontal aisles at the bottom, between rows and at the top
    n_rows = int((H - a) // (a + d))
    y_aisles = [a / 2 + k * (a + d) for k in range(n_rows + 1)]
    x_cross = np.linspace(a / 2, W - a / 2, cfg.cross_aisles)
    blocks = []
    for r in range(n_rows):
        y0 = y_aisles[r] + a / 2
        for c in range(len(x_cross) - 1):
            x0, x1 = x_cross[c] + a / 2, x_cross[c + 1] - a / 2
            blocks.append((x0, y0, x1, y0 + d))
    open_idx = set(rng.choice(len(blocks), size=min(cfg.open_blocks, len(blocks)), replace=False).tolist())
    faces, tables = [], []
    step = 0.05

    def add_face(face, lo, hi, base=None):
        parts = _split(face, rng, lo, hi)
        L = float(np.hypot(face[1][0] - face[0][0], face[1][1] - face[0][1]))
        table = np.empty((int(np.ceil(L / step)) + 1, 3))
        pos = 0.0
        for p, q in parts:
            n_here = float(np.hypot(q[0] - p[0], q[1] - p[1]))
            c = base if base is not None else PALETTE[rng.integers(len(PALETTE))]
            c = np.clip(c + rng.normal(0, 0.04 if base is None else 0.08, 3), 0.02, 0.98)
            table[int(pos / step):int(np.ceil((pos + n_here) / step)) + 1] = c
            pos += n_here
        faces.append(face)
        tables.append(table)

    for i, (x0, y0, x1, y1) in enumerate(blocks):
        if i in open_idx:
            continue
        for face in _faces(x0, y0, x1, y1):
            add_face(face, *cfg.segment_m)
    for face in _faces(0.0, 0.0, W, H):
        add_face(face, 3.0, 6.0, base=np.array([0.70, 0.68, 0.62]))
    segments = np.array([[p, q] for p, q in faces], float)
    K = max(len(t) for t in tables)
    colors = np.zeros((len(tables), K, 3))
    for i, t in enumerate(tables):
        colors[i, :len(t)] = t
        colors[i, len(t):] = t[-1]
    res = 0.25
    nx, ny = int(np.ceil(W / res)), int(np.ceil(H / res))
    xs = (np.arange(nx) + 0.5) * res
    ys = (np.arange(ny) + 0.5) * res
    X, Y = np.meshgrid(xs, ys)
    margin = 0.35
    free = (X > margin) & (X < W - margin) & (Y > margin) & (Y < H - margin)
    for i, (x0, y0, x1, y1) in enumerate(blocks):
        if i in open_idx:
            continue
        free &= ~((X > x0 - margin) & (X < x1 + margin) & (Y > y0 - margin) & (Y < y1 + margin))
    junctions = np.array([[x, y] for y in y_aisles for x in x_cross], float)
    nxc = len(x_cross)
    edges = []
    for r in range(len(y_aisles)):
        for c in range(nxc - 1):
            edges.append((r * nxc + c, r * nxc + c + 1))
    for r in range(len(y_aisles) - 1):
        for c in range(nxc):
            edges.append((r * nxc + c, (r + 1) * nxc + c))
    # open blocks make diagonal-free shortcuts unnecessary: the aisles around them stay the graph
    ref = junctions[0] + np.array([a, 0.0])
    return StorePlan(segments, colors, step, free, res, junctions, np.array(edges, int), ref, cfg)


@dataclass
class People:
    """Moving discs (people) that block rays.

    Attributes
    ----------
    centers : ndarray, shape (T, K, 2)
        Per time step, K people.
    radius_m : float
    colors : ndarray, shape (K, 3)
    clearance_m : float
        Nearest a person's centre comes to the camera (the robot's radius, 0.3 m for seed 003's
        B21, plus the person's): :func:`render_panoramas` moves a person placed closer out to
        this distance along the same bearing, since nobody stands inside the robot.
    """

    centers: NDArray[np.float64]
    radius_m: float = 0.25
    colors: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    clearance_m: float = 0.55


@dataclass(frozen=True)
class Viewing:
    """Conditions of a tour's views.

    Attributes
    ----------
    n_rays : int
        Panorama columns (bearings), counter-clockwise from the robot's heading.
    rows : int
        Panorama rows.
    luminance : float
        Scene luminance factor (1 = the teaching tour).
    color_temperature : float
        Red/blue balance: red x (1 + t), blue x (1 - t).
    pixel_noise : float
        Per-pixel Gaussian noise (in [0, 1] units).
    occlusion_pct : float
        Share of the panorama covered by artificial Gaussian-colour-noise segments (seed III-D.4).
    occluder_width_rays : tuple of int
        Width range of one occluding segment, in columns.
    """

    n_rays: int = 128
    rows: int = 24
    luminance: float = 1.0
    color_temperature: float = 0.0
    pixel_noise: float = 0.02
    occlusion_pct: float = 0.0
    occluder_width_rays: tuple = (6, 20)


def _cast(plan: StorePlan, origins: NDArray[np.float64], bearings: NDArray[np.float64]):
    """First hit of each ray: distance (T, R), face index (T, R), distance along the face (T, R)."""
    A = plan.segments[:, 0]  # (M, 2)
    e = plan.segments[:, 1] - A
    T, R = bearings.shape
    dx, dy = np.cos(bearings)[:, :, None], np.sin(bearings)[:, :, None]  # (T, R, 1)
    # ray o + t d meets A + u e:  t = cross(w, e) / cross(d, e),  u = cross(w, d) / cross(d, e),  w = A - o
    den = dx * e[None, None, :, 1] - dy * e[None, None, :, 0]  # (T, R, M)
    w = A[None, :, :] - origins[:, None, :]  # (T, M, 2)
    tn = (w[:, :, 0] * e[None, :, 1] - w[:, :, 1] * e[None, :, 0])[:, None, :]  # (T, 1, M)
    un = w[:, None, :, 0] * dy - w[:, None, :, 1] * dx  # (T, R, M)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / den
        t = tn * inv
        u = un * inv
    t[~((t > 1e-6) & (u >= 0) & (u <= 1))] = np.inf
    j = np.argmin(t, axis=2)
    dist = np.take_along_axis(t, j[:, :, None], axis=2)[:, :, 0]
    uj = np.take_along_axis(u, j[:, :, None], axis=2)[:, :, 0]
    along = np.nan_to_num(uj, nan=0.0) * np.linalg.norm(e, axis=1)[j]
    return dist, j, along


def render_panoramas(
    plan: StorePlan,
    poses: NDArray[np.float64],
    viewing: Viewing,
    rng: np.random.Generator,
    people: People | None = None,
) -> NDArray[np.float32]:
    """Ray-cast panoramas at poses.

    Parameters
    ----------
    plan : StorePlan
    poses : ndarray, shape (T, 3)
        ``(x, y, phi)``, metres and radians (phi counter-clockwise from the world x axis).
    viewing : Viewing
    rng : numpy.random.Generator
        Noise and occluders.
    people : People, optional
        ``centers`` with T time steps.

    Returns
    -------
    ndarray, shape (T, rows, n_rays, 3), float32 in [0, 1]
        Column k looks at bearing ``phi + (k + 0.5) 2 pi / n_rays`` (counter-clockwise), row 0 at the top.
    """
    poses = np.asarray(poses, float).reshape(-1, 3)
    T, R, Hr = len(poses), viewing.n_rays, viewing.rows
    rel = (np.arange(R) + 0.5) * 2 * np.pi / R
    bearings = poses[:, 2:3] + rel[None, :]
    dist = np.empty(bearings.shape)
    col = np.empty(bearings.shape + (3,))
    K = plan.colors.shape[1]
    for t0 in range(0, T, 64):  # chunks keep the (T, R, M) intermediates small
        d_, j_, a_ = _cast(plan, poses[t0:t0 + 64, :2], bearings[t0:t0 + 64])
        dist[t0:t0 + 64] = d_
        col[t0:t0 + 64] = plan.colors[j_, np.clip((a_ / plan.color_step).astype(int), 0, K - 1)]
    if people is not None and people.centers.size:
        for k in range(people.centers.shape[1]):
            c = people.centers[:T, k] - poses[:, :2]  # (T, 2)
            r = np.linalg.norm(c, axis=1, keepdims=True)
            ahead = np.column_stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])])  # a centre on the camera: in front
            c = np.where(r > 1e-9, c / np.maximum(r, 1e-9), ahead) * np.maximum(r, people.clearance_m)
            dx, dy = np.cos(bearings), np.sin(bearings)
            proj = c[:, None, 0] * dx + c[:, None, 1] * dy
            perp2 = np.sum(c**2, axis=1)[:, None] - proj**2
            hit = (proj > 0) & (perp2 < people.radius_m**2)
            tp = proj - np.sqrt(np.clip(people.radius_m**2 - perp2, 0, None))
            closer = hit & (tp < dist)
            dist = np.where(closer, np.maximum(tp, 0.05), dist)
            col = np.where(closer[:, :, None], people.colors[k], col)
    cfg = plan.config
    # vertical extent of the shelf band: from the floor up to the shelf top, seen from the camera height
    elev = np.linspace(np.radians(35), np.radians(-35), Hr)  # row elevation angles, top to bottom
    top = np.arctan2(cfg.shelf_height_m - cfg.camera_height_m, dist)[:, :, None]
    bottom = np.arctan2(-cfg.camera_height_m, dist)[:, :, None]
    e = elev[None, None, :]
    band = (e <= top) & (e >= bottom)  # (T, R, Hr)
    shade = 1.0 / (1.0 + 0.015 * dist)[:, :, None, None]
    img = np.where(band[..., None], col[:, :, None, :] * shade, np.where(e[..., None] > top[..., None], CEILING, FLOOR))
    img = np.transpose(img, (0, 2, 1, 3))  # (T, Hr, R, 3)
    gain = viewing.luminance * np.array([1 + viewing.color_temperature, 1.0, 1 - viewing.color_temperature])
    img = img * gain
    if viewing.occlusion_pct > 0:
        _occlude(img, viewing, rng)
    if viewing.pixel_noise > 0:
        img = img + rng.normal(0, viewing.pixel_noise, img.shape)
    return np.clip(img, 0.0, 1.0).astype(np.float32)


def _occlude(img: NDArray, viewing: Viewing, rng: np.random.Generator) -> None:
    """Cover ``occlusion_pct`` of each panorama with segments of Gaussian colour noise (in place)."""
    T, Hr, R, _ = img.shape
    target = viewing.occlusion_pct / 100.0 * R
    lo, hi = viewing.occluder_width_rays
    for t in range(T):
        covered = np.zeros(R, bool)
        guard = 0
        while covered.sum() < target and guard < 100:
            guard += 1
            w = int(rng.integers(lo, hi + 1))
            w = min(w, int(np.ceil(target - covered.sum())) + 2)
            s = int(rng.integers(R))
            cols = np.arange(s, s + w) % R
            covered[cols] = True
            color = np.clip(rng.normal(0.5, 0.25, 3), 0, 1)
            img[t][:, cols] = np.clip(color + rng.normal(0, 0.15, (Hr, len(cols), 3)), 0, 1)


@dataclass
class Tour:
    """A driven tour: true poses, odometry, time stamps.

    Attributes
    ----------
    truth : ndarray, shape (T, 3)
    odometry : ndarray, shape (T, 3)
        Integrated wheel odometry (drifts; re-calibrated at the reference point if asked).
    stamps : ndarray, shape (T,)
    length_m : float
    """

    truth: NDArray[np.float64]
    odometry: NDArray[np.float64]
    stamps: NDArray[np.float64]
    length_m: float


def _route(plan: StorePlan, rng: np.random.Generator, length_m: float, cover: bool, start: int | None):
    """Junction sequence of a random walk on the corridor graph (no immediate U-turns)."""
    J = len(plan.junctions)
    nbrs: list[list] = [[] for _ in range(J)]
    for a, b in plan.edges:
        nbrs[a].append(b)
        nbrs[b].append(a)
    cur = int(rng.integers(J)) if start is None else start
    seq, prev, total = [cur], -1, 0.0
    unvisited = {tuple(sorted(e)) for e in plan.edges.tolist()}
    while total < length_m or (cover and unvisited):
        options = [n for n in nbrs[cur] if n != prev] or nbrs[cur]
        if cover and unvisited:
            fresh = [n for n in options if tuple(sorted((cur, n))) in unvisited]
            options = fresh or options
        nxt = int(rng.choice(options))
        unvisited.discard(tuple(sorted((cur, nxt))))
        total += float(np.linalg.norm(plan.junctions[nxt] - plan.junctions[cur]))
        prev, cur = cur, nxt
        seq.append(cur)
        if total > 20 * length_m:
            break
    return seq


def _way_to(plan: StorePlan, start: int, point: NDArray[np.float64]) -> NDArray[np.float64]:
    """Junctions after ``start`` on the shortest corridor path to the junction nearest ``point``, then ``point``."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import shortest_path

    J = len(plan.junctions)
    a, b = plan.edges[:, 0], plan.edges[:, 1]
    w = np.linalg.norm(plan.junctions[a] - plan.junctions[b], axis=1)
    G = csr_matrix((np.r_[w, w], (np.r_[a, b], np.r_[b, a])), shape=(J, J))
    goal = int(np.argmin(np.linalg.norm(plan.junctions - point, axis=1)))
    _, pred = shortest_path(G, indices=start, return_predecessors=True)
    path = [goal]
    while path[-1] != start and pred[path[-1]] >= 0:
        path.append(int(pred[path[-1]]))
    way = plan.junctions[path[::-1][1:]] if len(path) > 1 else np.zeros((0, 2))
    return np.vstack([way, point[None]])


def make_tour(
    plan: StorePlan,
    rng: np.random.Generator,
    length_m: float,
    *,
    step_m: float = 0.25,
    cover: bool = False,
    odometry_noise: tuple = (0.02, 0.01),
    recalibrate_every_m: float | None = None,
    lateral_m: float = 0.4,
    end_at: NDArray[np.float64] | None = None,
) -> Tour:
    """Drive a tour through the aisles.

    Parameters
    ----------
    plan : StorePlan
    rng : numpy.random.Generator
    length_m : float
        At least this long (``cover`` may make it longer).
    step_m : float
        Distance between views.
    cover : bool
        Visit every aisle (a teaching tour).
    odometry_noise : (float, float)
        Relative distance error and heading error per metre (rad/m), standard deviations.
    recalibrate_every_m : float, optional
        Teaching: the odometry is reset to the truth whenever the tour has gone this far since the
        last reset (the seed's sub-courses of at most 150 m between re-calibrations).
    lateral_m : float
        The path wanders across the aisle by up to this much.
    end_at : ndarray, shape (2,), optional
        After ``length_m``, drive the shortest way through the aisles to the junction nearest this
        point, then to the point itself (e.g. ``plan.reference_point``); the tour's last pose is there.

    Returns
    -------
    Tour
    """
    seq = _route(plan, rng, length_m, cover, None)
    pts = plan.junctions[seq]
    if end_at is not None:
        pts = np.vstack([pts, _way_to(plan, seq[-1], np.asarray(end_at, float))])
    # densify along the corridor polyline with a slow lateral wander
    out = [pts[0]]
    for a, b in zip(pts[:-1], pts[1:]):
        L = float(np.linalg.norm(b - a))
        n = max(int(np.ceil(L / step_m)), 1)
        t = np.arange(1, n + 1) / n
        out.extend(a + t[:, None] * (b - a))
    P = np.array(out)
    seg = np.diff(P, axis=0, prepend=P[:1])
    s = np.cumsum(np.linalg.norm(seg, axis=1))
    wander = lateral_m * np.sin(s / 7.0 + rng.uniform(0, 2 * np.pi)) * np.sin(s / 3.1)
    d = np.gradient(P, axis=0)
    nrm = np.column_stack([-d[:, 1], d[:, 0]]) / np.maximum(np.linalg.norm(d, axis=1), 1e-9)[:, None]
    if end_at is not None:
        wander = wander * np.clip((s[-1] - s) / 3.0, 0.0, 1.0)  # straight onto the end point
    P = P + nrm * wander[:, None]
    # round the corners (a robot turns over a metre or so): moving average of the positions
    k = 4
    P = np.column_stack([np.convolve(np.pad(P[:, i], k, mode="edge"), np.ones(2 * k + 1) / (2 * k + 1), mode="valid")
                         for i in range(2)])
    # drop repeated points (the corner rounding can stack them), then head along the motion
    step = np.linalg.norm(np.diff(P, axis=0), axis=1)
    P = P[np.r_[True, step > 1e-3]]
    d = np.gradient(P, axis=0)
    phi = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    truth = np.column_stack([P, phi])
    # odometry: integrate noisy increments in the robot frame
    inc = np.diff(truth, axis=0)
    ds = np.linalg.norm(inc[:, :2], axis=1)
    dphi = inc[:, 2]
    ds_o = ds * (1 + rng.normal(0, odometry_noise[0], len(ds)))
    dphi_o = dphi + rng.normal(0, odometry_noise[1], len(ds)) * np.sqrt(np.maximum(ds, 1e-9))
    odo = np.empty_like(truth)
    odo[0] = truth[0]
    since = 0.0
    for k in range(1, len(truth)):
        h = odo[k - 1, 2] + 0.5 * dphi_o[k - 1]
        odo[k] = odo[k - 1] + [ds_o[k - 1] * np.cos(h), ds_o[k - 1] * np.sin(h), dphi_o[k - 1]]
        since += ds[k - 1]
        if recalibrate_every_m is not None and since >= recalibrate_every_m:
            odo[k] = truth[k]
            since = 0.0
    length = float(np.sum(ds))
    return Tour(truth, odo, np.arange(len(truth), dtype=np.float64) * 0.5, length)



def people_along(tour: Tour, rng: np.random.Generator, k: int = 3) -> People:
    """``k`` people walking along the robot's path, up to 12 poses ahead or behind, drifting sideways.

    Each follows the tour's true path with its own lag, a sideways offset (0.6 m spread) and a slow sway; radius
    0.25 m, each with its own clothing colour (RGB in [0.05, 0.95]).
    """
    T = len(tour.truth)
    centers = np.empty((T, k, 2))
    for j in range(k):
        lag = int(rng.integers(-12, 12))
        idx = np.clip(np.arange(T) + lag, 0, T - 1)
        side = rng.normal(0, 0.6, 2) + 0.3 * np.sin(np.arange(T)[:, None] / rng.uniform(5, 15) + rng.uniform(0, 6))
        centers[:, j] = tour.truth[idx, :2] + side
    return People(centers, 0.25, np.clip(rng.normal(0.45, 0.2, (k, 3)), 0.05, 0.95))

def omni_image_from_panorama(
    panorama: NDArray, geometry: OmniCamera | None = None, ring_rgb=(1.0, 1.0, 1.0), gain=(1.0, 1.0, 1.0),
) -> NDArray[np.uint8]:
    """Warp a panorama into an omnidirectional image (BGR uint8) with a white reference ring.

    Bearing ``theta`` (counter-clockwise from the robot's heading, the image's +x axis) appears
    counter-clockwise on screen (clockwise if ``geometry.clockwise``), the inverse of
    :class:`indoorpose.imaging.omni.Unwrapper`; the panorama's top row is the outer radius.

    Parameters
    ----------
    panorama : ndarray, shape (rows, cols, 3), float in [0, 1] (RGB)
    geometry : OmniCamera, optional
        Default ``OmniCamera()`` (640 x 480).
    ring_rgb : 3 floats
        The reference ring's colour before ``gain`` (white).
    gain : 3 floats
        Scene illumination on the ring (the panorama already carries its own).

    Returns
    -------
    ndarray, shape (height, width, 3), uint8, BGR
    """
    g = geometry or OmniCamera()
    Hp, Wp, _ = panorama.shape
    yy, xx = np.mgrid[0:g.height, 0:g.width].astype(np.float32)
    dx, dy = xx - g.cx, yy - g.cy
    r = np.sqrt(dx * dx + dy * dy)
    screen = np.arctan2(-dy, dx)  # counter-clockwise on screen (image y points down)
    theta = np.mod(-screen if g.clockwise else screen, 2 * np.pi)
    mapx = np.mod(theta / (2 * np.pi) * Wp - 0.5, Wp).astype(np.float32)
    mapy = ((g.r_outer - r) / (g.r_outer - g.r_inner) * Hp - 0.5).astype(np.float32)
    pano_bgr = (np.clip(panorama[:, :, ::-1], 0, 1) * 255.0).astype(np.float32)
    pano_wrap = np.concatenate([pano_bgr, pano_bgr[:, :1]], axis=1)
    out = cv2.remap(pano_wrap, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    inside = (r >= g.r_inner) & (r <= g.r_outer)
    out[~inside] = 20.0
    ring = (r >= g.ring_inner) & (r <= g.ring_outer)
    ring_bgr = np.clip(np.array(ring_rgb)[::-1] * np.array(gain)[::-1], 0, 1) * 255.0
    out[ring] = ring_bgr
    return np.clip(out, 0, 255).astype(np.uint8)
