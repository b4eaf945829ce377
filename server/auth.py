"""Bearer-token authentication with two scopes.

- write: ingest and configuration (persons, site); also allows reading.
- read: the API, tracks, reports and the position stream.

The token comes as ``Authorization: Bearer <token>`` or as ``?token=<token>`` in the URL (Sensor
Logger can only set a URL). The check runs as a dependency, before the body is read, so a refused
request stores nothing.
"""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends
from starlette.requests import HTTPConnection

from server.config import Settings
from server.errors import Forbidden, Unauthorized

READ = "read"
WRITE = "write"


def presented_token(conn: HTTPConnection) -> str | None:
    """The token a request carries (header first, then the query string), or None."""
    header = conn.headers.get("authorization")
    if header:
        scheme, _, value = header.partition(" ")
        if scheme.lower() == "bearer" and value.strip():
            return value.strip()
    tok = conn.query_params.get("token")
    return tok or None


def _eq(a: str | None, b: str | None) -> bool:
    return a is not None and b is not None and hmac.compare_digest(a.encode(), b.encode())


def scope_of(settings: Settings, token: str | None) -> str | None:
    """The scope a token grants (WRITE, READ) or None for an unknown token."""
    if not settings.auth:
        return WRITE
    if _eq(token, settings.token):
        return WRITE
    if _eq(token, settings.read_token):
        return READ
    return None


def _check(conn: HTTPConnection, need: str) -> str:
    settings: Settings = conn.app.state.settings
    scope = scope_of(settings, presented_token(conn))
    if scope is None:
        raise Unauthorized(
            "missing or wrong token: send 'Authorization: Bearer <token>' or add ?token=<token> to the URL"
        )
    if need == WRITE and scope != WRITE:
        raise Forbidden("this token can only read; writing needs the write token")
    return scope


async def require_read(conn: HTTPConnection) -> str:
    """Dependency: any valid token (async: no I/O, so no thread-pool hand-off)."""
    return _check(conn, READ)


async def require_write(conn: HTTPConnection) -> str:
    """Dependency: the write token (async: no I/O, so no thread-pool hand-off)."""
    return _check(conn, WRITE)


ReadAuth = Annotated[str, Depends(require_read)]
WriteAuth = Annotated[str, Depends(require_write)]
