"""Safety events: ``GET /api/v1/events`` from the store, and the two WebSocket streams.

- ``GET /api/v1/events?kind=fence|proximity&person=&session=&since_ns=&limit=``: stored events in
  time order, omlox objects (FenceEvent / CollisionEvent); ``since_ns`` is exclusive, so a client
  pages with ``since_ns = next_since_ns``.
- ``WS /api/v1/stream/fence_events`` and ``WS /api/v1/stream/collision_events``: each message one
  omlox FenceEvent / CollisionEvent as JSON, as it is raised (a too slow subscriber loses the oldest).
  Token: ``?token=`` or the Authorization header, read scope.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from typing import Any, Literal

from fastapi import APIRouter, Query, WebSocket, WebSocketDisconnect

from server.auth import READ, WRITE, ReadAuth, presented_token, scope_of
from server.routes.stream import WS_POLICY_VIOLATION
from server.safety import STREAMS, SafetyDep
from server.store.safety import MAX_EVENTS_LIMIT

router = APIRouter(prefix="/api/v1", tags=["events"])

#: The event kinds (the ``kind`` query parameter).
KINDS = ("fence", "proximity")


@router.get("/events", summary="stored fence and proximity events (omlox objects), in time order")
async def get_events(
    _: ReadAuth,
    safety: SafetyDep,
    kind: Literal["fence", "proximity"] | None = Query(None, description="fence | proximity"),
    person: str | None = Query(
        None, description="events of this person (either side of a person–person alert)"
    ),
    session: str | None = Query(None, description="events of this session"),
    since_ns: int | None = Query(
        None, ge=-(2**63), le=2**63 - 1, description="only events with time_ns > this"
    ),
    limit: int = Query(1000, ge=1, le=MAX_EVENTS_LIMIT),
) -> dict[str, Any]:
    rows = await asyncio.to_thread(
        safety.events, kind=kind, person=person, since_ns=since_ns, limit=limit, session_id=session
    )
    evs = [r.omlox for r in rows]
    return {"events": evs, "next_since_ns": evs[-1]["time_ns"] if evs else since_ns}


async def _stream(ws: WebSocket, name: str) -> None:
    if scope_of(ws.app.state.settings, presented_token(ws)) not in (READ, WRITE):
        await ws.accept()
        await ws.close(code=WS_POLICY_VIOLATION, reason="missing or wrong token")
        return
    svc = getattr(ws.app.state, "safety", None)
    await ws.accept()
    if svc is None:
        await ws.close(code=1011, reason="the safety service is not running")
        return
    q = svc.subscribe(STREAMS[name])

    async def send() -> None:
        while True:
            for ev in await q.get():
                await ws.send_text(json.dumps(ev))

    async def until_closed() -> None:
        while (await ws.receive())["type"] != "websocket.disconnect":
            pass

    tasks = [asyncio.ensure_future(send()), asyncio.ensure_future(until_closed())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for t in tasks:
            t.cancel()
        svc.unsubscribe(q)
        for t in tasks:
            with contextlib.suppress(asyncio.CancelledError, WebSocketDisconnect, RuntimeError):
                await t


@router.websocket("/stream/fence_events")
async def fence_events(ws: WebSocket) -> None:
    await _stream(ws, "fence_events")


@router.websocket("/stream/collision_events")
async def collision_events(ws: WebSocket) -> None:
    await _stream(ws, "collision_events")
