"""Sessions (one per phone recording) and their tracks as DESIGN.md's track CSV and as GeoJSON."""

from __future__ import annotations

import io
import math
from enum import StrEnum
from typing import Any

from fastapi import APIRouter, Query
from fastapi.responses import Response

from server.auth import ReadAuth
from server.deps import StoreDep
from server.reports.from_store import process_inputs
from server.store import LIVE
from tracker.formats.track import write_track_csv
from tracker.settings import TrackerSettings
from tracker.types import Pose

router = APIRouter(prefix="/api/v1/sessions", tags=["sessions"])


class Source(StrEnum):
    fused = "fused"
    pdr = "pdr"
    uwb = "uwb"
    #: The fused track smoothed over the whole session (tracker/smoother.py): each pose also uses
    #: the data after it; for looking back, not what the live map showed.
    smoothed = "smoothed"


def track_csv(poses: list[Pose]) -> str:
    """Poses as DESIGN.md's track CSV text (:func:`tracker.formats.track.write_track_csv`)."""
    buf = io.StringIO()
    write_track_csv(buf, poses)
    return buf.getvalue()


def track_geojson(session_id: str, source: str, poses: list[Pose]) -> dict[str, Any]:
    """A FeatureCollection: the track as a LineString (local metres, crs 'local') plus one Point per pose."""
    coords = [[round(p.x, 4), round(p.y, 4)] for p in poses if math.isfinite(p.x) and math.isfinite(p.y)]
    features: list[dict[str, Any]] = [
        {
            "type": "Feature",
            "geometry": {"type": "LineString", "coordinates": coords},
            "properties": {"session_id": session_id, "source": source, "poses": len(coords)},
        }
    ]
    for p in poses:
        if math.isfinite(p.x) and math.isfinite(p.y):
            features.append(
                {
                    "type": "Feature",
                    "geometry": {"type": "Point", "coordinates": [round(p.x, 4), round(p.y, 4)]},
                    "properties": {"time_ns": p.t_ns, "heading_rad": p.heading if math.isfinite(p.heading) else None,
                                   "activity": p.activity, "source": p.source},
                }
            )  # fmt: skip
    return {"type": "FeatureCollection", "crs": "local", "features": features}


def _poses(store: StoreDep, session_id: str, source: Source, variant: str) -> list[Pose]:
    if source is Source.smoothed and variant == LIVE:
        # The live tracker does not smooth: the stored raw data tracked again offline, as the
        # live tracker did (its clock prior, the default settings), smoothed. A re-processed
        # variant keeps its own smoothed track.
        out = process_inputs(store.session_inputs(session_id), TrackerSettings(), smooth=True).output
    else:
        out = store.session_output(session_id, variant)
    # In the site's frame: a stretch tracked before any UWB (trigger 'relative') is left out once
    # fixes placed the rest (TrackerOutput.on_site).
    return sorted(out.on_site(source.value), key=lambda p: p.t_ns)


@router.get("")
def list_sessions(_: ReadAuth, store: StoreDep, person: str | None = None) -> list[dict[str, Any]]:
    return [s.to_dict() for s in store.sessions(person)]


@router.get("/{session_id}")
def get_session(session_id: str, _: ReadAuth, store: StoreDep) -> dict[str, Any]:
    info = store.session(session_id).to_dict()
    info["variants"] = store.variants(session_id)
    info["references"] = store.references(session_id)
    return info


@router.get(
    "/{session_id}/track.csv", response_class=Response, responses={200: {"content": {"text/csv": {}}}}
)
def get_track_csv(
    session_id: str, _: ReadAuth, store: StoreDep, source: Source = Source.fused,
    variant: str = Query(LIVE, max_length=100),
) -> Response:  # fmt: skip
    text = track_csv(_poses(store, session_id, source, variant))
    return Response(text, media_type="text/csv")


@router.get("/{session_id}/track.geojson")
def get_track_geojson(
    session_id: str, _: ReadAuth, store: StoreDep, source: Source = Source.fused,
    variant: str = Query(LIVE, max_length=100),
) -> dict[str, Any]:  # fmt: skip
    return track_geojson(session_id, source.value, _poses(store, session_id, source, variant))
