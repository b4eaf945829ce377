"""The SQLite store: migrations, compact raw blobs, idempotent inserts, outputs, variants, references."""

from __future__ import annotations

import sqlite3

import numpy as np
import pytest

from server import codec
from server.safety_store import MIGRATION as SAFETY_MIGRATION  # issue 11
from server.store import Person, PhoneBatch, Store, UwbBatch
from tracker.types import Pose, Site, StepEvent, TrackerEvent, TrackerOutput, UwbFixes

T0 = 1_700_000_000_000_000_000


def _batch(mid: int, n: int = 20, session: str = "s1") -> PhoneBatch:
    rng = np.random.default_rng(mid)
    t = T0 + (mid * n + np.arange(n, dtype=np.int64)) * 12_500_000
    return PhoneBatch("d1", session, mid, T0 + mid, {"gyroscope": (t, rng.normal(size=(n, 3)))})


def test_codec_round_trips_bit_for_bit_and_is_compact():
    rng = np.random.default_rng(0)
    t = T0 + np.arange(2000, dtype=np.int64) * 12_500_000
    arrays = {"t:a": t, "v:a": rng.normal(size=(2000, 3)), "names": ["x", "y"]}
    blob = codec.pack(arrays)
    back = codec.unpack(blob)
    assert back["t:a"].tolist() == t.tolist() and np.array_equal(back["v:a"], arrays["v:a"])
    assert back["names"] == ["x", "y"]
    assert len(blob) < 2000 * (8 + 24) * 0.95  # the times compress to almost nothing


def test_migrations_are_recorded_and_reopening_keeps_data(tmp_path):
    path = tmp_path / "h.db"
    with Store(path) as s:
        assert s.schema_version() == 2  # initial schema, safety (issue 11)
        s.write(lambda c: s.insert_phone_batch(c, _batch(1), True))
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
            s.write(lambda c, mid=mid: s.insert_phone_batch(c, _batch(mid, n=200), True))
        (rows,) = s._reader().execute("SELECT COUNT(*) FROM phone_batches").fetchone()
        assert rows == 5 and s.counts()["phone_samples"] == 1000


def test_a_failing_request_does_not_spoil_the_others_in_its_transaction(tmp_path):
    with Store(tmp_path / "h.db") as s:
        futs = [s.submit(lambda c: s.insert_phone_batch(c, _batch(1), True))]
        futs.append(s.submit(lambda c: (_ for _ in ()).throw(ValueError("bad"))))
        futs.append(s.submit(lambda c: s.insert_phone_batch(c, _batch(2), True)))
        assert futs[0].result().stored and futs[2].result().stored
        with pytest.raises(ValueError):
            futs[1].result()
        assert s.counts()["phone_messages"] == 2


def test_session_inputs_give_time_ordered_chunks_and_the_tags_fixes(tmp_path):
    with Store(tmp_path / "h.db") as s:
        s.put_person(Person("p", device_id="d1", tag_id="t1"))
        for mid in (3, 1, 2):
            s.write(lambda c, mid=mid: s.insert_phone_batch(c, _batch(mid), True))
        t = T0 + np.arange(20, 80, 10, dtype=np.int64) * 12_500_000
        fx = UwbFixes(t, np.ones(len(t)), np.ones(len(t)))
        s.write(lambda c: s.insert_uwb_batch(c, UwbBatch("t1", T0, fixes=fx), True))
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
        s.write(lambda c: s.insert_phone_batch(c, _batch(1), True))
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
