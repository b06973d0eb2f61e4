"""The map check: Jacobians, the leave-one-out poses, the marker adjustment against known answers, and rendered runs
with markers moved, removed and added (the library, ``track --map-health`` and ``map check`` on its records)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from indoorpose.cli.main import main
from indoorpose.geometry import rotation_exp
from indoorpose.localization.localize import Localizer, LocateConfig
from indoorpose.maphealth import MapCheckConfig, check_map, evidence_from_result
from indoorpose.maphealth.adjust import (
    adjust_marker,
    camera_jacobian,
    displacement_test,
    leave_one_out,
    marker_jacobian,
    project_ideal,
)
from indoorpose.sim.map_changes import change_site, survey_noise, well_seen
from indoorpose.sim.sequences import render_sequence, walk_camera, walk_poses
from indoorpose.sim.sites import bc129_room, bc129_site
from indoorpose.sitemap import SiteMap

K4 = np.array([1000.0, 990.0, 640.0, 360.0])


def _camera_ring(rng, n, target, radius=2.5):
    """``n`` cameras on an arc looking at ``target``: (R world->cam, centres)."""
    from indoorpose.sim.render import look_at

    a = np.linspace(-0.6, 0.6, n)
    C = target + np.column_stack([radius * np.cos(a), radius * np.sin(a), rng.normal(0, 0.05, n)])
    return np.array([look_at(c, target) for c in C]), C


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_jacobians_match_finite_differences(seed):
    rng = np.random.default_rng(seed)
    R = rotation_exp(rng.normal(0, 0.3, 3))
    C = rng.normal(0, 0.5, 3)
    X = C + R.T @ np.array([0.2, -0.1, 3.0]) + rng.normal(0, 0.05, (5, 3))
    uv, _, D = project_ideal(K4, R, C, X)
    J, c, Q = camera_jacobian(R, C, X, D), X[0], rotation_exp(rng.normal(0, 1, 3))
    G = marker_jacobian(R, X, c, D)
    model = (X - c) @ Q
    eps = 1e-6
    for i in range(6):
        d = np.zeros(6)
        d[i] = eps
        cam_moved, _, _ = project_ideal(K4, R @ rotation_exp(-d[3:]), C + d[:3], X)
        marker_moved, _, _ = project_ideal(K4, R, C, c + d[:3] + model @ (rotation_exp(d[3:]) @ Q).T)
        np.testing.assert_allclose((cam_moved - uv) / eps, J[..., i], atol=2e-3 * np.abs(J).max())
        np.testing.assert_allclose((marker_moved - uv) / eps, G[..., i], atol=2e-3 * np.abs(G).max())


def _solve(R, C, X, obs, w, iterations=8):
    """Gauss-Newton of one camera pose (the reference of the leave-one-out step)."""
    for _ in range(iterations):
        uv, _, D = project_ideal(K4, R, C, X)
        J = camera_jacobian(R, C, X, D)
        N = np.einsum("p,pai,paj->ij", w, J, J)
        g = np.einsum("p,pai,pa->i", w, J, obs - uv)
        st = np.linalg.solve(N, g)
        C, R = C + st[:3], R @ rotation_exp(-st[3:])
    return R, C


def test_leave_one_out_step_is_the_pose_without_the_marker():
    """One step from the pose with all markers to the pose without one: as a full solution without it, to well
    under the noise."""
    rng = np.random.default_rng(4)
    target = np.array([0.0, 0.0, 1.5])
    Rs, Cs = _camera_ring(rng, 1, target)
    X = np.vstack([target + np.array([0.0, y, z]) + 0.05 * np.array([[0, -1, 1], [0, 1, 1], [0, 1, -1], [0, -1, -1]])
                   for y, z in ((-0.6, 0.2), (0.5, -0.3), (0.1, 0.5))])
    owner = np.repeat([0, 1, 2], 4)
    uv, _, _ = project_ideal(K4, Rs[0], Cs[0], X)
    obs = uv + rng.normal(0, 0.3, uv.shape)
    obs[owner == 1] += 6.0  # marker 1 is off: the poses with and without it differ
    w = np.ones(len(X))
    R, C = _solve(Rs[0], Cs[0], X, obs, w)
    uv, _, D = project_ideal(K4, R, C, X)
    J = camera_jacobian(R, C, X, D)
    r = obs - uv
    N_all, g_all = np.einsum("pai,paj->ij", J, J), np.einsum("pai,pa->i", J, r)
    own = owner == 1
    N_own, g_own = np.einsum("pai,paj->ij", J[own], J[own]), np.einsum("pai,pa->i", J[own], r[own])
    step, _, ok = leave_one_out(N_all[None], g_all[None], N_own[None], g_own[None])
    R_ref, C_ref = _solve(R, C, X[~own], obs[~own], w[~own])
    assert ok[0]
    assert np.linalg.norm(C_ref - C) > 5e-3  # leaving it out matters
    assert np.linalg.norm(C + step[0, :3] - C_ref) < 0.1 * np.linalg.norm(C_ref - C)


def _marker_views(rng, shift, turn, n=30, noise_px=0.1):
    """A 16 cm marker on the wall x = 0 seen from ``n`` known poses, after moving by ``shift`` (m) and turning by
    ``turn`` (rad, about its normal)."""
    c0 = np.array([0.0, 0.0, 1.5])
    Q0 = np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])  # right, up, normal (+x)
    h = 0.08
    model = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    Rs, Cs = _camera_ring(rng, n, c0)
    Q1 = rotation_exp(turn * Q0[:, 2]) @ Q0
    X1 = c0 + shift + model @ Q1.T
    obs = np.array([project_ideal(K4, R, C, X1)[0] for R, C in zip(Rs, Cs)]) + rng.normal(0, noise_px, (n, 4, 2))
    cov = np.tile(np.diag([1e-8] * 3 + [1e-10] * 3), (n, 1, 1))
    return Rs, Cs, cov, obs, c0, Q0, model


def test_adjust_marker_finds_a_known_move_and_turn():
    rng = np.random.default_rng(5)
    shift = np.array([0.0, 0.03, -0.02])
    Rs, Cs, cov, obs, c0, Q0, model = _marker_views(rng, shift, np.radians(4.0))
    fit = adjust_marker(K4, Rs, Cs, cov, obs, c0, Q0, model, 0.1)
    sd = np.sqrt(np.diag(fit.covariance))
    assert np.all(np.abs(fit.delta[:3] - shift) < 4 * sd[:3] + 1e-5)
    assert abs(np.degrees(np.linalg.norm(fit.delta[3:])) - 4.0) < 0.2
    _, p = displacement_test(fit, np.zeros((6, 6)), np.diag([1e-6] * 3 + [1e-4] * 3))
    assert p < 1e-12


def test_the_displacement_test_keeps_its_false_alarm_rate():
    """A marker that did not move, seen with noise the covariance states: the p-values are uniform, so a 5 % test
    fires about 5 % of the time (over 200 seeded runs: 2-20 alarms)."""
    p_values = []
    for seed in range(200):
        rng = np.random.default_rng([seed, 7])
        Rs, Cs, cov, obs, c0, Q0, model = _marker_views(rng, np.zeros(3), 0.0, n=8, noise_px=0.5)
        fit = adjust_marker(K4, Rs, Cs, cov, obs, c0, Q0, model, 0.5)
        p_values.append(displacement_test(fit, np.zeros((6, 6)), np.zeros((6, 6)))[1])
    alarms = int(np.sum(np.array(p_values) < 0.05))
    assert 2 <= alarms <= 20, alarms


def test_a_wrong_detection_in_one_frame_is_dropped():
    rng = np.random.default_rng(6)
    Rs, Cs, cov, obs, c0, Q0, model = _marker_views(rng, np.zeros(3), 0.0)
    obs[3] += 25.0  # one frame's corners far off
    fit = adjust_marker(K4, Rs, Cs, cov, obs, c0, Q0, model, 0.1)
    assert not fit.used[3] and fit.used.sum() == len(obs) - 1
    assert np.linalg.norm(fit.delta[:3]) < 1e-3


# ------------------------------------------------------------------------------------------ rendered runs
N_FRAMES = 150


@pytest.fixture(scope="module")
def changed_run():
    """150 frames of the BC129 walk after the survey: one tag moved 8 cm, one 15 cm and turned 10 deg, one taken
    down, one put up, among the five tags the walk sees well; the map exact (no survey noise). The draw (seed 14)
    leaves other tags beside each moved one in enough frames for a verdict; where a walk never poses a frame
    without a marker, the check says ``insufficient`` (benchmarks/map_health.py counts how often)."""
    site, cam = bc129_site(), walk_camera()
    stamps, Rs, Cs = walk_poses(N_FRAMES, start_angle=np.pi)
    pool = well_seen(site, cam, Rs, Cs, min_frames=40)
    changes = change_site(site, np.random.default_rng(14), moves=((0.08, 0.0), (0.15, 10.0)), n_removed=1,
                          n_added=1, candidates=pool)
    frames = render_sequence(changes.world, cam, stamps, Rs, Cs, np.random.default_rng(12), room=bc129_room())
    return site, cam, changes, frames


def _evidence(frames, site, cam, full_every=15):
    from indoorpose.pipeline.marker_tracker import TrackerConfig
    from indoorpose.pipeline.track import TrackConfig, track_frames
    from indoorpose.readers.sources import MemorySource

    walk = MemorySource([f.image for f in frames], [f.stamp_s for f in frames])
    tracked = track_frames(walk, Localizer(site, cam, LocateConfig()),
                           TrackConfig(tracker=TrackerConfig(full_every=full_every)))
    return [evidence_from_result(t.result, cam, t.index, t.detection != "tracked") for t in tracked]


@pytest.mark.slow
def test_a_rendered_run_finds_what_changed(changed_run):
    site, cam, changes, frames = changed_run
    health = check_map(_evidence(frames, site, cam), site, cam)
    for key, now in changes.moved.items():
        h = health.get(*key)
        assert h.status == "moved", h
        err = float(np.linalg.norm(h.center_now - now.center))
        assert err < 0.01 and err < 3 * h.center_sigma_m + 0.002, (h, err)
        assert h.p_value < 1e-3
    for key in changes.removed:
        assert health.get(*key).status == "missing"
    for key, mk in changes.added.items():
        h = health.get(*key)
        assert h is not None and h.status == "new"
        assert np.linalg.norm(h.center_now - mk.center) < 0.01
    changed = set(changes.moved) | set(changes.removed)
    assert not [h for h in health.markers if (h.family, h.id) not in changed and h.status in ("moved", "missing")]
    # the updated map: moved and new markers where they are now, the removed one gone
    updated, why = health.updated_site(site)
    for key, now in changes.moved.items():
        assert np.linalg.norm(updated.get(*key).center - now.center) < 0.01 and "moved" in why[key]
    assert all(updated.get(*key) is None for key in changes.removed)
    assert all(updated.get(*key) is not None for key in changes.added)


def test_a_run_where_the_map_is_right_reports_no_change(changed_run):
    site, cam, _, frames = changed_run
    world = site  # render the room as surveyed
    stamps, Rs, Cs = walk_poses(60, start_angle=np.pi)
    same = render_sequence(world, cam, stamps, Rs, Cs, np.random.default_rng(13), room=bc129_room())
    health = check_map(_evidence(same, site, cam, full_every=1), site, cam)
    assert health.frames_located == 60
    assert set(health.counts()) and not health.by_status("moved") and not health.by_status("missing")
    assert not health.by_status("new")
    assert len(health.by_status("ok")) >= 5


def test_one_frame_is_insufficient_evidence_never_a_move(changed_run):
    site, cam, changes, frames = changed_run
    health = check_map(_evidence(frames[:1], site, cam), site, cam)
    assert health.frames == 1
    assert {h.status for h in health.markers} <= {"insufficient", "unseen"}


def test_a_map_without_the_runs_markers_is_a_clear_error(changed_run, tmp_path, capsys):
    site, cam, _, frames = changed_run
    other = SiteMap(list(bc129_site(family="aruco_6x6_250")), name="another site")
    with pytest.raises(ValueError, match="none of the 3 frames has a pose against the map"):
        check_map(_evidence(frames[:3], other, cam), other, cam)


def test_survey_noise_is_the_same_for_a_marker_in_both_maps():
    site = bc129_site()
    a = survey_noise(site, 0.002, 3)
    b = survey_noise(SiteMap(list(site)[5:]), 0.002, 3)
    m = list(site)[7]
    np.testing.assert_array_equal(a.get(*m.key).center, b.get(*m.key).center)
    d = np.linalg.norm(np.array([x.center for x in a]) - np.array([x.center for x in site]), axis=1)
    assert 0.0005 < np.median(d) < 0.003  # centre error of four 2 mm corners: ~1 mm per axis


# ------------------------------------------------------------------------------------------ the commands
@pytest.fixture(scope="module")
def run_files(changed_run, tmp_path_factory):
    site, cam, changes, frames = changed_run
    tmp = tmp_path_factory.mktemp("maphealth")
    site.save(tmp / "site.yaml")
    cam.save(tmp / "cam.yaml")
    (tmp / "frames").mkdir()
    for f in frames:
        cv2.imwrite(str(tmp / "frames" / f"{1000 + f.stamp_s:.6f}.png"), f.image)
    # the tracked records every test of the module reads (written here, so that no test depends on another's run)
    import contextlib
    import io

    common = ["--map", str(tmp / "site.yaml"), "--camera", str(tmp / "cam.yaml")]
    argv = ["track", str(tmp / "frames"), *common, "--out", str(tmp / "run.jsonl"), "--map-health",
            str(tmp / "live.json"), "--quiet"]
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert main(argv) == 0
    (tmp / "track.err").write_text(err.getvalue())
    (tmp / "track.argv").write_text("\n".join(argv))
    return tmp


def test_track_map_health_and_map_check_of_its_records_agree(changed_run, run_files, capsys, figures):
    site, cam, changes, _ = changed_run
    t = run_files
    common = ["--map", str(t / "site.yaml"), "--camera", str(t / "cam.yaml")]
    # the records and live.json come from one `track --map-health` run (made by run_files for every test here)
    assert "--map-health" in (t / "track.argv").read_text().split("\n")
    assert "map check: 150 frames" in (t / "track.err").read_text()
    live = json.loads((t / "live.json").read_text())
    assert main(["map", "check", str(t / "run.jsonl"), *common, "--report", str(t / "later.json"),
                 "--out", str(t / "updated.yaml"), "--plot", str(t / "plan.png"), "--quiet"]) == 0
    out = capsys.readouterr().out
    later = json.loads((t / "later.json").read_text())
    status = {(m["family"], m["id"]): m["status"] for m in later["markers"]}
    assert status == {(m["family"], m["id"]): m["status"] for m in live["markers"]}
    for key in changes.moved:
        assert status[key] == "moved" and f"{key[1]}" in out
    assert later["frames"] == 150 and set(later["markers"][0]) >= {
        "family", "id", "status", "frames_seen", "frames_in_view", "displacement_m", "center_map", "center_now",
        "center_sigma_m", "p_value"}
    text = (t / "updated.yaml").read_text()
    assert text.count("\n  # moved ") == len(changes.moved) and "missing: left out" in text
    updated = SiteMap.load(t / "updated.yaml")
    assert len(updated) == len(site) - len(changes.removed) + len(changes.added)
    ax = figures.named("plan.png").axes[0]
    assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "y [m]"
    figures.check()
    # the map itself is never the output
    assert main(["map", "check", str(t / "run.jsonl"), *common, "--out", str(t / "site.yaml")]) == 2


def test_map_check_on_a_photo_folder_locates_each_photo(changed_run, run_files, tmp_path, capsys):
    """A folder of photos (``locate``'s input): each searched in full; the move is found from 30 of them; a truncated
    photo among them is named and skipped."""
    site, cam, changes, frames = changed_run
    photos = tmp_path / "photos"
    photos.mkdir()
    for f in frames[::5]:
        cv2.imwrite(str(photos / f"p{f.index:03d}.png"), f.image)
    (photos / "p999.png").write_bytes((photos / "p000.png").read_bytes()[:400])  # a truncated photo
    t = run_files
    assert main(["map", "check", str(photos), "--map", str(t / "site.yaml"), "--camera", str(t / "cam.yaml"),
                 "--report", str(tmp_path / "h.json"), "--quiet"]) == 0
    assert "p999.png): failed: " in capsys.readouterr().err  # named and skipped
    h = json.loads((tmp_path / "h.json").read_text())
    assert h["frames"] == 31 and 20 <= h["frames_located"] <= 30  # the truncated one never located
    big = next(k for k, m in changes.moved.items() if np.linalg.norm(m.center - site.get(*k).center) > 0.1)
    assert next(m for m in h["markers"] if (m["family"], m["id"]) == big)["status"] == "moved"


def test_map_check_refuses_a_record_without_detections(run_files, tmp_path, capsys):
    t = run_files
    rec = json.loads((t / "run.jsonl").read_text().splitlines()[0])
    del rec["detections"]
    (tmp_path / "old.jsonl").write_text(json.dumps(rec) + "\n")
    assert main(["map", "check", str(tmp_path / "old.jsonl"), "--map", str(t / "site.yaml"), "--camera",
                 str(t / "cam.yaml")]) == 2
    assert "old.jsonl: line 1: no 'detections'" in capsys.readouterr().err


def test_config_refuses_nonsense():
    with pytest.raises(ValueError, match="alpha"):
        MapCheckConfig(alpha=0.0)
    with pytest.raises(ValueError, match="min_frames"):
        MapCheckConfig(min_frames=1)


@pytest.mark.parametrize("argv, field, value", [
    (["--alpha", "0.01"], "alpha", 0.01), (["--map-sigma", "0.005"], "map_sigma_m", 0.005),
    (["--size", "0.2"], "new_size_m", 0.2)])
def test_map_check_options_set_their_fields(argv, field, value):
    from indoorpose.cli.main import build_parser
    from indoorpose.cli.map_parser import map_check_config

    base = ["map", "check", "run.jsonl", "--map", "site.yaml"]
    default, changed = (map_check_config(build_parser().parse_args(base + a)) for a in ([], argv))
    assert getattr(changed, field) == value != getattr(default, field)
    diff = {f for f in ("alpha", "map_sigma_m", "new_size_m", "suspect_alpha")
            if getattr(changed, f) != getattr(default, f)}
    assert diff == {field} | ({"suspect_alpha"} if field == "alpha" else set())


def test_map_check_refuses_a_method_without_pose_covariance(run_files, capsys):
    t = run_files
    assert main(["map", "check", str(t / "frames"), "--map", str(t / "site.yaml"), "--camera", str(t / "cam.yaml"),
                 "--method", "srls"]) == 2
    assert "--method srls: the map check needs the resection's poses" in capsys.readouterr().err


def test_records_posed_against_another_map_are_refused_not_called_missing(run_files, tmp_path, capsys):
    """A track run's records checked against a map that does not hold the markers they were posed with: a clear
    error naming them, not a table of false 'missing' markers."""
    t = run_files
    bc129_site(family="aruco_6x6_250").save(tmp_path / "other.yaml")
    assert main(["map", "check", str(t / "run.jsonl"), "--map", str(tmp_path / "other.yaml"), "--camera",
                 str(t / "cam.yaml")]) == 2
    err = capsys.readouterr().err
    assert "poses were computed with" in err and "apriltag_36h11" in err and "missing" not in err


@pytest.mark.slow
def test_map_check_all_full_every_and_topic_change_what_they_should(changed_run, run_files, tmp_path, capsys):
    """``--all`` lists the ok markers too; ``--full-every 15`` tracks between keyframes (a marker the map does not
    hold is then found on keyframes only); ``--topic`` picks a bag's image topic (a bag's CameraInfo is the
    camera)."""
    from indoorpose.sim.recordings import write_ros2_bag

    site, cam, changes, frames = changed_run
    t = run_files
    common = ["--map", str(t / "site.yaml"), "--camera", str(t / "cam.yaml"), "--quiet"]
    assert main(["map", "check", str(t / "frames"), *common, "--report", str(tmp_path / "full.json")]) == 0
    short = capsys.readouterr().out
    assert main(["map", "check", str(t / "frames"), *common, "--all", "--full-every", "15",
                 "--report", str(tmp_path / "tracked.json")]) == 0
    listed = capsys.readouterr().out
    assert " ok " not in short and " ok " in listed and " unseen " in listed
    added = next(iter(changes.added))
    seen = {n: next(m["frames_seen"] for m in json.loads((tmp_path / f"{n}.json").read_text())["markers"]
                    if (m["family"], m["id"]) == added) for n in ("full", "tracked")}
    assert seen["tracked"] < seen["full"] // 2 and seen["tracked"] >= 3
    bag = write_ros2_bag(tmp_path / "bag", [f.image for f in frames], [1000 + f.stamp_s for f in frames],
                         topic="/cam/image_raw", camera=cam)
    assert main(["map", "check", str(bag), "--map", str(t / "site.yaml"), "--topic", "/cam/image_raw",
                 "--report", str(tmp_path / "bag.json"), "--quiet"]) == 0
    from_bag = json.loads((tmp_path / "bag.json").read_text())
    assert from_bag["frames"] == len(frames)
    for key in changes.moved:
        assert next(m for m in from_bag["markers"] if (m["family"], m["id"]) == key)["status"] == "moved"
    assert main(["map", "check", str(bag), "--map", str(t / "site.yaml"), "--topic", "/nope", "--quiet"]) == 2
    assert "/nope" in capsys.readouterr().err
