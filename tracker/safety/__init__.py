"""Safety among robots: fences (zones) and proximity alerts in the omlox hub's vocabulary.

Pure and deterministic like the rest of ``tracker``: poses and robot states come in with their
times, events (omlox FenceEvent and CollisionEvent) come out. No clock, no I/O.
"""

from tracker.safety.evaluator import PersonPose, RobotState, SafetyEvaluator, pose_sigma
from tracker.safety.events import (
    CollisionEvent,
    FenceEvent,
    SafetyEvent,
    event_from_omlox,
    event_kind,
    iso8601,
    parse_iso8601,
)
from tracker.safety.geometry import Fence, FenceError, FenceGeometry, fences_from_site_zones, parse_fence
from tracker.safety.settings import SafetySettings
from tracker.safety.summary import NearMiss, ZoneRow, near_misses, zone_table

__all__ = [
    "CollisionEvent",
    "Fence",
    "FenceError",
    "FenceEvent",
    "FenceGeometry",
    "PersonPose",
    "RobotState",
    "SafetyEvaluator",
    "SafetyEvent",
    "SafetySettings",
    "NearMiss",
    "ZoneRow",
    "event_from_omlox",
    "event_kind",
    "fences_from_site_zones",
    "iso8601",
    "near_misses",
    "parse_iso8601",
    "zone_table",
    "parse_fence",
    "pose_sigma",
]
