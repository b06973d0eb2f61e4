"""indoorpose: where a camera platform is inside a building, from surveyed markers.

The public API::

    from indoorpose import Camera, SiteMap, Localizer, resect, srls
"""

from indoorpose.camera import Camera
from indoorpose.localize import LocateConfig, LocateResult, Localizer
from indoorpose.markers.apriltag import Detection, DetectorConfig, MarkerDetector, detect_markers
from indoorpose.sitemap import Marker, SiteMap, SiteMapError
from indoorpose.solvers.ranging import RangingFix, classical_mds, mds_locate, srls
from indoorpose.solvers.resection import Resection, ResectionConfig, resect
from indoorpose.solvers.rigid import RigidFit, rigid_ls

__all__ = [
    "Camera", "Marker", "SiteMap", "SiteMapError", "Resection", "ResectionConfig", "resect",
    "Detection", "DetectorConfig", "MarkerDetector", "detect_markers", "LocateConfig", "LocateResult", "Localizer",
    "srls", "mds_locate", "classical_mds", "RangingFix", "rigid_ls", "RigidFit",
]
__version__ = "0.1.0"
