"""``indoorpose simulate``: synthetic inputs for trying the other commands (calibration photos, survey
photos, a walk with a camera for ``track``, a store for ``omniview``)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from indoorpose.cli._common import add_deprecated_alias, add_quiet, float_in, int_in

__all__ = ["add_parser", "run_boards", "run_survey_photos", "run_walk", "run_store", "run_streams", "run_commands",
           "run_rig", "run_refs"]


def add_parser(sub) -> None:
    """Register the subcommand."""
    p = sub.add_parser("simulate", help="synthetic inputs with known truth: calibration and survey photos, walks, "
                       "store tours, sensor streams, a rig, command files",
                       description="Synthetic data with known truth, to try a pipeline end to end.")
    ssub = p.add_subparsers(dest="what", metavar="WHAT")
    ssub.required = True
    _add_boards(ssub)
    _add_survey(ssub)
    _add_walk(ssub)
    _add_store(ssub)
    _add_streams(ssub)
    _add_rig(ssub)
    _add_refs(ssub)
    _add_commands(ssub)


def _add_boards(ssub) -> None:
    """``simulate boards``."""
    b = ssub.add_parser("boards", help="rendered photos of a calibration pattern through a known camera",
                        description="Photos of a pattern at random poses through a distorted camera; the true "
                                    "camera is written as truth_camera.yaml beside them.")
    b.add_argument("--pattern", choices=["chessboard", "charuco", "circles", "acircles"], default="chessboard")
    b.add_argument("--grid", default="9x6", metavar="COLSxROWS", help="as calibrate --grid (default 9x6)")
    add_deprecated_alias(b, "--size", "--grid", "grid", why="--size is a length in metres in other commands")
    b.add_argument("--square", type=float_in(0, 1, low_open=True), default=0.025, metavar="M")
    b.add_argument("--images", type=int_in(1, 1000), default=20, metavar="N", help="number of photos (default 20)")
    add_deprecated_alias(b, "--n", "--images", "images", type=int_in(1, 1000),
                         why="every simulate command counts the images it writes with --images")
    b.add_argument("--camera", metavar="CAMERA.yaml", help="camera to render with (default: 1280x720, f 1255 px, "
                   "mild barrel distortion, as seed 002's webcam)")
    b.add_argument("--max-tilt", type=float_in(0, 80), default=45.0, metavar="DEG")
    b.add_argument("--noise", type=float_in(0, 100), default=2.0, help="pixel noise, grey levels (default 2)")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--out", required=True, metavar="DIR")
    add_quiet(b)
    b.set_defaults(run=run_boards)


def _add_survey(ssub) -> None:
    """``simulate survey``."""
    v = ssub.add_parser("survey", help="rendered survey photos of room BC129 with a control file",
                        description="Photos of seed 002's room BC129 (44 AprilTags) from a survey walk (overview, "
                                    "along the walls, corners), with the camera file, a control file of three tags "
                                    "and the true site map, for trying 'indoorpose survey'.")
    v.add_argument("--out", required=True, metavar="DIR")
    v.add_argument("--overview", type=int_in(0, 1000), default=20, help="photos from near the middle (default 20)")
    v.add_argument("--close", type=int_in(0, 1000), default=40, help="photos along the walls (default 40)")
    v.add_argument("--scale", type=float_in(0.1, 1), default=1.0,
                   help="image scale of the 12 MP survey camera (0.5: 3 MP, four times faster)")
    v.add_argument("--seed", type=int, default=0)
    add_quiet(v)
    v.set_defaults(run=run_survey_photos)


def _add_walk(ssub) -> None:
    """``simulate walk``."""
    w = ssub.add_parser("walk", help="a camera walking around room BC129: frames, map, camera and truth (track)",
                        description="Frames of a hand-held camera walking a loop in seed 002's room BC129 (44 "
                                    "AprilTags), through a wide-angle lens, each with its own pixel noise: frames/ "
                                    "(named by their time stamps), site.yaml, camera.yaml and groundtruth.tum, for "
                                    "trying 'indoorpose track' and 'indoorpose evaluate'.")
    w.add_argument("--out", required=True, metavar="DIR")
    w.add_argument("--frames", type=int_in(2, 100_000), default=180, help="number of frames (default 180: 6 s at 30 "
                                                                          "fps)")
    w.add_argument("--fps", type=float_in(0, 1000, low_open=True), default=30.0, help="frame rate (default 30)")
    w.add_argument("--noise", type=float_in(0, 100), nargs=2, default=[2.0, 4.0], metavar=("LOW", "HIGH"),
                   help="pixel noise of each frame, drawn from LOW-HIGH grey levels (default 2 4)")
    w.add_argument("--seed", type=int, default=0)
    w.add_argument("--video", action="store_true", help="also walk.mp4 (MPEG-4, the frames at --fps)")
    w.add_argument("--bag", action="store_true",
                   help="also bag/, a ROS 2 bag: /camera/image_raw (mono8) and /camera/image_raw/compressed")
    w.add_argument("--changed", action="store_true",
                   help="the room as found after its survey: 4 tags moved (2, 4, 8, 15 cm, the last turned 10 deg), "
                        "2 taken down, 3 new ones put up; site.yaml stays the survey, changes.json holds the truth "
                        "(for 'indoorpose map check')")
    add_quiet(w)
    w.set_defaults(run=run_walk)


def _add_store(ssub) -> None:
    """``simulate store``."""
    s = ssub.add_parser("store", help="a simulated home store's teaching tour and unknown tours (omniview)",
                        description="Seed 003's home store: the teaching tour (teach.npz) and unknown tours "
                                    "(ut1.npz, ...) driven later under changed illumination, with people near the "
                                    "robot, sector features and true poses, for trying 'indoorpose omniview "
                                    "teach / localize'; optionally the first frames of ut1 as omni images with "
                                    "odo.csv and omni.yaml, for 'indoorpose omniview features'.")
    s.add_argument("--out", required=True, metavar="DIR")
    s.add_argument("--store", choices=("full", "small"), default="full",
                   help="full: 50 x 45 m, every aisle taught (~3.3 km); small: 30 x 24 m, 200 m teaching tour")
    s.add_argument("--tours", type=int_in(1, 100), default=1, help="unknown tours (default 1)")
    s.add_argument("--length", type=float_in(0, 100_000, low_open=True), default=100.0, metavar="M",
                   help="length of each unknown tour")
    s.add_argument("--occlusion", type=float_in(0, 100), default=0.0, metavar="PCT",
                   help="artificial occlusion of the unknown views (seed III-D.4), 0-100 %%")
    s.add_argument("--images", type=int_in(0, 100_000), default=0, metavar="N",
                   help="also write ut1's first N views as 640x480 omni images (omni_frames/, odo.csv, omni.yaml)")
    s.add_argument("--seed", type=int, default=0, help="store layout and tours")
    s.set_defaults(run=run_store)


def _add_streams(ssub) -> None:
    """``simulate streams``."""
    f = ssub.add_parser("streams", help="odometry, IMU and UWB streams of a robot on a circle (fuse)",
                        description="A robot driving a 3 m circle around (5, 4) from (5, 1) in a 10 x 8 m room with "
                                    "four UWB anchors: odo.csv (t,v,omega), imu.csv (t,omega), uwb.csv "
                                    "(t,anchor,range, some non-line-of-sight), anchors.csv (id,x,y,z) and "
                                    "truth.tum, for trying 'indoorpose fuse'.")
    f.add_argument("--out", required=True, metavar="DIR")
    f.add_argument("--duration", type=float_in(0, 3600, low_open=True), default=30.0, metavar="S",
                   help="seconds driven (default 30)")
    f.add_argument("--rate", type=float_in(0, 1000, low_open=True), default=20.0, metavar="HZ",
                   help="odometry and IMU rate; UWB at half of it (default 20)")
    f.add_argument("--outliers", type=float_in(0, 100), default=5.0, metavar="PCT",
                   help="share of UWB ranges 3 m too long (default 5 %%)")
    f.add_argument("--seed", type=int, default=0)
    f.set_defaults(run=run_streams)


def _add_rig(ssub) -> None:
    """``simulate rig``."""
    g = ssub.add_parser("rig", help="seed 002's three-camera rig in BC129: one image folder per camera, rig.yaml",
                        description="Views of seed 002's three-camera rig (cameras 139, 145, 141, 120 degrees apart) "
                                    "at the seed's BC129 positions (Table 7): a folder of images per camera (the "
                                    "i-th image of each is frame i), rig.yaml with cam139.yaml, site.yaml (44 "
                                    "tags) and truth.csv, for trying 'indoorpose locate --rig'.")
    g.add_argument("--out", required=True, metavar="DIR")
    g.add_argument("--positions", type=int_in(1, 7), default=3, help="the seed's positions 1..N (default 3)")
    g.add_argument("--seed", type=int, default=0, help="rendering noise")
    g.set_defaults(run=run_rig)


def _add_refs(ssub) -> None:
    """``simulate refs``."""
    r = ssub.add_parser("refs", help="reference panoramas with their poses and a query view (retrieval)",
                        description="Grey panoramas of a small simulated store (seed 003's plan) at the places of a "
                                    "taught reference graph: refs/NNN.png, refs_poses.csv (x,y,phi per image, in "
                                    "order), and view.png, a view from a later tour under changed illumination "
                                    "with people about, with its true pose in view_pose.csv, for trying "
                                    "'indoorpose retrieval index / query'.")
    r.add_argument("--out", required=True, metavar="DIR")
    r.add_argument("--images", type=int_in(2, 10_000), default=200, help="reference images (default 200)")
    r.add_argument("--seed", type=int, default=0, help="store layout, tours and noise")
    r.set_defaults(run=run_refs)


def _add_commands(ssub) -> None:
    """``simulate commands``."""
    c = ssub.add_parser("commands", help="seed 002's command file (Listing 2) for 'indoorpose drive'",
                        description="Write seed 002's Listing 2: turn right 1-3 s, forward 4-4.8 s, back 5-7.5 s.")
    c.add_argument("--out", required=True, metavar="COMMANDS.txt")
    c.set_defaults(run=run_commands)


def run_boards(args) -> int:
    """Render the photos."""
    import numpy as np

    from indoorpose._io import write_image
    from indoorpose.calibration import Pattern, parse_size
    from indoorpose.camera import Camera
    from indoorpose.cli._common import progress
    from indoorpose.sim.boards import board_views, render_board, seed002_webcam

    cols, rows = parse_size(args.grid)
    pattern = Pattern(args.pattern, cols, rows, args.square)
    camera = Camera.load(args.camera) if args.camera else seed002_webcam()
    if camera.image_size is None:
        raise ValueError(f"{args.camera}: the camera needs width and height to render")
    rng = np.random.default_rng(args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    views = board_views(pattern, camera, rng, args.images, max_tilt_deg=args.max_tilt)
    for i, v in enumerate(progress(views, "render", quiet=args.quiet)):
        write_image(out / f"board_{i:03d}.png", render_board(pattern, camera, v, rng, noise=args.noise))
    camera.save(out / "truth_camera.yaml")
    print(f"wrote {len(views)} photos of a {args.pattern} {cols}x{rows} ({args.square * 1000:g} mm) and "
          f"truth_camera.yaml to {out}")
    return 0


def run_survey_photos(args) -> int:
    """Render the survey walk through BC129."""
    import numpy as np

    from indoorpose._io import write_image
    from indoorpose.cli._common import progress
    from indoorpose.sim.render import Renderer, RenderOptions
    from indoorpose.sim.sites import BC129_EXTENT_M, bc129_room, bc129_site
    from indoorpose.sim.survey_photos import CONTROL_IDS, FAMILY, survey_camera, survey_photo_poses
    from indoorpose.sitemap import SiteMap

    if not 0.1 <= args.scale <= 1.0:
        raise ValueError(f"--scale must be in [0.1, 1], got {args.scale}")
    site = bc129_site()
    cam = survey_camera().scaled(args.scale)
    poses = survey_photo_poses(BC129_EXTENT_M, args.overview, args.close, pan_rad=0.9, per_corner=4, site=site,
                               camera=cam)
    out = Path(args.out)
    (out / "photos").mkdir(parents=True, exist_ok=True)
    ren = Renderer(site, cam, RenderOptions(noise_std=2.0, blur_sigma=0.6), room=bc129_room())
    rng = np.random.default_rng(args.seed)
    for k, (R, S) in enumerate(progress(poses, "render", quiet=args.quiet)):
        write_image(out / "photos" / f"photo_{k + 1:03d}.png", ren.render(R, S, rng).image)
    cam.save(out / "camera.yaml")
    SiteMap([site.marker(FAMILY, i) for i in CONTROL_IDS]).save(out / "control.yaml")
    site.save(out / "truth_site.yaml")
    print(f"wrote {len(poses)} photos ({cam.width}x{cam.height}), camera.yaml, control.yaml (tags "
          f"{', '.join(map(str, CONTROL_IDS))}) and truth_site.yaml to {out}")
    return 0


def run_walk(args) -> int:
    """Render the walk; write the frames, the map, the camera and the true trajectory."""
    import numpy as np

    from indoorpose._io import write_image
    from indoorpose.cli._progress import progress_bar
    from indoorpose.sim.sequences import bc129_walk
    from indoorpose.trajectories import write_euroc, write_tum

    if args.frames < 2 or not args.fps > 0:
        raise ValueError(f"--frames must be at least 2 and --fps positive, got {args.frames}, {args.fps}")
    low, high = args.noise
    if not 0 <= low <= high:
        raise ValueError(f"--noise LOW HIGH must satisfy 0 <= LOW <= HIGH, got {low} {high}")
    out = Path(args.out)
    (out / "frames").mkdir(parents=True, exist_ok=True)
    bar = progress_bar(args.frames, "render", "frame", quiet=args.quiet)  # a bar on a terminal, lines in a log
    changes = _changes(args.seed, args.frames, args.fps) if args.changed else None
    site, cam, frames = bc129_walk(args.frames, np.random.default_rng(args.seed), fps=args.fps,
                                   noise_range=(low, high), progress=lambda: bar.update(1),
                                   world=changes.world if changes else None)
    bar.close()
    t0 = 1700000000.0  # stamps in the file names, as TUM RGB-D datasets name their frames
    for f in frames:
        write_image(out / "frames" / f"{t0 + f.stamp_s:.6f}.png", f.image)
    site.save(out / "site.yaml")
    cam.save(out / "camera.yaml")
    truth = ([t0 + f.stamp_s for f in frames], [f.camera_center for f in frames], [f.R_world_to_cam for f in frames])
    write_tum(out / "groundtruth.tum", *truth)
    write_euroc(out / "groundtruth_euroc.csv", *truth)  # the same truth in EuRoC's layout
    extra = []
    if changes is not None:
        _write_changes(out / "changes.json", changes)
        extra.append("changes.json")
    if args.video:
        from indoorpose.sim.recordings import write_video

        write_video(out / "walk.mp4", [f.image for f in frames], args.fps)
        extra.append("walk.mp4")
    if args.bag:
        from indoorpose.sim.recordings import BAG_TOPIC, TRUTH_TOPIC, write_ros2_bag

        write_ros2_bag(out / "bag", [f.image for f in frames], [t0 + f.stamp_s for f in frames], camera=cam,
                       truth=([f.camera_center for f in frames], [f.R_world_to_cam for f in frames]))
        extra.append(f"bag/ ({BAG_TOPIC}, its camera_info, the truth on {TRUTH_TOPIC})")
    print(f"wrote {len(frames)} frames ({cam.width}x{cam.height}, {args.fps:g} fps, noise {low:g}-{high:g}), "
          f"site.yaml, camera.yaml, groundtruth.tum (and _euroc.csv){''.join(', ' + e for e in extra)} to {out}")
    return 0


def _changes(seed: int, n_frames: int, fps: float):
    """The walk's changed room: moves and removals among the tags the walk sees well, additions beside them."""
    import numpy as np

    from indoorpose.sim.map_changes import change_site, well_seen
    from indoorpose.sim.sequences import walk_camera, walk_poses
    from indoorpose.sim.sites import bc129_site

    site = bc129_site()
    _, Rs, Cs = walk_poses(n_frames, fps, start_angle=np.pi)  # the poses bc129_walk renders
    pool = well_seen(site, walk_camera(), Rs, Cs, min_frames=max(3, n_frames // 8))
    if len(pool) < 6:
        raise ValueError(f"--changed: a walk of {n_frames} frames sees {len(pool)} tags well; give more --frames")
    return change_site(site, np.random.default_rng([seed, 35]), candidates=pool)


def _write_changes(path, changes) -> None:
    import json

    from indoorpose._io import atomic_write_text

    def pose(m):
        return {"center": [round(float(v), 5) for v in m.center], "normal": [round(float(v), 5) for v in m.normal],
                "up": [round(float(v), 5) for v in m.up], "size": m.size}

    doc = {"moved": [{"family": k[0], "id": k[1], **pose(m)} for k, m in changes.moved.items()],
           "removed": [{"family": k[0], "id": k[1]} for k in changes.removed],
           "added": [{"family": k[0], "id": k[1], **pose(m)} for k, m in changes.added.items()]}
    atomic_write_text(path, json.dumps(doc, indent=1) + "\n")


def run_store(args) -> int:
    """Drive the teaching tour and the unknown tours through a simulated store; write the tour files."""
    import numpy as np

    from indoorpose._io import atomic_write_text, write_image
    from indoorpose.imaging.omni import OmniCamera
    from indoorpose.readers.tours import TourData, save_tour
    from indoorpose.sim.store import omni_image_from_panorama
    from indoorpose.sim.store_world import QUICK_STORE, build_store_scene, unknown_tour_features

    if args.tours < 1 or not args.length > 0:
        raise ValueError(f"--tours must be at least 1 and --length positive, got {args.tours}, {args.length}")
    if not 0 <= args.occlusion <= 100:
        raise ValueError(f"--occlusion must be in [0, 100], got {args.occlusion}")
    if args.images < 0:
        raise ValueError(f"--images must be >= 0, got {args.images}")
    small = args.store == "small"
    print(f"simulate store: building the {args.store} store and driving its teaching tour ...", file=sys.stderr,
          flush=True)
    t0 = time.perf_counter()
    world = build_store_scene(args.seed, 200.0, QUICK_STORE) if small else build_store_scene(args.seed)
    print(f"simulate store: {len(world.teach.truth)} teaching steps in {time.perf_counter() - t0:.0f} s",
          file=sys.stderr)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t = world.teach
    save_tour(out / "teach.npz", TourData(t.odometry, world.teach_features, t.truth, t.stamps))
    rng = np.random.default_rng([args.seed, 60])
    written = []
    for k in range(args.tours):
        print(f"simulate store: unknown tour {k + 1} of {args.tours} ({args.length:g} m) ...", file=sys.stderr,
              flush=True)
        tour, F, pano = unknown_tour_features(world, rng, args.length, args.occlusion, panoramas=True)
        save_tour(out / f"ut{k + 1}.npz", TourData(tour.odometry, F, tour.truth, tour.stamps))
        written.append(f"ut{k + 1}.npz ({len(F)} steps, {tour.length_m:.0f} m)")
        if k == 0 and args.images:
            n = min(args.images, len(F))
            omni = OmniCamera()
            (out / "omni_frames").mkdir(exist_ok=True)
            for i in range(n):  # the tour's own views (people, illumination, occlusion) as the mirror sees them
                write_image(out / "omni_frames" / f"frame_{i:04d}.png", omni_image_from_panorama(pano[i], omni))
            omni.save(out / "omni.yaml")
            rows = ["x,y,phi,stamp"] + [f"{x:.4f},{y:.4f},{p:.5f},{s:.2f}" for (x, y, p), s in
                                        zip(tour.odometry[:n], tour.stamps[:n])]
            atomic_write_text(out / "odo.csv", "\n".join(rows) + "\n")
            written.append(f"omni_frames/ ({n} images), odo.csv, omni.yaml")
    print(f"{out}: teach.npz ({len(t.truth)} steps, {t.length_m:.0f} m), " + ", ".join(written))
    return 0


def run_streams(args) -> int:
    """Write the circle drive's streams, anchors and truth."""
    import numpy as np
    from scipy.spatial.transform import Rotation

    from indoorpose._io import atomic_write_text, output_group
    from indoorpose.sim.streams import ANCHORS, circle_run
    from indoorpose.trajectories import write_tum

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    run = circle_run(np.random.default_rng(args.seed), args.duration, 1.0 / args.rate, args.outliers / 100.0)
    t, x, y, phi = run.truth.T
    R_body_to_world = Rotation.from_euler("z", phi.reshape(-1, 1)).as_matrix()
    with output_group():
        atomic_write_text(out / "odo.csv", "t,v,omega\n" + "".join(f"{a:.3f},{b:.6f},{w:.6f}\n"
                                                                   for a, b, w in run.odometry))
        atomic_write_text(out / "imu.csv", "t,omega,sigma\n" + "".join(f"{a:.3f},{w:.6f},0.005\n" for a, w in run.imu))
        atomic_write_text(out / "uwb.csv", "t,anchor,range\n" + "".join(f"{a:.3f},{k},{r:.4f}\n"
                                                                        for a, k, r in run.uwb))
        atomic_write_text(out / "anchors.csv", "id,x,y,z\n" + "".join(f"{k},{ax},{ay},{az}\n"
                                                                      for k, (ax, ay, az) in ANCHORS.items()))
        write_tum(out / "truth.tum", t, np.column_stack([x, y, np.zeros_like(x)]),
                  np.transpose(R_body_to_world, (0, 2, 1)))
    print(f"wrote {len(run.odometry)} odometry and IMU rows, {len(run.uwb)} UWB ranges ({run.outliers} "
          f"non-line-of-sight), anchors.csv and truth.tum to {out} (start: --initial-pose 5,1,0)")
    return 0


def run_commands(args) -> int:
    """Write seed 002's command file."""
    from indoorpose._io import atomic_write_text
    from indoorpose.sim.streams import SEED_COMMAND_FILE

    atomic_write_text(args.out, SEED_COMMAND_FILE)
    print(f"{args.out}: seed 002's Listing 2 ({SEED_COMMAND_FILE.count(chr(10))} commands)")
    return 0


def run_rig(args) -> int:
    """Render the rig's views at the seed's positions; write the folders, the rig, the map and the truth."""
    import numpy as np

    from indoorpose._io import atomic_write_text, write_image
    from indoorpose.geometry import world_to_body_from_yaw
    from indoorpose.sim.render import Renderer, RenderOptions
    from indoorpose.sim.sites import bc129_rig_poses, bc129_room, bc129_site, seed002_rig

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    site, rig = bc129_site(), seed002_rig()
    renderer = Renderer(site, rig.cameras[0].camera, RenderOptions(noise_std=2.0, blur_sigma=0.5, gradient=0.2),
                        room=bc129_room())
    rng = np.random.default_rng(args.seed)
    poses = bc129_rig_poses()[:args.positions]
    for cam in rig:
        (out / cam.name).mkdir(exist_ok=True)
    rows = ["frame,position,x,y,z,yaw_deg"]
    for i, pose in enumerate(poses):
        R_world_to_rig = world_to_body_from_yaw(pose["yaw_rad"])
        for cam in rig:
            Rc, Cc = cam.pose_world(R_world_to_rig, pose["center"])
            write_image(out / cam.name / f"frame_{i:03d}.png", renderer.render(Rc, Cc, rng).image)
        x, y, z = pose["center"]
        rows.append(f"{i},{pose['position']},{x:.4f},{y:.4f},{z:.4f},{np.degrees(pose['yaw_rad']):.2f}")
    rig.cameras[0].camera.save(out / "cam139.yaml")
    rig.save(out / "rig.yaml")
    site.save(out / "site.yaml")
    atomic_write_text(out / "truth.csv", "\n".join(rows) + "\n")
    print(f"wrote {len(poses)} frames of {len(rig)} cameras ({', '.join(rig.names)}/), rig.yaml, cam139.yaml, "
          f"site.yaml and truth.csv to {out}")
    return 0


def run_refs(args) -> int:
    """Render reference panoramas at graph nodes, their poses, and one query view with its truth."""
    import numpy as np

    from indoorpose._io import atomic_write_text, output_group, write_image
    from indoorpose.filters.appearance import ReferenceGraph
    from indoorpose.sim.store import Viewing, make_tour, render_panoramas
    from indoorpose.sim.store_world import QUICK_STORE, TEST_ODOMETRY_NOISE, build_store_scene, grey_panoramas

    out = Path(args.out)
    (out / "refs").mkdir(parents=True, exist_ok=True)
    world = build_store_scene(args.seed, 200.0, QUICK_STORE)
    rng = np.random.default_rng([args.seed, 60])
    # the references sit at the nodes of the graph the teaching tour teaches (as the experiments' worlds)
    nodes = ReferenceGraph.teach(world.teach.odometry, world.teach_features).poses
    pick = np.unique(np.linspace(0, len(nodes) - 1, min(args.images, len(nodes))).round().astype(int))
    refs = grey_panoramas(render_panoramas(world.plan, nodes[pick], Viewing(), rng))
    tour = make_tour(world.plan, rng, 20.0, odometry_noise=TEST_ODOMETRY_NOISE)
    view = Viewing(luminance=0.97, color_temperature=0.01, pixel_noise=0.03)
    query = grey_panoramas(render_panoramas(world.plan, tour.truth[-1:], view, rng))[0]
    with output_group():
        for k, img in enumerate(refs):
            write_image(out / "refs" / f"{k:03d}.png", img)
        wrap = lambda a: float(np.angle(np.exp(1j * a)))  # noqa: E731 - headings in (-pi, pi]
        atomic_write_text(out / "refs_poses.csv", "x,y,phi\n" + "".join(f"{x:.3f},{y:.3f},{wrap(p):.4f}\n"
                                                                        for x, y, p in nodes[pick]))
        write_image(out / "view.png", query)
        x, y, p = tour.truth[-1]
        p = wrap(p)
        atomic_write_text(out / "view_pose.csv", f"x,y,phi\n{x:.3f},{y:.3f},{p:.4f}\n")
    print(f"wrote {len(refs)} reference panoramas ({refs.shape[2]} x {refs.shape[1]}) to {out / 'refs'}, "
          f"refs_poses.csv, view.png (true pose {x:.2f}, {y:.2f}, {p:.2f} in view_pose.csv)")
    return 0
