"""The SQLite store: raw phone and UWB batches, persons, sessions, site, tracker outputs, references.

Its own layer: routes and the runtime call its methods (``await store.ingest_phone(batch, auto)``,
``store.session(sid)``, ...) and never see a connection or a transaction.

- WAL mode; ONE writer thread fed by a queue commits many requests per transaction (group commit,
  each request inside its own SAVEPOINT so one bad request does not spoil the others). A write's
  future resolves only after COMMIT returned, so a 2xx reply always means committed data.
- Readers use their own connections (one per thread), never the writer's.
- Schema by numbered migrations recorded in ``schema_migrations``.
- Raw data is stored one row per ingested message (not per sample), arrays packed by
  :mod:`server.codec`. Tracker outputs are stored as chunks (one row per flush per person).

Modules: :mod:`.core` (the Store: lifecycle, write API), :mod:`.queries` (the read API),
:mod:`.transactions` (the SQL of each write), :mod:`.writer` (the writer thread, group commit),
:mod:`.migrations` (the schema), :mod:`.records` (returned types), :mod:`.outputs` (output codecs).
The batch types it stores are in :mod:`server.batches`.
"""

from server.store.core import Store
from server.store.records import (
    EVENTS,
    LIVE,
    LOGGER_GAP,
    POSES,
    STEPS,
    IngestResult,
    Person,
    SessionInfo,
    SessionInputs,
)

__all__ = [
    "EVENTS",
    "LIVE",
    "LOGGER_GAP",
    "POSES",
    "STEPS",
    "IngestResult",
    "Person",
    "SessionInfo",
    "SessionInputs",
    "Store",
]
