"""omlox-style Location objects (DESIGN.md): what the WebSocket stream sends for each pose."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from tracker.types import Pose
from tracker.units import NS_PER_S as NS


def _iso(t_ns: int) -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(t_ns // NS)) + f".{(t_ns % NS) // 1_000_000:03d}Z"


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
    cov = np.asarray(pose.cov, dtype=float)
    if cov.shape == (3, 3) and np.isfinite(cov[:2, :2]).all():
        loc["accuracy"] = round(float(math.sqrt(max(np.linalg.eigvalsh(cov[:2, :2]).max(), 0.0))), 4)
    if math.isfinite(pose.heading):
        loc["true_heading"] = round(math.degrees(pose.heading) % 360.0, 2)
    return loc
