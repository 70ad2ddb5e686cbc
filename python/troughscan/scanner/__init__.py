"""The scanner stage: a Focus3D-class phase-shift terrestrial laser scanner (instrument and error
model), one scan and its ground truth, the campaign of stations, the simulated campaign, and the store
that streams a campaign's scans through disk (:class:`ScanStore`).

Scanner frame: origin at the scanner centre, z up, azimuth from +x toward +y; metres, radians.
"""

from .campaign import (
    BYTES_PER_PIXEL,
    KEPT_BYTES_PER_POINT,
    R_WORLD_SCAN_LEVEL,
    TRANSIENT_BYTES_PER_RAY,
    Campaign,
    PoseError,
    Station,
    campaign_peak_bytes,
    check_campaign_memory,
    level_pose,
)
from .instrument import (
    BASE_STEP_DEG,
    FULL_ELEVATION_RANGE,
    RESOLUTIONS,
    ErrorModel,
    Material,
    Scanner,
    Specular,
    cast_scan,
    datasheet_materials,
    paper_materials,
)
from .scan import ArtifactFlag, Scan, ScanTruth
from .simulate import LOAD_CASES, CampaignWriter, SimulatedCampaign, load_case, simulate_campaign
from .store import ScanStore

__all__ = [
    "ArtifactFlag",
    "BASE_STEP_DEG",
    "BYTES_PER_PIXEL",
    "Campaign",
    "CampaignWriter",
    "ErrorModel",
    "FULL_ELEVATION_RANGE",
    "KEPT_BYTES_PER_POINT",
    "LOAD_CASES",
    "Material",
    "PoseError",
    "RESOLUTIONS",
    "R_WORLD_SCAN_LEVEL",
    "Scan",
    "ScanStore",
    "ScanTruth",
    "Scanner",
    "SimulatedCampaign",
    "Specular",
    "Station",
    "TRANSIENT_BYTES_PER_RAY",
    "campaign_peak_bytes",
    "cast_scan",
    "check_campaign_memory",
    "datasheet_materials",
    "level_pose",
    "load_case",
    "paper_materials",
    "simulate_campaign",
]
