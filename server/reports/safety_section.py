"""The report's safety section (issue 11): a zone table and a near-miss list, and the robot paths the
trajectory figure draws. Numbers from :mod:`tracker.safety.summary`; times in s from the session start.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any

import numpy as np
from numpy.typing import NDArray

from server.reports.common import NS
from server.reports.model import ReportInput, SafetyInput
from tracker.safety import near_misses, zone_table


def safety(data: ReportInput, start: int, end: int) -> dict[str, Any]:
    """The section: ``zones`` (every fence in force, and any other fence the events name: entries,
    total and longest dwell in s, who entered), ``near_misses`` (every proximity alert: who, with
    what, start s, duration s, smallest centre distance m, threshold m), ``robots`` (ids seen).

    A stay or an alert still open at ``end`` (ns) counts up to it (duration None for an open alert).
    """
    s = data.safety
    if s is None:
        return {"available": False, "missing": "no safety data (fences, robots, events) for this session"}
    rows = {r.fence_id: r for r in zone_table(s.events, until_ns=end)}
    zones = []
    for f in s.fences:
        r = rows.pop(f.id, None)
        zones.append(_zone(f.id, f.name, f.kind, r))
    zones += [_zone(fid, r.name, r.kind, r) for fid, r in rows.items()]  # fences removed since
    misses = [
        {
            "person": m.person_id,
            "other": m.other_id,
            "other_type": m.other_type,
            "start_s": (m.start_ns - start) / NS,
            "duration_s": m.duration_s,
            "min_distance_m": m.min_distance_m,
            "threshold_m": m.threshold_m,
        }
        for m in near_misses(s.events)
    ]
    return {
        "available": True,
        "fences": len(s.fences),
        "events": len(s.events),
        "robots": sorted({r.id for r in s.robots}),
        "zones": zones,
        "near_misses": misses,
    }


def _zone(fence_id: str, name: str, kind: str, row: Any) -> dict[str, Any]:
    return {
        "fence_id": fence_id,
        "name": name or fence_id,
        "kind": kind,
        "entries": row.entries if row is not None else 0,
        "total_dwell_s": row.total_dwell_s if row is not None else 0.0,
        "longest_dwell_s": row.longest_dwell_s if row is not None else 0.0,
        "persons": list(row.persons) if row is not None else [],
    }


def robot_paths(s: SafetyInput | None) -> dict[str, NDArray[np.float64]]:
    """Each robot's path: id -> (N, 2) GF metres, in time order (the input holds the session's span)."""
    if s is None:
        return {}
    by: dict[str, list[tuple[int, float, float]]] = defaultdict(list)
    for r in s.robots:
        if np.isfinite(r.x) and np.isfinite(r.y):
            by[r.id].append((r.t_ns, r.x, r.y))
    return {rid: np.asarray([(x, y) for _, x, y in sorted(v)], dtype=float) for rid, v in by.items()}
