"""GIRC: graphical image retrieval with compatible rough sets (seed 004 [Yan2024], Pseudocode 1 and eq. 13).

Each image is reduced to its *object* at a global threshold (rough entropy by default, section
2.2): on a grid of g x g granules, the object's lower approximation (granules whose every pixel is
object, i.e. whose maximum grey is <= T*) and its upper approximation (granules with at least one
object pixel). These two bit masks are the whole stored feature - no high-dimensional vector.

Similarity, OSR = N / T (eq. 13): T is the size of the query object's lower approximation and N the
number of those granules that the target's object also holds, i.e. that lie in the target's upper
approximation: the share of what is certainly object in the query that is possibly object in the
target, 1 for identical images. (The seed's sentence defining N lost its structure; this reading
keeps OSR in [0, 1] and equal to 1 for identical images, as the seed requires.) One-sided, a dark
target whose upper approximation covers everything would match every query, so ``symmetric=True``
(the default) averages OSR(q, t) and OSR(t, q). An empty lower approximation gives 0 in that
direction (nothing is certainly object, so nothing is matched).

For panoramas (``circular=True``) the query's masks are also compared at every circular column
shift of the granule grid, as the robot's heading rotates an omnidirectional view; the best shift
counts. Over large databases a query scans every 4th shift first and all shifts only for the best
200 entries (coarse to fine; the top answers are exact unless the coarse pass missed them).

The masks are packed into 64-bit words; a query is a few AND + popcount passes over the database
(``numpy.bitwise_count``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from indoorpose.imaging.threshold import (
    gaussian_smooth,
    median_filter,
    minimum_error_threshold,
    otsu_threshold,
    to_grey,
)
from indoorpose.retrieval.rough_sets import granule_extrema, rough_entropy_threshold

__all__ = ["GircConfig", "ObjectMasks", "describe", "osr", "GircIndex", "Retrieval", "ranked"]


@dataclass(frozen=True)
class GircConfig:
    """How images become rough-set objects.

    Attributes
    ----------
    threshold : {"rough-entropy", "min-error", "otsu"}
    granule : int
        k of the rough-entropy threshold (k x k granules).
    mask_granule : int
        Granule size of the stored lower/upper masks (pixels).
    smoothing : {"gaussian", "median", "none"}
        Pre-processing (seed 004 section 3: Gaussian).
    smoothing_sigma : float
        Gaussian sigma, pixels.
    median_size : int
    """

    threshold: Literal["rough-entropy", "min-error", "otsu"] = "rough-entropy"
    granule: int = 4
    mask_granule: int = 8
    smoothing: Literal["gaussian", "median", "none"] = "gaussian"
    smoothing_sigma: float = 1.0
    median_size: int = 3

    def __post_init__(self) -> None:
        if self.threshold not in ("rough-entropy", "min-error", "otsu"):
            raise ValueError(f"threshold must be rough-entropy, min-error or otsu, got {self.threshold!r}")
        if self.smoothing not in ("gaussian", "median", "none"):
            raise ValueError(f"smoothing must be gaussian, median or none, got {self.smoothing!r}")
        if self.granule < 1 or self.mask_granule < 1:
            raise ValueError("granule sizes must be >= 1")


@dataclass
class ObjectMasks:
    """One image's object: threshold and packed lower/upper approximation masks.

    Attributes
    ----------
    threshold : int or None
        None when the image has no object/background split (constant image); the masks are
        then empty and the image is similar to nothing.
    lower, upper : ndarray of uint64, shape (rows, words)
        Bit masks on the mask grid, one row of granules per row, each row packed in 64-bit words.
    grid : tuple of int
        (rows, cols) of the mask grid.
    image_shape : tuple of int
    reason : str
    """

    threshold: int | None
    lower: NDArray[np.uint64]
    upper: NDArray[np.uint64]
    grid: tuple[int, int]
    image_shape: tuple[int, int]
    reason: str = ""

    @property
    def n_lower(self) -> int:
        """|lower approximation| in granules."""
        return int(np.bitwise_count(self.lower).sum())


def _pack_rows(mask: NDArray[np.bool_]) -> NDArray[np.uint64]:
    rows, cols = mask.shape
    words = (cols + 63) // 64
    padded = np.zeros((rows, words * 64), dtype=bool)
    padded[:, :cols] = mask
    return np.packbits(padded.reshape(rows, words, 64), axis=-1, bitorder="little").view(np.uint64)[..., 0]


def _threshold(grey: NDArray[np.uint8], cfg: GircConfig) -> tuple[int | None, str]:
    if cfg.threshold == "rough-entropy":
        r = rough_entropy_threshold(grey, cfg.granule)
        return r.threshold, r.reason
    t = minimum_error_threshold(grey) if cfg.threshold == "min-error" else otsu_threshold(grey)
    if t is None:
        return None, f"no {cfg.threshold} threshold (constant or degenerate image)"
    return t, ""


def describe(image: NDArray, config: GircConfig | None = None) -> ObjectMasks:
    """The rough-set object of an image (grey or BGR, uint8 or float in [0, 1]).

    Returns
    -------
    ObjectMasks
    """
    cfg = config or GircConfig()
    grey = to_grey(image)
    if cfg.smoothing == "gaussian":
        grey = gaussian_smooth(grey, cfg.smoothing_sigma)
    elif cfg.smoothing == "median":
        grey = median_filter(grey, cfg.median_size)
    t, reason = _threshold(grey, cfg)
    gmin, gmax = granule_extrema(grey, cfg.mask_granule)
    if t is None:
        empty = np.zeros(gmin.shape, bool)
        return ObjectMasks(None, _pack_rows(empty), _pack_rows(empty), gmin.shape, grey.shape, reason)
    return ObjectMasks(t, _pack_rows(gmax <= t), _pack_rows(gmin <= t), gmin.shape, grey.shape)


def _shifted(mask_bits: NDArray[np.uint64], grid: tuple[int, int], shift: int) -> NDArray[np.uint64]:
    rows, cols = grid
    bits = np.unpackbits(mask_bits.view(np.uint8).reshape(rows, -1), axis=1, bitorder="little")[:, :cols]
    return _pack_rows(np.roll(bits, shift, axis=1).astype(bool))


def osr(query: ObjectMasks, target: ObjectMasks, symmetric: bool = True) -> float:
    """OSR = N / T of two objects (eq. 13); see the module notes for the reading used."""
    if query.grid != target.grid:
        raise ValueError(f"objects on different grids {query.grid} and {target.grid} (images of different sizes)")

    def one(a: ObjectMasks, b: ObjectMasks) -> float:
        T = int(np.bitwise_count(a.lower).sum())
        return 0.0 if T == 0 else int(np.bitwise_count(a.lower & b.upper).sum()) / T

    return 0.5 * (one(query, target) + one(target, query)) if symmetric else one(query, target)


@dataclass
class Retrieval:
    """A ranked answer: database rows best first.

    Attributes
    ----------
    index : ndarray of int, shape (k,)
    similarity : ndarray, shape (k,)
    shift : ndarray of int, shape (k,)
        Best circular shift in mask columns (0 unless ``circular``).
    names : list of str
    poses : ndarray, shape (k, P) or None
    """

    index: NDArray[np.int64]
    similarity: NDArray[np.float64]
    shift: NDArray[np.int64]
    names: list[str] = field(default_factory=list)
    poses: NDArray[np.float64] | None = None


def ranked(sim: NDArray[np.float64], shift: NDArray[np.int64], k: int, names: Sequence[str],
           poses: NDArray | None) -> Retrieval:
    """The ``k`` best of per-entry similarities as a :class:`Retrieval` (best first, ties by entry order)."""
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    k = min(k, len(sim))
    top = np.argpartition(-sim, k - 1)[:k]
    top = top[np.lexsort((top, -sim[top]))]
    return Retrieval(top, sim[top], shift[top], [names[i] for i in top], None if poses is None else poses[top])


class GircIndex:
    """A database of precomputed rough-set objects, queried by OSR (Pseudocode 1).

    Parameters
    ----------
    objects : sequence of ObjectMasks
        All on the same grid (images of one size).
    names : sequence of str, optional
    poses : ndarray, shape (N, P), optional
        Where each image was taken (e.g. x, y, phi), returned with the answers.
    config : GircConfig
    """

    def __init__(self, objects: Sequence[ObjectMasks], names: Sequence[str] | None = None,
                 poses: NDArray | None = None, config: GircConfig | None = None) -> None:
        if len(objects) == 0:
            raise ValueError("an image database needs at least one image")
        grid = objects[0].grid
        names = [str(n) for n in names] if names is not None else [str(i) for i in range(len(objects))]
        if len(names) != len(objects):
            raise ValueError(f"{len(objects)} images but {len(names)} names")
        for o, n in zip(objects, names):
            if o.grid != grid:
                raise ValueError(f"{n}: image {o.image_shape} differs from the database's first image "
                                 f"{objects[0].image_shape}; all images of one database must have one size")
        self.config = config or GircConfig()
        self.grid = grid
        self.image_shape = objects[0].image_shape
        self.names = names
        self.lower = np.stack([o.lower for o in objects])  # (N, rows, words)
        self.upper = np.stack([o.upper for o in objects])
        self.n_lower = np.bitwise_count(self.lower).sum(axis=(1, 2)).astype(np.float64)
        self.thresholds = np.array([-1 if o.threshold is None else o.threshold for o in objects])
        if poses is not None:
            poses = np.asarray(poses, float)
            if poses.ndim != 2 or len(poses) != len(objects):
                raise ValueError(f"poses must have shape ({len(objects)}, P), got {poses.shape}")
        self.poses = poses

    def __len__(self) -> int:
        return len(self.names)

    @classmethod
    def from_images(cls, images: Sequence[NDArray], names: Sequence[str] | None = None,
                    poses: NDArray | None = None, config: GircConfig | None = None) -> "GircIndex":
        """Describe every image (see :func:`describe`) and index them."""
        cfg = config or GircConfig()
        return cls([describe(im, cfg) for im in images], names, poses, cfg)

    def similarities(self, query: ObjectMasks, *, symmetric: bool = True, circular: bool = False,
                     rows: NDArray[np.int64] | None = None,
                     shifts: NDArray[np.int64] | None = None) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """OSR of the query with database entries, and the best circular shift.

        Parameters
        ----------
        query : ObjectMasks
        symmetric : bool
        circular : bool
            Best over every circular column shift of the mask grid (``shifts`` overrides).
        rows : ndarray of int, optional
            Only these database entries (default all).
        shifts : ndarray of int, optional

        Returns
        -------
        similarity : ndarray, shape (len(rows),)
        shift : ndarray of int, shape (len(rows),)
        """
        if query.grid != self.grid:
            raise ValueError(f"query image {query.image_shape} differs from the database's images "
                             f"{self.image_shape}")
        if shifts is None:
            shifts = np.arange(self.grid[1]) if circular else np.zeros(1, np.int64)
        idx = np.arange(len(self)) if rows is None else np.asarray(rows, np.int64)
        # the query's masks at every shift, (S, rows, words); the database is scanned in chunks
        ql = np.stack([query.lower if k == 0 else _shifted(query.lower, self.grid, int(k)) for k in shifts])
        qu = np.stack([query.upper if k == 0 else _shifted(query.upper, self.grid, int(k)) for k in shifts])
        tq = float(np.bitwise_count(query.lower).sum())  # |L_q| does not change with the shift
        best = np.empty(len(idx))
        arg = np.empty(len(idx), dtype=np.int64)
        chunk = max(1, 2 ** 22 // max(1, len(shifts) * ql[0].size))
        for a in range(0, len(idx), chunk):
            sel = idx[a:a + chunk]
            up, lo = self.upper[sel, None], self.lower[sel, None]  # (c, 1, rows, words)
            # OSR(q, t) = |L_q & U_t| / |L_q|
            sim = (np.bitwise_count(up & ql[None]).sum(axis=(2, 3)) / tq if tq > 0
                   else np.zeros((len(sel), len(shifts))))
            if symmetric:
                # OSR(t, q) = |L_t & U_q| / |L_t|
                n = np.bitwise_count(lo & qu[None]).sum(axis=(2, 3))
                nl = self.n_lower[sel, None]
                sim = 0.5 * (sim + np.divide(n, nl, out=np.zeros(n.shape), where=nl > 0))
            j = np.argmax(sim, axis=1)
            best[a:a + chunk] = sim[np.arange(len(sim)), j]
            arg[a:a + chunk] = shifts[j]
        return best, arg

    #: circular queries over more entries than this scan every ``COARSE_STEP``-th shift first and
    #: search every shift only for the best ``max(COARSE_KEEP, 20 k)`` entries
    COARSE_ABOVE = 1000
    COARSE_STEP = 4
    COARSE_KEEP = 200

    def query(self, image_or_object, k: int = 5, *, symmetric: bool = True, circular: bool = False) -> Retrieval:
        """The ``k`` most similar database images (GIRC ranking, best first).

        Parameters
        ----------
        image_or_object : ndarray or ObjectMasks
        k : int
        symmetric, circular : bool

        Returns
        -------
        Retrieval

        Raises
        ------
        ValueError
            A query image with no object/background split (constant image), or of another size.
        """
        q = image_or_object if isinstance(image_or_object, ObjectMasks) else describe(image_or_object, self.config)
        if q.threshold is None:
            raise ValueError(f"query image has no object to compare: {q.reason}")
        if k < 1:
            raise ValueError(f"k must be >= 1, got {k}")
        if circular and len(self) > self.COARSE_ABOVE and self.grid[1] > self.COARSE_STEP:
            # coarse to fine: every COARSE_STEP-th shift over the database, every shift for the best
            sim, shift = self.similarities(q, symmetric=symmetric,
                                           shifts=np.arange(0, self.grid[1], self.COARSE_STEP))
            keep = np.argpartition(-sim, min(len(sim), max(self.COARSE_KEEP, 20 * k)) - 1)[
                :max(self.COARSE_KEEP, 20 * k)]
            sim[keep], shift[keep] = self.similarities(q, symmetric=symmetric, circular=True, rows=keep)
        else:
            sim, shift = self.similarities(q, symmetric=symmetric, circular=circular)
        return ranked(sim, shift, k, self.names, self.poses)

    def save(self, path: str | os.PathLike) -> None:
        """Write ``PATH`` (.npz: masks, thresholds, poses) and ``PATH.json`` (config, names), together."""
        from indoorpose._io import OutputFile, atomic_write_text, output_group

        path = os.fspath(path)
        arrays: dict[str, Any] = {"lower": self.lower, "upper": self.upper, "thresholds": self.thresholds,
                  "grid": np.array(self.grid), "image_shape": np.array(self.image_shape)}
        if self.poses is not None:
            arrays["poses"] = self.poses
        with output_group():  # the arrays and their sidecar land together
            with OutputFile(path, binary=True) as fh:
                np.savez_compressed(fh, **arrays)
            atomic_write_text(path + ".json", json.dumps({"format": "indoorpose-girc-1",
                                                          "config": asdict(self.config), "names": self.names},
                                                         indent=1))

    @classmethod
    def load(cls, path: str | os.PathLike) -> "GircIndex":
        """Read a database written by :meth:`save`."""
        from indoorpose._io import FileFormatError, excerpt
        from indoorpose._io.json_files import load_json_file
        from indoorpose._io.npz_files import load_npz

        path = os.fspath(path)
        side = path + ".json"
        if not os.path.exists(side):
            raise FileFormatError(f"{side}: no such file (a GIRC database is PATH and PATH.json)")
        meta = load_json_file(side, "GIRC database's sidecar")
        if meta.get("format") != "indoorpose-girc-1":
            raise FileFormatError(f"{side}: field format: expected 'indoorpose-girc-1', got "
                                  f"{excerpt(meta.get('format'))}")
        try:
            config = GircConfig(**meta["config"])
        except KeyError:
            raise FileFormatError(f"{side}: field config is missing") from None
        except (TypeError, ValueError) as exc:
            raise FileFormatError(f"{side}: field config: {excerpt(str(exc), 160, False)}") from None
        names = meta.get("names")
        if not (isinstance(names, list) and all(isinstance(n, str) for n in names)):
            raise FileFormatError(f"{side}: field names: expected a list of image names, got {excerpt(names)}")
        z = load_npz(path, "GIRC database", {"lower": 3, "upper": 3, "thresholds": None, "grid": 1,
                                              "image_shape": 1})
        self = cls.__new__(cls)
        self.config = config
        self.names = names
        self.lower, self.upper = z["lower"], z["upper"]
        if self.lower.dtype.kind != "u" or self.upper.shape != self.lower.shape or self.upper.dtype != self.lower.dtype:
            raise FileFormatError(f"{path}: arrays lower and upper must be packed bit masks of one shape, got "
                                  f"{self.lower.dtype} {self.lower.shape} and {self.upper.dtype} {self.upper.shape}")
        if len(names) != len(self.lower):
            raise FileFormatError(f"{path}: {len(self.lower)} images but {len(names)} names in {side} (the two "
                                  "files are from different runs)")
        if z["grid"].size != 2 or z["image_shape"].size != 2 or len(z["thresholds"]) != len(names):
            raise FileFormatError(f"{path}: arrays grid, image_shape and thresholds do not fit {len(names)} images")
        self.grid = (int(z["grid"][0]), int(z["grid"][1]))
        self.image_shape = (int(z["image_shape"][0]), int(z["image_shape"][1]))
        self.thresholds = z["thresholds"]
        self.poses = z.get("poses")
        if self.poses is not None and self.poses.shape != (len(names), 3):
            raise FileFormatError(f"{path}: array poses must have shape ({len(names)}, 3), got {self.poses.shape}")
        self.n_lower = np.bitwise_count(self.lower).sum(axis=(1, 2)).astype(np.float64)
        return self
