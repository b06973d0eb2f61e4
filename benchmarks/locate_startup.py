"""Issue 38, row 1: ``indoorpose locate`` on one photo against the bare OpenCV script a user would otherwise write.

Both are whole processes, started as a user starts them, on the same photo: a demo station (seed 002's room BC129,
1296x730, made by ``indoorpose demo --frames-between 0 --no-moved-tags``), the demo's map and camera; once with the
demo's map (AprilTags and coded targets: ``locate`` also detects the coded targets, which the script cannot) and
once with AprilTags only (``--no-coded``: the same work for both).
``indoorpose locate PHOTO --map --camera --format json`` against a 25-line script (:data:`BARE`: ``cv2.imread``,
``ArucoDetector`` for AprilTag 36h11 with sub-pixel corners, the map read with PyYAML's safe loader, SQPnP on every
mapped tag's corners and ``solvePnPRefineLM``). They run in turn, alternating which goes first, ``--runs`` times
each; the table gives the medians of each process's CPU time (user + system, all its threads, from ``wait4``), its
wall time and its peak resident memory, and the ratios. Both run with their byte code cached, as an installed
package has it (in a temporary ``PYTHONPYCACHEPREFIX``). The two camera centres must agree within 2 cm (the same
photo, the same tags; a check that the anchor does the job).

With ``--importtime`` also the heaviest imports of the ``locate`` process (``python -X importtime``, cumulative).

Target (issue 38): ``locate`` at most 1.5x the script's CPU time.

    python benchmarks/locate_startup.py [--runs 5] [--station station4.png] [--importtime] [--src DIR] [--json OUT]
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _util import parser, table, write_json

#: the bare OpenCV script: argv = photo, site map, camera; prints the camera centre as JSON
BARE = '''import json, sys
import cv2, numpy as np, yaml
img = cv2.imread(sys.argv[1], cv2.IMREAD_GRAYSCALE)
with open(sys.argv[2]) as f: site = yaml.safe_load(f)
with open(sys.argv[3]) as f: cam = yaml.safe_load(f)
K = np.array([[cam["fx"], 0, cam["cx"]], [0, cam["fy"], cam["cy"]], [0, 0, 1.0]])
dist = np.array(cam.get("dist") or [], float)
params = cv2.aruco.DetectorParameters()
params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11), params)
corners, ids, _ = det.detectMarkers(img)
tags = {m["id"]: m for m in site["markers"] if m["family"] == "apriltag_36h11"}
obj, pix = [], []
for c, i in zip(corners, [] if ids is None else ids.ravel()):
    if int(i) not in tags:
        continue
    m = tags[int(i)]
    n, u, C, h = np.array(m["normal"]), np.array(m["up"]), np.array(m["center"]), m["size"] / 2
    r = np.cross(u, n)
    obj += [C + h * (u - r), C + h * (u + r), C + h * (r - u), C - h * (u + r)]  # TL, TR, BR, BL
    pix += list(c.reshape(4, 2))
obj, pix = np.array(obj, float), np.array(pix, float)
ok, rv, tv = cv2.solvePnP(obj, pix, K, dist, flags=cv2.SOLVEPNP_SQPNP)
rv, tv = cv2.solvePnPRefineLM(obj, pix, K, dist, rv, tv)
R = cv2.Rodrigues(rv)[0]
print(json.dumps({"camera_center": (-R.T @ tv).ravel().tolist(), "tags": len(obj) // 4}))
'''


def _environment(cache: Path) -> dict[str, str]:
    """The processes' environment: byte code written and read (a user's installed package has it; this machine's
    ``PYTHONDONTWRITEBYTECODE`` would make every run compile every module from source), kept in ``cache``."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPYCACHEPREFIX"] = str(cache)
    return env


def _measured(cmd: list[str], env: dict[str, str] | None = None) -> tuple[float, float, float, str]:
    """``(cpu s, wall s, peak MB, stdout)`` of one run of ``cmd``, its own rusage from ``os.wait4``."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env)
    out = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    proc.stdout.close()
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited with {proc.returncode}")
    return usage.ru_utime + usage.ru_stime, wall, usage.ru_maxrss / 1024.0, out.decode()


def _heaviest_imports(cmd: list[str], env: dict[str, str], n: int = 12) -> list[tuple[str, float]]:
    """The ``n`` imports with the largest cumulative time [s] in ``python -X importtime`` of ``cmd``."""
    done = subprocess.run([sys.executable, "-X", "importtime", *cmd], capture_output=True, text=True, check=True,
                          env=env)
    rows = []
    for line in done.stderr.splitlines():
        if line.startswith("import time:") and "|" in line and "cumulative" not in line:
            _, cum, name = line.split("|")
            rows.append((name.rstrip(), int(cum) / 1e6))
    return sorted(rows, key=lambda r: -r[1])[:n]


def _locate_command() -> list[str]:
    """The ``indoorpose`` console script as a user runs it (``python -m indoorpose`` if it is not installed)."""
    exe = shutil.which("indoorpose", path=str(Path(sys.executable).parent)) or shutil.which("indoorpose")
    return [exe] if exe else [sys.executable, "-m", "indoorpose"]


#: the two demo maps: the demo's own (AprilTags and the coded targets of seed 000, which ``locate`` detects too and
#: the script cannot) and AprilTags only (``--no-coded``: the same work for both)
MAPS = {"tags + coded targets": [], "tags only": ["--no-coded"]}


def _runs(ours: list[str], bare: list[str], env: dict[str, str], n: int):
    """``n`` alternating runs of each: the median ``(cpu s, wall s, peak MB)`` of each and the camera centres."""
    runs: dict[str, list[tuple[float, float, float]]] = {"indoorpose locate": [], "bare OpenCV script": []}
    centres = {}
    _measured(ours, env), _measured(bare, env)  # the files in the page cache, the byte code written
    for k in range(n):
        order = [("indoorpose locate", ours), ("bare OpenCV script", bare)]
        for name, cmd in (order if k % 2 == 0 else order[::-1]):
            cpu, wall, mb, out = _measured(cmd, env)
            runs[name].append((cpu, wall, mb))
            centres[name] = np.array(json.loads(out.splitlines()[0])["camera_center"])
    return {name: np.median(np.array(v), axis=0) for name, v in runs.items()}, centres


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=5, help="runs of each (default 5)")
    p.add_argument("--station", default="station4.png", help="the demo's photo (default station4.png)")
    p.add_argument("--importtime", action="store_true", help="also the heaviest imports of the locate process")
    p.add_argument("--src", metavar="DIR", help="run indoorpose from another checkout's src (before and after)")
    args = p.parse_args()
    rows, out, worst_apart = [], {}, 0.0
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp) / "bare_locate.py"
        script.write_text(BARE, encoding="utf-8")
        env = _environment(Path(tmp) / "pycache")
        if args.src:
            env["PYTHONPATH"] = str(Path(args.src).resolve())
        for label, flags in MAPS.items():
            demo = Path(tmp) / f"demo{len(out)}"
            print(f"locate start-up: the demo's stations, {label} ...", file=sys.stderr)
            subprocess.run([sys.executable, "-m", "indoorpose", "demo", "--out", str(demo), "--frames-between", "0",
                            "--no-moved-tags", "--quiet", *flags], check=True, capture_output=True, env=env)
            photo, site, cam = demo / "stations" / args.station, demo / "bc129_site.yaml", demo / "camera.yaml"
            ours = [*_locate_command(), "locate", str(photo), "--map", str(site), "--camera", str(cam),
                    "--format", "json"]
            bare = [sys.executable, str(script), str(photo), str(site), str(cam)]
            med, centres = _runs(ours, bare, env, args.runs)
            a, b = med["indoorpose locate"], med["bare OpenCV script"]
            apart = float(np.linalg.norm(centres["indoorpose locate"] - centres["bare OpenCV script"]))
            worst_apart = max(worst_apart, apart)
            rows += [[label if k == 0 else "", name, f"{m[0]:.2f}", f"{m[1]:.2f}", f"{m[2]:.0f}", ""]
                     for k, (name, m) in enumerate(med.items())]
            rows.append(["", "ratio", f"{a[0] / b[0]:.2f}x", f"{a[1] / b[1]:.2f}x", f"{a[2] / b[2]:.2f}x",
                         f"{1e3 * apart:.1f}"])
            out[label] = {"median": {k: dict(zip(("cpu_s", "wall_s", "peak_mb"), map(float, v)))
                                     for k, v in med.items()},
                          "cpu_ratio": float(a[0] / b[0]), "wall_ratio": float(a[1] / b[1]), "centres_apart_m": apart}
        imports = _heaviest_imports(ours[1:] if ours[0] == sys.executable else ["-m", "indoorpose", *ours[1:]], env) \
            if args.importtime else []
    print(f"locate start-up: {args.station} of the demo (1296x730), median of {args.runs} alternating runs, "
          "whole processes")
    print(table(["map", "process", "CPU s", "wall s", "peak MB", "apart mm"], rows))
    ratios = {k: v["cpu_ratio"] for k, v in out.items()}
    print("target: CPU <= 1.5x the script's: " + ", ".join(
        f"{k} {r:.2f}x {'met' if r <= 1.5 else 'NOT met'}" for k, r in ratios.items())
        + ("" if worst_apart < 0.02 else "; the camera centres are MORE than 2 cm apart"))
    if imports:
        print("\nheaviest imports of locate, tags only (python -X importtime, cumulative)")
        print(table(["module", "s"], [[name, f"{s:.3f}"] for name, s in imports]))
    write_json(args.json, {"runs": args.runs, "maps": out, "imports": imports})
    return 0 if worst_apart < 0.02 else 1


if __name__ == "__main__":
    sys.exit(main())
