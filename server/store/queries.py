"""The store's read API: queries on the calling thread's reader connection (never the writer's).

A mixin of :class:`server.store.Store`; each method's docstring says what it returns. Times are
int64 ns, positions metres.
"""

from __future__ import annotations

import contextlib
import json
import sqlite3
from collections.abc import Iterator
from typing import Any

import numpy as np

from server.batches import PhoneBatch, UwbBatch, merge_uwb
from server.errors import NotFound
from server.store.outputs import unpack_events, unpack_poses, unpack_steps
from server.store.records import EVENTS, LIVE, POSES, STEPS, Person, SessionInfo, SessionInputs
from tracker.types import SENSORS, ImuChunk, Site, TrackerOutput


class StoreQueries:
    """The read API (``Store`` supplies ``_reader()``)."""

    def _reader(self) -> sqlite3.Connection:
        raise NotImplementedError

    @contextlib.contextmanager
    def snapshot(self) -> Iterator[None]:
        """Reads on this thread inside the block see one state of the store (a read transaction):
        what was committed when its first read ran, and nothing committed after. For reads that
        must agree with each other while ingest goes on: a session's phone messages and its tag's
        fixes read for a re-track must end together, or fixes stored meanwhile are fed ahead of
        phone data that the tracker then gets in its past."""
        conn = self._reader()
        if conn.in_transaction:  # nested: the outer block's snapshot
            yield
            return
        conn.execute("BEGIN")
        try:
            yield
        finally:
            conn.execute("COMMIT")

    def schema_version(self) -> int:
        """The number of migrations applied."""
        (v,) = self._reader().execute("SELECT COALESCE(MAX(version), 0) FROM schema_migrations").fetchone()
        return int(v)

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
        text = self.site_json()
        return None if text is None else Site.from_dict(json.loads(text))

    def site_json(self) -> str | None:
        """The stored site's JSON text, or None."""
        r = self._reader().execute("SELECT json FROM site WHERE id = 1").fetchone()
        return None if r is None else str(r[0])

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

    def session_frame(self, session_id: str) -> str | None:
        """The acceleration frame recorded for a session (``sessions.frame``), None if unknown or not yet."""
        r = self._reader().execute("SELECT frame FROM sessions WHERE id = ?", (session_id,)).fetchone()
        return None if r is None else r[0]

    def phone_batches(
        self, session_id: str, t0_ns: int | None = None, span_max_ns: int = 0
    ) -> list[PhoneBatch]:
        """A session's phone messages, each decoded, ordered by their first sample time.

        t0_ns: only the messages with samples at or after it (phone clock), looked up by the
        index on their first sample: those whose first sample is at most ``span_max_ns`` before
        t0_ns (a message spans a second or so; one spanning more is left out)."""
        q = "SELECT device_id, session_id, message_id, received_ns, data FROM phone_batches WHERE session_id = ?"
        args: tuple[Any, ...] = (session_id,)
        if t0_ns is not None:
            q += " AND t_min_ns >= ? AND t_max_ns >= ?"
            args = (session_id, t0_ns - span_max_ns, t0_ns)
        rows = self._reader().execute(q + " ORDER BY t_min_ns, message_id", args)
        return [PhoneBatch.unpack(r[0], r[1], r[2], r[3], r[4]) for r in rows]

    def newest_phone_t(self, session_id: str) -> int | None:
        """The first sample time (phone clock, ns) of a session's newest message: its data's end,
        to within a message (from the index, without reading the messages)."""
        (t,) = (
            self._reader()
            .execute("SELECT MAX(t_min_ns) FROM phone_batches WHERE session_id = ?", (session_id,))
            .fetchone()
        )
        return None if t is None else int(t)

    def newest_uwb(self, tag_id: str) -> tuple[int, int] | None:
        """A tag's newest UWB batch: its first fix time (master clock, ns) and when it was received
        (server clock), from the index (None if the tag has none)."""
        r = (
            self._reader()
            .execute(
                "SELECT t_min_ns, received_ns FROM uwb_batches WHERE tag_id = ? ORDER BY t_min_ns DESC LIMIT 1",
                (tag_id,),
            )
            .fetchone()
        )
        return None if r is None else (int(r[0]), int(r[1]))

    def uwb_batches(
        self, tag_id: str, t0_ns: int | None = None, t1_ns: int | None = None, span_max_ns: int | None = None
    ) -> list[UwbBatch]:
        """A tag's UWB batches overlapping [t0_ns, t1_ns] (master clock), ordered by time.

        span_max_ns: only batches whose first fix is at most this much before t0_ns, found by the
        index (without it every older batch of the tag is read to test its end)."""
        lo = -(2**62) if t0_ns is None else t0_ns
        hi = 2**62 if t1_ns is None else t1_ns
        first = -(2**62) if t0_ns is None or span_max_ns is None else t0_ns - span_max_ns
        rows = self._reader().execute(
            "SELECT tag_id, received_ns, data FROM uwb_batches WHERE tag_id = ? AND t_min_ns >= ? "
            "AND t_max_ns >= ? AND t_min_ns <= ? ORDER BY t_min_ns, id",
            (tag_id, first, lo, hi),
        )
        return [UwbBatch.unpack(r[0], r[1], r[2]) for r in rows]

    def session_inputs(self, session_id: str, margin_s: float = 5.0) -> SessionInputs:
        """A session's raw data as tracker input.

        chunks: one ImuChunk per sensor covering the whole session, time-ordered.
        fixes, ranges: the person's tag data (UWB master clock) within the session's phone-clock span
        carried into the master's clock by the live tracker's clock prior (:meth:`clock_prior_ns`)
        and widened by ``margin_s`` on both sides (the clocks' residual offset: tens of ms), or None.
        batches: the phone messages themselves (to replay them as they came).
        clock_offset_ns: that prior, for the re-track (``process_inputs``).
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
        off = self.clock_prior_ns(session_id)
        if info.tag_id is not None and info.started_ns is not None and info.ended_ns is not None:
            margin = int(margin_s * 1e9)
            ub = self.uwb_batches(info.tag_id, info.started_ns + off - margin, info.ended_ns + off + margin)
            fixes, ranges = merge_uwb(ub)
        return SessionInputs(info, chunks, fixes, ranges, self.site(), batches, off)

    def clock_prior_ns(self, session_id: str) -> int:
        """The clock prior (UWB master minus phone, ns) the session's live tracker was last given
        (its last 'clock_offset' event: the runtime re-tracks the session with that one too), 0
        without one."""
        events = self._outputs(
            "session_id = ? AND variant = ? AND kind = ?", (session_id, LIVE, EVENTS)
        ).events
        last = next((e for e in reversed(events) if e.event == "clock_offset"), None)
        return round(float(last.value) * 1e9) if last is not None else 0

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
