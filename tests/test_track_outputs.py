"""indoorpose.track_outputs: the sinks a run's options choose, and a run into them (the same frames as the
pipeline alone)."""

import json

import numpy as np
import pytest

from indoorpose.localization.localize import Localizer
from indoorpose.pipeline.track import JsonLinesOut, TrackConfig, TrajectoryWriter, track_frames
from indoorpose.readers.sources import open_source
from indoorpose.sim import Renderer, RenderOptions, bc129_site, look_at, seed002_camera
from indoorpose.track_outputs import TrackOutputs, open_sinks, pose_writer
from indoorpose.trajectories import read_tum


@pytest.fixture(scope="module")
def frames_dir(tmp_path_factory):
    import cv2

    site, cam = bc129_site(), seed002_camera()
    d = tmp_path_factory.mktemp("frames")
    ren = Renderer(site, cam, RenderOptions(noise_std=1.0, blur_sigma=0.4))
    rng = np.random.default_rng(5)
    for k in range(3):
        S = np.array([2.5 + 0.3 * k, 3.3, 1.6])
        cv2.imwrite(str(d / f"f{k}.png"), ren.render(look_at(S, [0.0, 3.3, 1.6]), S, rng).image)
    return site, cam, d


def test_no_out_is_json_lines_to_the_stream_given_and_nothing_else_is_opened(frames_dir):
    site, cam, _ = frames_dir
    lines = []
    sinks = open_sinks(TrackOutputs(), site, cam, print_line=lines.append)
    assert isinstance(sinks.writer, JsonLinesOut) and sinks.primary is None
    assert sinks.foxglove is None and sinks.rerun is None and sinks.map_health is None
    assert sinks.all() == [sinks.writer]


def test_a_run_into_the_sinks_writes_what_the_pipeline_gives(frames_dir, tmp_path):
    site, cam, d = frames_dir
    loc = Localizer(site, cam)
    alone = list(track_frames(open_source(str(d), None, 10.0), loc, TrackConfig()))
    assert [tf.result.status for tf in alone] == ["ok"] * 3
    direct = [tf.result.camera_center for tf in alone]
    out = tmp_path / "run.tum"
    sinks = open_sinks(TrackOutputs(out=str(out)), site, cam)
    assert isinstance(sinks.writer, TrajectoryWriter) and sinks.primary is sinks.writer
    job = sinks.tracking_run(open_source(str(d), None, 10.0), loc, TrackConfig())
    job.run()
    assert job.complete and job.frames == 3
    track = read_tum(out)
    np.testing.assert_allclose(track.positions, np.array(direct), atol=0.5e-6 + 1e-12)  # TUM: 6 decimals, rounded
    # JSON lines: one record per frame, to the stream given
    lines = []
    open_sinks(TrackOutputs(), site, cam, print_line=lines.append).tracking_run(
        open_source(str(d), None, 10.0), loc, TrackConfig()).run()
    records = [json.loads(x) for x in lines]
    assert len(records) == 3 and all(r["status"] == "ok" for r in records)
    np.testing.assert_allclose([r["camera_center"] for r in records], direct, atol=0.5e-6 + 1e-12)  # micrometres


def test_the_format_comes_from_the_suffix_or_the_option_and_a_bad_one_is_refused():
    assert TrackOutputs(out="a.csv").format == "csv"
    assert TrackOutputs(out="a.txt").format == "tum"
    assert TrackOutputs(out="folder", out_format="bag").format == "bag"
    assert TrackOutputs().format is None
    with pytest.raises(ValueError, match="cannot tell the format"):
        TrackOutputs(out="a.xyz")
    with pytest.raises(ValueError, match="--bag-images needs a bag"):
        TrackOutputs(out="a.tum", bag_images=True)
    assert TrackOutputs(foxglove_mcap="v.mcap").foxglove and not TrackOutputs().foxglove


def test_pose_writer_chooses_the_bag_writer_for_a_bag_and_refuses_to_replace_an_input(frames_dir, tmp_path):
    pytest.importorskip("rosbags")
    from indoorpose._io.errors import FileFormatError
    from indoorpose.outputs.pose_bag import PoseBagWriter

    site, cam, _ = frames_dir
    bag = pose_writer(tmp_path / "run.mcap", "bag", site, cam)
    assert isinstance(bag, PoseBagWriter)
    bag.discard()
    assert not (tmp_path / "run.mcap").exists()
    src = tmp_path / "in.tum"
    src.write_text("# an input\n")
    with pytest.raises((FileFormatError, ValueError), match="in.tum"):
        pose_writer(src, "tum", site, cam, inputs=[str(src)])
    assert src.read_text() == "# an input\n"
