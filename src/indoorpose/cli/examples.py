"""The "examples:" epilog of each command's ``--help``: a few real invocations, on the files the Quick start and
``indoorpose simulate`` make (``tests/cli/test_help_examples.py`` parses every line with the command's parser)."""

from __future__ import annotations

__all__ = ["EXAMPLES", "epilog"]

#: command -> example command lines (without the leading ``indoorpose``)
EXAMPLES: dict[str, tuple[str, ...]] = {
    "locate": (
        "locate demo_out/stations --map demo_out/bc129_site.yaml --camera demo_out/camera.yaml",
        "locate photo.jpg --map site.yaml --camera camera.yaml --format json --annotate drawn",
        "locate walk/frames --map walk/site.yaml --camera walk/camera.yaml --workers 2 --format csv",
    ),
    "check": (
        "check photo.jpg --map site.yaml --camera camera.yaml",
        "check photo.jpg --map site.yaml --camera camera.yaml --annotate checked --format json",
    ),
    "detect": (
        "detect demo_out/stations/station7.png",
        "detect photo.jpg --family aruco_6x6_250 --family coded24 --format json",
    ),
    "markers": (
        "markers apriltag --family apriltag_36h11 --ids 0-29 --size 0.16 --out sheet.pdf "
        "--map-template site_template.yaml",
        "markers coded --list",
    ),
    "demo": ("demo", "demo --out my_demo --seed 3 --no-moved-tags"),
    "experiment": ("experiment corner-room --seed 0", "experiment omniview-tours --quick --seed 1 --json tours.json"),
    "omniview": (
        "omniview teach store/teach.npz --out store/graph.npz",
        "omniview localize store/ut1.npz --graph store/graph.npz --comparison soc --sigma 0.1 --out store/est.csv",
    ),
    "retrieval": (
        "retrieval index rf/refs --poses rf/refs_poses.csv --granule 2 --mask-granule 2 --out rf/db.npz",
        "retrieval query rf/view.png --db rf/db.npz -k 3 --circular",
    ),
    "odometry": ("odometry pulses.txt --out odo.tum",),
    "drive": ("drive command.txt --sim --log pulses.txt --truth truth.tum", "drive --interactive --sim"),
    "fuse": ("fuse --odometry streams/odo.csv --imu streams/imu.csv --uwb streams/uwb.csv --anchors "
             "streams/anchors.csv --initial-pose 5,1,0 --out streams/fused.tum --plot streams/fused.png",),
    "calibrate": ("calibrate boards --grid 9x6 --square 0.025 --out camera.yaml --ros-out ost.yaml",),
    "simulate": ("simulate walk --out walk --video --bag", "simulate boards --images 30 --out boards",
                 "simulate store --out store --images 40"),
    "track": (
        "track walk/frames --map walk/site.yaml --camera walk/camera.yaml --out walk/track.tum",
        "track walk/bag --topic /camera/image_raw --map walk/site.yaml --out walk/run.mcap",
        "track 0 --map site.yaml --camera camera.yaml --realtime --foxglove",
    ),
    "evaluate": (
        "evaluate walk/track.tum --truth walk/groundtruth.tum",
        "evaluate demo_out/track.tum --compare demo_out/track_unit.tum --truth demo_out/groundtruth.tum "
        "--plot-dir demo_out/evaluation",
    ),
    "plot": ("plot residuals unit.json tukey.json --out residuals.png",),
    "survey": ("survey sv/photos --camera sv/camera.yaml --control sv/control.yaml --size 0.10 --out sv/site.yaml "
               "--plot sv/survey.png --report sv/report.json",),
    "ros2": ("ros2 node --map site.yaml --robot robot.yaml", "ros2 play walk/bag --topic /camera/image_raw",
             "ros2 echo /indoorpose/pose"),
    "map": ("map check run.jsonl --map site.yaml --camera camera.yaml --out site_checked",),
    "kernels": ("kernels  # after an install: the first track or demo then starts at once",
                "kernels --quiet  # in an install script; NUMBA_CACHE_DIR=DIR for a read-only install"),
}


def _wrapped(line: str, width: int = 100) -> str:
    """A command line broken at spaces into lines under ``width``, continued with ``\\`` as a shell reads them
    (a ``# comment`` stays whole on the last line)."""
    command, _, comment = line.partition("  # ")
    out, cur = [], "  indoorpose"
    for word in command.split():
        if len(cur) + 1 + len(word) > width - 2:
            out.append(cur + " \\")
            cur = "      " + word
        else:
            cur += " " + word
    if comment:
        cur += f"  # {comment}"
    return "\n".join([*out, cur])


def epilog(command: str, rest: str = "") -> str:
    """``examples:`` and the command's lines, then ``rest`` (an epilog the parser had)."""
    lines = "\n".join(_wrapped(e) for e in EXAMPLES.get(command, ()))
    text = f"examples:\n{lines}\n" if lines else ""
    return text + ("\n" + rest if rest else "")
