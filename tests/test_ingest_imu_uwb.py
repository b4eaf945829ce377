"""POST /api/v1/ingest/imu (columnar batches) and /api/v1/ingest/uwb (fixes and ranges)."""

from __future__ import annotations

import json
import time

from server_fixtures import SITE, client, fixes, phone

IMU = "/api/v1/ingest/imu"
UWB = "/api/v1/ingest/uwb"


def _imu(n: int = 40, message_id: int = 1, **overrides) -> dict:
    t0 = time.time_ns() - 10**9
    t = [t0 + i * 12_500_000 for i in range(n)]
    body = {
        "deviceId": "logger-1",
        "sessionId": "sess-imu",
        "messageId": message_id,
        "sensors": {
            "totalacceleration": {"t_ns": t, "x": [0.1] * n, "y": [0.2] * n, "z": [9.8] * n},
            "gyroscope": {"t_ns": list(t), "x": [0.0] * n, "y": [0.0] * n, "z": [0.01] * n},
        },
    }
    body.update(overrides)
    return body


def test_columnar_batch_is_stored_once(tmp_path):
    with client(tmp_path) as c:
        replies = [c.post(IMU, json=_imu()).json() for _ in range(3)]
        assert [r["duplicate"] for r in replies] == [False, True, True]
        assert replies[0]["samples"] == 80
        assert c.app.state.store.counts()["phone_samples"] == 80


def test_columnar_bad_values_are_dropped_and_counted(tmp_path):
    b = _imu()
    b["sensors"]["gyroscope"]["x"][3] = None
    b["sensors"]["gyroscope"]["z"][5] = "x"
    with client(tmp_path) as c:
        r = c.post(IMU, json=b).json()
        assert r["samples"] == 78 and r["dropped"] == {"nonfinite": 2}


def test_columnar_length_mismatch_is_422_naming_the_column(tmp_path):
    b = _imu()
    b["sensors"]["gyroscope"]["y"] = [0.0] * 3
    with client(tmp_path) as c:
        r = c.post(IMU, json=b)
        assert r.status_code == 422 and r.json()["field"] == "sensors.gyroscope.y"
        assert c.app.state.store.counts()["phone_messages"] == 0


def test_columnar_time_backwards_and_far_times_are_422(tmp_path):
    b = _imu()
    b["sensors"]["gyroscope"]["t_ns"][10] -= 10**9
    far = _imu(message_id=2)
    far["sensors"]["gyroscope"]["t_ns"] = [t - 3 * 86400 * 10**9 for t in far["sensors"]["gyroscope"]["t_ns"]]
    with client(tmp_path) as c:
        r = c.post(IMU, json=b)
        assert r.status_code == 422 and r.json()["field"] == "sensors.gyroscope.t_ns"
        r = c.post(IMU, json=far)
        assert r.status_code == 422 and "clock" in r.json()["detail"]
        assert c.app.state.store.counts()["phone_messages"] == 0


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


def test_uwb_fix_far_outside_the_site_is_rejected_and_counted(tmp_path):
    p = phone()
    fx = fixes(p, 0.5)
    fx[2]["x"] = 500.0
    fx[3]["y"] = float("nan")
    with client(tmp_path) as c:
        c.put("/api/v1/site", json=SITE)
        r = c.post(UWB, content=json.dumps({"fixes": fx}), headers={"content-type": "application/json"})
        assert r.status_code == 200
        assert r.json()["fixes"] == len(fx) - 2 and r.json()["dropped"] == {"outside_site": 1, "nonfinite": 1}
        text = c.get("/metrics").text
        assert 'humantrack_samples_dropped_total{reason="outside_site"} 1.0' in text


def test_uwb_range_to_unknown_anchor_or_negative_is_dropped(tmp_path):
    t = time.time_ns()
    ranges = [
        {"tag": "7", "time_ns": t, "anchor": "1", "range_m": 3.0},
        {"tag": "7", "time_ns": t + 1, "anchor": "99", "range_m": 3.0},
        {"tag": "7", "time_ns": t + 2, "anchor": "2", "range_m": -1.0},
    ]
    with client(tmp_path) as c:
        c.put("/api/v1/site", json=SITE)
        r = c.post(UWB, json={"ranges": ranges}).json()
        assert r["ranges"] == 1 and r["dropped"] == {"unknown_anchor": 1, "bad_range": 1}


def test_uwb_unknown_tag_without_auto_registration_is_refused_with_instructions(tmp_path):
    p = phone()
    with client(tmp_path, auto_register=False) as c:
        r = c.post(UWB, json={"fixes": fixes(p, 0.3)})
        assert r.status_code == 403 and "PUT /api/v1/persons" in r.json()["detail"]
        assert c.app.state.store.counts()["uwb_batches"] == 0


def test_uwb_empty_message_and_missing_fields_are_422(tmp_path):
    with client(tmp_path) as c:
        assert c.post(UWB, json={}).status_code == 422
        r = c.post(UWB, json={"fixes": [{"tag": "1", "x": 1.0, "y": 2.0}]})
        assert r.status_code == 422 and r.json()["field"] == "fixes[0].time_ns"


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
