"""``/map/``: the live map behind the read token (issue 12, item 3).

The viser server listens on 127.0.0.1 only, on an internal port (``Settings.map_port``); these routes
check the token and then pass the page (HTTP) and the scene (WebSocket) through to it. viser's page
opens its WebSocket at the page's URL without the query string, so a page request that carries the
token in ``?token=`` also sets it as a cookie (HttpOnly, SameSite=Strict, path ``/map``) that the
browser sends with the WebSocket upgrade. A request or upgrade without a valid token gets 401 and
never reaches viser. The routes are not in the OpenAPI schema: they serve viser's own client.
"""

from __future__ import annotations

import asyncio
import contextlib
from typing import Any

import httpx
import websockets
from fastapi import APIRouter, Request, WebSocket
from fastapi.responses import RedirectResponse, Response
from starlette.requests import HTTPConnection
from starlette.websockets import WebSocketDisconnect

from server.auth import presented_token, scope_of
from server.errors import NotFound, Unauthorized

router = APIRouter(tags=["live map"], include_in_schema=False)

#: Where the map is served, and the cookie that carries the token to its WebSocket.
MAP_PATH = "/map"
MAP_COOKIE = "humantrack_map_token"
#: Timeout (s) of a page request passed through to the internal viser server.
UPSTREAM_TIMEOUT_S = 10.0
#: viser's WebSocket message size limit (50 MiB, its own): scene messages can be large.
WS_MAX_BYTES = 50 * 1024 * 1024
#: WebSocket close code for a refused token (4000-4999: application codes; 4401 reads as 401).
WS_UNAUTHORIZED = 4401


def map_token(conn: HTTPConnection) -> str | None:
    """The token a map request carries: header, ``?token=``, then the map cookie."""
    return presented_token(conn) or conn.cookies.get(MAP_COOKIE) or None


def _internal_port(conn: HTTPConnection) -> int:
    live = getattr(conn.app.state, "livemap", None)
    if live is None:
        raise NotFound("the live map is off (serve --map-port 0) or not started yet")
    return int(live.port)


def _check(conn: HTTPConnection) -> str:
    token = map_token(conn)
    if scope_of(conn.app.state.settings, token) is None:
        raise Unauthorized("the live map needs the read token: open /map/?token=<read token>")
    return token or ""


@router.get(MAP_PATH)
async def map_root(request: Request) -> Response:
    """``/map`` -> ``/map/`` (keeping the query): viser's page must end in a slash."""
    q = f"?{request.url.query}" if request.url.query else ""
    return RedirectResponse(f"{MAP_PATH}/{q}", status_code=307)


@router.get(MAP_PATH + "/{path:path}")
async def map_page(request: Request, path: str) -> Response:
    """viser's page and files, after the token check."""
    token = _check(request)
    port = _internal_port(request)
    async with httpx.AsyncClient(timeout=UPSTREAM_TIMEOUT_S) as client:
        r = await client.get(f"http://127.0.0.1:{port}/{path}", headers={"accept-encoding": "identity"})
    keep = {k: v for k, v in r.headers.items() if k.lower() in ("content-type", "cache-control")}
    out = Response(r.content, status_code=r.status_code, headers=keep)
    if request.query_params.get("token"):
        out.set_cookie(MAP_COOKIE, token, path=MAP_PATH, httponly=True, samesite="strict",
                       secure=request.url.scheme == "https")  # fmt: skip
    return out


async def _pump_to_upstream(ws: WebSocket, upstream: Any) -> None:
    while True:
        msg = await ws.receive()
        if msg["type"] == "websocket.disconnect":
            return
        data = msg.get("bytes")
        await upstream.send(data if data is not None else msg.get("text", ""))


async def _pump_to_client(ws: WebSocket, upstream: Any) -> None:
    async for data in upstream:
        if isinstance(data, bytes):
            await ws.send_bytes(data)
        else:
            await ws.send_text(data)


@router.websocket(MAP_PATH)
@router.websocket(MAP_PATH + "/")
async def map_socket(ws: WebSocket) -> None:
    """viser's scene WebSocket, after the token check (refused before the upgrade is accepted)."""
    try:
        _check(ws)
        port = _internal_port(ws)
    except (Unauthorized, NotFound):
        await ws.close(code=WS_UNAUTHORIZED)  # before accept: the upgrade is answered 403
        return
    asked = [p.strip() for p in ws.headers.get("sec-websocket-protocol", "").split(",") if p.strip()]
    try:
        upstream = await websockets.connect(
            f"ws://127.0.0.1:{port}/", subprotocols=asked or None, max_size=WS_MAX_BYTES, compression=None
        )
    except (OSError, websockets.WebSocketException):
        await ws.close(code=1011)
        return
    await ws.accept(subprotocol=upstream.subprotocol)
    tasks = [asyncio.create_task(_pump_to_upstream(ws, upstream)),
             asyncio.create_task(_pump_to_client(ws, upstream))]  # fmt: skip
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for t in tasks:
            t.cancel()
        for t in tasks:
            with contextlib.suppress(asyncio.CancelledError, WebSocketDisconnect, websockets.WebSocketException,
                                     RuntimeError):  # fmt: skip
                await t
        await upstream.close()
        with contextlib.suppress(RuntimeError):
            await ws.close()
