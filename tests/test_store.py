"""The SQLite store: migrations, compact raw blobs, idempotent inserts, outputs, variants, references."""

from __future__ import annotations

import asyncio
import sqlite3
import struct
import zlib

import numpy as np

from server import codec
from server.batches import PhoneBatch, UwbBatch
from server.errors import Conflict
from server.store import Person, Store
from server.store import transactions as tx
from server.store.migrations import migrate
from server.store.safety import MIGRATION as SAFETY_MIGRATION  # issue 11
from tracker.types import Pose, Site, StepEvent, TrackerEvent, TrackerOutput, UwbFixes

T0 = 1_700_000_000_000_000_000


def _batch(mid: int, n: int = 20, session: str = "s1", device: str = "d1") -> PhoneBatch:
    rng = np.random.default_rng(mid)
    t = T0 + (mid * n + np.arange(n, dtype=np.int64)) * 12_500_000
    return PhoneBatch(device, session, mid, T0 + mid, {"gyroscope": (t, rng.normal(size=(n, 3)))})


def _ingest(s: Store, batch: PhoneBatch):
    return asyncio.run(s.ingest_phone(batch, auto_register=True))


def test_codec_round_trips_bit_for_bit_and_is_compact():
    rng = np.random.default_rng(0)
    t = T0 + np.arange(2000, dtype=np.int64) * 12_500_000
    arrays = {"t:a": t, "v:a": rng.normal(size=(2000, 3)), "names": ["x", "y"]}
    blob = codec.pack(arrays)
    back = codec.unpack(blob)
    assert back["t:a"].tolist() == t.tolist() and np.array_equal(back["v:a"], arrays["v:a"])
    assert back["names"] == ["x", "y"]
    assert len(blob) < 2000 * (8 + 24) * 0.95  # the times compress to almost nothing


def test_codec_takes_any_layout_and_byte_order_and_reads_its_old_blobs():
    t = T0 + np.arange(7, dtype=np.int64) * 12_500_000
    v = np.arange(21, dtype=float).reshape(7, 3)
    arrays = {
        "t:a": t.astype(">i8"),
        "v:a": v.T.copy().T,
        "v:b": v[::2],
        "one": np.array([T0]),
        "ids": ["A1", "é"],
    }
    back = codec.unpack(codec.pack(arrays))
    assert back["t:a"].tolist() == t.tolist() and back["t:a"].dtype == np.dtype("<i8")
    assert (
        np.array_equal(back["v:a"], v) and np.array_equal(back["v:b"], v[::2]) and back["ids"] == ["A1", "é"]
    )
    assert back["one"].tolist() == [T0]
    # a blob of the previous encoder (json.dumps header, np.diff deltas) reads as it was written
    old = bytes.fromhex(
        "7801f3606060888e562ab14a54d251b2c9b450d289368ed529292a4d8dd589562a8308a78185758c6275d212"
        "738ac1329929c5400d59c5f979401d4a8e864ab1b1b10c0c5a66ffe64c1757d8b30f682a03038c0673e0c407"
        "7b28d3014273406901282de200006fa31cee"
    )
    back = codec.unpack(old)
    assert back["t:a"].tolist() == [T0, T0 + 12_500_000, T0 + 25_000_000]
    assert back["v:a"].tolist() == [[0.0, 1.0], [2.0, 3.0], [4.0, 5.0]] and back["ids"] == ["A1"]
    assert codec.pack({"t:a": back["t:a"], "v:a": back["v:a"], "ids": ["A1"]}) == old
    # one UWB fix: the previous encoder delta-flagged its single time, this one stores it plain;
    # both read the same
    head = b'[["tf","<i8",[1],true],["fx","<f8",[1],false]]'
    body = struct.pack("<I", len(head)) + head + np.array([T0]).tobytes() + np.array([1.5]).tobytes()
    for blob in (zlib.compress(body), codec.pack({"tf": np.array([T0]), "fx": np.array([1.5])})):
        back = codec.unpack(blob)
        assert back["tf"].tolist() == [T0] and back["tf"].dtype == np.int64 and back["fx"].tolist() == [1.5]


def test_migrations_are_recorded_and_reopening_keeps_data(tmp_path):
    path = tmp_path / "h.db"
    with Store(path) as s:
        assert s.schema_version() == 2  # initial schema, safety (issue 11)
        _ingest(s, _batch(1))
    with Store(path) as s:
        assert s.schema_version() == 2  # initial schema, safety (issue 11)
        assert s.counts()["phone_samples"] == 20
    conn = sqlite3.connect(path)
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert conn.execute("SELECT version, name FROM schema_migrations").fetchall() == [
        (1, "initial schema"),
        (2, SAFETY_MIGRATION[0]),  # issue 11
    ]


def test_one_row_per_message_not_per_sample(tmp_path):
    with Store(tmp_path / "h.db") as s:
        for mid in range(1, 6):
            _ingest(s, _batch(mid, n=200))
        (rows,) = sqlite3.connect(tmp_path / "h.db").execute("SELECT COUNT(*) FROM phone_batches").fetchone()
        assert rows == 5 and s.counts()["phone_samples"] == 1000


def test_a_failing_request_does_not_spoil_the_others_in_its_transaction(tmp_path):
    async def three(s: Store) -> list:
        # the middle one claims the first one's session from another phone: Conflict, rolled back
        batches = [_batch(1), _batch(1, device="d2"), _batch(2)]
        return await asyncio.gather(*(s.ingest_phone(b, True) for b in batches), return_exceptions=True)

    with Store(tmp_path / "h.db") as s:
        first, bad, third = asyncio.run(three(s))
        assert first.stored and third.stored
        assert isinstance(bad, Conflict)
        assert s.counts()["phone_messages"] == 2 and [p.id for p in s.persons()] == ["device-d1"]


def test_session_inputs_give_time_ordered_chunks_and_the_tags_fixes(tmp_path):
    with Store(tmp_path / "h.db") as s:
        s.put_person(Person("p", device_id="d1", tag_id="t1"))
        for mid in (3, 1, 2):
            _ingest(s, _batch(mid))
        t = T0 + np.arange(20, 80, 10, dtype=np.int64) * 12_500_000
        fx = UwbFixes(t, np.ones(len(t)), np.ones(len(t)))
        asyncio.run(s.ingest_uwb([UwbBatch("t1", T0, fixes=fx)], auto_register=True))
        s.put_site(Site.from_dict({"anchors": [{"id": "1", "x": 0, "y": 0}]}))
        inp = s.session_inputs("s1")
        (chunk,) = inp.chunks
        assert chunk.sensor == "gyroscope" and len(chunk) == 60 and np.all(np.diff(chunk.t_ns) > 0)
        assert inp.fixes is not None and inp.fixes.t_ns.tolist() == t.tolist()
        assert inp.site is not None and inp.session.person_id == "p" and inp.session.tag_id == "t1"


def test_variants_and_references_round_trip(tmp_path):
    pose = Pose(T0, 1.0, 2.0, 0.5, "fused", "motion", 0.7, 0.4, np.eye(3), "step")
    out = TrackerOutput(
        [pose], [StepEvent(T0, T0 + 5, 2.0, -1.0, 0.1, 0.7, 40)], [TrackerEvent(T0, "beta", 0.41)]
    )
    with Store(tmp_path / "h.db") as s:
        _ingest(s, _batch(1))
        s.put_variant("s1", "pdr_only", out)
        s.put_variant("s1", "pdr_only", out)  # replaces
        back = s.session_output("s1", "pdr_only")
        assert (
            len(back.poses) == 1 and back.poses[0].x == 1.0 and np.array_equal(back.poses[0].cov, np.eye(3))
        )
        assert back.steps[0].samples == 40 and back.events[0].value == 0.41
        assert s.variants("s1") == ["pdr_only"]
        s.put_reference("s1", "truth", {"points": [[0, 1, 2]]})
        assert s.reference("s1", "truth") == {"points": [[0, 1, 2]]} and s.references("s1") == ["truth"]


def test_cutting_the_live_track_keeps_what_is_older_than_the_cut_even_inside_a_chunk(tmp_path):
    def out(k0: int, k1: int) -> TrackerOutput:  # one chunk of each kind, a second apart
        ts = [T0 + k * 1_000_000_000 for k in range(k0, k1)]
        return TrackerOutput(
            [Pose(t, 1.0, 2.0, 0.5, "fused", "motion", 0.7, 0.4, np.eye(3), "step") for t in ts],
            [StepEvent(t - 5, t, 2.0, -1.0, 0.1, 0.7, 40) for t in ts],
            [TrackerEvent(t, "beta", 0.41) for t in ts],
        )

    with Store(tmp_path / "h.db") as s:
        _ingest(s, _batch(1))
        for k0 in (0, 4, 8):
            s.append_live("p", "s1", out(k0, k0 + 4))
        cut = T0 + 6 * 1_000_000_000
        s.cut_live("s1", cut)
        s.wait_written()
        back = s.session_output("s1")
        want = [T0 + k * 1_000_000_000 for k in range(6)]
        assert [p.t_ns for p in back.poses] == want
        assert [x.t_end_ns for x in back.steps] == want and [e.t_ns for e in back.events] == want
        assert s.last_output_t("p") == want[-1]  # the straddling chunk's span is its kept part
        s.append_live("p", "s1", out(6, 9))
        s.wait_written()
        assert [p.t_ns for p in s.session_output("s1").poses] == [T0 + k * 1_000_000_000 for k in range(9)]


def test_reads_in_a_snapshot_see_nothing_committed_after_its_first_read(tmp_path):
    with Store(tmp_path / "h.db") as s:
        _ingest(s, _batch(1))
        with s.snapshot():
            assert len(s.phone_batches("s1")) == 1
            _ingest(s, _batch(2))  # committed by the writer meanwhile
            with s.snapshot():  # nested: the same snapshot
                assert len(s.phone_batches("s1")) == 1
            assert len(s.phone_batches("s1")) == 1 and s.newest_phone_t("s1") == _batch(1).t_range()[0]
        assert len(s.phone_batches("s1")) == 2


def _tag_part(tag: str, mid: str | None, k: int, source: str = "m1") -> UwbBatch:
    t = np.array([T0 + k * 100_000_000], dtype=np.int64)
    return UwbBatch(tag, T0 + k, source=source, message_id=mid, fixes=UwbFixes(t, [float(k)], [1.0]))


def _insert_uwb_part(conn: sqlite3.Connection, b: UwbBatch) -> tuple[bool, str]:
    """The store's former per-tag insert (a statement per tag part, INSERT OR IGNORE on the
    unique source, message id and tag): the reference for the batched one."""
    person = tx.person_for(conn, "tag_id", b.tag_id, True)
    t0, t1 = b.t_range()
    cur = conn.execute(
        "INSERT OR IGNORE INTO uwb_batches (source, message_id, tag_id, received_ns, t_min_ns, "
        "t_max_ns, n_fixes, n_ranges, data) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
        (b.source, b.message_id, b.tag_id, b.received_ns, t0, t1, b.n_fixes, b.n_ranges, b.pack()),
    )
    return cur.rowcount > 0, person


def test_a_master_message_stores_a_row_per_new_tag_part_as_the_per_tag_insert_did(tmp_path):
    """insert_uwb_batches (a message in a few statements) against the former insert per tag."""
    messages = [
        [_tag_part("a", "1", 0), _tag_part("b", "1", 0)],
        [_tag_part("a", "1", 0), _tag_part("b", "1", 0)],  # re-sent: nothing new
        [_tag_part("a", "1", 0), _tag_part("c", "1", 0)],  # the same id with a new tag
        [_tag_part("a", "1", 0, source="m2"), _tag_part("a", None, 1), _tag_part("a", None, 1)],
        [_tag_part("d", "2", 2), _tag_part("d", "2", 3)],  # one tag twice in a message
    ]
    got = {}
    for name in ("batched", "per_tag"):
        conn = sqlite3.connect(tmp_path / f"{name}.db", isolation_level=None)
        migrate(conn)
        results = []
        for m in messages:
            if name == "batched":
                results.append([(r.stored, r.person_id) for r in tx.insert_uwb_batches(conn, m, True)])
            else:
                results.append([_insert_uwb_part(conn, b) for b in m])
        rows = conn.execute(
            "SELECT source, message_id, tag_id, t_min_ns, n_fixes, data FROM uwb_batches ORDER BY id"
        ).fetchall()
        got[name] = (results, rows, conn.execute("SELECT id, tag_id FROM persons ORDER BY id").fetchall())
    assert got["batched"] == got["per_tag"]
    assert [s for s, _ in got["batched"][0][1]] == [False, False]
    assert len(got["batched"][1]) == 7
