"""File formats the tracker consumes and produces: read/write only, no network, no global state.

One module per format family (../shared/DESIGN.md, "File formats"): :mod:`~tracker.formats.phone`
(:func:`read_phone` detects which of :mod:`~tracker.formats.sensorlogger`,
:mod:`~tracker.formats.getsensordata`, :mod:`~tracker.formats.ilc` and :mod:`~tracker.formats.oxford`), :mod:`~tracker.formats.uwb`,
:mod:`~tracker.formats.site` and :mod:`~tracker.formats.track`; :mod:`~tracker.formats.common` holds
what they share. Readers return the value types of :mod:`tracker.types`; writers write exactly the
formats the readers read back unchanged. :mod:`~tracker.formats.sensorlogger_push` is the columnar
parser of one Sensor Logger HTTP Push body (the server's ingest and the JSON Lines reader). The public names are importable from this package.
"""

from tracker.formats.common import PHONE_KINDS, FormatError, PhoneRecording, PushMessages, ReferencePoint
from tracker.formats.phone import read_phone
from tracker.formats.sensorlogger import (
    DEFAULT_BATCH_S,
    SENSOR_LOGGER_NAMES,
    STANDARD_GRAVITY,
    IosFrameCheck,
    detect_ios_unstandardised,
    push_messages,
    standardise,
    write_phone_jsonl,
)
from tracker.formats.site import read_anchor_ranges, read_site, write_anchor_ranges_csv, write_site
from tracker.formats.track import (
    EVENTS_HEADER,
    TRACK_HEADER,
    read_events,
    read_track,
    write_events_csv,
    write_track_csv,
)
from tracker.formats.uwb import UwbData, read_uwb, write_uwb_fixes_csv, write_uwb_ranges_csv

__all__ = [
    "DEFAULT_BATCH_S",
    "EVENTS_HEADER",
    "PHONE_KINDS",
    "SENSOR_LOGGER_NAMES",
    "STANDARD_GRAVITY",
    "TRACK_HEADER",
    "FormatError",
    "IosFrameCheck",
    "PhoneRecording",
    "PushMessages",
    "ReferencePoint",
    "UwbData",
    "detect_ios_unstandardised",
    "push_messages",
    "read_anchor_ranges",
    "read_events",
    "read_phone",
    "read_site",
    "read_track",
    "read_uwb",
    "standardise",
    "write_anchor_ranges_csv",
    "write_events_csv",
    "write_phone_jsonl",
    "write_site",
    "write_track_csv",
    "write_uwb_fixes_csv",
    "write_uwb_ranges_csv",
]
