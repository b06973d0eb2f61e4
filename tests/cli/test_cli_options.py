"""Every option of ``locate``, ``track``, ``survey`` and ``omniview localize`` changes what it should.

Each option is either a *setting*: changing it from its default must change exactly the named fields of the
settings the command builds (its config functions, the ones ``run`` calls), or an *input/output* option, whose
effect a named test of the suite checks (the test must exist and use the option). The tables must name every
option the parser has, so that a new option without a test, or an option that is parsed and dropped, fails here.
"""

from __future__ import annotations

import ast
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from indoorpose.cli.main import build_parser

TESTS = Path(__file__).resolve().parents[1]
_EXECUTION = "pipeline/test_execution.py::"


def changed_fields(a, b, prefix: str = "") -> set[str]:
    """Dotted paths of the (nested) dataclass fields that differ between ``a`` and ``b``."""
    if dataclasses.is_dataclass(a) and type(a) is type(b):
        out: set[str] = set()
        for f in dataclasses.fields(a):
            out |= changed_fields(getattr(a, f.name), getattr(b, f.name), f"{prefix}{f.name}.")
        return out
    if isinstance(a, dict) and isinstance(b, dict) and a.keys() == b.keys():
        out = set()
        for key in a:
            out |= changed_fields(a[key], b[key], f"{prefix}{key}.")
        return out
    same = np.array_equal(a, b) if isinstance(a, np.ndarray) or isinstance(b, np.ndarray) else a == b
    return set() if same else {prefix.rstrip(".")}


def _locate_settings(args):
    from indoorpose.cli._common import max_pixels
    from indoorpose.cli.locate_parser import locate_config, rig_locate_config

    return {"locate": locate_config(args), "rig": rig_locate_config(args), "max_pixels": max_pixels(args)}


def _track_settings(args):
    from indoorpose.cli._common import max_pixels
    from indoorpose.cli.locate_parser import locate_config
    from indoorpose.cli.track_parser import track_config

    return {"locate": locate_config(args), "track": track_config(args), "max_pixels": max_pixels(args)}


def _survey_settings(args):
    from indoorpose.cli._common import detector_config, max_pixels
    from indoorpose.cli.survey_parser import survey_config

    return {"survey": survey_config(args, args.markers is not None), "detector": detector_config(args),
            "max_pixels": max_pixels(args)}


def _localize_settings(args):
    from indoorpose.cli.omniview_parser import mcl_config, observation_model

    return {"mcl": mcl_config(args), "model": observation_model(args)}


DETECTOR = {
    "--detector": (["--detector", "opencv"], {"detector.backend"}),
    "--corner-refinement": (["--corner-refinement", "none"], {"detector.corner_refinement"}),
    "--quad-decimate": (["--quad-decimate", "2"], {"detector.quad_decimate"}),
    "--min-white-black-diff": (["--min-white-black-diff", "20"], {"detector.min_white_black_diff"}),
    "--refine-edges": (["--refine-edges"], {"detector.refine_edges"}),
    "--coded-detector": (["--coded-detector", "seed"], {"detector.coded_detector"}),
}
SOLVER = {
    "--method": (["--method", "srls"], {"locate.method", "rig.method"}),
    "--ls-model": (["--ls-model", "affine12"], {"locate.ls_model", "rig.ls_model"}),
    "--srls-weights": (["--srls-weights", "model"], {"locate.srls_weights", "rig.srls_weights"}),
    "--known-height": (["--known-height", "1.5"], {"locate.known_height_m", "rig.known_height_m"}),
    "--weighting": (["--weighting", "unit"], {"locate.resection.weighting", "rig.resection.weighting"}),
    "--tukey-c": (["--tukey-c", "5"], {"locate.resection.tukey_c", "rig.resection.tukey_c"}),
    "--observations": (["--observations", "center"], {"locate.observations", "rig.observations"}),
}


def _prefixed(table: dict, prefix: str) -> dict:
    return {opt: (argv, {f"{prefix}.{f}" for f in fields}) for opt, (argv, fields) in table.items()}


def _track_only(fields: set[str]) -> set[str]:
    return {f for f in fields if not f.startswith("rig.")}


COMMANDS = {
    "locate": {
        "base": ["locate", "img.png", "--map", "site.yaml", "--camera", "cam.yaml"],
        "settings": _locate_settings,
        "options": {
            **SOLVER,
            # the detector options reach the single camera's localizer and the rig's alike
            **{opt: (argv, fields | {f.replace("locate.", "rig.", 1) for f in fields})
               for opt, (argv, fields) in _prefixed(DETECTOR, "locate").items()},
            "--rig-average": (["--rig-average"], {"rig.method"}),
            "--max-pixels": (["--max-pixels", "1000000"], {"max_pixels"}),
        },
        "checked_by": {
            "--map": "cli/test_cli.py::test_locate_json_batch_with_a_corrupt_image",
            "--camera": "cli/test_cli.py::test_locate_json_batch_with_a_corrupt_image",
            "--rig": "cli/test_cli.py::test_locate_rig_folders_json",
            "--format": "cli/test_cli.py::test_locate_table_and_csv",
            "--quiet": "cli/test_cli_options.py::test_locate_quiet_prints_no_progress_lines",
            "--scheduler": _EXECUTION + "test_locate_and_detect_over_a_folder_are_the_same_on_two_workers",
            "--workers": _EXECUTION + "test_locate_and_detect_over_a_folder_are_the_same_on_two_workers",
            "--ship-inputs": _EXECUTION + "test_ship_inputs_lets_workers_that_cannot_see_the_files_do_the_work",
            "--max-sigma0": "files/test_user_data_safety.py::test_max_sigma0_sets_the_check_and_inf_turns_it_off",
            "--annotate": "outputs/test_annotate.py::test_locate_annotate_draws_each_photo_and_a_failed_one_says_why",
        },
    },
    "track": {
        "base": ["track", "frames", "--map", "site.yaml", "--camera", "cam.yaml"],
        "settings": _track_settings,
        "options": {
            **{opt: (argv, _track_only(fields)) for opt, (argv, fields) in SOLVER.items()},
            **_prefixed(DETECTOR, "locate"),
            "--every": (["--every", "3"], {"track.every"}),
            "--start": (["--start", "1.5"], {"track.start_s"}),
            "--end": (["--end", "4"], {"track.end_s"}),
            "--full-every": (["--full-every", "5"], {"track.tracker.full_every"}),
            "--max-pixels": (["--max-pixels", "1000000"], {"max_pixels"}),
        },
        "checked_by": {
            "--map": "cli/test_progress.py::test_track_quiet_prints_no_progress_lines",
            "--camera": "cli/test_progress.py::test_track_quiet_prints_no_progress_lines",
            "--topic": "cli/test_simulate_inputs.py::test_the_walk_as_a_video_and_a_bag_tracks_to_the_truth",
            "--fps": "pipeline/test_tracking.py::test_track_realtime_reports_drops",
            "--realtime": "pipeline/test_tracking.py::test_track_realtime_reports_drops",
            "--out": "cli/test_progress.py::test_track_quiet_prints_no_progress_lines",
            "--out-format": "files/test_outputs.py::test_track_refuses_to_write_over_its_camera_file",
            "--bag-images": "outputs/test_pose_bag.py::test_track_writes_a_bag_that_rosbags_and_evo_read",
            "--out-dir": _EXECUTION + "test_track_many_sources_one_trajectory_each_as_one_source_runs",
            "--scheduler": _EXECUTION + "test_track_many_sources_one_trajectory_each_as_one_source_runs",
            "--workers": _EXECUTION + "test_track_many_sources_one_trajectory_each_as_one_source_runs",
            "--ship-inputs": _EXECUTION + "test_ship_inputs_lets_workers_that_cannot_see_the_files_do_the_work",
            "--window": _EXECUTION + "test_a_recording_in_windows_is_the_serial_trajectory_byte_for_byte",
            "--max-sigma0": "files/test_user_data_safety.py::test_max_sigma0_sets_the_check_and_inf_turns_it_off",
            "--robot": "ros2/test_ros2.py::test_track_bag_frames_follow_rep_105",
            "--tf": "ros2/test_ros2.py::test_track_bag_frames_follow_rep_105",
            "--foxglove": "outputs/test_foxglove.py::test_track_records_the_foxglove_channels",
            "--port": "outputs/test_foxglove.py::test_track_records_the_foxglove_channels",
            "--foxglove-host": "outputs/test_foxglove.py::test_track_records_the_foxglove_channels",
            "--foxglove-mcap": "outputs/test_foxglove.py::test_track_records_the_foxglove_channels",
            "--foxglove-wait": "outputs/test_foxglove.py::test_foxglove_wait_holds_a_replay_until_a_viewer_subscribes",
            "--quiet": "cli/test_progress.py::test_track_quiet_prints_no_progress_lines",
            "--strict": "pipeline/test_tracking.py::test_a_corrupt_frame_in_the_middle_through_the_cli",
            "--viz": "cli/test_cli_options.py::test_track_viz_opens_the_live_view",
            "--viz-save": "pipeline/test_track.py::test_viz_recording",
            "--map-health": "maphealth/test_maphealth.py::test_track_map_health_and_map_check_of_its_records_agree",
        },
    },
    "survey": {
        "base": ["survey", "photos", "--camera", "cam.yaml", "--control", "control.yaml", "--out", "site.yaml",
                 "--size", "0.15"],
        "settings": _survey_settings,
        "options": {
            **DETECTOR,
            "--size": (["--size", "0.2"], {"survey.default_size_m"}),
            "--coded-diameter": (["--coded-diameter", "0.1"], {"survey.default_coded_diameter_m"}),
            "--markers": (["--markers", "template.yaml"], {"survey.default_size_m"}),
            "--loss": (["--loss", "linear"], {"survey.bundle.loss"}),
            "--sigma-px": (["--sigma-px", "0.7"], {"survey.bundle.sigma_px"}),
            "--control-sigma": (["--control-sigma", "0.01"], {"survey.bundle.control_sigma_m"}),
            "--refine-intrinsics": (["--refine-intrinsics"], {"survey.bundle.refine_intrinsics"}),
            "--max-pixels": (["--max-pixels", "1000000"], {"max_pixels"}),
        },
        "checked_by": {
            "--camera": "survey/test_survey.py::test_cli_survey_rendered_photos",
            "--control": "survey/test_survey.py::test_cli_survey_rendered_photos",
            "--out": "survey/test_survey.py::test_cli_survey_rendered_photos",
            "--report": "survey/test_survey.py::test_cli_survey_rendered_photos",
            "--plot": "survey/test_survey.py::test_cli_survey_rendered_photos",
            "--strict": "survey/test_survey.py::test_cli_survey_rendered_photos",
            "--markers": "survey/test_survey.py::test_cli_survey_template_and_intrinsics",
            "--family": "survey/test_survey.py::test_cli_survey_template_and_intrinsics",
            "--camera-out": "survey/test_survey.py::test_cli_survey_template_and_intrinsics",
            "--quiet": "survey/test_survey.py::test_cli_survey_template_and_intrinsics",
            "--scheduler": "survey/test_survey.py::test_cli_survey_rendered_photos",
            "--workers": "survey/test_survey.py::test_cli_survey_rendered_photos",
            "--ship-inputs": "survey/test_survey.py::test_cli_survey_rendered_photos",
        },
    },
    "omniview localize": {
        "base": ["omniview", "localize", "tour.npz", "--graph", "graph.npz", "--out", "est.csv"],
        "settings": _localize_settings,
        "options": {
            "--comparison": (["--comparison", "coc"], {"mcl.method"}),
            "--sigma": (["--sigma", "0.3"], {"model.sigma"}),
            "--error-scale": (["--error-scale", "0.5"], {"mcl.scale.fixed"}),
            "--resetting": (["--resetting"], {"mcl.recovery.alpha_slow", "mcl.recovery.alpha_fast"}),
            "--no-lock-check": (["--no-lock-check"], {"mcl.lock.every"}),
            "--variant": (["--variant", "seed"], {"mcl.proposal.start", "mcl.scale.fixed", "mcl.lock.every",
                                                  "mcl.gain.rate"}),
            "--global-start": (["--global-start", "uniform"], {"mcl.proposal.start"}),
            "--gain-rate": (["--gain-rate", "0"], {"mcl.gain.rate"}),
            "--samples": (["--samples", "100"], {"mcl.n_samples"}),
            "--grounded": (["--grounded", "0"], {"mcl.n_grounded"}),
        },
        "checked_by": {
            "--graph": "filters/test_omniview.py::test_cli_features_teach_localize",
            "--out": "filters/test_omniview.py::test_cli_features_teach_localize",
            "--seed": "cli/test_cli_options.py::test_localize_seed_changes_the_draws_and_repeats",
            "--quiet": "cli/test_cli_options.py::test_localize_seed_changes_the_draws_and_repeats",
        },
    },
}


def _subparser(words: list[str]):
    parser = build_parser()
    for word in words:
        action = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
        parser = action.choices[word]
    return parser


def _option_names(command: str) -> set[str]:
    """The command's options as --help shows them (deprecated spellings are hidden and tested below)."""
    import argparse

    parser = _subparser(command.split())
    return {a.option_strings[-1] for a in parser._actions
            if a.option_strings and "--help" not in a.option_strings and a.help != argparse.SUPPRESS}


@pytest.mark.parametrize("command", list(COMMANDS))
def test_every_option_is_covered(command):
    spec = COMMANDS[command]
    covered = set(spec["options"]) | set(spec["checked_by"])
    assert _option_names(command) == covered


@pytest.mark.parametrize("command, option", [(c, o) for c, s in COMMANDS.items() for o in s["options"]])
def test_a_setting_changes_exactly_its_fields(command, option):
    spec = COMMANDS[command]
    parser = build_parser()
    default = spec["settings"](parser.parse_args(spec["base"]))
    argv, fields = spec["options"][option]
    changed = spec["settings"](parser.parse_args(spec["base"] + argv))
    assert changed_fields(default, changed) == fields


@pytest.mark.parametrize("command, option", [(c, o) for c, s in COMMANDS.items() for o in s["checked_by"]])
def test_an_io_option_is_used_by_its_named_test(command, option):
    file_name, test_name = COMMANDS[command]["checked_by"][option].split("::")
    tree = ast.parse((TESTS / file_name).read_text())
    fn = next((n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == test_name), None)
    assert fn is not None, f"{file_name} has no {test_name}"
    strings = {n.value for n in ast.walk(fn) if isinstance(n, ast.Constant) and isinstance(n.value, str)}
    assert option in strings, f"{test_name} never passes {option}"


def test_changed_fields_sees_nested_and_array_changes():
    from indoorpose.localization.localize import LocateConfig
    from indoorpose.solvers.resection import ResectionConfig

    a = LocateConfig()
    assert changed_fields(a, LocateConfig()) == set()
    assert changed_fields(a, LocateConfig(resection=ResectionConfig(tukey_c=4.0))) == {"resection.tukey_c"}
    assert changed_fields({"x": np.zeros(2)}, {"x": np.ones(2)}) == {"x"}


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    from indoorpose.cli.main import main

    out = tmp_path_factory.mktemp("walk")
    assert main(["simulate", "walk", "--out", str(out), "--frames", "6", "--quiet"]) == 0
    return out


def _one_second_per_step(monkeypatch):
    """Progress lines appear in a log after 2 s: make every clock reading a second later."""
    from indoorpose.cli import _progress

    clock = iter(float(t) for t in range(100_000))
    monkeypatch.setattr(_progress.time, "monotonic", lambda: next(clock))


def test_track_viz_opens_the_live_view(walk, monkeypatch, capsys):
    """``--viz`` opens the rerun view (no recording file) and logs every frame to it."""
    import indoorpose.outputs.viz as viz
    from indoorpose.cli.main import main

    opened = []

    class Recorder:
        def __init__(self, site, camera, save=None):
            opened.append({"save": save, "frames": 0, "closed": False})

        def write(self, frame):  # the sink interface of TrackingRun
            opened[-1]["frames"] += 1

        def close(self):
            opened[-1]["closed"] = True

        def abort(self):
            return None

    monkeypatch.setattr(viz, "RerunView", Recorder)
    rc = main(["track", str(walk / "frames"), "--map", str(walk / "site.yaml"), "--camera", str(walk / "camera.yaml"),
               "--viz", "--quiet"])
    capsys.readouterr()
    assert rc == 0 and opened == [{"save": None, "frames": 6, "closed": True}]


def test_locate_quiet_prints_no_progress_lines(walk, monkeypatch, capsys):
    from indoorpose.cli.main import main

    _one_second_per_step(monkeypatch)
    args = ["locate", str(walk / "frames"), "--map", str(walk / "site.yaml"), "--camera", str(walk / "camera.yaml"),
            "--format", "json"]
    assert main(args) == 0
    assert "% (6/6" in capsys.readouterr().err
    assert main([*args, "--quiet"]) == 0
    assert " % (" not in capsys.readouterr().err


def test_localize_seed_changes_the_draws_and_repeats(tmp_path, monkeypatch, capsys):
    """``--seed``: the same seed gives the same estimates, another seed other draws; ``--quiet`` silences the
    progress lines."""
    from indoorpose.cli.main import main

    store = tmp_path / "store"
    assert main(["simulate", "store", "--out", str(store), "--store", "small", "--length", "40"]) == 0
    assert main(["omniview", "teach", str(store / "teach.npz"), "--out", str(store / "graph.npz")]) == 0
    capsys.readouterr()
    _one_second_per_step(monkeypatch)
    out = {}
    for name, seed, quiet in (("a", 1, []), ("b", 1, ["--quiet"]), ("c", 2, ["--quiet"])):
        out[name] = tmp_path / f"{name}.csv"
        assert main(["omniview", "localize", str(store / "ut1.npz"), "--graph", str(store / "graph.npz"),
                     "--samples", "300", "--grounded", "20", "--seed", str(seed), "--out", str(out[name]),
                     *quiet]) == 0
        err = capsys.readouterr().err
        assert (" % (" in err) == (not quiet)
    assert out["a"].read_text() == out["b"].read_text() != out["c"].read_text()


DEPRECATED = [
    # (argv, attribute, value): the old spelling, what it sets
    (["calibrate", "imgs", "--size", "9x6", "--square", "0.02", "--out", "c.yaml"], "grid", "9x6"),
    (["simulate", "boards", "--size", "7x5", "--out", "b"], "grid", "7x5"),
    (["simulate", "boards", "--n", "7", "--out", "b"], "images", 7),
    (["retrieval", "query", "v.png", "--db", "db.npz", "--json"], "format", "json"),
    (["track", "frames", "--map", "m.yaml", "--camera", "c.yaml", "--format", "csv"], "out_format", "csv"),
    (["evaluate", "e.tum", "--truth", "t.tum", "--loss", "1.5"], "loss_threshold", 1.5),
    (["evaluate", "e.tum", "--truth", "t.tum", "--plot", "plots"], "plot_dir", "plots"),
    (["fuse", "--odometry", "o.csv", "--start", "0,0,0", "--out", "t.tum"], "initial_pose", "0,0,0"),
    (["omniview", "localize", "t.npz", "--graph", "g.npz", "--out", "e.csv", "--method", "coc"], "comparison", "coc"),
    (["omniview", "localize", "t.npz", "--graph", "g.npz", "--out", "e.csv", "--start", "uniform"],
     "global_start", "uniform"),
]


@pytest.mark.parametrize("argv, attribute, value", DEPRECATED)
def test_a_deprecated_spelling_still_works_and_names_its_successor(argv, attribute, value, capsys):
    args = build_parser().parse_args(argv)
    assert getattr(args, attribute) == value
    err = capsys.readouterr().err
    assert "deprecated" in err and "use --" in err


def test_a_deprecated_spelling_keeps_its_checks(capsys):
    from indoorpose.cli.main import main

    assert main(["omniview", "localize", "t.npz", "--graph", "g.npz", "--out", "e.csv", "--method", "nope"]) == 2
    assert "invalid choice" in capsys.readouterr().err
    assert main(["simulate", "boards", "--n", "0", "--out", "b"]) == 2


def test_no_option_name_has_two_meanings():
    """Across all commands: an option is a flag everywhere or takes a value everywhere, and the names below mean
    one kind of value everywhere (``--json`` a report file, ``--format`` what is printed, ``--size`` metres...)."""
    import argparse

    seen: dict[str, list] = {}

    def walk(parser, name):
        for a in parser._actions:
            if isinstance(a, argparse._SubParsersAction):
                for key, sp in a.choices.items():
                    walk(sp, f"{name} {key}")
            elif a.option_strings and a.help != argparse.SUPPRESS:
                seen.setdefault(a.option_strings[-1], []).append((name, a))

    walk(build_parser(), "indoorpose")
    for option, uses in seen.items():
        assert len({a.nargs == 0 for _, a in uses}) == 1, (option, [n for n, _ in uses])
    assert all(str(a.metavar).endswith(".json") or a.metavar == "OUT" for _, a in seen["--json"])
    assert all(set(a.choices) <= {"table", "json", "csv"} for _, a in seen["--format"])
    assert all(a.metavar == "M" for _, a in seen["--size"])  # metres
    assert all(a.type is not None and "float" in a.type.__name__ or a.metavar == "S" for _, a in seen["--start"])
    assert {n for n, _ in seen["--loss"]} == {"indoorpose survey"}
    assert "--n" not in seen and "--plot-dir" in seen


def test_an_unexpected_error_exits_3_not_1_or_2(monkeypatch, capsys):
    """A bug (an exception no input explains) has its own status, apart from "results missing" and "bad input"."""
    import argparse

    from indoorpose.cli import main as main_module

    def boom(args):
        raise KeyError("a bug")

    class Parser:
        def __init__(self, command=None):
            pass

        def parse_args(self, argv):
            return argparse.Namespace(command="track", run=boom)

    monkeypatch.setattr(main_module, "build_parser", Parser)
    assert main_module.main([]) == 3
    err = capsys.readouterr().err
    assert "internal error" in err and "Traceback" in err and "KeyError" in err
    assert "3    internal error" in main_module.EXIT_STATUSES


#: where a command deliberately starts from other settings than the library's defaults (with why)
CLI_OWN_DEFAULTS: dict[str, set[str]] = {
    "survey": {"survey.default_size_m"},  # the base command gives --size: a marker size has no default
}


@pytest.mark.parametrize("command", list(COMMANDS))
def test_the_command_line_defaults_are_the_library_defaults(command):
    """A command given no options builds the configs their dataclasses' defaults give (the defaults are written
    once, in the dataclass fields): each config equals its class built with no arguments."""
    import dataclasses

    spec = COMMANDS[command]
    settings = spec["settings"](build_parser().parse_args(spec["base"]))
    differ = set()
    for name, cfg in settings.items():
        if not dataclasses.is_dataclass(cfg):
            continue
        try:
            library = type(cfg)()
        except TypeError:  # a config with required fields
            continue
        differ |= {f"{name}.{f}" for f in changed_fields(library, cfg)}
    assert differ == CLI_OWN_DEFAULTS.get(command, set())
