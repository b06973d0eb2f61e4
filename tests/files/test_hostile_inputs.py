"""Bounds on what users type, silent wrong answers turned into errors, and files that used to end in
a traceback: every case is exit 2 with the file, line or option named."""

import json
import subprocess
import sys
import time
import zipfile

import cv2
import numpy as np
import pytest

from indoorpose._io import FileFormatError
from indoorpose.camera import Camera
from indoorpose.cli.main import main


def _write(path, text):
    path.write_text(text)
    return str(path)


# ----------------------------------------------------------------------------- item 7: bounds


@pytest.mark.parametrize("argv, named", [
    (["markers", "apriltag", "--ids", "0-99999999999", "--size", "0.1", "--out", "{x.pdf}"], "out of range"),
    (["markers", "coded", "5", "--diameter", "0.2", "--px-per-m", "1e7", "--out", "{cx}"], "--px-per-m"),
    (["markers", "coded", "5", "--diameter", "0.2", "--px-per-m", "200000", "--out", "{cx}"], "at most 10000"),
    (["calibrate", "{imgs}", "--grid", "2x2", "--square", "0.025", "--out", "{c.yaml}"], "each side from 3"),
    (["calibrate", "{imgs}", "--grid", "100000x100000", "--square", "0.025", "--out", "{c.yaml}"], "to 200"),
    (["calibrate", "{imgs}", "--grid", "9x6", "--square", "1e300", "--out", "{c.yaml}"], "--square"),
    (["survey", "{imgs}", "--camera", "c.yaml", "--control", "k.yaml", "--size", "1e300", "--out", "{s.yaml}"],
     "--size"),
    (["fuse", "--odometry", "o.csv", "--gate", "nan", "--out", "{t.tum}"], "--gate"),
    (["simulate", "boards", "--images", "1000000000", "--out", "{b}"], "--images"),
    (["simulate", "walk", "--frames", "100000000", "--out", "{w}"], "--frames"),
    (["track", "f", "--map", "m", "--camera", "c", "--every", "0"], "--every"),
    (["detect", "x.png", "--quad-decimate", "inf"], "--quad-decimate"),
])
def test_typed_counts_and_sizes_are_bounded_before_any_work(tmp_path, capsys, argv, named):
    (tmp_path / "imgs").mkdir()
    cv2.imwrite(str(tmp_path / "imgs" / "a.png"), np.full((64, 64), 128, np.uint8))
    args = [str(tmp_path / a.strip("{}")) if a.startswith("{") else a for a in argv]
    t0 = time.perf_counter()
    try:
        rc = main(args)
    except SystemExit as exc:  # argparse's own exit for a value out of range
        rc = exc.code
    assert rc == 2
    assert named in capsys.readouterr().err
    assert time.perf_counter() - t0 < 10


def test_a_command_file_asking_for_1e300_seconds_is_refused_not_run(tmp_path, capsys):
    cmds = _write(tmp_path / "c.txt", "0 f\n1e300 s\n")
    assert main(["drive", cmds, "--sim"]) == 2
    assert "line 2: time must be between 0 and 86400 s" in capsys.readouterr().err
    cmds = _write(tmp_path / "d.txt", "0 f\n80000 s\n")  # a valid file, longer than the simulator runs
    assert main(["drive", cmds, "--sim"]) == 2
    assert "runs at most 3600 s" in capsys.readouterr().err


# ----------------------------------------------------------------------------- item 8: silent wrong answers


_K = "camera_matrix:\n  rows: 3\n  cols: 3\n  data: [{}]\n"


@pytest.mark.parametrize("text, why", [
    (_K.format("800, 2, 320, 0, 800, 240, 0, 0, 1"), "skew"),
    (_K.format("800, 0, 320, 0, 800, 240, 0, 0, 2"), "0 0 1"),
    (_K.format("800, 0, 0, 0, 800, 0, 320, 240, 1"), "0 0 1"),  # transposed
    ("fx: 800\nfy: 800\ncx: 320\ncy: 240\nwidth: true\nheight: 480\n", "Camera.width"),
    ("fx: true\nfy: 800\ncx: 320\ncy: 240\n", "Camera.fx"),
    ("fx: 800\nfy: 800\ncx: 320\ncy: 240\nwidth: 1e12\nheight: 480\n", "Camera.width"),
])
def test_camera_files_that_would_give_a_wrong_pose_are_refused(tmp_path, text, why):
    path = _write(tmp_path / "cam.yaml", text)
    with pytest.raises(FileFormatError, match=why) as e:
        Camera.load(path)
    assert "cam.yaml" in str(e.value)
    good = _K.format("800, 0, 320, 0, 800, 240, 0, 0, 1")
    assert Camera.load(_write(tmp_path / "ok.yaml", good)).K[0, 1] == 0.0


@pytest.mark.parametrize("stamp", ["nan", "inf", "-inf"])
def test_odometry_refuses_non_finite_stamps_instead_of_writing_them(tmp_path, capsys, stamp):
    log = _write(tmp_path / "p.txt", f"f\n0 0 0.0\nf\n100 -100 {stamp}\ns\n200 -200 2.0\n")
    out = tmp_path / "t.tum"
    assert main(["odometry", log, "--out", str(out)]) == 2
    assert "line 4: time must be a finite number" in capsys.readouterr().err and not out.exists()


def test_write_tum_refuses_a_non_finite_stamp(tmp_path):
    from indoorpose.trajectories import write_tum

    with pytest.raises(ValueError, match="row 1 is nan"):
        write_tum(tmp_path / "t.tum", [0.0, np.nan], np.zeros((2, 3)), np.stack([np.eye(3)] * 2))
    assert not (tmp_path / "t.tum").exists()


def test_a_16_bit_png_of_12_bit_data_finds_the_same_tags(tmp_path):
    from indoorpose._io.images import read_image
    from indoorpose.markers.detector import MarkerDetector

    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    img = np.full((400, 600), 230, np.uint8)
    for k, x0 in enumerate((60, 340)):
        img[100:300, x0:x0 + 200] = cv2.aruco.generateImageMarker(d, 7 + k, 200, borderBits=1) // 2 + 20
    cv2.imwrite(str(tmp_path / "a8.png"), img)
    cv2.imwrite(str(tmp_path / "a12.png"), img.astype(np.uint16) * 16)  # 12-bit samples, as machine-vision cameras
    det = MarkerDetector(["apriltag_36h11"])
    i8, _ = read_image(tmp_path / "a8.png")
    i12, err = read_image(tmp_path / "a12.png")
    assert err == "" and i12.dtype == np.uint8 and np.array_equal(i12, i8)
    found = sorted(x.id for x in det.detect(i12))
    assert found == [7, 8] == sorted(x.id for x in det.detect(i8))


def test_steps_without_truth_are_left_out_of_the_summary_not_nan(tmp_path, capsys):
    from indoorpose.readers.tours import TourData, save_tour

    rng = np.random.default_rng(3)
    T, n = 60, 16
    odo = np.column_stack([np.linspace(0, 30, T), np.zeros(T), np.zeros(T)])
    feats = rng.uniform(0.2, 0.8, (T, n, 3))
    truth = odo.copy()
    truth[10] = np.nan
    save_tour(tmp_path / "teach.npz", TourData(odo, feats, None, None))
    save_tour(tmp_path / "run.npz", TourData(odo, feats, truth, None))
    assert main(["omniview", "teach", str(tmp_path / "teach.npz"), "--out", str(tmp_path / "g.npz")]) == 0
    assert main(["omniview", "localize", str(tmp_path / "run.npz"), "--graph", str(tmp_path / "g.npz"),
                 "--samples", "300", "--grounded", "20", "--out", str(tmp_path / "est.csv")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "1 of 60 steps have no truth" in "\n".join(lines)
    row = lines[lines.index(next(ln for ln in lines if "mean error" in ln)) + 2].split()
    assert row[0] == "59" and all(np.isfinite(float(v)) for v in row)


# ----------------------------------------------------------------------------- item 9: tracebacks -> errors


def _tour_variants(tmp_path):
    good = tmp_path / "good.npz"
    np.savez(good, odometry=np.zeros((3, 3)), features=np.zeros((3, 4, 3)))
    trunc = tmp_path / "truncated.npz"
    trunc.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    (tmp_path / "empty.npz").write_bytes(b"")
    np.save(tmp_path / "plain.npy", np.zeros((3, 3)))
    np.savez(tmp_path / "objects.npz", odometry=np.array([{"a": 1}], dtype=object), features=np.zeros((1, 4, 3)))
    np.savez(tmp_path / "nosteps.npz", odometry=np.zeros((0, 3)), features=np.zeros((0, 4, 3)))
    (tmp_path / "text.npz").write_text("odometry: none\n")
    return {"truncated.npz": "not a complete .npz archive", "empty.npz": "empty file",
            "plain.npy": "a single .npy array", "objects.npz": "not numbers|not a tour",
            "nosteps.npz": "no steps", "text.npz": "not a complete .npz archive"}


def test_broken_tours_are_named_errors(tmp_path, capsys):
    for name, why in _tour_variants(tmp_path).items():
        assert main(["omniview", "teach", str(tmp_path / name), "--out", str(tmp_path / "g.npz")]) == 2, name
        err = capsys.readouterr().err
        assert name in err and "Traceback" not in err
        assert any(w in err for w in why.split("|")), err


def test_an_archive_that_would_expand_past_the_limit_is_refused_unread(tmp_path):
    from indoorpose._io.npz_files import load_npz

    path = tmp_path / "big.npz"
    np.savez_compressed(path, odometry=np.zeros((100_000, 3)), features=np.zeros((1, 1, 3)))
    assert path.stat().st_size < 50_000  # 2.4 MB of zeros compress to almost nothing
    with pytest.raises(FileFormatError, match="once decompressed"):
        load_npz(path, "tour", max_bytes=1_000_000)


@pytest.fixture(scope="module")
def retrieval_db(tmp_path_factory):
    d = tmp_path_factory.mktemp("db")
    rng = np.random.default_rng(0)
    for k in range(4):
        cv2.imwrite(str(d / f"{k}.png"), cv2.GaussianBlur(rng.integers(0, 255, (96, 128), np.uint8), (7, 7), 2))
    assert main(["retrieval", "index", str(d), "--out", str(d / "db.npz")]) == 0
    return d


@pytest.mark.parametrize("change, why", [
    (lambda m: m.update(names=m["names"][:2]), "4 images but 2 names"),
    (lambda m: m["config"].update(colour="blue"), "field config"),
    (lambda m: m.pop("config"), "field config is missing"),
    (lambda m: m.update(format="something-else"), "field format"),
    (lambda m: m.update(names="0.png"), "field names"),
    (None, "invalid JSON"),
])
def test_a_retrieval_database_with_a_changed_sidecar_is_a_named_error(retrieval_db, tmp_path, capsys, change, why):
    import shutil

    db = tmp_path / "db.npz"
    shutil.copy(retrieval_db / "db.npz", db)
    meta = json.loads((retrieval_db / "db.npz.json").read_text())
    if change is None:
        (tmp_path / "db.npz.json").write_text('{"format": "indoorpose-girc-1", ')
    else:
        change(meta)
        (tmp_path / "db.npz.json").write_text(json.dumps(meta))
    assert main(["retrieval", "query", str(retrieval_db / "0.png"), "--db", str(db)]) == 2
    err = capsys.readouterr().err
    assert why in err and "db.npz" in err and "Traceback" not in err


def test_json_lines_nested_100k_deep_are_a_named_error(tmp_path, capsys):
    deep = _write(tmp_path / "deep.jsonl", "[" * 100_000 + "]" * 100_000 + "\n")
    truth = _write(tmp_path / "t.tum", "0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n")
    assert main(["evaluate", deep, "--truth", truth]) == 2
    assert "deep.jsonl: line 1: JSON nested too deep" in capsys.readouterr().err
    assert main(["plot", "residuals", deep, "--out", str(tmp_path / "r.png")]) == 2
    assert "deep.jsonl: line 1: JSON nested too deep" in capsys.readouterr().err


def test_map_coordinates_of_1e308_are_refused_and_stdout_stays_json(tmp_path):
    site = _write(tmp_path / "site.yaml", "markers:\n- {id: 1, family: apriltag_36h11, center: [1.0e+308, 0, 1], "
                  "size: 0.1, normal: [0, 1, 0], up: [0, 0, 1]}\n")
    cam = _write(tmp_path / "cam.yaml", "fx: 800\nfy: 800\ncx: 320\ncy: 240\n")
    cv2.imwrite(str(tmp_path / "a.png"), np.full((480, 640), 128, np.uint8))
    r = subprocess.run([sys.executable, "-m", "indoorpose.cli.main", "locate", str(tmp_path / "a.png"), "--map", site,
                        "--camera", cam, "--format", "json"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stdout == ""
    assert "site.yaml: marker 1 (id 1): center" in r.stderr and "1e+07 m" in r.stderr


@pytest.mark.parametrize("n, planar", [(30, False), (4, True), (8, True)])
def test_resection_far_from_the_origin_matches_the_local_solution(n, planar):
    # without a local frame one tag 1000 km out was off by 4 mm and 8 coplanar points by 13 mm
    from indoorpose.solvers.resection import ResectionConfig, resect

    rng = np.random.default_rng(5)
    cam = Camera(900.0, 900.0, 640.0, 360.0, width=1280, height=720)
    if planar:
        P = np.column_stack([rng.uniform(-0.3, 0.3, n), np.full(n, 4.0), rng.uniform(-0.3, 0.3, n)])
    else:
        P = np.column_stack([rng.uniform(-2, 2, n), rng.uniform(3, 6, n), rng.uniform(-1, 1, n)])
    # camera at C looking along +y (x right, image y down = world -z), turned a little
    R = cv2.Rodrigues(np.array([0.03, -0.05, 0.02]))[0] @ np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    C = np.array([0.1, -0.2, 0.3])
    uv, _ = cv2.projectPoints(P, cv2.Rodrigues(R)[0], -R @ C, cam.K, None)
    uv = uv.reshape(-1, 2) + rng.normal(0, 0.3, (n, 2))
    # the a-priori corner noise of these data (0.3 px) in the covariance: with 8 points a sigma0 drawn low would
    # otherwise make the check below fail by chance (the defaults are calibrated on rendered walks, 0.03 px)
    near = resect(P, uv, cam, config=ResectionConfig(sigma_prior_px=0.3, prior_dof=10))
    std = np.sqrt(np.diag(near.covariance)[:3])
    assert near.ok and np.all(np.abs(near.camera_center - C) < 4 * std + 1e-3)  # a small target: weak, as it says
    for off in (1e5, 1e6, 9.9e6):  # UTM-sized coordinates
        o = np.array([off, 0.7 * off, 12.0])
        far = resect(P + o, uv, cam, config=ResectionConfig(sigma_prior_px=0.3, prior_dof=10))
        assert far.ok
        np.testing.assert_allclose(far.camera_center - o, near.camera_center, atol=1e-5)
        np.testing.assert_allclose(far.R_world_to_cam, near.R_world_to_cam, atol=1e-7)


@pytest.mark.parametrize("text, why", [
    (b"f\n0 0\n\xff\xfe\n", "p.txt: line 3: not UTF-8"),
])
def test_non_utf8_bytes_are_named_with_the_file_and_line(tmp_path, capsys, text, why):
    (tmp_path / "p.txt").write_bytes(text)
    assert main(["odometry", str(tmp_path / "p.txt")]) == 2
    assert why in capsys.readouterr().err


def test_a_zero_quaternion_in_a_tum_file_names_the_line(tmp_path, capsys):
    truth = _write(tmp_path / "t.tum", "0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 0\n")
    est = _write(tmp_path / "e.tum", "0 0 0 0 0 0 0 1\n")
    assert main(["evaluate", est, "--truth", truth]) == 2
    assert "t.tum: line 2: quaternion qx qy qz qw has norm 0" in capsys.readouterr().err


def test_a_truncated_bag_names_the_file(tmp_path, capsys):
    from indoorpose.readers.sources import BagSource

    bag = tmp_path / "broken.bag"
    bag.write_bytes(b"#ROSBAG V2.0\n" + bytes(200))
    with pytest.raises(ValueError, match="broken.bag"):
        list(BagSource(bag))
    path = tmp_path / "not_a_zip.npz"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("odometry.npy", b"garbage")
    assert main(["omniview", "teach", str(path), "--out", str(tmp_path / "g.npz")]) == 2
    assert "not_a_zip.npz" in capsys.readouterr().err
