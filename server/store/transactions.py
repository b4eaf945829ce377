"""Writer-side transactions: the SQL each write request runs on the writer's connection.

Every function here takes the writer's ``sqlite3.Connection`` and runs inside the transaction
(and SAVEPOINT) that :class:`server.store.writer.Writer` opened; none commits. Only
:class:`server.store.Store` calls them.
"""

from __future__ import annotations

import sqlite3
import time

from server.batches import PhoneBatch, UwbBatch
from server.errors import Conflict, NotRegistered
from server.store.outputs import (
    pack_events,
    pack_poses,
    pack_steps,
    unpack_events,
    unpack_poses,
    unpack_steps,
)
from server.store.records import EVENTS, LIVE, LOGGER_GAP, POSES, STEPS, IngestResult, Person
from tracker.types import TrackerEvent, TrackerOutput


def person_for(conn: sqlite3.Connection, column: str, value: str, auto_register: bool) -> str:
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


def insert_phone_batch(conn: sqlite3.Connection, b: PhoneBatch, auto_register: bool) -> IngestResult:
    """Writer-side: store one phone message (idempotent) and update its session."""
    person = person_for(conn, "device_id", b.device_id, auto_register)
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
        append_output(conn, person, b.session_id, LIVE, TrackerOutput(events=events))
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


def insert_uwb_batches(
    conn: sqlite3.Connection, batches: list[UwbBatch], auto_register: bool
) -> list[IngestResult]:
    """Writer-side: store the tags' parts of one UWB message, a row per tag (idempotent with a
    message id: a part already stored under its source, message id and tag is not stored again),
    in a few statements for the whole message: a master's message holds every tag it saw, and a
    statement per tag cost ~50 µs of CPU."""
    persons = persons_for(conn, "tag_id", [b.tag_id for b in batches], auto_register)
    stored_before: set[tuple[str, str, str]] = set()
    for source, mid in {(b.source, b.message_id) for b in batches if b.message_id is not None}:
        rows = conn.execute(
            "SELECT tag_id FROM uwb_batches WHERE source = ? AND message_id = ?", (source, mid)
        ).fetchall()
        stored_before.update((source, mid, r[0]) for r in rows)
    values, results = [], []
    for b in batches:
        key = (b.source, b.message_id, b.tag_id)
        new = b.message_id is None or key not in stored_before
        if new:
            if b.message_id is not None:
                stored_before.add(key)  # the same tag twice in one message: stored once
            t0, t1 = b.t_range()
            values.append(
                (b.source, b.message_id, b.tag_id, b.received_ns, t0, t1, b.n_fixes, b.n_ranges, b.pack())
            )
        results.append(IngestResult(stored=new, person_id=persons[b.tag_id]))
    conn.executemany(
        "INSERT INTO uwb_batches (source, message_id, tag_id, received_ns, t_min_ns, t_max_ns, n_fixes, "
        "n_ranges, data) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
        values,
    )
    return results


def persons_for(
    conn: sqlite3.Connection, column: str, values: list[str], auto_register: bool
) -> dict[str, str]:
    """:func:`person_for` of many devices or tags: {value: person id}, one query for the known ones."""
    out: dict[str, str] = {}
    unique = list(dict.fromkeys(values))
    for i in range(0, len(unique), _IN_CHUNK):
        part = unique[i : i + _IN_CHUNK]
        marks = ",".join("?" * len(part))
        rows = conn.execute(f"SELECT {column}, id FROM persons WHERE {column} IN ({marks})", part).fetchall()
        out.update((str(v), str(pid)) for v, pid in rows)
    for v in unique:
        if v not in out:
            out[v] = person_for(conn, column, v, auto_register)  # registers it, or refuses
    return out


#: Values per ``IN (...)`` query (SQLite allows at least 999 parameters).
_IN_CHUNK = 500


def put_person(conn: sqlite3.Connection, person: Person) -> Person:
    """Create or update a person; a device or tag given to it is taken from whoever had it.

    An auto-registered person left with neither phone nor tag is deleted.
    """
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


def put_site(conn: sqlite3.Connection, site_json: str) -> None:
    """Store the site (its JSON text, replacing the previous one)."""
    conn.execute(
        "INSERT INTO site (id, json, updated_ns) VALUES (1, ?, ?) "
        "ON CONFLICT(id) DO UPDATE SET json = excluded.json, updated_ns = excluded.updated_ns",
        (site_json, time.time_ns()),
    )


def append_output(
    conn: sqlite3.Connection,
    person_id: str,
    session_id: str | None,
    variant: str,
    out: TrackerOutput,
) -> None:
    """Append a tracker output as chunks (poses, steps, events)."""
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


def replace_variant(
    conn: sqlite3.Connection, person_id: str, session_id: str, variant: str, out: TrackerOutput
) -> None:
    """Replace a session's output stored under ``variant`` with ``out``."""
    conn.execute("DELETE FROM outputs WHERE session_id = ? AND variant = ?", (session_id, variant))
    append_output(conn, person_id, session_id, variant, out)


def delete_output(conn: sqlite3.Connection, session_id: str, variant: str) -> None:
    """Delete a session's output stored under ``variant``."""
    conn.execute("DELETE FROM outputs WHERE session_id = ? AND variant = ?", (session_id, variant))


def cut_output(conn: sqlite3.Connection, session_id: str, variant: str, t_ns: int) -> None:
    """Delete a session's output under ``variant`` from ``t_ns`` on (poses and events at or after
    it, steps ending at or after it); a chunk that straddles ``t_ns`` keeps its older part."""
    conn.execute(
        "DELETE FROM outputs WHERE session_id = ? AND variant = ? AND t_min_ns >= ?",
        (session_id, variant, t_ns),
    )
    rows = conn.execute(
        "SELECT id, kind, data FROM outputs WHERE session_id = ? AND variant = ? AND t_max_ns >= ?",
        (session_id, variant, t_ns),
    ).fetchall()
    for row_id, kind, data in rows:
        if kind == POSES:
            poses = [p for p in unpack_poses(data) if p.t_ns < t_ns]
            kept, ts = pack_poses(poses), [p.t_ns for p in poses]
        elif kind == STEPS:
            steps = [s for s in unpack_steps(data) if s.t_end_ns < t_ns]
            kept, ts = pack_steps(steps), [s.t_end_ns for s in steps]
        else:
            events = [e for e in unpack_events(data) if e.t_ns < t_ns]
            kept, ts = pack_events(events), [e.t_ns for e in events]
        if ts:
            conn.execute(
                "UPDATE outputs SET t_min_ns = ?, t_max_ns = ?, n = ?, data = ? WHERE id = ?",
                (min(ts), max(ts), len(ts), kept, row_id),
            )
        else:
            conn.execute("DELETE FROM outputs WHERE id = ?", (row_id,))


def put_reference(conn: sqlite3.Connection, session_id: str, name: str, text: str) -> None:
    """Store a reference for a session (its JSON text, replacing one of the same name)."""
    conn.execute(
        "INSERT INTO references_ (session_id, name, json, updated_ns) VALUES (?, ?, ?, ?) "
        "ON CONFLICT(session_id, name) DO UPDATE SET json = excluded.json, updated_ns = excluded.updated_ns",
        (session_id, name, text, time.time_ns()),
    )
