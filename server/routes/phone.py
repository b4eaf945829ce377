"""The browser phone logger: ``GET /phone`` (the page) and ``GET /phone/phone.js`` (its script).

The page (web/phone.html, web/phone.js) turns a phone's browser into a logger: it reads the motion
sensors and posts Sensor Logger push messages to ``/api/v1/ingest/sensorlogger`` with the
``?token=`` of its own address. Serving it needs no token (it holds no data); the posts do.
Browsers give motion sensors only to secure pages: serve over HTTPS on a LAN (docs/loggers.md).
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import HTMLResponse, Response

#: Folder of the page's files.
WEB_DIR = Path(__file__).resolve().parents[2] / "web"
#: The page must always be fetched fresh (a stale script would post an old format).
NO_CACHE = {"Cache-Control": "no-cache"}

router = APIRouter(tags=["phone"])


@cache
def _read(name: str) -> str:
    return (WEB_DIR / name).read_text(encoding="utf-8")


@router.get("/phone", response_class=HTMLResponse, summary="Browser phone logger page")
def phone_page() -> HTMLResponse:
    """The page: open it on the phone as ``https://HOST:PORT/phone?token=TOKEN`` and press Start."""
    return HTMLResponse(_read("phone.html"), headers=NO_CACHE)


@router.get(
    "/phone/phone.js",
    response_class=Response,
    responses={200: {"description": "the script", "content": {"text/javascript": {}}}},
    summary="Browser phone logger script",
)
def phone_script() -> Response:
    """The page's script."""
    return Response(_read("phone.js"), media_type="text/javascript", headers=NO_CACHE)
