"""``indoorpose demo``: the built-in end-to-end run on synthetic BC129 data."""

from __future__ import annotations

import json
import time
from pathlib import Path

from indoorpose.cli._common import add_quiet, format_table, int_in

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
    """Register the subcommand."""
    p = sub.add_parser("demo", help="render a camera path through room BC129 and localize every frame",
                       description="Built-in demo on synthetic data (seed 002's room BC129).")
    p.add_argument("--out", default="demo_out", metavar="DIR", help="output folder (default demo_out)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--frames-between", type=int_in(0, 1000), default=8, help="frames between two stations (default 8)")
    p.add_argument("--no-moved-tags", action="store_true", help="keep the world exactly as surveyed")
    p.add_argument("--no-coded", action="store_true", help="AprilTags only (no coded targets of seed 000)")
    p.add_argument("--verbose", action="store_true", help="also the per-frame table (every frame's errors)")
    add_quiet(p)
    p.set_defaults(run=run)


def _fmt(v, nd=3):
    return "-" if v is None else f"{v:.{nd}f}"


def _marker_notes(res, moved: dict) -> list:
    """The top view's named markers: the tags moved after the survey, and every marker the Tukey weighting
    rejected (weight 0) in some frame, with the number of frames."""
    from collections import Counter

    import numpy as np

    from indoorpose.evaluation.plots import MarkerNote

    rejected = Counter((mk.family, mk.id) for f in res.frames for mk in f.results["tukey"].markers
                       if mk.used and mk.weight == 0.0)
    notes = []
    for m in res.site:
        key = (m.family, m.id)
        name = f"{'coded' if m.family == 'coded24' else 'tag'} {m.id}"
        times = f"rejected in {rejected[key]} frames" if rejected[key] else "never rejected"
        if m.family == "apriltag_36h11" and m.id in moved:
            shift = np.asarray(moved[m.id], float)
            how = f"moved {np.linalg.norm(shift):.2f} m" + (" (down)" if shift[2] < 0 and not shift[:2].any() else
                                                            " (up)" if shift[2] > 0 and not shift[:2].any() else "")
            notes.append(MarkerNote(name, tuple(m.center[:2]), f"{how}; {times}", "moved",
                                    tuple(m.center[:2] + shift[:2])))
        elif rejected[key]:
            notes.append(MarkerNote(name, tuple(m.center[:2]), times, "rejected"))
    return notes


def run(args) -> int:
    """Run the demo, print the tables, write report.json and the plots."""
    import numpy as np

    from indoorpose._io import atomic_write_text, write_image
    from indoorpose.demo import MOVED_TAGS, DemoConfig, room_extent, run_demo
    from indoorpose.evaluation.plots import plot_error_cdf, plot_trajectory_top

    if args.frames_between < 0:
        raise ValueError("--frames-between must be >= 0")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = DemoConfig(frames_between=args.frames_between, seed=args.seed, moved_tags=not args.no_moved_tags,
                     coded=not args.no_coded)
    t0 = time.perf_counter()

    def bar(it):  # a bar on a terminal, a line per 10 % in a log, nothing with --quiet
        from indoorpose.cli._progress import iterate

        return iterate(it, len(it), "demo frames", "frame", quiet=args.quiet)

    res = run_demo(cfg, progress=bar)
    elapsed = time.perf_counter() - t0
    n_coded = sum(1 for m in res.site if m.family == "coded24")
    print(f"indoorpose demo: room BC129 (seed 002), {len(res.site) - n_coded} AprilTag 36h11 tags of 0.10 m"
          + (f" and {n_coded} coded24 targets of 0.18 m (seed 000)" if n_coded else ""))
    print(f"camera fx=1256 fy=1252 1296x730, {len(res.frames)} frames in {elapsed:.1f} s")
    if cfg.moved_tags:
        moved = ", ".join(f"tag {k} by {np.linalg.norm(v):.2f} m" for k, v in MOVED_TAGS.items())
        print(f"site map errors on purpose: {moved} moved after the survey")
    truth = res.truths()
    err = {m: res.errors(m) for m in ("unit", "tukey")}
    if args.verbose:
        rows = []
        for i, f in enumerate(res.frames):
            u, t = f.results["unit"], f.results["tukey"]
            rej = [str(mk.id) for mk in t.markers if mk.used and mk.weight == 0.0]
            rows.append([f.index, f.station or "", f"{f.truth[0]:.2f}", f"{f.truth[1]:.2f}", f"{f.truth[2]:.2f}",
                         sum(mk.used and mk.family != "coded24" for mk in t.markers),
                         sum(mk.used and mk.family == "coded24" for mk in t.markers),
                         _fmt(err["unit"][i] * 100 if u.ok else None, 1),
                         _fmt(err["tukey"][i] * 100 if t.ok else None, 1),
                         ",".join(rej) or "-"])
        print(format_table(["frame", "station", "x_m", "y_m", "z_m", "tags", "coded", "unit_err_cm",
                            "tukey_err_cm", "tukey_rejected"], rows))
        print()
    st_rows = []
    for f in res.frames:
        if f.station is None:
            continue
        d = float(np.linalg.norm(f.truth))
        cells = [f.station, f"({f.truth[0]:.3f}, {f.truth[1]:.3f}, {f.truth[2]:.3f})"]
        for m in ("unit", "tukey"):
            r = f.results[m]
            e = float(np.linalg.norm(r.camera_center - f.truth)) if r.ok else None
            cells += [_fmt(e), "-" if e is None else f"{100 * e / d:.2f}%"]
        st_rows.append(cells)
    print("Seed 002 Table 7 stations (error ratio = error / distance to the room origin):")
    print(format_table(["station", "ground truth [m]", "unit err_m", "unit ratio", "tukey err_m", "tukey ratio"],
                       st_rows))
    print()
    sum_rows = []
    for m, s in res.summaries.items():
        sum_rows.append([m, _fmt(s.rmse_m, 4), _fmt(s.median_error_m, 4), _fmt(s.p90_error_m, 4),
                         _fmt(s.max_error_m, 4), f"{100 * s.mean_error_ratio:.2f}%", s.n_frames, s.n_failed])
    print(format_table(["weighting", "rmse_m", "median_m", "p90_m", "max_m", "error_ratio", "frames", "failed"],
                       sum_rows))
    if res.health is not None:
        from indoorpose.maphealth.report import health_table, plot_health, write_report, write_updated_map

        print()
        print(health_table(res.health))
        write_report(res.health, out / "health.json")
        write_updated_map(res.health, res.site, out / "bc129_site_checked.yaml")
        plot_health(res.health, res.site, out / "map_health.png")
    atomic_write_text(out / "report.json", json.dumps(res.report(), indent=1) + "\n")
    markers_xy = np.array([m.center[:2] for m in res.site])
    plot_trajectory_top(out / "trajectory_top.png", truth, {m: res.estimates(m) for m in ("unit", "tukey")},
                        markers_xy, room_extent(), res.stations, title="BC129 demo: true path and estimates",
                        notes=_marker_notes(res, MOVED_TAGS if cfg.moved_tags else {}))
    plot_error_cdf(out / "error_cdf.png", {m: err[m] for m in ("unit", "tukey")}, title="BC129 demo: error CDF")

    from indoorpose.trajectories import write_tum

    stamps = np.arange(len(res.frames)) / 10.0  # frames at 10 Hz
    # every frame, named by its time stamp (track reads the stamps from the names); stations also by number
    (out / "frames").mkdir(exist_ok=True)
    (out / "stations").mkdir(exist_ok=True)
    for f, t in zip(res.frames, stamps):
        if f.image is not None:
            write_image(out / "frames" / f"{t:08.3f}.png", f.image)
            if f.station is not None:
                write_image(out / "stations" / f"station{f.station}.png", f.image)
    nan_R = np.full((3, 3), np.nan)
    write_tum(out / "groundtruth.tum", stamps, truth, [f.truth_R for f in res.frames])
    for m in ("unit", "tukey"):
        rots = [f.results[m].resection.R_world_to_cam if f.results[m].ok else nan_R for f in res.frames]
        write_tum(out / f"trajectory_{m}.tum", stamps, res.estimates(m), rots)
    res.site.save(out / "bc129_site.yaml")
    res.camera.save(out / "camera.yaml")
    print(f"\nwrote {out / 'report.json'}, {out / 'trajectory_top.png'}, {out / 'error_cdf.png'}, "
          f"{out / 'health.json'}, {out / 'map_health.png'}, {out / 'bc129_site_checked.yaml'} ({elapsed:.1f} s)")
    print(f"TUM trajectories (evo): {out / 'groundtruth.tum'}, {out / 'trajectory_unit.tum'}, "
          f"{out / 'trajectory_tukey.tum'}")
    args_site = f"--map {out / 'bc129_site.yaml'} --camera {out / 'camera.yaml'}"
    print(f"try: indoorpose locate {out / 'stations'} {args_site}")
    print(f"     indoorpose track {out / 'frames'} {args_site} --out {out / 'track.tum'}")
    print(f"     indoorpose evaluate {out / 'track.tum'} --compare {out / 'trajectory_unit.tum'} --truth "
          f"{out / 'groundtruth.tum'} --plot-dir {out / 'evaluation'}")
    return 0
