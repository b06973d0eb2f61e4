"""``indoorpose omniview features | teach | localize``: seed 003 [Gross2003]'s omniview MCL on recorded tours."""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from indoorpose.cli._common import (
    add_deprecated_alias,
    add_quiet,
    add_strict,
    expand_images,
    float_in,
    format_table,
    int_in,
    progress,
)
from indoorpose.vocabulary import COMPARISON_METHODS

__all__ = ["add_parser", "run_features", "run_teach", "run_localize", "teaching_error_scales"]


def add_parser(sub) -> None:
    """Register the subcommand and its three actions."""
    p = sub.add_parser("omniview", help="omnidirectional-camera MCL without markers (seed 003)",
                       description="Make tours from omni images, teach a reference graph, localize a tour.")
    act = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    f = act.add_parser("features", help="omni images + odometry CSV -> tour .npz")
    f.add_argument("images", nargs="+", metavar="IMAGE_OR_DIR")
    f.add_argument("--camera", required=True, metavar="OMNI.yaml", help="omni camera file (mirror centre, radii)")
    f.add_argument("--odometry", required=True, metavar="ODO.csv", help="x,y,phi[,stamp] per image, in order")
    f.add_argument("--sectors", type=int_in(1, 128), default=16)
    f.add_argument("--out", required=True, metavar="TOUR.npz")
    add_strict(f, "an image was skipped (unreadable, or not an omni image of the camera)")
    add_quiet(f)
    f.set_defaults(run=run_features)
    t = act.add_parser("teach", help="tour .npz -> reference graph .npz (+ .json)")
    t.add_argument("tour", metavar="TOUR.npz")
    t.add_argument("--position-threshold", type=float_in(0, 1e4, low_open=True), default=0.5, metavar="M")
    t.add_argument("--feature-threshold", type=float_in(0, 1e6, low_open=True), default=0.04)
    t.add_argument("--out", required=True, metavar="GRAPH.npz")
    t.set_defaults(run=run_teach)
    lo = act.add_parser("localize", help="particle filter over a tour; one estimate per step")
    lo.add_argument("tour", metavar="TOUR.npz")
    lo.add_argument("--graph", required=True, metavar="GRAPH.npz")
    lo.add_argument("--comparison", choices=COMPARISON_METHODS, default="soc",
                    help="observation comparison: selective (SOC, default) or complete (COC, L1 or L2)")
    add_deprecated_alias(lo, "--method", "--comparison", "comparison", choices=COMPARISON_METHODS,
                         why="--method is the pose solver in locate and track")
    lo.add_argument("--sigma", type=float_in(0, 1e6, low_open=True), default=0.1,
                    help="Gaussian observation model on mean absolute feature differences (seed: 0.1)")
    lo.add_argument("--variant", choices=["ours", "seed"], default="ours",
                    help="ours (default): the filter with its additions; seed: seed 003's plain filter (uniform "
                         "start, sigma on the raw errors, no gain tracking, no lock check). The options below "
                         "change either, from its own defaults")
    lo.add_argument("--error-scale", type=_scale, default=_UNSET, metavar="S",
                    help="divide observation errors by S (a number) or 'auto' (relative to the running RMS error "
                         "at the estimate); default: auto, the seed variant 1")
    lo.add_argument("--no-lock-check", action="store_true",
                    help="turn off the lock check (every 4th step the view against every node; the seed's filter "
                         "has none)")
    lo.add_argument("--resetting", action="store_true",
                    help="sensor resetting (AMCL's augmented MCL, alphas 0.01/0.2): faster recovery after a "
                         "kidnapping, worse under heavy occlusion")
    add_deprecated_alias(lo, "--start", "--global-start", "global_start", choices=["observation", "uniform"],
                         why="--start is a time in seconds in track")
    lo.add_argument("--global-start", choices=("observation", "uniform"), default=None,
                    help="global localization: samples drawn where the first view fits (default) or "
                         "uniform over the free space (the seed variant's default)")
    lo.add_argument("--gain-rate", type=float_in(0, 1), default=None, metavar="R",
                    help="track the illumination residual (one R/G/B gain vs the teaching tour) at this rate "
                         "per step (default 0.05); 0: off (the seed variant's default)")
    lo.add_argument("--samples", type=int_in(1, 1_000_000), default=6000)
    lo.add_argument("--grounded", type=int_in(0, 1_000_000), default=200)
    lo.add_argument("--seed", type=int, default=0)
    lo.add_argument("--out", required=True, metavar="EST.csv", help="step, x, y, phi, spread_m per step")
    add_quiet(lo)
    lo.set_defaults(run=run_localize)


def run_features(args) -> int:
    """Unwrap each omni image, take sector features, pair with the odometry rows."""
    from indoorpose._io.images import read_image
    from indoorpose.cli._common import check_outputs
    from indoorpose.imaging.omni import OmniCamera, Unwrapper, sector_features
    from indoorpose.readers.tours import TourData, read_odometry_csv, save_tour

    check_outputs({"--out": args.out}, inputs=[args.camera, args.odometry, *args.images])

    omni = OmniCamera.load(args.camera)
    if args.sectors < 1 or 128 % args.sectors:
        raise ValueError(f"--sectors must divide 128 (the panorama width), got {args.sectors}")
    odo, stamps = read_odometry_csv(args.odometry)
    paths = expand_images(args.images)
    if len(paths) != len(odo):
        raise ValueError(f"{len(paths)} images but {len(odo)} odometry rows in {args.odometry}")
    un = Unwrapper(omni, cols=128, rows=32)
    feats, keep, problems = [], [], []
    for i, p in enumerate(progress(paths, "features", quiet=args.quiet)):
        img, err = read_image(p, color=True)
        if img is None:
            problems.append(f"{err}; skipped")
            continue
        try:
            feats.append(sector_features(un(img, name=p), args.sectors))
        except ValueError as exc:
            problems.append(f"{exc}; skipped")
            continue
        keep.append(i)
    for msg in problems:
        print(f"indoorpose omniview features: {msg}", file=sys.stderr)
    if len(keep) < 2:
        raise ValueError(f"only {len(keep)} usable image(s): a tour needs at least 2")
    keep_a = np.array(keep)
    save_tour(args.out, TourData(odo[keep_a], np.array(feats), None, None if stamps is None else stamps[keep_a]))
    print(f"{args.out}: {len(keep)} steps, {args.sectors} sectors" + (f" ({len(problems)} image(s) skipped)"
                                                                       if problems else ""))
    return 1 if (problems and args.strict) else 0  # skipped images are listed; --strict makes them a failure


#: ``--error-scale`` not given (None means 'auto')
_UNSET = object()


def _scale(text: str) -> float | None:
    """``--error-scale``: 'auto' or a positive number."""
    if text.strip().lower() == "auto":
        return None
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'auto' or a positive number, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"expected 'auto' or a positive number, got {text!r}")
    return v


def run_teach(args) -> int:
    """Build and save a reference graph from a teaching tour."""
    from indoorpose.cli._common import check_outputs
    from indoorpose.filters.appearance import ReferenceGraph, TeachConfig
    from indoorpose.readers.tours import load_tour

    check_outputs({"--out": args.out, "sidecar": args.out + ".json"}, inputs=[args.tour])

    tour = load_tour(args.tour)
    cfg = TeachConfig(position_threshold_m=args.position_threshold, feature_threshold=args.feature_threshold)
    try:
        graph = ReferenceGraph.teach(tour.odometry, tour.features, cfg, metadata={"tour": str(args.tour)})
    except ValueError as exc:
        raise ValueError(f"{args.tour}: {exc}") from None
    graph.metadata["error_scale"] = teaching_error_scales(graph, tour.odometry, tour.features)
    graph.save(args.out)
    length = float(np.sum(np.linalg.norm(np.diff(tour.odometry[:, :2], axis=0), axis=1)))
    print(f"{args.out}: {len(graph)} nodes from {len(tour.odometry)} steps ({length:.0f} m)")
    return 0


def mcl_config(args):
    """The filter's settings from ``--comparison``, ``--samples``, ``--grounded``, ``--error-scale``,
    ``--global-start``, ``--no-lock-check``, ``--resetting`` and ``--gain-rate``, on top of ``--variant``'s
    defaults (ours, or the seed's plain filter)."""
    from dataclasses import replace

    from indoorpose.filters.omniview import (
        ErrorScaleConfig,
        GainConfig,
        LockCheckConfig,
        MCLConfig,
        ProposalConfig,
        RecoveryConfig,
    )

    base = MCLConfig.seed_filter() if args.variant == "seed" else MCLConfig()
    error_scale = base.scale.fixed if args.error_scale is _UNSET else args.error_scale
    return replace(
        base, n_samples=args.samples, n_grounded=args.grounded, method=args.comparison,
        lock=LockCheckConfig.off() if args.no_lock_check else base.lock,
        scale=ErrorScaleConfig(fixed=error_scale),
        proposal=base.proposal if args.global_start is None else ProposalConfig(start=args.global_start),
        recovery=RecoveryConfig.resetting() if args.resetting else base.recovery,
        gain=base.gain if args.gain_rate is None else GainConfig(rate=args.gain_rate))


def observation_model(args):
    """The Gaussian observation model of ``--sigma`` (the spread of the errors, in the error scale's units)."""
    from indoorpose.filters.omniview import GaussianModel

    return GaussianModel(args.sigma)


def run_localize(args) -> int:
    """Run the filter over a tour, write one row per step, print errors when the tour has truth."""
    from indoorpose.cli._common import compiled_stream

    compiled_stream(args.command)
    from indoorpose._io import atomic_write_text
    from indoorpose.cli._common import check_outputs
    from indoorpose.filters.appearance import ReferenceGraph
    from indoorpose.filters.omniview import OmniviewMCL
    from indoorpose.readers.tours import load_tour

    check_outputs({"--out": args.out}, inputs=[args.tour, args.graph, args.graph + ".json"])

    tour = load_tour(args.tour)
    graph = ReferenceGraph.load(args.graph)
    if tour.features.shape[1] != graph.n_sectors:
        raise ValueError(f"{args.tour} has {tour.features.shape[1]} sectors but {args.graph} has {graph.n_sectors}")
    config = mcl_config(args)
    mcl = OmniviewMCL(graph, config, np.random.default_rng(args.seed), observation_model(args))
    T = len(tour.odometry)
    poses, spread = np.empty((T, 3)), np.empty(T)
    for t in progress(range(T), "localize", quiet=args.quiet):
        s = mcl.step(tour.odometry[max(t - 1, 0)], tour.odometry[t], tour.features[t])
        poses[t], spread[t] = s.pose, s.spread_m
    lines = ["step,x,y,phi,spread_m"] + [f"{t},{p[0]:.4f},{p[1]:.4f},{p[2]:.5f},{s:.4f}"
                                          for t, (p, s) in enumerate(zip(poses, spread))]
    atomic_write_text(args.out, "\n".join(lines) + "\n")
    scale = config.scale.fixed
    msg = [f"{args.out}: {T} steps ({args.variant} filter, {args.comparison}, sigma {args.sigma:g}, error scale "
           f"{'auto, final %.3g' % mcl.error_scale if scale is None else '%.4g' % scale}, {args.samples} + "
           f"{args.grounded} grounded samples)"]
    if config.gain.rate > 0:
        msg.append("illumination residual (R, G, B gain vs the teaching tour): "
                   "" + " / ".join(f"{g:.3f}" for g in mcl.gain))
    if mcl.n_degenerate:
        msg.append(f"warning: {mcl.n_degenerate} step(s) had all-zero likelihoods; uniform weights used")
    if tour.truth is not None:
        # steps whose truth is missing (NaN rows) are left out of the summary, and counted
        known = np.all(np.isfinite(tour.truth[:, :2]), axis=1)
        e = np.hypot(*(poses[known, :2] - tour.truth[known, :2]).T)
        if e.size:
            msg.append(format_table(["steps", "mean error m", "sigma m", "median m", "losses % (> 2.5 m)"],
                                    [[int(e.size), f"{e.mean():.2f}", f"{e.std():.2f}", f"{np.median(e):.2f}",
                                      f"{100 * np.mean(e > 2.5):.2f}"]]))
        if not known.all():
            msg.append(f"note: {int((~known).sum())} of {T} steps have no truth (NaN rows) and are not in the errors")
    print("\n".join(msg))
    return 0


def teaching_error_scales(graph, odometry: np.ndarray, features: np.ndarray, n_max: int = 2000) -> dict:
    """Seed-unit error scales (SOC, COC) from the teaching tour's views that did not become nodes.

    Their errors against the graph's expected observation at their own (odometry) pose measure the
    camera's snapshot noise, as the seed's repeated snapshots at reference nodes do (Fig. 4); taken
    on the same tour they underestimate later changes, so the scale is a lower bound.
    """
    from indoorpose.filters.omniview import observation_errors, seed_error_scale

    steps = np.arange(len(odometry))
    rng = np.random.default_rng(0)
    pick = rng.choice(steps, size=min(n_max, len(steps)), replace=False)
    exp = graph.expected(odometry[pick], exact=True)
    out = {}
    for m in ("soc", "coc"):
        E = np.array([float(observation_errors(exp[i:i + 1], features[pick[i]], m)[0]) for i in range(len(pick))])
        E = E[E > 1e-9]  # the nodes themselves match exactly
        out[m] = seed_error_scale(E) if len(E) >= 20 else 1.0
    return out
