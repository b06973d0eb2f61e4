"""Shared fixtures: the shared data folder (skipped where absent) and rendered scenes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``../shared/data`` next to the checkout; tests using it skip where it is absent."""
    if not SHARED.is_dir():
        pytest.skip(f"shared data not found at {SHARED} (CI has it; a user's clone does not)")
    return SHARED


@pytest.fixture(scope="session")
def bc129_view():
    """One rendered BC129 view with its truth, the site and the camera."""
    from indoorpose.sim import Renderer, RenderOptions, bc129_site, look_at, seed002_camera

    site = bc129_site()
    cam = seed002_camera()
    S = np.array([2.6, 3.3, 1.67])
    R = look_at(S, [0.0, 3.3, 1.6])
    view = Renderer(site, cam, RenderOptions(noise_std=2.0, blur_sigma=0.5)).render(R, S, np.random.default_rng(3))
    return site, cam, view


from hypothesis import settings  # noqa: E402

# CI runs are reproducible: the same examples every run (a failure prints its seed anyway)
settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
settings.register_profile("dev", deadline=None)
settings.load_profile("ci" if __import__("os").environ.get("CI") else "dev")


# property tests draw the same examples on every run (CI must not find a new edge case at random;
# `--hypothesis-seed` or HYPOTHESIS_PROFILE=explore searches afresh)
from hypothesis import settings as _hypothesis_settings  # noqa: E402

_hypothesis_settings.register_profile("ci", derandomize=True, deadline=None)
_hypothesis_settings.register_profile("explore", deadline=None)
_hypothesis_settings.load_profile(__import__("os").environ.get("HYPOTHESIS_PROFILE", "ci"))
