import json
import re

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from indoorpose.cli.main import main


@pytest.fixture()
def scene(tmp_path, bc129_view):
    site, cam, view = bc129_view
    site.save(tmp_path / "site.yaml")
    cam.save(tmp_path / "camera.yaml")
    img = tmp_path / "imgs"
    img.mkdir()
    cv2.imwrite(str(img / "a.png"), view.image)
    cv2.imwrite(str(img / "c.png"), view.image)
    (img / "b.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    return tmp_path, view


def test_locate_json_batch_with_a_corrupt_image(scene, capsys, locate_record):
    tmp, view = scene
    code = main(["locate", str(tmp / "imgs"), "--map", str(tmp / "site.yaml"), "--camera", str(tmp / "camera.yaml"),
                 "--format", "json"])
    out = capsys.readouterr().out.strip().splitlines()
    records = [locate_record(json.loads(line)) for line in out]  # stdout carries JSON lines only, one schema
    assert [r["image"].rsplit("/", 1)[-1] for r in records] == ["a.png", "b.png", "c.png"]
    assert code == 1
    bad = records[1]
    assert bad["status"] == "failed" and "b.png" in bad["reason"] and bad["camera_center"] is None
    for r in (records[0], records[2]):
        assert r["status"] == "ok"
        np.testing.assert_allclose(r["camera_center"], view.camera_center, atol=0.01)
        assert set(r) >= {"image", "status", "reason", "camera_center", "R_world_to_cam", "angles_phi_omega_kappa",
                          "sigma0_px", "n_points", "markers", "covariance"}
        assert r["n_points"] == 4 * len([m for m in r["markers"] if m["used"]])
        assert all({"id", "residual_px", "weight"} <= set(m) for m in r["markers"])
        assert np.array(r["covariance"]).shape == (6, 6) and np.array(r["pose_covariance"]).shape == (6, 6)
        R = np.array(r["R_world_to_cam"])
        np.testing.assert_allclose(Rotation.from_quat(r["quaternion_xyzw"]).as_matrix(), R.T, atol=1e-8)


def test_locate_table_and_csv(scene, capsys):
    tmp, _ = scene
    args = [str(tmp / "imgs" / "a.png"), "--map", str(tmp / "site.yaml"), "--camera", str(tmp / "camera.yaml")]
    assert main(["locate", *args, "--weighting", "unit"]) == 0
    out = capsys.readouterr().out
    assert "ok" in out and "sigma0_px" in out
    assert main(["locate", *args, "--format", "csv"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("image,status,reason,method,x_m") and len(lines) == 2


def test_locate_bad_map_names_the_row(scene, capsys):
    tmp, _ = scene
    bad = tmp / "bad.yaml"
    bad.write_text("markers:\n  - id: 1\n    family: apriltag_36h11\n    center: [0, 1, 1]\n    size: 0.1\n"
                   "    normal: [1, 0, 0]\n    up: [1, 0, 0]\n")
    code = main(["locate", str(tmp / "imgs" / "a.png"), "--map", str(bad), "--camera", str(tmp / "camera.yaml")])
    err = capsys.readouterr().err
    assert code == 2 and "bad.yaml" in err and "marker 1 (id 1)" in err and "not orthogonal" in err


def test_detect_json_without_a_map(scene, capsys):
    tmp, view = scene
    code = main(["detect", str(tmp / "imgs" / "a.png"), str(tmp / "missing.png"), "--format", "json"])
    recs = [json.loads(x) for x in capsys.readouterr().out.strip().splitlines()]
    assert code == 1
    assert recs[0]["status"] == "ok" and recs[1]["status"] == "failed" and "no such file" in recs[1]["reason"]
    ids = {d["id"] for d in recs[0]["detections"]}
    assert {k[1] for k in view.fully_visible(1296, 730)} <= ids
    d0 = recs[0]["detections"][0]
    assert set(d0) == {"family", "id", "center", "corners"} and len(d0["corners"]) == 4


def test_detect_opencv_backend_table(scene, capsys):
    tmp, _ = scene
    assert main(["detect", str(tmp / "imgs" / "a.png"), "--detector", "opencv", "--family", "apriltag_36h11"]) == 0
    assert "opencv" in capsys.readouterr().out


@pytest.mark.slow
def test_demo_writes_report_and_plots(tmp_path, capsys, figures, monkeypatch):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--frames-between", "0", "--quiet"]) == 0
    got = capsys.readouterr()
    text = got.out
    assert "Seed 002 Table 7 stations" in text and "rmse_m" in text
    assert "tukey_err_cm" not in text and "demo frames" not in got.err  # the per-frame table needs --verbose
    from indoorpose.cli._progress import LineProgress

    monkeypatch.setattr(LineProgress, "silent_for_s", 0.0)  # in a log: a plain line per 10 %, not a tqdm bar
    assert main(["demo", "--out", str(tmp_path / "d2"), "--frames-between", "0", "--verbose"]) == 0
    got = capsys.readouterr()
    assert "tukey_err_cm" in got.out and "demo frames: 100 % (7/7 frame)" in got.err and "\r" not in got.err
    rep = json.loads((out / "report.json").read_text())
    for method in ("unit", "tukey"):
        assert {"rmse_m", "median_error_m", "max_error_m", "n_frames", "n_failed"} <= set(rep[method])
        assert rep[method]["n_frames"] == 7
    # two tags were moved after the survey: Tukey rejects them, unit weight is pulled off
    assert rep["tukey"]["rmse_m"] < 0.01
    assert rep["tukey"]["rmse_m"] < rep["unit"]["rmse_m"]
    assert (out / "trajectory_tukey.tum").read_text().count("\n") >= 7
    for png in ("trajectory_top.png", "error_cdf.png"):
        assert (out / png).read_bytes()[:4] == b"\x89PNG"
    # the top view names the two moved tags, to scale
    top = figures.named("demo/trajectory_top.png").axes[0]
    assert top.get_aspect() == 1.0
    texts = " ".join(t.get_text() for t in top.texts)
    assert "tag 120" in texts and "tag 56" in texts and "moved 0.12 m" in texts
    assert any(t.get_text().startswith("moved: tag 120, tag 56") for t in top.get_legend().get_texts())
    # the commands the demo suggests: track its frames (stamped by name), evaluate against its truth,
    # and draw the residuals of one frame, unit vs Tukey
    site, cam = str(out / "bc129_site.yaml"), str(out / "camera.yaml")
    assert sorted(p.name for p in (out / "stations").iterdir()) == [f"station{k}.png" for k in range(1, 8)]
    assert main(["track", str(out / "frames"), "--map", site, "--camera", cam, "--out", str(out / "t.tum")]) == 0
    assert main(["evaluate", str(out / "t.tum"), "--truth", str(out / "groundtruth.tum"),
                 "--json", str(out / "ev.json")]) == 0
    ev = json.loads((out / "ev.json").read_text())["estimates"][0]
    assert ev["n_matched"] == 7 and ev["stats"]["rmse_m"] == pytest.approx(rep["tukey"]["rmse_m"], rel=1e-3)
    capsys.readouterr()
    for w in ("unit", "tukey"):
        assert main(["locate", str(out / "stations" / "station4.png"), "--map", site, "--camera", cam,
                     "--weighting", w, "--format", "json", *(["--max-sigma0", "inf"] if w == "unit" else [])]) == 0
        (out / f"{w}.json").write_text(capsys.readouterr().out)
    rec = json.loads((out / "tukey.json").read_text())
    obs = rec["observations"]
    assert len(obs) == rec["n_points"] and {o["point"] for o in obs} <= {"TL", "TR", "BR", "BL", "center"}
    # station 4 sees tag 120, moved after the survey: Tukey gives its corners weight 0
    assert any(o["id"] == 120 for o in obs) and all(o["weight"] == 0 for o in obs if o["id"] == 120)
    assert main(["plot", "residuals", str(out / "unit.json"), str(out / "tukey.json"),
                 "--out", str(out / "res.png")]) == 0
    assert (out / "res.png").read_bytes()[:4] == b"\x89PNG"
    # one panel per result, the image points named by marker and corner
    res = figures.named("res.png")
    ticks = [t.get_text() for t in res.axes[0].get_xticklabels()]
    assert len(ticks) == rec["n_points"] and f"120:{obs[[o['id'] for o in obs].index(120)]['point']}" in ticks
    figures.check()
    (out / "bad.json").write_text('{"status": "failed", "reason": "no markers detected", "image": "x.png"}\n')
    assert main(["plot", "residuals", str(out / "bad.json"), "--out", str(out / "r2.png")]) == 2
    assert "x.png is not located (no markers detected)" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["resection-outliers", "corner-room", "coded-exp1", "coded-exp2", "coded-track",
                                  "coded-weights", "coded-blunders",
                                  "corner-room-ranging", "bc129", "omniview-sigma", "omniview-occlusion",
                                  "omniview-kidnap", "omniview-ablation", "omniview-tours", "omniview-samples",
                                      "omniview-illumination", "retrieval", "retrieval-global", "lidar-mcl",
                                  "lidar-fusion",
                                  "startup", "calibration-convergence", "survey-bc129"])
@pytest.mark.slow
def test_experiments_quick_json(tmp_path, capsys, name, figures, monkeypatch):
    from indoorpose.cli._progress import LineProgress

    monkeypatch.setattr(LineProgress, "silent_for_s", 0.0)  # every 10 % step printed, however fast the run
    # in this process: a cluster's start costs more than these short runs gain; the runs on workers are checked
    # against these by tests/test_execution.py, and test_progress runs an experiment on the default cluster
    monkeypatch.setenv("INDOORPOSE_SCHEDULER", "serial")
    path = tmp_path / "out.json"
    assert main(["experiment", name, "--quick", "--seed", "1", "--json", str(path), "--out", str(tmp_path)]) == 0
    got = capsys.readouterr()
    text = got.out
    # progress in a log: a line per 10 % of the repetitions, rising to all of them
    steps = re.findall(rf"experiment {name}: +(\d+) % \((\d+)/(\d+) runs\)", got.err)
    assert steps and steps[-1][0] == "100" and steps[-1][1] == steps[-1][2]
    assert [int(s[1]) for s in steps] == sorted(int(s[1]) for s in steps)
    wide = [x for x in text.splitlines() if len(x) > 120 and " " in x.strip()]  # (a lone long path may not fit)
    assert not wide, f"lines of the report wider than 120 columns: {wide}"
    assert "seed" in text
    # every experiment draws its figures, named after it
    pngs = sorted(tmp_path.glob(name.replace("-", "_") + "*.png"))
    assert pngs and all(p.read_bytes()[:4] == b"\x89PNG" for p in pngs)
    figures.check()  # labelled axes with units, every series in a legend outside the data
    assert sorted(str(f.get_label()) for f in figures.figures) == [str(p) for p in pngs]
    assert "figures: " + str(pngs[0]) in text or "figures: " in text and str(pngs[0]) in text
    data = json.loads(path.read_text())
    assert data["rows"] and data["summary"]
    if name == "bc129":
        assert [p["position"] for p in data["positions"]] == list(range(1, 8))
        for p in data["positions"]:
            assert {"ls", "mds", "srls", "rig_joint"} <= set(p)
            assert set(p["srls"]) >= {"rmse_m", "error_ratio", "seed_rmse_m", "seed_error_ratio"}
            assert p["rig_joint"]["rmse_m"] < p["average"]["rmse_m"]  # the joint resection beats the average
    if name == "corner-room-ranging":  # half the errors are at least the median, so RMS >= median / sqrt(2)
        for m in ("mds", "mds-smacof", "srls", "ls", "ls_rigid"):
            median = data["summary"][f"ideal/{m}_median_error_ratio"]
            assert 0 < median <= np.sqrt(2) * data["summary"][f"ideal/{m}_error_ratio"] + 1e-12
    if name == "retrieval":
        methods = {r["method"]: r for r in data["rows"]}
        assert "grey histogram intersection" in methods and "GIRC rough entropy + Gaussian (seed)" in methods
        assert all(0 <= r["recall_at_1_pct"] <= r["recall_at_5_pct"] <= 100 for r in data["rows"])
    if name == "retrieval-global":
        assert len(data["rows"]) == 4 and all(r["starts"] == 3 for r in data["rows"])
    if name == "omniview-ablation":  # every variant on the same tours, clean and occluded
        variants = [r["variant"] for r in data["rows"]]
        assert variants[0].startswith("ours") and variants[-1] == "seed 003's plain filter" and len(variants) == 7
        conditions = data["summary"]["conditions"]
        assert all(r[c]["tours"] == data["summary"]["repeats"] for r in data["rows"] for c in conditions)
    if name == "omniview-tours":  # UT2's disturbances: COC far worse than SOC, as the seed's Table II
        m = {r["tour"]: r for r in data["rows"]}
        assert set(m) == {"UT1", "UT2", "UT4", "reference point"}
        assert m["UT2"]["COC"]["mean_error_m"] > 2 * m["UT2"]["SOC"]["mean_error_m"]
        assert all(np.isfinite(m["reference point"][k]["final_error_m"]) for k in ("SOC", "COC"))
        assert set(data["courses"]) == {"UT1", "UT2", "UT4"}
    if name == "omniview-samples":  # every cell on the same tours, both filters (times: benchmarks/mcl_update.py)
        cells = {(r["filter"], r["samples"], r["grounded"]): r for r in data["rows"]}
        assert len(cells) == 8 and all(r["tours"] == data["summary"]["repeats"] for r in cells.values())
        assert {f for f, _, _ in cells} == {"ours", "seed 003's filter"}
        assert all(0 < r["ms_per_step"] < 1000 for r in cells.values())
        ours = sorted(k for k in cells if k[0] == "ours")
        # the seed's filter starts uniform: the same tours, other errors than ours in the same cell
        assert all(cells[("seed 003's filter", *k[1:])]["mean_error_m"] != cells[k]["mean_error_m"] for k in ours)
    if name == "omniview-kidnap":  # the seed's own filter is a row of its own, on the same tours
        assert [r["grounded"] for r in data["rows"]][:2] == ["seed 003's filter (200 grounded)",
                                                             "200 grounded, no lock check"]
    if name == "lidar-fusion":  # the EKF's fused odometry (wheel + IMU) keeps AMCL closer than the slipping wheels
        m = {r["method"]: r for r in data["rows"]}
        assert m["AMCL on EKF (wheel + IMU)"]["p95_m"] < 0.7 * m["AMCL on wheel odometry"]["p95_m"]
        assert m["AMCL on EKF (wheel + IMU)"]["mean_m"] < 0.9 * m["AMCL on wheel odometry"]["mean_m"]
        assert m["AMCL on wheel odometry"]["mean_m"] < 0.3 < m["wheel odometry alone"]["mean_m"]
        assert m["EKF alone (wheel + IMU + UWB)"]["p95_m"] < 0.5
    if name == "lidar-mcl":  # standing still from a wrong start: only our rule updates
        m = {r["case"]: r for r in data["rows"]}
        ours = m["standing still, update while cov > 0.001 (ours)"]
        printed = m["standing still, update while cov < 0.001 (seed 4.3 as printed)"]
        assert printed["updates_median"] == 0 < ours["updates_median"] and ours["median_m"] < printed["median_m"]
    if name == "omniview-occlusion":
        assert data["occlusion_pct"] == [0, 40, 80]
        assert len(data["soc_mean_error_m"]) == len(data["coc_loss_pct"]) == 3


def test_resection_outliers_quick_meets_targets():
    from indoorpose.experiments.resection_outliers import run_resection_outliers

    s = run_resection_outliers(seed=0, quick=True).summary
    assert s["tukey_over_unit_median_10_20pct"] <= 0.6
    assert s["tukey_over_ransac_lm_median_10_20pct"] <= 1.1
    assert s["tukey_over_unit_median_0pct"] <= 1.05


@pytest.mark.slow
def test_tukey_beats_unit_weight_only_against_gross_errors_of_a_few_targets():
    from indoorpose.experiments.coded_studies import run_coded_blunders

    rows = {(r["layout"], r["kind"]): r for r in run_coded_blunders(seed=0, quick=True).rows}
    for layout in ("exp1", "exp2"):
        for m in ("Tukey (ours)", "Tukey (seed, per coordinate)"):
            # noise and systematic (calibration, survey) errors: no gain either way
            for kind in ("noise only", "calibration + survey"):
                assert abs(rows[layout, kind][m]["plane_gain_pct"]) < 10, (layout, kind, m)
            # one gross error: Tukey removes most of it; the seed's iterations as printed (full steps, no halving)
            # stop short of that on exp2's layout (+42-74 % in the quick run)
            for kind in ("mis-decoded target", "target surveyed 5 cm off", "occluded target"):
                assert rows[layout, kind][m]["plane_gain_pct"] > (50 if m == "Tukey (ours)" else 35), (layout, kind, m)
            assert rows[layout, "noise only"][m]["failed"] == 0
        assert rows[layout, "occluded target"]["Tukey (ours)"]["failed"] == 0
    # the seed's loop reweights at every iteration: where a target's weight flips at the threshold it cycles and
    # never converges (some of exp2's draws with a gross error); ours freezes the weights and converges in all
    seed, off = "Tukey (seed, per coordinate)", rows["exp2", "target surveyed 5 cm off"]
    assert 0 < off[seed]["failed"] < 0.5 * off["trials"] and off["Tukey (ours)"]["failed"] == 0


def test_the_seeds_fig11_needs_a_smaller_c_than_8():
    from indoorpose.experiments.coded_studies import run_coded_weights, zero_weight_ratio

    rng = np.random.default_rng(0)
    r = rng.normal(0, 1.0, (20000, 2))
    # Gaussian residuals: zero weight at c 0.6745 sigma per coordinate, c 1.1774 sigma per point
    assert zero_weight_ratio(r, "coordinate", 8.0, 1.0) == pytest.approx(8 * 0.6745, rel=0.02)
    assert zero_weight_ratio(r, "point", 8.0, 1.0) == pytest.approx(8 * 1.1774, rel=0.02)
    s = run_coded_weights(seed=0, quick=True).summary
    seed, ours = s["seed (per coordinate)"], s["ours (per point)"]
    assert seed["zero_weight_at_m0"] > 3 and ours["zero_weight_at_m0"] > 6  # not the figure's 2 m0
    assert seed["c_for_zero_at_2_m0"] < 5
    assert seed["observations"] == 2 * ours["observations"]


def test_bad_arguments_exit_2(capsys, tmp_path):
    assert main(["detect", str(tmp_path), "--quad-decimate", "0.5"]) == 2
    assert main(["experiment", "nope"]) == 2
    assert "invalid choice: 'nope'" in capsys.readouterr().err


def test_tum_round_trip(tmp_path):
    from scipy.spatial.transform import Rotation

    from indoorpose.trajectories import read_tum, write_tum

    rng = np.random.default_rng(0)
    R = Rotation.random(5, random_state=1).as_matrix()
    p = rng.normal(size=(5, 3))
    p[2] = np.nan  # a failed frame is skipped
    n = write_tum(tmp_path / "t.tum", np.arange(5) * 0.1, p, R)
    tr = read_tum(tmp_path / "t.tum")
    assert n == 4 and len(tr.stamps) == 4
    keep = [0, 1, 3, 4]
    np.testing.assert_allclose(tr.positions, p[keep], atol=1e-9)
    np.testing.assert_allclose(tr.R_world_to_cam(), R[keep], atol=1e-8)
    (tmp_path / "bad.tum").write_text("0 1 2 3\n")
    from indoorpose._io import FileFormatError

    with pytest.raises(FileFormatError, match="line 1: expected 8 values"):
        read_tum(tmp_path / "bad.tum")


def test_experiments_are_deterministic():
    from indoorpose.experiments.corner_room import run_corner_room
    from indoorpose.experiments.resection_outliers import run_resection_outliers

    assert run_resection_outliers(seed=3, trials=4).rows == run_resection_outliers(seed=3, trials=4).rows
    a = run_corner_room(seed=2, repeats=1).summary
    assert a == run_corner_room(seed=2, repeats=1).summary


@pytest.mark.parametrize("method", ["srls", "mds", "ls"])
def test_locate_ranging_methods_json(scene, capsys, method, locate_record):
    tmp, view = scene
    code = main(["locate", str(tmp / "imgs" / "a.png"), "--map", str(tmp / "site.yaml"), "--camera",
                 str(tmp / "camera.yaml"), "--method", method, "--format", "json"])
    rec = json.loads(capsys.readouterr().out)
    locate_record(rec)
    assert rec["covariance"] is None and rec["candidates"] and rec["position_covariance"] is not None
    assert code == 0 and rec["method"] == method and rec["status"] == "ok"
    np.testing.assert_allclose(rec["camera_center"], view.camera_center, atol=0.15)


@pytest.fixture()
def rig_scene(tmp_path):
    from indoorpose.geometry import world_to_body_from_yaw
    from indoorpose.sim import Renderer, RenderOptions, bc129_rig_poses, bc129_room, bc129_site, seed002_rig

    site, rig = bc129_site(), seed002_rig()
    site.save(tmp_path / "site.yaml")
    rig.save(tmp_path / "rig.yaml")
    ren = Renderer(site, rig.cameras[0].camera, RenderOptions(noise_std=2.0, blur_sigma=0.5), room=bc129_room())
    rng = np.random.default_rng(5)
    poses = bc129_rig_poses()[:2]
    for cam in rig:
        (tmp_path / cam.name).mkdir()
    for pose in poses:
        for cam in rig:
            Rc, Cc = cam.pose_world(world_to_body_from_yaw(pose["yaw_rad"]), pose["center"])
            cv2.imwrite(str(tmp_path / cam.name / f"p{pose['position']}.png"), ren.render(Rc, Cc, rng).image)
    return tmp_path, rig, [p["center"] for p in poses]


def test_locate_rig_folders_json(rig_scene, capsys, locate_record):
    tmp, rig, centers = rig_scene
    folders = [str(tmp / c.name) for c in rig]
    code = main(["locate", *folders, "--rig", str(tmp / "rig.yaml"), "--map", str(tmp / "site.yaml"), "--format",
                 "json"])
    recs = [json.loads(line) for line in capsys.readouterr().out.strip().splitlines()]
    for rec in recs:
        locate_record(rec)
        assert rec["image"] == "; ".join(rec["images"]) and rec["quaternion_xyzw"] is not None
    assert code == 0 and len(recs) == 2
    for rec, c in zip(recs, centers):
        assert rec["method"] == "resection"
        np.testing.assert_allclose(rec["camera_center"], c, atol=0.002)
    # the distances-only methods through the command line: classical MDS refined by stress minimisation
    assert main(["locate", *folders, "--rig", str(tmp / "rig.yaml"), "--map", str(tmp / "site.yaml"), "--method",
                 "mds-smacof", "--format", "json"]) == 0
    recs = [json.loads(line) for line in capsys.readouterr().out.strip().splitlines()]
    for rec, c in zip(recs, centers):
        assert rec["method"] == "mds-smacof"
        np.testing.assert_allclose(rec["camera_center"][:2], c[:2], atol=0.05)
    # a flat list must come in groups of one image per camera
    files = sorted(str(p) for p in (tmp / rig.cameras[0].name).iterdir())
    assert main(["locate", *files[:1], str(tmp / rig.cameras[1].name / "p1.png"), "--rig", str(tmp / "rig.yaml"),
                 "--map", str(tmp / "site.yaml")]) == 2
    assert "do not form frames of 3" in capsys.readouterr().err


def test_locate_rig_bad_file_and_corrupt_image(rig_scene, capsys, locate_record):
    tmp, rig, _ = rig_scene
    (tmp / "bad_rig.yaml").write_text("cameras:\n  - {name: a}\n")
    assert main(["locate", str(tmp / "a"), "--rig", str(tmp / "bad_rig.yaml"), "--map", str(tmp / "site.yaml")]) == 2
    assert "cameras[0] (a): field camera" in capsys.readouterr().err
    bad = tmp / rig.cameras[2].name / "p2.png"
    bad.write_bytes(b"not an image")
    code = main(["locate", *[str(tmp / c.name) for c in rig], "--rig", str(tmp / "rig.yaml"), "--map",
                 str(tmp / "site.yaml"), "--format", "json"])
    recs = [json.loads(line) for line in capsys.readouterr().out.strip().splitlines()]
    for rec in recs:
        locate_record(rec)
    assert len(recs) == 2 and recs[1]["unreadable"] and "p2.png" in recs[1]["unreadable"][0]
    assert recs[1]["status"] == "ok"  # the other two cameras still locate the rig
    assert code == 0


def test_locate_known_height_must_be_finite(scene, capsys):
    tmp, _ = scene
    assert main(["locate", str(tmp / "imgs" / "a.png"), "--map", str(tmp / "site.yaml"), "--camera",
                 str(tmp / "camera.yaml"), "--method", "srls", "--known-height", "nan"]) == 2
    assert "argument --known-height: must be a number in [-10000, 10000], got nan" in capsys.readouterr().err


def test_help_texts_name_no_internal_issue_and_explain_seed_numbers():
    """Every command's help reads without the project's tracker: no "issue N"; and the README says what the
    seeds are before it uses the word."""
    import argparse

    from indoorpose.cli.main import build_parser

    def helps(p):
        yield p.format_help()
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                for sub in a.choices.values():
                    yield from helps(sub)

    texts = list(helps(build_parser()))
    assert len(texts) > 30
    assert not [t.splitlines()[0] for t in texts if re.search(r"\bissue \d+", t, re.I)]
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    assert readme.index("**What the seeds are.**") < readme.index("\n## ")  # before the first section
    assert "issue " not in readme.lower().replace("tissue", "")


def test_an_experiment_lists_only_its_own_figures(tmp_path):
    """corner-room's figures are corner_room*.png but not corner_room_ranging*.png written in the same folder."""
    from indoorpose.experiments import get_experiment

    for name in ("corner_room.png", "corner_room_cdf.png", "corner_room_ranging.png", "bc129.png"):
        (tmp_path / name).write_bytes(b"")
    own = [p.name for p in get_experiment("corner-room").own_figures(tmp_path)]
    assert own == ["corner_room.png", "corner_room_cdf.png"]
    assert [p.name for p in get_experiment("corner-room-ranging").own_figures(tmp_path)] == ["corner_room_ranging.png"]


def test_coded_experiments_give_every_method_the_same_blunders(monkeypatch):
    """Paired comparison: at a station, unit and Tukey weighting (and both centre estimates) resect the same
    detections with the same blunders."""
    from indoorpose.experiments import coded_experiments as ce

    seen = {}

    def record(site, cam, dets, config):
        key = (config.weighting, config.weight_per, config.start)
        seen.setdefault(key, []).append([(d.id, tuple(np.round(d.center, 9))) for d in dets])
        return np.zeros(3), np.zeros((0, 2))

    monkeypatch.setattr(ce, "_resect_centres", record)
    monkeypatch.setattr(ce, "BLUNDER_RATE", 0.5)  # many blunders, so that unpaired draws could not agree
    ce.CODED_EXP1.run(seed=3, quick=True)
    # unit and our Tukey on both centre estimates (seed's, corrected, per station); the seed's weights from the
    # closed form and from eq. 9 on the seed's centres: all with the same blunders
    unit, tukey = seen[("unit", "point", "pnp")], seen[("tukey", "point", "pnp")]
    coord, seed = seen[("tukey", "coordinate", "pnp")], seen[("tukey", "coordinate", "centroid")]
    assert len(seen) == 5 and unit and unit == tukey
    # the seed's weights run on our detector's centres, then on the seed's whole chain: its own detections, which
    # its unit-weight row shares
    assert coord == seed[::2] == unit[::2]
    assert seed[1::2] == seen[("unit", "coordinate", "centroid")]
