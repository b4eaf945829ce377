"""omlox-style Location objects (DESIGN.md): what the WebSocket stream sends for each pose."""

from __future__ import annotations

import functools
import math
import time
from typing import Any

from tracker.types import Pose
from tracker.units import NS_PER_S as NS


@functools.lru_cache(maxsize=1024)
def _iso_second(t_s: int) -> str:
    """UTC date and time of a whole second (every pose of a second shares it: cached)."""
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(t_s))


def _iso(t_ns: int) -> str:
    return f"{_iso_second(t_ns // NS)}.{(t_ns % NS) // 1_000_000:03d}Z"


def _accuracy(cov: Any) -> float | None:
    """√ of the larger eigenvalue of the xy block of a (3, 3) covariance (m), None when unknown.
    The 2×2 symmetric block [[a, b], [b, d]] in closed form: λ = (a + d)/2 + √(((a − d)/2)² + b²)
    (numpy's eigvalsh costs more per pose than the rest of the location)."""
    if getattr(cov, "shape", None) != (3, 3):
        return None
    a, b, d = cov.item(0), cov.item(1), cov.item(4)
    if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(d)):
        return None
    h = 0.5 * (a - d)
    return math.sqrt(max(0.5 * (a + d) + math.sqrt(h * h + b * b), 0.0))


def location(
    person_id: str, pose: Pose, sent_ns: int | None = None, provider_id: str | None = None
) -> dict[str, Any]:
    """An omlox-style Location object for a pose (DESIGN.md).

    position: GeoJSON Point [x, y] in the site's local frame (crs "local", metres); accuracy: m,
    sqrt of the larger eigenvalue of the xy covariance (omitted when unknown); true_heading:
    degrees, counter-clockwise from the site's +x axis (our GF convention, not compass degrees).
    """
    loc: dict[str, Any] = {
        "position": {"type": "Point", "coordinates": [round(pose.x, 4), round(pose.y, 4)]},
        "source": "humantrack",
        "provider_type": "uwb",
        "provider_id": provider_id or person_id,
        "timestamp_generated": _iso(pose.t_ns),
        "crs": "local",
        "properties": {
            "person_id": person_id,
            "source": pose.source,
            "activity": pose.activity,
            "trigger": pose.trigger,
            "time_ns": pose.t_ns,
        },
    }
    if sent_ns is not None:
        loc["timestamp_sent"] = _iso(sent_ns)
    acc = _accuracy(pose.cov)
    if acc is not None:
        loc["accuracy"] = round(acc, 4)
    if math.isfinite(pose.heading):
        loc["true_heading"] = round(math.degrees(pose.heading) % 360.0, 2)
    return loc
