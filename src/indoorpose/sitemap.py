"""The surveyed markers of a site: load, validate, save (YAML and CSV).

YAML schema::

    markers:
      - id: 122
        family: apriltag_36h11     # OpenCV predefined dictionary name, lower case, or coded24
        center: [0.0, 0.933, 1.75] # metres, world frame
        size: 0.16                 # side of the black square (coded24: outer diameter), metres
        normal: [1, 0, 0]          # direction the marker faces (out of the wall)
        up: [0, 0, 1]              # direction of the marker's top edge

Seen from the front, ``right = up x normal``; corners are in OpenCV's order TL, TR, BR, BL with
``TL = center + size/2 (up - right)``. ``corners: [[x, y, z] x 4]`` may replace
``normal/up/size``. CSV form: ``id,family,x,y,z,size,nx,ny,nz,ux,uy,uz``. A ``coded24``
target (seed 000 [CodingImages2020]'s ring code) may give ``code: "110000000111000111000001"`` instead of ``id``.
"""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np
import yaml
from numpy.typing import NDArray

from indoorpose._io import FileFormatError, atomic_write_text, csv_header, csv_rows, excerpt, load_yaml_file
from indoorpose._io.text_files import read_text
from indoorpose.markers.families import CODED_FAMILY, family_size, is_coded, known_families

__all__ = ["Marker", "SiteMap", "SiteMapError", "MAX_COORDINATE_M", "MAX_MARKER_SIZE_M"]

#: largest world coordinate a site map may hold, metres (UTM northings are under 1e7)
MAX_COORDINATE_M = 1e7
#: largest marker side, metres
MAX_MARKER_SIZE_M = 100.0
#: smallest marker side, metres (a 1 mm tag is below what a camera resolves; 1e-12 is a unit mistake)
MIN_MARKER_SIZE_M = 0.001

_CSV_FIELDS = ["id", "family", "x", "y", "z", "size", "nx", "ny", "nz", "ux", "uy", "uz"]


class SiteMapError(FileFormatError):
    """A site map is malformed; the message names the file and the marker row."""


@dataclass(frozen=True)
class Marker:
    """One surveyed marker.

    Attributes
    ----------
    id : int
    family : str
    center : ndarray, shape (3,)
        Metres, world frame.
    size : float
        Side of the black square in metres.
    normal, up : ndarray, shape (3,)
        Unit vectors: facing direction and the marker's top edge direction.
    corners : ndarray, shape (4, 3)
        TL, TR, BR, BL in world metres.
    """

    id: int
    family: str
    center: NDArray[np.float64]
    size: float
    normal: NDArray[np.float64]
    up: NDArray[np.float64]
    corners: NDArray[np.float64]

    @property
    def key(self) -> tuple[str, int]:
        """``(family, id)``."""
        return (self.family, self.id)

    @property
    def right(self) -> NDArray[np.float64]:
        """Unit vector to the marker's right seen from the front, ``up x normal``."""
        return np.cross(self.up, self.normal)

    @classmethod
    def from_geometry(cls, id: int, family: str, center, size: float, normal, up) -> "Marker":
        """Build a marker from its centre, size and orientation (vectors are normalized).

        Raises
        ------
        ValueError
            For non-finite values, non-positive size, zero-length or non-orthogonal vectors.
        """
        c = _vec3(center, "center")
        _check_coordinates(c, "center")
        n = _vec3(normal, "normal")
        u = _vec3(up, "up")
        size = float(size)
        if not (math.isfinite(size) and MIN_MARKER_SIZE_M <= size <= MAX_MARKER_SIZE_M):
            raise ValueError(f"size must be a number of metres from {MIN_MARKER_SIZE_M:g} to {MAX_MARKER_SIZE_M:g}, "
                             f"got {size}")
        nn, nu = np.linalg.norm(n), np.linalg.norm(u)
        if nn < 1e-9:
            raise ValueError("normal has zero length")
        if nu < 1e-9:
            raise ValueError("up has zero length")
        n, u = n / nn, u / nu
        if abs(float(n @ u)) > 1e-3:
            raise ValueError(
                f"normal and up are not orthogonal (cos angle = {float(n @ u):.4f}, tolerance 1e-3)"
            )
        u = u - (u @ n) * n
        u /= np.linalg.norm(u)
        r = np.cross(u, n)
        h = size / 2.0
        corners = np.array([c + h * (u - r), c + h * (u + r), c + h * (-u + r), c + h * (-u - r)])
        return cls(int(id), family, c, size, n, u, corners)

    @classmethod
    def from_corners(cls, id: int, family: str, corners) -> "Marker":
        """Build a marker from its four surveyed corners TL, TR, BR, BL.

        Raises
        ------
        ValueError
            If the corners are not finite, not a (4, 3) array, or do not form a square-ish
            planar quadrilateral (degenerate).
        """
        C = np.asarray(corners, dtype=float)
        if C.shape != (4, 3):
            raise ValueError(f"corners must be 4 points [x, y, z], got shape {C.shape}")
        if not np.all(np.isfinite(C)):
            raise ValueError("corners contain non-finite values")
        _check_coordinates(C, "corners")
        center = C.mean(axis=0)
        up = (C[0] + C[1]) / 2 - (C[3] + C[2]) / 2
        right = (C[1] + C[2]) / 2 - (C[0] + C[3]) / 2
        normal = np.cross(right, up)
        if np.linalg.norm(normal) < 1e-12:
            raise ValueError("corners are degenerate (collinear or coincident)")
        normal /= np.linalg.norm(normal)
        size = float((np.linalg.norm(up) + np.linalg.norm(right)) / 2)
        if not MIN_MARKER_SIZE_M <= size <= MAX_MARKER_SIZE_M:
            raise ValueError(f"corners give a side of {size:g} m; a marker is {MIN_MARKER_SIZE_M:g} to "
                             f"{MAX_MARKER_SIZE_M:g} m")
        upn = up / np.linalg.norm(up)
        return cls(int(id), family, center, size, normal, upn, C.copy())


def _check_coordinates(v: NDArray[np.float64], name: str) -> None:
    """World coordinates beyond :data:`MAX_COORDINATE_M` are refused: squared in the solvers they
    overflow, and LAPACK then prints to stdout (breaking ``--format json``) before failing."""
    if np.any(np.abs(v) > MAX_COORDINATE_M):
        raise ValueError(f"{name} {excerpt(v.tolist())} is more than {MAX_COORDINATE_M:g} m from the origin; "
                         "use a local site frame (subtract a reference point)")


def _vec3(value, name: str) -> NDArray[np.float64]:
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 3 numbers, got {excerpt(value)}") from None
    if v.shape != (3,):
        raise ValueError(f"{name} must be 3 numbers, got {excerpt(value)}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name} contains non-finite values: {excerpt(value)}")
    return v


class SiteMap:
    """The surveyed markers of a site, indexed by ``(family, id)``.

    Parameters
    ----------
    markers : iterable of Marker
    name : str, optional
        A label for reports.

    Raises
    ------
    SiteMapError
        On duplicate ``(family, id)`` or unknown family.
    """

    def __init__(self, markers: Iterable[Marker], name: str = "site") -> None:
        self.name = name
        self._markers: dict[tuple[str, int], Marker] = {}
        families = set(known_families())
        for i, m in enumerate(markers):
            if m.family not in families:
                raise SiteMapError(f"{name}: marker {i + 1} (id {m.id}): unknown family {excerpt(m.family)}")
            if not 0 <= m.id < family_size(m.family):
                raise SiteMapError(f"{name}: marker {i + 1}: id {m.id} is not in {m.family} (its ids are 0 to "
                                   f"{family_size(m.family) - 1})")
            if m.key in self._markers:
                raise SiteMapError(
                    f"{name}: marker {i + 1}: duplicate (family, id) = ({m.family}, {m.id})"
                )
            self._markers[m.key] = m

    def __len__(self) -> int:
        return len(self._markers)

    def __iter__(self) -> Iterator[Marker]:
        return iter(self._markers.values())

    def __contains__(self, key: tuple[str, int]) -> bool:
        return key in self._markers

    def coded_codes(self) -> list[int] | None:
        """The ids of the map's coded targets (the code book a detector decodes against), None when it has none."""
        codes = [m.id for m in self if is_coded(m.family)]
        return codes or None

    def get(self, family: str, id: int) -> Marker | None:
        """The marker ``(family, id)`` or None."""
        return self._markers.get((family, int(id)))

    def marker(self, family: str, id: int) -> Marker:
        """The marker ``(family, id)``; KeyError naming it when the map has none."""
        try:
            return self._markers[(family, int(id))]
        except KeyError:
            raise KeyError(f"the site map has no marker {family} {id}") from None

    @property
    def families(self) -> list[str]:
        """Families present in the map, sorted."""
        return sorted({m.family for m in self})

    @property
    def markers(self) -> list[Marker]:
        """All markers in file order."""
        return list(self._markers.values())

    # ---------------------------------------------------------------- loading
    @classmethod
    def load(cls, path: str | os.PathLike) -> "SiteMap":
        """Load a site map from YAML (``.yaml``/``.yml``) or CSV (``.csv``).

        Raises
        ------
        SiteMapError
            Naming the file and the bad marker (row number and field).
        """
        path = Path(path)
        if path.suffix.lower() == ".csv":
            try:
                text = read_text(path, "site map")
            except FileFormatError as exc:
                raise SiteMapError(str(exc)) from None
            return cls.from_csv_text(text, str(path))
        try:
            data = load_yaml_file(path)
        except FileFormatError as exc:
            raise SiteMapError(str(exc)) from exc
        return cls.from_dict(data, str(path))

    @classmethod
    def from_dict(cls, data: object, source: str = "site map") -> "SiteMap":
        """Build from the parsed YAML structure ``{"markers": [...]}``."""
        if not isinstance(data, dict) or "markers" not in data:
            raise SiteMapError(f"{source}: expected a mapping with a 'markers' list")
        rows = data["markers"]
        if not isinstance(rows, list) or not rows:
            raise SiteMapError(f"{source}: 'markers' must be a non-empty list")
        markers = []
        for i, row in enumerate(rows):
            where = f"{source}: marker {i + 1}"
            if not isinstance(row, dict):
                raise SiteMapError(f"{where}: expected a mapping")
            if "id" in row:
                where += f" (id {excerpt(row['id'], 20, quote=False)})"
            elif "code" in row:
                where += f" (code {excerpt(row['code'], 20, quote=False)})"
            try:
                markers.append(_marker_from_row(row))
            except (ValueError, TypeError, KeyError) as exc:
                raise SiteMapError(f"{where}: {exc}") from exc
        return cls(markers, name=data.get("name", source) if isinstance(data.get("name"), str) else source)

    @classmethod
    def from_csv_text(cls, text: str, source: str = "site map") -> "SiteMap":
        """Parse the CSV form ``id,family,x,y,z,size,nx,ny,nz,ux,uy,uz`` (``#`` comments allowed)."""
        lines = [(n + 1, ln) for n, ln in enumerate(text.splitlines())
                 if ln.strip() and not ln.lstrip().startswith("#")]
        if not lines:
            raise SiteMapError(f"{source}: empty CSV")
        header = csv_header(next(csv_rows([lines[0][1]], source, lines[0][0]))[1], source, lines[0][0])
        missing = [f for f in _CSV_FIELDS if f not in header]
        if missing:
            raise SiteMapError(f"{source}: line {lines[0][0]}: CSV header lacks {', '.join(missing)}")
        markers = []
        seen: dict[tuple[str, int], int] = {}
        for lineno, line in lines[1:]:
            values = [v.strip() for v in next(csv_rows([line], source, lineno))[1]]
            if len(values) != len(header):
                raise SiteMapError(f"{source}: line {lineno}: expected {len(header)} fields, got {len(values)}")
            row = dict(zip(header, values))
            try:
                marker = Marker.from_geometry(
                    _int(row["id"], "id"), row["family"].strip().lower(),
                    [_float(row[k], k) for k in ("x", "y", "z")], _float(row["size"], "size"),
                    [_float(row[k], k) for k in ("nx", "ny", "nz")],
                    [_float(row[k], k) for k in ("ux", "uy", "uz")],
                )
            except ValueError as exc:
                raise SiteMapError(f"{source}: line {lineno} (id {excerpt(row.get('id'), 20, quote=False)}): "
                                   f"{exc}") from exc
            if marker.family not in known_families():
                raise SiteMapError(f"{source}: line {lineno} (id {marker.id}): unknown family {excerpt(marker.family)}")
            if marker.family == CODED_FAMILY and marker.id >= 1 << 24:
                raise SiteMapError(f"{source}: line {lineno}: coded24 id must be below 2^24, got {marker.id}")
            if marker.key in seen:
                raise SiteMapError(
                    f"{source}: line {lineno}: duplicate (family, id) = ({marker.family}, {marker.id}), "
                    f"first on line {seen[marker.key]}"
                )
            seen[marker.key] = lineno
            markers.append(marker)
        return cls(markers, name=source)

    # ----------------------------------------------------------------- saving
    def to_dict(self) -> dict:
        """The YAML structure (every marker with center, size, normal and up)."""
        rows = []
        for m in self:
            rows.append({
                "id": m.id, "family": m.family,
                "center": [float(v) for v in m.center], "size": float(m.size),
                "normal": [float(v) for v in m.normal], "up": [float(v) for v in m.up],
            })
        return {"markers": rows}

    def save(self, path: str | os.PathLike) -> None:
        """Write the map atomically, as CSV if the suffix is ``.csv``, else YAML."""
        path = Path(path)
        if path.suffix.lower() == ".csv":
            buf = io.StringIO()
            w = csv.writer(buf, lineterminator="\n")
            w.writerow(_CSV_FIELDS)
            for m in self:
                w.writerow([m.id, m.family, *(repr(float(v)) for v in m.center), repr(float(m.size)),
                            *(repr(float(v)) for v in m.normal), *(repr(float(v)) for v in m.up)])
            atomic_write_text(path, buf.getvalue())
        else:
            atomic_write_text(path, yaml.safe_dump(self.to_dict(), sort_keys=False))


def _marker_from_row(row: dict) -> Marker:
    if "family" not in row:
        raise ValueError("missing field 'family'")
    family = str(row["family"]).strip().lower()
    if family == CODED_FAMILY and "code" in row:
        from indoorpose.markers.coded_codes import id_from_code_string

        mid = id_from_code_string(str(row["code"]))
        if "id" in row and _int(row["id"], "id") != mid:
            raise ValueError(f"id {row['id']} does not match code {row['code']} (= id {mid})")
    elif "id" not in row:
        raise ValueError("missing field 'id'" + (" (or 'code')" if family == CODED_FAMILY else ""))
    else:
        mid = _int(row["id"], "id")
    if family == CODED_FAMILY and mid >= 1 << 24:
        raise ValueError(f"coded24 id must be below 2^24 = 16777216, got {mid}")
    if family not in known_families():
        raise ValueError(f"unknown family {excerpt(family)} (use an OpenCV dictionary name such as apriltag_36h11)")
    if "corners" in row:
        return Marker.from_corners(mid, family, row["corners"])
    missing = [k for k in ("center", "size", "normal", "up") if k not in row]
    if missing:
        raise ValueError(f"missing field(s) {', '.join(missing)} (or give 'corners')")
    return Marker.from_geometry(mid, family, row["center"], _float(row["size"], "size"), row["normal"], row["up"])


def _float(value, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: not a number: {excerpt(value)}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name}: not finite: {excerpt(value)}")
    return v


def _int(value, name: str) -> int:
    try:
        f = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: not an integer: {excerpt(value)}") from None
    if not math.isfinite(f) or f != int(f) or f < 0:
        raise ValueError(f"{name}: not a non-negative integer: {excerpt(value)}")
    return int(f)
