"""POST /api/v1/ingest/imu (columnar batches) and /api/v1/ingest/uwb (fixes and ranges): storing,
duplicates, registration, pairing. Body parsing and validation: test_parse.py."""

from __future__ import annotations

from server_fixtures import SITE, client, fixes, imu_body, phone

IMU = "/api/v1/ingest/imu"
UWB = "/api/v1/ingest/uwb"


def test_columnar_batch_is_stored_once(tmp_path):
    with client(tmp_path) as c:
        replies = [c.post(IMU, json=imu_body()).json() for _ in range(3)]
        assert [r["duplicate"] for r in replies] == [False, True, True]
        assert replies[0]["samples"] == 80
        assert c.app.state.store.counts()["phone_samples"] == 80


def test_uwb_fixes_and_ranges_are_stored_per_tag(tmp_path):
    p = phone()
    fx = fixes(p, 1.0)
    t = fx[0]["time_ns"]
    ranges = [
        {"tag": p.tag_id, "time_ns": t + i, "anchor": a, "range_m": 5.0 + i} for i, a in enumerate("1234")
    ]
    with client(tmp_path) as c:
        c.put("/api/v1/site", json=SITE)
        r = c.post(UWB, json={"messageId": 1, "fixes": fx, "ranges": ranges})
        assert r.status_code == 200
        assert r.json()["fixes"] == len(fx) >= 10 and r.json()["ranges"] == 4
        assert c.post(UWB, json={"messageId": 1, "fixes": fx, "ranges": ranges}).json()["duplicate"] is True
        counts = c.app.state.store.counts()
        assert counts["uwb_fixes"] == len(fx) and counts["uwb_ranges"] == 4
        (b,) = c.app.state.store.uwb_batches(p.tag_id)
        assert b.fixes.x.tolist() == [f["x"] for f in fx]


def test_uwb_unknown_tag_without_auto_registration_is_refused_with_instructions(tmp_path):
    p = phone()
    with client(tmp_path, auto_register=False) as c:
        r = c.post(UWB, json={"fixes": fixes(p, 0.3)})
        assert r.status_code == 403 and "PUT /api/v1/persons" in r.json()["detail"]
        assert c.app.state.store.counts()["uwb_batches"] == 0


def test_phone_and_paired_tag_feed_the_same_tracker(tmp_path):
    p = phone(seconds_ago=10)
    with client(tmp_path) as c:
        c.put("/api/v1/site", json=SITE)
        c.put("/api/v1/persons/alice", json={"device_id": p.device_id, "tag_id": p.tag_id})
        for k in range(1, 21):
            up = p.t0_ns + k * 250_000_000
            assert c.post("/api/v1/ingest/sensorlogger", json=p.message(up)).json()["person_id"] == "alice"
            assert c.post(UWB, json={"fixes": p.fixes(up)}).json()["tags"] == {p.tag_id: "alice"}
    rt = c.app.state.runtime
    assert list(rt._persons) == ["alice"]
    snap = rt._persons["alice"].tracker.snapshot()
    assert snap.counters["uwb_fixes"] > 0 and snap.steps > 5
