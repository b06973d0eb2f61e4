"""``indoorpose demo``: the built-in end-to-end run on synthetic BC129 data."""

from __future__ import annotations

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


def run(args) -> int:
    """Run the demo, print the tables, write report.json and the plots."""
    import numpy as np

    from indoorpose.cli._common import compiled_stream

    compiled_stream(args.command)

    from indoorpose.demo import (
        MOVED_TAGS,
        DemoConfig,
        frame_table,
        run_demo,
        station_table,
        summary_table,
        write_outputs,
    )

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
    if args.verbose:
        print(format_table(*frame_table(res)))
        print()
    print("Seed 002 Table 7 stations (error ratio = error / distance to the room origin):")
    print(format_table(*station_table(res)))
    print()
    print(format_table(*summary_table(res)))
    if res.health is not None:
        from indoorpose.maphealth.report import health_table

        print()
        print(health_table(res.health))
    write_outputs(res, out, cfg.moved_tags)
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
