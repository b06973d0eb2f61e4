"""Seed 003 III-A in simulation: features under a step and a ramp of illumination and colour temperature.

A fixed omni view of the simulated store is formed by :class:`SimulatedOmniCamera` while the scene
luminance steps from 1.0 to 0.45 (frame 30), the colour temperature ramps from 0 to 0.25 (frames
60-110) and the luminance ramps to 1.6 (frames 110-140, a shop window). Three cameras: fixed iris
and gains (set right at frame 0), the PID controller on the white reference ring, and the
image-based fallback (channels scaled so the ring reads 0.9). The deviation is the mean absolute
difference of the 16 sector features from those at frame 0.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from indoorpose.execution import ExecutionConfig
from indoorpose.experiments._base import Experiment, ExperimentResult, ProgressFn, Ticks, parallel_map
from indoorpose.experiments._figures import line_figure
from indoorpose.imaging.illumination import (
    IlluminationController,
    SimulatedOmniCamera,
    normalize_to_reference,
)
from indoorpose.imaging.omni import OmniCamera, Unwrapper, sector_features
from indoorpose.sim.store import (
    Viewing,
    make_store,
    omni_image_from_panorama,
    render_panoramas,
)
from indoorpose.tables import format_table

__all__ = ["OMNIVIEW_ILLUMINATION", "illumination_schedule", "run_illumination"]


def illumination_schedule(t: int) -> tuple[float, float]:
    """(luminance, colour temperature) at frame ``t`` of the test sequence."""
    L = 1.0 if t < 30 else 0.45
    tau = 0.0 if t < 60 else min(0.25, 0.25 * (t - 60) / 50)
    if t >= 110:
        L = 0.45 + (1.6 - 0.45) * min(1.0, (t - 110) / 30)
    return L, tau


#: the three cameras: fixed iris and gains, the PID on the reference ring, the image-based fallback
_MODES = ("none", "pid", "image")


def _deviations(seed: int, n: int, mode: str) -> list[float]:
    """One camera (``mode`` of :data:`_MODES`) over frames 0..n-1 of the schedule: the sector features' mean
    absolute deviation from those at frame 0, per frame. The store and its view are drawn from
    ``default_rng([seed, 50])``, the same for every camera."""
    rng = np.random.default_rng([seed, 50])
    plan = make_store(rng)
    pano = render_panoramas(plan, np.array([[6.0, 1.2, 0.4]]), Viewing(pixel_noise=0.0, rows=32), rng)[0]
    omni = OmniCamera()
    un = Unwrapper(omni, cols=128, rows=32)

    def render(g):
        return omni_image_from_panorama(np.clip(pano * g, 0, 1), ring_rgb=(1.0, 1.0, 1.0), gain=g)

    base = 0.9 / 3.0  # iris that puts the ring at 0.9 under unit luminance
    ref = sector_features(un(render(np.full(3, 0.9))), 16)
    cam = SimulatedOmniCamera(render, illumination_schedule, iris=base, sensitivity=3.0)
    if un.ring_mask is None:
        raise ValueError("the omni camera has no reference ring (ring_outer = 0): the experiment needs one")
    ring = un.ring_mask
    ctrl = IlluminationController(ring)
    dev = []
    for _ in range(n):
        img = cam.grab()
        if mode == "pid":
            ctrl.step(cam, img)
        if mode == "image":
            img = normalize_to_reference(img, ring)
        dev.append(float(np.mean(np.abs(sector_features(un(img, check=False), 16) - ref))))
    return dev


def run_illumination(seed: int = 0, quick: bool = False, frames: int | None = None,
                     execution: ExecutionConfig | None = None,
                     progress: ProgressFn | None = None) -> ExperimentResult:
    """Feature deviation per frame with no control, the PID on the reference ring, the image-based fallback; the
    three cameras are tasks where ``execution`` says (None: this process), with the same result anywhere."""
    n = frames or (120 if quick else 180)
    dev = dict(zip(_MODES, parallel_map(_deviations, [(seed, n, m) for m in _MODES], execution,
                                        Ticks(progress, len(_MODES)))))
    marks = [f for f in (0, 29, 31, 35, 40, 59, 85, 110, 125, 140, 160, 179) if f < n]
    cells = [[f, "%.2f / %.2f" % illumination_schedule(f), *(f"{dev[m][f]:.4f}" for m in _MODES)] for f in marks]
    windows = {"after step (40-59)": (40, 60), "colour ramp (60-110)": (60, 110), "bright ramp (110-140)": (110, 140),
               "settled (150-)": (150, n)}
    rows, cells2 = [], []
    for name, (a, b) in windows.items():
        if a >= n:
            continue
        r = {"window": name, **{m: float(np.max(dev[m][a:b])) for m in _MODES}}
        rows.append(r)
        cells2.append([name, *(f"{r[m]:.4f}" for m in _MODES)])
    text = "\n".join([
        "omniview-illumination: seed 003 III-A - sector-feature deviation from frame 0 (mean absolute, [0, 1])",
        "luminance 1 -> 0.45 at frame 30; colour temperature 0 -> 0.25 over frames 60-110; luminance -> 1.6 over "
        "110-140",
        format_table(["frame", "L / tau", "no control", "PID on ring", "image-based"], cells),
        "",
        "largest deviation per window",
        format_table(["window", "no control", "PID on ring", "image-based"], cells2),
    ])
    summary = {f"max_{m}_after_settling": float(np.max(dev[m][40:])) for m in _MODES}
    return ExperimentResult(text, rows, summary, {"deviation": dev})


def plot_omniview_illumination(result: ExperimentResult, out: Path) -> list[str]:
    """Feature deviation over the frames for no control, the PID on the ring and the image-based fallback."""
    dev = result.extra["deviation"]
    n = len(next(iter(dev.values())))
    names = {"none": "no control", "pid": "PID on ring", "image": "image-based"}
    return [line_figure(out / "omniview_illumination.png", list(range(n)), {names.get(k, k): v for k, v in dev.items()},
                        "frame number [-]", "feature deviation from frame 0 [0-1, mean absolute]",
                        "omniview-illumination: step and ramps of illumination and colour temperature", logy=True)]

OMNIVIEW_ILLUMINATION = Experiment("omniview-illumination", run_illumination, plot=plot_omniview_illumination)
