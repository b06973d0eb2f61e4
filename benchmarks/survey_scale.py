"""Issue 37: how the survey grows with a building (photos x markers), time, memory and accuracy per size.

The default layout is :func:`indoorpose.sim.building.building`: a corridor with a room on each side every 5 m, 20
markers of 0.15 m and 100 photos per bay (along the corridor, through each door, around each room; the walls hide
what is behind them), photographed by a 12 MP survey camera (:func:`~indoorpose.sim.survey_photos.survey_camera`);
control markers at both ends of the corridor and every other bay between. ``--layout corridor`` is the issue's first
measurement instead: a corridor 2.4 m wide with markers on both walls every metre, walked by a 1280 x 720 camera
that looks at one wall, the other, then along the corridor; controls at both ends and every 20 markers.
Projected corners with 0.5 px noise (:func:`indoorpose.sim.survey_photos.project_detections`);
``survey_detections`` is the code ``indoorpose survey`` runs after detection. Each size runs in a process of its
own, so that its peak memory is its own.

    python benchmarks/survey_scale.py [--sizes 100x20,500x100,1000x200] [--layout building|corridor]
                                      [--without behind-guard,window] [--json OUT] [--plot OUT.png]

``--without`` measures a safeguard by its absence, every size once with all of them and once without each named:
``behind-guard`` (``BundleConfig.reject_behind``: the adjustment's refusal of a step that puts corners behind their
cameras) and ``window`` (``SurveyConfig.adjust_window``: at most 100 cameras chained between two adjustments).

Prints a row per size: observations, seconds, peak memory, centre RMS against the truth (mm), the largest marker
sigma (mm), markers placed, the largest gap between control points and the growth exponent of time against
observations between consecutive sizes (1 = linear); then the seconds per stage of each size.
"""
from __future__ import annotations

import sys
import time

import numpy as np
from _util import parser, table, write_json


def corridor(n_markers: int, spacing_m: float = 1.0):
    """The corridor's markers (half on each wall, staggered) as a SiteMap, and its length in metres."""
    from indoorpose.sitemap import Marker, SiteMap

    per_wall = (n_markers + 1) // 2
    length = spacing_m * per_wall + 1.0
    ms = []
    for k in range(n_markers):
        wall, i = k % 2, k // 2
        x = 0.5 + spacing_m * i + (0.5 * spacing_m if wall else 0.0)
        z = 1.2 + 0.2 * ((i * 7 + wall * 3) % 3)
        y, normal = (0.0, [0, 1, 0]) if wall == 0 else (2.4, [0, -1, 0])
        ms.append(Marker.from_geometry(k, "apriltag_36h11", [x, y, z], 0.15, normal, [0, 0, 1]))
    return SiteMap(ms), length


def walk(n_photos: int, length_m: float):
    """Camera poses along the corridor's centre line, each looking at a wall, obliquely ahead or behind."""
    from indoorpose.sim.render import look_at

    poses = []
    for k in range(n_photos):
        x = 0.3 + (length_m - 0.6) * k / max(n_photos - 1, 1)
        ahead = 1.0 if (k // 3) % 2 == 0 else -1.0
        S = np.array([x, 1.2 + 0.15 * np.sin(k), 1.5])
        if k % 3 == 2:  # along the corridor: both walls in one photo, which ties them together
            target = np.array([x + 4.0 * ahead, 1.2, 1.35])
        else:  # one wall, obliquely ahead or behind
            target = np.array([x + 1.4 * ahead, 0.0 if k % 3 == 0 else 2.4, 1.35])
        poses.append((look_at(S, target), S))
    return poses


def camera():
    from indoorpose.camera import Camera

    return Camera(900.0, 900.0, 639.5, 359.5, (0.02, -0.03, 0.0, 0.0, 0.0), 1280, 720)


def _layout(layout: str, n_photos: int, n_markers: int, rng):
    """(detections, camera, control SiteMap, true centres by id) of one size."""
    from indoorpose.sim.survey_photos import project_detections, survey_camera
    from indoorpose.sitemap import SiteMap

    if layout == "building":
        from indoorpose.sim.building import building

        if n_photos != 5 * n_markers or n_markers % 20:
            raise ValueError(f"a building has 100 photos and 20 markers per bay: {n_photos} x {n_markers} is not one")
        b = building(n_markers // 20)
        cam = survey_camera()
        dets = project_detections(b.site, cam, b.poses, rng, 0.5, walls=b.walls)
        return dets, cam, b.control_site, {m.id: m.center for m in b.site}
    site, length = corridor(n_markers)
    cam = camera()
    dets = project_detections(site, cam, walk(n_photos, length), rng, 0.5)
    # both ends, and every 20 markers between on alternate walls
    ctrl_ids = sorted({0, 1, n_markers - 2, n_markers - 1} | {i + (i // 20) % 2 for i in range(0, n_markers - 2, 20)})
    return dets, cam, SiteMap([site.markers[i] for i in ctrl_ids]), {m.id: m.center for m in site}


#: the safeguards ``--without`` can leave out, and the survey settings without each
WITHOUT = {"behind-guard": {"bundle": {"reject_behind": False}}, "window": {"adjust_window": 10**9}}


def _config(without: tuple[str, ...] = ()):
    """The benchmark's SurveyConfig, with the safeguards named in ``without`` off."""
    from dataclasses import replace

    from indoorpose.survey import BundleConfig, SurveyConfig

    survey, bundle = {}, {}
    for name in without:
        for key, value in WITHOUT[name].items():
            (bundle.update(value) if key == "bundle" else survey.update({key: value}))
    return replace(SurveyConfig(default_size_m=0.15), bundle=BundleConfig(**bundle), **survey)


def run(n_photos: int, n_markers: int, seed: int, layout: str = "corridor", without: tuple[str, ...] = ()) -> dict:
    """Survey one size (the safeguards in ``without`` off); its row (seconds, RMS, sigma, stages, peak memory of this
    process)."""
    import resource

    from indoorpose.survey import survey_detections

    dets, cam, control, truth = _layout(layout, n_photos, n_markers, np.random.default_rng([seed, n_photos, n_markers]))
    n_obs = sum(len(d) for d in dets)
    t0 = time.perf_counter()
    res = survey_detections(dets, [str(k) for k in range(n_photos)], cam, control, config=_config(without))
    seconds = time.perf_counter() - t0
    free = [m for m in res.markers if not m.control]
    e = np.array([np.linalg.norm(m.center - truth[m.key[1]]) for m in free])
    sd = np.array([np.linalg.norm(m.std_m) for m in free])
    return {"photos": n_photos, "markers": n_markers, "layout": layout, "without": list(without),
            "observations": n_obs,
            "controls": len(control.markers), "seconds": seconds,
            "rms_mm": 1000 * float(np.sqrt(np.mean(e ** 2))) if len(e) else float("nan"),
            "max_mm": 1000 * float(e.max()) if len(e) else float("nan"),
            "max_sigma_mm": 1000 * float(sd.max()) if len(sd) else float("nan"), "placed": len(res.markers),
            "largest_control_gap_m": res.reach.largest_gap_m, "stages_s": dict(res.stages),
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def _in_own_process(n_photos: int, n_markers: int, seed: int, layout: str, without: tuple[str, ...] = ()) -> dict:
    """:func:`run` in a fresh process (its peak memory is then this size's alone)."""
    import multiprocessing as mp

    with mp.get_context("spawn").Pool(1) as pool:
        return pool.apply(run, (n_photos, n_markers, seed, layout, without))


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--sizes", default="100x20,500x100",
                   help="photos x markers, comma separated (default 100x20,500x100; a building: 5 photos per marker, "
                        "20 markers per bay)")
    p.add_argument("--layout", choices=["building", "corridor"], default="building")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--without", default="", metavar="NAME[,NAME]",
                   help=f"also run every size without each of these safeguards ({', '.join(WITHOUT)})")
    p.add_argument("--plot", metavar="OUT.png",
                   help="the seconds against the observations, log-log, with the line of linear growth")
    args = p.parse_args()
    sizes = [tuple(int(v) for v in s.split("x")) for s in args.sizes.split(",")]
    leave_out = [w for w in args.without.split(",") if w]
    unknown = sorted(set(leave_out) - set(WITHOUT))
    if unknown:
        p.error(f"--without: unknown {', '.join(unknown)} (known: {', '.join(WITHOUT)})")
    results = []
    for n_photos, n_markers in sizes:
        for without in [(), *((w,) for w in leave_out)]:
            print(f"survey scale: {args.layout}, {n_photos} photos x {n_markers} markers"
                  f"{', without ' + without[0] if without else ''} ...", file=sys.stderr, flush=True)
            results.append(_in_own_process(n_photos, n_markers, args.seed, args.layout, without))
    full = [r for r in results if not r["without"]]
    rows = []
    for r in results:
        growth = "-"
        i = full.index(r) if not r["without"] else 0
        if i:
            q = full[i - 1]
            growth = f"{np.log(r['seconds'] / q['seconds']) / np.log(r['observations'] / q['observations']):.2f}"
        rows.append([_label(r), r["observations"], r["controls"], f"{r['seconds']:.1f}",
                     f"{r['peak_rss_mb']:.0f}", f"{r['rms_mm']:.2f}", f"{r['max_sigma_mm']:.2f}",
                     f"{r['placed']}/{r['markers']}", f"{r['largest_control_gap_m']:.1f}", growth])
    what = ("a building: a corridor with rooms, 12 MP camera" if args.layout == "building"
            else "a corridor with markers on both walls, 1280x720 camera")
    print(f"survey scale: {what}, 0.5 px corner noise (issue 37 targets: 100 x 20 <= 3 s, 500 x 100 <= 15 s, "
          "1000 x 200 <= 60 s, <= 5 mm RMS)")
    print(table(["photos x markers", "observations", "controls", "seconds", "peak MB", "centre RMS mm",
                 "max sigma mm", "placed", "control gap m", "growth"], rows))
    names = list(dict.fromkeys(k for r in results for k in r["stages_s"]))
    print("\nseconds per stage")
    print(table(["photos x markers", *names],
                [[_label(r), *(f"{r['stages_s'].get(k, 0.0):.1f}" for k in names)] for r in results]))
    write_json(args.json, {"layout": args.layout, "rows": results})
    if args.plot:
        plot(full, args.plot)
        print(f"wrote {args.plot}")
    return 0


def _label(r: dict) -> str:
    """A row's size, and the safeguard it ran without."""
    return f"{r['photos']} x {r['markers']}" + (f" without {r['without'][0]}" if r["without"] else "")


def plot(results: list[dict], path: str) -> None:
    """Survey time against observations on log-log axes, beside the line of linear growth through the first size."""
    from indoorpose.figures import finish, legend_outside, subplots

    obs = np.array([r["observations"] for r in results], float)
    sec = np.array([r["seconds"] for r in results], float)
    fig, ax = subplots(figsize=(7.0, 4.2))
    ax.loglog(obs, sec, "o-", label="survey (measured)")
    for o, t, r in zip(obs, sec, results):
        ax.annotate(f"{r['photos']} x {r['markers']}", (o, t), textcoords="offset points", xytext=(4, -10), fontsize=7)
    ax.loglog(obs, sec[0] * obs / obs[0], "--", color="grey", label="linear growth")
    from matplotlib.ticker import NullFormatter

    ax.xaxis.set_minor_formatter(NullFormatter())  # the decades only: the minor labels ran into each other
    ax.yaxis.set_minor_formatter(NullFormatter())
    ax.margins(x=0.15)
    ax.set_xlabel("corner observations [count]")
    ax.set_ylabel("survey time [s]")
    ax.set_title("Survey time against the size of the building")
    legend_outside(ax)
    finish(fig, path)


if __name__ == "__main__":
    sys.exit(main())
