"""Phone-logger client: Sensor Logger push messages, an on-disk spool, and a sender that retries.

Behaves like the paper's 80 Hz Android logger and speaks the Sensor Logger HTTP Push format
(../shared/DESIGN.md): samples are batched every ``batch_period_s`` (0.25 s by default) into one
message ``{messageId, sessionId, deviceId, payload: [{name, time, values: {x, y, z}}, ...]}``.

Every message is written to a :class:`Spool` (a small SQLite file, WAL mode) *before* it is sent,
and removed only when the server has acknowledged it with a 2xx. A server outage, a slow server
or a ``kill -9`` of the logger therefore loses nothing: the next :class:`Uploader` on the same
spool resends what is pending, byte for byte, with the same ``messageId``, and the server (which
de-duplicates on ``(deviceId, sessionId, messageId)``) stores each message once.

Reply handling, per POST:

- 2xx: acknowledged, removed from the spool.
- connection error, timeout, 408, 425, 429, 5xx: retried with exponential backoff (jittered,
  seeded), in order, until acknowledged.
- 401, 403: a configuration problem (token), not bad data: kept pending and retried at the
  longest backoff, with the server's text in :attr:`UploadStats.last_error`.
- any other 4xx (400, 413, 422, 499, ...): the server says the message itself is bad; it is
  moved to the spool's ``rejected`` table with the status and reply text, and counted.

The same spool and uploader carry UWB batches for the bridge (``loggers/uwb_bridge.py``).
"""

from __future__ import annotations

import json
import random
import sqlite3
import threading
import time
import uuid
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from tracker.types import ImuChunk

#: Route for Sensor Logger push messages (issue 3).
SENSORLOGGER_ROUTE = "/api/v1/ingest/sensorlogger"
#: Route for UWB master data (issue 3).
UWB_ROUTE = "/api/v1/ingest/uwb"

#: Replies worth retrying: the server is busy, slow or briefly broken.
RETRYABLE_STATUS = frozenset({408, 425, 429})
#: Replies that mean "fix the token", not "fix the data": keep the data, keep trying.
AUTH_STATUS = frozenset({401, 403})
#: Longest reply text kept for a rejected message.
MAX_REPLY_TEXT = 2000


@dataclass(frozen=True)
class UploaderSettings:
    """How the logger batches and retries.

    batch_period_s: a message is made from the samples of this long (Sensor Logger's push period).
    timeout_s: a POST that takes longer counts as failed and is retried (same messageId).
    backoff_initial_s, backoff_factor, backoff_max_s: delay before retry n is
        min(backoff_max_s, backoff_initial_s · backoff_factor^(n−1)), n = consecutive failures.
    backoff_jitter: each delay is multiplied by a uniform factor in [1 − j, 1 + j].
    idle_poll_s: how often an idle sender looks at the spool (new messages also wake it).
    take_limit: messages read from the spool per pass.
    seed: seed of the jitter's random numbers (deterministic backoff schedule).
    """

    batch_period_s: float = 0.25
    timeout_s: float = 5.0
    backoff_initial_s: float = 0.1
    backoff_factor: float = 2.0
    backoff_max_s: float = 5.0
    backoff_jitter: float = 0.1
    idle_poll_s: float = 0.5
    take_limit: int = 64
    seed: int = 0


@dataclass
class UploadStats:
    """What the uploader did (this process only; the spool holds the durable state).

    queued: messages put in the spool.  sent: POSTs attempted.  acknowledged: 2xx replies.
    retried: failed attempts that will be retried.  rejected: messages the server refused (4xx).
    auth_failures: 401/403 replies.  last_error: the latest failure, for display.
    """

    queued: int = 0
    sent: int = 0
    acknowledged: int = 0
    retried: int = 0
    rejected: int = 0
    auth_failures: int = 0
    last_error: str = ""
    latencies_s: list[float] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        """The counters (no latencies) as a plain dict."""
        return {
            "queued": self.queued,
            "sent": self.sent,
            "acknowledged": self.acknowledged,
            "retried": self.retried,
            "rejected": self.rejected,
            "auth_failures": self.auth_failures,
            "last_error": self.last_error,
        }


@dataclass(frozen=True)
class SpoolItem:
    """One message waiting in the spool: its row id, route, unique key and exact body bytes."""

    id: int
    route: str
    key: str
    body: bytes
    attempts: int


_SCHEMA = """
CREATE TABLE IF NOT EXISTS outbox (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    route TEXT NOT NULL,
    key TEXT NOT NULL UNIQUE,
    body BLOB NOT NULL,
    attempts INTEGER NOT NULL DEFAULT 0,
    created_ns INTEGER NOT NULL
);
CREATE TABLE IF NOT EXISTS done (key TEXT PRIMARY KEY, acked_ns INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS rejected (
    key TEXT PRIMARY KEY, route TEXT NOT NULL, body BLOB NOT NULL,
    status INTEGER NOT NULL, reply TEXT NOT NULL, rejected_ns INTEGER NOT NULL
);
CREATE TABLE IF NOT EXISTS meta (name TEXT PRIMARY KEY, value TEXT NOT NULL);
"""


class Spool:
    """Durable outbox of messages, oldest first, in one SQLite file (WAL, synchronous=FULL).

    path: the SQLite file (created with its folder), or ``None`` for an in-memory spool (tests and
    throwaway runs only: it does not survive the process). Safe to share between threads.
    Keys are unique: putting a key that is pending, acknowledged or rejected does nothing, so a
    restarted producer that makes the same messages again does not send them twice.

    scope: what the spool remembers (keys, pending messages, named values) is kept apart per scope,
    e.g. per server URL (:func:`server_scope`): one spool file can serve several servers, and a
    message acknowledged by one is still new to another. '' (default): no scope (sees every row).
    """

    def __init__(self, path: str | Path | None, scope: str = "") -> None:
        self.path = None if path is None else Path(path)
        self.scope = scope
        self._prefix = f"{scope}|" if scope else ""
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._db = sqlite3.connect(
            ":memory:" if self.path is None else str(self.path),
            check_same_thread=False,
            isolation_level=None,
        )
        if self.path is not None:
            self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        self._db.executescript(_SCHEMA)

    def close(self) -> None:
        """Close the file (pending messages stay in it)."""
        with self._lock:
            self._db.close()

    def _key(self, key: str) -> str:
        return self._prefix + key

    def _mine(self, column: str = "key") -> str:
        """SQL condition: the row belongs to this spool's scope (bind :meth:`_mine_args`)."""
        return f"substr({column}, 1, ?) = ?"

    def _mine_args(self) -> tuple[int, str]:
        return len(self._prefix), self._prefix

    def put(self, route: str, key: str, body: bytes) -> bool:
        """Store one message; True if new, False if this key was seen before (pending, done or rejected)."""
        key = self._key(key)
        with self._lock, self._db:
            seen = self._db.execute(
                "SELECT 1 FROM done WHERE key=? UNION ALL SELECT 1 FROM rejected WHERE key=?", (key, key)
            ).fetchone()
            if seen:
                return False
            cur = self._db.execute(
                "INSERT OR IGNORE INTO outbox(route, key, body, created_ns) VALUES (?, ?, ?, ?)",
                (route, key, body, time.time_ns()),
            )
            return cur.rowcount == 1

    def known(self, key: str) -> bool:
        """True if ``key`` is pending, acknowledged or rejected."""
        key = self._key(key)
        with self._lock:
            row = self._db.execute(
                "SELECT 1 FROM outbox WHERE key=? UNION ALL SELECT 1 FROM done WHERE key=? "
                "UNION ALL SELECT 1 FROM rejected WHERE key=?",
                (key, key, key),
            ).fetchone()
        return row is not None

    def take(self, limit: int) -> list[SpoolItem]:
        """The oldest ``limit`` pending messages (they stay pending until :meth:`ack` or :meth:`reject`)."""
        with self._lock:
            rows = self._db.execute(
                f"SELECT id, route, key, body, attempts FROM outbox WHERE {self._mine()} ORDER BY id LIMIT ?",
                (*self._mine_args(), limit),
            ).fetchall()
        return [SpoolItem(int(r[0]), str(r[1]), str(r[2]), bytes(r[3]), int(r[4])) for r in rows]

    def ack(self, item: SpoolItem) -> None:
        """The server acknowledged ``item``: remove it, remember its key."""
        with self._lock, self._db:
            self._db.execute("DELETE FROM outbox WHERE id=?", (item.id,))
            self._db.execute(
                "INSERT OR IGNORE INTO done(key, acked_ns) VALUES (?, ?)", (item.key, time.time_ns())
            )

    def failed(self, item: SpoolItem) -> None:
        """One more failed attempt at ``item`` (it stays pending)."""
        with self._lock, self._db:
            self._db.execute("UPDATE outbox SET attempts = attempts + 1 WHERE id=?", (item.id,))

    def reject(self, item: SpoolItem, status: int, reply: str) -> None:
        """The server refused ``item`` as bad data: move it to ``rejected`` with the reply."""
        with self._lock, self._db:
            self._db.execute("DELETE FROM outbox WHERE id=?", (item.id,))
            self._db.execute(
                "INSERT OR REPLACE INTO rejected(key, route, body, status, reply, rejected_ns) "
                "VALUES (?, ?, ?, ?, ?, ?)",
                (item.key, item.route, item.body, status, reply[:MAX_REPLY_TEXT], time.time_ns()),
            )

    def pending(self) -> int:
        """Messages not yet acknowledged (nor rejected)."""
        with self._lock:
            return int(
                self._db.execute(
                    f"SELECT COUNT(*) FROM outbox WHERE {self._mine()}", self._mine_args()
                ).fetchone()[0]
            )

    def acknowledged(self) -> int:
        """Messages ever acknowledged through this spool."""
        with self._lock:
            return int(
                self._db.execute(
                    f"SELECT COUNT(*) FROM done WHERE {self._mine()}", self._mine_args()
                ).fetchone()[0]
            )

    def rejected(self) -> list[tuple[str, int, str]]:
        """(key, status, reply text) of every rejected message."""
        with self._lock:
            rows = self._db.execute(
                f"SELECT key, status, reply FROM rejected WHERE {self._mine()} ORDER BY rejected_ns",
                self._mine_args(),
            ).fetchall()
        return [(str(k)[len(self._prefix) :], int(s), str(t)) for k, s, t in rows]

    def get_meta(self, name: str) -> str | None:
        """A durable named value (session ids, time offsets, counters), or None."""
        name = self._key(name)
        with self._lock:
            row = self._db.execute("SELECT value FROM meta WHERE name=?", (name,)).fetchone()
        return None if row is None else str(row[0])

    def set_meta(self, name: str, value: str) -> None:
        """Store a durable named value."""
        name = self._key(name)
        with self._lock, self._db:
            self._db.execute("INSERT OR REPLACE INTO meta(name, value) VALUES (?, ?)", (name, value))

    def meta_default(self, name: str, value: str) -> str:
        """The stored value of ``name``; if there is none, store ``value`` and return it."""
        name = self._key(name)
        with self._lock, self._db:
            self._db.execute("INSERT OR IGNORE INTO meta(name, value) VALUES (?, ?)", (name, value))
            return str(self._db.execute("SELECT value FROM meta WHERE name=?", (name,)).fetchone()[0])

    def next_counter(self, name: str, start: int = 0) -> int:
        """Atomically return the next value of a durable counter (``start``, start+1, ...)."""
        name = self._key(name)
        with self._lock, self._db:
            row = self._db.execute("SELECT value FROM meta WHERE name=?", (name,)).fetchone()
            value = start if row is None else int(row[0]) + 1
            self._db.execute("INSERT OR REPLACE INTO meta(name, value) VALUES (?, ?)", (name, str(value)))
        return value


def server_scope(server: str) -> str:
    """A server's base URL in one spelling (lower-case scheme and host, explicit port, no trailing
    slash), the :class:`Spool` scope of what was sent to it: ``HTTP://Host:80/`` -> ``http://host:80``."""
    url = httpx.URL(server.strip())
    port = url.port or {"http": 80, "https": 443}.get(url.scheme, 0)
    return f"{url.scheme.lower()}://{url.host.lower()}:{port}{url.path.rstrip('/')}"


def backoff_delay(failures: int, settings: UploaderSettings, rng: random.Random | None = None) -> float:
    """Seconds to wait after ``failures`` consecutive failures (≥ 1): capped exponential, jittered."""
    if failures <= 0:
        return 0.0
    base = min(settings.backoff_max_s, settings.backoff_initial_s * settings.backoff_factor ** (failures - 1))
    if rng is None or settings.backoff_jitter <= 0:
        return base
    return base * (1.0 + settings.backoff_jitter * (2.0 * rng.random() - 1.0))


class Uploader:
    """Sends what is in a :class:`Spool` to a server, in order, retrying until acknowledged.

    server: base URL, e.g. ``http://127.0.0.1:8000``.  token: bearer token (or None).
    spool: a :class:`Spool` or the path of its file.  settings: :class:`UploaderSettings`.
    client: an ``httpx.Client`` to use (one is made otherwise).

    Use :meth:`submit` to queue messages and either :meth:`start` a background sender thread or
    call :meth:`send_pending` yourself. :meth:`close` waits (up to a timeout) for the spool to drain.
    """

    def __init__(
        self,
        server: str,
        token: str | None,
        spool: Spool | str | Path | None,
        settings: UploaderSettings | None = None,
        client: httpx.Client | None = None,
    ) -> None:
        self.server = server.rstrip("/")
        self.token = token
        self.settings = settings or UploaderSettings()
        self.spool = spool if isinstance(spool, Spool) else Spool(spool)
        headers = {"Content-Type": "application/json"}
        if token:
            headers["Authorization"] = f"Bearer {token}"
        self._own_client = client is None
        self._client = client or httpx.Client(timeout=self.settings.timeout_s)
        self._headers = headers
        self._rng = random.Random(self.settings.seed)
        self._failures = 0
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.stats = UploadStats()

    # -- queueing ---------------------------------------------------------------------------------

    def submit(self, route: str, key: str, body: dict[str, Any] | bytes) -> bool:
        """Put one message in the spool (durably) and wake the sender. False if the key was seen."""
        raw = body if isinstance(body, bytes) else json.dumps(body, separators=(",", ":")).encode()
        new = self.spool.put(route, key, raw)
        if new:
            self.stats.queued += 1
            self._wake.set()
        return new

    def pending(self) -> int:
        """Messages in the spool not yet acknowledged."""
        return self.spool.pending()

    # -- sending ----------------------------------------------------------------------------------

    def _post(self, item: SpoolItem) -> str:
        """POST one item; returns 'ack', 'retry' or 'reject' and updates spool and stats."""
        self.stats.sent += 1
        t0 = time.perf_counter()
        try:
            reply = self._client.post(
                self.server + item.route,
                content=item.body,
                headers=self._headers,
                timeout=self.settings.timeout_s,
            )
        except httpx.HTTPError as e:
            self.stats.last_error = f"{type(e).__name__}: {e}"
            self.stats.retried += 1
            self.spool.failed(item)
            return "retry"
        status = reply.status_code
        if 200 <= status < 300:
            self.stats.latencies_s.append(time.perf_counter() - t0)
            self.stats.acknowledged += 1
            self.spool.ack(item)
            return "ack"
        text = reply.text[:MAX_REPLY_TEXT]
        self.stats.last_error = f"HTTP {status}: {text}"
        if status in AUTH_STATUS:
            self.stats.auth_failures += 1
            self.stats.retried += 1
            self.spool.failed(item)
            return "auth"
        if status in RETRYABLE_STATUS or status >= 500:
            self.stats.retried += 1
            self.spool.failed(item)
            return "retry"
        self.stats.rejected += 1
        self.spool.reject(item, status, text)
        return "reject"

    def send_pending(self, stop: threading.Event | None = None) -> int:
        """One pass over the spool, oldest first; stops at the first failure (after its backoff).

        Returns the number of messages acknowledged in this pass.
        """
        done = 0
        for item in self.spool.take(self.settings.take_limit):
            if stop is not None and stop.is_set():
                break
            outcome = self._post(item)
            if outcome in ("ack", "reject"):
                self._failures = 0
                done += outcome == "ack"
                continue
            self._failures += 1
            delay = backoff_delay(self._failures, self.settings, self._rng)
            if outcome == "auth":  # a wrong token will not fix itself quickly
                delay = self.settings.backoff_max_s
            (stop or threading.Event()).wait(delay)
            break
        return done

    def drain(self, timeout_s: float) -> bool:
        """Send until the spool is empty or ``timeout_s`` passes (foreground); True if empty."""
        deadline = time.monotonic() + timeout_s
        while self.spool.pending() and time.monotonic() < deadline:
            self.send_pending(self._stop)
        return self.spool.pending() == 0

    def _run(self) -> None:
        while not self._stop.is_set():
            if self.spool.pending() == 0:
                self._wake.wait(self.settings.idle_poll_s)
                self._wake.clear()
                continue
            self.send_pending(self._stop)

    def start(self) -> Uploader:
        """Start the background sender thread (idempotent)."""
        if self._thread is None or not self._thread.is_alive():
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="humantrack-uploader", daemon=True)
            self._thread.start()
        return self

    def wait_idle(self, timeout_s: float) -> bool:
        """Wait until the spool is empty (the background thread sends); True if it emptied."""
        deadline = time.monotonic() + timeout_s
        while self.spool.pending() and time.monotonic() < deadline:
            time.sleep(min(0.05, self.settings.batch_period_s))
        return self.spool.pending() == 0

    def close(self, drain_timeout_s: float = 0.0) -> bool:
        """Wait up to ``drain_timeout_s`` for the spool to empty, stop the sender, close the client.

        Returns True if nothing is pending. Pending messages stay in the spool file for next time.
        """
        if self._thread is not None and self._thread.is_alive():
            self.wait_idle(drain_timeout_s)
        else:
            self.drain(drain_timeout_s)
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=self.settings.timeout_s + self.settings.backoff_max_s)
        empty = self.spool.pending() == 0
        if self._own_client:
            self._client.close()
        return empty


def message_key(device_id: str, session_id: str, message_id: int) -> str:
    """The spool key of a Sensor Logger message: what the server de-duplicates on."""
    return f"sl/{device_id}/{session_id}/{message_id}"


def sensorlogger_message(
    device_id: str, session_id: str, message_id: int, readings: Sequence[dict[str, Any]]
) -> dict[str, Any]:
    """A Sensor Logger HTTP Push body: ``{messageId, sessionId, deviceId, payload}``."""
    return {
        "messageId": int(message_id),
        "sessionId": session_id,
        "deviceId": device_id,
        "payload": list(readings),
    }


def chunk_readings(chunk: ImuChunk) -> list[dict[str, Any]]:
    """Sensor Logger readings ``{name, time, values: {x, y, z}}`` of one :class:`ImuChunk`."""
    return [
        {
            "name": chunk.sensor,
            "time": int(t),
            "values": {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])},
        }
        for t, v in zip(chunk.t_ns.tolist(), np.asarray(chunk.xyz), strict=True)
    ]


class PhoneLogger:
    """An 80 Hz phone logger: collects samples, makes one Sensor Logger message per batch period.

    uploader: the :class:`Uploader` that spools and sends.  device_id: the phone's id.
    session_id: this recording's id (a new UUID by default).  route: the ingest route.
    clock: a monotonic clock in seconds (injectable for tests).

    The messageId counter lives in the spool, so a restarted logger that continues the same
    session continues the count instead of reusing ids.
    """

    def __init__(
        self,
        uploader: Uploader,
        device_id: str,
        session_id: str | None = None,
        route: str = SENSORLOGGER_ROUTE,
        clock: Any = time.monotonic,
    ) -> None:
        self.uploader = uploader
        self.device_id = device_id
        self.session_id = session_id or str(uuid.uuid4())
        self.route = route
        self._clock = clock
        self._buffer: list[dict[str, Any]] = []
        self._lock = threading.Lock()
        self._last_flush = clock()

    @property
    def settings(self) -> UploaderSettings:
        return self.uploader.settings

    def add(self, sensor: str, t_ns: int, x: float, y: float, z: float) -> None:
        """Add one sample (Sensor Logger name, epoch ns, values); first flushes if the period is up."""
        self.tick()
        with self._lock:
            self._buffer.append({"name": sensor, "time": int(t_ns), "values": {"x": x, "y": y, "z": z}})

    def add_chunk(self, chunk: ImuChunk) -> None:
        """Add every sample of an :class:`ImuChunk` (first flushing if the period is up)."""
        self.tick()
        with self._lock:
            self._buffer.extend(chunk_readings(chunk))

    def tick(self) -> int | None:
        """Flush if the batch period has passed since the last flush; returns the messageId or None."""
        if self._clock() - self._last_flush >= self.settings.batch_period_s:
            return self.flush()
        return None

    def flush(self) -> int | None:
        """Make a message of what is buffered now (if anything) and queue it; returns its messageId."""
        with self._lock:
            readings, self._buffer = self._buffer, []
            self._last_flush = self._clock()
        if not readings:
            return None
        return self.send_readings(readings)

    def send_readings(self, readings: Sequence[dict[str, Any]], message_id: int | None = None) -> int:
        """Queue one message of these readings, with the next messageId unless one is given."""
        if message_id is None:
            message_id = self.uploader.spool.next_counter(f"messageId/{self.device_id}/{self.session_id}")
        body = sensorlogger_message(self.device_id, self.session_id, message_id, readings)
        self.uploader.submit(self.route, message_key(self.device_id, self.session_id, message_id), body)
        return message_id

    def pending(self) -> int:
        """Messages queued but not yet acknowledged (buffered samples not counted)."""
        return self.uploader.pending()

    def close(self, drain_timeout_s: float = 10.0) -> bool:
        """Flush the buffer and wait up to ``drain_timeout_s`` for the spool to drain."""
        self.flush()
        return self.uploader.close(drain_timeout_s)


def batch_readings_by_period(
    readings: Iterable[dict[str, Any]], period_ns: int
) -> list[list[dict[str, Any]]]:
    """Cut time-ordered readings into batches of ``period_ns`` of sample time each (for replay)."""
    batches: list[list[dict[str, Any]]] = []
    current: list[dict[str, Any]] = []
    start: int | None = None
    for r in readings:
        t = int(r["time"])
        if start is None:
            start = t
        if t - start >= period_ns and current:
            batches.append(current)
            current = []
            start = t
        current.append(r)
    if current:
        batches.append(current)
    return batches
