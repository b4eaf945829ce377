"""HTTP ingest in several processes (``humantrack serve --ingest-workers N``, issue 10).

``N`` ingest processes share ``ingest_port`` (each binds it with ``SO_REUSEPORT``; the kernel
spreads connections over them). Each serves only ``POST /api/v1/ingest/{sensorlogger,imu,uwb}``
(and ``GET /healthz``) with a bare ASGI app under uvicorn: it checks the token and the body size,
parses a Sensor Logger body into its columnar batch (:func:`server.parse.sensorlogger_batch`),
and forwards the batch (``imu`` and ``uwb`` bodies raw) over a Unix socket to the main process.
The main process (:class:`IngestHub`, in the app's event loop) commits it through the one store
writer, hands it to the runtime, and answers; only then does the ingest process reply 200. So a
200 still means committed, whichever process is killed: an ingest process killed mid-request
never replied, and the client's retry is stored once (duplicates are found by message id).

The main process keeps everything else: the full API on ``port`` (ingest too), the store writer,
the runtime and its tracker workers, the WebSocket streams, the reports, the safety service and
the live map. It restarts an ingest process that died; an ingest process exits when the main
process is gone (its socket closes).

Frames on the socket: a 4-byte big-endian length, then a pickle (both ends are this program).
Request ``(id, route, kind, data, received_ns)`` with kind ``'batch'`` (data: ``(PhoneBatch,
ParseStats)``) or ``'raw'`` (data: the body); reply ``(id, status, body, headers)``.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
import multiprocessing as mp
import os
import pickle
import shutil
import socket
import struct
import tempfile
import time
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs

import orjson

from server.auth import WRITE, scope_of
from server.config import Settings
from server.errors import (
    SENSOR_LOGGER_MESSAGE_STATUS,
    HumantrackError,
    Unauthorized,
    error_body,
    error_headers,
)
from tracker.types import Site

log = logging.getLogger("humantrack.ingest")

#: The routes an ingest process serves (under /api/v1/ingest/).
ROUTES = ("sensorlogger", "imu", "uwb")
PREFIX = "/api/v1/ingest/"
#: How often (s) the main process checks its ingest processes, and an ingest process waits for the
#: main process's socket at start.
CHECK_S = 1.0
CONNECT_WAIT_S = 60.0
_LEN = struct.Struct(">I")


async def _read_frame(reader: asyncio.StreamReader) -> Any:
    (n,) = _LEN.unpack(await reader.readexactly(_LEN.size))
    return pickle.loads(await reader.readexactly(n))


def _frame(obj: Any) -> bytes:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    return _LEN.pack(len(data)) + data


def _error_reply(exc: HumantrackError, route: str) -> tuple[int, bytes, dict[str, str]]:
    """Status, body and headers of an error, as the main app's handlers answer it."""
    headers = error_headers(exc) or {}
    if exc.for_phone and route == "sensorlogger":
        return SENSOR_LOGGER_MESSAGE_STATUS, exc.detail.encode(), {**headers, "content-type": "text/plain"}
    body = orjson.dumps(error_body(exc.status, exc.detail, exc.field))
    return exc.status, body, {**headers, "content-type": "application/json"}


# ---------------------------------------------------------------------- main process side


class IngestHub:
    """In the main process: the Unix socket the ingest processes forward to, and the processes."""

    def __init__(self, app: Any) -> None:
        self.app = app
        self.settings: Settings = app.state.settings
        self.dir = Path(tempfile.mkdtemp(prefix="humantrack-ingest-"))  # short: Unix socket paths are limited
        self.path = self.dir / "hub.sock"
        self.procs: list[Any] = []
        self.restarts = 0
        self._server: asyncio.AbstractServer | None = None
        self._monitor: asyncio.Task[None] | None = None
        self._tasks: set[asyncio.Task[None]] = set()

    async def start(self) -> None:
        self._server = await asyncio.start_unix_server(self._serve, path=str(self.path))
        self.procs = [self._spawn(i) for i in range(self.settings.ingest_workers)]
        self._monitor = asyncio.create_task(self._watch())

    def _spawn(self, i: int) -> Any:
        p = mp.get_context("spawn").Process(
            target=worker_main,
            args=(self.settings, str(self.path), i, os.getpid()),
            name=f"ingest-{i}",
            daemon=True,
        )
        p.start()
        return p

    async def _watch(self) -> None:
        while True:
            await asyncio.sleep(CHECK_S)
            for i, p in enumerate(self.procs):
                if not p.is_alive():
                    log.error("ingest process %d died (exit %s); starting another", i, p.exitcode)
                    p.join(0)
                    self.restarts += 1
                    self.procs[i] = self._spawn(i)

    async def stop(self) -> None:
        if self._monitor is not None:
            self._monitor.cancel()
        for p in self.procs:
            if p.is_alive():
                p.terminate()
        for p in self.procs:
            await asyncio.to_thread(p.join, 5.0)
            if p.is_alive():
                p.kill()
        if self._server is not None:
            self._server.close()
        shutil.rmtree(self.dir, ignore_errors=True)

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            while True:
                req = await _read_frame(reader)
                t = asyncio.create_task(self._answer(req, writer))
                self._tasks.add(t)
                t.add_done_callback(self._tasks.discard)
        except (asyncio.IncompleteReadError, ConnectionError):
            pass  # the ingest process is gone; its unanswered requests were never acknowledged
        finally:
            writer.close()

    async def _answer(self, req: tuple[int, str, str, Any, int], writer: asyncio.StreamWriter) -> None:
        from server.routes import ingest

        rid, route, kind, data, received_ns = req
        st = self.app.state
        args = (st.store, st.runtime, st.settings, st.metrics)
        try:
            if kind == "batch":
                batch, stats = data
                body = await ingest.phone(route, batch, stats, *args)
            elif kind == "uwb":
                batches, stats = data
                body = await ingest.store_uwb(batches, stats, *args)
            elif route == "imu":
                body = await ingest.imu(data, received_ns, *args)
            else:
                body = await ingest.uwb(data, received_ns, *args)
            reply = (
                rid,
                200,
                orjson.dumps(body, option=orjson.OPT_SERIALIZE_NUMPY),
                {"content-type": "application/json"},
            )
        except HumantrackError as e:
            reply = (rid, *_error_reply(e, route))
        except Exception as e:  # noqa: BLE001 - answered 500, as the main app would
            log.exception("forwarded ingest failed")
            reply = (
                rid,
                500,
                orjson.dumps(error_body(500, f"{type(e).__name__}: {e}")),
                {"content-type": "application/json"},
            )
        with contextlib.suppress(ConnectionError, RuntimeError):
            writer.write(_frame(reply))


# ---------------------------------------------------------------------- ingest process side


class IngestApp:
    """The ASGI app of one ingest process: check, parse, forward, reply."""

    def __init__(self, settings: Settings, hub_path: str, index: int) -> None:
        self.settings = settings
        self.hub_path = hub_path
        self.index = index
        self._ids = itertools.count()
        self._waiting: dict[int, asyncio.Future[tuple[int, bytes, dict[str, str]]]] = {}
        self._writer: asyncio.StreamWriter | None = None
        from server.store import Store

        self._store = Store(settings.db, settings.sqlite_synchronous).open_reader()  # frames, site
        self._site_json: str | None = None
        self._site_parsed: Site | None = None

    async def _connect(self) -> None:
        deadline = time.monotonic() + CONNECT_WAIT_S
        while True:
            try:
                reader, self._writer = await asyncio.open_unix_connection(self.hub_path)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                await asyncio.sleep(0.1)
        asyncio.create_task(self._replies(reader))

    async def _replies(self, reader: asyncio.StreamReader) -> None:
        try:
            while True:
                rid, status, body, headers = await _read_frame(reader)
                fut = self._waiting.pop(rid, None)
                if fut is not None and not fut.done():
                    fut.set_result((status, body, headers))
        except (asyncio.IncompleteReadError, ConnectionError):
            pass
        log.warning("ingest process %d: the main process is gone; exiting", self.index)
        os._exit(0)  # its waiting requests were never acknowledged: their clients retry

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] == "lifespan":
            while True:
                msg = await receive()
                if msg["type"] == "lifespan.startup":
                    await self._connect()
                    await send({"type": "lifespan.startup.complete"})
                elif msg["type"] == "lifespan.shutdown":
                    await send({"type": "lifespan.shutdown.complete"})
                    return
        if scope["type"] != "http":
            return
        status, body, headers = await self._handle(scope, receive)
        hdrs = [(k.lower().encode(), v.encode()) for k, v in headers.items()]
        hdrs.append((b"content-length", str(len(body)).encode()))
        await send({"type": "http.response.start", "status": status, "headers": hdrs})
        await send({"type": "http.response.body", "body": body})

    async def _handle(self, scope: dict[str, Any], receive: Any) -> tuple[int, bytes, dict[str, str]]:
        from server.errors import BodyTooLarge, Busy, NotFound
        from server.parse import parse_uwb, sensorlogger_batch

        received_ns = time.time_ns()
        path: str = scope["path"]
        route = path[len(PREFIX) :].strip("/") if path.startswith(PREFIX) else ""
        try:
            if scope["method"] == "GET" and path == "/healthz":
                return (
                    200,
                    orjson.dumps({"status": "ok", "ingest_process": self.index}),
                    {"content-type": "application/json"},
                )
            if scope["method"] != "POST" or route not in ROUTES:
                raise NotFound(
                    f"{scope['method']} {path}: this port serves only POST {PREFIX}{{{','.join(ROUTES)}}}; "
                    f"the API is on port {self.settings.port}",
                    field="path",
                )
            self._auth(scope)
            body = await self._body(receive)
            if body is None:
                raise BodyTooLarge(f"request body is over the limit of {self.settings.max_body_bytes} bytes")
            if len(self._waiting) >= self.settings.ingest_inflight_max:
                raise Busy(
                    f"{len(self._waiting)} requests waiting for the store; retry later",
                    self.settings.retry_after_s,
                )
            if self._writer is None or self._writer.is_closing():
                raise Busy("the server is restarting", self.settings.retry_after_s)
            if route == "sensorlogger":
                parsed = sensorlogger_batch(
                    body, received_ns, self.settings.max_clock_skew_s, self._store.session_frame
                )
                if parsed is None:
                    return (
                        200,
                        orjson.dumps({"status": "ok", "test": True}),
                        {"content-type": "application/json"},
                    )
                parsed[0].pack()  # the stored form is made here, not in the store's one writer thread
                parsed[0].t_range()
                req: tuple[int, str, str, Any, int] = (next(self._ids), route, "batch", parsed, received_ns)
            elif route == "uwb":
                uwb = parse_uwb(body, received_ns, self._site(), self.settings)
                for b in uwb[0]:  # made here, not in the main process
                    b.pack()
                    b.t_range()
                req = (next(self._ids), route, "uwb", uwb, received_ns)
            else:
                req = (next(self._ids), route, "raw", body, received_ns)
            fut: asyncio.Future[tuple[int, bytes, dict[str, str]]] = (
                asyncio.get_running_loop().create_future()
            )
            self._waiting[req[0]] = fut
            self._writer.write(_frame(req))
            return await fut
        except HumantrackError as e:
            return _error_reply(e, route)

    def _site(self) -> Site | None:
        """The stored site, for the UWB fixes' site check (the main process's runtime keeps the
        same one: a PUT /api/v1/site stores it first); parsed again only when its text changed."""
        text = self._store.site_json()
        if text != self._site_json:
            self._site_parsed = None if text is None else Site.from_dict(orjson.loads(text))
            self._site_json = text
        return self._site_parsed

    def _auth(self, scope: dict[str, Any]) -> None:
        from server.errors import Forbidden

        token: str | None = None
        for k, v in scope.get("headers", []):
            if k == b"authorization":
                scheme, _, value = v.decode("latin-1").partition(" ")
                if scheme.lower() == "bearer" and value.strip():
                    token = value.strip()
        if token is None:
            token = (parse_qs(scope.get("query_string", b"").decode("latin-1")).get("token") or [None])[0]
        scope_ = scope_of(self.settings, token)
        if scope_ is None:
            raise Unauthorized(
                "missing or wrong token: send 'Authorization: Bearer <token>' or add ?token=<token> to the URL"
            )
        if scope_ != WRITE:
            raise Forbidden("this token can only read; writing needs the write token")

    async def _body(self, receive: Any) -> bytes | None:
        chunks: list[bytes] = []
        size = 0
        while True:
            msg = await receive()
            if msg["type"] == "http.disconnect":
                return b""
            chunk = msg.get("body", b"")
            size += len(chunk)
            if size > self.settings.max_body_bytes:
                return None
            chunks.append(chunk)
            if not msg.get("more_body", False):
                return b"".join(chunks)


def reuseport_socket(host: str, port: int) -> socket.socket:
    """A listening TCP socket on ``host:port`` that other processes may bind too (``SO_REUSEPORT``)."""
    sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
    sock.bind((host, port))
    sock.listen(2048)
    sock.set_inheritable(True)
    return sock


def _exit_with(parent_pid: int) -> None:
    """Exit as soon as the main process is gone (also while still starting, before its socket is up)."""
    while os.getppid() == parent_pid:
        time.sleep(CHECK_S)
    os._exit(0)


def worker_main(settings: Settings, hub_path: str, index: int, parent_pid: int) -> None:
    """One ingest process: uvicorn with :class:`IngestApp` on the shared ingest port."""
    import threading

    import uvicorn

    threading.Thread(target=_exit_with, args=(parent_pid,), daemon=True).start()

    sock = reuseport_socket(settings.host, settings.ingest_port_used)
    config = uvicorn.Config(
        IngestApp(settings, hub_path, index),
        log_level="warning",
        access_log=False,
        lifespan="on",
        ssl_certfile=str(settings.ssl_certfile) if settings.ssl_certfile else None,
        ssl_keyfile=str(settings.ssl_keyfile) if settings.ssl_keyfile else None,
    )
    # Ctrl-C in a terminal reaches every process of the group: uvicorn shuts down gracefully
    # (it stops taking connections, in-flight requests are answered or fail unacknowledged), then
    # re-raises KeyboardInterrupt, which would print a traceback per process.
    with contextlib.suppress(KeyboardInterrupt):
        uvicorn.Server(config).run(sockets=[sock])
