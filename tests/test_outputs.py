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
    stale = tmp_path / f".t.tum.{pid}.abc123.tmp"
    stale.write_text("left by a killed run")
    mine = tmp_path / f".t.tum.{os.getpid()}.zzz.tmp"  # a live process's (this one) is kept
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


def _poses(path):
    rows = [r for r in path.read_text().splitlines() if r and not r.startswith("#")]
    return rows


@pytest.fixture(scope="module")
def frames_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("runs")
    return d, _frames(d, 12)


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


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupted_run_leaves_the_previous_output_and_names_the_partial_one(frames_dir, tmp_path, sig, code):
    d, folder = frames_dir
    out = tmp_path / "t.tum"
    out.write_text("# the complete output of an earlier run\n")
    before = out.read_text()
    proc = subprocess.Popen(_track_cmd(d, folder, out), stderr=subprocess.PIPE, text=True)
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
    assert 0 < len(rows) < 120 and all(len(r.split()) == 8 for r in rows)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.tum", "t.tum.partial"]  # no temporary file


def test_track_refuses_to_write_over_its_camera_file(frames_dir, capsys):
    d, folder = frames_dir
    cam = d / "cam.yaml"
    before = cam.read_bytes()
    assert main(["track", str(folder), "--map", str(d / "site.yaml"), "--camera", str(cam), "--out", str(cam),
                 "--format", "tum"]) == 2
    assert "is also an input of this command" in capsys.readouterr().err
    assert cam.read_bytes() == before
