"""``indoorpose evaluate``: estimated trajectories against ground truth, in one table and one set of plots."""

from __future__ import annotations

import json
import sys

from indoorpose.cli._common import add_deprecated_alias, float_in

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
    """Register the subcommand."""
    p = sub.add_parser("evaluate", help="pose errors of trajectories against ground truth (TUM, EuRoC, KITTI, CSV, "
                                        "JSONL, ROS bags), as evo computes them",
                       description="Associate by time stamp (as evo), optionally align, and report the absolute "
                                   "position error (RMSE, mean, median, max, the error ratio, the fractions under "
                                   "5/10/15 cm, the loss rate), the absolute rotation error and, with --rpe, the "
                                   "relative pose error; plots of the paths, the errors over time and their CDF.")
    p.add_argument("estimates", nargs="+", metavar="ESTIMATE",
                   help="trajectory file(s): TUM, EuRoC .csv, KITTI poses, our .csv / .jsonl, or a ROS bag (.bag, "
                        ".db3, .mcap, ROS 2 folder) with --topic")
    p.add_argument("--truth", required=True, metavar="TRUTH", help="the ground truth, in any of those formats")
    p.add_argument("--compare", nargs="+", default=[], metavar="EST", help="more estimates for the same table")
    p.add_argument("--labels", nargs="+", metavar="NAME", help="names for the estimates (default: file names)")
    p.add_argument("--topic", metavar="TOPIC",
                   help="the estimates' bag topic (PoseStamped, PoseWithCovarianceStamped, Odometry, "
                        "TransformStamped) or TF transform /tf:PARENT.CHILD")
    p.add_argument("--truth-topic", metavar="TOPIC", help="the truth's bag topic or TF transform, as --topic")
    p.add_argument("--stamps", metavar="FILE", help="stamps of KITTI estimate poses (one number a row, seconds)")
    p.add_argument("--truth-stamps", metavar="FILE", help="stamps of KITTI truth poses")
    p.add_argument("--max-diff", type=float_in(0, 1e6, low_open=True), default=0.01, metavar="S",
                   help="association tolerance (default 0.01 s)")
    p.add_argument("--offset", type=float_in(-1e12, 1e12), default=0.0, metavar="S", help="added to the estimates' "
                                                                                          "stamps")
    p.add_argument("--align", choices=["none", "se3", "sim3", "origin"], default="none",
                   help="align each estimate to the truth first: se3 / sim3 (evo -a / -as), origin (the first "
                        "poses, evo --align_origin); default none (site frame)")
    p.add_argument("--horizontal", action="store_true", help="position errors in x, y only")
    p.add_argument("--loss-threshold", type=float_in(0, 1e6, low_open=True), default=2.5, metavar="M",
                   help="an error above M metres counts as a loss (default 2.5 m, seed 003)")
    add_deprecated_alias(p, "--loss", "--loss-threshold", "loss_threshold", type=float_in(0, 1e6, low_open=True),
                         why="--loss is the robust loss function in survey")
    p.add_argument("--rpe", type=float_in(0, 1e9, low_open=True), metavar="DELTA",
                   help="also the relative pose error over DELTA frames or metres (--rpe-unit), as evo_rpe")
    p.add_argument("--rpe-unit", choices=["frames", "m"], default="frames",
                   help="the unit of --rpe (default frames; m: path length travelled)")
    p.add_argument("--rpe-all-pairs", action="store_true",
                   help="an RPE pair from every pose (evo --all_pairs), not consecutive pairs")
    p.add_argument("--plot-dir", metavar="DIR", help="write trajectories.png, errors.png, cdf.png to DIR")
    add_deprecated_alias(p, "--plot", "--plot-dir", "plot_dir", type=str, why="--plot names one PNG file in other "
                                                                              "commands")
    p.add_argument("--json", metavar="OUT", help="write the full report (per-frame errors) to OUT")
    p.set_defaults(run=run)


def evaluation_config(args):
    """The :class:`EvaluationConfig` of the options."""
    from indoorpose.evaluation.evaluate import EvaluationConfig

    if (args.rpe_unit != "frames" or args.rpe_all_pairs) and args.rpe is None:
        raise ValueError("--rpe-unit and --rpe-all-pairs need --rpe DELTA")
    return EvaluationConfig(max_diff_s=args.max_diff, offset_s=args.offset, align=args.align,
                            horizontal=args.horizontal, loss_m=args.loss_threshold, rpe_delta=args.rpe,
                            rpe_unit=args.rpe_unit, rpe_all_pairs=args.rpe_all_pairs)


def run(args) -> int:
    """Evaluate; exit 0."""
    from indoorpose._io import atomic_write_text
    from indoorpose.cli._common import check_outputs, format_table
    from indoorpose.evaluation.evaluate import evaluate_poses, position_table, rotation_table, rpe_table
    from indoorpose.trajectories import read_poses

    check_outputs({"--json": args.json}, inputs=[args.truth, *args.estimates, *args.compare])

    files = list(args.estimates) + list(args.compare)
    names = args.labels
    if names is not None and len(names) != len(files):
        raise ValueError(f"--labels gives {len(names)} names for {len(files)} estimates")
    config = evaluation_config(args)
    truth = read_poses(args.truth, "truth", topic=args.truth_topic, stamps_file=args.truth_stamps)
    for note in truth.notes:
        print(f"warning: {note}", file=sys.stderr)
    evs = []
    for k, f in enumerate(files):
        est = read_poses(f, names[k] if names else None, topic=args.topic, stamps_file=args.stamps)
        ev = evaluate_poses(est, truth, config)
        for note in (*est.notes, *ev.notes):
            print(f"warning: {note}", file=sys.stderr)
        if ev.n_matched < len(est.stamps):
            te = est.stamps + args.offset
            print(f"warning: {f}: only {ev.n_matched} of {len(est.stamps)} frames matched the truth within "
                  f"{args.max_diff:g} s (estimate {te.min():.3f}-{te.max():.3f} s, truth "
                  f"{truth.stamps.min():.3f}-{truth.stamps.max():.3f} s)", file=sys.stderr)
        evs.append(ev)
    what = ("horizontal " if args.horizontal else "") + "position error, m" + (
        f"; aligned ({args.align})" if args.align != "none" else "")
    print(f"evaluate: {what}; truth {args.truth} ({len(truth.stamps)} poses); matched within {args.max_diff:g} s")
    print(format_table(*position_table(evs, config)))
    if any(ev.rot_errors_deg is not None for ev in evs):
        print("rotation error, deg (the angle of R_estimate^T R_truth)")
        print(format_table(*rotation_table(evs)))
    if args.rpe is not None:
        pairs = "all pairs" if args.rpe_all_pairs else "consecutive pairs"
        print(f"relative pose error over {args.rpe:g} {args.rpe_unit} ({pairs} of the estimate's poses): "
              "translation m, rotation deg")
        print(format_table(*rpe_table(evs)))
    from indoorpose._io import output_group

    written = []
    with output_group():  # the plots and the report land together, or none of them (Ctrl-C, a full disk)
        if args.plot_dir:
            from indoorpose.evaluation.plots import plot_evaluation

            written = plot_evaluation(args.plot_dir, evs, truth.positions)
        if args.json:
            atomic_write_text(args.json, json.dumps({"truth": str(args.truth), "config": vars(config),
                                                     "estimates": [ev.to_dict() for ev in evs]}, indent=1))
    if written:
        print("wrote " + ", ".join(written))
    return 0
