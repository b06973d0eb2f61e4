"""Survey by bundle adjustment: known marker maps recovered from projected and rendered photos, chaining vs
adjustment, fixed and weighted controls, intrinsics refinement, the IPPE candidates, and bad input."""

import json
import re
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from indoorpose.camera import Camera
from indoorpose.cli.main import main
from indoorpose.sim.render import look_at
from indoorpose.sim.survey_photos import project_detections
from indoorpose.sitemap import SiteMap
from indoorpose.survey import (
    BundleConfig,
    Observation,
    SurveyConfig,
    bundle_adjust,
    ippe_candidates,
    marker_pose,
    square_corners,
    survey_detections,
)

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from survey_speed import scene  # noqa: E402  (the benchmark's room: 20 tags of 0.15 m)

CAM = Camera(1500.0, 1500.0, 959.5, 719.5, (0.02, -0.05, 0.0, 0.0, 0.0), 1920, 1440)


def _poses(n=40):
    out = []
    for k in range(n):
        a = 2 * np.pi * k / n
        S = np.array([3.0 + 1.4 * np.cos(a), 2.6 + 1.1 * np.sin(a), 1.5 + 0.1 * np.sin(3 * a)])
        tgt = np.array([3.0 + 3.5 * np.cos(a + 2.6 + 0.4 * np.sin(5 * a)), 2.6 + 3.0 * np.sin(a + 2.6), 1.0])
        out.append((look_at(S, tgt), S))
    return out


@pytest.fixture(scope="module")
def room():
    site = scene(np.random.default_rng(0))
    return site, SiteMap([site.markers[i] for i in (0, 9, 15)])


def _errors(res, site):
    truth = {m.id: m.center for m in site}
    free = [m for m in res.markers if not m.control]
    return free, np.array([np.linalg.norm(m.center - truth[m.key[1]]) for m in free])


def test_noise_free_photos_give_the_map_exactly(room):
    site, control = room
    dets = project_detections(site, CAM, _poses(), np.random.default_rng(1), noise_px=0.0)
    res = survey_detections(dets, [str(k) for k in range(40)], CAM, control, config=SurveyConfig(default_size_m=0.15))
    free, e = _errors(res, site)
    seen = {(d.family, d.id) for ds in dets for d in ds}
    assert {m.key for m in res.markers} == seen and not res.left_out and len(seen) >= 16
    assert e.max() < 1e-5  # metres
    assert res.bundle.sigma0 < 1e-3


@pytest.mark.slow
def test_noisy_photos_within_the_predicted_sigma(room):
    site, control = room
    dets = project_detections(site, CAM, _poses(), np.random.default_rng(2), noise_px=0.5)
    res = survey_detections(dets, [str(k) for k in range(40)], CAM, control,
                            config=SurveyConfig(default_size_m=0.15, bundle=BundleConfig(sigma_px=0.5),
                                                chaining_alone=True))
    free, e = _errors(res, site)
    sd = np.array([np.sqrt(np.trace(m.covariance)) for m in free])
    # this walk views the room from its middle only (a weak geometry: about 2 cm at 0.5 px); the covariance
    # is honest about it: every error within 3.5 predicted sigmas, and the RMS near the predicted RMS
    rms, pred = np.sqrt(np.mean(e ** 2)), np.sqrt(np.mean(sd ** 2))
    assert rms < 0.03 and 0.4 < rms / pred < 2.0, (rms, pred)
    assert np.all(e < 3.5 * sd), np.c_[e, sd]
    # the chaining + incremental adjustment reaches the optimum of the adjustment started from the truth
    from indoorpose.survey import Observation, bundle_adjust

    P = _poses()
    obs = [Observation(i, (d.family, d.id), d.corners) for i, ds in enumerate(dets) for d in ds]
    cams0 = {i: (P[i][0], -P[i][0] @ P[i][1]) for i in {o.image for o in obs}}
    mks0 = {m.key: marker_pose(m) for m in site if m.key in {o.marker for o in obs}}
    ref = bundle_adjust(obs, {k: 0.15 for k in mks0}, CAM, cams0, mks0, {m.key: marker_pose(m) for m in control},
                        BundleConfig(sigma_px=0.5))
    assert res.bundle.cost <= ref.cost * 1.01
    for m in free:
        assert np.linalg.norm(m.center - ref.markers[m.key][1]) < 0.2 * sd.mean()
    assert 0.8 < res.bundle.sigma0 < 1.25
    # reliable = seen twice or more and a predicted centre sigma under 2 cm
    assert all(m.reliable == (m.n_images >= 2 and np.sqrt(np.trace(m.covariance)) <= 0.02) for m in free)
    assert sum(m.reliable for m in free) >= len(free) // 2
    # the adjustment beats pairwise chaining alone
    chain = np.array([np.linalg.norm(m.chained_center - site.get(*m.key).center) for m in free])
    assert np.sqrt(np.mean(e ** 2)) < 0.5 * np.sqrt(np.mean(chain ** 2))
    site_out = res.site
    seen = {(d.family, d.id) for ds in dets for d in ds}
    assert {m.key for m in site_out} == seen


@pytest.mark.slow
def test_fixed_controls_stay_exact_and_weighted_ones_move_little(room):
    site, control = room
    dets = project_detections(site, CAM, _poses(), np.random.default_rng(3), noise_px=0.5)
    names = [str(k) for k in range(40)]
    fixed = survey_detections(dets, names, CAM, control, config=SurveyConfig(
        default_size_m=0.15, bundle=BundleConfig(control_sigma_m=0.0, sigma_px=0.5)))
    for m in fixed.markers:
        if m.control:
            np.testing.assert_allclose(m.center, control.get(*m.key).center, atol=1e-12)
            assert m.covariance is None and np.all(m.std_m == 0)
    weighted = survey_detections(dets, names, CAM, control, config=SurveyConfig(
        default_size_m=0.15, bundle=BundleConfig(control_sigma_m=0.001, sigma_px=0.5)))
    for m in weighted.markers:
        if m.control:
            assert np.linalg.norm(m.center - control.get(*m.key).center) < 0.003


@pytest.mark.slow
def test_refine_intrinsics(room):
    site, control = room
    dets = project_detections(site, CAM, _poses(), np.random.default_rng(4), noise_px=0.3)
    wrong = Camera(CAM.fx * 1.02, CAM.fy * 1.02, CAM.cx + 4, CAM.cy - 3, CAM.dist, CAM.width, CAM.height)
    names = [str(k) for k in range(40)]
    plain = survey_detections(dets, names, wrong, control, config=SurveyConfig(default_size_m=0.15))
    refined = survey_detections(dets, names, wrong, control, config=SurveyConfig(
        default_size_m=0.15, bundle=BundleConfig(refine_intrinsics=True, sigma_px=0.3)))
    cam = refined.bundle.camera
    assert abs(cam.fx / CAM.fx - 1) < 0.004 and abs(cam.fy / CAM.fy - 1) < 0.004
    _, e_plain = _errors(plain, site)
    _, e_ref = _errors(refined, site)
    assert np.sqrt(np.mean(e_ref ** 2)) < 0.5 * np.sqrt(np.mean(e_plain ** 2))


@pytest.mark.slow
def test_disconnected_markers_are_left_out_and_named(room):
    from indoorpose.markers.detector import Detection

    site, control = room
    dets = project_detections(site, CAM, _poses(), np.random.default_rng(5), noise_px=0.3)
    # two images that see only two markers nobody else sees, and an image with nothing
    lone = np.array([[900.0, 700], [1000, 700], [1000, 800], [900, 800]])
    dets += [[Detection("apriltag_36h11", 300, lone, lone.mean(0), "x"),
              Detection("apriltag_36h11", 301, lone + 300, lone.mean(0) + 300, "x")],
             [Detection("apriltag_36h11", 300, lone + 5, lone.mean(0) + 5, "x")], []]
    names = [str(k) for k in range(len(dets))]
    res = survey_detections(dets, names, CAM, control, config=SurveyConfig(default_size_m=0.15))
    assert len(res.left_out) == 1 and "apriltag_36h11:300, apriltag_36h11:301 in 2 image(s) 40, 41" in res.left_out[0]
    assert all(m.key[1] not in (300, 301) for m in res.markers)
    status = {r.name: r for r in res.images}
    assert status["42"].status == "skipped" and "no markers" in status["42"].reason
    assert status["40"].status == "left out"


def test_bad_input(room):
    from indoorpose.sitemap import Marker

    site, control = room
    dets = project_detections(site, CAM, _poses(12), np.random.default_rng(6), noise_px=0.3)
    ghost = SiteMap([*control, Marker.from_geometry(586, "apriltag_36h11", [1, 1, 1], 0.15, [0, 1, 0], [0, 0, 1])])
    with pytest.raises(ValueError, match="control marker\\(s\\) never seen in any image: apriltag_36h11:586"):
        survey_detections(dets, [str(k) for k in range(12)], CAM, ghost, config=SurveyConfig(default_size_m=0.15))
    res = survey_detections(dets, [str(k) for k in range(12)], CAM, control)  # no size for the others
    assert any("no size for" in n for n in res.notes)
    with pytest.raises(ValueError, match="positive length"):
        SurveyConfig(default_size_m=-1.0)
    with pytest.raises(ValueError, match="loss must be"):
        BundleConfig(loss="l0")


@settings(max_examples=40, derandomize=True)
@given(st.floats(-0.9, 0.9), st.floats(-0.9, 0.9), st.floats(-3.1, 3.1), st.floats(0.6, 5.0),
       st.floats(-0.5, 0.5), st.floats(-0.4, 0.4))
@example(0.0, 0.015625, 0.03125, 3.0, 0.0, 0.0)  # near face-on, 3 m: found by hypothesis in a CI run
def test_ippe_candidates_contain_the_true_pose(rx, ry, rz, depth, x, y):
    # (includes the face-on square at the principal point, where IPPE itself is undefined: SQPnP stands in)
    R = Rotation.from_euler("xyz", [rx, ry, rz]).as_matrix() @ np.diag([1.0, -1.0, -1.0])  # facing the camera
    t = np.array([x * depth, y * depth, depth])
    Xc = square_corners(0.15) @ R.T + t
    if np.any(Xc[:, 2] <= 0.1):
        return
    uv = CAM.project_camera_points(Xc)
    if not np.all(np.isfinite(uv)) or np.ptp(uv[:, 0]) < 8:
        return
    cands = ippe_candidates(uv, 0.15, CAM)
    # noise-free: one of the two solutions is the truth, to 1e-4 (rotation-matrix norm plus position relative
    # to the depth); near face-on at the principal point (rx = 1e-5, found by hypothesis) IPPE's two
    # solutions merge and its accuracy falls to 3e-5, about what 0.01 px of corner noise would cause
    best = min(np.linalg.norm(Rc - R) + np.linalg.norm(tc - t) / depth for Rc, tc in cands)
    # nearer face-on still (a 0.15 m tag 3 m away, turned 1-2 degrees) the image itself no longer
    # pins the pose to 1e-4: there the candidate must reproject the corners as the truth does, to 1e-3 px
    reproj = min(np.sqrt(np.mean((CAM.project_camera_points(square_corners(0.15) @ Rc.T + tc) - uv) ** 2))
                 for Rc, tc in cands)
    assert best < 1e-4 or (best < 1e-3 and reproj < 1e-3), (best, reproj)


def test_marker_pose_round_trip(room):
    site, _ = room
    for m in site:
        R, c = marker_pose(m)
        np.testing.assert_allclose(square_corners(m.size) @ R.T + c, m.corners, atol=1e-12)


def _rendered_photos(site, folder: Path, noise_std: float, seed: int) -> tuple[Path, Camera]:
    """24 photos of ``site`` around the room (``_poses``) through a 1280 x 960 camera, in ``folder``."""
    from indoorpose.sim.render import Renderer, RenderOptions

    cam = Camera(1100.0, 1100.0, 639.5, 479.5, (0.0, 0.0, 0.0, 0.0), 1280, 960)
    ren = Renderer(site, cam, RenderOptions(noise_std=noise_std, blur_sigma=0.5))
    rng = np.random.default_rng(seed)
    folder.mkdir()
    for k, (R, S) in enumerate(_poses(24)):
        cv2.imwrite(str(folder / f"p{k:02d}.png"), ren.render(R, S, rng).image)
    return folder, cam


@pytest.mark.slow
def test_cli_survey_rendered_photos(room, tmp_path, capsys, figures):
    site, control = room
    photos, cam = _rendered_photos(site, tmp_path / "photos", 1.5, 7)
    cv2.imwrite(str(photos / "zz_blank.png"), np.full((960, 1280), 120, np.uint8))
    cam.save(tmp_path / "cam.yaml")
    control.save(tmp_path / "control.yaml")
    out = tmp_path / "site.yaml"
    rc = main(["survey", str(photos), "--camera", str(tmp_path / "cam.yaml"), "--control",
               str(tmp_path / "control.yaml"), "--size", "0.15", "--out", str(out), "--report",
               str(tmp_path / "rep.json"), "--plot", str(tmp_path / "survey.png"), "--scheduler", "serial"])
    text = capsys.readouterr()
    assert rc == 0 and "zz_blank.png: no markers detected" in text.err  # the blank photo is listed, not a failure
    # a line per stage, with the time since the detection ended
    stages = [x for x in text.err.splitlines() if x.startswith("survey: ") and not x.startswith("survey: detecting")]
    assert stages[0].startswith("survey: 18 markers linked to the controls in 22 images; placing")
    assert stages[1].startswith("survey: placing 22 cameras and 18 markers")
    placed = [int(m.group(1)) for m in map(re.compile(r"survey: placed (\d+) of 22 cameras").match, stages) if m]
    assert placed and placed == sorted(placed)
    assert stages[-1].startswith("survey: bundle adjustment of all 22 cameras and 18 markers")
    assert all(re.search(r"\(\d+ s\)$", x) for x in stages)
    # the reach of the control, and where the time went: a row per stage, detection first, then the total
    assert re.search(r"largest gap between control points \d+\.\d m \(apriltag_36h11:\d+ - apriltag_36h11:\d+\); "
                     r"farthest marker apriltag_36h11:\d+: \d+ photo link\(s\)", " ".join(text.out.split()))
    table = text.err[text.err.index("stage "):].splitlines()
    names = [row.split()[0] for row in table[2:]]
    assert names[:3] == ["detection", "linking", "placing"] and names[-1] == "total" and "final" in names
    secs = [float(row.split()[-1]) for row in table[2:]]
    assert abs(sum(secs[:-1]) - secs[-1]) <= 0.05 * len(secs)
    surveyed = SiteMap.load(out)
    errs = [np.linalg.norm(surveyed.get(*m.key).center - m.center) for m in site if surveyed.get(*m.key)]
    assert len(errs) >= 18 and np.sqrt(np.mean(np.square(errs))) < 0.01  # 1 cm with a 1.3 MP camera
    rep = json.loads((tmp_path / "rep.json").read_text())
    assert {"sigma0", "images", "markers", "left_out"} <= set(rep)
    assert (tmp_path / "survey.png").read_bytes()[:4] == b"\x89PNG"
    fig = figures.named("survey.png")
    figures.check()
    view3d, top = fig.axes
    box = view3d.get_box_aspect()  # the 3D box is as long on each axis as the data's extent: to scale
    extent = np.array([np.ptp(view3d.get_xlim()), np.ptp(view3d.get_ylim()), np.ptp(view3d.get_zlim())])
    assert np.allclose(box / box[0], extent / extent[0], rtol=1e-6) and top.get_aspect() == 1.0
    raw = (out).read_text()
    assert "std_m" in raw and "covariance" in raw and "control: true" in raw
    # --strict: the skipped photo makes the run exit 1 (the map is written all the same); the detection stage on
    # two workers gives the same map
    assert main(["survey", str(photos), "--camera", str(tmp_path / "cam.yaml"), "--control",
                 str(tmp_path / "control.yaml"), "--size", "0.15", "--out", str(tmp_path / "s1.yaml"),
                 "--strict", "--workers", "2"]) == 1
    err = capsys.readouterr().err
    assert (tmp_path / "s1.yaml").exists() and "zz_blank.png" in err
    assert "survey: running on a LocalCluster of 2 workers" in err
    assert (tmp_path / "s1.yaml").read_text() == raw
    # --ship-inputs to a scheduler at an address: the photos travel as bytes, the map is the same
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        assert main(["survey", str(photos), "--camera", str(tmp_path / "cam.yaml"), "--control",
                     str(tmp_path / "control.yaml"), "--size", "0.15", "--out", str(tmp_path / "s3.yaml"),
                     "--scheduler", cluster.scheduler_address, "--ship-inputs"]) == 0
    assert (tmp_path / "s3.yaml").read_text() == raw and "zz_blank.png" in capsys.readouterr().err
    # a control file naming a marker never seen: exit 2 with the marker named
    from indoorpose.sitemap import Marker

    SiteMap([*control, Marker.from_geometry(586, "apriltag_36h11", [1, 1, 1], 0.15, [0, 1, 0], [0, 0, 1])]).save(
        tmp_path / "ghost.yaml")
    assert main(["survey", str(photos), "--camera", str(tmp_path / "cam.yaml"), "--control",
                 str(tmp_path / "ghost.yaml"), "--size", "0.15", "--out", str(tmp_path / "s2.yaml")]) == 2
    assert "apriltag_36h11:586" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_survey_template_and_intrinsics(room, tmp_path, capsys, monkeypatch):
    """``--markers``: the template's sizes and only its markers; ``--family`` adds a family to detect;
    ``--refine-intrinsics --camera-out``: the refined camera written; ``--quiet``: no progress or stage lines."""
    from indoorpose.cli import _progress

    site, control = room
    photos, _ = _rendered_photos(site, tmp_path / "photos", 1.0, 11)
    Camera(1060.0, 1060.0, 639.5, 479.5, (0.0, 0.0, 0.0, 0.0), 1280, 960).save(tmp_path / "cam.yaml")  # fx 4 % off
    control.save(tmp_path / "control.yaml")
    keep = [m for m in site if m.key not in {c.key for c in control}][:6]
    SiteMap([*control, *keep]).save(tmp_path / "template.yaml")
    clock = iter(float(t) for t in range(100_000))
    monkeypatch.setattr(_progress.time, "monotonic", lambda: next(clock))
    # (the clock above is the time module's, which Dask's timeouts read too: this process only)
    base = ["survey", str(photos), "--camera", str(tmp_path / "cam.yaml"), "--control", str(tmp_path / "control.yaml"),
            "--scheduler", "serial"]
    assert main([*base, "--markers", str(tmp_path / "template.yaml"), "--family", "aruco_4x4_50",
                 "--refine-intrinsics", "--camera-out", str(tmp_path / "cam2.yaml"), "--out", str(tmp_path / "a.yaml"),
                 "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "survey:" not in err and " % (" not in err
    surveyed = SiteMap.load(tmp_path / "a.yaml")
    assert {m.key for m in surveyed} == {m.key for m in [*control, *keep]}
    refined = Camera.load(tmp_path / "cam2.yaml")
    assert abs(refined.fx - 1100.0) < abs(1060.0 - 1100.0) / 4  # most of the focal error removed
    # without --quiet the same run prints its progress and stages
    assert main([*base, "--markers", str(tmp_path / "template.yaml"), "--out", str(tmp_path / "b.yaml")]) == 0
    assert "survey: detecting" in capsys.readouterr().err


def test_face_on_square_at_the_principal_point():
    """IPPE returns NaN for this exact view (found by the property test); the candidates must not."""
    R = Rotation.from_euler("z", 1.0).as_matrix() @ np.diag([1.0, -1.0, -1.0])
    t = np.array([0.0, 0.0, 1.0])
    uv = CAM.project_camera_points(square_corners(0.15) @ R.T + t)
    cands = ippe_candidates(uv, 0.15, CAM)
    assert cands and all(np.all(np.isfinite(Rc)) for Rc, _ in cands)
    assert min(np.linalg.norm(Rc - R) + np.linalg.norm(tc - t) for Rc, tc in cands) < 1e-5


@pytest.mark.slow
def test_corner_photos_tie_the_weakly_linked_wall_of_bc129():
    """Planned around the markers, every corner photo sees the nearest markers of both its walls, and the
    wall x = 7.355 (5 tags, 2.5 m from any other) is linked to the rest (nothing left out), within 5 mm."""
    from indoorpose.experiments.survey_experiment import _with_noise
    from indoorpose.sim.sites import BC129_EXTENT_M, bc129_site
    from indoorpose.sim.survey_photos import CONTROL_IDS, FAMILY, survey_camera, survey_photo_poses

    site, cam = bc129_site(), survey_camera()
    W, H = BC129_EXTENT_M
    poses = survey_photo_poses(BC129_EXTENT_M, 20, 40, pan_rad=0.9, per_corner=4, site=site, camera=cam)
    assert len(poses) == 76
    base = project_detections(site, cam, poses, np.random.default_rng(5), noise_px=0.0)
    by_id = {m.id: m for m in site}
    for k, ds in enumerate(base[60:]):
        cx, cy = ((0.0, 0.0), (W, 0.0), (W, H), (0.0, H))[k // 4]
        walls = {tuple(np.round(by_id[d.id].normal[:2], 1)) for d in ds}
        assert (1.0 if cx == 0 else -1.0, 0.0) in walls and (0.0, 1.0 if cy == 0 else -1.0) in walls, k
    control = SiteMap([site.get(FAMILY, i) for i in CONTROL_IDS])
    res = survey_detections(_with_noise(base, np.random.default_rng(6), 1.0), [f"p{k}" for k in range(len(poses))],
                            cam, control, config=SurveyConfig(default_size_m=0.1))
    assert not res.left_out and len(res.markers) == 44
    e = np.array([np.linalg.norm(m.center - by_id[m.key[1]].center) for m in res.markers if not m.control])
    assert np.sqrt(np.mean(e ** 2)) < 0.005 and e.max() < 0.015
    assert res.bundle.sigma0 < 1.2


def test_adjust_growth_must_exceed_one():
    with pytest.raises(ValueError, match="adjust_growth"):
        SurveyConfig(adjust_growth=1.0)


def _coded_detections(targets, poses, rng, noise_px):
    """Projected coded-target centres (facing the camera, in the image) with Gaussian noise."""
    from indoorpose.markers.detector import Detection

    out = []
    for R, S in poses:
        ds = []
        for m in targets:
            Xc = R @ (m.center - S)
            lim = np.array([(CAM.width - CAM.cx) / CAM.fx, (CAM.height - CAM.cy) / CAM.fy])
            # in front and inside the undistorted field of view (distortion folds far points back in)
            if m.normal @ (S - m.center) <= 0 or Xc[2] < 0.3 or np.any(np.abs(Xc[:2] / Xc[2]) > lim):
                continue
            uv = CAM.project(m.center[None], R, S)[0]
            if not (20 < uv[0] < CAM.width - 20 and 20 < uv[1] < CAM.height - 20):
                continue
            uv = uv + rng.normal(0.0, noise_px, 2)
            ds.append(Detection(m.family, m.id, np.tile(uv, (4, 1)), uv, "projected"))
        out.append(ds)
    return out


@pytest.mark.slow
def test_coded_target_centres_are_surveyed_with_the_markers(room):
    """Coded targets (centres only) join the adjustment as points: within 3 predicted sigma of the truth,
    written to the site map as coded24; one seen in a single photo is left out with the reason."""
    from indoorpose.markers.coded_codes import codebook
    from indoorpose.sitemap import Marker

    site, control = room
    ids = [int(c) for c in codebook()[:7]]
    walls = [([1.0, 0.0, 1.6], [0, 1, 0]), ([3.4, 0.0, 0.9], [0, 1, 0]), ([5.0, 0.0, 1.9], [0, 1, 0]),
             ([6.0, 1.6, 0.9], [-1, 0, 0]), ([6.0, 3.8, 1.9], [-1, 0, 0]), ([0.0, 2.0, 1.8], [1, 0, 0])]
    targets = [Marker.from_geometry(i, "coded24", c, 0.08, n, [0, 0, 1]) for i, (c, n) in zip(ids, walls)]
    lonely = Marker.from_geometry(ids[6], "coded24", [3.0, 0.0, 0.3], 0.08, [0, 1, 0], [0, 0, 1])
    poses = _poses()
    rng = np.random.default_rng(11)
    dets = project_detections(site, CAM, poses, rng, noise_px=0.5)
    coded = _coded_detections(targets, poses, rng, 0.5)
    seen_lonely = [k for k, (R, S) in enumerate(poses) if _coded_detections([lonely], [(R, S)], rng, 0.0)[0]]
    assert seen_lonely, "the test's lonely target must be seen at least once"
    for k, ds in enumerate(dets):
        ds.extend(coded[k])
    dets[seen_lonely[0]].extend(_coded_detections([lonely], [poses[seen_lonely[0]]], rng, 0.5)[0])
    res = survey_detections(dets, [str(k) for k in range(len(poses))], CAM, control,
                            config=SurveyConfig(default_size_m=0.15, bundle=BundleConfig(sigma_px=0.5)),
                            sizes={("coded24", i): 0.08 for i in ids})
    got = {m.key[1]: m for m in res.markers if m.key[0] == "coded24"}
    assert set(got) == set(ids[:6])
    for t in targets:
        m = got[t.id]
        e = m.center - t.center
        sd = m.std_m
        assert np.all(np.abs(e) <= 3 * sd + 1e-4), (t.id, e, sd)
        assert np.linalg.norm(e) < 0.02 and m.reliable and m.n_images >= 2
        assert m.R[:, 2] @ t.normal > 0.99  # the orientation of the surveyed square markers on its wall
    assert any(f"coded24:{ids[6]}" in n and "left out" in n for n in res.notes), res.notes
    written = res.site
    assert written.get("coded24", ids[0]).size == 0.08
    # the square markers are as good as without the targets
    # the square markers: as without the targets (the points add constraints, they do not distort)
    alone = survey_detections(project_detections(site, CAM, poses, np.random.default_rng(11), noise_px=0.5),
                              [str(k) for k in range(len(poses))], CAM, control,
                              config=SurveyConfig(default_size_m=0.15, bundle=BundleConfig(sigma_px=0.5)))
    before = {m.key: m for m in alone.markers}
    for m in res.markers:
        if m.key[0] != "coded24" and not m.control:
            assert np.linalg.norm(m.center - before[m.key].center) < np.sqrt(np.trace(before[m.key].covariance))
    assert 0.8 < res.bundle.sigma0 < 1.25


def test_coded_controls_are_refused(room):
    from indoorpose.sitemap import Marker

    site, control = room
    bad = SiteMap(list(control) + [Marker.from_geometry(5, "coded24", [1.0, 0.0, 1.0], 0.08, [0, 1, 0], [0, 0, 1])])
    with pytest.raises(ValueError, match="coded targets"):
        survey_detections(project_detections(site, CAM, _poses(), np.random.default_rng(1)),
                          [str(k) for k in range(40)], CAM, bad, config=SurveyConfig(default_size_m=0.15))


def test_coded_target_off_any_marker_wall_faces_its_cameras():
    from indoorpose.survey.core import _facing

    R = _facing(np.array([0.0, 0.0, 1.0]), [[0.5, -3.0, 1.0], [-0.5, -3.0, 1.0]], [])
    assert np.allclose(R[:, 2], [0, -1, 0]) and np.allclose(R[:, 1], [0, 0, 1])
    assert np.allclose(R.T @ R, np.eye(3)) and np.linalg.det(R) > 0


def test_camera_refinement_needs_no_good_start():
    """A camera seeing several small far markers: from a start 1 m and 70 degrees off (single-marker IPPE
    poses can be that bad), the global PnP start still finds the true pose."""
    from indoorpose.sim.sites import bc129_site
    from indoorpose.survey.graph import Observation
    from indoorpose.survey.initial import _refine_camera

    site = bc129_site()
    cam = Camera(3000.0, 3000.0, 2015.5, 1511.5, (0.05, -0.1, 0.0, 0.0, 0.0), 4032, 3024)
    S = np.array([1.0, 2.3, 1.6])
    R = look_at(S, np.array([7.3, 5.5, 1.5]))
    dets = project_detections(site, cam, [(R, S)], np.random.default_rng(2), noise_px=0.5)[0]
    assert len(dets) >= 6
    placed = [Observation(0, (d.family, d.id), d.corners) for d in dets]
    markers = {m.key: marker_pose(m) for m in site}
    local = {m.key: square_corners(m.size) for m in site}
    bad_R = Rotation.from_rotvec([0.0, 1.2, 0.4]).as_matrix() @ R
    start = (bad_R, -bad_R @ (S + [1.0, -0.5, 0.3]))
    Rc, tc = _refine_camera(cam, placed, markers, local, start, 4.0)
    # PnP precision on 0.5 px corners of 30-60 px markers 4-6 m away: a few centimetres
    assert np.linalg.norm(-Rc.T @ tc - S) < 0.05
    assert np.degrees(np.linalg.norm(Rotation.from_matrix(Rc @ R.T).as_rotvec())) < 0.5


def test_the_stages_add_up_to_the_survey_and_the_placing_says_what_is_left(room):
    """Seconds per stage in order, summing to the call's time; a progress line per tenth of the cameras placed
    with the share and the time left once 20 are placed."""
    import time

    from indoorpose.sim.building import building
    from indoorpose.sim.survey_photos import survey_camera

    b = building(2)
    cam = survey_camera()
    dets = project_detections(b.site, cam, b.poses, np.random.default_rng(0), 0.5, walls=b.walls)
    lines: list[str] = []
    t0 = time.perf_counter()
    res = survey_detections(dets, [str(k) for k in range(len(dets))], cam, b.control_site,
                            config=SurveyConfig(default_size_m=0.15), progress=lines.append)
    took = time.perf_counter() - t0
    names = [k for k, _ in res.stages]
    assert names[:3] == ["linking", "placing", "final adjustment"] and names[-1] == "reports"
    assert abs(sum(v for _, v in res.stages) - took) < 0.05 * took
    shares = [m for m in map(re.compile(r"placed (\d+) of (\d+) cameras \((\d+) %(, about \d+ s to go)?\)").match,
                             lines) if m]
    assert len(shares) >= 8 and all(int(m.group(2)) == len({j for j, d in enumerate(dets) if d}) for m in shares)
    assert all(m.group(4) for m in shares if int(m.group(1)) >= 20) and any(m.group(4) for m in shares)
    # the reach: both ends of the corridor are controls; every marker is linked, the controls at 0 links
    assert set(res.reach.links) == {m.key for m in res.markers}
    assert all(res.reach.links[m.key] == 0 for m in res.markers if m.control)
    # the controls: a pair across the corridor at each end, 1.4 m and 8.6 m along it: their tree's longest edge 7.2 m
    assert res.reach.largest_gap_m == pytest.approx(7.2, abs=0.01)
    assert "control_links" in res.report_dict()["markers"][0]


def test_control_reach_counts_photo_links_and_the_widest_gap_between_controls():
    from indoorpose.survey.graph import control_reach

    k = [("t", i) for i in range(5)]
    # a chain: control 0 -(image 0)- 1 -(image 1)- 2 -(image 2)- 3; marker 4 with 3 in image 3; control 4 far away
    obs = [Observation(0, k[0], None), Observation(0, k[1], None), Observation(1, k[1], None),
           Observation(1, k[2], None), Observation(2, k[2], None), Observation(2, k[3], None),
           Observation(3, k[3], None), Observation(3, k[4], None)]
    centres = {k[i]: np.array([float(i), 0.0, 0.0]) for i in range(5)}
    centres[k[4]] = np.array([10.0, 0.0, 0.0])
    r = control_reach(obs, centres, {k[0], k[4]})
    assert r.links == {k[0]: 0, k[4]: 0, k[1]: 1, k[2]: 2, k[3]: 1}
    assert r.distance_m[k[2]] == 2.0 and r.largest_gap_m == 10.0 and set(r.gap_between) == {k[0], k[4]}
    assert r.farthest() == k[2]
    one = control_reach(obs, centres, {k[0]})
    assert one.largest_gap_m == 0.0 and one.gap_between is None and one.links[k[4]] == 4


def test_resect_places_a_camera_from_placed_markers_from_nothing(room):
    from indoorpose.survey.initial import resect

    site, _ = room
    poses = _poses()
    dets = project_detections(site, CAM, poses, np.random.default_rng(8), noise_px=0.3)
    markers = {m.key: marker_pose(m) for m in site}
    def sq_error(obs, R, t):
        X = np.array([square_corners(0.15) @ markers[o.marker][0].T + markers[o.marker][1] for o in obs])
        uv = CAM.project_camera_points(X.reshape(-1, 3) @ R.T + t)
        return float(np.sum((uv - np.vstack([o.corners for o in obs])) ** 2))

    for j in (0, 7, 21):
        obs = [Observation(j, (d.family, d.id), d.corners) for d in dets[j]]
        R, t = resect(obs, markers, {k: 0.15 for k in markers}, CAM)
        R0, S0 = poses[j]
        # image 0 sees 3 small markers on one wall: a weak pose (the least-squares one is 8 cm from the truth), found
        # within 20 cm and a fit within 1.5 x the true pose's; 7 and 21 see 6 and 7 markers: 1 cm and 10 mrad
        assert sq_error(obs, R, t) <= 1.5 * sq_error(obs, R0, -R0 @ S0)
        assert np.linalg.norm(-R.T @ t - S0) < 0.2
        if len(obs) >= 6:
            assert np.linalg.norm(-R.T @ t - S0) < 0.01 and np.linalg.norm(R - R0) < 0.01
        one = resect(obs[:1], markers, {k: 0.15 for k in markers}, CAM)  # one marker: its better IPPE pose
        (Rmc, tmc), = ippe_candidates(obs[0].corners, 0.15, CAM)[:1]
        Rm, cm = markers[obs[0].marker]
        np.testing.assert_allclose(one[0], Rmc @ Rm.T, atol=1e-12)
        np.testing.assert_allclose(one[1], tmc - Rmc @ Rm.T @ cm, atol=1e-12)
    assert resect(obs, {}, {}, CAM) is None


def _adjusted_from_truth(room, seed: int):
    """The room's photos with 0.5 px noise (``default_rng(seed)``) adjusted from the true poses: ``(observations,
    sizes, controls, BundleResult)``."""
    site, control = room
    poses = _poses()
    dets = project_detections(site, CAM, poses, np.random.default_rng(seed), noise_px=0.5)
    obs = [Observation(i, (d.family, d.id), d.corners) for i, ds in enumerate(dets) for d in ds]
    sizes = {m.key: 0.15 for m in site}
    cams = {i: (poses[i][0], -poses[i][0] @ poses[i][1]) for i in {o.image for o in obs}}
    known = {m.key: marker_pose(m) for m in control}
    good = bundle_adjust(obs, sizes, CAM, cams, {m.key: marker_pose(m) for m in site}, known,
                         BundleConfig(sigma_px=0.5))
    return obs, sizes, known, good


def test_a_misplaced_image_is_placed_again_from_the_adjusted_markers(room):
    """An image 20 degrees off after the adjustment (a wrong basin) is found by its residual and placed again:
    the survey's cost drops and the image fits."""
    from indoorpose.geometry import rotation_exp
    from indoorpose.survey.repair import resect_images, rms_by

    obs, sizes, known, good = _adjusted_from_truth(room, 9)
    j = max(good.cameras, key=lambda i: sum(o.image == i for o in obs))
    R, t = good.cameras[j]
    bad_cams = {**good.cameras, j: (rotation_exp(np.array([0.0, 0.35, 0.0])) @ R, t)}
    from dataclasses import replace as dc_replace

    bad = dc_replace(good, cameras=bad_cams)
    fixed = resect_images(obs, sizes, known, BundleConfig(sigma_px=0.5), bad, {j},
                      [str(i) for i in range(40)], lambda line: None)
    rms = rms_by([o.image for o in obs], fixed.residuals_px)
    assert rms[j][1] < 1.5 and fixed.cost <= good.cost * 1.001
    np.testing.assert_allclose(fixed.cameras[j][1], good.cameras[j][1], atol=1e-3)


def test_ancestors_walk_the_placement_tree_nearest_first():
    from indoorpose.survey.repair import ancestors

    parents = {("image", 5): ("marker", "b"), ("marker", "b"): ("image", 3), ("image", 3): ("marker", "a"),
               ("image", 4): ("marker", "a")}  # marker a is a control: no parent
    assert ancestors(parents, {5}) == [5, 3]
    assert ancestors(parents, {5, 4}) == [4, 5, 3]


def test_descendants_come_after_their_parents():
    from indoorpose.survey.repair import descendants

    parents = {("image", 5): ("marker", "b"), ("marker", "b"): ("image", 3), ("image", 3): ("marker", "a"),
               ("image", 4): ("marker", "b"), ("marker", "c"): ("image", 4), ("image", 6): ("marker", "c")}
    assert descendants(parents, 3) == [("image", 3), ("marker", "b"), ("image", 4), ("image", 5), ("marker", "c"),
                                       ("image", 6)]
    assert descendants(parents, 6) == [("image", 6)]


def test_a_camera_on_the_wrong_branch_is_flipped_with_its_subtree_locally(room):
    """A camera placed on the other IPPE pose of its parent marker, and a marker chained from it: the branch trial
    puts both back with a local adjustment (the rest held) and the whole returns to the good minimum; the same trial
    on the good survey is worse, so it is not taken."""
    from dataclasses import replace as dc_replace

    from indoorpose.survey.repair import _other_branch, flip_branch

    site, _ = room
    obs, sizes, known, good = _adjusted_from_truth(room, 5)
    cfg = BundleConfig(sigma_px=0.5)
    # the camera seeing the fewest markers (two or more, one of them free): the most weakly tied
    j = min((i for i in good.cameras if sum(o.image == i for o in obs) >= 2
             and any(o.image == i and o.marker not in known for o in obs)),
            key=lambda i: (sum(o.image == i for o in obs), i))
    mine = [o for o in obs if o.image == j]
    a = mine[0]
    b = next(o for o in mine[1:] if o.marker not in known)
    parents = {("image", j): ("marker", a.marker), ("marker", b.marker): ("image", j)}
    wrong = _other_branch(a, good.markers[a.marker], 0.15, CAM, good.cameras[j])
    assert wrong is not None and np.linalg.norm(wrong[0] - good.cameras[j][0]) > 0.1
    # marker b as the chaining would have placed it from the wrong camera: X_w = R_c^T (R_mc X_m + t_mc - t_c)
    (Rmc, tmc), = ippe_candidates(b.corners, 0.15, CAM)[:1]
    b_wrong = (wrong[0].T @ Rmc, wrong[0].T @ (tmc - wrong[1]))
    start = bundle_adjust(obs, sizes, CAM, {**good.cameras, j: wrong}, {**good.markers, b.marker: b_wrong}, known,
                          cfg, with_covariance=False)
    assert start.cost > 1.2 * good.cost  # the whole adjustment from there stays in a wrong basin (699 against 515)
    bad = dc_replace(start, cameras={**good.cameras, j: wrong}, markers={**good.markers, b.marker: b_wrong})

    moved, trial = flip_branch(obs, sizes, known, cfg, bad, j, parents)
    assert moved is not None and trial is not None and trial.better and trial.n_cameras == 1
    fixed = bundle_adjust(obs, sizes, CAM, moved.cameras, moved.markers, known, cfg)
    assert fixed.cost <= good.cost * 1.001
    np.testing.assert_allclose(-fixed.cameras[j][0].T @ fixed.cameras[j][1], -good.cameras[j][0].T @ good.cameras[j][1],
                               atol=1e-3)
    assert np.linalg.norm(fixed.markers[b.marker][1] - good.markers[b.marker][1]) < 1e-3
    _, again = flip_branch(obs, sizes, known, cfg, good, j, parents)  # the good survey: the other branch is worse
    assert again is not None and not again.better


def test_a_flipped_marker_is_placed_again_from_the_adjusted_cameras(room):
    """A marker on its other IPPE branch (its normal 60 degrees off) after the adjustment: found by its residual,
    placed again from the cameras (marker_from_views), the cost back to the good minimum."""
    from dataclasses import replace as dc_replace

    from indoorpose.geometry import rotation_exp
    from indoorpose.survey.initial import marker_from_views
    from indoorpose.survey.repair import replace_markers

    site, _ = room
    obs, sizes, known, good = _adjusted_from_truth(room, 12)
    k = next(m.key for m in site if m.key not in known)
    R, c = good.markers[k]
    # from the adjusted cameras alone: the marker where the adjustment has it
    again = marker_from_views([o for o in obs if o.marker == k], good.cameras, 0.15, CAM)
    assert np.linalg.norm(again[1] - c) < 1e-3 and np.linalg.norm(again[0] - R) < 0.01
    R_flip = rotation_exp(np.array([1.05, 0.0, 0.0])) @ R
    start = bundle_adjust(obs, sizes, CAM, good.cameras, {**good.markers, k: (R_flip, c)}, known,
                          BundleConfig(sigma_px=0.5, max_nfev=1, irls_rounds=1), with_covariance=False)
    assert start.cost > 2 * good.cost  # the cost of the flipped marker as it is
    flipped = dc_replace(good, markers={**good.markers, k: (R_flip, c)}, cost=start.cost)
    fixed = replace_markers(obs, sizes, known, BundleConfig(sigma_px=0.5), flipped, {k},
                      lambda line: None)
    assert fixed.cost <= good.cost * 1.001 and np.linalg.norm(fixed.markers[k][1] - c) < 1e-4
    assert marker_from_views([o for o in obs if o.marker == k], {}, 0.15, CAM) is None


def test_a_pose_that_puts_an_observed_marker_behind_the_camera_scores_worse_than_any_near_miss(room):
    """The placement's score forgives a marker placed a little wrong (capped) but not a contradiction: a camera
    fitting one marker exactly and the other behind it loses to one missing both by 30 px."""
    from indoorpose.survey.initial import GROSS_PX2, _reproj_sq_pairs, _summed

    site, _ = room
    R, S = _poses()[7]
    t = -R @ S
    dets = project_detections(site, CAM, [(R, S)], np.random.default_rng(0), noise_px=0.0)[0][:2]
    assert len(dets) == 2
    mk = [marker_pose(site.get(d.family, d.id)) for d in dets]
    loc = np.array([square_corners(0.15)] * 2)
    uv = np.array([d.corners for d in dets])

    def score(Rc, tc, markers):
        return float(_summed(_reproj_sq_pairs(CAM, np.array([Rc] * 2), np.array([tc] * 2),
                                              np.array([m[0] for m in markers]), np.array([m[1] for m in markers]),
                                              loc, uv)[None])[0])

    near = score(R, t + R @ np.array([0.03, 0.0, 0.0]), mk)  # 3 cm sideways: both markers tens of px off
    behind = [mk[0], (mk[1][0], S - 2.0 * R[2])]  # the second marker put 2 m behind the camera
    assert score(R, t, behind) >= GROSS_PX2 > near > 0


def test_a_pose_that_shows_an_observed_marker_at_the_wrong_size_is_gross(room):
    """A marker moved along its ray to three times its distance projects where it was seen, at a third of its size:
    a contradiction (GROSS_PX2), not a capped near miss."""
    from indoorpose.survey.initial import GROSS_PX2, _reproj_sq_pairs

    site, _ = room
    R, S = _poses()[7]
    t = -R @ S
    d = project_detections(site, CAM, [(R, S)], np.random.default_rng(0), noise_px=0.0)[0][0]
    Rm, cm = marker_pose(site.get(d.family, d.id))

    def score(c):
        return float(_reproj_sq_pairs(CAM, R[None], t[None], Rm[None], np.asarray(c)[None],
                                      square_corners(0.15)[None], np.asarray(d.corners, float)[None])[0])

    assert score(cm) < 1e-6
    assert score(S + 3.0 * (cm - S)) >= GROSS_PX2  # a third of its side
    assert score(S + 0.4 * (cm - S)) >= GROSS_PX2  # 2.5 times its side
    assert score(S + 1.2 * (cm - S)) < GROSS_PX2  # 20 % farther: capped, not gross


def test_the_chaining_adjusts_at_least_every_window_of_cameras(room):
    """With ``adjust_window`` the chaining adjusts at most that many cameras after the last adjustment, whatever the
    growth factor; without it, as the placed cameras double."""
    from indoorpose.survey.initial import initialize

    site, control = room
    dets = project_detections(site, CAM, _poses(), np.random.default_rng(1), noise_px=0.5)
    obs = [Observation(i, (d.family, d.id), d.corners) for i, ds in enumerate(dets) for d in ds]
    sizes = {m.key: 0.15 for m in site}
    known = {m.key: marker_pose(m) for m in control}

    def counts(window):
        seen: list[int] = []

        def adjust(cams, mks, recent):
            seen.append(len(cams))
            return cams, mks

        cams, _ = initialize(obs, sizes, CAM, known, adjust, adjust_growth=2.0, adjust_window=window)
        return [len(cams) - seen[-1]] + list(np.diff([0] + seen)), len(cams)

    gaps, n = counts(5)
    assert n >= 30 and max(gaps) <= 5
    gaps_free, _ = counts(None)
    assert max(gaps_free) > 5


def _keyword_spy(monkeypatch, module, name: str, keyword: str) -> list:
    """``module.name`` replaced by itself recording each call's ``keyword`` argument: the list it records into."""
    given: list = []
    real = getattr(module, name)

    def spy(*args, **kwargs):
        given.append(kwargs.get(keyword))
        return real(*args, **kwargs)

    monkeypatch.setattr(module, name, spy)
    return given

def test_the_survey_passes_its_adjust_window_to_the_chaining_and_refuses_a_bad_one(room, monkeypatch):
    import indoorpose.survey.core as core

    site, control = room
    dets = project_detections(site, CAM, _poses(), np.random.default_rng(1), noise_px=0.5)
    seen = _keyword_spy(monkeypatch, core, "initialize", "adjust_window")
    survey_detections(dets, [str(k) for k in range(len(dets))], CAM, control,
                      config=SurveyConfig(default_size_m=0.15, adjust_window=7, bundle=BundleConfig(sigma_px=0.5)))
    assert seen == [7]
    with pytest.raises(ValueError, match="adjust_window"):
        SurveyConfig(adjust_window=0)


@pytest.mark.slow
def test_a_wrong_guess_of_the_chaining_is_undone_by_a_branch_trial_in_the_survey(room, monkeypatch):
    """End to end through ``survey_detections``: the chaining's guess for one ambiguous camera made wrong on purpose
    (the other IPPE pose of the marker that placed it, and the free marker placed from it as the chaining would).
    The final adjustment cannot leave that basin. The local repairs (a misfit marker placed again from the adjusted
    cameras, a misfit image from the adjusted markers) mend this one in a room this well tied, so they are held off
    here to leave the branch trial the only way out: it mends it, and the survey ends where the survey without the
    wrong guess ends."""
    import indoorpose.survey.core as core
    from indoorpose.survey.repair import _other_branch, descendants, misfits

    site, control = room
    dets = project_detections(site, CAM, _poses(), np.random.default_rng(5), noise_px=0.5)
    names = [f"p{k}.png" for k in range(len(dets))]
    cfg = SurveyConfig(default_size_m=0.15, bundle=BundleConfig(sigma_px=0.5))
    good = survey_detections(dets, names, CAM, control, config=cfg)
    real = core.initialize
    made: dict = {}

    def wrong_guess(obs, sizes, camera, known, adjust=None, **kw):
        cams, mks = real(obs, sizes, camera, known, adjust, **kw)
        parents = kw["parents_out"]
        free_child = {k: j for (kind, k), (pk, j) in parents.items() if kind == "marker" and pk == "image"}
        # the cameras placed from a marker that placed a free marker, smallest subtree first: the first whose wrong
        # guess the final adjustment cannot undo (some image still does not fit)
        for j in sorted((i for i in cams if i in free_child.values() and parents[("image", i)][0] == "marker"),
                        key=lambda i: (len(descendants(parents, i)), i)):
            a = next(o for o in obs if o.image == j and o.marker == parents[("image", j)][1])
            wrong = _other_branch(a, mks[a.marker], sizes[a.marker], camera, cams[j])
            if wrong is None:
                continue
            c2, m2 = {**cams, j: wrong}, dict(mks)
            for k in [k for k, i in free_child.items() if i == j]:
                b = next(o for o in obs if o.image == j and o.marker == k)
                (Rmc, tmc), = ippe_candidates(b.corners, sizes[k], camera)[:1]
                m2[k] = (wrong[0].T @ Rmc, wrong[0].T @ (tmc - wrong[1]))  # X_w = R_c^T (R_mc X_m + t_mc - t_c)
            if misfits(obs, bundle_adjust(obs, sizes, camera, c2, m2, known, cfg.bundle), 0.5, known):
                kw["forced_out"].append(j)
                made["image"] = j
                return c2, m2
        raise AssertionError("no wrong guess the adjustment keeps")

    monkeypatch.setattr(core, "initialize", wrong_guess)
    monkeypatch.setattr(core, "replace_markers", lambda obs, sizes, known, cfg, ba, bad, say: ba)
    monkeypatch.setattr(core, "resect_images", lambda obs, sizes, known, cfg, ba, bad, names, say: ba)
    lines: list[str] = []
    res = survey_detections(dets, names, CAM, control, config=cfg, progress=lines.append)
    j = made["image"]
    trials = [x for x in lines if f"the other pose of ambiguous view {names[j]}" in x]
    # from the adjusted poses the trial is worse (the final adjustment spread the guess into the cameras held
    # around it); from the chained poses it is better, and kept
    assert len(trials) == 2 and "from the chained poses" in trials[-1], "\n".join(lines)
    assert dict(res.stages).get("branch trials", 0) > 0
    truth = {m.key: m.center for m in site}
    err = {m.key: np.linalg.norm(m.center - truth[m.key]) for m in res.markers}
    err_good = {m.key: np.linalg.norm(m.center - truth[m.key]) for m in good.markers}
    # the survey without the wrong guess: 17.6 mm at most (this room's weakest marker), cost 513.6
    assert set(err) == set(err_good) and max(err.values()) < 0.02, "\n".join(lines)
    np.testing.assert_allclose([err[k] for k in sorted(err)], [err_good[k] for k in sorted(err)], atol=1e-4)
    assert res.bundle.cost <= good.bundle.cost * 1.001


def test_the_behind_guard_can_be_turned_off_and_the_scale_benchmark_turns_off_what_it_names(room, monkeypatch):
    """``BundleConfig.reject_behind`` reaches the solver (False: no infeasibility count, plain LM), and
    ``benchmarks/survey_scale.py --without`` turns off the safeguard it names and nothing else."""
    from survey_scale import _config

    import indoorpose.survey.bundle as bundle

    obs, sizes, known, good = _adjusted_from_truth(room, 3)
    given = _keyword_spy(monkeypatch, bundle, "levenberg_marquardt", "infeasible")
    for guard in (True, False):
        given.clear()
        r = bundle_adjust(obs, sizes, CAM, good.cameras, good.markers, known,
                          BundleConfig(sigma_px=0.5, reject_behind=guard), with_covariance=False)
        assert given and all((g is not None) == guard for g in given)
        assert r.cost == pytest.approx(good.cost, rel=1e-6)  # from the minimum, either way: the same minimum
    base, no_guard, no_window = _config(), _config(("behind-guard",)), _config(("window",))
    assert base.bundle.reject_behind and base.adjust_window == 100
    assert not no_guard.bundle.reject_behind and no_guard.adjust_window == 100
    assert no_window.bundle.reject_behind and no_window.adjust_window > 10**6
    assert no_guard.bundle.sigma_px == base.bundle.sigma_px and no_window.default_size_m == base.default_size_m
