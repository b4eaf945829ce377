"""Fences (omlox Fence bodies) and the safety settings.

``PUT /api/v1/fences/{fence_id}`` (write token) validates the body (tracker.safety.parse_fence: 422
naming the field, nothing stored), stores it and applies it to every person at once. The site's
``zones`` are listed too (ids ``zone:<name>``, ``"source": "site"``); a PUT with such an id
overrides the zone, a DELETE of it removes the override.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Body

from server.auth import ReadAuth, WriteAuth
from server.errors import BadInput, NotFound
from server.safety import SafetyDep, settings_schema
from tracker.safety import Fence, FenceError, parse_fence

#: What parse_fence needs of a body (its geometry rules -- closed, simple rings, a Point's radius --
#: are checked by the code: 422 naming the field).
FENCE_SCHEMA: dict[str, Any] = {
    "required": ["region"],
    "properties": {
        "region": {"type": "object", "required": ["type", "coordinates"],
                   "properties": {"type": {"enum": ["Polygon", "Point"]}, "coordinates": {"type": "array"}}},
        "radius": {"type": "number", "minimum": 0},
        "crs": {"const": "local"},
        "properties": {"type": "object"},
        "exit_tolerance": {"type": "number", "minimum": 0},
        "tolerance_timeout": {"type": "number", "minimum": 0},
        "exit_delay": {"type": "number", "minimum": 0},
    },
}  # fmt: skip

router = APIRouter(prefix="/api/v1", tags=["fences"])


def _out(svc: Any, f: Fence) -> dict[str, Any]:
    d = f.to_omlox()
    d["source"] = "api" if f.id in svc._api_fences else "site"
    return d


@router.get("/fences", summary="every fence in force (site zones and API fences)")
async def list_fences(_: ReadAuth, safety: SafetyDep) -> list[dict[str, Any]]:
    return [_out(safety, f) for f in safety.fences()]


@router.get("/fences/{fence_id}")
async def get_fence(fence_id: str, _: ReadAuth, safety: SafetyDep) -> dict[str, Any]:
    f = safety.fence(fence_id)
    if f is None:
        raise NotFound(f"no fence {fence_id!r}")
    return _out(safety, f)


@router.put("/fences/{fence_id}", summary="create or replace a fence (omlox Fence fields)")
async def put_fence(
    fence_id: str, _: WriteAuth, safety: SafetyDep,
    body: dict[str, Any] = Body(..., description="omlox Fence: region (Polygon or Point with radius), name, kind, ...",
                                json_schema_extra=FENCE_SCHEMA),
) -> dict[str, Any]:  # fmt: skip
    try:
        fence = parse_fence(fence_id, body, safety.evaluator.settings.default_kind)
    except FenceError as e:
        raise BadInput(str(e), field=e.field) from e
    await safety.put_fence(fence)
    return _out(safety, fence)


@router.delete("/fences/{fence_id}")
async def delete_fence(fence_id: str, _: WriteAuth, safety: SafetyDep) -> dict[str, Any]:
    if not await safety.delete_fence(fence_id):
        raise NotFound(f"no API fence {fence_id!r}")
    return {"status": "ok", "deleted": fence_id}


@router.get("/safety/settings", summary="proximity threshold, hysteresis defaults, webhooks")
async def get_settings(_: ReadAuth, safety: SafetyDep) -> dict[str, Any]:
    return safety.settings_view()


@router.put("/safety/settings", summary="set them (fields of tracker.safety.SafetySettings, and webhooks)")
async def put_settings(
    _: WriteAuth, safety: SafetyDep, body: dict[str, Any] = Body(..., json_schema_extra=settings_schema())
) -> dict[str, Any]:
    return await safety.put_settings(body)
