"""The interchange files of ../shared/spec/formats.md: read, validate, write.

Only this package touches files; the rest of Flapscope works on the typed objects.
"""

from flapscope.formats.bundle import (
    Bundle,
    FolderBundle,
    ZipBundle,
    check_relative_path,
    open_bundle,
)
from flapscope.formats.errors import FormatError, FormatIssue
from flapscope.formats.io import (
    CampaignBundle,
    SessionEntry,
    open_session_archive,
    read_calibration_file,
    read_campaign,
    read_json,
    read_session,
    write_json,
)
from flapscope.formats.models import (
    Calibration,
    CalibrationImages,
    CameraModel,
    Campaign,
    Frame,
    ImagePair,
    MarkerSpec,
    Rotor,
    Session,
    Target,
    TrackSettings,
)
from flapscope.formats.parse import (
    parse_calibration,
    parse_calibration_images,
    parse_campaign,
    parse_session,
)

__all__ = [
    "Bundle",
    "Calibration",
    "CalibrationImages",
    "CameraModel",
    "Campaign",
    "CampaignBundle",
    "FolderBundle",
    "FormatError",
    "FormatIssue",
    "Frame",
    "ImagePair",
    "MarkerSpec",
    "Rotor",
    "Session",
    "SessionEntry",
    "Target",
    "TrackSettings",
    "ZipBundle",
    "check_relative_path",
    "open_bundle",
    "open_session_archive",
    "parse_calibration",
    "parse_calibration_images",
    "parse_campaign",
    "parse_session",
    "read_calibration_file",
    "read_campaign",
    "read_json",
    "read_session",
    "write_json",
]
