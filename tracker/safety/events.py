"""Safety events as frozen values, and their omlox JSON (FenceEvent, CollisionEvent).

Times: ``time_ns`` is the time (ns, epoch, the positions' clock) of the position that decided the
event; ``entry_time`` / ``exit_time`` / ``start_time`` / ``end_time`` are when the boundary was
crossed (for an exit: the first position outside of the run that became the exit), ISO 8601 UTC with
milliseconds. Ids are UUIDv5 of the event's content, so a replay gives the same ids.
"""

from __future__ import annotations

import math
import time
import uuid
from dataclasses import dataclass
from typing import Any

from tracker.units import NS_PER_S

#: Namespace of the events' UUIDv5 ids.
EVENT_NAMESPACE = uuid.UUID("6c1f0f4e-3a52-5b8e-9d61-2f4b8f0c7a11")

FENCE_EVENT_TYPES = ("region_entry", "region_exit")
COLLISION_TYPES = ("collision_start", "colliding", "collision_end")
OBJECT_TYPES = ("person", "robot")


def iso8601(t_ns: int) -> str:
    """Epoch ns as ISO 8601 UTC with milliseconds, e.g. ``2023-11-14T22:13:20.000Z``."""
    return (
        time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(t_ns // NS_PER_S))
        + f".{(t_ns % NS_PER_S) // 1_000_000:03d}Z"
    )


@dataclass(frozen=True)
class FenceEvent:
    """A person entering or leaving a fence (omlox FenceEvent).

    time_ns: the deciding position's time (ns).  entry_time_ns: when the stay began;
    exit_time_ns: when it ended (exits only).  dwell_s: exit_time − entry_time (s, exits only).
    """

    fence_id: str
    event_type: str
    trackable_id: str
    time_ns: int
    entry_time_ns: int
    kind: str
    exit_time_ns: int | None = None
    dwell_s: float | None = None
    fence_name: str = ""

    @property
    def id(self) -> str:
        return str(
            uuid.uuid5(
                EVENT_NAMESPACE, f"fence|{self.fence_id}|{self.trackable_id}|{self.event_type}|{self.time_ns}"
            )
        )

    @property
    def persons(self) -> tuple[str, ...]:
        return (self.trackable_id,)

    def to_omlox(self) -> dict[str, Any]:
        props: dict[str, Any] = {"kind": self.kind}
        if self.fence_name:
            props["fence_name"] = self.fence_name
        d: dict[str, Any] = {
            "id": self.id,
            "fence_id": self.fence_id,
            "event_type": self.event_type,
            "trackable_id": self.trackable_id,
            "trackables": [self.trackable_id],
            "entry_time": iso8601(self.entry_time_ns),
            "time_ns": self.time_ns,
            "properties": props,
        }
        if self.exit_time_ns is not None:
            d["exit_time"] = iso8601(self.exit_time_ns)
        if self.dwell_s is not None:
            props["dwell_s"] = round(self.dwell_s, 3)
        return d


@dataclass(frozen=True)
class CollisionEvent:
    """Two objects closer than the threshold (omlox CollisionEvent), ``a`` always a person.

    center_distance: distance of the two centres at ``time_ns`` (m).  min_distance: smallest centre
    distance so far in this alert (m).  threshold_m: the distance the alert is about (proximity
    setting + the robot's radius).  start_time_ns / end_time_ns: as in the module docstring.
    """

    collision_type: str
    a_id: str
    b_id: str
    b_type: str
    time_ns: int
    start_time_ns: int
    center_distance: float
    min_distance: float
    threshold_m: float
    end_time_ns: int | None = None
    a_type: str = "person"

    @property
    def id(self) -> str:
        return str(
            uuid.uuid5(
                EVENT_NAMESPACE,
                f"collision|{self.a_id}|{self.b_type}:{self.b_id}|{self.collision_type}|{self.time_ns}",
            )
        )

    @property
    def persons(self) -> tuple[str, ...]:
        return (self.a_id, self.b_id) if self.b_type == "person" else (self.a_id,)

    def to_omlox(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "id": self.id,
            "collision_type": self.collision_type,
            "collisions": [
                {"id": self.a_id, "object_type": self.a_type},
                {"id": self.b_id, "object_type": self.b_type},
            ],
            "center_distance": _round(self.center_distance),
            "start_time": iso8601(self.start_time_ns),
            "time_ns": self.time_ns,
            "properties": {"min_distance": _round(self.min_distance), "threshold": _round(self.threshold_m)},
        }
        if self.end_time_ns is not None:
            d["end_time"] = iso8601(self.end_time_ns)
        return d


SafetyEvent = FenceEvent | CollisionEvent


def event_kind(ev: SafetyEvent) -> str:
    """'fence' or 'proximity' (the ``kind`` filter of ``GET /api/v1/events``)."""
    return "fence" if isinstance(ev, FenceEvent) else "proximity"


def _round(v: float) -> float | None:
    return round(float(v), 4) if math.isfinite(v) else None


def parse_iso8601(s: str) -> int:
    """ISO 8601 UTC as written by :func:`iso8601` (``...T..:..:..[.fff]Z``) -> epoch ns."""
    import calendar

    main, _, frac = s.rstrip("Z").partition(".")
    secs = calendar.timegm(time.strptime(main, "%Y-%m-%dT%H:%M:%S"))
    return secs * NS_PER_S + (int((frac + "000000000")[:9]) if frac else 0)


def event_from_omlox(d: dict[str, Any]) -> SafetyEvent:
    """The event back from its omlox JSON (times of entry/exit/start/end at the JSON's ms precision).

    Raises KeyError / ValueError on a dict that is neither a FenceEvent nor a CollisionEvent of ours.
    """
    props = d.get("properties") or {}
    if "event_type" in d:
        return FenceEvent(
            fence_id=d["fence_id"],
            event_type=d["event_type"],
            trackable_id=d["trackable_id"],
            time_ns=int(d["time_ns"]),
            entry_time_ns=parse_iso8601(d["entry_time"]),
            kind=props.get("kind", ""),
            exit_time_ns=parse_iso8601(d["exit_time"]) if d.get("exit_time") else None,
            dwell_s=props.get("dwell_s"),
            fence_name=props.get("fence_name", ""),
        )
    (a, b) = d["collisions"]
    return CollisionEvent(
        collision_type=d["collision_type"],
        a_id=a["id"],
        b_id=b["id"],
        b_type=b["object_type"],
        time_ns=int(d["time_ns"]),
        start_time_ns=parse_iso8601(d["start_time"]),
        center_distance=float("nan") if d.get("center_distance") is None else float(d["center_distance"]),
        min_distance=float("nan") if props.get("min_distance") is None else float(props["min_distance"]),
        threshold_m=float("nan") if props.get("threshold") is None else float(props["threshold"]),
        end_time_ns=parse_iso8601(d["end_time"]) if d.get("end_time") else None,
        a_type=a.get("object_type", "person"),
    )
