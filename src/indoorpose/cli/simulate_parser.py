"""``indoorpose simulate``: synthetic inputs for trying the other commands (calibration photos)."""

from __future__ import annotations

from pathlib import Path

__all__ = ["add_parser", "run_boards"]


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
