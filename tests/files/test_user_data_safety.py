"""Nothing a user has on disk is deleted or replaced by an incomplete or wrong file, and wrong inputs are refused
rather than answered: one test per row of ``benchmarks/robustness_cases.py`` items 33.1-33.13."""

import json
import os
import shutil
import socket
import subprocess
import sys
import threading
import time

import cv2
import numpy as np
import pytest

from indoorpose._io import FileFormatError
from indoorpose.cli.main import main


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    """12 rendered walk frames, the site map and the camera (files), and the truth of frame 0."""
    from indoorpose.sim.sequences import bc129_walk

    d = tmp_path_factory.mktemp("walk")
    site, cam, frames = bc129_walk(12, np.random.default_rng(4))
    site.save(d / "site.yaml")
    cam.save(d / "cam.yaml")
    (d / "frames").mkdir()
    for k, f in enumerate(frames):
        cv2.imwrite(str(d / "frames" / f"{k:05d}.png"), f.image)
    return d, site, cam, frames


def _copy(walk, tmp_path):
    d = walk[0]
    for name in ("site.yaml", "cam.yaml"):
        shutil.copy(d / name, tmp_path / name)
    shutil.copytree(d / "frames", tmp_path / "frames")
    return tmp_path


def _track(d, out, *extra):
    return ["track", str(d / "frames"), "--map", str(d / "site.yaml"), "--camera", str(d / "cam.yaml"),
            "--out", str(out), "--full-every", "1", "--quiet", *extra]


def _tree(d):
    return {str(f.relative_to(d)): f.read_bytes() for f in sorted(d.rglob("*")) if f.is_file()}


# ----------------------------------------------------------------------------- 33.1: bags never delete folders


@pytest.mark.parametrize("target", ["keep", ".", "frames"])
def test_a_bag_output_never_replaces_a_folder_that_is_not_a_bag(walk, tmp_path, capsys, monkeypatch, target):
    d = _copy(walk, tmp_path)
    (d / "keep").mkdir()
    (d / "keep" / "notes.txt").write_text("mine\n")
    before = _tree(d)
    monkeypatch.chdir(d)
    assert main(_track(d, target, "--out-format", "bag")) == 2
    assert "refusing to replace it" in capsys.readouterr().err
    assert _tree(d) == before  # not one file lost or changed


def test_an_earlier_bag_folder_is_replaced_whole_by_the_new_one(walk, tmp_path):
    from rosbags.highlevel import AnyReader

    d = _copy(walk, tmp_path)
    assert main(_track(d, d / "run", "--out-format", "bag", "--end", "0.05")) == 0
    assert main(_track(d, d / "run", "--out-format", "bag")) == 0
    assert sorted(f.suffix for f in (d / "run").iterdir()) == [".mcap", ".yaml"]
    with AnyReader([d / "run"]) as r:
        n = sum(1 for c, _, _ in r.messages() if c.topic == "/indoorpose/pose")
    assert n == 12  # the new run's, not the first's 2
    assert not [f for f in d.iterdir() if f.name.startswith(".run.")]  # the old bag and the work folder are gone


def test_an_aborted_bag_keeps_its_partial_under_a_free_name(tmp_path):
    from indoorpose._io.bags import BagWriter

    (tmp_path / "run.partial").mkdir()
    (tmp_path / "run.partial" / "notes.txt").write_text("mine\n")
    w = BagWriter(tmp_path / "run")
    w.add_topic("/x", "std_msgs/msg/String")
    w.write("/x", 1, w.types["std_msgs/msg/String"](data="a"))
    kept = w.abort()
    assert kept == tmp_path / "run.partial-2" and (kept / "metadata.yaml").is_file()
    assert (tmp_path / "run.partial" / "notes.txt").read_text() == "mine\n"


def test_a_bag_folder_that_stopped_being_a_bag_is_not_replaced(tmp_path):
    from indoorpose._io.bags import BagWriter

    with BagWriter(tmp_path / "run") as w:
        w.add_topic("/x", "std_msgs/msg/String")
    w = BagWriter(tmp_path / "run")
    (tmp_path / "run" / "notes.txt").write_text("added by the user meanwhile\n")
    with pytest.raises(FileFormatError, match="no longer a ROS 2 bag folder"):
        w.commit()
    assert (tmp_path / "run" / "notes.txt").exists()


def test_a_bag_stamp_outside_ros_time_is_named(tmp_path):
    from indoorpose._io.bags import BagWriter

    w = BagWriter(tmp_path / "x.mcap")
    with pytest.raises(FileFormatError, match="x.mcap: a stamp of 1.4e\\+18 s does not fit a ROS time"):
        w.stamp(1.4e18)
    w.discard()


# ----------------------------------------------------------------------------- 33.2: outputs over inputs


def test_an_output_inside_an_input_image_folder_is_refused_and_others_allowed(walk, tmp_path, capsys):
    d = _copy(walk, tmp_path)
    before = (d / "frames" / "00000.png").read_bytes()
    assert main(_track(d, d / "frames" / "00000.png", "--out-format", "tum")) == 2
    assert "is inside the input folder" in capsys.readouterr().err
    assert (d / "frames" / "00000.png").read_bytes() == before
    # a file the folder's listing does not read may go there
    assert main(_track(d, d / "frames" / "run.tum", "--end", "0.05")) == 0
    assert (d / "frames" / "run.tum").is_file()


def test_retrieval_index_refuses_to_write_into_its_image_folder(tmp_path, capsys):
    rng = np.random.default_rng(0)
    (tmp_path / "imgs").mkdir()
    for k in range(3):
        cv2.imwrite(str(tmp_path / "imgs" / f"00{k}.png"), rng.integers(0, 255, (96, 128), np.uint8))
    before = _tree(tmp_path)
    assert main(["retrieval", "index", str(tmp_path / "imgs"), "--out", str(tmp_path / "imgs" / "000.png"),
                 "--quiet"]) == 2
    assert "input folder" in capsys.readouterr().err
    assert _tree(tmp_path) == before


def test_output_clash_knows_files_folders_and_bag_folders(tmp_path):
    from indoorpose._io.inputs import note_folder, note_input, output_clash, reading

    (tmp_path / "photos").mkdir()
    (tmp_path / "bag").mkdir()
    with reading():
        note_folder(tmp_path / "photos", [".png", ".jpg"])
        note_input(tmp_path / "bag")
        note_input(tmp_path / "map.yaml")
        assert "input folder" in output_clash(tmp_path / "photos" / "a.PNG")
        assert output_clash(tmp_path / "photos" / "site.yaml") is None
        assert "inside" in output_clash(tmp_path / "bag" / "x.mcap")
        assert "also an input" in output_clash(tmp_path / "map.yaml")
        assert output_clash(tmp_path / "out.tum") is None
    assert output_clash(tmp_path / "map.yaml") is None  # outside a command nothing is noted


# ----------------------------------------------------------------------------- 33.3: nothing incomplete


def test_a_run_that_selects_no_frame_leaves_the_old_output(walk, tmp_path):
    d = _copy(walk, tmp_path)
    (d / "t.tum").write_text("# good\n")
    assert main(_track(d, d / "t.tum", "--start", "1000")) == 2
    assert (d / "t.tum").read_text() == "# good\n"


def test_foxglove_recording_and_bag_output_may_not_be_one_file(walk, tmp_path, capsys):
    pytest.importorskip("foxglove")
    d = _copy(walk, tmp_path)
    assert main(_track(d, d / "x.mcap", "--foxglove-mcap", str(d / "x.mcap"))) == 2
    assert "is also the --foxglove-mcap output" in capsys.readouterr().err
    assert not (d / "x.mcap").exists()


def test_output_names_never_collide():
    from hypothesis import given
    from hypothesis import strategies as st

    from indoorpose.fleet import output_names

    assert [p.name for p in output_names(["x/run", "y/run", "z/run_2"], "o", "tum")] == \
        ["run.tum", "run_2.tum", "run_2_2.tum"]

    @given(st.lists(st.sampled_from(["a", "a_2", "A", "b.bag", "b", "a_2_2", "x/a", "y/a_3"]), max_size=12))
    def unique(sources):
        names = [p.name.lower() for p in output_names(sources, "o", "jsonl")]
        assert len(set(names)) == len(names)

    unique()


def test_evaluate_lands_its_plots_and_report_together_or_not_at_all(tmp_path, monkeypatch):
    import indoorpose._io.output as output

    rows = "".join(f"{k * 0.1:.1f} {k * 0.1:.2f} {np.sin(k):.3f} 0 0 0 0 1\n" for k in range(50))
    (tmp_path / "t.tum").write_text(rows)
    (tmp_path / "r.json").write_text("{}")
    (tmp_path / "plots").mkdir()
    real = output.atomic_write_text

    def full_disk(path, text, inputs=()):
        if str(path).endswith("r.json"):
            raise OSError(28, "No space left on device")
        return real(path, text, inputs)

    monkeypatch.setattr("indoorpose._io.atomic_write_text", full_disk)
    assert main(["evaluate", str(tmp_path / "t.tum"), "--truth", str(tmp_path / "t.tum"), "--json",
                 str(tmp_path / "r.json"), "--plot-dir", str(tmp_path / "plots")]) == 2
    assert (tmp_path / "r.json").read_text() == "{}"
    assert sorted(os.listdir(tmp_path / "plots")) == []


# ----------------------------------------------------------------------------- 33.4: markers that disagree


def _moved(site, moves):
    from indoorpose.sitemap import Marker, SiteMap

    out = []
    for m in site:
        if m.id in moves:
            m = Marker.from_geometry(m.id, m.family, np.asarray(m.center) + moves[m.id], m.size, m.normal, m.up)
        out.append(m)
    return SiteMap(out)


def test_one_moved_marker_is_rejected_by_name_and_the_pose_stays_right(walk):
    from indoorpose.localization.localize import Localizer

    _, site, cam, frames = walk
    res = Localizer(_moved(site, {118: [3.0, 0, 0]}), cam).locate(frames[0].image)
    assert res.ok and np.linalg.norm(res.resection.camera_center - frames[0].camera_center) < 0.01
    assert any("markers disagree" in w and "118" in w for w in res.warnings)
    assert next(m for m in res.markers if m.id == 118).weight == 0.0


def test_markers_that_disagree_with_no_single_culprit_fail_by_name(walk):
    from indoorpose.localization.localize import Localizer, LocateConfig
    from indoorpose.solvers.resection import ResectionConfig

    _, site, cam, frames = walk
    moved = _moved(site, {118: [1.0, 0, 0], 116: [0, 0, -1.0], 120: [0, 0.8, 0.5]})
    res = Localizer(moved, cam).locate(frames[0].image)
    assert res.status == "failed" and res.reason.startswith("markers disagree (ids")
    unit = Localizer(_moved(site, {118: [3.0, 0, 0]}), cam,
                     LocateConfig(resection=ResectionConfig(weighting="unit"))).locate(frames[0].image)
    assert unit.status == "failed" and "unit weights reject none" in unit.reason
    as_printed = Localizer(_moved(site, {118: [3.0, 0, 0]}), cam,
                           LocateConfig(resection=ResectionConfig(weighting="unit"), max_sigma0_px=np.inf))
    assert as_printed.locate(frames[0].image).ok  # the check off: the baseline as printed, for comparisons


def test_max_sigma0_sets_the_check_and_inf_turns_it_off(walk, tmp_path, capsys):
    d, site, cam, frames = walk
    _moved(site, {118: [3.0, 0, 0]}).save(tmp_path / "moved.yaml")
    base = ["--map", str(tmp_path / "moved.yaml"), "--camera", str(d / "cam.yaml"), "--weighting", "unit"]
    assert main(["locate", str(d / "frames" / "00000.png"), *base, "--format", "json"]) == 1
    assert json.loads(capsys.readouterr().out)["reason"].startswith("markers disagree")
    assert main(["locate", str(d / "frames" / "00000.png"), *base, "--format", "json", "--max-sigma0", "inf"]) == 0
    assert json.loads(capsys.readouterr().out)["status"] == "ok"
    out = tmp_path / "t.tum"
    assert main(["track", str(d / "frames"), *base, "--max-sigma0", "inf", "--out", str(out), "--quiet"]) == 0
    assert len([r for r in out.read_text().splitlines() if not r.startswith("#")]) == 12
    assert main(["track", str(d / "frames"), *base, "--max-sigma0", "1e6", "--method", "srls", "--out", str(out),
                 "--quiet"]) == 2
    assert "--max-sigma0 checks a resection's sigma0" in capsys.readouterr().err


# ----------------------------------------------------------------------------- 33.5: camera files


@pytest.mark.parametrize("text, named", [
    ("fx: 1255\nfy: 1255\ncx: 640\ncy: 360\nwidth: 1280\nheight: 720\ndist: [1.0e6, 0, 0, 0, 0]\n", "bends the image"),
    ("fx: 1255\nfy: 1255\ncx: 640\ncy: 360\nwidth: 1280\nheight: 720\ndist: [-2.0, 0, 0, 0, 0]\n", "not monotonic"),
    ("fx: 1255\nfy: 1255\ncx: 640\ncy: 360\ndistortion: [0.1, 0, 0, 0, 0]\n", "unknown field(s) distortion"),
    ("fx: 1255\nfy: 1255\ncx: 640\ncy: 360\ndist: [0.1, 0, 0, 0, 0]\ndistortion_model: equidistant\n",
     "equidistant (fisheye) model has 4 coefficients"),
])
def test_camera_files_that_would_give_a_wrong_pose_are_refused_by_field(tmp_path, text, named):
    from indoorpose.camera import Camera

    (tmp_path / "c.yaml").write_text(text)
    with pytest.raises(FileFormatError, match="c.yaml") as err:
        Camera.load(tmp_path / "c.yaml")
    assert named in str(err.value)


def test_yaml_numbers_with_an_exponent_are_numbers(tmp_path):
    from indoorpose.camera import Camera

    (tmp_path / "c.yaml").write_text("fx: 1e3\nfy: 1E3\ncx: 3.2e2\ncy: 240\ndist: [-1e-1, 0, 0, 0, 0]\n")
    cam = Camera.load(tmp_path / "c.yaml")
    assert (cam.fx, cam.fy, cam.cx, cam.dist[0]) == (1000.0, 1000.0, 320.0, -0.1)


def test_real_lens_models_pass_the_distortion_check():
    from indoorpose.camera import Camera

    for dist in [(-0.4, 0.2, 0.001, -0.001, -0.05), (0.3, 0, 0, 0, 0), (-0.28, 0.07, 0, 0, 0, 0.1, 0.02, 0.01)]:
        Camera(1256, 1256, 640, 360, dist, 1280, 720).check_distortion()
    with pytest.raises(ValueError, match="bends the image corner"):
        Camera(1256, 1256, 640, 360, (1e6, 0, 0, 0, 0), 1280, 720).check_distortion()


# ----------------------------------------------------------------------------- 33.6: calibration diversity


def _board_views(n_distinct, copies):
    from indoorpose.calibration.calibrate import PatternView

    obj = np.array([[x * 0.025, y * 0.025, 0] for y in range(6) for x in range(9)], np.float32)
    K = np.array([[1256.0, 0, 640], [0, 1256.0, 360], [0, 0, 1]])
    rng = np.random.default_rng(7)
    views = []
    for k in range(n_distinct):
        rv = rng.uniform(-0.5, 0.5, 3)
        tv = np.array([-0.1, -0.07, 0.6 + 0.1 * k])
        img, _ = cv2.projectPoints(obj, rv, tv, K, np.zeros(5))
        for c in range(copies):
            views.append(PatternView(f"v{k}_{c}.png", img.reshape(-1, 2).astype(np.float32), obj))
    return views


def test_copies_of_one_photo_are_not_views_and_too_few_distinct_ones_are_refused():
    from indoorpose.calibration.calibrate import calibrate_views

    with pytest.raises(ValueError, match="1 distinct view"):
        calibrate_views(_board_views(1, 10), (1280, 720))
    res = calibrate_views(_board_views(8, 2), (1280, 720))
    dup = [v for v in res.views if "near-duplicate" in v.reason]
    assert len(dup) == 8 and not any(v.used for v in dup)
    assert abs(res.camera.fx - 1256) < 1.0


def test_calibrate_min_images_is_named_as_typed(tmp_path, capsys):
    assert main(["calibrate", str(tmp_path), "--grid", "9x6", "--square", "0.025", "--min-images", "1",
                 "--out", str(tmp_path / "c.yaml")]) == 2
    err = capsys.readouterr().err
    assert "--min-images" in err and "min_views" not in err


# ----------------------------------------------------------------------------- 33.7: EXIF orientation


@pytest.mark.parametrize("orientation", [3, 6])
def test_exif_orientation_is_not_applied_and_said(walk, tmp_path, orientation, capsys):
    from PIL import Image

    import indoorpose._io.images as images

    d, site, cam, frames = walk
    exif = Image.Exif()
    exif[0x0112] = orientation
    Image.open(d / "frames" / "00000.png").save(tmp_path / "x.jpg", quality=95, exif=exif.tobytes())
    images._ORIENTATIONS_SAID.discard(orientation)
    assert main(["locate", str(tmp_path / "x.jpg"), "--map", str(d / "site.yaml"), "--camera", str(d / "cam.yaml"),
                 "--format", "json"]) == 0
    got = capsys.readouterr()
    rec = json.loads(got.out.splitlines()[0])
    assert rec["status"] == "ok"
    assert np.linalg.norm(np.asarray(rec["camera_center"]) - frames[0].camera_center) < 0.02
    assert f"EXIF orientation {orientation}" in got.err and "not applied" in got.err


# ----------------------------------------------------------------------------- 33.8: degenerate inputs


def test_alignment_of_positions_that_do_not_move_is_refused():
    from indoorpose.evaluation.evaluate import umeyama

    P = np.tile([1.0, 2.0, 3.0], (10, 1))
    with pytest.raises(ValueError, match="do not move"):
        umeyama(P, P, with_scale=True)
    rng = np.random.default_rng(2)
    X = rng.normal(size=(10, 3))
    R, t, s = umeyama(X, 2 * X + 1, with_scale=True)
    assert np.allclose(R, np.eye(3)) and np.isclose(s, 2.0) and np.allclose(t, 1.0)


def test_a_zero_standard_deviation_in_a_stream_is_refused_with_its_line(tmp_path):
    from indoorpose.readers.streams import read_uwb_stream

    (tmp_path / "u.csv").write_text("t,anchor,range,sigma\n0,A,5,0.1\n0.1,A,5,0\n")
    with pytest.raises(FileFormatError, match="u.csv: line 3: field sigma: a standard deviation must be positive"):
        read_uwb_stream(tmp_path / "u.csv")


@pytest.mark.parametrize("field, value, named", [("cx", ".nan", "omni.cx"), ("cx", "-10000", "mirror centre"),
                                                 ("r_outer", "1e9", "beyond the image")])
def test_omni_camera_geometry_outside_the_image_is_refused(tmp_path, field, value, named):
    from indoorpose.imaging.omni import OmniCamera

    fields = {"cx": "320", "cy": "240", "r_inner": "60", "r_outer": "200"}
    fields[field] = value
    (tmp_path / "o.yaml").write_text("omni:\n" + "".join(f"  {k}: {v}\n" for k, v in fields.items()))
    with pytest.raises(FileFormatError, match="o.yaml") as err:
        OmniCamera.load(tmp_path / "o.yaml")
    assert named in str(err.value)


# ----------------------------------------------------------------------------- 33.9: stamps and frame order


def test_folder_stamps_nanoseconds_non_finite_names_and_natural_order(tmp_path):
    from indoorpose.readers.sources import open_source

    img = np.full((32, 32), 128, np.uint8)
    ns = tmp_path / "ns"
    ns.mkdir()
    for k in (2, 0, 1):
        cv2.imwrite(str(ns / f"{1403636579763555584 + k * 50_000_000}.png"), img)
    src = open_source(str(ns))
    assert np.allclose(src.stamps, 1403636579.763555584 + np.arange(3) * 0.05, atol=1e-6)
    nat = tmp_path / "nat"
    nat.mkdir()
    for k in range(1, 13):
        cv2.imwrite(str(nat / f"f{k}.png"), img)
    assert [os.path.basename(p) for p in open_source(str(nat)).paths] == [f"f{k}.png" for k in range(1, 13)]
    bad = tmp_path / "bad"
    bad.mkdir()
    for name in ("0.5", "nan", "0.25"):
        cv2.imwrite(str(bad / f"{name}.png"), img)
    src = open_source(str(bad))
    frames = list(src)
    assert [f.stamp_s for f in frames[:2]] == [0.25, 0.5]
    assert frames[2].image is None and "not a finite time stamp" in frames[2].error
    assert any("not finite numbers" in w for w in src.warnings)


# ----------------------------------------------------------------------------- 33.10: schedulers


@pytest.mark.parametrize("address, named", [("ucx://127.0.0.1:1", "ucx:// scheme"),
                                            ("inproc://x", "inproc:// scheme"), ("tcp://host", "HOST:PORT")])
def test_unusable_scheduler_addresses_are_refused_before_connecting(address, named):
    from indoorpose.execution import ExecutionConfig

    with pytest.raises(ValueError, match=named):
        ExecutionConfig(address)


def test_more_workers_than_the_machine_allows_are_refused():
    from indoorpose.execution import ExecutionConfig, max_local_workers

    with pytest.raises(ValueError, match="at most"):
        ExecutionConfig("local", max_local_workers() + 1)


@pytest.mark.parametrize("greeting, named", [(b"\xff" * 64, "not a Dask scheduler"), (None, "said nothing")])
def test_a_server_that_is_not_a_dask_scheduler_is_named_quickly(greeting, named):
    from indoorpose.execution import probe_scheduler

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(2)

    def serve():
        c, _ = srv.accept()
        if greeting:
            c.sendall(greeting)
        time.sleep(2)
        c.close()

    threading.Thread(target=serve, daemon=True).start()
    t0 = time.monotonic()
    with pytest.raises(ValueError, match=named):
        probe_scheduler(f"tcp://127.0.0.1:{srv.getsockname()[1]}", timeout_s=1.0)
    assert time.monotonic() - t0 < 5
    srv.close()


def test_shipping_a_folder_sends_its_images_only(tmp_path):
    from indoorpose._io.shipped import ship_tree

    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((20, 20), np.uint8))
    (tmp_path / "big.bin").write_bytes(b"\0" * 100_000)
    assert list(ship_tree(tmp_path).files) == ["a.png"]


# ----------------------------------------------------------------------------- 33.11: devices and fifos


@pytest.mark.parametrize("which", ["/dev/zero", "fifo"])
def test_devices_and_fifos_are_refused_as_inputs_without_reading(tmp_path, which):
    from indoorpose.sitemap import SiteMap

    path = which
    if which == "fifo":
        path = tmp_path / "m.yaml"
        os.mkfifo(path)
    t0 = time.monotonic()
    with pytest.raises(FileFormatError, match="not a regular file"):
        SiteMap.load(path)
    assert time.monotonic() - t0 < 2


def test_an_input_read_is_bounded_by_the_bytes_read(tmp_path):
    from indoorpose._io.inputs import read_input_bytes

    (tmp_path / "f").write_bytes(b"x" * 2000)
    with pytest.raises(FileFormatError, match="more than"):
        read_input_bytes(tmp_path / "f", 1000)
    assert read_input_bytes(tmp_path / "f", 2000) == b"x" * 2000


# ----------------------------------------------------------------------------- 33.12: bounded waits and figures


def test_a_paced_replay_does_not_sleep_through_a_jump_in_the_stamps():
    from indoorpose.readers.frame_readers import LatestFrame
    from indoorpose.readers.sources import Frame, FrameSource

    class Jumpy(FrameSource):
        live = False
        description = "jumpy"

        def __len__(self):
            return 6

        def frames(self, decode_from=0, stop=None):
            for i, t in enumerate([0.0, 0.03, 0.06, 1e6, 1e6 + 0.03, 1e6 + 0.06]):
                yield Frame(i, t, np.zeros((20, 20), np.uint8), str(i), "")

        def __iter__(self):
            return self.frames()

    t0 = time.monotonic()
    got = list(LatestFrame(Jumpy(), pace=True))
    assert time.monotonic() - t0 < 3 and got[-1].index == 5


def test_the_residual_figure_of_ninety_thousand_points_is_drawn_in_seconds(tmp_path):
    from indoorpose.evaluation.plots import plot_residuals

    rng = np.random.default_rng(1)
    n = 90_000
    t0 = time.monotonic()
    fig = plot_residuals(tmp_path / "r.png", {"tukey": {"residuals_px": rng.normal(0, 0.3, (n, 2)),
                                                        "weights": np.ones(n), "sigma0_px": 0.3}})
    assert time.monotonic() - t0 < 30 and (tmp_path / "r.png").stat().st_size > 0
    assert "too many to name" in fig.axes[0].get_xlabel()


# ----------------------------------------------------------------------------- 33.13: documented values, messages


def test_documented_values_are_accepted():
    from indoorpose.cli.main import build_parser

    p = build_parser()
    assert p.parse_args(["fuse", "--gate", "1", "--out", "x.tum"]).gate == 1.0
    assert p.parse_args(["survey", "p", "--camera", "c", "--control", "k", "--out", "s.yaml",
                         "--control-sigma", "0"]).control_sigma == 0.0


@pytest.mark.parametrize("change, named", [(("id", 99999), "id 99999 is not in apriltag_36h11"),
                                           (("size", 1e-12), "size must be a number of metres from 0.001")])
def test_site_map_ids_outside_the_family_and_unit_slips_are_refused(tmp_path, change, named):
    import yaml

    from indoorpose.sitemap import SiteMap

    (tmp_path / "m.yaml").write_text(yaml.safe_dump({"markers": [
        {"id": 3, "family": "apriltag_36h11", "center": [0, 0, 1], "size": 0.1, "normal": [0, 1, 0], "up": [0, 0, 1],
         change[0]: change[1]}]}))
    with pytest.raises(FileFormatError, match="m.yaml") as err:
        SiteMap.load(tmp_path / "m.yaml")
    assert named in str(err.value)


def _bag(path, rows):
    from indoorpose._io.bags import BagWriter

    with BagWriter(path) as w:
        w.add_topic("/tf", "tf2_msgs/msg/TFMessage")
        for k in range(3):
            ts = [w.types["geometry_msgs/msg/TransformStamped"](header=w.header(k, a), child_frame_id=b,
                                                                 transform=w.transform([k, 0, 0], q))
                  for a, b, q in rows]
            w.write("/tf", k * 10**9, w.types["tf2_msgs/msg/TFMessage"](transforms=ts))


@pytest.mark.parametrize("rows, named", [
    ([("map", "a", [0, 0, 0, 1]), ("a", "b", [0, 0, 0, 1]), ("b", "map", [0, 0, 0, 1])], "form a cycle"),
    ([("map", "b", [0, 0, 0, 0])], "has norm 0"),
])
def test_tf_cycles_and_zero_quaternions_in_a_bag_are_named(tmp_path, rows, named):
    from indoorpose.trajectories.bags import read_bag_poses

    _bag(tmp_path / "tf.mcap", rows)
    with pytest.raises(FileFormatError, match="tf.mcap") as err:
        read_bag_poses(tmp_path / "tf.mcap", "/tf:map.b")
    assert named in str(err.value)


def _cli(command, cwd):
    return subprocess.run(command, shell=True, cwd=cwd, capture_output=True, text=True, timeout=300,
                          executable="/bin/bash")


def test_a_closed_pipe_stops_quietly_and_a_closed_stdout_is_an_error(walk, tmp_path, monkeypatch):
    d = _copy(walk, tmp_path)
    py = f"'{sys.executable}' -m indoorpose.cli.main"
    many = " ".join(["frames"] * 8)  # about 100 kB of JSON: more than the pipe holds once `head` has gone
    pipe = _cli(f"set -o pipefail; {py} detect {many} --format json --scheduler serial | head -c 1", d)
    assert pipe.returncode == 141 and "Broken pipe" not in pipe.stderr and "Traceback" not in pipe.stderr
    closed = _cli(f"{py} detect frames/00000.png >&-", d)
    assert closed.returncode == 2 and "standard output is closed" in closed.stderr


def test_a_broken_pipe_in_any_command_is_exit_141(monkeypatch, capsys):
    import indoorpose.cli.detect_parser as detect
    import indoorpose.cli.main as cli

    def run(args):
        raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr(detect, "run", run)  # the parser is built per call and takes the module's run
    monkeypatch.setattr(cli, "_broken_pipe", lambda: 141)  # the real one points stdout at /dev/null
    assert cli.main(["detect", "x.png"]) == 141
    assert capsys.readouterr().err == ""


def test_outputs_of_other_writers_land_with_the_group(tmp_path):
    from indoorpose._io.output import atomic_write_text, land, output_group

    moved, undone = [], []
    with output_group():
        atomic_write_text(tmp_path / "a.txt", "a")
        land(lambda: moved.append(1), lambda: undone.append(1))
        assert not moved and not (tmp_path / "a.txt").exists()  # nothing lands before the group ends
    assert moved == [1] and (tmp_path / "a.txt").read_text() == "a"
    with pytest.raises(RuntimeError):
        with output_group():
            atomic_write_text(tmp_path / "b.txt", "b")
            land(lambda: moved.append(2), lambda: undone.append(2))
            raise RuntimeError("the run failed")
    assert moved == [1] and undone == [2] and not (tmp_path / "b.txt").exists()


@pytest.mark.parametrize("window", [[], ["--window", "0.1", "--workers", "1"]])
def test_a_bag_output_over_the_input_bag_is_refused(tmp_path, capsys, window):
    assert main(["simulate", "walk", "--out", str(tmp_path / "w"), "--frames", "6", "--bag", "--quiet"]) == 0
    bag = tmp_path / "w" / "bag"
    before = _tree(bag)
    assert main(["track", str(bag), "--topic", "/camera/image_raw", "--map", str(tmp_path / "w" / "site.yaml"),
                 "--out", str(bag), "--out-format", "bag", "--quiet", *window]) == 2
    assert "is also an input of this command" in capsys.readouterr().err
    assert _tree(bag) == before


def test_a_ros2_bag_this_program_did_not_write_is_not_replaced(tmp_path):
    import yaml

    from indoorpose._io.bags import MARK_KEY, BagWriter, is_bag_folder

    with BagWriter(tmp_path / "rec") as w:
        w.add_topic("/x", "std_msgs/msg/String")
    assert is_bag_folder(tmp_path / "rec")  # ours: an earlier run may be replaced
    meta_path = tmp_path / "rec" / "metadata.yaml"
    meta = yaml.safe_load(meta_path.read_text())
    del meta["rosbag2_bagfile_information"]["custom_data"][MARK_KEY]  # as `ros2 bag record` writes it
    meta_path.write_text(yaml.safe_dump(meta))
    before = _tree(tmp_path / "rec")
    with pytest.raises(FileFormatError, match="a ROS 2 bag that indoorpose did not write"):
        BagWriter(tmp_path / "rec")
    assert _tree(tmp_path / "rec") == before


def test_an_earlier_bag_folder_is_put_back_when_the_new_one_cannot_take_its_place(tmp_path, monkeypatch):
    """Without renameat2's exchange the old folder is moved aside first; if the new one then cannot be moved in, the
    old one is back where it was, whole, and the work folder (with the new bag) is gone."""
    import indoorpose._io.bags as bags
    from indoorpose._io.bags import BagWriter

    with BagWriter(tmp_path / "rec") as w:
        w.add_topic("/x", "std_msgs/msg/String")
    before = _tree(tmp_path / "rec")
    monkeypatch.setattr(bags, "_exchange", lambda a, b: False)
    real_rename = os.rename

    def rename(src, dst):
        if str(dst) == str(tmp_path / "rec") and "previous" not in str(src):
            raise OSError(28, "No space left on device")
        return real_rename(src, dst)

    monkeypatch.setattr(os, "rename", rename)
    w = BagWriter(tmp_path / "rec")
    w.add_topic("/y", "std_msgs/msg/String")
    with pytest.raises(OSError, match="No space"):
        w.commit()
    assert _tree(tmp_path / "rec") == before
    assert [p.name for p in tmp_path.iterdir()] == ["rec"]  # no work folder left
