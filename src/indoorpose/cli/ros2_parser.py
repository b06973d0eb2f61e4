"""``indoorpose ros2 node | play | echo``: ROS 2 over DDS (Cyclone DDS), no ROS install."""

from __future__ import annotations

import sys

from indoorpose.cli._common import add_quiet, float_in, int_in

__all__ = ["add_parser", "run_node_cmd", "run_play", "run_echo"]


def _common(p) -> None:
    p.add_argument("--domain", type=int_in(0, 232), metavar="N", help="DDS domain (default: ROS_DOMAIN_ID, else 0)")
    p.add_argument("--loopback", action="store_true",
                   help="this machine only: the shipped Cyclone DDS configuration (loopback interface, unicast "
                        "discovery), unless CYCLONEDDS_URI is set")


def add_parser(sub) -> None:
    """Register ``ros2`` and its subcommands."""
    from indoorpose.cli.locate_parser import add_solver_arguments
    from indoorpose.cli.track_parser import add_robot_arguments

    r = sub.add_parser("ros2", help="live on a ROS 2 robot over DDS, no ROS install (node, play, echo)",
                       description="A ROS 2 participant over Eclipse Cyclone DDS (pip install 'indoorpose[ros2]'): "
                                   "the camera's images in, poses and TF out (REP 105).")
    rsub = r.add_subparsers(dest="ros2_command", metavar="SUBCOMMAND")
    rsub.required = True
    n = rsub.add_parser("node", help="localize the camera of a running robot: images in, poses, TF and diagnostics out",
                        description="Subscribe to a camera (sensor_msgs/Image or CompressedImage, and CameraInfo) and "
                                    "publish /indoorpose/pose (PoseWithCovarianceStamped), /tf, /tf_static, "
                                    "/indoorpose/markers, /diagnostics and, with --initialpose, one /initialpose.")
    n.add_argument("--map", required=True, metavar="SITE.yaml")
    n.add_argument("--camera", metavar="CAMERA.yaml", help="default: the first CameraInfo on --camera-info-topic")
    n.add_argument("--image-topic", default="/camera/image_raw",
                   help="sensor_msgs/Image topic, or .../compressed for CompressedImage; image_rect*: rectified "
                        "(CameraInfo's P, no distortion). Default /camera/image_raw")
    n.add_argument("--camera-info-topic", default="/camera/camera_info", help="default /camera/camera_info")
    add_robot_arguments(n, live=True)
    n.add_argument("--initialpose", action="store_true",
                   help="publish /initialpose once when the pose has settled (5 fixes within seed 004's 10 cm), for "
                        "nav2's amcl")
    n.add_argument("--frames", type=int_in(1, 10**9), metavar="N", help="stop after N frames tracked")
    n.add_argument("--duration", type=float_in(0, 1e9, low_open=True), metavar="S", help="stop after S seconds")
    n.add_argument("--full-every", type=int_in(1, 1_000_000), default=15, metavar="K",
                   help="every K-th frame is searched in full (as track; default 15)")
    add_solver_arguments(n)
    _common(n)
    add_quiet(n)
    n.set_defaults(run=run_node_cmd)
    p = rsub.add_parser("play", help="replay a bag's messages onto DDS at their recorded rate",
                        description="Publish a ROS 1 / ROS 2 / MCAP bag's messages at their recorded rate, so that a "
                                    "live camera needs no robot.")
    p.add_argument("bag", metavar="BAG")
    p.add_argument("--topic", action="append", metavar="T", help="only this topic (repeatable; default all)")
    p.add_argument("--rate", type=float_in(0, 1000, low_open=True), default=1.0, help="speed factor (default 1)")
    p.add_argument("--loop", action="store_true", help="start again at the end (until Ctrl-C)")
    _common(p)
    add_quiet(p)
    p.set_defaults(run=run_play)
    e = rsub.add_parser("echo", help="print a topic's messages as JSON lines",
                        description="Print the messages on a ROS 2 topic as JSON lines (byte arrays over 64 bytes "
                                    "as their length).")
    e.add_argument("topic", metavar="TOPIC")
    e.add_argument("--type", metavar="pkg/msg/Name", help="the message type (default: known for indoorpose's and the "
                                                          "usual camera topics)")
    e.add_argument("--count", type=int_in(1, 10**9), metavar="N", help="stop after N messages")
    e.add_argument("--timeout", type=float_in(0, 1e9, low_open=True), metavar="S", help="stop after S seconds")
    e.add_argument("--best-effort", action="store_true", help="subscribe best effort (camera topics)")
    _common(e)
    e.set_defaults(run=run_echo)


def _signals():
    """A stop event set by SIGINT / SIGTERM, and the exit status each asks for (130, 143)."""
    import signal
    import threading

    stop = threading.Event()
    code = {"exit": 0}

    def handler(signum, frame) -> None:
        code["exit"] = 130 if signum == signal.SIGINT else 143
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return stop, code


def run_node_cmd(args) -> int:
    """Run the node; exit 0 when it stopped by --frames/--duration, 130/143 on SIGINT/SIGTERM, 1 when no frame
    was located, 2 on bad input."""
    from indoorpose.cli._common import compiled_stream

    compiled_stream(args.command)
    from indoorpose.camera import Camera
    from indoorpose.cli.locate_parser import locate_config
    from indoorpose.cli.track_parser import robot_frames
    from indoorpose.dds.bus import Bus
    from indoorpose.dds.names import check_topic
    from indoorpose.pipeline.marker_tracker import TrackerConfig
    from indoorpose.pipeline.track import TrackConfig
    from indoorpose.ros2_node import NodeConfig, run_node
    from indoorpose.sitemap import SiteMap

    site = SiteMap.load(args.map)
    camera = Camera.load(args.camera) if args.camera else None
    frames = robot_frames(args)
    if args.tf == "map-odom" and frames.base_to_camera is None:
        print("ros2 node: --tf map-odom: the camera's mounting comes from /tf_static (no --robot with "
              "base_to_camera)", file=sys.stderr)
    config = NodeConfig(image_topic=check_topic(args.image_topic),
                        camera_info_topic=check_topic(args.camera_info_topic),
                        frames=frames, tf_mode=args.tf, initialpose=args.initialpose, max_frames=args.frames,
                        duration_s=args.duration)
    stop, code = _signals()
    bus = Bus(args.domain, loopback=args.loopback)
    log = (lambda line: None) if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    with bus:
        stats = run_node(site, camera, config, locate_config(args),
                         TrackConfig(tracker=TrackerConfig(full_every=args.full_every)), bus=bus, stop=stop, log=log)
    print(f"ros2 node: {stats.received} frames received, {stats.tracked} tracked, {stats.located} located, "
          f"{stats.dropped} dropped, {stats.rejected} rejected; {stats.poses} poses published"
          + ("; /initialpose sent" if stats.initialpose_sent else ""), file=sys.stderr)
    if stats.latency_ms:
        import numpy as np

        lat = np.asarray(stats.latency_ms)
        print(f"ros2 node: image taken -> pose published: median {np.median(lat):.1f} ms, p99 "
              f"{np.percentile(lat, 99):.1f} ms (the last {len(lat)} frames)", file=sys.stderr)
    if code["exit"]:
        return code["exit"]
    return 0 if stats.located else 1


def run_play(args) -> int:
    """Replay; exit 0, 130/143 on SIGINT/SIGTERM, 2 on bad input."""
    from indoorpose.dds.bus import Bus
    from indoorpose.dds.replay import play_bag

    stop, code = _signals()
    with Bus(args.domain, loopback=args.loopback) as bus:
        stats = play_bag(args.bag, bus, args.topic, args.rate, args.loop, stop)
    if not args.quiet:
        print("ros2 play: " + ", ".join(f"{t} {n}" for t, n in stats.counts.items())
              + f" ({stats.loops} pass{'es' * (stats.loops != 1)})", file=sys.stderr)
    return code["exit"]


def run_echo(args) -> int:
    """Echo; exit 0 when messages came, 1 when none did before --timeout, 130 on SIGINT."""
    from indoorpose.dds.bus import Bus
    from indoorpose.dds.names import check_topic
    from indoorpose.dds.replay import echo_topic

    stop, code = _signals()
    bus = Bus(args.domain, loopback=args.loopback)
    n = echo_topic(bus, check_topic(args.topic), args.type, args.count, args.timeout,
                   write=lambda line: print(line, flush=True), stop=stop, best_effort=args.best_effort)
    return code["exit"] or (0 if n else 1)
