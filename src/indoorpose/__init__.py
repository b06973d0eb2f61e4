"""indoorpose: where a camera platform is inside a building, from surveyed markers.

The public API::

    from indoorpose import Camera, SiteMap, Localizer, resect, srls

The names are imported on first use (PEP 562), so that ``import indoorpose`` and the command line's
``--help`` do not load OpenCV, SciPy and Numba.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING

# public name -> the module that defines it
_HOMES = {
    "Camera": "indoorpose.camera",
    "LocateConfig": "indoorpose.localization.localize",
    "LocateResult": "indoorpose.localization.localize",
    "Localizer": "indoorpose.localization.localize",
    "Detection": "indoorpose.markers.detector",
    "DetectorConfig": "indoorpose.markers.detector",
    "MarkerDetector": "indoorpose.markers.detector",
    "detect_markers": "indoorpose.markers.detector",
    "Marker": "indoorpose.sitemap",
    "SiteMap": "indoorpose.sitemap",
    "SiteMapError": "indoorpose.sitemap",
    "RangingFix": "indoorpose.solvers.ranging",
    "classical_mds": "indoorpose.solvers.ranging",
    "mds_locate": "indoorpose.solvers.ranging",
    "srls": "indoorpose.solvers.ranging",
    "Resection": "indoorpose.solvers.resection",
    "ResectionConfig": "indoorpose.solvers.resection",
    "resect": "indoorpose.solvers.resection",
    "RigidFit": "indoorpose.solvers.rigid",
    "rigid_ls": "indoorpose.solvers.rigid",
}

__all__ = [
    "Camera", "Marker", "SiteMap", "SiteMapError", "Resection", "ResectionConfig", "resect",
    "Detection", "DetectorConfig", "MarkerDetector", "detect_markers", "LocateConfig", "LocateResult", "Localizer",
    "srls", "mds_locate", "classical_mds", "RangingFix", "rigid_ls", "RigidFit", "__version__",
]

if TYPE_CHECKING:  # for type checkers and IDEs; at run time the names come from __getattr__
    from indoorpose.camera import Camera
    from indoorpose.localization.localize import Localizer, LocateConfig, LocateResult
    from indoorpose.markers.detector import Detection, DetectorConfig, MarkerDetector, detect_markers
    from indoorpose.sitemap import Marker, SiteMap, SiteMapError
    from indoorpose.solvers.ranging import RangingFix, classical_mds, mds_locate, srls
    from indoorpose.solvers.resection import Resection, ResectionConfig, resect
    from indoorpose.solvers.rigid import RigidFit, rigid_ls


def _version() -> str:
    """The one version number: the installed distribution's metadata (pyproject.toml). Read when asked for
    (``importlib.metadata`` costs a command 20 ms to import)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("indoorpose")
    except PackageNotFoundError:  # pragma: no cover - running from a source tree that was never installed
        return "0+unknown"


def __getattr__(name: str):
    if name == "__version__":
        value = globals()["__version__"] = _version()
        return value
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'indoorpose' has no attribute {name!r}")
    value = getattr(import_module(home), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_HOMES) | {"__version__"})
