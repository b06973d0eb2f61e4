"""``indoorpose simulate``: synthetic inputs for trying the other commands (calibration photos)."""

from __future__ import annotations

from pathlib import Path

__all__ = ["add_parser", "run_boards", "run_survey_photos"]


def add_parser(sub) -> None:
    """Register the subcommand."""
    p = sub.add_parser("simulate", help="write synthetic inputs (pattern photos for calibrate)",
                       description="Synthetic data with known truth, to try a pipeline end to end.")
    ssub = p.add_subparsers(dest="what", metavar="WHAT")
    ssub.required = True
    b = ssub.add_parser("boards", help="rendered photos of a calibration pattern through a known camera",
                        description="Photos of a pattern at random poses through a distorted camera; the true "
                                    "camera is written as truth_camera.yaml beside them.")
    b.add_argument("--pattern", choices=["chessboard", "charuco", "circles", "acircles"], default="chessboard")
    b.add_argument("--size", default="9x6", metavar="COLSxROWS")
    b.add_argument("--square", type=float, default=0.025, metavar="M")
    b.add_argument("--n", type=int, default=20, help="number of photos (default 20)")
    b.add_argument("--camera", metavar="CAMERA.yaml", help="camera to render with (default: 1280x720, f 1255 px, "
                   "mild barrel distortion, as seed 002's webcam)")
    b.add_argument("--max-tilt", type=float, default=45.0, metavar="DEG")
    b.add_argument("--noise", type=float, default=2.0, help="pixel noise, grey levels (default 2)")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--out", required=True, metavar="DIR")
    b.set_defaults(run=run_boards)
    v = ssub.add_parser("survey", help="rendered survey photos of room BC129 with a control file",
                        description="Photos of seed 002's room BC129 (44 AprilTags) from a survey walk (overview, "
                                    "along the walls, corners), with the camera file, a control file of three tags "
                                    "and the true site map, for trying 'indoorpose survey'.")
    v.add_argument("--out", required=True, metavar="DIR")
    v.add_argument("--overview", type=int, default=20, help="photos from near the middle (default 20)")
    v.add_argument("--close", type=int, default=40, help="photos along the walls (default 40)")
    v.add_argument("--scale", type=float, default=1.0,
                   help="image scale of the 12 MP survey camera (0.5: 3 MP, four times faster)")
    v.add_argument("--seed", type=int, default=0)
    v.set_defaults(run=run_survey_photos)


def run_boards(args) -> int:
    """Render the photos."""
    import cv2
    import numpy as np

    from indoorpose.calibration import Pattern, parse_size
    from indoorpose.camera import Camera
    from indoorpose.cli._common import progress
    from indoorpose.sim.boards import board_views, render_board, seed002_webcam

    if args.n < 1:
        raise ValueError(f"--n must be at least 1, got {args.n}")
    cols, rows = parse_size(args.size)
    pattern = Pattern(args.pattern, cols, rows, args.square)
    camera = Camera.load(args.camera) if args.camera else seed002_webcam()
    if camera.image_size is None:
        raise ValueError(f"{args.camera}: the camera needs width and height to render")
    rng = np.random.default_rng(args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    views = board_views(pattern, camera, rng, args.n, max_tilt_deg=args.max_tilt)
    for i, v in enumerate(progress(views, "render")):
        cv2.imwrite(str(out / f"board_{i:03d}.png"), render_board(pattern, camera, v, rng, noise=args.noise))
    camera.save(out / "truth_camera.yaml")
    print(f"wrote {len(views)} photos of a {args.pattern} {cols}x{rows} ({args.square * 1000:g} mm) and "
          f"truth_camera.yaml to {out}")
    return 0


def run_survey_photos(args) -> int:
    """Render the survey walk through BC129."""
    import cv2
    import numpy as np

    from indoorpose.cli._common import progress
    from indoorpose.experiments.survey_experiment import CONTROL_IDS, FAMILY
    from indoorpose.sim.render import Renderer, RenderOptions
    from indoorpose.sim.sites import BC129_EXTENT_M, bc129_room, bc129_site
    from indoorpose.sim.survey_photos import survey_camera, survey_photo_poses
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
    for k, (R, S) in enumerate(progress(poses, "render")):
        cv2.imwrite(str(out / "photos" / f"photo_{k + 1:03d}.png"), ren.render(R, S, rng).image)
    cam.save(out / "camera.yaml")
    SiteMap([site.get(FAMILY, i) for i in CONTROL_IDS]).save(out / "control.yaml")
    site.save(out / "truth_site.yaml")
    print(f"wrote {len(poses)} photos ({cam.width}x{cam.height}), camera.yaml, control.yaml (tags "
          f"{', '.join(map(str, CONTROL_IDS))}) and truth_site.yaml to {out}")
    return 0
