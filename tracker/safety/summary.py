"""What a session report shows of the safety events: a zone table and a near-miss list.

Pure functions over events in time order (as ``GET /api/v1/events`` or the store return them,
turned back into values by :func:`tracker.safety.events.event_from_omlox`).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from tracker.safety.events import CollisionEvent, FenceEvent, SafetyEvent
from tracker.units import NS_PER_S


@dataclass(frozen=True)
class ZoneRow:
    """One fence of the zone table. Dwell times in s; a stay still open at ``until_ns`` counts up to it."""

    fence_id: str
    name: str
    kind: str
    entries: int
    total_dwell_s: float
    longest_dwell_s: float
    persons: tuple[str, ...]


@dataclass(frozen=True)
class NearMiss:
    """One proximity alert: who, with what, from start to end (None: still open), the smallest
    centre distance (m) and the threshold it crossed (m)."""

    person_id: str
    other_id: str
    other_type: str
    start_ns: int
    end_ns: int | None
    min_distance_m: float
    threshold_m: float

    @property
    def duration_s(self) -> float | None:
        return None if self.end_ns is None else (self.end_ns - self.start_ns) / NS_PER_S


def zone_table(events: Iterable[SafetyEvent], until_ns: int | None = None) -> list[ZoneRow]:
    """Entries, total and longest dwell per fence, in order of first entry."""
    open_: dict[tuple[str, str], int] = {}
    rows: dict[str, dict] = {}
    for ev in events:
        if not isinstance(ev, FenceEvent):
            continue
        r = rows.setdefault(
            ev.fence_id,
            {
                "name": ev.fence_name or ev.fence_id,
                "kind": ev.kind,
                "entries": 0,
                "dwells": [],
                "persons": {},
            },
        )
        key = (ev.fence_id, ev.trackable_id)
        if ev.event_type == "region_entry":
            r["entries"] += 1
            r["persons"][ev.trackable_id] = None
            open_[key] = ev.entry_time_ns
        else:
            start = open_.pop(key, ev.entry_time_ns)
            end = ev.exit_time_ns if ev.exit_time_ns is not None else ev.time_ns
            r["dwells"].append((end - start) / NS_PER_S)
    if until_ns is not None:
        for (fid, _), start in open_.items():
            rows[fid]["dwells"].append(max(0, until_ns - start) / NS_PER_S)
    return [
        ZoneRow(
            fid,
            r["name"],
            r["kind"],
            r["entries"],
            float(sum(r["dwells"])),
            float(max(r["dwells"], default=0.0)),
            tuple(r["persons"]),
        )
        for fid, r in rows.items()
    ]


def near_misses(events: Iterable[SafetyEvent]) -> list[NearMiss]:
    """Every proximity alert with its smallest distance, in order of start."""
    open_: dict[tuple[str, str, str], int] = {}  # pair -> index in out
    out: list[NearMiss] = []
    for ev in events:
        if not isinstance(ev, CollisionEvent):
            continue
        key = (ev.a_id, ev.b_type, ev.b_id)
        k = open_.get(key)
        if ev.collision_type == "collision_start" or k is None:  # (or its start is before these events)
            out.append(
                NearMiss(ev.a_id, ev.b_id, ev.b_type, ev.start_time_ns, None, ev.min_distance, ev.threshold_m)
            )
            k = open_[key] = len(out) - 1
            if ev.collision_type == "collision_start":
                continue
        cur = out[k]
        end = ev.end_time_ns if ev.collision_type == "collision_end" else None
        out[k] = NearMiss(
            cur.person_id,
            cur.other_id,
            cur.other_type,
            cur.start_ns,
            end,
            min(cur.min_distance_m, ev.min_distance),
            cur.threshold_m,
        )
        if end is not None:
            del open_[key]
    return out
