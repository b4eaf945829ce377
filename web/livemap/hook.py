"""Hooking the live map onto the server app: ``humantrack serve`` and ``humantrack demo`` call :func:`attach`.

The map starts after the store and runtime (on the app's startup callbacks, ``server/app.py``), on
127.0.0.1:``settings.map_port`` only, and stops before them: browsers reach it through the app's
``/map/`` routes (``server/routes/livemap.py``), which check the read token first. It reads the
runtime and the store through :class:`web.adapter.RuntimeAdapter`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from tracker.types import Site
from web.adapter import RuntimeAdapter
from web.livemap.map import LiveMap

#: Drawn when no site is stored yet: one anchor at the origin, so the map has a floor to show.
EMPTY_SITE = Site(anchors=(), name="no site yet")
#: viser listens here only: nobody reaches it but the app's token-checked ``/map/`` proxy.
INTERNAL_HOST = "127.0.0.1"


def map_url(settings: Any, host: str | None = None) -> str:
    """The live map's URL for a browser, with the read token when auth is on.

    settings: ``server.config.Settings`` (``host``, ``port``, ``ssl_certfile``, ``read_token``).
    host: the host name to put in the URL (default ``settings.host``).
    """
    scheme = "https" if getattr(settings, "ssl_certfile", None) else "http"
    q = f"?token={settings.read_token}" if settings.auth and settings.read_token else ""
    return f"{scheme}://{host or settings.host}:{settings.port}/map/{q}"


def attach(app: Any, settings: Any) -> None:
    """Start the live map when the app starts and stop it when it stops (``app.state`` hooks).

    settings: ``server.config.Settings`` (``map_port``; ``site`` for a floor-plan base path).
    The running map is ``app.state.livemap``; its URL for people is :func:`map_url`.
    """

    def started(app: Any) -> None:
        adapter = RuntimeAdapter(
            app.state.runtime, app.state.store, safety=lambda: getattr(app.state, "safety", None)
        )
        site = adapter.site() or EMPTY_SITE
        base = Path(settings.site).parent if getattr(settings, "site", None) else None
        live = LiveMap(
            site,
            adapter.views,
            host=INTERNAL_HOST,
            port=settings.map_port,
            sessions=adapter.sessions,
            load_session=adapter.load_session,
            site_source=adapter.site,
            floorplan_dir=base,
            safety_source=adapter.safety_view,
        ).start()
        app.state.livemap = live
        print(f"humantrack: live map on {map_url(settings)}", flush=True)

    def stopping(app: Any) -> None:
        live = getattr(app.state, "livemap", None)
        if live is not None:
            live.stop()
            app.state.livemap = None

    app.state.on_started.append(started)
    app.state.on_stopping.append(stopping)
