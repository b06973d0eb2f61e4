"""Recorded sensor streams for ``indoorpose fuse``: CSV files with a header, one measurement per row.

=================  =====================================================  ==========================
file               columns (optional in brackets)                          units
=================  =====================================================  ==========================
odometry           ``t, v, omega [, sigma_v, sigma_omega]``                s, m/s, rad/s
imu                ``t, omega [, sigma]``                                   s, rad/s
uwb                ``t, anchor, range [, sigma]``                           s, id, m
uwb position       ``t, x, y [, sigma]``                                    s, m
visual fixes       ``t, x, y, phi [, sigma_xy, sigma_phi]``                 s, m, rad (ccw from x)
                   or ``indoorpose locate`` CSV + ``t`` (``x_m, y_m``)     s, m
anchors            ``id, x, y, z``                                          m
=================  =====================================================  ==========================

Each stream's time stamps must not go backwards; errors name the file, the line and the field.
"""

from __future__ import annotations

import contextlib
import math
import os

from indoorpose._io import FileFormatError, csv_header, csv_rows, excerpt
from indoorpose._io.text_files import read_text
from indoorpose.measurements import ImuYawRate, PoseFix, PositionFix, UwbRange, WheelOdometry

__all__ = ["read_measurements", "read_anchors", "read_odometry_stream", "read_imu_stream", "read_uwb_stream",
           "read_uwb_positions",
           "read_visual_fixes"]


@contextlib.contextmanager
def _lines(path):
    """The file's lines (line ends kept, for the csv module), read by :func:`read_text`."""
    yield read_text(path, "CSV file").splitlines(keepends=True)


def _rows(path, required: list[str], optional: list[str]):
    src = os.fspath(path)
    with _lines(path) as fh:
        reader = csv_rows(fh, src)
        try:
            header = csv_header(next(reader)[1], src)
        except StopIteration:
            raise FileFormatError(f"{src}: empty file (expected a header: {', '.join(required)})") from None
        missing = [c for c in required if c not in header]
        if missing:
            raise FileFormatError(f"{src}: line 1: missing column(s) {', '.join(missing)} (header {header})")
        for n, row in reader:
            if not row or all(not c.strip() for c in row) or row[0].lstrip().startswith("#"):
                continue
            if len(row) < len(header):
                raise FileFormatError(f"{src}: line {n}: {len(row)} fields, the header has {len(header)}")
            rec = {h: row[i].strip() for i, h in enumerate(header)}
            yield n, {k: rec[k] for k in required + [o for o in optional if o in rec and rec[o] != ""]}


def _num(src: str, n: int, field: str, text: str, nonneg: bool = False) -> float:
    try:
        v = float(text)
    except ValueError:
        raise FileFormatError(f"{src}: line {n}: field {field}: not a number: {excerpt(text)}") from None
    if not math.isfinite(v) or (nonneg and v < 0):
        raise FileFormatError(f"{src}: line {n}: field {field}: must be finite{' and >= 0' if nonneg else ''}, "
                              f"got {text}")
    return v


def _sigma(src: str, n: int, field: str, text: str) -> float:
    """A standard deviation: finite and positive (0 would claim a perfect measurement: an infinite weight that
    makes the filter reject everything that disagrees with it)."""
    v = _num(src, n, field, text)
    if not v > 0:
        raise FileFormatError(f"{src}: line {n}: field {field}: a standard deviation must be positive, got {text} "
                              "(leave the column out for the default)")
    return v


def _timed(path, required, optional):
    src, last = os.fspath(path), -math.inf
    for n, rec in _rows(path, ["t"] + required, optional):
        t = _num(src, n, "t", rec["t"])
        if t < last:
            raise FileFormatError(f"{src}: line {n}: time {t:g} s goes backwards (previous row {last:g} s)")
        last = t
        yield src, n, t, rec


def read_anchors(path) -> dict:
    """``id, x, y, z`` rows -> {id: (x, y, z)}; duplicate ids are refused."""
    src, out = os.fspath(path), {}
    for n, rec in _rows(path, ["id", "x", "y", "z"], []):
        if rec["id"] in out:
            raise FileFormatError(f"{src}: line {n}: anchor {excerpt(rec['id'])} listed twice")
        out[rec["id"]] = tuple(_num(src, n, k, rec[k]) for k in ("x", "y", "z"))
    if not out:
        raise FileFormatError(f"{src}: no anchors")
    return out


def read_odometry_stream(path) -> list[WheelOdometry]:
    """Wheel odometry rows (see the module table)."""
    out = []
    for src, n, t, r in _timed(path, ["v", "omega"], ["sigma_v", "sigma_omega"]):
        kw = {k: _sigma(src, n, k, r[k]) for k in ("sigma_v", "sigma_omega") if k in r}
        out.append(WheelOdometry(t, _num(src, n, "v", r["v"]), _num(src, n, "omega", r["omega"]), **kw))
    return out


def read_imu_stream(path) -> list[ImuYawRate]:
    """IMU yaw-rate rows."""
    out = []
    for src, n, t, r in _timed(path, ["omega"], ["sigma"]):
        kw = {"sigma": _sigma(src, n, "sigma", r["sigma"])} if "sigma" in r else {}
        out.append(ImuYawRate(t, _num(src, n, "omega", r["omega"]), **kw))
    return out


def read_uwb_stream(path, anchors: dict | None = None) -> list[UwbRange]:
    """UWB range rows; with ``anchors``, a range from an anchor not in it is refused with its line."""
    out = []
    for src, n, t, r in _timed(path, ["anchor", "range"], ["sigma"]):
        if anchors is not None and r["anchor"] not in anchors:
            raise FileFormatError(f"{src}: line {n}: field anchor: unknown anchor {excerpt(r['anchor'])} "
                                  f"(known: {', '.join(sorted(anchors))})")
        kw = {"sigma": _sigma(src, n, "sigma", r["sigma"])} if "sigma" in r else {}
        out.append(UwbRange(t, r["anchor"], _num(src, n, "range", r["range"], True), **kw))
    return out


def read_uwb_positions(path) -> list[PositionFix]:
    """UWB position rows (the module's own solution)."""
    out = []
    for src, n, t, r in _timed(path, ["x", "y"], ["sigma"]):
        s = _sigma(src, n, "sigma", r["sigma"]) if "sigma" in r else 0.1
        out.append(PositionFix(t, (_num(src, n, "x", r["x"]), _num(src, n, "y", r["y"])),
                               ((s * s, 0.0), (0.0, s * s)), "uwb position"))
    return out


def read_visual_fixes(path) -> list:
    """Visual fix rows: ``t,x,y,phi[,sigma_xy,sigma_phi]`` pose fixes, or position fixes.

    ``indoorpose locate --format csv`` output is accepted too once a ``t`` column is added: its
    ``x_m, y_m`` (and ``std_x_m, std_y_m``) become position fixes (a camera's photogrammetric
    angles are not the robot's heading), and rows whose ``status`` is not ``ok`` are skipped.
    """
    src = os.fspath(path)
    with _lines(path) as fh:
        header = csv_header(next(csv_rows(fh, src), (1, []))[1], src)
    if "x_m" in header:
        out = []
        for src, n, t, r in _timed(path, ["x_m", "y_m"], ["std_x_m", "std_y_m", "status"]):
            if r.get("status", "ok") != "ok" or r["x_m"] == "":
                continue
            sx = _sigma(src, n, "std_x_m", r["std_x_m"]) if r.get("std_x_m") else 0.02
            sy = _sigma(src, n, "std_y_m", r["std_y_m"]) if r.get("std_y_m") else 0.02
            out.append(PositionFix(t, (_num(src, n, "x_m", r["x_m"]), _num(src, n, "y_m", r["y_m"])),
                                   ((sx * sx, 0.0), (0.0, sy * sy)), "visual"))
        return out
    poses: list[PoseFix] = []
    for src, n, t, r in _timed(path, ["x", "y", "phi"], ["sigma_xy", "sigma_phi"]):
        sxy = _sigma(src, n, "sigma_xy", r["sigma_xy"]) if "sigma_xy" in r else 0.02
        sph = _sigma(src, n, "sigma_phi", r["sigma_phi"]) if "sigma_phi" in r else 0.03
        pose = (_num(src, n, "x", r["x"]), _num(src, n, "y", r["y"]), _num(src, n, "phi", r["phi"]))
        poses.append(PoseFix(t, pose, ((sxy ** 2, 0, 0), (0, sxy ** 2, 0), (0, 0, sph ** 2)), "visual"))
    return poses


def read_measurements(*, odometry=None, imu=None, uwb=None, anchors: dict | None = None, uwb_position=None,
                      fixes=None) -> list:
    """Every stream given (paths or None), merged and sorted by time.

    Raises
    ------
    ValueError
        UWB ranges without anchors, or no measurement at all.
    """
    if uwb and not anchors:
        raise ValueError("--uwb needs --anchors (id,x,y,z)")
    meas: list = []
    for path, read in ((odometry, read_odometry_stream), (imu, read_imu_stream), (uwb_position, read_uwb_positions),
                       (fixes, read_visual_fixes)):
        if path:
            meas += read(path)
    if uwb:
        meas += read_uwb_stream(uwb, anchors)
    if not meas:
        raise ValueError("no measurements: give at least one of --odometry, --imu, --uwb, --uwb-position, --fixes")
    meas.sort(key=lambda m: float(m.t))
    return meas
