"""The one output writer: complete files or none, never over an input or a device; two runs writing the
same output, and SIGINT / SIGTERM during a run, in subprocesses."""

import os
import signal
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest

from indoorpose._io import FileFormatError, OutputFile, atomic_write_text
from indoorpose.cli.main import main


def test_the_old_file_stays_until_commit_and_on_failure(tmp_path):
    out = tmp_path / "a.txt"
    out.write_text("old\n")
    w = OutputFile(out)
    w.file.write("new\n")
    assert out.read_text() == "old\n"  # nothing replaced before the commit
    w.commit()
    assert out.read_text() == "new\n"
    with pytest.raises(RuntimeError):
        with OutputFile(out) as fh:
            fh.write("half")
            raise RuntimeError("disk full")
    assert out.read_text() == "new\n"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]  # no temporary file left


def test_a_partial_result_is_kept_under_its_own_name(tmp_path):
    out = tmp_path / "t.tum"
    out.write_text("complete\n")
    w = OutputFile(out, keep_partial=True)
    w.file.write("1 2 3\n")
    partial = w.abort()
    assert partial == tmp_path / "t.tum.partial" and partial.read_text() == "1 2 3\n"
    assert out.read_text() == "complete\n"


def test_outputs_that_would_destroy_inputs_or_devices_are_refused(tmp_path):
    cam = tmp_path / "camera.yaml"
    cam.write_text("fx: 1\n")
    with pytest.raises(FileFormatError, match="is also an input"):
        OutputFile(cam, inputs=[tmp_path / "missing.yaml", cam])
    with pytest.raises(FileFormatError, match="is a folder"):
        OutputFile(tmp_path)
    with pytest.raises(FileFormatError, match="is a character device"):
        OutputFile("/dev/null")
    with pytest.raises(FileFormatError, match="does not exist"):
        OutputFile(tmp_path / "no" / "such" / "x.txt")
    assert cam.read_text() == "fx: 1\n"


def test_a_symlink_is_written_through_to_its_target(tmp_path):
    real = tmp_path / "real.txt"
    real.write_text("old")
    link = tmp_path / "link.txt"
    link.symlink_to(real)
    atomic_write_text(link, "new")
    assert link.is_symlink() and real.read_text() == "new"


def test_temporary_files_of_dead_processes_are_removed(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    pid = int(dead.stdout)
    stale = tmp_path / f".t.tum.{pid}.abc12345.tmp"  # as mkstemp names them
    stale.write_text("left by a killed run")
    mine = tmp_path / f".t.tum.{os.getpid()}.zzzzzzzz.tmp"  # a live process's (this one) is kept
    mine.write_text("x")
    atomic_write_text(tmp_path / "t.tum", "ok\n")
    assert not stale.exists() and mine.exists()


def _frames(tmp_path, n):
    from indoorpose.sim.sequences import bc129_walk

    site, cam, frames = bc129_walk(n, np.random.default_rng(4))
    site.save(tmp_path / "site.yaml")
    cam.save(tmp_path / "cam.yaml")
    folder = tmp_path / "frames"
    folder.mkdir()
    for k in range(120):  # the frames repeated, so a run lasts a few seconds
        cv2.imwrite(str(folder / f"{k:05d}.png"), frames[k % n].image)
    return folder


def _track_cmd(tmp_path, folder, out):
    return [sys.executable, "-m", "indoorpose.cli.main", "track", str(folder), "--map", str(tmp_path / "site.yaml"),
            "--camera", str(tmp_path / "cam.yaml"), "--out", str(out), "--full-every", "1", "--fps", "30"]


def _default_sigint():
    # a background shell starts its jobs with SIGINT ignored, and Python then installs no Ctrl-C
    # handler in the child; give the child the default, as a terminal would
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _poses(path):
    rows = [r for r in path.read_text().splitlines() if r and not r.startswith("#")]
    return rows


@pytest.fixture(scope="module")
def frames_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("runs")
    return d, _frames(d, 12)


@pytest.mark.slow
def test_two_runs_writing_the_same_output_each_land_whole(frames_dir, tmp_path):
    d, folder = frames_dir
    out = tmp_path / "s.tum"
    runs = [subprocess.Popen(_track_cmd(d, folder, out), stderr=subprocess.PIPE, text=True) for _ in range(2)]
    errs = [r.communicate(timeout=600)[1] for r in runs]
    assert [r.returncode for r in runs] == [0, 0]
    rows = _poses(out)
    # the file is one run's complete output: every frame once, in order, no torn line
    stamps = [float(r.split()[0]) for r in rows]
    assert len(rows) == 120 and stamps == sorted(stamps) and len(set(stamps)) == 120
    assert all(len(r.split()) == 8 for r in rows)
    assert all("(tum, 120 poses)" in e for e in errs)
    assert [p.name for p in tmp_path.iterdir()] == ["s.tum"]


@pytest.fixture(scope="module")
def long_frames_dir(frames_dir):
    """600 frames (links to the 120), so that a run is still going when the signal comes."""
    d, folder = frames_dir
    long = d / "long"
    long.mkdir()
    files = sorted(folder.iterdir())
    for k in range(600):
        (long / f"{k:05d}.png").symlink_to(files[k % len(files)])
    return d, long


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupted_run_leaves_the_previous_output_and_names_the_partial_one(long_frames_dir, tmp_path, sig,
                                                                                  code):
    d, folder = long_frames_dir
    out = tmp_path / "t.tum"
    out.write_text("# the complete output of an earlier run\n")
    before = out.read_text()
    proc = subprocess.Popen(_track_cmd(d, folder, out), stderr=subprocess.PIPE, text=True,
                            preexec_fn=_default_sigint)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:  # wait until it has written some poses
        tmps = [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
        if tmps and tmps[0].stat().st_size > 200:
            break
        time.sleep(0.05)
    proc.send_signal(sig)
    err = proc.communicate(timeout=120)[1]
    assert proc.returncode == code, err
    assert out.read_text() == before
    partial = tmp_path / "t.tum.partial"
    assert "t.tum left as it was; " in err and str(partial) in err
    rows = _poses(partial)
    assert 0 < len(rows) < 600 and all(len(r.split()) == 8 for r in rows)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.tum", "t.tum.partial"]  # no temporary file


def test_track_refuses_to_write_over_its_camera_file(frames_dir, capsys):
    d, folder = frames_dir
    cam = d / "cam.yaml"
    before = cam.read_bytes()
    assert main(["track", str(folder), "--map", str(d / "site.yaml"), "--camera", str(cam), "--out", str(cam),
                 "--out-format", "tum"]) == 2
    assert "is also an input of this command" in capsys.readouterr().err
    assert cam.read_bytes() == before


@pytest.mark.parametrize("raised, code", [("term", 143), ("int", 130)])
def test_a_signal_wrapped_by_compiled_code_is_still_a_stop(monkeypatch, capsys, raised, code):
    # Numba turns an exception raised by a signal handler during one of its calls back into Python
    # into ``SystemError(...) from Terminated()``; that must exit like the signal, not like a bug.
    from indoorpose.cli import main as cli_main

    def run(args):
        try:
            raise cli_main.Terminated() if raised == "term" else KeyboardInterrupt()
        except KeyboardInterrupt as exc:
            raise SystemError("returned a result with an exception set") from exc

    parser = cli_main.build_parser()
    real_parse = parser.parse_args

    def parse(argv):
        ns = real_parse(argv)
        ns.run = run
        return ns

    monkeypatch.setattr(parser, "parse_args", parse)
    monkeypatch.setattr(cli_main, "build_parser", lambda command=None: parser)
    assert cli_main.main(["demo"]) == code
    err = capsys.readouterr().err
    assert "internal error" not in err and "Traceback" not in err


def test_outputs_of_a_group_land_together_or_not_at_all(tmp_path):
    from indoorpose._io import output_group

    a, b = tmp_path / "site.yaml", tmp_path / "report.json"
    a.write_text("old map\n")
    b.write_text("old report\n")
    with pytest.raises(RuntimeError):
        with output_group():
            atomic_write_text(a, "new map\n")
            assert a.read_text() == "old map\n"  # written, synced, not yet in place
            raise RuntimeError("the report failed")
    assert a.read_text() == "old map\n" and b.read_text() == "old report\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.json", "site.yaml"]  # no temporary left
    with output_group():
        atomic_write_text(a, "new map\n")
        atomic_write_text(b, "new report\n")
    assert a.read_text() == "new map\n" and b.read_text() == "new report\n"


def _files(tmp_path, *names):
    for n in names:
        (tmp_path / n).write_text(f"input {n}\n")
    return [str(tmp_path / n) for n in names]


@pytest.mark.parametrize("argv, clobbered", [
    (["fuse", "--odometry", "{odo.csv}", "--out", "{odo.csv}"], "odo.csv"),
    (["fuse", "--fixes", "{fix.csv}", "--out", "t.tum", "--csv", "{fix.csv}"], "fix.csv"),
    (["evaluate", "{est.tum}", "--truth", "{truth.tum}", "--json", "{truth.tum}"], "truth.tum"),
    (["odometry", "{pulses.txt}", "--out", "{pulses.txt}"], "pulses.txt"),
    (["drive", "{cmds.txt}", "--sim", "--log", "{cmds.txt}"], "cmds.txt"),
    (["omniview", "teach", "{tour.npz}", "--out", "{tour.npz}"], "tour.npz"),
    (["omniview", "localize", "{tour.npz}", "--graph", "{g.npz}", "--out", "{g.npz}"], "g.npz"),
    (["survey", "{a.png}", "--camera", "{cam.yaml}", "--control", "{control.yaml}", "--size", "0.1",
      "--out", "{control.yaml}"], "control.yaml"),
    (["survey", "{a.png}", "--camera", "{cam.yaml}", "--control", "{control.yaml}", "--size", "0.1",
      "--out", "site.yaml", "--report", "{cam.yaml}"], "cam.yaml"),
    (["calibrate", "{a.png}", "--grid", "9x6", "--square", "0.025", "--out", "c.yaml", "--json", "{a.png}"], "a.png"),
    (["plot", "residuals", "{r.json}", "--out", "{r.json}"], "r.json"),
    (["retrieval", "index", "{a.png}", "--out", "{a.png}"], "a.png"),
])
def test_every_command_refuses_to_write_over_one_of_its_inputs(tmp_path, capsys, argv, clobbered):
    names = {a.strip("{}") for a in argv if a.startswith("{")}
    _files(tmp_path, *names)
    args = [str(tmp_path / a.strip("{}")) if a.startswith("{") else a for a in argv]
    args = [str(tmp_path / a) if a in ("t.tum", "c.yaml", "site.yaml") else a for a in args]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "is also an input of this command" in err and clobbered in err
    assert (tmp_path / clobbered).read_text() == f"input {clobbered}\n"


def test_two_options_naming_one_file_are_refused(tmp_path, capsys):
    _files(tmp_path, "a.png", "cam.yaml", "control.yaml")
    out = str(tmp_path / "x.png")
    assert main(["survey", str(tmp_path / "a.png"), "--camera", str(tmp_path / "cam.yaml"), "--control",
                 str(tmp_path / "control.yaml"), "--size", "0.1", "--out", str(tmp_path / "s.yaml"),
                 "--plot", out, "--report", out]) == 2
    assert "--report" in capsys.readouterr().err and not (tmp_path / "x.png").exists()


@pytest.mark.parametrize("command", ["calibrate", "survey"])
def test_a_missing_output_folder_is_found_before_any_work(tmp_path, capsys, command):
    # the inputs would fail differently (no pattern in grey squares, a camera file of one line): the
    # output is checked first
    _files(tmp_path, "cam.yaml", "control.yaml")
    out = tmp_path / "no such folder" / "out.yaml"
    imgs = tmp_path / "imgs"
    imgs.mkdir()
    for k in range(3):
        cv2.imwrite(str(imgs / f"{k}.png"), np.full((64, 64), 128, np.uint8))
    if command == "calibrate":
        argv = ["calibrate", str(imgs), "--grid", "9x6", "--square", "0.025", "--out", str(out)]
    else:
        argv = ["survey", str(imgs), "--camera", str(tmp_path / "cam.yaml"), "--control",
                str(tmp_path / "control.yaml"), "--size", "0.1", "--out", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "does not exist" in err and "no such folder" in err


_LIMIT_FSIZE = """
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))
from indoorpose.cli.main import main
sys.exit(main(sys.argv[1:]))
"""


def test_a_full_disk_is_named_and_leaves_the_previous_file(frames_dir, tmp_path):
    # RLIMIT_FSIZE makes writes past the limit fail with EFBIG, as a full disk fails them with ENOSPC
    d, folder = frames_dir
    out = tmp_path / "t.jsonl"
    out.write_text("previous complete run\n")
    cmd = _track_cmd(d, folder, out)
    cmd[1:3] = ["-c", _LIMIT_FSIZE.format(limit=20_000)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert r.returncode == 2, r.stderr[-2000:]
    assert f"{out}: cannot write: File too large" in r.stderr and "Traceback" not in r.stderr
    assert out.read_text() == "previous complete run\n"


@pytest.mark.slow
def test_locate_prints_each_row_as_it_is_located(long_frames_dir, tmp_path):
    d, folder = long_frames_dir
    cmd = [sys.executable, "-m", "indoorpose.cli.main", "locate", str(folder), "--map", str(d / "site.yaml"),
           "--camera", str(d / "cam.yaml")]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_default_sigint)
    lines = [proc.stdout.readline() for _ in range(3)]  # header, rule, the first image's row
    proc.send_signal(signal.SIGINT)
    rest, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    assert lines[0].split()[:2] == ["image", "status"] and "00000.png" in lines[2] and " ok " in lines[2]
    assert len((lines[2] + rest).strip().splitlines()) < 600  # stopped early, and what was located was printed
