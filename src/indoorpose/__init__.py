"""indoorpose: where a camera platform is inside a building, from surveyed markers.

The public API::

    from indoorpose import Camera, SiteMap, resect, locate_image
"""

from indoorpose.camera import Camera
from indoorpose.sitemap import Marker, SiteMap, SiteMapError
from indoorpose.solvers.resection import Resection, ResectionConfig, resect

__all__ = ["Camera", "Marker", "SiteMap", "SiteMapError", "Resection", "ResectionConfig", "resect"]
__version__ = "0.1.0"
