"""Hooking the live map onto the server app: ``humantrack serve`` and ``humantrack demo`` call :func:`attach`.

The map starts after the store and runtime (on the app's startup callbacks, ``server/app.py``), on
``settings.host``:``settings.map_port``, and stops before them. It reads the runtime and the store
through :class:`web.adapter.RuntimeAdapter`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from tracker.types import Site
from web.adapter import RuntimeAdapter
from web.livemap.map import LiveMap

#: Drawn when no site is stored yet: one anchor at the origin, so the map has a floor to show.
EMPTY_SITE = Site(anchors=(), name="no site yet")


def attach(app: Any, settings: Any) -> None:
    """Start the live map when the app starts and stop it when it stops (``app.state`` hooks).

    settings: ``server.config.Settings`` (``host``, ``map_port``; ``site`` for a floor-plan base path).
    The running map is ``app.state.livemap``.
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
            host=settings.host,
            port=settings.map_port,
            sessions=adapter.sessions,
            load_session=adapter.load_session,
            site_source=adapter.site,
            floorplan_dir=base,
            safety_source=adapter.safety_view,
        ).start()
        app.state.livemap = live
        print(f"humantrack: live map on http://{settings.host}:{live.port}/", flush=True)

    def stopping(app: Any) -> None:
        live = getattr(app.state, "livemap", None)
        if live is not None:
            live.stop()
            app.state.livemap = None

    app.state.on_started.append(started)
    app.state.on_stopping.append(stopping)
