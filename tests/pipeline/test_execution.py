"""indoorpose.execution: the same results in this process, on a LocalCluster of 1 or 2 workers, streamed or not, and
through a scheduler address; failures by name; a worker killed mid-run costs only its tasks."""

import importlib.util
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("distributed")
import cloudpickle  # noqa: E402

from indoorpose.execution import ExecutionConfig, Executor, TaskFailure  # noqa: E402

# the workers are other processes: send this module's task functions by value
cloudpickle.register_pickle_by_value(sys.modules[__name__])


def draw(seed: int, n: int) -> float:
    """A seeded task; seed 3 is a bad input."""
    if seed == 3:
        raise ValueError("bad input 3")
    return float(np.random.default_rng(seed).normal(size=n).sum())


def slow(seed: int) -> tuple[int, float, int]:
    time.sleep(0.4)
    return seed, float(np.random.default_rng(seed).random()), os.getpid()


TASKS = [(s, 1000) for s in range(10)]


def _values(results):
    return [None if isinstance(r, TaskFailure) else r for r in results]


def test_results_are_the_same_everywhere_and_a_failure_is_named():
    serial = Executor(ExecutionConfig("serial")).map(draw, TASKS)
    with Executor(ExecutionConfig("local", 2)) as ex:
        two = ex.map(draw, TASKS, [f"seed {s}" for s, _ in TASKS])
        streamed = list(ex.imap(draw, iter(TASKS), window=1, total=len(TASKS)))
        summary = ex.summary
    with Executor(ExecutionConfig("local", 1)) as ex:
        one = ex.map(draw, TASKS)
        assert ex._cluster is None  # one worker: this process, no cluster
    assert _values(serial) == _values(two) == _values(streamed) == _values(one)
    assert all(isinstance(r[3], TaskFailure) for r in (serial, two, streamed, one))
    assert str(two[3]) == "seed 3: ValueError: bad input 3" and "bad input 3" in two[3].detail
    assert summary.tasks == 20 and summary.failures == 2 and summary.workers == 2
    assert "LocalCluster of 2 workers" in summary.line()
    if importlib.util.find_spec("bokeh"):  # the dashboard extra
        assert summary.dashboard.startswith("http://") and summary.dashboard.endswith("/status")


def _dask_log_level() -> int:
    import logging

    return logging.getLogger("distributed").level


def test_a_local_cluster_closes_quietly():
    """Its scheduler may go before a worker's last heartbeat, which Dask logs as an error with a traceback: by the
    time the cluster closes, its workers log only critical messages (before that, errors and more, as ever)."""
    import logging

    ex = Executor(ExecutionConfig("local", 2))
    assert len(ex.map(draw, TASKS[:4])) == 4
    assert max(ex.client().run(_dask_log_level).values()) < logging.CRITICAL
    seen: dict = {}
    client = ex._client
    close = client.close

    def close_after_looking(*args, **kwargs):
        if not seen:  # (once: Dask closes again when the client is collected)
            seen.update(client.run(_dask_log_level))
        return close(*args, **kwargs)

    client.close = close_after_looking
    ex.close()
    assert len(seen) == 2 and set(seen.values()) == {logging.CRITICAL}
    assert ex._cluster is None and ex._client is None


def test_a_scheduler_address_runs_the_tasks_there():
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        config = ExecutionConfig(cluster.scheduler_address)
        assert config.remote
        lines = []
        with Executor(config, on_start=lines.append) as ex:
            out = ex.map(draw, TASKS)
        assert _values(out) == _values(Executor(ExecutionConfig("serial")).map(draw, TASKS))
        assert lines and cluster.scheduler_address in lines[0] and "2 workers" in lines[0]
    with pytest.raises(ValueError, match="--workers sets the local cluster's size"):
        ExecutionConfig("tcp://127.0.0.1:1", workers=2)


@pytest.mark.slow
def test_a_worker_killed_mid_run_costs_only_its_tasks():
    """A LocalCluster worker process is terminated while tasks run: Dask runs its tasks again elsewhere, and the
    results are complete and identical to the serial run."""
    import psutil

    tasks = [(s,) for s in range(16)]
    expect = [r[:2] for r in Executor(ExecutionConfig("serial")).map(slow, tasks)]
    with Executor(ExecutionConfig("local", 2)) as ex:
        out, killed = [], None
        for r in ex.imap(slow, tasks, window=None):
            out.append(r)
            if killed is None:  # after the first result: kill the other worker's process
                pids = [p for p in ex._client.run(os.getpid).values() if p != r[2]]
                killed = pids[0]
                psutil.Process(killed).terminate()
        assert ex.summary.failures == 0
    assert [r[:2] for r in out] == expect  # complete, in order, identical
    assert not psutil.pid_exists(killed) or psutil.Process(killed).status() == psutil.STATUS_ZOMBIE


def test_the_environment_sets_the_defaults(monkeypatch):
    monkeypatch.setenv("INDOORPOSE_SCHEDULER", "serial")
    monkeypatch.setenv("INDOORPOSE_WORKERS", "3")
    c = ExecutionConfig.from_env()
    assert c.scheduler == "serial" and c.workers is None  # the variable sizes local clusters only
    assert ExecutionConfig.from_env("local").workers == 3
    assert ExecutionConfig.from_env("local", 2).workers == 2  # the options win
    monkeypatch.setenv("INDOORPOSE_WORKERS", "many")
    with pytest.raises(ValueError, match="INDOORPOSE_WORKERS='many' is not a whole number"):
        ExecutionConfig.from_env()
    monkeypatch.delenv("INDOORPOSE_WORKERS")
    monkeypatch.setenv("INDOORPOSE_SCHEDULER", "tcp://10.0.0.1:8786")
    assert ExecutionConfig.from_env().remote


@pytest.mark.slow
def test_the_command_line_takes_scheduler_and_workers(capsys):
    from indoorpose.cli.main import main

    assert main(["experiment", "coded-weights", "--quick", "--workers", "2"]) == 2
    assert "coded-weights runs in this process (it has no repeated runs" in capsys.readouterr().err
    assert main(["experiment", "corner-room", "--quick", "--scheduler", "serial", "--workers", "2"]) == 2
    assert "serial runs in this process" in capsys.readouterr().err
    assert main(["experiment", "corner-room-ranging", "--quick", "--jobs", "2"]) == 0
    captured = capsys.readouterr()
    assert "--jobs is deprecated here; use --workers" in captured.err


@pytest.mark.slow
def test_locate_and_detect_over_a_folder_are_the_same_on_two_workers(walk40, capsys):
    """Chunks of 16 images as tasks: the same records, in input order, as in this process; a corrupt image in the
    middle is a failed record naming it, the others are located."""
    import json

    from indoorpose.cli.main import main

    frames = sorted((walk40 / "broken_frames").iterdir())
    capsys.readouterr()
    base = ["--map", str(walk40 / "site.yaml"), "--camera", str(walk40 / "camera.yaml")]
    runs = {}
    for cmd, extra in (("locate", base), ("detect", [])):
        for how in (["--scheduler", "serial"], ["--workers", "2"]):
            code = main([cmd, str(walk40 / "broken_frames"), *extra, "--format", "json", *how])
            captured = capsys.readouterr()
            assert code == 1  # the corrupt image
            runs[cmd, how[0]] = [json.loads(line) for line in captured.out.splitlines()]
            if how[0] == "--workers":
                assert f"{cmd}: running on a LocalCluster of 2 workers" in captured.err
                assert f"{cmd}: 3 tasks, 0 with an error" in captured.err
        serial, two = runs[cmd, "--scheduler"], runs[cmd, "--workers"]
        assert serial == two and len(two) == 40
        assert [r["image"] for r in two] == [str(f) for f in frames]
        assert two[13]["status"] == "failed" and sum(r["status"] == "ok" for r in two) == 39


@pytest.mark.slow
def test_retrieval_index_is_the_same_on_two_workers(tmp_path, capsys):
    """The rough-set objects of 40 images, computed in chunks on two workers: the same database."""
    import cv2

    from indoorpose.cli.main import main

    rng = np.random.default_rng(5)
    d = tmp_path / "imgs"
    d.mkdir()
    for k in range(40):
        img = cv2.GaussianBlur(rng.integers(0, 256, (96, 128)).astype(np.uint8), (9, 9), 3)
        cv2.imwrite(str(d / f"{k:02d}.png"), img)
    for how, db in ((["--scheduler", "serial"], "a.npz"), (["--workers", "2"], "b.npz")):
        assert main(["retrieval", "index", str(d), "--out", str(tmp_path / db), *how]) == 0
    assert "running on a LocalCluster of 2 workers" in capsys.readouterr().err
    a, b = (np.load(tmp_path / n, allow_pickle=False) for n in ("a.npz", "b.npz"))
    assert sorted(a.files) == sorted(b.files)
    for k in a.files:
        np.testing.assert_array_equal(a[k], b[k])


@pytest.fixture(scope="module")
def walk40(tmp_path_factory):
    """40 rendered frames at 30 fps (a folder, a bag, a video) and a copy of the folder with frame 13 corrupt."""
    import shutil

    from indoorpose.cli.main import main

    w = tmp_path_factory.mktemp("walk40") / "w"
    assert main(["simulate", "walk", "--out", str(w), "--frames", "40", "--bag", "--video", "--quiet"]) == 0
    shutil.copytree(w / "frames", w / "broken_frames")
    bad = sorted((w / "broken_frames").iterdir())[13]
    bad.write_bytes(b"not an image")
    return w


def _common(w):
    return ["--map", str(w / "site.yaml"), "--camera", str(w / "camera.yaml"), "--topic", "/camera/image_raw",
            "--quiet"]


@pytest.mark.slow
def test_track_many_sources_one_trajectory_each_as_one_source_runs(walk40, tmp_path, capsys):
    """``track A B C --out-dir``: each trajectory is the file ``track A --out`` writes; a corrupt bag fails alone,
    named, and the others finish."""
    from indoorpose.cli.main import main

    w = walk40
    (tmp_path / "broken.mcap").write_bytes(b"not a bag at all")
    common = _common(w)
    sources = [str(w / "frames"), str(w / "bag"), str(tmp_path / "broken.mcap"), str(w / "walk.mp4")]
    code = main(["track", *sources, *common, "--out-dir", str(tmp_path / "out"), "--scheduler", "local",
                 "--workers", "2"])
    err = capsys.readouterr().err
    assert code == 1  # the broken bag
    assert f"track: {tmp_path / 'broken.mcap'}: failed:" in err and "4 tasks, 1 with an error" in err
    for src, name in ((w / "frames", "frames.tum"), (w / "bag", "bag.tum"), (w / "walk.mp4", "walk.tum")):
        assert main(["track", str(src), *common, "--out", str(tmp_path / f"one_{name}")]) == 0
        assert (tmp_path / "out" / name).read_text() == (tmp_path / f"one_{name}").read_text()
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["bag.tum", "frames.tum", "walk.tum"]
    # the sources in windows: the same files, the broken bag still alone and named
    assert main(["track", *sources, *common, "--out-dir", str(tmp_path / "win"), "--window", "0.5",
                 "--full-every", "15", "--workers", "2"]) == 1
    err = capsys.readouterr().err
    assert f"track: {tmp_path / 'broken.mcap'}: failed:" in err and "1 with an error" in err.splitlines()[-1]
    for name in ("frames.tum", "bag.tum", "walk.tum"):
        assert (tmp_path / "win" / name).read_text() == (tmp_path / f"one_{name}").read_text()
    assert main(["track", *sources[:2], *common]) == 2
    assert "give --out-dir DIR" in capsys.readouterr().err
    assert main(["track", sources[0], *common, "--workers", "2"]) == 2
    assert "give --window S, or several sources with --out-dir" in capsys.readouterr().err
    assert main(["track", sources[0], *common, "--window", "1", "--realtime", "--out", str(tmp_path / "r.tum")]) == 2
    assert "--realtime follows one source frame by frame" in capsys.readouterr().err


@pytest.mark.parametrize("source, fmt, select", [
    ("broken_frames", "jsonl", []),  # a corrupt frame inside a window
    ("bag", "csv", ["--every", "2", "--start", "0.1"]),  # a selection: keyframes are every 2 x 4 frames
    ("walk.mp4", "tum", ["--end", "1.0"]),
])
@pytest.mark.slow
def test_a_recording_in_windows_is_the_serial_trajectory_byte_for_byte(walk40, tmp_path, capsys, source, fmt,
                                                                        select):
    """``--window``: windows tracked on 2 workers and stitched give the file of the serial run exactly (the same
    poses to the last digit, the same detection decisions, the same failed frame)."""
    from indoorpose.cli.main import main

    w = walk40
    args = ["track", str(w / source), *_common(w), "--full-every", "4", *select]
    assert main([*args, "--out", str(tmp_path / f"serial.{fmt}")]) == 0
    assert main([*args, "--out", str(tmp_path / f"windows.{fmt}"), "--window", "0.25", "--workers", "2"]) == 0
    err = capsys.readouterr().err
    n_windows = int(err.split(" windows;")[0].rsplit(" in ", 1)[1])
    assert n_windows >= 3
    serial, windows = ((tmp_path / f"{n}.{fmt}").read_text() for n in ("serial", "windows"))
    assert windows == serial and len(serial.splitlines()) > 10
    if source == "broken_frames":
        assert '"status": "failed"' in serial and '"detection": "tracked"' in serial


@pytest.mark.slow
def test_ship_inputs_lets_workers_that_cannot_see_the_files_do_the_work(walk40, tmp_path, capsys, monkeypatch):
    """Workers whose working folder is elsewhere cannot open the relative paths they are given; with
    ``--ship-inputs`` the bytes travel with the tasks and the results are the same as here, naming our paths."""
    import json

    from distributed import Client, LocalCluster

    from indoorpose.cli.main import main

    monkeypatch.chdir(walk40)
    common = ["--map", "site.yaml", "--camera", "camera.yaml", "--topic", "/camera/image_raw", "--quiet"]
    assert main(["track", "broken_frames", *common, "--full-every", "4", "--out", str(tmp_path / "serial.jsonl")]) == 0
    assert main(["locate", "frames", "--map", "site.yaml", "--camera", "camera.yaml", "--format", "json"]) == 0
    ours = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        with Client(cluster) as client:
            client.run(os.chdir, str(tmp_path))  # the workers' files are not ours
        at = ["--scheduler", cluster.scheduler_address]
        assert main(["track", "broken_frames", "bag", *common, "--full-every", "4", "--out-dir",
                     str(tmp_path / "unshipped"), "--out-format", "jsonl", *at]) == 1
        err = capsys.readouterr().err
        assert "track: broken_frames: failed:" in err and "no such file or folder" in err
        assert main(["track", "broken_frames", "bag", *common, "--full-every", "4", "--out-dir",
                     str(tmp_path / "shipped"), "--out-format", "jsonl", "--window", "0.25", "--ship-inputs", *at]) == 0
        capsys.readouterr()
        assert main(["locate", "frames", "--map", "site.yaml", "--camera", "camera.yaml", "--format", "json",
                     "--ship-inputs", *at]) == 0
        theirs = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
        assert main(["detect", "broken_frames", "--format", "json", "--ship-inputs", *at]) == 1  # the corrupt frame
        detected = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert (tmp_path / "shipped" / "broken_frames.jsonl").read_text() == (tmp_path / "serial.jsonl").read_text()
    assert '"image": "broken_frames/' in (tmp_path / "serial.jsonl").read_text()  # our paths, not the workers' copies
    assert theirs == ours and len(ours) == 40 and ours[0]["image"].startswith("frames/")
    assert main(["detect", "broken_frames", "--format", "json", "--scheduler", "serial"]) == 1
    assert [json.loads(line) for line in capsys.readouterr().out.splitlines()] == detected
    assert detected[13]["status"] == "failed" and detected[13]["image"].startswith("broken_frames/")
    assert main(["track", "bag", *common, "--window", "1", "--ship-inputs", "--out", str(tmp_path / "x.tum")]) == 2
    assert "--ship-inputs sends the inputs to the workers of a scheduler at an address" in capsys.readouterr().err


@pytest.mark.slow
def test_ctrl_c_stops_the_run_and_leaves_no_partial_file(walk40, tmp_path):
    """Ctrl-C while sources are tracked on a LocalCluster: exit 130, the cluster closed; the trajectories finished
    before it are whole and right, the one being written and those not started are not there, nothing partial."""
    out = tmp_path / "out"
    common = [*_common(walk40), "--full-every", "4"]
    cmd = [sys.executable, "-m", "indoorpose", "track", *[str(walk40 / "frames")] * 8, *common, "--out-dir",
           str(out), "--workers", "2", "--window", "0.25"]
    # a shell that starts jobs in the background (nohup ... &) makes them ignore SIGINT, and Python then installs no
    # KeyboardInterrupt handler: the run gets Ctrl-C's default, as at a terminal
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    while not (out.is_dir() and any(out.glob("*.tum"))):
        assert proc.poll() is None and time.monotonic() < deadline, "the run ended before a trajectory was written"
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    err = proc.communicate(timeout=120)[1]
    assert proc.returncode == 130 and "interrupted" in err, err
    written = sorted(p.name for p in out.iterdir())
    assert 1 <= len(written) < 8 and all(n.startswith("frames") and n.endswith(".tum") for n in written), written
    from indoorpose.cli.main import main

    assert main(["track", str(walk40 / "frames"), *common, "--out", str(tmp_path / "serial.tum")]) == 0
    for n in written:
        assert (out / n).read_text() == (tmp_path / "serial.tum").read_text()


@pytest.mark.slow
def test_experiments_whose_runs_are_tasks_give_the_same_figures_on_two_workers(monkeypatch):
    """Every experiment with repeated runs sends them to workers (coded-weights has one image and nothing to
    repeat); a sample of them, on one LocalCluster of two workers, gives the same result as in this process, each
    of its runs drawing from its own seeded stream. calibration-convergence is among them: its standard
    deviations came out of OpenBLAS's threads differently in the last digits until the calibration ran on one.

    The kernels are the compiled ones throughout: a process that has not chosen runs the NumPy ones until Numba is
    loaded, which one of these experiments does, and the two agree to rounding only."""
    import json

    from indoorpose.kernels import KERNELS_ENV

    monkeypatch.setenv(KERNELS_ENV, "compiled")  # (a process that chose already keeps its choice: one for both)

    from indoorpose.execution import Executor
    from indoorpose.experiments import EXPERIMENTS, get_experiment
    from indoorpose.experiments.calibration_experiment import run_calibration_convergence
    from indoorpose.experiments.coded_studies import run_coded_blunders
    from indoorpose.experiments.illumination_experiment import run_illumination
    from indoorpose.experiments.ranging_experiments import run_corner_room_ranging
    from indoorpose.experiments.resection_outliers import run_resection_outliers

    assert {name for name in EXPERIMENTS if not get_experiment(name).parallel} == {"coded-weights"}
    runs = {"coded-blunders": lambda ex: run_coded_blunders(seed=1, trials=3, execution=ex),
            "resection-outliers": lambda ex: run_resection_outliers(seed=2, trials=30, execution=ex),
            "corner-room-ranging": lambda ex: run_corner_room_ranging(seed=2, repeats=3, execution=ex),
            "omniview-illumination": lambda ex: run_illumination(seed=2, frames=45, execution=ex),
            "calibration-convergence": lambda ex: run_calibration_convergence(seed=2, quick=True, execution=ex)}
    one = {name: run(ExecutionConfig("serial")) for name, run in runs.items()}
    with Executor(ExecutionConfig("local", 2)) as ex:
        two = {name: run(ex) for name, run in runs.items()}
        assert ex.summary.tasks >= 8 + 3 + 3 + 60 and not ex.summary.failed
    for name in runs:
        assert json.dumps(two[name].rows, sort_keys=True) == json.dumps(one[name].rows, sort_keys=True), name
        assert json.dumps(two[name].summary, sort_keys=True) == json.dumps(one[name].summary, sort_keys=True), name
        assert two[name].text == one[name].text, name


@pytest.mark.slow
def test_rig_frames_run_as_tasks_give_the_same_records_and_csv_is_csv(tmp_path, capsys):
    """``locate --rig`` on the execution layer: frames in chunks on two workers (the bytes shipped) give the same
    records as in this process, in order; a corrupt image is named in its frame's ``unreadable``. ``--format csv``
    prints CSV (it once printed the table)."""
    import json

    from indoorpose.cli.locate_parser import CSV_COLUMNS
    from indoorpose.cli.main import main
    from indoorpose.localization.rig import CameraRig, RigLocateConfig
    from indoorpose.pipeline.batch import locate_rig_frames
    from indoorpose.sitemap import SiteMap

    assert main(["simulate", "rig", "--out", str(tmp_path / "rig")]) == 0
    rig = CameraRig.load(tmp_path / "rig" / "rig.yaml")
    site = SiteMap.load(tmp_path / "rig" / "site.yaml")
    folders = [tmp_path / "rig" / c.name for c in rig]
    frames = [list(map(str, f)) for f in zip(*[sorted(d.iterdir()) for d in folders])]
    (folders[1] / "frame_001.png").write_bytes(b"not a png")
    here = [r.to_dict() for r in locate_rig_frames(site, rig, RigLocateConfig(), frames)]
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        with Client(cluster) as client:
            client.run(os.chdir, "/")  # the paths are relative to us only: the workers must get the bytes
        cwd = os.getcwd()
        os.chdir(tmp_path)
        try:
            rel = [[os.path.relpath(p, tmp_path) for p in f] for f in frames]
            with Executor(ExecutionConfig(cluster.scheduler_address, ship_inputs=True)) as ex:
                there = [r.to_dict() for r in locate_rig_frames(site, rig, RigLocateConfig(), rel, ex, chunk=1)]
                assert ex.summary.distributed
        finally:
            os.chdir(cwd)
    for r in there:  # the same but for the paths' spelling
        r["unreadable"] = [u.replace("rig/", str(tmp_path / "rig") + "/", 1) for u in r["unreadable"]]
    assert there == here and len(here) == 3 and all(r["status"] == "ok" for r in here)
    assert "frame_001.png" in here[1]["unreadable"][0] and here[1]["n_markers"][1] == 0
    capsys.readouterr()
    assert main(["locate", *map(str, folders), "--rig", str(tmp_path / "rig" / "rig.yaml"), "--map",
                 str(tmp_path / "rig" / "site.yaml"), "--format", "csv", "--quiet"]) == 0
    rows = capsys.readouterr().out.strip().splitlines()
    assert rows[0].split(",") == CSV_COLUMNS and len(rows) == 4
    assert "frame_001.png" in rows[2].split(",")[-1] and "frame_001.png" not in rows[1].split(",")[-1]
    cells = rows[1].split(",")
    np.testing.assert_allclose([float(v) for v in cells[4:7]], here[0]["camera_center"], atol=1e-6)
    assert json.dumps(here[0])  # the records are JSON
