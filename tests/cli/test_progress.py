"""Progress lines in logs: a line per 10 % with the time left, nothing for short runs, none with quiet."""

import io

import pytest

from indoorpose.cli import _progress


def test_a_long_run_prints_a_line_per_ten_percent(monkeypatch):
    clock = iter(float(t) for t in range(0, 1000))
    monkeypatch.setattr(_progress.time, "monotonic", lambda: next(clock))
    out = io.StringIO()
    bar = _progress.LineProgress(50, "survey", "img", file=out)  # one second per image
    for _ in range(50):
        bar.update(1)
    lines = out.getvalue().splitlines()
    assert len(lines) == 10 and lines[0].startswith("survey:  10 % (5/50 img)")
    assert lines[-1].startswith("survey: 100 % (50/50 img)") and "about 0 s left" in lines[-1]
    assert "about 40 s left" in lines[1]  # 10 of 50 done in 10 s


def test_a_short_run_and_a_quiet_one_print_nothing(monkeypatch):
    out = io.StringIO()
    bar = _progress.LineProgress(50, "x", file=out)
    for _ in range(50):
        bar.update(1)  # all within 2 s
    quiet = _progress.progress_bar(50, "x", quiet=True, file=out)
    for _ in range(50):
        quiet.update(1)
    assert out.getvalue() == "" and quiet.n == 50


def test_a_file_gets_lines_and_a_terminal_gets_a_bar():
    class Tty(io.StringIO):
        def isatty(self):
            return True

    assert isinstance(_progress.progress_bar(10, "x", file=io.StringIO()), _progress.LineProgress)
    assert not isinstance(_progress.progress_bar(10, "x", file=Tty()), _progress.LineProgress)


def test_a_stream_table_cuts_long_reasons_to_120_columns_and_gives_them_below():
    from indoorpose.cli._common import StreamTable

    out = io.StringIO()
    t = StreamTable(["image", "status", "reason"], [20, 6, 0], out=out)
    t.row(["a.png", "ok", ""])
    long = "warning: weak geometry: " + "position standard deviation is large " * 8
    t.row(["b.png", "ok", long])
    t.close()
    lines = out.getvalue().splitlines()
    assert max(len(ln) for ln in lines[:4]) <= 120 and lines[3].endswith("... [1]")
    assert lines[-1] == f"[1] {long}"


def test_track_quiet_prints_no_progress_lines(tmp_path, capsys, monkeypatch):
    # stderr is not a terminal here: without --quiet a run over 2 s prints lines per 10 %
    from indoorpose.cli.main import main

    assert main(["simulate", "walk", "--out", str(tmp_path), "--frames", "10"]) == 0
    clock = iter(float(t) for t in range(10_000))
    monkeypatch.setattr(_progress.time, "monotonic", lambda: next(clock))  # each step "takes" a second
    args = ["track", str(tmp_path / "frames"), "--map", str(tmp_path / "site.yaml"), "--camera",
            str(tmp_path / "camera.yaml"), "--out", str(tmp_path / "t.tum")]
    capsys.readouterr()
    assert main(args) == 0
    assert "track: 100 % (10/10 frame)" in capsys.readouterr().err
    assert main([*args, "--quiet"]) == 0
    assert " % (" not in capsys.readouterr().err


@pytest.mark.slow
def test_experiment_progress_and_quiet(tmp_path, capsys, monkeypatch):
    """Experiments report each repetition (done/total, time left), then their tasks; --quiet: nothing."""
    from indoorpose.cli.main import main

    monkeypatch.setattr(_progress.LineProgress, "silent_for_s", 0.0)
    assert main(["experiment", "corner-room-ranging", "--quick", "--out", str(tmp_path)]) == 0
    err = capsys.readouterr().err.splitlines()
    done = [x for x in err if x.startswith("experiment corner-room-ranging: 100 % (5/5 runs)")]
    assert done and "left" in done[0]
    assert err[-1].startswith("experiment corner-room-ranging: 5 tasks, 0 with an error, ")  # the renderings are tasks
    assert main(["experiment", "corner-room-ranging", "--quick", "--out", str(tmp_path), "--quiet"]) == 0
    assert capsys.readouterr().err == ""


def test_a_swallowed_ctrl_c_is_raised_at_the_next_item():
    """Python only prints a KeyboardInterrupt raised inside a garbage-collector callback; the SIGINT handler's flag
    makes the next progress step raise it (a locate run went on to the end after one)."""
    import gc
    import signal

    import pytest

    from indoorpose.cli import main as cli_main
    from indoorpose.cli._progress import INTERRUPTED, LineProgress, iterate

    seen = []

    def swallow(phase, info):  # the handler runs inside a gc callback: its exception is printed and dropped
        if phase == "start" and not seen:
            seen.append(phase)
            cli_main._on_sigint(signal.SIGINT, None)

    gc.callbacks.append(swallow)
    try:
        gc.collect()
    finally:
        gc.callbacks.remove(swallow)
    assert seen and INTERRUPTED.is_set()  # the interrupt was swallowed, the flag stayed
    try:
        with pytest.raises(KeyboardInterrupt):
            list(iterate(range(5), 5, "x", quiet=True))
        with pytest.raises(KeyboardInterrupt):
            LineProgress(5, "x").update()
    finally:
        INTERRUPTED.clear()
    assert list(iterate(range(3), 3, "x", quiet=True)) == [0, 1, 2]
    assert cli_main.main(["--help"]) == 0 and not INTERRUPTED.is_set()
