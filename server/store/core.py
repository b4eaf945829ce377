"""The :class:`Store`: connections, lifecycle and the write API (the read API is :mod:`.queries`)."""

from __future__ import annotations

import asyncio
import concurrent.futures
import json
import sqlite3
import threading
from pathlib import Path
from typing import Any

from server.batches import PhoneBatch, UwbBatch
from server.errors import Conflict, Unavailable
from server.store import transactions as tx
from server.store.migrations import migrate
from server.store.queries import StoreQueries
from server.store.records import LIVE, IngestResult, Person
from server.store.safety import SafetyMethods
from server.store.writer import Writer
from tracker.types import Site, TrackerOutput

#: How long a reader waits for the writer's lock (ms).
BUSY_TIMEOUT_MS = 10000


class Store(StoreQueries, SafetyMethods):
    """The SQLite store. ``open()`` before use, ``close()`` at the end (or use as a context manager).

    Writes go through the one writer thread; each write method returns (or resolves) only after
    COMMIT. Callers never see a connection.
    """

    def __init__(self, path: Path | str, synchronous: str = "FULL", batch_max: int = 512) -> None:
        if synchronous.upper() not in ("FULL", "NORMAL", "EXTRA"):
            raise ValueError(f"synchronous must be FULL, NORMAL or EXTRA, not {synchronous!r}")
        self.path = Path(path)
        self.synchronous = synchronous.upper()
        self.batch_max = batch_max
        self._writer: Writer | None = None
        self._readers: list[sqlite3.Connection] = []
        self._readers_lock = threading.Lock()
        self._local = threading.local()
        self._closed = True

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
        migrate(conn)
        self._closed = False
        self._writer = Writer(conn, self.batch_max)
        self._writer.start()
        return self

    def open_reader(self) -> Store:
        """Reads only, for another process (an ingest process): no writer thread, no migrations."""
        self._closed = False
        return self

    def close(self) -> None:
        """Finish queued writes, stop the writer, close every connection."""
        if self._closed:
            return
        self._closed = True
        if self._writer is not None:
            self._writer.stop()
            self._writer.conn.close()
        with self._readers_lock:
            for c in self._readers:
                c.close()
            self._readers.clear()

    def __enter__(self) -> Store:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def queue_depth(self) -> int:
        """Write requests waiting for the writer thread."""
        return 0 if self._writer is None else self._writer.queue_depth

    @property
    def commits(self) -> int:
        """Transactions the writer committed."""
        return 0 if self._writer is None else self._writer.commits

    @property
    def committed_jobs(self) -> int:
        """Write requests in those transactions."""
        return 0 if self._writer is None else self._writer.committed_jobs

    def _w(self) -> Writer:
        if self._closed or self._writer is None:
            raise Unavailable("the store is closed")
        return self._writer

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

    # ================================================================ write API

    async def ingest_phone(self, batch: PhoneBatch, auto_register: bool) -> IngestResult:
        """Store one phone message (idempotent) and update its session; resolves after COMMIT.

        auto_register: an unknown phone gets a person of its own (else NotRegistered, 499).
        """
        fut = self._w().submit(lambda conn: tx.insert_phone_batch(conn, batch, auto_register))
        return await asyncio.wrap_future(fut)

    async def ingest_uwb(self, batches: list[UwbBatch], auto_register: bool) -> list[IngestResult]:
        """Store the tags' parts of one UWB message in one request (idempotent with a message id)."""
        fut = self._w().submit(lambda conn: tx.insert_uwb_batches(conn, batches, auto_register))
        return await asyncio.wrap_future(fut)

    def append_live(
        self, person_id: str, session_id: str | None, out: TrackerOutput
    ) -> concurrent.futures.Future[None]:
        """Queue the runtime's new output of a person under the ``live`` variant (does not wait)."""
        return self._w().submit(lambda conn: tx.append_output(conn, person_id, session_id, LIVE, out))

    def clear_live(self, session_id: str) -> concurrent.futures.Future[None]:
        """Queue the deletion of a session's ``live`` output (the runtime re-tracks it; does not wait)."""
        return self._w().submit(lambda conn: tx.delete_output(conn, session_id, LIVE))

    def cut_live(self, session_id: str, t_ns: int) -> concurrent.futures.Future[None]:
        """Queue the deletion of a session's ``live`` output from ``t_ns`` on (the runtime re-tracks
        the rest of it; does not wait)."""
        return self._w().submit(lambda conn: tx.cut_output(conn, session_id, LIVE, t_ns))

    def wait_written(self) -> None:
        """Block until every write queued before this call is committed."""
        self._w().submit(lambda conn: None).result()

    def put_person(self, person: Person) -> Person:
        """Create or update a person; a device or tag given to it is taken from whoever had it.

        An auto-registered person left with neither phone nor tag is deleted.
        """
        return self._w().submit(lambda conn: tx.put_person(conn, person)).result()

    def put_site(self, site: Site) -> None:
        """Store the site (replacing the previous one)."""
        text = json.dumps(site.to_dict())
        self._w().submit(lambda conn: tx.put_site(conn, text)).result()

    def put_variant(self, session_id: str, variant: str, out: TrackerOutput) -> None:
        """Store a re-processed output of a session under ``variant`` (replacing an earlier one).

        For reports: e.g. ``put_variant(sid, "pdr_only", run_tracker(...))``. ``variant="live"`` is
        the runtime's own output and cannot be replaced.
        """
        if variant == LIVE:
            raise Conflict("the live variant is written by the runtime only", field="variant")
        info = self.session(session_id)
        pid = info.person_id or ""
        self._w().submit(lambda conn: tx.replace_variant(conn, pid, session_id, variant, out)).result()

    def put_reference(self, session_id: str, name: str, data: dict[str, Any]) -> None:
        """Store a reference for a session (ground truth track, surveyed points, ...) as JSON."""
        text = json.dumps(data)
        self._w().submit(lambda conn: tx.put_reference(conn, session_id, name, text)).result()
