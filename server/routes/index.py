"""``GET /``: a small server-rendered page (jinja2): persons with their latest position and activity,
sessions with links to their track downloads and reports, and a link to the live map.

It needs a read token like the API (``?token=`` in the URL, carried on to every link on the page);
without one it answers 401 with a page that says how to add it.
"""

from __future__ import annotations

import math
import time
from functools import lru_cache
from pathlib import Path
from typing import Any
from urllib.parse import quote

import jinja2
from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse

from server.auth import presented_token, scope_of
from server.deps import RuntimeDep, SettingsDep, StoreDep
from tracker.units import NS_PER_S as NS

router = APIRouter(tags=["pages"])

#: Where the page templates live (web/ owns what people look at).
TEMPLATES = Path(__file__).resolve().parents[2] / "web" / "templates"
#: Sessions listed on the page (newest first).
MAX_SESSIONS = 200


@lru_cache(maxsize=1)
def _env() -> jinja2.Environment:
    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(TEMPLATES), autoescape=jinja2.select_autoescape(["html"])
    )


def _fmt(v: float | None, digits: int = 2) -> str:
    return f"{v:.{digits}f}" if v is not None and math.isfinite(v) else "–"


def _when(t_ns: int | None) -> str:
    if t_ns is None:
        return "–"
    return time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(t_ns / NS))


def page_context(store: Any, runtime: Any, map_url: str | None, token: str | None) -> dict[str, Any]:
    """What the template shows (plain values, so it can be tested without HTML)."""
    now = time.time_ns()
    views = runtime.views()
    persons = []
    for p in store.persons():
        v = views.get(p.id)
        snap = v.snapshot if v is not None else None
        pose = v.site_pose if v is not None else None  # as GET /api/v1/persons reports it
        has_pos = pose is not None
        persons.append(
            {
                "id": p.id,
                "name": p.name or p.id,
                "device_id": p.device_id or "–",
                "tag_id": p.tag_id or "–",
                "x": _fmt(pose.x) if has_pos else "–",
                "y": _fmt(pose.y) if has_pos else "–",
                "activity": snap.activity if snap is not None else "–",
                "speed": _fmt(snap.speed, 1) if snap is not None else "–",
                "data_age": _fmt((now - v.last_received_ns) / NS, 0) + " s"
                if v is not None and v.last_received_ns
                else "–",
            }
        )
    q = f"?token={quote(token)}" if token else ""
    amp = f"&token={quote(token)}" if token else ""
    names = {p["id"]: p["name"] for p in persons}
    sessions = []
    for s in store.sessions()[:MAX_SESSIONS]:
        sid = quote(s.id, safe="")
        base = f"/api/v1/sessions/{sid}"
        span = (s.ended_ns - s.started_ns) / NS if s.started_ns and s.ended_ns else None
        sessions.append(
            {
                "id": s.id,
                "person": names.get(s.person_id or "", s.person_id or "–"),
                "started": _when(s.started_ns),
                "duration": _fmt(span, 0) + " s" if span is not None else "–",
                "samples": s.n_samples,
                "tracks": [
                    (f"{src} {ext}", f"{base}/track.{ext}?source={src}{amp}")
                    for src in ("fused", "pdr", "uwb")
                    for ext in ("csv", "geojson")
                ],
                "report": f"{base}/report.html{q}",
                "json": f"{base}{q}",
            }
        )
    return {
        "persons": persons,
        "sessions": sessions,
        "map_url": map_url,
        "docs_url": "/docs",
        "persons_api": f"/api/v1/persons{q}",
        "now": _when(now),
    }


@router.get(
    "/",
    response_class=HTMLResponse,
    summary="Overview page: persons, sessions, live map link",
    responses={
        401: {"description": "no or a wrong token: a page saying how to add it", "content": {"text/html": {}}}
    },
)
def index(request: Request, store: StoreDep, runtime: RuntimeDep, settings: SettingsDep) -> HTMLResponse:
    token = presented_token(request)
    if scope_of(settings, token) is None:
        html = _env().get_template("login.html").render()
        return HTMLResponse(html, status_code=401)
    map_url = None
    if settings.map_port > 0:  # the token-checked proxy of server/routes/livemap.py
        map_url = "/map/" + (f"?token={quote(token)}" if settings.auth and token else "")
    ctx = page_context(store, runtime, map_url, token if settings.auth else None)
    return HTMLResponse(_env().get_template("index.html").render(**ctx))
