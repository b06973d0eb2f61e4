"""``indoorpose kernels``: after it, a run compiles nothing; before it, a run says that it compiles."""

import os
import subprocess
import sys

import pytest

from indoorpose.cli.main import main
from indoorpose.kernels import on_first_compile

#: after ``indoorpose kernels``, paths the command's own small problems do not take: a track over rendered frames,
#: a read-only frame, LIDAR AMCL at the default settings, the seed's omniview filter, a weighted range fix; every
#: compilation is noted
PROBE = """
import sys
import numpy as np
from indoorpose.kernels import on_first_compile, use_compiled_kernels
use_compiled_kernels()
compiled = []
on_first_compile(compiled.append)
from indoorpose.cli.main import main
assert main(["track", sys.argv[1] + "/frames", "--map", sys.argv[1] + "/site.yaml", "--camera",
             sys.argv[1] + "/camera.yaml", "--out", sys.argv[2], "--quiet"]) == 0
import cv2
from pathlib import Path
from indoorpose.camera import Camera
from indoorpose.localization.localize import Localizer
from indoorpose.sitemap import SiteMap
frame = cv2.imread(str(sorted(Path(sys.argv[1], "frames").iterdir())[1]), cv2.IMREAD_GRAYSCALE)
frame.flags.writeable = False  # as a ROS 2 message's buffer
assert Localizer(SiteMap.load(sys.argv[1] + "/site.yaml"), Camera.load(sys.argv[1] + "/camera.yaml")).locate(frame).ok
from indoorpose.filters.lidar import LidarMCL, LidarMCLConfig
from indoorpose.filters.occupancy import Lidar2D, office_map
rng = np.random.default_rng(3)
grid = office_map(rng)
mcl = LidarMCL(grid, LidarMCLConfig(), np.random.default_rng(4))
mcl.init_pose(np.array([10.0, 5.0, 1.0]), np.diag([0.5, 0.5, 0.1]))
for k in range(3):
    mcl.predict(np.array([0.1 * k, 0.0, 0.0]), np.array([0.1 * k + 0.1, 0.0, 0.02]))
    mcl.update(Lidar2D().scan(grid, np.array([10.0, 5.0, 1.0]), rng))
from indoorpose.filters.appearance import ReferenceGraph
from indoorpose.filters.omniview import MCLConfig, OmniviewMCL
poses = np.column_stack([rng.uniform(0, 20, 500), rng.uniform(0, 9, 500), rng.uniform(-3, 3, 500)])
graph = ReferenceGraph(poses, rng.uniform(0, 1, (500, 16, 3)))
for cfg in (MCLConfig.seed_filter(), MCLConfig(exact_rotation=True)):
    f = OmniviewMCL(graph, cfg, np.random.default_rng(5))
    for k in range(9):
        f.step(np.zeros(3), np.array([0.2 * k, 0.0, 0.0]), rng.uniform(0, 1, (16, 3)))
from indoorpose.solvers.ranging import srls
anchors = rng.uniform(0, 8, (7, 3))
srls(anchors, np.linalg.norm(anchors - 4.0, axis=1), weights=np.linspace(0.5, 1.0, 7))
print("compiled:", compiled)
"""


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    out = tmp_path_factory.mktemp("walk")
    assert main(["simulate", "walk", "--out", str(out), "--frames", "4", "--quiet"]) == 0
    return out


def test_on_first_compile_tells_once_and_not_for_a_cached_kernel(tmp_path):
    script = """
import numba
from indoorpose.kernels import on_first_compile
told = []
on_first_compile(told.append)
@numba.njit(cache=True)
def twice(x):
    return 2 * x
@numba.njit(cache=True)
def thrice(x):
    return 3 * x
twice(1.0); thrice(1.0); twice(2)
print(told)
"""
    (tmp_path / "probe_kernels.py").write_text(script)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    run = [sys.executable, str(tmp_path / "probe_kernels.py")]
    first = subprocess.run(run, capture_output=True, text=True, check=True, env=env, cwd=tmp_path)
    assert first.stdout.strip() == "['__main__.twice']"  # once, though three signatures were compiled
    again = subprocess.run(run, capture_output=True, text=True, check=True, env=env, cwd=tmp_path)
    assert again.stdout.strip() == "[]"  # all three from the cache


def test_on_first_compile_is_silent_in_a_process_that_compiles_nothing():
    told = []
    on_first_compile(told.append)
    assert told == []


@pytest.mark.slow
def test_a_run_after_the_kernels_command_compiles_nothing_and_a_cold_run_says_it_compiles(walk, tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    cold = subprocess.run([sys.executable, "-m", "indoorpose", "track", str(walk / "frames"), "--map",
                           str(walk / "site.yaml"), "--camera", str(walk / "camera.yaml"), "--out",
                           str(tmp_path / "cold.tum"), "--quiet"], capture_output=True, text=True, env=env)
    assert cold.returncode == 0, cold.stderr
    assert "indoorpose track: compiling the Numba kernels" in cold.stderr and "indoorpose kernels" in cold.stderr
    done = subprocess.run([sys.executable, "-m", "indoorpose", "kernels", "--quiet"], capture_output=True,
                          text=True, env=env)
    assert done.returncode == 0, done.stderr
    rows = {line.split()[0]: line.split()[1:] for line in done.stdout.splitlines()[2:-1]}
    # track's kernels were in the cache; their read-only frame's signature, the filters' and the ranging's were
    # compiled now
    assert rows["markers._corners_compiled.refine"] == ["1", "1"]
    assert rows["solvers._resection_core.irls"] == ["0", "1"]
    assert rows["filters._lidar_compiled.scores"] == ["1", "0"]
    assert rows["filters.omniview._soc_compiled.blended_soc_errors"] == ["1", "0"]
    assert rows["filters.omniview._soc16_compiled.lane_soc_errors16"] == ["1", "0"]
    assert len(rows) == 14 and f"cache in {tmp_path / 'cache'}" in done.stdout
    probe = subprocess.run([sys.executable, "-c", PROBE, str(walk), str(tmp_path / "probe.tum")],
                           capture_output=True, text=True, env=env)
    assert probe.returncode == 0, probe.stderr
    assert probe.stdout.strip().splitlines()[-1] == "compiled: []"
    assert "compiling" not in probe.stderr
