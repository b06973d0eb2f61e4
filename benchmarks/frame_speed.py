"""Time per frame of the main job against a bare OpenCV loop, on the same frames, side by side.

Part 1, single frames: detection + resection per 1280x720 frame, ten 0.16 m tags at 2.5-4 m,
pixel noise 2, one core, for several detector settings.

Part 2, a sequence: a walk around seed 002's room BC129 (44 tags), rendered at 1296x730 through
a wide-angle lens (k1 = -0.18) with pixel noise drawn from 2-4 per frame, written as PNG files.
Every method reads the same files: ``track``'s default (marker tracking, frames read ahead on a
second thread), the same on one thread, full-frame detection on every frame with the default
detector (what ``locate`` does), AprilTag 3 with the library's settings at decimate 1 (the
reference for recall), and the bare OpenCV loop a user would otherwise write (``cv2.imread`` +
``ArucoDetector`` with sub-pixel corners + SQPnP + ``solvePnPRefineLM``). The methods run in
turn, in rotating order, ``--rounds`` times; the time per frame is the median round's wall time
divided by the frames. Recall counts the mapped markers each method used among those AprilTag 3
finds; a frame is lost when it has three or more tags in view and no pose.

Targets (issue 18): ``track``'s default at most 1.0x the OpenCV loop per frame (goal 0.5x);
median camera-centre error at most 1.1x the loop's; no frame lost with three or more tags in
view; recall at least 99 % of AprilTag 3's.

    python benchmarks/frame_speed.py [--frames 180] [--rounds 3] [--single 30] [--walk DIR] [--json OUT]
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _util import parser, single_core, table, write_json


def _single_frames(n_frames: int):
    from indoorpose.camera import Camera
    from indoorpose.localization.localize import Localizer, LocateConfig
    from indoorpose.markers.detector import DetectorConfig
    from indoorpose.sim import Renderer, RenderOptions, look_at
    from indoorpose.sitemap import Marker, SiteMap

    markers = [Marker.from_geometry(i, "apriltag_36h11", [0.0, 0.5 * (i % 5) - 1.0, 1.2 + 0.5 * (i // 5)], 0.16,
                                    [1, 0, 0], [0, 0, 1]) for i in range(10)]
    site = SiteMap(markers)
    cam = Camera(1000.0, 1000.0, 639.5, 359.5, (), 1280, 720)
    renderer = Renderer(site, cam, RenderOptions(noise_std=2.0, blur_sigma=0.5))
    rng = np.random.default_rng(0)
    frames = []
    while len(frames) < n_frames:
        S = np.array([rng.uniform(2.5, 4.0), rng.uniform(-0.4, 0.4), rng.uniform(1.3, 1.6)])
        v = renderer.render(look_at(S, [0.0, 0.0, 1.45] + rng.normal(0, 0.05, 3)), S, rng)
        if len(v.fully_visible(cam.width, cam.height)) == 10:
            frames.append(v)
    rows, out = [], {}
    for name, det in [("apriltag3 library settings, decimate 1", _library_at3()),
                      ("apriltag3 library settings, decimate 2", _library_at3(quad_decimate=2.0)),
                      ("opencv aruco, "
                       "CORNER_REFINE_SUBPIX", DetectorConfig(backend="opencv", corner_refinement="subpix")),
                      ("indoorpose default", DetectorConfig())]:
        loc = Localizer(site, cam, LocateConfig(detector=det))
        loc.locate(frames[0].image)  # compile before timing
        t_det, t_all, errs, n_ok = [], [], [], 0
        for v in frames:
            t0 = time.perf_counter()
            dets = loc.detector.detect(v.image)
            t1 = time.perf_counter()
            res = loc.locate_detections(dets)
            t2 = time.perf_counter()
            t_det.append(t1 - t0)
            t_all.append(t2 - t0)
            if res.ok:
                n_ok += 1
                errs.append(np.linalg.norm(res.camera_center - v.camera_center))
        md, ma = np.median(t_det) * 1e3, np.median(t_all) * 1e3
        rows.append([name, f"{md:.1f}", f"{ma - md:.2f}", f"{ma:.1f}", f"{n_ok}/{len(frames)}",
                     f"{1000 * np.median(errs):.1f}"])
        out[name] = {"detect_ms": md, "total_ms": ma, "ok": n_ok, "median_error_mm": 1000 * float(np.median(errs))}
    print(f"Part 1: per 1280x720 frame, 10 markers of 0.16 m at 2.5-4 m, noise 2, median of {len(frames)} frames, "
          "one core")
    print(table(["detector", "detect_ms", "resect_ms", "total_ms", "located", "median_err_mm"], rows))
    return out


def _library_at3(**kw):
    """AprilTag 3 as pupil_apriltags runs it: contrast threshold 5, sharpening written as int(0.25) = 0."""
    from indoorpose.markers.detector import DetectorConfig

    return DetectorConfig(backend="apriltag3", min_white_black_diff=5, decode_sharpening=0.0,
                          corner_refinement="none", **kw)


def _opencv_loop(paths, site, cam):
    """The bare OpenCV loop: imread, ArucoDetector with sub-pixel corners, SQPnP, solvePnPRefineLM."""
    import cv2

    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11), params)
    world = {m.id: m.corners for m in site}
    K, dist = cam.K, cam.dist_coeffs
    out = []
    for p in paths:
        img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        corners, ids, _ = det.detectMarkers(img)
        used = [] if ids is None else [(int(i), c) for c, i in zip(corners, np.asarray(ids).ravel()) if int(i) in world]
        if not used:
            out.append((None, set()))
            continue
        obj = np.vstack([world[i] for i, _ in used]).astype(np.float64)
        imgp = np.vstack([np.asarray(c, float).reshape(4, 2) for _, c in used])
        ok, rvec, tvec = cv2.solvePnP(obj, imgp, K, dist, flags=cv2.SOLVEPNP_SQPNP)
        if not ok:
            out.append((None, {i for i, _ in used}))
            continue
        rvec, tvec = cv2.solvePnPRefineLM(obj, imgp, K, dist, rvec, tvec)
        R, _ = cv2.Rodrigues(rvec)
        out.append(((-R.T @ tvec).ravel(), {i for i, _ in used}))
    return out


def _walk_folder(folder: Path):
    """A walk made by ``indoorpose simulate walk --out FOLDER``: its map, camera, frame paths, the true camera
    centres (groundtruth.tum, camera to world) and how many mapped tags each frame shows whole."""
    from indoorpose.camera import Camera
    from indoorpose.geometry import matrix_from_quaternion
    from indoorpose.sitemap import SiteMap

    site, cam = SiteMap.load(folder / "site.yaml"), Camera.load(folder / "camera.yaml")
    paths = sorted((folder / "frames").iterdir())
    rows = np.loadtxt(folder / "groundtruth.tum", comments="#")
    truth = rows[:, 1:4]
    corners = np.array([m.corners for m in site])  # (M, 4, 3)
    in_view = []
    for row in rows:
        R = matrix_from_quaternion(row[4:8]).T  # world -> camera
        Xc = (corners.reshape(-1, 3) - row[1:4]) @ R.T
        uv = cam.project_camera_points(Xc).reshape(-1, 4, 2)
        inside = (Xc.reshape(-1, 4, 3)[..., 2] > 0) & (uv[..., 0] >= 0) & (uv[..., 0] < cam.width) \
            & (uv[..., 1] >= 0) & (uv[..., 1] < cam.height)
        in_view.append(int(np.all(inside, axis=1).sum()))
    return site, cam, paths, truth, np.array(in_view)


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=180, help="frames of the walk (at least 150)")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--single", type=int, default=30, help="frames of part 1")
    p.add_argument("--walk", metavar="DIR", help="part 2 on a walk made by `indoorpose simulate walk --out DIR` "
                                                 "(default: a walk rendered here)")
    args = p.parse_args()
    single_core()
    import cv2
    from tqdm import tqdm

    from indoorpose.kernels import use_compiled_kernels
    from indoorpose.localization.localize import Localizer, LocateConfig
    from indoorpose.pipeline.marker_tracker import TrackerConfig
    from indoorpose.pipeline.track import TrackConfig, track_frames
    from indoorpose.readers.frame_readers import ReadAhead
    from indoorpose.readers.sources import FolderSource
    from indoorpose.sim.sequences import bc129_walk

    use_compiled_kernels()  # as `indoorpose track` runs them
    single = _single_frames(args.single)
    with tempfile.TemporaryDirectory() as tmp:
        if args.walk:
            site, cam, paths, truth, in_view = _walk_folder(Path(args.walk))
            what = f"{args.walk} ({len(paths)} frames of {cam.width}x{cam.height}, made by indoorpose simulate walk)"
        else:
            bar = tqdm(total=args.frames, desc="rendering the walk", file=sys.stderr, leave=False, disable=None)
            site, cam, frames = bc129_walk(args.frames, np.random.default_rng(0), progress=lambda: bar.update(1))
            bar.close()
            truth = np.array([f.camera_center for f in frames])
            in_view = np.array([len(f.visible) for f in frames])
            paths = []
            for f in frames:
                paths.append(Path(tmp) / f"{f.index:05d}.png")
                cv2.imwrite(str(paths[-1]), f.image)
            what = f"a walk around BC129, {len(frames)} frames of 1296x730 (k1 = -0.18, noise 2-4)"

        def track(read_ahead: bool, full_every: int, detector=None):
            def run():
                loc = Localizer(site, cam, LocateConfig(detector=detector) if detector else None)
                src = FolderSource([str(x) for x in paths], 30.0)
                cfg = TrackConfig(tracker=TrackerConfig(full_every=full_every))
                res = []
                for tf in track_frames(ReadAhead(src) if read_ahead else src, loc, cfg):
                    used = {m.id for m in tf.result.markers if m.used}
                    res.append((tf.result.camera_center if tf.result.ok else None, used))
                return res
            return run

        methods = {
            "track default (tracking, read-ahead thread)": track(True, 15),
            "track, one thread": track(False, 15),
            "full-frame default detection every frame": track(False, 1),
            "apriltag3 library settings, decimate 1, every frame": track(False, 1, _library_at3()),
            "bare OpenCV loop (ArucoDetector subpix + SQPnP + RefineLM)": lambda: _opencv_loop(paths, site, cam),
        }
        track(False, 15)()  # compile the Numba kernels before timing
        times = {m: [] for m in methods}
        results = {}
        names = list(methods)
        for r in range(args.rounds):
            for name in names[r % len(names):] + names[:r % len(names)]:  # rotating order
                t0 = time.perf_counter()
                results[name] = methods[name]()
                times[name].append(time.perf_counter() - t0)
    ref_name = "apriltag3 library settings, decimate 1, every frame"
    base_name = "bare OpenCV loop (ArucoDetector subpix + SQPnP + RefineLM)"
    reference = [used for _, used in results[ref_name]]
    ms = {m: 1e3 * float(np.median(t)) / len(paths) for m, t in times.items()}
    rows, out = [], {}
    for name in methods:
        res = results[name]
        err = np.array([np.linalg.norm(c - t) for (c, _), t in zip(res, truth) if c is not None])
        found = sum(len(used & ref) for (_, used), ref in zip(res, reference))
        recall = found / max(sum(len(ref) for ref in reference), 1)
        lost = sum(1 for (c, _), k in zip(res, in_view) if c is None and k >= 3)
        rows.append([name, f"{ms[name]:.1f}", f"{ms[name] / ms[base_name]:.2f}x", f"{100 * recall:.1f}%",
                     f"{1e3 * np.median(err):.2f}", f"{1e3 * np.percentile(err, 90):.2f}", len(err), lost])
        out[name] = {"ms_per_frame": ms[name], "ratio_to_opencv_loop": ms[name] / ms[base_name], "recall": recall,
                     "median_error_mm": 1e3 * float(np.median(err)),
                     "p90_error_mm": 1e3 * float(np.percentile(err, 90)),
                     "located": int(len(err)), "lost_with_3_in_view": int(lost)}
    print()
    print(f"Part 2: {what}, PNG files; {int(np.sum(in_view >= 3))} frames with 3 or more tags in view; median of "
          f"{args.rounds} rounds")
    print(table(["method", "ms/frame", "vs OpenCV loop", "recall vs AT3", "median_err_mm", "p90_err_mm", "located",
                 "lost (>=3 in view)"], rows))
    d, b = out["track default (tracking, read-ahead thread)"], out[base_name]
    checks = [
        ("track default per frame <= 1.0x the OpenCV loop (goal 0.5x)", d["ratio_to_opencv_loop"] <= 1.0,
         f"{d['ratio_to_opencv_loop']:.2f}x"),
        ("median camera-centre error <= 1.1x the OpenCV loop's", d["median_error_mm"] <= 1.1 * b["median_error_mm"],
         f"{d['median_error_mm']:.2f} vs {b['median_error_mm']:.2f} mm"),
        ("no frame lost with 3 or more tags in view", d["lost_with_3_in_view"] == 0, str(d["lost_with_3_in_view"])),
        ("recall >= 99 % of AprilTag 3's", d["recall"] >= 0.99, f"{100 * d['recall']:.1f}%"),
    ]
    for what, ok, value in checks:
        print(f"target: {what}: {'met' if ok else 'NOT met'} ({value})")
    write_json(args.json, {"single_frames": single, "sequence": out, "frames": len(paths),
                           "frames_with_3_in_view": int(np.sum(in_view >= 3))})
    return 0


if __name__ == "__main__":
    sys.exit(main())
