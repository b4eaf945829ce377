"""WS /api/v1/stream/positions: every new pose as an omlox-style Location object (DESIGN.md).

Query: ``token`` (read scope), ``source`` (comma-separated, default ``fused``). Each WebSocket
message is one JSON Location; a subscriber too slow to keep up loses the oldest poses.
"""

from __future__ import annotations

import asyncio
import contextlib
import json

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from server.auth import READ, presented_token, scope_of

router = APIRouter(prefix="/api/v1/stream", tags=["stream"])

#: WebSocket close code for a refused token (RFC 6455 "policy violation").
WS_POLICY_VIOLATION = 1008
SOURCES = {"fused", "pdr", "uwb"}


@router.websocket("/positions")
async def positions(ws: WebSocket, source: str = "fused") -> None:
    settings = ws.app.state.settings
    if scope_of(settings, presented_token(ws)) not in (READ, "write"):
        await ws.accept()  # then close with a reason every client can read
        await ws.close(code=WS_POLICY_VIOLATION, reason="missing or wrong token")
        return
    wanted = {s.strip() for s in source.split(",")} & SOURCES or {"fused"}
    runtime = ws.app.state.runtime
    await ws.accept()
    q = runtime.subscribe(wanted)

    async def send_poses() -> None:
        while True:
            for loc in await q.get():
                await ws.send_text(json.dumps(loc))

    async def until_closed() -> None:
        while (await ws.receive())["type"] != "websocket.disconnect":
            pass

    tasks = [asyncio.ensure_future(send_poses()), asyncio.ensure_future(until_closed())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for t in tasks:
            t.cancel()
        runtime.unsubscribe(q)
        for t in tasks:
            with contextlib.suppress(asyncio.CancelledError, WebSocketDisconnect, RuntimeError):
                await t
