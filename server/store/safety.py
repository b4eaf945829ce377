"""SQLite side of issue 11: fences, robot states, safety events and safety settings.

The tables come as one numbered migration (:data:`MIGRATION`, in the store's list). The functions
here take a connection and run inside the store (writes in its writer thread's transaction, reads on
a reader connection); :class:`SafetyMethods` is the part of the :class:`~server.store.Store` API that
the routes and the safety service call (``await store.put_fence(fence)``, ``store.events(...)``).

Events are kept with the session of their person (``session_id``) and their omlox JSON as sent on
the stream; robot states with the message that brought them (``UNIQUE(source, message_id)``: a
repeated message is stored once).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import json
import sqlite3
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from tracker.safety import Fence, RobotState, SafetyEvent, event_kind, parse_fence

if TYPE_CHECKING:
    from server.store.writer import Writer

#: The store migration that adds these tables (name, SQL).
MIGRATION: tuple[str, str] = (
    "safety: fences, robot states, safety events, safety settings",
    """
    CREATE TABLE fences (
        id TEXT PRIMARY KEY,
        json TEXT NOT NULL,
        updated_ns INTEGER NOT NULL
    );
    CREATE TABLE robot_batches (
        id INTEGER PRIMARY KEY,
        source TEXT NOT NULL,
        message_id TEXT,
        received_ns INTEGER NOT NULL,
        t_min_ns INTEGER NOT NULL,
        t_max_ns INTEGER NOT NULL,
        n INTEGER NOT NULL,
        json TEXT NOT NULL,
        UNIQUE (source, message_id)
    );
    CREATE INDEX robot_batches_time ON robot_batches(t_max_ns, t_min_ns);
    CREATE TABLE safety_events (
        id TEXT PRIMARY KEY,
        kind TEXT NOT NULL,
        type TEXT NOT NULL,
        person_id TEXT NOT NULL,
        other_id TEXT NOT NULL,
        session_id TEXT,
        time_ns INTEGER NOT NULL,
        json TEXT NOT NULL
    );
    CREATE INDEX safety_events_time ON safety_events(time_ns);
    CREATE INDEX safety_events_person ON safety_events(person_id, time_ns);
    CREATE INDEX safety_events_other ON safety_events(other_id, time_ns);
    CREATE INDEX safety_events_session ON safety_events(session_id, time_ns);
    CREATE TABLE safety_settings (
        id INTEGER PRIMARY KEY CHECK (id = 1),
        json TEXT NOT NULL,
        updated_ns INTEGER NOT NULL
    )
    """,
)

#: Most events one GET /api/v1/events returns.
MAX_EVENTS_LIMIT = 10000


@dataclass(frozen=True)
class StoredEvent:
    """An event row: kind 'fence' | 'proximity', its session, and the omlox object."""

    kind: str
    session_id: str | None
    omlox: dict[str, Any]


# ---------------------------------------------------------------- writer side (inside a transaction)


def put_fence(conn: sqlite3.Connection, fence: Fence) -> None:
    conn.execute(
        "INSERT INTO fences (id, json, updated_ns) VALUES (?, ?, ?) "
        "ON CONFLICT (id) DO UPDATE SET json = excluded.json, updated_ns = excluded.updated_ns",
        (fence.id, json.dumps(fence.to_omlox()), time.time_ns()),
    )


def delete_fence(conn: sqlite3.Connection, fence_id: str) -> bool:
    return conn.execute("DELETE FROM fences WHERE id = ?", (fence_id,)).rowcount > 0


def insert_robot_batch(
    conn: sqlite3.Connection,
    source: str,
    message_id: str | None,
    received_ns: int,
    robots: Sequence[RobotState],
) -> bool:
    """Store one robots message; False when (source, message_id) is already stored."""
    rows = [
        {"id": r.id, "time_ns": r.t_ns, "x": r.x, "y": r.y, "heading_rad": _num(r.heading_rad), "radius_m": r.radius_m,
         "speed_mps": _num(r.speed_mps)}
        for r in robots
    ]  # fmt: skip
    cur = conn.execute(
        "INSERT OR IGNORE INTO robot_batches (source, message_id, received_ns, t_min_ns, t_max_ns, n, json) "
        "VALUES (?, ?, ?, ?, ?, ?, ?)",
        (source, message_id, received_ns, min(r.t_ns for r in robots), max(r.t_ns for r in robots), len(rows),
         json.dumps(rows)),
    )  # fmt: skip
    return cur.rowcount > 0


def insert_events(conn: sqlite3.Connection, events: Iterable[tuple[SafetyEvent, str | None]]) -> int:
    """Store (event, session_id) pairs; an event id already stored is skipped. Returns rows added."""
    n = 0
    for ev, session_id in events:
        persons = ev.persons
        kind = event_kind(ev)
        typ = ev.event_type if kind == "fence" else ev.collision_type  # type: ignore[union-attr]
        other = ev.fence_id if kind == "fence" else ev.b_id  # type: ignore[union-attr]
        n += conn.execute(
            "INSERT OR IGNORE INTO safety_events (id, kind, type, person_id, other_id, session_id, time_ns, json) "
            "VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            (ev.id, kind, typ, persons[0], other, session_id, ev.time_ns, json.dumps(ev.to_omlox())),
        ).rowcount
    return n


def put_settings(conn: sqlite3.Connection, values: dict[str, Any]) -> None:
    conn.execute(
        "INSERT INTO safety_settings (id, json, updated_ns) VALUES (1, ?, ?) "
        "ON CONFLICT (id) DO UPDATE SET json = excluded.json, updated_ns = excluded.updated_ns",
        (json.dumps(values), time.time_ns()),
    )


# ---------------------------------------------------------------- reader side


def fences(conn: sqlite3.Connection) -> list[Fence]:
    return [
        parse_fence(fid, json.loads(js))
        for fid, js in conn.execute("SELECT id, json FROM fences ORDER BY id")
    ]


def events(
    conn: sqlite3.Connection,
    kind: str | None = None,
    person: str | None = None,
    since_ns: int | None = None,
    limit: int = 1000,
    session_id: str | None = None,
    until_ns: int | None = None,
) -> list[StoredEvent]:
    """Events in time order: of one kind, of one person (either side of a person–person alert),
    strictly after ``since_ns``, up to ``until_ns``, of one session; at most ``limit``."""
    where, args = [], []  # type: ignore[var-annotated]
    if kind is not None:
        where.append("kind = ?")
        args.append(kind)
    if person is not None:
        where.append("(person_id = ? OR (kind = 'proximity' AND other_id = ?))")
        args += [person, person]
    if since_ns is not None:
        where.append("time_ns > ?")
        args.append(since_ns)
    if until_ns is not None:
        where.append("time_ns <= ?")
        args.append(until_ns)
    if session_id is not None:
        where.append("session_id = ?")
        args.append(session_id)
    sql = "SELECT kind, session_id, json FROM safety_events"
    if where:
        sql += " WHERE " + " AND ".join(where)
    sql += " ORDER BY time_ns, rowid LIMIT ?"
    args.append(min(max(int(limit), 0), MAX_EVENTS_LIMIT))
    return [StoredEvent(k, s, json.loads(js)) for k, s, js in conn.execute(sql, args)]


def open_stays(conn: sqlite3.Connection) -> list[StoredEvent]:
    """The entries not followed by an exit: each (person, fence)'s latest fence event, where that is a
    region_entry (who is inside which fence, as the stored events say)."""
    sql = (
        "SELECT e.kind, e.session_id, e.json FROM safety_events e JOIN ("
        " SELECT person_id, other_id, MAX(time_ns) AS t FROM safety_events WHERE kind = 'fence'"
        " GROUP BY person_id, other_id) last"
        " ON e.person_id = last.person_id AND e.other_id = last.other_id AND e.time_ns = last.t"
        " WHERE e.kind = 'fence' AND e.type = 'region_entry' ORDER BY e.time_ns, e.rowid"
    )
    return [StoredEvent(k, s, json.loads(js)) for k, s, js in conn.execute(sql)]


def robot_states(
    conn: sqlite3.Connection, t0_ns: int | None = None, t1_ns: int | None = None
) -> list[RobotState]:
    """Robot states stamped within [t0_ns, t1_ns], in time order (for reports and the map)."""
    sql, args = "SELECT json FROM robot_batches", []  # type: ignore[var-annotated]
    if t0_ns is not None or t1_ns is not None:
        sql += " WHERE t_max_ns >= ? AND t_min_ns <= ?"
        args = [t0_ns if t0_ns is not None else -(2**63), t1_ns if t1_ns is not None else 2**63 - 1]
    out: list[RobotState] = []
    for (js,) in conn.execute(sql, args):
        for r in json.loads(js):
            if (t0_ns is None or r["time_ns"] >= t0_ns) and (t1_ns is None or r["time_ns"] <= t1_ns):
                out.append(
                    RobotState(
                        r["id"],
                        r["time_ns"],
                        r["x"],
                        r["y"],
                        _nan(r["heading_rad"]),
                        r["radius_m"],
                        _nan(r["speed_mps"]),
                    )
                )
    out.sort(key=lambda r: (r.t_ns, r.id))
    return out


def settings(conn: sqlite3.Connection) -> dict[str, Any]:
    row = conn.execute("SELECT json FROM safety_settings WHERE id = 1").fetchone()
    return json.loads(row[0]) if row else {}


def _num(v: float) -> float | None:
    return None if v != v else v


def _nan(v: float | None) -> float:
    return float("nan") if v is None else float(v)


# ---------------------------------------------------------------- the Store's safety methods


class SafetyMethods:
    """The :class:`~server.store.Store`'s safety API (mixed into it): awaitable writes through its one
    writer thread, reads on the calling thread's reader connection. Callers never see a connection."""

    if TYPE_CHECKING:  # provided by the Store

        def _w(self) -> Writer: ...
        def _reader(self) -> sqlite3.Connection: ...

    async def put_fence(self, fence: Fence) -> None:
        await asyncio.wrap_future(self._w().submit(lambda conn: put_fence(conn, fence)))

    async def delete_fence(self, fence_id: str) -> bool:
        return bool(await asyncio.wrap_future(self._w().submit(lambda conn: delete_fence(conn, fence_id))))

    async def ingest_robots(
        self, source: str, message_id: str | None, received_ns: int, robots: Sequence[RobotState]
    ) -> bool:
        fut = self._w().submit(lambda conn: insert_robot_batch(conn, source, message_id, received_ns, robots))
        return bool(await asyncio.wrap_future(fut))

    def add_events(self, rows: list[tuple[SafetyEvent, str | None]]) -> concurrent.futures.Future[int]:
        """Queue events for the writer without waiting (the stream does not wait for the disk)."""
        return self._w().submit(lambda conn: insert_events(conn, rows))

    async def put_safety_settings(self, values: dict[str, Any]) -> None:
        await asyncio.wrap_future(self._w().submit(lambda conn: put_settings(conn, values)))

    def fences(self) -> list[Fence]:
        return fences(self._reader())

    def events(self, **kw: Any) -> list[StoredEvent]:
        return events(self._reader(), **kw)

    def open_stays(self) -> list[StoredEvent]:
        return open_stays(self._reader())

    def robot_states(self, t0_ns: int | None = None, t1_ns: int | None = None) -> list[RobotState]:
        return robot_states(self._reader(), t0_ns, t1_ns)

    def safety_settings(self) -> dict[str, Any]:
        return settings(self._reader())
