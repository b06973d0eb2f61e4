"""Image publish -> pose receive through ``indoorpose ros2 node`` over DDS (loopback), beside the time ``track``'s
pipeline takes per frame on the same frames in the same run; and the node's memory over the run.

    python benchmarks/ros2_latency.py [--minutes 1] [--frames 300] [--fps 30] [--json OUT]

Frames: ``simulate walk``'s room BC129 rendered at 1280x720, published as ``sensor_msgs/Image`` (mono8) at ``--fps``,
looping over the rendered walk with increasing stamps. The node runs as a separate process (``--loopback``, its own
domain); this process publishes and subscribes. The latency of a frame is the wall time from its publication to the
arrival of its pose (matched by stamp); frames the node drops (it takes the newest) have no pose and no latency and
are counted. The baseline is :class:`~indoorpose.pipeline.track.TrackingRun` (the pipeline of ``indoorpose track``) over
the
same frames in memory in this process, no sink: the tracking alone; beside it, the same over a ROS 2 bag of the
frames (reading and decoding included, as ``indoorpose track BAG`` runs). Target: median latency <= 1.2 x the
baseline's median; memory flat.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _util import parser, single_core, table, write_json  # noqa: E402


def _rss_mb(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return float("nan")


def main() -> int:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=1.0, help="how long the node runs (default 1)")
    p.add_argument("--frames", type=int, default=300, help="frames rendered (looped; default 300)")
    p.add_argument("--fps", type=float, default=30.0)
    args = p.parse_args()
    single_core()
    from indoorpose.dds.bus import Bus
    from indoorpose.dds.qos import SENSOR_DATA, QosProfile
    from indoorpose.localization.localize import Localizer
    from indoorpose.pipeline.track import TrackingRun
    from indoorpose.readers.sources import Frame, FrameSource
    from indoorpose.sim.sequences import bc129_walk

    site, cam, frames = bc129_walk(args.frames, np.random.default_rng(0), scale=1280 / 1296, fps=args.fps)
    images = [f.image for f in frames]
    h, w = images[0].shape
    print(f"rendered {len(images)} frames of {w}x{h}", file=sys.stderr)

    class Memory(FrameSource):
        def __iter__(self):
            for i, img in enumerate(images):
                yield Frame(i, i / args.fps, img, f"#{i}")

    # the baseline: track's pipeline on the same frames, the time per frame
    times = []
    last = [0.0]

    def on_frame(tf) -> None:
        now = time.perf_counter()
        times.append(now - last[0])
        last[0] = now

    loc = Localizer(site, cam)
    loc.warm_up()
    last[0] = time.perf_counter()
    TrackingRun(Memory(), loc, on_frame=on_frame).run()
    base = np.array(times) * 1e3

    # what `indoorpose track BAG` does on a recording of the same frames: read, decode, track (read ahead)
    from indoorpose.readers.frame_readers import ReadAhead
    from indoorpose.readers.sources import BagSource
    from indoorpose.sim.recordings import BAG_TOPIC, write_ros2_bag

    work = Path(tempfile.mkdtemp(prefix="ros2_latency."))
    write_ros2_bag(work / "bag", images, [1_700_000_000 + i / args.fps for i in range(len(images))])
    times.clear()
    loc = Localizer(site, cam)
    loc.warm_up()
    last[0] = time.perf_counter()
    TrackingRun(ReadAhead(BagSource(work / "bag", BAG_TOPIC)), loc, on_frame=on_frame).run()
    bag = np.array(times[1:]) * 1e3  # the first includes opening the bag

    site.save(work / "site.yaml")
    cam.save(work / "camera.yaml")
    domain = str(100 + os.getpid() % 100)
    duration = args.minutes * 60
    node = subprocess.Popen([sys.executable, "-m", "indoorpose", "ros2", "node", "--map", str(work / "site.yaml"),
                             "--camera", str(work / "camera.yaml"), "--duration", str(duration + 3), "--loopback",
                             "--domain", domain], stderr=subprocess.PIPE, text=True)
    bus = Bus(domain, loopback=True)
    ts = bus.types.typestore.types
    pub = bus.publisher("/camera/image_raw", "sensor_msgs/msg/Image", SENSOR_DATA)
    poses = bus.subscription("/indoorpose/pose", "geometry_msgs/msg/PoseWithCovarianceStamped",
                             QosProfile("reliable", "volatile", 1000))
    end = time.monotonic() + 20
    while (not pub.matched() or not poses.matched()) and time.monotonic() < end:
        time.sleep(0.1)
    time.sleep(1.0)
    sent: dict[int, float] = {}
    latency = []
    memory = [(0.0, _rss_mb(node.pid))]
    t0 = time.monotonic()
    k = 0
    Header, Time, Image = ts["std_msgs/msg/Header"], ts["builtin_interfaces/msg/Time"], ts["sensor_msgs/msg/Image"]
    next_mem = 10.0
    while time.monotonic() - t0 < duration:
        due = t0 + k / args.fps
        while time.monotonic() < due:
            for r in poses.take(timeout_s=max(min(due - time.monotonic(), 0.005), 0.0)):
                st = r.msg.header.stamp
                key = st.sec * 10**9 + st.nanosec
                if key in sent:
                    latency.append((time.perf_counter() - sent.pop(key)) * 1e3)
        img = images[k % len(images)]
        stamp_ns = 1_700_000_000 * 10**9 + int(k * 1e9 / args.fps)
        msg = Image(header=Header(stamp=Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
                                  frame_id="camera_optical_frame"),
                    height=h, width=w, encoding="mono8", is_bigendian=0, step=w, data=img.ravel())
        sent[stamp_ns] = time.perf_counter()
        pub.publish(msg)
        k += 1
        if time.monotonic() - t0 >= next_mem:
            memory.append((time.monotonic() - t0, _rss_mb(node.pid)))
            next_mem += 10.0
    memory.append((time.monotonic() - t0, _rss_mb(node.pid)))
    drain_end = time.monotonic() + 2
    while time.monotonic() < drain_end:
        for r in poses.take(timeout_s=0.05):
            st = r.msg.header.stamp
            key = st.sec * 10**9 + st.nanosec
            if key in sent:
                latency.append((time.perf_counter() - sent.pop(key)) * 1e3)
    _, err = node.communicate(timeout=60)
    lat = np.array(latency)
    ratio = np.median(lat) / np.median(base)
    ratio_bag = np.median(lat) / np.median(bag)
    rows = [["track pipeline, frames in memory (baseline)", len(base), f"{np.median(base):.1f}",
             f"{np.percentile(base, 99):.1f}", "1.00", f"{np.median(base) / np.median(bag):.2f}"],
            ["indoorpose track on a ROS 2 bag of them", len(bag), f"{np.median(bag):.1f}",
             f"{np.percentile(bag, 99):.1f}", f"{np.median(bag) / np.median(base):.2f}", "1.00"],
            ["ros2 node: publish -> pose received", len(lat), f"{np.median(lat):.1f}", f"{np.percentile(lat, 99):.1f}",
             f"{ratio:.2f}", f"{ratio_bag:.2f}"]]
    print(table(["per frame", "frames", "median ms", "p99 ms", "/ in memory", "/ track on a bag"], rows))
    print(f"published {k} frames at {args.fps:g} fps over {duration:.0f} s; {len(lat)} poses back, {len(sent)} frames "
          f"dropped or lost")
    mem = np.array(memory)
    steady = mem[mem[:, 0] >= 10.0]  # after the first 10 s (buffers made, caches filled)
    slope = np.polyfit(steady[:, 0], steady[:, 1], 1)[0] * 60 if len(steady) > 2 else float("nan")
    print(f"node memory (RSS): {mem[0, 1]:.0f} MB at the start, {mem[1, 1] if len(mem) > 1 else float('nan'):.0f} MB "
          f"after 10 s, {mem[-1, 1]:.0f} MB at the end; trend after 10 s {slope:+.2f} MB/min")
    for line in err.splitlines():
        if "frames received" in line or "pose published" in line:
            print("node: " + line)
    write_json(args.json, {"baseline_ms": base.tolist(), "track_bag_ms": bag.tolist(), "latency_ms": lat.tolist(),
                           "memory_mb": mem.tolist(), "published": k, "ratio_median": float(ratio),
                           "ratio_median_bag": float(ratio_bag), "fps": args.fps, "size": [w, h]})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
