"""Does the map check find what changed, and only that? Rendered 600-frame walks through BC129 and a second room
(a 6 x 8.5 m lab it was never tuned on), each with 4 markers moved by 2, 4, 8 and 15 cm (the last also turned
10 deg), 2 removed and 3 added, localized against a map with 2 mm of survey noise on each corner, tracked as ``track``
does.

    python benchmarks/map_health.py [--seeds 20] [--lab-seeds 20] [--frames 600] [--second-walks 3] [--json OUT]

Per room: how often each move was reported moved (or suspect), false alarms among the markers that stayed (moved
or missing; the stated rate is ``alpha`` = 0.001 per marker), removed markers found missing, added ones found new,
the re-estimated centres' error against the truth and against their reported sigma (RMS of error / sigma, 1 if
consistent), the cost of the check against tracking the same frames, and, on a second walk, the median position
error of tracking with the updated map against the true map (the room as it is now, surveyed with the same 2 mm:
every marker that stayed has the same survey error in both) and the stale one. The moved and removed markers are
chosen among those the walk sees (in view in at least 40 frames).
"""

from __future__ import annotations

import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _util import parser, single_core, table, write_json  # noqa: E402

MOVES = ((0.02, 0.0), (0.04, 0.0), (0.08, 0.0), (0.15, 10.0))


def _room(name):
    from indoorpose.sim.map_changes import lab_room, lab_site
    from indoorpose.sim.sites import bc129_room, bc129_site

    if name == "BC129":
        return bc129_site(), bc129_room(), dict(start_angle=np.pi)
    return lab_site(), lab_room(), dict(centre=(3.0, 4.25), radius_m=1.4, start_angle=0.5)


def _track(frames, site, cam):
    from indoorpose.localization.localize import Localizer, LocateConfig
    from indoorpose.pipeline.track import TrackConfig, track_frames
    from indoorpose.readers.sources import MemorySource

    loc = Localizer(site, cam, LocateConfig())
    loc.warm_up()
    walk = MemorySource([f.image for f in frames], [f.stamp_s for f in frames])
    t0 = time.perf_counter()
    out = list(track_frames(walk, loc, TrackConfig()))
    return out, time.perf_counter() - t0


def _median_error(tracked, frames):
    err = [np.linalg.norm(t.result.camera_center - f.camera_center) for t, f in zip(tracked, frames) if t.result.ok]
    return float(np.median(err)) if err else float("nan"), len(err)


def run_one(task):
    """One room and seed: the check's verdicts scored against the truth."""
    single_core()
    from indoorpose.maphealth import check_map, evidence_from_result
    from indoorpose.sim.map_changes import change_site, survey_noise, well_seen
    from indoorpose.sim.sequences import render_sequence, walk_camera, walk_poses

    room, seed, n_frames, second = task
    rng = np.random.default_rng([seed, 35, room == "lab"])
    truth, walls, walk = _room(room)
    cam = walk_camera()
    stamps, Rs, Cs = walk_poses(n_frames, **walk)
    changes = change_site(truth, rng, moves=MOVES, candidates=well_seen(truth, cam, Rs, Cs))
    site = survey_noise(truth, 0.002, seed)
    frames = render_sequence(changes.world, cam, stamps, Rs, Cs, rng, room=walls)
    tracked, t_track = _track(frames, site, cam)
    t0 = time.perf_counter()
    evidence = [evidence_from_result(t.result, cam, t.index, t.detection != "tracked") for t in tracked]
    health = check_map(evidence, site, cam)
    t_check = time.perf_counter() - t0
    out = {"room": room, "seed": seed, "t_track": t_track, "t_check": t_check, "moves": [], "stayed": 0,
           "false": [], "removed": [], "added": [], "errors": [], "second": None}
    moved_keys = list(changes.moved)
    for (dist, _turn), key in zip(MOVES, moved_keys):
        h = health.get(*key)
        err = None if h.center_now is None else float(np.linalg.norm(h.center_now - changes.moved[key].center))
        out["moves"].append({"cm": dist * 100, "status": h.status, "error_m": err, "sigma_m": h.center_sigma_m})
        if err is not None and h.status == "moved":
            out["errors"].append(("moved", err, h.center_sigma_m))
    for key in changes.removed:
        out["removed"].append(health.get(*key).status)
    for key, mk in changes.added.items():
        h = health.get(*key)
        st = h.status if h is not None else "not seen"
        out["added"].append(st)
        if h is not None and h.center_now is not None:
            out["errors"].append(("new", float(np.linalg.norm(h.center_now - mk.center)), h.center_sigma_m))
    changed = set(changes.moved) | set(changes.removed)
    for h in health.markers:
        if (h.family, h.id) in changed or (h.family, h.id) in changes.added:
            continue
        if h.status in ("ok", "suspect", "moved", "missing"):
            out["stayed"] += 1
        if h.status in ("moved", "missing"):
            out["false"].append(f"{h.id} {h.status} p={h.p_value:.2g}")
    if second:
        updated, _ = health.updated_site(site)
        stamps2, Rs2, Cs2 = walk_poses(n_frames // 2, **{**walk, "start_angle": walk["start_angle"] + 2.0})
        frames2 = render_sequence(changes.world, cam, stamps2, Rs2, Cs2, np.random.default_rng([seed, 36]), room=walls)
        out["second"] = {name: _median_error(_track(frames2, m, cam)[0], frames2)
                         for name, m in (("true", survey_noise(changes.world, 0.002, seed)), ("updated", updated),
                                           ("stale", site))}
    return out


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=20, help="runs in BC129")
    p.add_argument("--lab-seeds", type=int, default=20, help="runs in the lab")
    p.add_argument("--frames", type=int, default=600)
    p.add_argument("--second-walks", type=int, default=3, help="runs per room that also track a second walk")
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args()
    tasks = [("BC129", s, args.frames, s < args.second_walks) for s in range(args.seeds)]
    tasks += [("lab", s, args.frames, s < args.second_walks) for s in range(args.lab_seeds)]
    results = []
    with ProcessPoolExecutor(args.workers) as pool:
        for i, r in enumerate(pool.map(run_one, tasks)):
            results.append(r)
            print(f"[{i + 1}/{len(tasks)}] {r['room']} seed {r['seed']}: moves "
                  f"{[m['status'] for m in r['moves']]}, removed {r['removed']}, added {r['added']}, "
                  f"false {r['false']}", file=sys.stderr)
    rows = []
    for room in ("BC129", "lab"):
        rs = [r for r in results if r["room"] == room]
        if not rs:
            continue
        cells = [room, len(rs)]
        for k in range(len(MOVES)):
            st = [r["moves"][k]["status"] for r in rs]
            cells.append(f"{st.count('moved')}+{st.count('suspect')}s/{len(st)}")
        stayed = sum(r["stayed"] for r in rs)
        false = sum(len(r["false"]) for r in rs)
        cells.append(f"{false}/{stayed} ({false / max(stayed, 1):.4f})")
        rem = [s for r in rs for s in r["removed"]]
        add = [s for r in rs for s in r["added"]]
        cells += [f"{rem.count('missing')}/{len(rem)}", f"{add.count('new')}/{len(add)}"]
        errs = np.array([e[1] for r in rs for e in r["errors"]])
        sig = np.array([e[2] for r in rs for e in r["errors"]])
        within = f"{np.mean(errs <= 0.005) * 100:.0f}%" if len(errs) else "-"
        cells += [f"{1000 * np.median(errs):.1f}" if len(errs) else "-", f"{1000 * np.max(errs):.1f}" if len(errs)
                  else "-", within, f"{np.sqrt(np.mean((errs / sig) ** 2)):.2f}" if len(errs) else "-"]
        cells.append(f"{100 * sum(r['t_check'] for r in rs) / sum(r['t_track'] for r in rs):.1f}%")
        sec = [r["second"] for r in rs if r["second"]]
        if sec:
            med = {k: np.median([s[k][0] for s in sec]) for k in ("true", "updated", "stale")}
            cells.append(f"{1000 * med['updated']:.1f}/{1000 * med['true']:.1f}/{1000 * med['stale']:.1f}")
        else:
            cells.append("-")
        rows.append(cells)
    print(table(["room", "runs", "2 cm", "4 cm", "8 cm", "15 cm+10deg", "false alarms (rate)", "removed->missing",
                 "added->new", "centre err median mm", "max mm", "<=5 mm", "RMS err/sigma", "check cost",
                 "2nd walk median mm upd/true/stale"], rows))
    print("moves: runs reported moved + suspect (s) / runs; false alarms: markers that stayed reported moved or "
          "missing / markers judged; centre errors: moved and new markers' estimated centres against the truth")
    write_json(args.json, {"results": results, "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
