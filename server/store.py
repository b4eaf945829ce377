"""The SQLite store: raw phone and UWB batches, persons, sessions, site, tracker outputs, references.

- WAL mode; ONE writer thread fed by a queue commits many requests per transaction (group commit,
  each request inside its own SAVEPOINT so one bad request does not spoil the others). A write's
  future resolves only after COMMIT returned, so a 2xx reply always means committed data.
- Readers use their own connections (one per thread), never the writer's.
- Schema by numbered migrations recorded in ``schema_migrations``.
- Raw data is stored one row per ingested message (not per sample), arrays packed by
  :mod:`server.codec`. Tracker outputs are stored as chunks (one row per flush per person).

Functions for other parts of humantrack (reports, re-processing) are the public methods of
:class:`Store` below the "read API" line; each docstring says what it returns.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import json
import queue
import sqlite3
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from server import codec
from server.errors import Conflict, NotFound, NotRegistered, Unavailable
from tracker.types import (
    SENSORS,
    ImuChunk,
    Pose,
    Site,
    StepEvent,
    TrackerEvent,
    TrackerOutput,
    UwbFixes,
    UwbRanges,
)

T = TypeVar("T")

#: The variant name of the tracks the live runtime writes.
LIVE = "live"
#: Kinds of output chunks.
POSES, STEPS, EVENTS = "poses", "steps", "events"
#: The event a logger-reported gap becomes (value: its length in s; PhoneBatch.gaps has the reason).
LOGGER_GAP = "logger_gap"
#: How long a reader waits for the writer's lock (ms).
BUSY_TIMEOUT_MS = 10000

MIGRATIONS: list[tuple[str, str]] = [
    (
        "initial schema",
        """
        CREATE TABLE persons (
            id TEXT PRIMARY KEY,
            name TEXT,
            device_id TEXT UNIQUE,
            tag_id TEXT UNIQUE,
            auto INTEGER NOT NULL DEFAULT 0,
            created_ns INTEGER NOT NULL,
            updated_ns INTEGER NOT NULL
        );
        CREATE TABLE sessions (
            id TEXT PRIMARY KEY,
            device_id TEXT NOT NULL,
            person_id TEXT,
            frame TEXT,
            started_ns INTEGER,
            ended_ns INTEGER,
            first_received_ns INTEGER NOT NULL,
            last_received_ns INTEGER NOT NULL,
            n_messages INTEGER NOT NULL DEFAULT 0,
            n_samples INTEGER NOT NULL DEFAULT 0,
            n_dropped INTEGER NOT NULL DEFAULT 0
        );
        CREATE INDEX sessions_device ON sessions(device_id, last_received_ns);
        CREATE TABLE phone_batches (
            id INTEGER PRIMARY KEY,
            device_id TEXT NOT NULL,
            session_id TEXT NOT NULL,
            message_id INTEGER NOT NULL,
            received_ns INTEGER NOT NULL,
            t_min_ns INTEGER,
            t_max_ns INTEGER,
            n_samples INTEGER NOT NULL,
            data BLOB NOT NULL,
            UNIQUE (device_id, session_id, message_id)
        );
        CREATE INDEX phone_batches_session ON phone_batches(session_id, t_min_ns);
        CREATE TABLE uwb_batches (
            id INTEGER PRIMARY KEY,
            source TEXT NOT NULL,
            message_id TEXT,
            tag_id TEXT NOT NULL,
            received_ns INTEGER NOT NULL,
            t_min_ns INTEGER NOT NULL,
            t_max_ns INTEGER NOT NULL,
            n_fixes INTEGER NOT NULL,
            n_ranges INTEGER NOT NULL,
            data BLOB NOT NULL,
            UNIQUE (source, message_id, tag_id)
        );
        CREATE INDEX uwb_batches_tag ON uwb_batches(tag_id, t_min_ns);
        CREATE TABLE site (
            id INTEGER PRIMARY KEY CHECK (id = 1),
            json TEXT NOT NULL,
            updated_ns INTEGER NOT NULL
        );
        CREATE TABLE outputs (
            id INTEGER PRIMARY KEY,
            person_id TEXT NOT NULL,
            session_id TEXT,
            variant TEXT NOT NULL,
            kind TEXT NOT NULL,
            t_min_ns INTEGER NOT NULL,
            t_max_ns INTEGER NOT NULL,
            n INTEGER NOT NULL,
            data BLOB NOT NULL
        );
        CREATE INDEX outputs_session ON outputs(session_id, variant, kind, t_min_ns);
        CREATE INDEX outputs_person ON outputs(person_id, variant, kind, t_max_ns);
        CREATE TABLE references_ (
            session_id TEXT NOT NULL,
            name TEXT NOT NULL,
            json TEXT NOT NULL,
            updated_ns INTEGER NOT NULL,
            PRIMARY KEY (session_id, name)
        );
        """,
    ),
]


# ----------------------------------------------------------------------------- records


@dataclass
class PhoneBatch:
    """One phone message, validated: per sensor (t_ns (N,) int64, xyz (N, 3) float64), time-ordered."""

    device_id: str
    session_id: str
    message_id: int
    received_ns: int
    sensors: dict[str, tuple[NDArray[np.int64], NDArray[np.float64]]]
    frame: str | None = None
    dropped: int = 0
    #: Times the logger said it had no data: (start ns, seconds, reason), e.g. the page was hidden.
    gaps: list[tuple[int, float, str]] = field(default_factory=list)

    @property
    def n_samples(self) -> int:
        return sum(len(t) for t, _ in self.sensors.values())

    def t_range(self) -> tuple[int | None, int | None]:
        ts = [t for t, _ in self.sensors.values() if len(t)]
        if not ts:
            return None, None
        return int(min(t[0] for t in ts)), int(max(t[-1] for t in ts))

    def chunks(self) -> list[ImuChunk]:
        """The batch as tracker input, one chunk per sensor."""
        return [ImuChunk(s, t, xyz) for s, (t, xyz) in self.sensors.items() if len(t)]

    def pack(self) -> bytes:
        arrays: dict[str, Any] = {}
        for s, (t, xyz) in self.sensors.items():
            arrays[f"t:{s}"] = np.asarray(t, dtype=np.int64)
            arrays[f"v:{s}"] = np.asarray(xyz, dtype=np.float64)
        if self.gaps:
            arrays["gap:t"] = np.array([g[0] for g in self.gaps], dtype=np.int64)
            arrays["gap:s"] = np.array([g[1] for g in self.gaps], dtype=np.float64)
            arrays["gap:r"] = [g[2] for g in self.gaps]
        return codec.pack(arrays)

    @staticmethod
    def unpack_sensors(blob: bytes) -> dict[str, tuple[NDArray[np.int64], NDArray[np.float64]]]:
        arrays = codec.unpack(blob)
        return {k[2:]: (arrays[k], arrays["v:" + k[2:]]) for k in arrays if k.startswith("t:")}

    @classmethod
    def unpack(
        cls, device_id: str, session_id: str, message_id: int, received_ns: int, blob: bytes
    ) -> PhoneBatch:
        """A stored batch: its sensors and the logger's gaps."""
        arrays = codec.unpack(blob)
        sensors = {k[2:]: (arrays[k], arrays["v:" + k[2:]]) for k in arrays if k.startswith("t:")}
        gaps = (
            [
                (int(t), float(sec), str(r))
                for t, sec, r in zip(arrays["gap:t"], arrays["gap:s"], arrays["gap:r"], strict=True)
            ]
            if "gap:t" in arrays
            else []
        )
        return cls(device_id, session_id, message_id, received_ns, sensors, gaps=gaps)


@dataclass
class UwbBatch:
    """One tag's part of one UWB master message, validated and time-ordered."""

    tag_id: str
    received_ns: int
    source: str = "master"
    message_id: str | None = None
    fixes: UwbFixes | None = None
    ranges: UwbRanges | None = None

    @property
    def n_fixes(self) -> int:
        return 0 if self.fixes is None else len(self.fixes)

    @property
    def n_ranges(self) -> int:
        return 0 if self.ranges is None else len(self.ranges)

    def t_range(self) -> tuple[int, int]:
        ts = [a.t_ns for a in (self.fixes, self.ranges) if a is not None and len(a)]
        return int(min(t.min() for t in ts)), int(max(t.max() for t in ts))

    def pack(self) -> bytes:
        arrays: dict[str, Any] = {}
        if self.fixes is not None and len(self.fixes):
            f = self.fixes
            arrays.update({"tf": f.t_ns, "fx": f.x, "fy": f.y, "fz": f.z, "fq": f.quality})
        if self.ranges is not None and len(self.ranges):
            r = self.ranges
            arrays.update({"tr": r.t_ns, "ra": list(r.anchor), "rm": r.range_m})
        return codec.pack(arrays)

    @classmethod
    def unpack(cls, tag_id: str, received_ns: int, blob: bytes) -> UwbBatch:
        a = codec.unpack(blob)
        fixes = UwbFixes(a["tf"], a["fx"], a["fy"], a["fz"], a["fq"]) if "tf" in a else None
        ranges = UwbRanges(a["tr"], tuple(a["ra"]), a["rm"]) if "tr" in a else None
        return cls(tag_id=tag_id, received_ns=received_ns, fixes=fixes, ranges=ranges)


@dataclass
class Person:
    id: str
    name: str | None = None
    device_id: str | None = None
    tag_id: str | None = None
    auto: bool = False


@dataclass
class SessionInfo:
    """A phone recording: ``started_ns``/``ended_ns`` are the phone-clock span of its samples."""

    id: str
    device_id: str
    person_id: str | None
    frame: str | None
    started_ns: int | None
    ended_ns: int | None
    first_received_ns: int
    last_received_ns: int
    n_messages: int
    n_samples: int
    n_dropped: int
    tag_id: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class SessionInputs:
    """A stored session as tracker input (what ``run_tracker`` takes)."""

    session: SessionInfo
    chunks: list[ImuChunk]
    fixes: UwbFixes | None
    ranges: UwbRanges | None
    site: Site | None
    batches: list[PhoneBatch] = field(default_factory=list)


@dataclass
class IngestResult:
    """What storing one message did."""

    stored: bool
    person_id: str | None
    session_new: bool = False
    frame: str | None = None


# ----------------------------------------------------------------------------- output packing


def pack_poses(poses: list[Pose]) -> bytes:
    return codec.pack(
        {
            "t": np.array([p.t_ns for p in poses], dtype=np.int64),
            "xyh": np.array([[p.x, p.y, p.heading] for p in poses], dtype=np.float64).reshape(-1, 3),
            "lb": np.array([[p.step_length, p.beta] for p in poses], dtype=np.float64).reshape(-1, 2),
            "cov": np.array([np.asarray(p.cov, dtype=float).reshape(9) for p in poses]).reshape(-1, 9),
            "source": [p.source for p in poses],
            "activity": [p.activity for p in poses],
            "trigger": [p.trigger for p in poses],
        }
    )


def unpack_poses(blob: bytes) -> list[Pose]:
    a = codec.unpack(blob)
    return [
        Pose(
            t_ns=int(a["t"][i]),
            x=float(a["xyh"][i, 0]),
            y=float(a["xyh"][i, 1]),
            heading=float(a["xyh"][i, 2]),
            source=a["source"][i],
            activity=a["activity"][i],
            step_length=float(a["lb"][i, 0]),
            beta=float(a["lb"][i, 1]),
            cov=a["cov"][i].reshape(3, 3).copy(),
            trigger=a["trigger"][i],
        )
        for i in range(len(a["t"]))
    ]


def pack_steps(steps: list[StepEvent]) -> bytes:
    return codec.pack(
        {
            "t0": np.array([s.t_start_ns for s in steps], dtype=np.int64),
            "t1": np.array([s.t_end_ns for s in steps], dtype=np.int64),
            "v": np.array([[s.a_max, s.a_min, s.omega_mean, s.length_m] for s in steps]).reshape(-1, 4),
            "n": np.array([s.samples for s in steps], dtype=np.int64),
        }
    )


def unpack_steps(blob: bytes) -> list[StepEvent]:
    a = codec.unpack(blob)
    return [
        StepEvent(int(a["t0"][i]), int(a["t1"][i]), *map(float, a["v"][i]), samples=int(a["n"][i]))
        for i in range(len(a["t0"]))
    ]


def pack_events(events: list[TrackerEvent]) -> bytes:
    return codec.pack(
        {
            "t": np.array([e.t_ns for e in events], dtype=np.int64),
            "event": [e.event for e in events],
            "value": [json.dumps(e.value) for e in events],
        }
    )


def unpack_events(blob: bytes) -> list[TrackerEvent]:
    a = codec.unpack(blob)
    return [
        TrackerEvent(int(a["t"][i]), a["event"][i], json.loads(a["value"][i])) for i in range(len(a["t"]))
    ]


def _finite_or_none(v: float) -> float | str:
    return v if np.isfinite(v) else str(v)


# ----------------------------------------------------------------------------- the store


class Store:
    """The SQLite store. ``open()`` before use, ``close()`` at the end (or use as a context manager)."""

    def __init__(self, path: Path | str, synchronous: str = "FULL", batch_max: int = 512) -> None:
        if synchronous.upper() not in ("FULL", "NORMAL", "EXTRA"):
            raise ValueError(f"synchronous must be FULL, NORMAL or EXTRA, not {synchronous!r}")
        self.path = Path(path)
        self.synchronous = synchronous.upper()
        self.batch_max = batch_max
        self._queue: queue.Queue[Any] = queue.Queue()
        self._writer: threading.Thread | None = None
        self._readers: list[sqlite3.Connection] = []
        self._readers_lock = threading.Lock()
        self._local = threading.local()
        self._closed = True
        #: transactions committed and requests in them (for /metrics)
        self.commits = 0
        self.committed_jobs = 0

    # ---------------------------------------------------------------- lifecycle

    def _connect(self) -> sqlite3.Connection:
        conn = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False)
        conn.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")
        conn.execute(f"PRAGMA synchronous={self.synchronous}")
        return conn

    def open(self) -> Store:
        """Create the file if needed, apply migrations, start the writer thread."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        conn = self._connect()
        conn.execute("PRAGMA journal_mode=WAL")
        self._migrate(conn)
        self._writer_conn = conn
        self._closed = False
        self._writer = threading.Thread(target=self._writer_loop, name="store-writer", daemon=True)
        self._writer.start()
        return self

    def close(self) -> None:
        """Finish queued writes, stop the writer, close every connection."""
        if self._closed:
            return
        self._closed = True
        self._queue.put(None)
        if self._writer is not None:
            self._writer.join()
        self._writer_conn.close()
        with self._readers_lock:
            for c in self._readers:
                c.close()
            self._readers.clear()

    def __enter__(self) -> Store:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @staticmethod
    def _migrate(conn: sqlite3.Connection) -> None:
        conn.execute(
            "CREATE TABLE IF NOT EXISTS schema_migrations "
            "(version INTEGER PRIMARY KEY, name TEXT NOT NULL, applied_ns INTEGER NOT NULL)"
        )
        done = {v for (v,) in conn.execute("SELECT version FROM schema_migrations")}
        for version, (name, sql) in enumerate(MIGRATIONS, start=1):
            if version in done:
                continue
            conn.execute("BEGIN IMMEDIATE")
            try:
                for stmt in sql.split(";"):
                    if stmt.strip():
                        conn.execute(stmt)
                conn.execute(
                    "INSERT INTO schema_migrations VALUES (?, ?, ?)", (version, name, time.time_ns())
                )
                conn.execute("COMMIT")
            except BaseException:
                conn.execute("ROLLBACK")
                raise

    def schema_version(self) -> int:
        (v,) = self._reader().execute("SELECT COALESCE(MAX(version), 0) FROM schema_migrations").fetchone()
        return int(v)

    # ---------------------------------------------------------------- writing

    def _writer_loop(self) -> None:
        conn = self._writer_conn
        stop = False
        while not stop:
            job = self._queue.get()
            if job is None:
                break
            jobs = [job]
            while len(jobs) < self.batch_max:
                try:
                    nxt = self._queue.get_nowait()
                except queue.Empty:
                    break
                if nxt is None:
                    stop = True
                    break
                jobs.append(nxt)
            self._run_jobs(conn, jobs)

    def _run_jobs(self, conn: sqlite3.Connection, jobs: list[tuple[Callable[..., Any], Any]]) -> None:
        done: list[tuple[concurrent.futures.Future[Any], bool, Any]] = []
        try:
            conn.execute("BEGIN IMMEDIATE")
            for fn, fut in jobs:
                if not fut.set_running_or_notify_cancel():
                    continue
                conn.execute("SAVEPOINT job")
                try:
                    result = fn(conn)
                except Exception as e:  # noqa: BLE001 - handed to the waiting request
                    conn.execute("ROLLBACK TO job")
                    conn.execute("RELEASE job")
                    done.append((fut, False, e))
                else:
                    conn.execute("RELEASE job")
                    done.append((fut, True, result))
            conn.execute("COMMIT")
        except Exception as e:  # noqa: BLE001 - the whole transaction failed: nobody is acknowledged
            with contextlib.suppress(sqlite3.Error):
                conn.execute("ROLLBACK")
            for fut, _, _ in done:
                fut.set_exception(e)
            for _, fut in jobs:
                if not fut.done():
                    with contextlib.suppress(concurrent.futures.InvalidStateError):
                        fut.set_exception(e)
            return
        self.commits += 1
        self.committed_jobs += len(done)
        for fut, ok, value in done:
            if ok:
                fut.set_result(value)
            else:
                fut.set_exception(value)

    def submit(self, fn: Callable[[sqlite3.Connection], T]) -> concurrent.futures.Future[T]:
        """Run ``fn(conn)`` in the writer thread inside a transaction; the future resolves after COMMIT."""
        if self._closed:
            raise Unavailable("the store is closed")
        fut: concurrent.futures.Future[T] = concurrent.futures.Future()
        self._queue.put((fn, fut))
        return fut

    def write(self, fn: Callable[[sqlite3.Connection], T]) -> T:
        """Blocking form of :meth:`submit`."""
        return self.submit(fn).result()

    async def write_async(self, fn: Callable[[sqlite3.Connection], T]) -> T:
        """Awaitable form of :meth:`submit` (for async routes)."""
        return await asyncio.wrap_future(self.submit(fn))

    @property
    def queue_depth(self) -> int:
        return self._queue.qsize()

    # ---------------------------------------------------------------- reading

    def _reader(self) -> sqlite3.Connection:
        conn = getattr(self._local, "conn", None)
        if conn is None:
            if self._closed:
                raise Unavailable("the store is closed")
            conn = self._connect()
            self._local.conn = conn
            with self._readers_lock:
                self._readers.append(conn)
        return conn

    @contextlib.contextmanager
    def snapshot(self) -> Iterator[sqlite3.Connection]:
        """A read transaction: every query inside sees the same committed state."""
        conn = self._reader()
        conn.execute("BEGIN")
        try:
            yield conn
        finally:
            conn.execute("COMMIT")

    # ---------------------------------------------------------------- registry (writer side)

    @staticmethod
    def _person_for(conn: sqlite3.Connection, column: str, value: str, auto_register: bool) -> str:
        row = conn.execute(f"SELECT id FROM persons WHERE {column} = ?", (value,)).fetchone()
        if row is not None:
            return str(row[0])
        what = "phone" if column == "device_id" else "UWB tag"
        if not auto_register:
            raise NotRegistered(
                f"This {what} ({value}) is not registered on the humantrack server. Ask your supervisor "
                f"to add it to a person: PUT /api/v1/persons/<person> with {column}={value}.",
                field=column,
                for_phone=True,
            )
        prefix = "device" if column == "device_id" else "tag"
        pid = f"{prefix}-{value}"
        now = time.time_ns()
        conn.execute(
            f"INSERT INTO persons (id, name, {column}, auto, created_ns, updated_ns) VALUES (?, ?, ?, 1, ?, ?)",
            (pid, None, value, now, now),
        )
        return pid

    def insert_phone_batch(
        self, conn: sqlite3.Connection, b: PhoneBatch, auto_register: bool
    ) -> IngestResult:
        """Writer-side: store one phone message (idempotent) and update its session."""
        person = self._person_for(conn, "device_id", b.device_id, auto_register)
        t0, t1 = b.t_range()
        cur = conn.execute(
            "INSERT OR IGNORE INTO phone_batches (device_id, session_id, message_id, received_ns, "
            "t_min_ns, t_max_ns, n_samples, data) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            (b.device_id, b.session_id, b.message_id, b.received_ns, t0, t1, b.n_samples, b.pack()),
        )
        row = conn.execute("SELECT device_id, frame FROM sessions WHERE id = ?", (b.session_id,)).fetchone()
        if row is not None and row[0] != b.device_id:
            raise Conflict(
                f"session {b.session_id} belongs to another phone; start a new recording",
                field="sessionId",
                for_phone=True,
            )
        if cur.rowcount == 0:
            return IngestResult(stored=False, person_id=person, frame=row[1] if row else None)
        if b.gaps:  # the logger's own word that it had no data: an event of the session's track
            events = [TrackerEvent(t, LOGGER_GAP, sec) for t, sec, _ in b.gaps]
            self.append_output(conn, person, b.session_id, LIVE, TrackerOutput(events=events))
        frame = b.frame or (row[1] if row else None)
        if row is None:
            conn.execute(
                "INSERT INTO sessions (id, device_id, person_id, frame, started_ns, ended_ns, "
                "first_received_ns, last_received_ns, n_messages, n_samples, n_dropped) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, 1, ?, ?)",
                (b.session_id, b.device_id, person, frame, t0, t1, b.received_ns, b.received_ns,
                 b.n_samples, b.dropped),
            )  # fmt: skip
        else:
            conn.execute(
                "UPDATE sessions SET frame = COALESCE(frame, ?), "
                "started_ns = CASE WHEN started_ns IS NULL OR ? < started_ns THEN ? ELSE started_ns END, "
                "ended_ns = CASE WHEN ended_ns IS NULL OR ? > ended_ns THEN ? ELSE ended_ns END, "
                "last_received_ns = MAX(last_received_ns, ?), n_messages = n_messages + 1, "
                "n_samples = n_samples + ?, n_dropped = n_dropped + ? WHERE id = ?",
                (frame, t0, t0, t1, t1, b.received_ns, b.n_samples, b.dropped, b.session_id),
            )
        return IngestResult(stored=True, person_id=person, session_new=row is None, frame=frame)

    def insert_uwb_batch(self, conn: sqlite3.Connection, b: UwbBatch, auto_register: bool) -> IngestResult:
        """Writer-side: store one tag's part of a UWB message (idempotent when it has a message id)."""
        person = self._person_for(conn, "tag_id", b.tag_id, auto_register)
        t0, t1 = b.t_range()
        cur = conn.execute(
            "INSERT OR IGNORE INTO uwb_batches (source, message_id, tag_id, received_ns, t_min_ns, "
            "t_max_ns, n_fixes, n_ranges, data) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (b.source, b.message_id, b.tag_id, b.received_ns, t0, t1, b.n_fixes, b.n_ranges, b.pack()),
        )
        return IngestResult(stored=cur.rowcount > 0, person_id=person)

    def put_person(self, person: Person) -> Person:
        """Create or update a person; a device or tag given to it is taken from whoever had it.

        An auto-registered person left with neither phone nor tag is deleted.
        """

        def job(conn: sqlite3.Connection) -> Person:
            now = time.time_ns()
            for column, value in (("device_id", person.device_id), ("tag_id", person.tag_id)):
                if value is None:
                    continue
                conn.execute(
                    f"UPDATE persons SET {column} = NULL, updated_ns = ? WHERE {column} = ? AND id != ?",
                    (now, value, person.id),
                )
            conn.execute(
                "DELETE FROM persons WHERE auto = 1 AND device_id IS NULL AND tag_id IS NULL AND id != ?",
                (person.id,),
            )
            conn.execute(
                "INSERT INTO persons (id, name, device_id, tag_id, auto, created_ns, updated_ns) "
                "VALUES (?, ?, ?, ?, 0, ?, ?) ON CONFLICT(id) DO UPDATE SET name = excluded.name, "
                "device_id = excluded.device_id, tag_id = excluded.tag_id, auto = 0, updated_ns = ?",
                (person.id, person.name, person.device_id, person.tag_id, now, now, now),
            )
            return person

        return self.write(job)

    def put_site(self, site: Site) -> None:
        """Store the site (replacing the previous one)."""
        text = json.dumps(site.to_dict())

        def job(conn: sqlite3.Connection) -> None:
            conn.execute(
                "INSERT INTO site (id, json, updated_ns) VALUES (1, ?, ?) "
                "ON CONFLICT(id) DO UPDATE SET json = excluded.json, updated_ns = excluded.updated_ns",
                (text, time.time_ns()),
            )

        self.write(job)

    def append_output(
        self,
        conn: sqlite3.Connection,
        person_id: str,
        session_id: str | None,
        variant: str,
        out: TrackerOutput,
    ) -> None:
        """Writer-side: append a tracker output as chunks (poses, steps, events)."""
        for kind, items, packer, tkey in (
            (POSES, out.poses, pack_poses, lambda p: p.t_ns),
            (STEPS, out.steps, pack_steps, lambda s: s.t_end_ns),
            (EVENTS, out.events, pack_events, lambda e: e.t_ns),
        ):
            if not items:
                continue
            ts = [tkey(i) for i in items]
            conn.execute(
                "INSERT INTO outputs (person_id, session_id, variant, kind, t_min_ns, t_max_ns, n, data) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (person_id, session_id, variant, kind, min(ts), max(ts), len(items), packer(items)),
            )

    def put_variant(self, session_id: str, variant: str, out: TrackerOutput) -> None:
        """Store a re-processed output of a session under ``variant`` (replacing an earlier one).

        For reports: e.g. ``put_variant(sid, "pdr_only", run_tracker(...))``. ``variant="live"`` is
        the runtime's own output and cannot be replaced.
        """
        if variant == LIVE:
            raise Conflict("the live variant is written by the runtime only", field="variant")
        info = self.session(session_id)

        def job(conn: sqlite3.Connection) -> None:
            conn.execute("DELETE FROM outputs WHERE session_id = ? AND variant = ?", (session_id, variant))
            self.append_output(conn, info.person_id or "", session_id, variant, out)

        self.write(job)

    def put_reference(self, session_id: str, name: str, data: dict[str, Any]) -> None:
        """Store a reference for a session (ground truth track, surveyed points, ...) as JSON."""
        text = json.dumps(data)

        def job(conn: sqlite3.Connection) -> None:
            conn.execute(
                "INSERT INTO references_ (session_id, name, json, updated_ns) VALUES (?, ?, ?, ?) "
                "ON CONFLICT(session_id, name) DO UPDATE SET json = excluded.json, updated_ns = excluded.updated_ns",
                (session_id, name, text, time.time_ns()),
            )

        self.write(job)

    # ================================================================ read API

    def persons(self) -> list[Person]:
        """Every person, by id."""
        rows = self._reader().execute("SELECT id, name, device_id, tag_id, auto FROM persons ORDER BY id")
        return [Person(r[0], r[1], r[2], r[3], bool(r[4])) for r in rows]

    def person(self, person_id: str) -> Person:
        """One person; NotFound if unknown."""
        r = (
            self._reader()
            .execute("SELECT id, name, device_id, tag_id, auto FROM persons WHERE id = ?", (person_id,))
            .fetchone()
        )
        if r is None:
            raise NotFound(f"no person {person_id!r}", field="id")
        return Person(r[0], r[1], r[2], r[3], bool(r[4]))

    def site(self) -> Site | None:
        """The stored site or None."""
        r = self._reader().execute("SELECT json FROM site WHERE id = 1").fetchone()
        return None if r is None else Site.from_dict(json.loads(r[0]))

    _SESSION_COLS = (
        "s.id, s.device_id, s.person_id, s.frame, s.started_ns, s.ended_ns, s.first_received_ns, "
        "s.last_received_ns, s.n_messages, s.n_samples, s.n_dropped, p.tag_id"
    )

    def sessions(self, person_id: str | None = None) -> list[SessionInfo]:
        """Every session (optionally of one person), newest first."""
        q = f"SELECT {self._SESSION_COLS} FROM sessions s LEFT JOIN persons p ON p.id = s.person_id"
        args: tuple[Any, ...] = ()
        if person_id is not None:
            q += " WHERE s.person_id = ?"
            args = (person_id,)
        rows = self._reader().execute(q + " ORDER BY s.first_received_ns DESC", args)
        return [SessionInfo(*r) for r in rows]

    def session(self, session_id: str) -> SessionInfo:
        """One session; NotFound if unknown."""
        r = (
            self._reader()
            .execute(
                f"SELECT {self._SESSION_COLS} FROM sessions s LEFT JOIN persons p ON p.id = s.person_id "
                "WHERE s.id = ?",
                (session_id,),
            )
            .fetchone()
        )
        if r is None:
            raise NotFound(f"no session {session_id!r}", field="id")
        return SessionInfo(*r)

    def phone_batches(self, session_id: str) -> list[PhoneBatch]:
        """A session's phone messages, each decoded, ordered by their first sample time."""
        rows = self._reader().execute(
            "SELECT device_id, session_id, message_id, received_ns, data FROM phone_batches "
            "WHERE session_id = ? ORDER BY t_min_ns, message_id",
            (session_id,),
        )
        return [PhoneBatch.unpack(r[0], r[1], r[2], r[3], r[4]) for r in rows]

    def uwb_batches(self, tag_id: str, t0_ns: int | None = None, t1_ns: int | None = None) -> list[UwbBatch]:
        """A tag's UWB batches overlapping [t0_ns, t1_ns] (master clock), ordered by time."""
        lo = -(2**62) if t0_ns is None else t0_ns
        hi = 2**62 if t1_ns is None else t1_ns
        rows = self._reader().execute(
            "SELECT tag_id, received_ns, data FROM uwb_batches WHERE tag_id = ? AND t_max_ns >= ? "
            "AND t_min_ns <= ? ORDER BY t_min_ns, id",
            (tag_id, lo, hi),
        )
        return [UwbBatch.unpack(r[0], r[1], r[2]) for r in rows]

    def session_inputs(self, session_id: str, margin_s: float = 5.0) -> SessionInputs:
        """A session's raw data as tracker input.

        chunks: one ImuChunk per sensor covering the whole session, time-ordered.
        fixes, ranges: the person's tag data (UWB master clock) within the session's phone-clock span
        widened by ``margin_s`` on both sides (the two clocks differ by tens of ms), or None.
        batches: the phone messages themselves (to replay them as they came).
        """
        info = self.session(session_id)
        batches = self.phone_batches(session_id)
        chunks: list[ImuChunk] = []
        for s in SENSORS:
            parts = [b.sensors[s] for b in batches if s in b.sensors and len(b.sensors[s][0])]
            if not parts:
                continue
            t = np.concatenate([p[0] for p in parts])
            v = np.concatenate([p[1] for p in parts])
            order = np.argsort(t, kind="stable")
            chunks.append(ImuChunk(s, t[order], v[order]))
        fixes = ranges = None
        if info.tag_id is not None and info.started_ns is not None and info.ended_ns is not None:
            margin = int(margin_s * 1e9)
            ub = self.uwb_batches(info.tag_id, info.started_ns - margin, info.ended_ns + margin)
            fixes, ranges = merge_uwb(ub)
        return SessionInputs(info, chunks, fixes, ranges, self.site(), batches)

    def _outputs(self, where: str, args: tuple[Any, ...]) -> TrackerOutput:
        out = TrackerOutput()
        rows = self._reader().execute(
            f"SELECT kind, data FROM outputs WHERE {where} ORDER BY t_min_ns, id", args
        )
        for kind, data in rows:
            if kind == POSES:
                out.poses.extend(unpack_poses(data))
            elif kind == STEPS:
                out.steps.extend(unpack_steps(data))
            elif kind == EVENTS:
                out.events.extend(unpack_events(data))
        return out

    def session_output(self, session_id: str, variant: str = LIVE) -> TrackerOutput:
        """A session's stored tracker output (poses of every source, steps, events) for ``variant``."""
        self.session(session_id)
        return self._outputs("session_id = ? AND variant = ?", (session_id, variant))

    def person_output_since(self, person_id: str, t_ns: int, variant: str = LIVE) -> TrackerOutput:
        """A person's stored output with chunks ending at or after ``t_ns`` (any session)."""
        return self._outputs("person_id = ? AND variant = ? AND t_max_ns >= ?", (person_id, variant, t_ns))

    def last_output_t(self, person_id: str, variant: str = LIVE) -> int | None:
        """Time of the newest stored pose of a person (None if none)."""
        (t,) = (
            self._reader()
            .execute(
                "SELECT MAX(t_max_ns) FROM outputs WHERE person_id = ? AND variant = ? AND kind = ?",
                (person_id, variant, POSES),
            )
            .fetchone()
        )
        return None if t is None else int(t)

    def variants(self, session_id: str) -> list[str]:
        """Variant names stored for a session (``live`` and any re-processed ones)."""
        rows = self._reader().execute(
            "SELECT DISTINCT variant FROM outputs WHERE session_id = ? ORDER BY variant", (session_id,)
        )
        return [r[0] for r in rows]

    def reference(self, session_id: str, name: str) -> dict[str, Any] | None:
        """A stored reference (see :meth:`put_reference`) or None."""
        r = (
            self._reader()
            .execute("SELECT json FROM references_ WHERE session_id = ? AND name = ?", (session_id, name))
            .fetchone()
        )
        return None if r is None else json.loads(r[0])

    def references(self, session_id: str) -> list[str]:
        """Names of a session's stored references."""
        rows = self._reader().execute(
            "SELECT name FROM references_ WHERE session_id = ? ORDER BY name", (session_id,)
        )
        return [r[0] for r in rows]

    def counts(self) -> dict[str, int]:
        """Totals: phone messages and samples, UWB batches, fixes and ranges stored."""
        c = self._reader()
        pm, ps = c.execute("SELECT COUNT(*), COALESCE(SUM(n_samples), 0) FROM phone_batches").fetchone()
        um, uf, ur = c.execute(
            "SELECT COUNT(*), COALESCE(SUM(n_fixes), 0), COALESCE(SUM(n_ranges), 0) FROM uwb_batches"
        ).fetchone()
        return {
            "phone_messages": int(pm),
            "phone_samples": int(ps),
            "uwb_batches": int(um),
            "uwb_fixes": int(uf),
            "uwb_ranges": int(ur),
        }


def merge_uwb(batches: list[UwbBatch]) -> tuple[UwbFixes | None, UwbRanges | None]:
    """Concatenate UWB batches into one time-ordered UwbFixes and one UwbRanges (None when empty)."""
    fx = [b.fixes for b in batches if b.fixes is not None and len(b.fixes)]
    rg = [b.ranges for b in batches if b.ranges is not None and len(b.ranges)]
    fixes = ranges = None
    if fx:
        t = np.concatenate([f.t_ns for f in fx])
        o = np.argsort(t, kind="stable")
        fixes = UwbFixes(
            t[o], *(np.concatenate([getattr(f, k) for f in fx])[o] for k in ("x", "y", "z", "quality"))
        )
    if rg:
        t = np.concatenate([r.t_ns for r in rg])
        o = np.argsort(t, kind="stable")
        anchors = [a for r in rg for a in r.anchor]
        ranges = UwbRanges(t[o], tuple(anchors[i] for i in o), np.concatenate([r.range_m for r in rg])[o])
    return fixes, ranges
