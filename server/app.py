"""``create_app(settings)``: the FastAPI app. Its lifespan opens the store, then the runtime, then runs
the startup callbacks (the live map attaches here); it closes them in reverse order.

Hooks for other parts (e.g. ``server/cli/demo.py`` attaching the viser live map)::

    app = create_app(settings)
    app.state.on_started.append(lambda app: start_map(app.state.runtime, app.state.store))
    app.state.on_stopping.append(lambda app: stop_map())

Callbacks get the app; they may be plain functions or coroutines. ``on_started`` runs after the
store and runtime are up (``app.state.store``, ``app.state.runtime``, ``app.state.settings``,
``app.state.metrics``); ``on_stopping`` runs before they close.
"""

from __future__ import annotations

import gc
import inspect
import json
import time
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from server import safety  # issue 11: fences, robots, safety events
from server.config import Settings
from server.errors import document_errors, error_body, install_handlers
from server.parse import clock_window_schema
from server.prometheus import Metrics
from server.routes import (  # issue 11
    events,
    fences,
    health,
    index,
    ingest,
    livemap,
    persons,
    phone,
    reports,
    robots,
    sessions,
    site,
    stream,
)
from server.runtime import Runtime, TrackerFactory
from server.store import Store
from tracker.types import Site

#: Paths whose latency goes into ``humantrack_ingest_latency_seconds``.
INGEST_PREFIX = "/api/v1/ingest/"


class BodyLimit:
    """ASGI middleware: 413 when Content-Length or the bytes actually sent exceed the limit.

    Reads the whole body first (ingest bodies are small and are read whole anyway), then replays it
    to the app, so a too-large body never reaches a route. Also times ingest requests.
    """

    def __init__(self, app: ASGIApp, max_bytes: int, metrics: Metrics) -> None:
        self.app = app
        self.max_bytes = max_bytes
        self.metrics = metrics

    async def _too_large(self, send: Send, size: str) -> None:
        body = json.dumps(
            error_body(413, f"request body {size} is over the limit of {self.max_bytes} bytes")
        ).encode()
        await send({"type": "http.response.start", "status": 413,
                    "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                                (b"connection", b"close")]})  # fmt: skip
        await send({"type": "http.response.body", "body": body})

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] in ("GET", "HEAD", "OPTIONS"):
            await self.app(scope, receive, send)
            return
        t0 = time.perf_counter()
        for name, value in scope.get("headers", []):
            if name == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    declared = 0
                if declared > self.max_bytes:
                    await self._too_large(send, f"of {declared} bytes (Content-Length)")
                    return
        chunks: list[bytes] = []
        size = 0
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > self.max_bytes:
                await self._too_large(send, "sent")
                return
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        body = b"".join(chunks)
        sent = False

        async def replay() -> Message:
            nonlocal sent
            if not sent:
                sent = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        path: str = scope.get("path", "")
        if not path.startswith(INGEST_PREFIX):
            await self.app(scope, replay, send)
            return
        route = path[len(INGEST_PREFIX) :].strip("/") or "unknown"

        async def timed_send(message: Message) -> None:
            if message["type"] == "http.response.start" and route in ("sensorlogger", "imu", "uwb"):
                self.metrics.ingest_latency.labels(route).observe(time.perf_counter() - t0)
            await send(message)

        await self.app(scope, replay, timed_send)


async def _call(fn: Callable[[FastAPI], Any], app: FastAPI) -> None:
    result = fn(app)
    if inspect.isawaitable(result):
        await result


def tune_process(settings: Settings) -> None:
    """Process-wide settings of a server process (``serve``, ``demo``): the garbage collector's
    thresholds (``gc_thresholds``). Not done by :func:`create_app`, which tests and tools call
    inside their own processes."""
    gc.set_threshold(*settings.gc_thresholds)


def create_app(settings: Settings, tracker_factory: TrackerFactory | None = None) -> FastAPI:
    """Build the app. ``settings`` should already carry tokens (``Settings.with_tokens``) when auth is on.

    tracker_factory: how the runtime makes a tracker for a person (default ``PersonTracker``).
    """
    metrics = Metrics()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        store = Store(settings.db, settings.sqlite_synchronous, settings.write_batch_max).open()
        app.state.store = store
        try:
            if settings.site is not None:
                store.put_site(Site.from_dict(json.loads(settings.site.read_text())))
            runtime = Runtime(store, settings, metrics, tracker_factory)
            app.state.runtime = runtime
            runtime.start()
            hub = None
            try:
                if settings.ingest_workers > 0:  # issue 10: ingest processes forward to this one
                    from server.ingest_procs import IngestHub

                    hub = app.state.ingest_hub = IngestHub(app)
                    await hub.start()
                for fn in list(app.state.on_started):
                    await _call(fn, app)
                yield
            finally:
                if hub is not None:
                    await hub.stop()
                for fn in reversed(list(app.state.on_stopping)):
                    await _call(fn, app)
                runtime.stop()
        finally:
            store.close()

    app = FastAPI(
        title="humantrack",
        version="0.1.0",
        summary="Phones and UWB streamed in; one PDR+UWB tracker per person; every session in SQLite.",
        lifespan=lifespan,
    )
    app.state.settings = settings
    app.state.metrics = metrics
    #: startup / shutdown callbacks (the live map attaches here; see the module docstring)
    app.state.on_started = []
    app.state.on_stopping = []
    install_handlers(app)
    app.add_middleware(BodyLimit, max_bytes=settings.max_body_bytes, metrics=metrics)
    modules = (health, ingest, persons, site, sessions, stream, reports, phone, index, livemap)
    safety_modules = (fences, robots, events)  # issue 11
    # every 4xx/5xx in the OpenAPI schema, with its body (server/errors.py)
    document_errors(m.router for m in (*modules, *safety_modules))
    for module in modules:
        app.include_router(module.router)
    # issue 11: the safety service (fences, robots, events) and its routes
    safety.install(app, settings.webhooks)
    for module in safety_modules:
        app.include_router(module.router)

    def openapi_now() -> dict[str, Any]:
        """The schema with the time window the server accepts right now (server/parse.py)."""
        return clock_window_schema(FastAPI.openapi(app), time.time_ns(), settings.max_clock_skew_s)

    app.openapi = openapi_now  # type: ignore[method-assign]
    return app
