"""The hostile-input and fault cases of issues 19 (items 1-10) and 33 (items 33.1-33.13), run against a source
tree, as a table.

Not a speed benchmark: each case builds its inputs in a temporary folder, runs one ``indoorpose``
command in a child process (memory capped at 4 GB, 60 s timeout) and reports what happened - exit
status, signal, traceback, peak memory, and for silent wrong answers what the output holds - and
whether that is safe. ``--src`` runs the commands from another checkout's ``src`` folder, so one
table shows a commit before the reliability work and the current code side by side::

    git worktree add /tmp/before 98760bf
    python benchmarks/robustness_cases.py --src /tmp/before/src --json before.json
    python benchmarks/robustness_cases.py --json after.json
    python benchmarks/robustness_cases.py --compare before.json after.json

Inputs are made by the current code (renders, bombs, broken archives).
"""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import tempfile
import time
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _util import parser, table, write_json  # noqa: E402

MEM_CAP = 4 * 1024**3


@dataclass
class Run:
    rc: int | None
    signal: int | None
    timed_out: bool
    seconds: float
    peak_mb: float
    out: str
    err: str


class Runner:
    def __init__(self, src: str | None, root: Path):
        self.env = dict(os.environ)
        if src:
            self.env["PYTHONPATH"] = os.path.abspath(src)
        self.env["OMP_NUM_THREADS"] = "1"
        self.root = root

    def start(self, args, cwd, limit_fsize=None):
        def pre():
            signal.signal(signal.SIGINT, signal.SIG_DFL)  # as from a terminal, also when run in the background
            resource.setrlimit(resource.RLIMIT_AS, (MEM_CAP, MEM_CAP))
            if limit_fsize:
                signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
                resource.setrlimit(resource.RLIMIT_FSIZE, (limit_fsize, limit_fsize))

        out = open(cwd / ".stdout", "w+")
        err = open(cwd / ".stderr", "w+")
        p = subprocess.Popen([sys.executable, "-m", "indoorpose.cli.main", *map(str, args)], cwd=cwd,
                             stdout=out, stderr=err, env=self.env, preexec_fn=pre)
        p._files = (out, err)
        p._t0 = time.perf_counter()
        return p

    def finish(self, p, timeout=60.0) -> Run:
        timed_out = False
        while True:
            pid, status, ru = os.wait4(p.pid, os.WNOHANG)
            if pid:
                break
            if time.perf_counter() - p._t0 > timeout:
                p.kill()
                timed_out = True
                pid, status, ru = os.wait4(p.pid, 0)
                break
            time.sleep(0.02)
        p.returncode = 0  # reaped here; keep Popen from waiting again
        secs = time.perf_counter() - p._t0
        out, err = p._files
        out.seek(0)
        err.seek(0)
        o, e = out.read(), err.read()
        out.close()
        err.close()
        sig = os.WTERMSIG(status) if os.WIFSIGNALED(status) else None
        rc = os.WEXITSTATUS(status) if os.WIFEXITED(status) else None
        return Run(rc, sig, timed_out, secs, ru.ru_maxrss / 1024, o, e)

    def run(self, args, cwd, timeout=60.0, limit_fsize=None) -> Run:
        return self.finish(self.start(args, cwd, limit_fsize), timeout)



def _blurred_noise(rng) -> "np.ndarray":
    """A 128 x 96 image of blurred uniform noise (a photo with no pattern in it)."""
    return cv2.GaussianBlur(rng.integers(0, 255, (96, 128), np.uint8), (7, 7), 2)

def describe(r: Run) -> str:
    """One short line: what the user saw."""
    if r.timed_out:
        return f"hang (killed after {r.seconds:.0f} s)"
    if r.signal is not None:
        return f"crash: signal {r.signal} ({signal.Signals(r.signal).name})"
    lines = [ln for ln in r.err.splitlines() if ln.strip()]
    if "Traceback" in r.err or "MemoryError" in r.err:
        last = next((ln for ln in reversed(lines) if not ln.startswith(" ") and "internal error" not in ln), "")
        return f"traceback, exit {r.rc}: {last[:70]}"
    msg = next((ln for ln in reversed(lines) if "error" in ln.lower()), lines[-1] if lines else "")
    msg = msg.replace("indoorpose ", "")
    return f"exit {r.rc}" + (f": {msg[:90]}" if msg else "")


# ----------------------------------------------------------------------------- inputs


def _walk(d: Path, n_files=60):
    """12 rendered walk frames as ``n_files`` files (links after the first 12), the site and the camera."""
    from indoorpose.sim.sequences import bc129_walk

    site, cam, frames = bc129_walk(12, np.random.default_rng(4))
    site.save(d / "site.yaml")
    cam.save(d / "cam.yaml")
    (d / "frames").mkdir()
    for k in range(n_files):
        if k < 12:
            cv2.imwrite(str(d / "frames" / f"{k:05d}.png"), frames[k].image)
        else:
            os.symlink(f"{k % 12:05d}.png", d / "frames" / f"{k:05d}.png")
    return site, cam


def _survey_inputs(R, d):
    r = R.run(["simulate", "survey", "--out", "sv", "--scale", "0.3", "--overview", "8", "--close", "16"], d, 120)
    if r.rc != 0:
        raise RuntimeError("simulate survey failed: " + describe(r))


def _wait_for_output(d: Path, prefix: str, min_bytes: int, timeout: float = 120.0) -> None:
    """Until a temporary file of the output (any naming) holds ``min_bytes``."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        for f in d.iterdir():
            if f.name.startswith(prefix) and f.name.endswith(".tmp") and f.stat().st_size >= min_bytes:
                return
        time.sleep(0.05)


def _track(d, out, extra=()):
    return ["track", d / "frames", "--map", d / "site.yaml", "--camera", d / "cam.yaml", "--out", out, "--fps", "30",
            "--full-every", "1", *extra]


def _png_bomb(path, w, h):
    import struct

    raw = zlib.compress(b"".join(b"\x00" + bytes(w) for _ in range(h)), 9)

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0))
                     + chunk(b"IDAT", raw) + chunk(b"IEND", b""))


def _jpeg_claiming(path, w, h):
    ok, buf = cv2.imencode(".jpg", np.full((64, 64), 128, np.uint8))
    b = bytearray(buf.tobytes())
    i = b.find(b"\xff\xc0")
    b[i + 5:i + 9] = bytes([h >> 8, h & 255, w >> 8, w & 255])
    path.write_bytes(bytes(b))


def _alias_bomb(path):
    lines = ['a0: &a0 ["x","x","x","x","x","x","x","x","x"]']
    for k in range(1, 9):
        lines.append(f"a{k}: &a{k} [" + ",".join([f"*a{k - 1}"] * 9) + "]")
    lines.append("markers:\n- {id: 1, family: apriltag_36h11, center: *a8, size: 0.1, normal: [0,1,0], up: [0,0,1]}")
    path.write_text("\n".join(lines) + "\n")


def _tour(d: Path, name="tour.npz", truth_nan=False):
    rng = np.random.default_rng(3)
    T = 60
    odo = np.column_stack([np.linspace(0, 30, T), np.zeros(T), np.zeros(T)])
    feats = rng.uniform(0.2, 0.8, (T, 16, 3))
    arrays = {"odometry": odo, "features": feats}
    if truth_nan:
        truth = odo.copy()
        truth[10] = np.nan
        arrays["truth"] = truth
    np.savez(d / name, **arrays)


def _cam(d, text="fx: 1255\nfy: 1255\ncx: 640\ncy: 360\nwidth: 1280\nheight: 720\n"):
    (d / "cam.yaml").write_text(text)


# ----------------------------------------------------------------------------- cases


@dataclass
class Case:
    item: int | str
    name: str
    go: Callable[[Runner, Path], tuple[str, bool]]  # (what happened, safe?)


CASES: list[Case] = []


def case(item, name):
    def deco(fn):
        CASES.append(Case(item, name, fn))
        return fn
    return deco


def refused(r: Run, max_mb=1000.0) -> tuple[str, bool]:
    """A bad input must give exit 2, a message, no traceback, bounded memory."""
    ok = r.rc == 2 and "Traceback" not in r.err and not r.timed_out and r.peak_mb < max_mb
    return f"{describe(r)} [{r.peak_mb:.0f} MB]", ok


@case(1, "two `track` runs writing one --out")
def _(R, d):
    _walk(d)
    out = d / "s.tum"
    ps = [R.start(_track(d, out), d) for _ in range(2)]
    runs = [R.finish(p, 300) for p in ps]
    rows = [ln for ln in out.read_text().splitlines() if ln and not ln.startswith("#")] if out.exists() else []
    stamps = [float(r.split()[0]) for r in rows if len(r.split()) == 8]
    whole = len(rows) == 60 and len(stamps) == 60 and stamps == sorted(stamps) and len(set(stamps)) == 60
    both = [r.rc for r in runs] == [0, 0]
    return (f"exits {[r.rc for r in runs]}; file {len(rows)} rows, " + ("whole" if whole else "torn/merged")), \
        whole and both


@case(2, "Ctrl-C in `track` over a complete file")
def _(R, d):
    _walk(d, 600)
    out = d / "t.tum"
    out.write_text("# complete earlier run\n")
    p = R.start(_track(d, out), d)
    _wait_for_output(d, ".t.tum", 500)
    os.kill(p.pid, signal.SIGINT)
    r = R.finish(p, 120)
    kept = out.read_text() == "# complete earlier run\n"
    partial = (d / "t.tum.partial").exists()
    return f"exit {r.rc}; old file {'kept' if kept else 'replaced'}; partial {'named' if partial else 'not kept'}", kept


@case(2, "SIGKILL in `track`, then a new run")
def _(R, d):
    _walk(d, 600)
    out = d / "t.tum"
    p = R.start(_track(d, out), d)
    _wait_for_output(d, ".t.tum", 500)
    os.kill(p.pid, signal.SIGKILL)
    R.finish(p, 60)
    stale = [f.name for f in d.iterdir() if f.name.startswith(".t.tum") and f.name.endswith("tmp")]
    R.run(_track(d, out, ["--end", "0.2"]), d, 300)
    left = [f.name for f in d.iterdir() if f.name.startswith(".t.tum") and f.name.endswith("tmp")]
    return f"{len(stale)} temp file(s) after the kill, {len(left)} after the next run", not left


@case(2, "Ctrl-C in `locate` (table)")
def _(R, d):
    _walk(d, 1800)  # a minute or more of work; the signal comes after 10 s
    p = R.start(["locate", d / "frames", "--map", d / "site.yaml", "--camera", d / "cam.yaml"], d)
    time.sleep(10)
    os.kill(p.pid, signal.SIGINT)
    r = R.finish(p, 60)
    rows = [ln for ln in r.out.splitlines() if ".png" in ln]
    return f"exit {r.rc}; {len(rows)} rows printed", r.rc == 130 and 0 < len(rows) < 1800


@case(3, "YAML alias bomb as --map (424 bytes)")
def _(R, d):
    _alias_bomb(d / "bomb.yaml")
    _cam(d)
    cv2.imwrite(str(d / "a.png"), np.full((720, 1280), 128, np.uint8))
    r = R.run(["locate", "a.png", "--map", "bomb.yaml", "--camera", "cam.yaml"], d)
    what, ok = refused(r, 400)
    return f"{what}, stderr {len(r.err) / 1024:.0f} kB", ok and len(r.err) < 10_000


for shape in ((1, 1), (2, 2), (1, 100)):
    @case(4, f"`detect` on a {shape[1]}x{shape[0]} PNG")
    def _(R, d, shape=shape):
        cv2.imwrite(str(d / "t.png"), np.zeros(shape, np.uint8))
        r = R.run(["detect", "t.png"], d)
        return describe(r), r.signal is None and r.rc == 1 and "Traceback" not in r.err


@case(4, "`detect --family coded24` on a 1x1 PNG")
def _(R, d):
    cv2.imwrite(str(d / "t.png"), np.zeros((1, 1), np.uint8))
    r = R.run(["detect", "t.png", "--family", "coded24"], d)
    return describe(r), r.signal is None and r.rc == 1 and "Traceback" not in r.err


@case(5, "`detect` on a 20000x20000 PNG bomb")
def _(R, d):
    _png_bomb(d / "b.png", 20000, 20000)
    r = R.run(["detect", "b.png"], d)
    return f"{describe(r)} [{r.peak_mb:.0f} MB]", r.rc == 1 and r.peak_mb < 500 and "Traceback" not in r.err


@case(5, "`calibrate` with a PNG bomb")
def _(R, d):
    (d / "imgs").mkdir()
    _png_bomb(d / "imgs" / "b.png", 20000, 20000)
    r = R.run(["calibrate", "imgs", "--size", "9x6", "--square", "0.025", "--out", "c.yaml"], d)
    return refused(r, 500)


@case(5, "`omniview features` with a PNG bomb")
def _(R, d):
    (d / "imgs").mkdir()
    _png_bomb(d / "imgs" / "b.png", 20000, 20000)
    (d / "omni.yaml").write_text("omni:\n  cx: 320\n  cy: 240\n  r_inner: 60\n  r_outer: 200\n")
    (d / "odo.csv").write_text("x,y,phi\n0,0,0\n")
    r = R.run(["omniview", "features", "imgs", "--camera", "omni.yaml", "--odometry", "odo.csv", "--out", "t.npz"], d)
    return f"{describe(r)} [{r.peak_mb:.0f} MB]", r.peak_mb < 500 and "Traceback" not in r.err and r.signal is None


@case(5, "`detect` on a JPEG claiming 20000x20000")
def _(R, d):
    _jpeg_claiming(d / "b.jpg", 20000, 20000)
    r = R.run(["detect", "b.jpg"], d)
    return f"{describe(r)} [{r.peak_mb:.0f} MB]", r.rc == 1 and r.peak_mb < 500


@case(6, "`track --out` = its camera file")
def _(R, d):
    _walk(d)
    before = (d / "cam.yaml").read_text()
    r = R.run(_track(d, d / "cam.yaml", ["--format", "tum"]), d, 300)
    return describe(r), (d / "cam.yaml").read_text() == before and r.rc == 2


@case(6, "`evaluate --json` = the truth")
def _(R, d):
    (d / "t.tum").write_text("0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n")
    (d / "e.tum").write_text("0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n")
    r = R.run(["evaluate", "e.tum", "--truth", "t.tum", "--json", "t.tum"], d)
    return describe(r), (d / "t.tum").read_text().startswith("0 0 0") and r.rc == 2


@case(6, "`odometry --out` = the pulse log")
def _(R, d):
    (d / "p.txt").write_text("f\n0 0 0.0\nf\n100 -100 1.0\n")
    r = R.run(["odometry", "p.txt", "--out", "p.txt"], d)
    return describe(r), (d / "p.txt").read_text().startswith("f\n") and r.rc == 2


@case(6, "`fuse --out` = the odometry stream")
def _(R, d):
    (d / "o.csv").write_text("t,v,omega\n0,0.1,0\n1,0.1,0\n")
    r = R.run(["fuse", "--odometry", "o.csv", "--start", "0,0,0", "--out", "o.csv"], d)
    return describe(r), (d / "o.csv").read_text().startswith("t,v") and r.rc == 2


@case(6, "`--out` through a symlink")
def _(R, d):
    (d / "p.txt").write_text("f\n0 0 0.0\nf\n100 -100 1.0\n")
    (d / "real.tum").write_text("")
    os.symlink("real.tum", d / "link.tum")
    r = R.run(["odometry", "p.txt", "--out", "link.tum"], d)
    ok = (d / "link.tum").is_symlink() and (d / "real.tum").read_text().count("\n") > 1
    return f"exit {r.rc}; link {'kept, target written' if ok else 'replaced by a file'}", ok


@case(6, "`--out` a fifo (not a regular file)")
def _(R, d):
    (d / "p.txt").write_text("f\n0 0 0.0\nf\n100 -100 1.0\n")
    os.mkfifo(d / "pipe")
    r = R.run(["odometry", "p.txt", "--out", "pipe"], d)
    import stat

    still = stat.S_ISFIFO(os.lstat(d / "pipe").st_mode)
    return describe(r), still and r.rc == 2


@case(7, "`drive` with a command at 1e300 s")
def _(R, d):
    (d / "c.txt").write_text("0 f\n1e300 s\n")
    r = R.run(["drive", "c.txt", "--sim"], d, timeout=20)
    return refused(r)


@case(7, "`markers apriltag --ids 0-99999999999`")
def _(R, d):
    r = R.run(["markers", "apriltag", "--ids", "0-99999999999", "--size", "0.1", "--out", "x.pdf"], d)
    return refused(r)


@case(7, "`markers coded --px-per-m 1e7`")
def _(R, d):
    r = R.run(["markers", "coded", "5", "--diameter", "0.2", "--px-per-m", "1e7", "--out", "cx"], d)
    return refused(r)


def _camera_text(cam, **change) -> str:
    fields = {"fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy, "dist": list(cam.dist), "width": cam.width,
              "height": cam.height}
    fields.update(change)
    return "".join(f"{k}: {v}\n" for k, v in fields.items())


@case(8, "camera file with `fx:` twice")
def _(R, d):
    site, cam = _walk(d, 1)
    (d / "cam.yaml").write_text(_camera_text(cam) + f"fx: {cam.fx * 0.7}\n")  # the second, wrong, fx wins
    return refused(R.run(["locate", "frames/00000.png", "--map", "site.yaml", "--camera", "cam.yaml"], d))


for label, data in (("skew", "1255, 3, 640, 0, 1255, 360, 0, 0, "
                             "1"), ("K[2,2] = 2", "1255, 0, 640, 0, 1255, 360, 0, 0, 2")):
    @case(8, f"OpenCV camera matrix with {label}")
    def _(R, d, data=data):
        site, cam = _walk(d, 1)
        data = data.replace("1255", str(cam.fx)).replace("640", str(cam.cx)).replace("360", str(cam.cy))
        (d / "cam.yaml").write_text(f"camera_matrix:\n  rows: 3\n  cols: 3\n  data: [{data}]\n"
                                    f"distortion_coefficients:\n  rows: 1\n  cols: {len(cam.dist)}\n"
                                    f"  data: {list(cam.dist)}\nimage_width: {cam.width}\nimage_height: {cam.height}\n")
        return refused(R.run(["locate", "frames/00000.png", "--map", "site.yaml", "--camera", "cam.yaml"], d))


@case(8, "camera file with `width: true`")
def _(R, d):
    site, cam = _walk(d, 1)
    (d / "cam.yaml").write_text(_camera_text(cam, width="true"))
    return refused(R.run(["locate", "frames/00000.png", "--map", "site.yaml", "--camera", "cam.yaml"], d))


@case(8, "site-map CSV with column `x` twice")
def _(R, d):
    site, cam = _walk(d, 1)
    site.save(d / "site.csv")
    lines = (d / "site.csv").read_text().splitlines()
    head = next(i for i, ln in enumerate(lines) if ln.startswith("id,"))
    lines[head] += ",x"
    lines[head + 1:] = [ln + (",9.5" if ln and not ln.startswith("#") else "") for ln in lines[head + 1:]]
    (d / "site.csv").write_text("\n".join(lines) + "\n")
    return refused(R.run(["locate", "frames/00000.png", "--map", "site.csv", "--camera", "cam.yaml"], d))


@case(8, "`odometry` on a log with a `nan` time")
def _(R, d):
    (d / "p.txt").write_text("f\n0 0 0.0\nf\n100 -100 nan\ns\n200 -200 2.0\n")
    r = R.run(["odometry", "p.txt", "--out", "t.tum"], d)
    wrote_nan = (d / "t.tum").exists() and "nan" in (d / "t.tum").read_text()
    what, ok = refused(r)
    return what + ("; TUM file holds nan" if wrote_nan else ""), ok and not wrote_nan


@case(8, "`fuse --gate nan`")
def _(R, d):
    (d / "o.csv").write_text("t,v,omega\n0,0.1,0\n1,0.1,0\n")
    return refused(R.run(["fuse", "--odometry", "o.csv", "--start", "0,0,0", "--gate", "nan", "--out", "t.tum"], d))


@case(8, "tour truth with one NaN row")
def _(R, d):
    _tour(d, "teach.npz")
    _tour(d, "run.npz", truth_nan=True)
    R.run(["omniview", "teach", "teach.npz", "--out", "g.npz"], d)
    r = R.run(["omniview", "localize", "run.npz", "--graph", "g.npz", "--samples", "300", "--grounded", "20",
               "--out", "e.csv"], d)
    table_rows = [ln for ln in r.out.splitlines() if ln.strip()[:2].isdigit()]
    nan = any("nan" in ln.lower() for ln in table_rows)
    return f"exit {r.rc}; summary {'NaN' if nan else 'finite'}", r.rc == 0 and not nan and bool(table_rows)


@case(8, "16-bit PNG holding 12-bit data")
def _(R, d):
    dic = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    img = np.full((400, 600), 230, np.uint8)
    for k, x0 in enumerate((60, 340)):
        img[100:300, x0:x0 + 200] = cv2.aruco.generateImageMarker(dic, 7 + k, 200, borderBits=1) // 2 + 20
    cv2.imwrite(str(d / "a.png"), img.astype(np.uint16) * 16)
    r = R.run(["detect", "a.png", "--format", "json"], d)
    n = r.out.count('"id"')
    return f"exit {r.rc}; {n} of 2 tags found", n == 2


@case(9, "site-map CSV with a 200 kB field")
def _(R, d):
    _walk(d)
    (d / "site.csv").write_text("id,family,x,y,z,size,nx,ny,nz,ux,uy,uz\n1,apriltag_36h11," + "9" * 200_000
                                + ",0,1,0.1,0,1,0,0,0,1\n")
    what, ok = refused(R.run(["locate", "frames/00000.png", "--map", "site.csv", "--camera", "cam.yaml"], d))
    return what, ok


for label, make in (("empty", lambda p: p.write_bytes(b"")),
                    ("truncated", lambda p: (np.savez(p, odometry=np.zeros((3, 3)), features=np.zeros((3, 4, 3))),
                                             p.write_bytes(p.read_bytes()[:300]))),
                    ("plain .npy", lambda p: (np.save(str(p) + ".npy", np.zeros((3, 3))),
                                              os.replace(str(p) + ".npy", p)))):
    @case(9, f"{label} tour file")
    def _(R, d, make=make):
        make(d / "t.npz")
        return refused(R.run(["omniview", "teach", "t.npz", "--out", "g.npz"], d))


@case(9, "retrieval database with a changed sidecar")
def _(R, d):
    rng = np.random.default_rng(0)
    (d / "imgs").mkdir()
    for k in range(4):
        cv2.imwrite(str(d / "imgs" / f"{k}.png"), _blurred_noise(rng))
    R.run(["retrieval", "index", "imgs", "--out", "db.npz"], d)
    meta = json.loads((d / "db.npz.json").read_text())
    meta["names"] = meta["names"][:2]
    meta["config"]["colour"] = "blue"
    (d / "db.npz.json").write_text(json.dumps(meta))
    return refused(R.run(["retrieval", "query", "imgs/0.png", "--db", "db.npz"], d))


@case(9, "JSON lines nested 100k deep (`evaluate`)")
def _(R, d):
    (d / "deep.jsonl").write_text("[" * 100_000 + "]" * 100_000 + "\n")
    (d / "t.tum").write_text("0 0 0 0 0 0 0 1\n")
    return refused(R.run(["evaluate", "deep.jsonl", "--truth", "t.tum"], d))


for args in (["--size", "2x2", "--square", "0.025"], ["--size", "9x6", "--square", "1e300"]):
    @case(9, "`calibrate " + " ".join(args) + "`")
    def _(R, d, args=args):
        R.run(["simulate", "boards", "--n", "8", "--out", "b"], d)
        return refused(R.run(["calibrate", "b", *args, "--out", "c.yaml"], d))


@case(9, "`survey --size 1e300`")
def _(R, d):
    _survey_inputs(R, d)
    return refused(R.run(["survey", "sv/photos", "--camera", "sv/camera.yaml", "--control", "sv/control.yaml",
                          "--size", "1e300", "--out", "s.yaml"], d, 300))


@case(9, "`calibrate` with a 1x1 first image")
def _(R, d):
    R.run(["simulate", "boards", "--n", "8", "--out", "b"], d)
    cv2.imwrite(str(d / "b" / "a_tiny.png"), np.zeros((1, 1), np.uint8))
    r = R.run(["calibrate", "b", "--size", "9x6", "--square", "0.025", "--out", "c.yaml"], d, timeout=120)
    return describe(r), r.rc == 0 and "a_tiny.png" in r.err


@case(9, "`retrieval index` with a 1x1 first image")
def _(R, d):
    rng = np.random.default_rng(0)
    (d / "imgs").mkdir()
    cv2.imwrite(str(d / "imgs" / "0_tiny.png"), np.zeros((1, 1), np.uint8))
    for k in range(1, 4):
        cv2.imwrite(str(d / "imgs" / f"{k}.png"), _blurred_noise(rng))
    r = R.run(["retrieval", "index", "imgs", "--out", "db.npz"], d)
    return describe(r), r.rc in (0, 1) and (d / "db.npz").exists() and "Traceback" not in r.err


for method in ("resection", "ls"):
    @case(9, "seen marker at 1e308 m, " + ("`locate` json" if method == "resection" else "`--method ls`"))
    def _(R, d, method=method):
        import yaml

        _walk(d, 1)
        site = yaml.safe_load((d / "site.yaml").read_text())
        site["markers"][0]["center"][0] = 1e308
        (d / "big.yaml").write_text(yaml.safe_dump(site))
        r = R.run(["locate", "frames/00000.png", "--map", "big.yaml", "--camera", "cam.yaml", "--format", "json",
                   "--method", method], d)
        clean = all(ln.startswith("{") for ln in r.out.splitlines() if ln.strip())
        located = '"status": "ok"' in r.out
        what, ok = refused(r)
        return (f"{what}; stdout "
                f"{'JSON only' if clean else 'holds non-JSON'}" + ("; pose reported ok" if located else ""),
                ok and clean and "big.yaml" in r.err)


@case(10, "`survey` into a missing folder")
def _(R, d):
    _survey_inputs(R, d)
    r = R.run(["survey", "sv/photos", "--camera", "sv/camera.yaml", "--control", "sv/control.yaml", "--size", "0.10",
               "--out", "nowhere/s.yaml"], d, timeout=300)
    what, ok = refused(r)
    return f"{what} after {r.seconds:.1f} s", ok and r.seconds < 10 and ".tmp" not in r.err


@case(10, "`calibrate` into a missing folder")
def _(R, d):
    R.run(["simulate", "boards", "--n", "8", "--out", "b"], d)
    r = R.run(["calibrate", "b", "--size", "9x6", "--square", "0.025", "--out", "nowhere/c.yaml"], d, timeout=120)
    what, ok = refused(r)
    return f"{what} after {r.seconds:.1f} s", ok and r.seconds < 10 and ".tmp" not in r.err


@case(10, "non-UTF-8 bytes in a pulse log")
def _(R, d):
    (d / "p.txt").write_bytes(b"f\n0 0\n\xff\xfe\n")
    what, ok = refused(R.run(["odometry", "p.txt"], d))
    return what, ok and "p.txt" in what


@case(10, "zero quaternion in a TUM truth")
def _(R, d):
    (d / "t.tum").write_text("0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 0\n")
    (d / "e.tum").write_text("0 0 0 0 0 0 0 1\n")
    what, ok = refused(R.run(["evaluate", "e.tum", "--truth", "t.tum"], d))
    return what, ok and "t.tum" in what


@case(10, "full disk during `track` (RLIMIT_FSIZE)")
def _(R, d):
    _walk(d)
    (d / "t.jsonl").write_text("previous\n")
    r = R.run(_track(d, d / "t.jsonl"), d, 300, limit_fsize=20_000)
    kept = (d / "t.jsonl").read_text() == "previous\n"
    what, ok = refused(r)
    return f"{what}; old file {'kept' if kept else 'lost'}", ok and kept and "t.jsonl" in r.err


# ----------------------------------------------------------------------------- issue 33: data loss


def _tree(d: Path) -> dict[str, bytes]:
    """Every file below ``d`` (names relative to it) with its bytes, the benchmark's own files left out."""
    return {str(f.relative_to(d)): f.read_bytes() for f in sorted(d.rglob("*"))
            if f.is_file() and not f.name.startswith(".std")}


def _keeps(before: dict[str, bytes], after: dict[str, bytes]) -> tuple[int, int]:
    """(files of ``before`` gone or changed, files of ``before``)."""
    return sum(after.get(k) != v for k, v in before.items()), len(before)


def _bag_out(R, d, out, extra=(), cwd=None):
    return R.run(_track(d, out, ["--out-format", "bag", *extra]), cwd or d, 300)


@case("33.1", "bag --out DIR over a user's folder")
def _(R, d):
    _walk(d, 12)
    (d / "keep").mkdir()
    (d / "keep" / "notes.txt").write_text("mine\n")
    r = _bag_out(R, d, d / "keep")
    gone = not (d / "keep" / "notes.txt").exists()
    return f"{describe(r)}; notes.txt {'DELETED' if gone else 'kept'}", r.rc == 2 and not gone


@case("33.1", "bag --out . (the working folder)")
def _(R, d):
    _walk(d, 12)
    before = _tree(d)
    r = _bag_out(R, d, ".")
    lost, n = _keeps(before, _tree(d))
    return f"{describe(r)}; {lost} of {n} files lost", r.rc == 2 and lost == 0


@case("33.1", "bag --out = the input image folder")
def _(R, d):
    _walk(d, 12)
    before = _tree(d)
    r = _bag_out(R, d, d / "frames")
    lost, n = _keeps(before, _tree(d))
    return f"{describe(r)}; {lost} of {n} files lost", r.rc == 2 and lost == 0


@case("33.1", "bag --out = the input bag folder")
def _(R, d):
    R.run(["simulate", "walk", "--out", "w", "--frames", "6", "--bag", "--quiet"], d, 120)
    before = _tree(d / "w" / "bag")
    r = R.run(["track", "w/bag", "--topic", "/camera/image_raw", "--map", "w/site.yaml", "--out", "w/bag",
               "--out-format", "bag", "--quiet"], d, 120)
    lost, n = _keeps(before, _tree(d / "w" / "bag"))
    return f"{describe(r)}; {lost} of {n} bag files changed", r.rc == 2 and lost == 0 and n > 0


@case("33.1", "bag --out DIR over a user's folder, --window")
def _(R, d):
    _walk(d, 12)
    (d / "keep").mkdir()
    (d / "keep" / "notes.txt").write_text("mine\n")
    r = _bag_out(R, d, d / "keep", ["--window", "0.2", "--workers", "1"])
    gone = not (d / "keep" / "notes.txt").exists()
    return f"{describe(r)}; notes.txt {'DELETED' if gone else 'kept'}", r.rc == 2 and not gone


@case("33.1", "bag --out over an earlier bag: replaced whole")
def _(R, d):
    _walk(d, 12)
    r1 = _bag_out(R, d, d / "run", ["--end", "0.1"])
    r2 = _bag_out(R, d, d / "run")
    names = sorted(f.name for f in (d / "run").iterdir()) if (d / "run").is_dir() else []
    meta = (d / "run" / "metadata.yaml").read_text() if "metadata.yaml" in names else ""
    import re

    counts = [int(m) for m in re.findall(r"message_count: (\d+)", meta)]
    whole = r1.rc == 0 and r2.rc == 0 and len(names) == 2 and counts and max(counts) >= 12
    return f"exits {r1.rc}, {r2.rc}; bag holds {names}, max topic count {max(counts) if counts else 0}", bool(whole)


@case("33.1", "Ctrl-C in a bag run beside a user's NAME.partial/")
def _(R, d):
    _walk(d, 600)
    (d / "run.partial").mkdir()
    (d / "run.partial" / "notes.txt").write_text("mine\n")
    p = R.start(_track(d, d / "run", ["--out-format", "bag"]), d)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 120 and "frame" not in (d / ".stderr").read_text():
        time.sleep(0.2)
    time.sleep(3)
    os.kill(p.pid, signal.SIGINT)
    r = R.finish(p, 120)
    kept = (d / "run.partial" / "notes.txt").exists()
    other = sorted(f.name for f in d.iterdir() if f.name.startswith("run.partial") and f.name != "run.partial")
    return f"exit {r.rc}; user's run.partial/ {'kept' if kept else 'DELETED'}; partial bag in {other}", \
        r.rc == 130 and kept


# ----------------------------------------------------------------------------- issue 33: outputs over inputs


def _photos_case(R, d, option):
    _survey_inputs(R, d)
    first = sorted((d / "sv" / "photos").iterdir())[0]
    before = first.read_bytes()
    args = ["survey", "sv/photos", "--camera", "sv/camera.yaml", "--control", "sv/control.yaml", "--size", "0.10",
            "--out", "s.yaml"]
    if option == "--out":
        args[-1] = str(first)
    else:
        args += [option, str(first)]
    r = R.run(args, d, 300)
    same = first.read_bytes() == before
    return f"{describe(r)}; {first.name} {'kept' if same else 'OVERWRITTEN'}", r.rc == 2 and same


@case("33.2", "survey --out = one of its photos")
def _(R, d):
    return _photos_case(R, d, "--out")


@case("33.2", "survey --plot = one of its photos")
def _(R, d):
    return _photos_case(R, d, "--plot")


@case("33.2", "track F --out F/first.png")
def _(R, d):
    _walk(d, 12)
    before = (d / "frames" / "00000.png").read_bytes()
    r = R.run(_track(d, d / "frames" / "00000.png", ["--out-format", "tum"]), d, 300)
    same = (d / "frames" / "00000.png").read_bytes() == before
    return f"{describe(r)}; 00000.png {'kept' if same else 'OVERWRITTEN'}", r.rc == 2 and same


@case("33.2", "retrieval index R --out R/000.png")
def _(R, d):
    rng = np.random.default_rng(0)
    (d / "imgs").mkdir()
    for k in range(4):
        cv2.imwrite(str(d / "imgs" / f"00{k}.png"), _blurred_noise(rng))
    before = _tree(d)
    r = R.run(["retrieval", "index", "imgs", "--out", "imgs/000.png"], d)
    lost, n = _keeps(before, _tree(d))
    return f"{describe(r)}; {lost} of {n} images changed", r.rc == 2 and lost == 0


# ----------------------------------------------------------------------------- issue 33: nothing incomplete


@case("33.3", "track --start past the end over a good --out")
def _(R, d):
    _walk(d, 12)
    (d / "t.tum").write_text("# good\n0 0 0 0 0 0 0 1\n")
    r = R.run(_track(d, d / "t.tum", ["--start", "1000"]), d, 300)
    same = (d / "t.tum").read_text() == "# good\n0 0 0 0 0 0 0 1\n"
    return f"{describe(r)}; t.tum {'kept' if same else 'REPLACED'}", r.rc == 2 and same


@case("33.3", "--foxglove-mcap X --out X")
def _(R, d):
    _walk(d, 12)
    r = R.run(_track(d, d / "x.mcap", ["--foxglove-mcap", d / "x.mcap"]), d, 300)
    return describe(r), r.rc == 2 and not (d / "x.mcap").exists()


@case("33.3", "--out-dir with sources x/run, y/run, z/run_2")
def _(R, d):
    _walk(d, 12)
    for sub in ("x/run", "y/run", "z/run_2"):
        (d / sub).parent.mkdir(exist_ok=True)
        os.symlink(d / "frames", d / sub)
    r = R.run(["track", "x/run", "y/run", "z/run_2", "--map", "site.yaml", "--camera", "cam.yaml", "--out-dir", "o",
               "--full-every", "1", "--workers", "1"], d, 300)
    files = sorted(f.name for f in (d / "o").iterdir()) if (d / "o").is_dir() else []
    return f"exit {r.rc}; {len(files)} files for 3 sources: {files}", r.rc == 0 and len(files) == 3


@case("33.3", "evaluate: the JSON cannot be written (full disk)")
def _(R, d):
    rng = np.random.default_rng(1)  # 10,000 poses: plots of 20-70 kB, a report of 770 kB
    t = np.arange(10_000) * 0.1
    xyz = np.cumsum(rng.normal(0, 0.05, (10_000, 3)), axis=0)
    rows = "\n".join(f"{a:.3f} {x:.4f} {y:.4f} {z:.4f} 0 0 0 1" for a, (x, y, z) in zip(t, xyz))
    (d / "t.tum").write_text(rows + "\n")
    (d / "e.tum").write_text(rows + "\n")
    (d / "r.json").write_text("{}")
    (d / "plots").mkdir()
    r = R.run(["evaluate", "e.tum", "--truth", "t.tum", "--json", "r.json", "--plot-dir", "plots"], d,
              limit_fsize=300_000)
    plots = sorted(f.name for f in (d / "plots").iterdir() if not f.name.startswith("."))
    same = (d / "r.json").read_text() == "{}"
    return f"exit {r.rc}; r.json {'kept' if same else 'changed'}; new plots {plots}", same and not plots


# ----------------------------------------------------------------------------- issue 33: wrong answers


def _moved_map(d, how):
    import yaml

    _walk(d, 1)
    site = yaml.safe_load((d / "site.yaml").read_text())
    ms = site["markers"]
    seen = [m for m in ms if m["id"] in (118, 116)]  # both in view of frame 0
    a = next(m for m in ms if m["id"] == 118)
    if how == "3m":
        a["center"][0] += 3.0
    else:
        b = next(m for m in ms if m["id"] == 116)
        a["center"] = list(b["center"])
    (d / "bad.yaml").write_text(yaml.safe_dump(site))
    return bool(seen)


for how in ("3m", "onto"):
    @case("33.4", "map marker 118 " + ("moved 3 m" if how == "3m" else "moved onto marker 116"))
    def _(R, d, how=how):
        _moved_map(d, how)
        r = R.run(["locate", "frames/00000.png", "--map", "bad.yaml", "--camera", "cam.yaml", "--format", "json"], d)
        try:
            rec = json.loads(r.out.splitlines()[0])
        except (IndexError, json.JSONDecodeError):
            rec = {}
        from indoorpose.sim.sequences import bc129_walk

        _, _, frames = bc129_walk(1, np.random.default_rng(4))
        truth = frames[0].camera_center if hasattr(frames[0], "camera_center") else None
        err = (np.linalg.norm(np.asarray(rec.get("camera_center", [np.nan] * 3)) - truth)
               if truth is not None and rec.get("camera_center") else float("nan"))
        st = rec.get("status", "?")
        return f"exit {r.rc}; status {st}, {err:.2f} m off; {rec.get('reason', '')[:50]}", st != "ok" or err < 0.05


def _cam_yaml(d, **change):
    site, cam = _walk(d, 1)
    (d / "cam.yaml").write_text(_camera_text(cam, **change))


def _locate_first(R, d, cam="cam.yaml"):
    return R.run(["locate", "frames/00000.png", "--map", "site.yaml", "--camera", cam, "--format", "json"], d)


@case("33.5", "camera file with k1 = 1e6")
def _(R, d):
    site, cam = _walk(d, 1)
    dist = list(cam.dist) + [0.0] * (5 - len(cam.dist))
    dist[0] = 1e6
    (d / "cam.yaml").write_text(_camera_text(cam, dist=dist))
    r = _locate_first(R, d)
    return refused(r)


@case("33.5", "camera file with `distortion:` for `dist:`")
def _(R, d):
    site, cam = _walk(d, 1)
    text = _camera_text(cam).replace("dist:", "distortion:")
    (d / "cam.yaml").write_text(text)
    what, ok = refused(_locate_first(R, d))
    return what, ok and "distortion" in what


@case("33.5", "our camera YAML with distortion_model: equidistant")
def _(R, d):
    site, cam = _walk(d, 1)
    (d / "cam.yaml").write_text(_camera_text(cam) + "distortion_model: equidistant\n")
    r = _locate_first(R, d)
    return describe(r), r.rc == 2 and "equidistant" in r.err or (r.rc == 0 and "fisheye" in r.err)


@case("33.6", "calibrate on 10 copies of one photo")
def _(R, d):
    R.run(["simulate", "boards", "--images", "8", "--out", "b"], d)
    first = sorted((d / "b").glob("*.png"))[0]
    (d / "same").mkdir()
    for k in range(10):
        (d / "same" / f"{k:02d}.png").write_bytes(first.read_bytes())
    r = R.run(["calibrate", "same", "--grid", "9x6", "--square", "0.025", "--out", "c.yaml"], d, 120)
    return describe(r), r.rc == 2 and not (d / "c.yaml").exists()


def _exif_jpeg(src_png: Path, out: Path, orientation: int):
    """The sensor's pixels as stored (the calibrated frame) with an EXIF orientation tag for viewers."""
    from PIL import Image

    exif = Image.Exif()
    exif[0x0112] = orientation
    Image.open(src_png).save(out, quality=95, exif=exif.tobytes())


for orient in (3, 6):
    @case("33.7", f"JPEG with EXIF orientation {orient}")
    def _(R, d, orient=orient):
        _walk(d, 1)
        _exif_jpeg(d / "frames" / "00000.png", d / "x.jpg", orient)
        r = R.run(["locate", "x.jpg", "--map", "site.yaml", "--camera", "cam.yaml", "--format", "json"], d)
        said = "EXIF" in r.err or "EXIF" in r.out or "orientation" in (r.err + r.out).lower()
        try:
            rec = json.loads(r.out.splitlines()[0])
        except (IndexError, json.JSONDecodeError):
            rec = {}
        from indoorpose.sim.sequences import bc129_walk

        _, _, frames = bc129_walk(1, np.random.default_rng(4))
        truth = frames[0].camera_center
        err = (np.linalg.norm(np.asarray(rec["camera_center"]) - truth) if rec.get("camera_center") else float("nan"))
        good = rec.get("status") == "ok" and err < 0.02
        return (f"exit {r.rc}; status {rec.get('status')}, {err:.3f} m off; EXIF {'said' if said else 'not said'}",
                said and (good or r.rc != 0))


@case("33.8", "evaluate --align sim3 on constant positions")
def _(R, d):
    (d / "t.tum").write_text("".join(f"{k} 1 2 3 0 0 0 1\n" for k in range(10)))
    (d / "e.tum").write_text("".join(f"{k} 1 2 3 0 0 0 1\n" for k in range(10)))
    r = R.run(["evaluate", "e.tum", "--truth", "t.tum", "--align", "sim3", "--json", "r.json"], d)
    nan = "nan" in r.out.lower() or ((d / "r.json").exists() and "NaN" in (d / "r.json").read_text())
    what, ok = refused(r)
    return what + ("; NaN printed/written" if nan else ""), ok and not nan


@case("33.8", "fuse with a UWB sigma of 0")
def _(R, d):
    (d / "o.csv").write_text("t,v,omega\n" + "".join(f"{k * 0.1:.1f},0.5,0\n" for k in range(100)))
    (d / "a.csv").write_text("id,x,y,z\nA,0,5,2\nB,10,5,2\n")
    (d / "u.csv").write_text("t,anchor,range,sigma\n" + "".join(f"{k * 0.1:.1f},A,{5 + k * 0.01:.3f},0\n"
                                                                 for k in range(100)))
    return refused(R.run(["fuse", "--odometry", "o.csv", "--uwb", "u.csv", "--anchors", "a.csv", "--initial-pose",
                          "0,0,0", "--out", "f.tum"], d))


for cx in (".nan", "-10000"):
    @case("33.8", f"omni camera with cx: {cx}")
    def _(R, d, cx=cx):
        (d / "imgs").mkdir()
        rng = np.random.default_rng(0)
        for k in range(3):
            cv2.imwrite(str(d / "imgs" / f"{k}.png"), rng.integers(0, 255, (480, 640, 3), np.uint8))
        (d / "omni.yaml").write_text(f"omni:\n  cx: {cx}\n  cy: 240\n  r_inner: 60\n  r_outer: 200\n"
                                     "  ring_inner: 0\n  ring_outer: 0\n")
        (d / "odo.csv").write_text("x,y,phi\n0,0,0\n1,0,0\n2,0,0\n")
        return refused(R.run(["omniview", "features", "imgs", "--camera", "omni.yaml", "--odometry", "odo.csv",
                              "--out", "t.npz"], d))


# ----------------------------------------------------------------------------- issue 33: crashes and hangs


def _renamed_frames(d, names):
    _walk(d, 12)
    files = sorted((d / "frames").iterdir())
    for f, n in zip(files, names):
        os.replace(f, d / "frames" / f"{n}.png")


@case("33.9", "EuRoC nanosecond names, bag output")
def _(R, d):
    _renamed_frames(d, [str(1403636579763555584 + k * 33_333_333) for k in range(12)])
    r = R.run(_track(d, d / "o.mcap"), d, 300)
    return describe(r), r.rc == 0 and "Traceback" not in r.err


@case("33.9", "EuRoC nanosecond names, TUM output")
def _(R, d):
    _renamed_frames(d, [str(1403636579763555584 + k * 33_333_333) for k in range(12)])
    r = R.run(_track(d, d / "o.tum"), d, 300)
    rows = [ln.split() for ln in (d / "o.tum").read_text().splitlines() if ln and not ln.startswith("#")] \
        if (d / "o.tum").exists() else []
    t0 = float(rows[0][0]) if rows else float("nan")
    return f"exit {r.rc}; first stamp {t0:.6g} s", r.rc == 0 and abs(t0 - 1403636579.7635555) < 1e-3


@case("33.9", "a frame named nan.png")
def _(R, d):
    _renamed_frames(d, [*(f"{k}.5" for k in range(11)), "nan"])
    r = R.run(_track(d, d / "o.tum"), d, 300)
    rows = [ln for ln in (d / "o.tum").read_text().splitlines() if ln and not ln.startswith("#")] \
        if (d / "o.tum").exists() else []
    return f"{describe(r)}; {len(rows)} poses", r.rc == 0 and len(rows) >= 10 and "nan.png" in r.err


@case("33.9", "frames 1.png ... 12.png")
def _(R, d):
    _renamed_frames(d, [f"f{k}" for k in range(1, 13)])
    r = R.run(_track(d, d / "o.jsonl"), d, 300)
    names = [json.loads(ln)["image"].rsplit("/", 1)[-1] for ln in (d / "o.jsonl").read_text().splitlines()] \
        if (d / "o.jsonl").exists() else []
    want = [f"f{k}.png" for k in range(1, 13)]
    return f"exit {r.rc}; order {' '.join(n[1:-4] for n in names)}", names == want


def _serve(kind: str):
    """A loopback TCP server: ``garbage`` answers bytes that are not Dask's, ``silent`` accepts and says nothing."""
    import socket
    import threading

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)

    def loop():
        conns = []
        srv.settimeout(90)
        try:
            while True:
                c, _ = srv.accept()
                conns.append(c)
                if kind == "garbage":
                    c.sendall(b"\xff" * 64 + b"HTTP/1.1 200 OK\r\n\r\nhello" * 10)
        except OSError:
            pass

    threading.Thread(target=loop, daemon=True).start()
    return srv, srv.getsockname()[1]


for kind in ("garbage", "silent"):
    @case("33.10", f"--scheduler at a {'non-Dask' if kind == 'garbage' else 'silent'} server")
    def _(R, d, kind=kind):
        _walk(d, 12)
        srv, port = _serve(kind)
        try:
            r = R.run(["detect", "frames", "--scheduler", f"tcp://127.0.0.1:{port}"], d, timeout=90)
        finally:
            srv.close()
        what, ok = refused(r, 1000)
        return f"{what} after {r.seconds:.0f} s", ok and r.seconds < 60


for scheme in ("ucx://127.0.0.1:1", "inproc://x"):
    @case("33.10", f"--scheduler {scheme}")
    def _(R, d, scheme=scheme):
        _walk(d, 12)
        return refused(R.run(["detect", "frames", "--scheduler", scheme], d, timeout=90))


@case("33.10", "--scheduler with 0 workers")
def _(R, d):
    _walk(d, 12)
    sched = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                              "--port", "0", "--no-dashboard", "--scheduler-file", str(d / "s.json")],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        t0 = time.monotonic()
        while not (d / "s.json").exists() and time.monotonic() - t0 < 60:
            time.sleep(0.2)
        addr = json.loads((d / "s.json").read_text())["address"]
        r = R.run(["detect", "frames", "--scheduler", addr], d, timeout=150)
    finally:
        sched.kill()
        sched.wait()
    what, ok = refused(r)
    return f"{what} after {r.seconds:.0f} s", ok and r.seconds < 120


@case("33.10", "--workers 4096 under a process limit")
def _(R, d):
    _walk(d, 12)
    r = R.run(["detect", "frames", "--workers", "4096"], d, timeout=120)
    ok = r.rc in (0, 2) and "Traceback" not in r.err and not r.timed_out and len(r.err) < 20_000
    return f"{describe(r)}; stderr {len(r.err) / 1024:.0f} kB", ok


@case("33.10", "--ship-inputs beside a 600 MB non-image file")
def _(R, d):
    _walk(d, 12)
    with open(d / "frames" / "capture.bin", "wb") as fh:  # sparse: 600 MB on paper, nothing on disk
        fh.truncate(600 * 1024**2)
    sched = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                              "--port", "0", "--no-dashboard", "--scheduler-file", str(d / "s.json")],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    worker = None
    try:
        t0 = time.monotonic()
        while not (d / "s.json").exists() and time.monotonic() - t0 < 60:
            time.sleep(0.2)
        addr = json.loads((d / "s.json").read_text())["address"]
        worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", addr, "--nthreads", "1",
                                   "--no-dashboard", "--memory-limit", "2GB"],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        r = R.run(["track", "frames", "--map", "site.yaml", "--camera", "cam.yaml", "--out-dir", "o",
                   "--scheduler", addr, "--ship-inputs"], d, timeout=150)
    finally:
        for p in (worker, sched):
            if p is not None:
                p.kill()
                p.wait()
    ok = r.rc == 0 and not r.timed_out and r.peak_mb < 1000
    return f"{describe(r)} after {r.seconds:.0f} s [{r.peak_mb:.0f} MB]", ok


@case("33.11", "--map /dev/zero")
def _(R, d):
    _walk(d, 1)
    return refused(R.run(["locate", "frames/00000.png", "--map", "/dev/zero", "--camera", "cam.yaml"], d), 500)


@case("33.11", "--camera /dev/urandom")
def _(R, d):
    _walk(d, 1)
    return refused(R.run(["locate", "frames/00000.png", "--map", "site.yaml", "--camera", "/dev/urandom"], d), 500)


@case("33.11", "a fifo as the map")
def _(R, d):
    _walk(d, 1)
    os.mkfifo(d / "m.yaml")
    return refused(R.run(["locate", "frames/00000.png", "--map", "m.yaml", "--camera", "cam.yaml"], d, timeout=30))


@case("33.11", "a fifo as an image")
def _(R, d):
    _walk(d, 1)
    os.mkfifo(d / "p.png")
    r = R.run(["locate", "p.png", "--map", "site.yaml", "--camera", "cam.yaml"], d, timeout=30)
    said = "fifo" in r.err + r.out
    return describe(r) + ("; the fifo named" if said else ""), r.rc in (1, 2) and not r.timed_out and said


@case("33.12", "track --realtime with a 1e6 s stamp gap")
def _(R, d):
    _renamed_frames(d, [*(f"{k * 0.033:.3f}" for k in range(6)), *(f"{1e6 + k * 0.033:.3f}" for k in range(6))])
    r = R.run(_track(d, d / "o.tum", ["--realtime"]), d, timeout=60)
    return f"{describe(r)} after {r.seconds:.0f} s", r.rc == 0 and r.seconds < 40


@case("33.12", "plot residuals on 90,000 observations")
def _(R, d):
    _walk(d, 1)
    one = R.run(["locate", "frames/00000.png", "--map", "site.yaml", "--camera", "cam.yaml", "--format", "json"], d)
    rec = json.loads(one.out.splitlines()[0])
    obs = rec["observations"]
    rec["observations"] = [dict(obs[k % len(obs)], id=k // 4) for k in range(90_000)]
    (d / "r.json").write_text(json.dumps(rec))
    r = R.run(["plot", "residuals", "r.json", "--out", "p.png"], d, timeout=60)
    return f"{describe(r)} after {r.seconds:.0f} s", not r.timed_out and r.rc in (0, 2) and "Traceback" not in r.err


# ----------------------------------------------------------------------------- issue 33: documented values, messages


@case("33.13", "survey --control-sigma 0 (documented: holds them fixed)")
def _(R, d):
    _survey_inputs(R, d)
    r = R.run(["survey", "sv/photos", "--camera", "sv/camera.yaml", "--control", "sv/control.yaml", "--size", "0.10",
               "--control-sigma", "0", "--out", "s.yaml", "--quiet"], d, 300)
    return describe(r), r.rc == 0 and (d / "s.yaml").exists()


@case("33.13", "fuse --gate 1 (documented: turns the gate off)")
def _(R, d):
    (d / "o.csv").write_text("t,v,omega\n0,0.1,0\n1,0.1,0\n")
    r = R.run(["fuse", "--odometry", "o.csv", "--initial-pose", "0,0,0", "--gate", "1", "--out", "t.tum"], d)
    return describe(r), r.rc == 0


@case("33.13", "camera YAML `fx: 1e3`")
def _(R, d):
    site, cam = _walk(d, 1)
    (d / "cam.yaml").write_text(_camera_text(cam, fx="1e3", fy="1e3"))
    r = _locate_first(R, d)
    return describe(r), "expected a number" not in r.err and r.rc in (0, 1)


@case("33.13", "zero quaternion in a bag (evaluate)")
def _(R, d):
    from indoorpose._io.bags import BagWriter

    with BagWriter(d / "p.mcap") as w:
        w.add_topic("/pose", "geometry_msgs/msg/PoseStamped")
        for k in range(3):
            q = [0, 0, 0, 0] if k == 1 else [0, 0, 0, 1]
            msg = w.types["geometry_msgs/msg/PoseStamped"](header=w.header(k, "map"), pose=w.pose([k, 0, 0], q))
            w.write("/pose", k * 10**9, msg)
    (d / "t.tum").write_text("0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n2 2 0 0 0 0 0 1\n")
    what, ok = refused(R.run(["evaluate", "p.mcap", "--truth", "t.tum"], d))
    return what, ok and "p.mcap" in what


@case("33.13", "omni camera r_outer: 1e9")
def _(R, d):
    (d / "imgs").mkdir()
    cv2.imwrite(str(d / "imgs" / "0.png"), np.full((480, 640), 128, np.uint8))
    (d / "omni.yaml").write_text("omni:\n  cx: 320\n  cy: 240\n  r_inner: 60\n  r_outer: 1e9\n")
    (d / "odo.csv").write_text("x,y,phi\n0,0,0\n")
    what, ok = refused(R.run(["omniview", "features", "imgs", "--camera", "omni.yaml", "--odometry", "odo.csv",
                              "--out", "t.npz"], d))
    return what, ok and "omni.yaml" in what


@case("33.13", "calibrate --min-images 1: named as typed")
def _(R, d):
    R.run(["simulate", "boards", "--images", "8", "--out", "b"], d)
    r = R.run(["calibrate", "b", "--grid", "9x6", "--square", "0.025", "--min-images", "1", "--out", "c.yaml"], d)
    return describe(r), "min_views" not in r.err and (r.rc == 0 or "--min-images" in r.err)


for label, change in (("apriltag_36h11 id 99999", ("id", 99999)), ("marker size 1e-12", ("size", 1e-12))):
    @case("33.13", f"site map with {label}")
    def _(R, d, change=change):
        import yaml

        _walk(d, 1)
        site = yaml.safe_load((d / "site.yaml").read_text())
        site["markers"][0][change[0]] = change[1]
        (d / "bad.yaml").write_text(yaml.safe_dump(site))
        what, ok = refused(R.run(["locate", "frames/00000.png", "--map", "bad.yaml", "--camera", "cam.yaml"], d))
        return what, ok and "bad.yaml" in what


@case("33.13", "TF cycle in an evaluated bag")
def _(R, d):
    from indoorpose._io.bags import BagWriter

    with BagWriter(d / "tf.mcap") as w:
        w.add_topic("/tf", "tf2_msgs/msg/TFMessage")
        for k in range(3):
            ts = []
            for parent, child in (("map", "a"), ("a", "b"), ("b", "map")):
                ts.append(w.types["geometry_msgs/msg/TransformStamped"](
                    header=w.header(k, parent), child_frame_id=child, transform=w.transform([k, 0, 0], [0, 0, 0, 1])))
            w.write("/tf", k * 10**9, w.types["tf2_msgs/msg/TFMessage"](transforms=ts))
    (d / "t.tum").write_text("0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n2 2 0 0 0 0 0 1\n")
    what, ok = refused(R.run(["evaluate", "tf.mcap", "--topic", "/tf:map.b", "--truth", "t.tum"], d))
    return what, ok and "cycle" in what.lower()


@case("33.13", "stdout to a closed pipe (| head -c 1)")
def _(R, d):
    _walk(d, 12)
    env = dict(R.env)
    many = " ".join(["frames"] * 8)  # about 100 kB of JSON: more than the pipe holds once `head` has gone
    p = subprocess.run(f"set -o pipefail; '{sys.executable}' -m indoorpose.cli.main detect {many} --format json "
                       "--scheduler serial | head -c 1", shell=True, cwd=d, env=env, capture_output=True, text=True,
                       timeout=120, executable="/bin/bash")
    bad = "Broken pipe" in p.stderr or "Traceback" in p.stderr
    said = repr(p.stderr.strip()[-60:]) if p.stderr.strip() else "nothing"
    return f"exit {p.returncode}; stderr says {said}", not bad and p.returncode != 0


@case("33.13", "stdout closed (>&-)")
def _(R, d):
    _walk(d, 1)
    p = subprocess.run(f"'{sys.executable}' -m indoorpose.cli.main detect frames >&-", shell=True, cwd=d,
                       env=dict(R.env), capture_output=True, text=True, timeout=120, executable="/bin/bash")
    return f"exit {p.returncode}: {p.stderr.strip()[-60:]}", p.returncode != 0 and "Traceback" not in p.stderr


# ----------------------------------------------------------------------------- main


def _short(text: str, n: int) -> str:
    """``text`` cut to ``n`` characters (the JSON keeps it whole); temporary folder names dropped."""
    import re

    text = re.sub(r"/tmp/tmp[\w]+/", "", text)
    return text if len(text) <= n else text[: n - 3] + "..."


def run_all(src: str | None, only: str | None = None, items: str | None = None) -> list[dict]:
    from tqdm import tqdm

    rows = []
    todo = [c for c in CASES if (only is None or only in c.name) and (items is None or str(c.item).startswith(items))]
    for c in tqdm(todo, desc="cases", file=sys.stderr, leave=False):
        with tempfile.TemporaryDirectory() as tmp:
            d = Path(tmp)
            R = Runner(src, d)
            try:
                what, ok = c.go(R, d)
            except Exception as exc:  # a case that cannot even be set up on this tree
                what, ok = f"case failed: {type(exc).__name__}: {exc}"[:100], False
        rows.append({"item": c.item, "case": c.name, "result": what, "safe": bool(ok)})
    return rows


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--src", help="run the commands from this source folder (another checkout's src)")
    p.add_argument("--only", help="run the cases whose name contains this text")
    p.add_argument("--items", help="run the cases whose item starts with this text (33: the cases of issue 33)")
    p.add_argument("--compare", nargs=2, metavar=("BEFORE.json", "AFTER.json"),
                   help="print two earlier runs side by side instead of running")
    args = p.parse_args()
    if args.compare:
        a, b = (json.load(open(f))["rows"] for f in args.compare)
        after = {r["case"]: r for r in b}
        rows = [[r["item"], r["case"], ("ok  " if r["safe"] else "BAD ") + _short(r["result"], 32),
                 ("ok  " if after[r["case"]]["safe"] else "BAD ") + _short(after[r["case"]]["result"], 32)]
                for r in a if r["case"] in after]
        print(table(["item", "case", "before", "after"], rows))
        print(f"\nsafe: before {sum(r['safe'] for r in a)} of {len(a)}, after {sum(r['safe'] for r in b)} of {len(b)}")
        return
    rows = run_all(args.src, args.only, args.items)
    print(table(["item", "case", "safe", "result"], [[r["item"], r["case"], "yes" if r["safe"] else "NO",
                                                      _short(r["result"], 64)] for r in rows]))
    print(f"\n{sum(r['safe'] for r in rows)} of {len(rows)} cases safe (source: {args.src or 'this checkout'})")
    write_json(args.json, {"src": args.src, "rows": rows})


if __name__ == "__main__":
    main()
