"""Map health: markers moved, missing or new, found from the frames of ordinary runs (``indoorpose map check``,
``track --map-health``)."""

from indoorpose.maphealth.check import STATUSES, MapCheckConfig, MapHealth, MarkerHealth, check_map
from indoorpose.maphealth.evidence import FrameEvidence, evidence_from_record, evidence_from_result

__all__ = ["STATUSES", "MapCheckConfig", "MapHealth", "MarkerHealth", "check_map", "FrameEvidence",
           "evidence_from_record", "evidence_from_result"]
