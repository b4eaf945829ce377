"""Persons: each with a phone (device id) and a UWB tag; the list shows each one's latest pose."""

from __future__ import annotations

import math
import time
from typing import Any

from fastapi import APIRouter, Path
from pydantic import BaseModel, Field

from server.auth import ReadAuth, WriteAuth
from server.deps import RuntimeDep, StoreDep
from server.errors import BadInput
from server.runtime import PersonView
from server.store import Person

router = APIRouter(prefix="/api/v1/persons", tags=["persons"])

ID_PATTERN = r"^[A-Za-z0-9_.:\-]{1,100}$"


class PersonIn(BaseModel):
    name: str | None = Field(None, max_length=200)
    device_id: str | None = Field(
        None, min_length=1, max_length=200, description="phone (Sensor Logger deviceId)"
    )
    tag_id: str | None = Field(None, min_length=1, max_length=200, description="UWB tag id")


def _num(v: float) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


def person_json(p: Person, view: PersonView | None) -> dict[str, Any]:
    """A person with the runtime's latest pose, activity, speed and data age."""
    out: dict[str, Any] = {
        "id": p.id,
        "name": p.name,
        "device_id": p.device_id,
        "tag_id": p.tag_id,
        "auto": p.auto,
    }
    if view is None:
        out.update(
            pose=None,
            position=None,
            frame=None,
            activity=None,
            speed_m_s=None,
            data_age_s=None,
            session_id=None,
        )
        return out
    # A track started with no UWB is in a frame of its own until a fix places it: no position on
    # the site yet (frame "relative"; its steps, activity and speed still show).
    pose = view.site_pose
    snap = view.snapshot
    relative = view.relative
    out["session_id"] = view.session_id
    out["frame"] = "relative" if relative else "site"
    out["pose"] = (
        None
        if pose is None
        else {"t_ns": pose.t_ns, "x": _num(pose.x), "y": _num(pose.y), "heading_rad": _num(pose.heading),
              "source": pose.source}
    )  # fmt: skip
    # The filter's latest state (moved by every UWB fix, not only at steps): what the map draws.
    out["position"] = (
        None
        if snap is None or snap.t_ns is None or relative
        else {"t_ns": snap.t_ns, "x": _num(snap.x), "y": _num(snap.y), "heading_rad": _num(snap.heading)}
    )
    out["activity"] = snap.activity if snap is not None else None
    out["speed_m_s"] = _num(snap.speed) if snap is not None else None
    out["steps"] = snap.steps if snap is not None else None
    out["data_age_s"] = (
        None if view.last_received_ns is None else (time.time_ns() - view.last_received_ns) / 1e9
    )
    out["lag_s"] = view.lag_s
    return out


@router.get("", summary="every person with latest pose, activity, speed, data age")
def list_persons(_: ReadAuth, store: StoreDep, runtime: RuntimeDep) -> list[dict[str, Any]]:
    views = runtime.views()
    return [person_json(p, views.get(p.id)) for p in store.persons()]


@router.get("/{person_id}")
def get_person(person_id: str, _: ReadAuth, store: StoreDep, runtime: RuntimeDep) -> dict[str, Any]:
    return person_json(store.person(person_id), runtime.view(person_id))


@router.put("/{person_id}", summary="create or update a person (a device or tag moves to this person)")
def put_person(
    body: PersonIn,
    _: WriteAuth,
    store: StoreDep,
    runtime: RuntimeDep,
    person_id: str = Path(pattern=ID_PATTERN),
) -> dict[str, Any]:
    if body.device_id is None and body.tag_id is None and body.name is None:
        raise BadInput("give at least one of name, device_id, tag_id", field="body")
    # Only the persons that lose a device or tag to this one restart (None matches nobody: a person
    # without a phone must not be restarted by a PUT without device_id).
    before = {
        p.id
        for p in store.persons()
        if (body.device_id is not None and p.device_id == body.device_id)
        or (body.tag_id is not None and p.tag_id == body.tag_id)
    }
    store.put_person(Person(person_id, body.name, body.device_id, body.tag_id, auto=False))
    for pid in before | {person_id}:
        runtime.forget(pid)
    return person_json(store.person(person_id), None)
