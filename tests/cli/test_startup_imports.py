"""What each per-photo command loads: the heavy libraries are pinned, so that a start-up cost comes back only on
purpose (``benchmarks/locate_startup.py`` measures the time; this holds the imports)."""

import os
import subprocess
import sys

import pytest

from indoorpose.cli.main import main

#: libraries that cost a process a tenth of a second or more to load, and the project's heavy parts
HEAVY = ("scipy", "numba", "llvmlite", "matplotlib", "dask", "distributed", "rosbags", "foxglove", "cyclonedds",
         "gtsam", "pandas", "sklearn", "indoorpose.sim", "indoorpose.experiments", "indoorpose.survey",
         "indoorpose.filters")

#: what each command may load of them: ``track`` runs the kernels compiled (:mod:`indoorpose.kernels`), and Numba
#: loads a few of SciPy's modules itself
PINNED = {"locate": set(), "detect": set(), "track": {"numba", "llvmlite", "scipy"}}

PROBE = """
import contextlib, io, sys
from indoorpose.cli.main import main
with contextlib.redirect_stdout(io.StringIO()):
    status = main(sys.argv[1:])
heavy = {m.split(".")[0] if not m.startswith("indoorpose.") else ".".join(m.split(".")[:2]) for m in sys.modules}
print(status, ",".join(sorted(h for h in heavy if h in %r)))
""" % (HEAVY,)


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    out = tmp_path_factory.mktemp("walk")
    assert main(["simulate", "walk", "--out", str(out), "--frames", "3", "--quiet"]) == 0
    return out


def _loaded(args: list[str]) -> tuple[int, set[str]]:
    done = subprocess.run([sys.executable, "-c", PROBE, *args], capture_output=True, text=True, check=True)
    status, _, names = done.stdout.strip().splitlines()[-1].partition(" ")
    return int(status), set(filter(None, names.split(",")))


@pytest.mark.parametrize("command", sorted(PINNED))
def test_a_per_photo_command_loads_none_of_the_heavy_libraries(walk, tmp_path, command):
    frames = sorted((walk / "frames").iterdir())
    site = ["--map", str(walk / "site.yaml"), "--camera", str(walk / "camera.yaml")]
    args = {"locate": ["locate", str(frames[0]), *site, "--format", "json"],
            "detect": ["detect", str(frames[0])],
            "track": ["track", str(walk / "frames"), *site, "--out", str(tmp_path / "t.jsonl"), "--quiet"]}[command]
    status, loaded = _loaded(args)
    assert status == 0
    assert loaded == PINNED[command], f"indoorpose {command} loads {sorted(loaded - PINNED[command])}"


def test_the_probe_sees_a_heavy_library_when_one_is_loaded(walk):
    # the survey's photos would need SciPy: a command that loads it is seen to (the test above can fail)
    status, loaded = _loaded(["evaluate", "--help"])
    assert status == 0 and loaded == set()
    done = subprocess.run([sys.executable, "-c", "import scipy.sparse\n" + PROBE, "detect", "--help"],
                          capture_output=True, text=True, check=True)
    assert done.stdout.strip().endswith("scipy")


def test_the_warm_up_loads_every_kernel_a_frame_runs_and_a_bad_kernel_choice_is_refused_before_any_work(walk):
    probe = """
from indoorpose.camera import Camera
from indoorpose.kernels import use_compiled_kernels
from indoorpose.localization.localize import Localizer
from indoorpose.sitemap import SiteMap
use_compiled_kernels()
Localizer(SiteMap.load(%r), Camera.load(%r)).warm_up()
from indoorpose.imaging import _contrast_compiled
from indoorpose.markers import _corners_compiled
from indoorpose.solvers import _resection_core
print(len(_contrast_compiled.stats.signatures), len(_corners_compiled.refine.signatures),
      len(_resection_core.irls.signatures))
""" % (str(walk / "site.yaml"), str(walk / "camera.yaml"))
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert [int(v) for v in done.stdout.split()] == [1, 1, 1]  # in a fresh process: loaded before any frame
    frame = sorted((walk / "frames").iterdir())[0]
    bad = subprocess.run([sys.executable, "-m", "indoorpose", "locate", str(frame), "--map", str(walk / "site.yaml"),
                          "--camera", str(walk / "camera.yaml")], capture_output=True, text=True,
                         env={**os.environ, "INDOORPOSE_KERNELS": "fast"})
    assert bad.returncode == 2 and "INDOORPOSE_KERNELS='fast'" in bad.stderr and bad.stdout == ""
