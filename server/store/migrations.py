"""The schema, as numbered migrations recorded in ``schema_migrations`` (applied at open)."""

from __future__ import annotations

import sqlite3
import time

from server.store.safety import MIGRATION as SAFETY_MIGRATION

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
    SAFETY_MIGRATION,  # 2: fences, robot states, safety events (issue 11)
]


def migrate(conn: sqlite3.Connection) -> None:
    """Apply every migration not yet recorded, each in its own transaction."""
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
            conn.execute("INSERT INTO schema_migrations VALUES (?, ?, ?)", (version, name, time.time_ns()))
            conn.execute("COMMIT")
        except BaseException:
            conn.execute("ROLLBACK")
            raise
