"""``track --foxglove``: a WebSocket client on localhost connects, subscribes and decodes what one frame produces
(protobuf through the schemas the server advertises); the MCAP recording has the same channels; a port in use is a
clear error; nothing is built for channels nobody watches."""

import asyncio
import base64
import json
import socket
import struct

import cv2
import numpy as np
import pytest

pytest.importorskip("foxglove", reason="the foxglove extra")
websockets = pytest.importorskip("websockets", reason="a test dependency")
pytest.importorskip("google.protobuf", reason="a test dependency")

from indoorpose.cli.main import main  # noqa: E402
from indoorpose.localization.localize import Localizer  # noqa: E402
from indoorpose.outputs.foxglove_view import FOXGLOVE_TOPICS, FoxgloveView  # noqa: E402
from indoorpose.pipeline.track import TrackedFrame  # noqa: E402


def _decoder(channel: dict):
    """A function bytes -> message for an advertised channel (protobuf from its FileDescriptorSet, or JSON)."""
    if channel["encoding"] == "json":
        return lambda b: json.loads(b)
    if channel["encoding"] == "cdr":  # a ROS 2 message: decoded by rosbags, an independent decoder
        from rosbags.typesys import Stores, get_typestore

        store = get_typestore(Stores.ROS2_HUMBLE)
        assert channel["schemaEncoding"] == "ros2msg"
        return lambda b: store.deserialize_cdr(bytes(b), channel["schemaName"])
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))
    return cls.FromString


async def _watch(port: int, on_subscribed, seconds: float = 1.5) -> dict:
    """Connect, subscribe to every channel, call ``on_subscribed()``, and collect the decoded messages by topic."""
    out: dict = {}
    channels: dict = {}
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"]) as ws:
        loop = asyncio.get_running_loop()
        end = None
        while end is None or loop.time() < end:
            try:
                msg = await asyncio.wait_for(ws.recv(), 0.2)
            except asyncio.TimeoutError:
                continue
            except websockets.ConnectionClosed:  # the run ended and closed its server
                break
            if isinstance(msg, str):
                d = json.loads(msg)
                if d["op"] == "advertise":
                    for c in d["channels"]:
                        channels[c["id"]] = c
                    if len(channels) == len(FOXGLOVE_TOPICS) and end is None:
                        subs = [{"id": i, "channelId": cid} for i, cid in enumerate(channels)]
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                        await asyncio.sleep(0.3)
                        on_subscribed()
                        end = loop.time() + seconds
            else:
                op, sub, log_ns = struct.unpack_from("<BIQ", msg)
                assert op == 1  # message data
                c = channels[list(channels)[sub]]
                out.setdefault(c["topic"], []).append((log_ns, _decoder(c)(msg[13:])))
    return out


@pytest.fixture(scope="module")
def located(bc129_view):
    site, cam, view = bc129_view
    res = Localizer(site, cam).locate(view.image)
    assert res.ok
    return site, cam, view, TrackedFrame(7, 1700000000.25, "f7", res)


def test_a_client_receives_and_decodes_what_a_frame_produces(located, tmp_path):
    site, cam, view, tf = located
    fox = FoxgloveView(site, cam, port=0, mcap=tmp_path / "rec.mcap")
    try:
        got = asyncio.run(_watch(fox.port, lambda: fox.log(tf, view.image, 0.025)))
    finally:
        fox.close()
    assert set(got) == set(FOXGLOVE_TOPICS)
    assert all(ns == 1700000000250000000 for msgs in got.values() for ns, _ in msgs)
    (_, scene), = got["/indoorpose/map"]
    assert len(scene.entities) == len(site) and scene.entities[0].frame_id == "map"
    m0 = list(site)[0]
    np.testing.assert_allclose([scene.entities[0].cubes[0].pose.position.x, scene.entities[0].cubes[0].pose.position.y,
                                scene.entities[0].cubes[0].pose.position.z], m0.center, atol=1e-9)
    (_, tfm), = got["/tf"]  # tf2_msgs/TFMessage, as in the bags: map -> the optical frame (no robot file)
    (tr,) = tfm.transforms
    assert (tr.header.frame_id, tr.child_frame_id) == ("map", "camera_optical_frame")
    C = tf.result.camera_center
    tt = tr.transform.translation
    np.testing.assert_allclose([tt.x, tt.y, tt.z], C, atol=1e-9)
    (_, pose), = got["/indoorpose/pose"]  # geometry_msgs/PoseWithCovarianceStamped, as in the bags
    st = pose.header.stamp
    assert pose.header.frame_id == "map" and st.sec == 1700000000 and st.nanosec == 250000000
    np.testing.assert_allclose(np.asarray(pose.pose.covariance).reshape(6, 6)[:3, :3],
                               tf.result.pose_covariance()[:3, :3], rtol=1e-12)
    (_, img), = got["/indoorpose/image"]
    assert img.format == "jpeg"
    decoded = cv2.imdecode(np.frombuffer(img.data, np.uint8), cv2.IMREAD_UNCHANGED)
    assert decoded.shape == view.image.shape[:2] and np.abs(decoded.astype(float) - view.image).mean() < 3
    (_, ann), = got["/indoorpose/detections"]
    assert len(ann.points) == len(tf.result.detections) > 0
    np.testing.assert_allclose([[p.x, p.y] for p in ann.points[0].points], tf.result.detections[0].corners, atol=1e-4)
    (_, cal), = got["/indoorpose/calibration"]
    np.testing.assert_allclose(np.array(cal.K).reshape(3, 3), cam.K)
    (_, health), = got["/indoorpose/health"]
    assert health["located"] and health["frame"] == 7 and health["frame_ms"] == pytest.approx(25.0)
    assert health["markers_used"] == sum(m.used for m in tf.result.markers) and health["sigma0_px"] > 0
    (_, cams), = got["/indoorpose/camera"]
    assert {e.id for e in cams.entities} == {"frustum", "path"}
    # the recording has the same channels, one message each
    from mcap.reader import make_reader

    with open(tmp_path / "rec.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    counts = {c.topic: summary.statistics.channel_message_counts[i] for i, c in summary.channels.items()}
    assert counts == {t: 1 for t in FOXGLOVE_TOPICS}


def test_nothing_is_built_for_channels_nobody_watches(located, monkeypatch):
    site, cam, view, tf = located
    import indoorpose.outputs.foxglove_view as fv

    def no_encoding(*a, **k):
        raise AssertionError("encoded an image nobody watches")

    monkeypatch.setattr(fv.cv2, "imencode", no_encoding)
    fox = FoxgloveView(site, cam, port=0)
    try:
        fox.log(tf, view.image, 0.01)
    finally:
        fox.close()
    assert fox.n_logged == 1


def test_a_port_in_use_is_a_clear_error(located, walk_frames, capsys):
    site, cam, _, _ = located
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(ValueError, match=f"--port {port}: the address 127.0.0.1:{port} is in use"):
            FoxgloveView(site, cam, port=port)
        w = walk_frames
        assert main(["track", str(w / "frames"), "--map", str(w / "site.yaml"), "--camera", str(w / "camera.yaml"),
                     "--foxglove", "--port", str(port), "--quiet"]) == 2
        assert "is in use" in capsys.readouterr().err
    assert main(["track", str(w / "frames"), "--map", str(w / "site.yaml"), "--camera", str(w / "camera.yaml"),
                 "--port", "9000"]) == 2
    assert "add --foxglove" in capsys.readouterr().err


@pytest.fixture(scope="module")
def walk_frames(tmp_path_factory):
    out = tmp_path_factory.mktemp("foxwalk")
    assert main(["simulate", "walk", "--out", str(out), "--frames", "6", "--quiet"]) == 0
    return out


def test_track_records_the_foxglove_channels(walk_frames, tmp_path, capsys):
    from mcap.reader import make_reader

    w = walk_frames
    rec = tmp_path / "live.mcap"
    assert main(["track", str(w / "frames"), "--map", str(w / "site.yaml"), "--camera", str(w / "camera.yaml"),
                 "--foxglove", "--port", "0", "--foxglove-host", "127.0.0.1", "--foxglove-mcap", str(rec),
                 "--quiet", "--out", str(tmp_path / "t.tum")]) == 0
    err = capsys.readouterr().err
    assert "Foxglove: open ws://127.0.0.1:" in err
    with open(rec, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        counts = {c.topic: summary.statistics.channel_message_counts[i] for i, c in summary.channels.items()}
        health = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/indoorpose/health"])]
    assert counts["/indoorpose/image"] == counts["/indoorpose/health"] == 6 and counts["/indoorpose/map"] == 1
    assert [h["frame"] for h in health] == list(range(6)) and all(h["frame_ms"] > 0 for h in health)
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_foxglove_wait_holds_a_replay_until_a_viewer_subscribes(walk_frames, tmp_path, capsys):
    import threading
    import time

    w = walk_frames
    with socket.socket() as s:  # a free port
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    args = ["track", str(w / "frames"), "--map", str(w / "site.yaml"), "--camera", str(w / "camera.yaml"),
            "--foxglove", "--port", str(port), "--quiet", "--out", str(tmp_path / "t.tum")]
    t0 = time.perf_counter()
    assert main([*args, "--foxglove-wait", "0.5"]) == 0  # nobody comes: it starts after the wait
    err = capsys.readouterr().err
    assert "waiting up to 0.5 s for a Foxglove viewer" in err and "no viewer after 0.5 s; starting" in err
    assert time.perf_counter() - t0 >= 0.5
    got: dict = {}

    def viewer():
        time.sleep(1.0)  # the server is up by then
        got.update(asyncio.run(_watch(port, lambda: None, seconds=3.0)))

    thread = threading.Thread(target=viewer)
    thread.start()
    assert main([*args, "--foxglove-wait", "60"]) == 0
    thread.join()
    err = capsys.readouterr().err
    assert "a viewer connected; starting" in err
    # the viewer saw the whole replay: every frame's health message
    assert len(got["/indoorpose/health"]) == 6
    assert main([*args[:6], "--out", str(tmp_path / "u.tum"), "--foxglove-wait", "1"]) == 2
    assert "--foxglove-wait waits for a Foxglove viewer: add --foxglove" in capsys.readouterr().err
