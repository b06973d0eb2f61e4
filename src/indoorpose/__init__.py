"""indoorpose: where a camera platform is inside a building, from surveyed markers.

The public API::

    from indoorpose import Camera, SiteMap, Localizer, resect
"""

from indoorpose.camera import Camera
from indoorpose.localize import LocateConfig, LocateResult, Localizer
from indoorpose.markers.apriltag import Detection, DetectorConfig, MarkerDetector, detect_markers
from indoorpose.sitemap import Marker, SiteMap, SiteMapError
from indoorpose.solvers.resection import Resection, ResectionConfig, resect

__all__ = [
    "Camera", "Marker", "SiteMap", "SiteMapError", "Resection", "ResectionConfig", "resect",
    "Detection", "DetectorConfig", "MarkerDetector", "detect_markers", "LocateConfig", "LocateResult", "Localizer",
]
__version__ = "0.1.0"
