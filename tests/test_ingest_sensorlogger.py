"""POST /api/v1/ingest/sensorlogger: Sensor Logger's body unchanged: storing, duplicates, order, size
limit, registration, metrics. Body parsing and validation (bad numbers, fields, clocks): test_parse.py."""

from __future__ import annotations

import json
import random

import numpy as np
from server_fixtures import client, messages, phone, stored_counts, wait_for

URL = "/api/v1/ingest/sensorlogger"


def test_message_is_stored_and_acknowledged_with_its_sample_count(tmp_path):
    p = phone()
    (m,) = messages(p, 1)
    with client(tmp_path) as c:
        r = c.post(URL, json=m)
        assert r.status_code == 200
        body = r.json()
        assert body["stored"] is True and body["duplicate"] is False
        assert body["samples"] == len(m["payload"]) == 60
        assert stored_counts(c) == {
            "phone_messages": 1,
            "phone_samples": 60,
            "uwb_batches": 0,
            "uwb_fixes": 0,
            "uwb_ranges": 0,
        }


def test_duplicate_message_is_stored_once(tmp_path):
    p = phone()
    (m,) = messages(p, 1)
    with client(tmp_path) as c:
        replies = [c.post(URL, json=m).json() for _ in range(3)]
        assert [r["duplicate"] for r in replies] == [False, True, True]
        assert stored_counts(c)["phone_samples"] == 60
        (s,) = c.get("/api/v1/sessions").json()
        assert s["n_messages"] == 1 and s["n_samples"] == 60


def test_out_of_order_messages_are_tracked_in_time_order(tmp_path):
    p = phone(seconds_ago=20)
    ms = messages(p, 40)
    random.Random(3).shuffle(pairs := [ms[i : i + 2] for i in range(0, len(ms), 2)])
    order = [m for pair in pairs for m in reversed(pair)]  # each pair swapped, pairs shuffled
    with client(tmp_path, reorder_window_s=30.0) as c:
        for m in order:
            assert c.post(URL, json=m).status_code == 200
        rt = c.app.state.runtime
        pid = c.get("/api/v1/persons").json()[0]["id"]
    # leaving the client stops the runtime, which feeds everything held, in time order
    assert rt.counters["late"] == 0
    tr = rt._persons[pid].tracker
    assert tr.counters["imu_dropped_backwards"] == 0
    assert rt.counters["fed_messages"] == 40
    assert tr.snapshot().steps > 10  # 10 s of walking at 1.8 steps/s


def test_malformed_json_is_400_and_nothing_is_stored(tmp_path):
    with client(tmp_path) as c:
        r = c.post(
            URL, content=b'{"messageId": 1, "payload": [', headers={"content-type": "application/json"}
        )
        assert r.status_code == 400
        assert "malformed JSON" in r.text
        assert stored_counts(c)["phone_messages"] == 0


def test_body_over_the_size_limit_is_413_by_header_and_by_actual_size(tmp_path):
    (m,) = messages(phone(), 1)
    body = json.dumps(m).encode()
    with client(tmp_path, max_body_bytes=1000) as c:
        r = c.post(URL, content=body, headers={"content-type": "application/json"})
        assert r.status_code == 413

        def chunks():  # no Content-Length: chunked transfer, the size is only known while reading
            for i in range(0, len(body), 500):
                yield body[i : i + 500]

        r = c.post(URL, content=chunks(), headers={"content-type": "application/json"})
        assert r.status_code == 413
        assert stored_counts(c)["phone_messages"] == 0


def test_unknown_phone_without_auto_registration_gets_a_499_telling_what_to_do(tmp_path):
    (m,) = messages(phone(), 1)
    with client(tmp_path, auto_register=False) as c:
        r = c.post(URL, json=m)
        assert r.status_code == 499
        assert m["deviceId"] in r.text and "PUT /api/v1/persons" in r.text
        assert stored_counts(c)["phone_messages"] == 0
        assert c.put("/api/v1/persons/alice", json={"device_id": m["deviceId"]}).status_code == 200
        r = c.post(URL, json=m)
        assert r.status_code == 200 and r.json()["person_id"] == "alice"


def test_unknown_phone_is_registered_automatically(tmp_path):
    (m,) = messages(phone(), 1)
    with client(tmp_path) as c:
        assert c.post(URL, json=m).json()["person_id"] == f"device-{m['deviceId']}"
        (person,) = c.get("/api/v1/persons").json()
        assert person["auto"] is True and person["device_id"] == m["deviceId"]


def test_a_later_ios_message_without_gravity_is_converted_by_the_frame_stored_for_its_session(tmp_path):
    # The first message is iOS with "Standardise Units & Frames" off (the uncalibrated accelerometer in
    # g, every acceleration negated); the second carries only the calibrated accelerometer, which
    # alone says nothing about the frame: the session's stored frame converts it.
    m1, m2 = messages(phone(), 2)
    assert m1["sessionId"] == m2["sessionId"]
    t1, t2 = m1["payload"][0]["time"], m2["payload"][-1]["time"] + 1

    def readings(name, t, x, y, z):
        return [{"name": name, "time": t + i, "values": {"x": x, "y": y, "z": z}} for i in range(3)]

    m1["payload"] = [r for r in m1["payload"] if r["name"] not in ("totalacceleration", "gravity")]
    m1["payload"] += readings("accelerometeruncalibrated", t1, 0.0, 0.0, -1.0)
    m1["payload"] += readings("gravity", t1, 0.0, 0.0, -9.80665)
    m2["payload"] = [
        r for r in m2["payload"] if r["name"] not in ("totalacceleration", "gravity", "accelerometer")
    ]
    m2["payload"] += readings("accelerometer", t2, 0.1, 0.0, 0.0)
    with client(tmp_path) as c:
        assert c.post(URL, json=m1).status_code == 200
        assert c.post(URL, json=m2).status_code == 200
        store = c.app.state.store
        (s,) = store.sessions()
        assert s.frame == "ios_unstandardised"
        second = next(b for b in store.phone_batches(s.id) if b.message_id == m2["messageId"])
        assert "gravity" not in second.sensors
        np.testing.assert_allclose(second.sensors["accelerometer"][1], [[-0.1, 0.0, 0.0]] * 3)


def test_stored_samples_match_the_message_bit_for_bit(tmp_path):
    (m,) = messages(phone(), 1)
    with client(tmp_path) as c:
        c.post(URL, json=m)
        (b,) = c.app.state.store.phone_batches(m["sessionId"])
        gyro = [r for r in m["payload"] if r["name"] == "gyroscope"]
        t, xyz = b.sensors["gyroscope"]
        assert t.tolist() == [r["time"] for r in gyro]
        assert xyz.tolist() == [[r["values"][k] for k in "xyz"] for r in gyro]


def test_ingest_latency_histogram_counts_each_request(tmp_path):
    ms = messages(phone(), 3)
    with client(tmp_path) as c:
        for m in ms:
            c.post(URL, json=m)
        text = wait_for(
            lambda: (
                (t := c.get("/metrics").text) and 'latency_seconds_count{route="sensorlogger"} 3.0' in t and t
            )
        )
        assert 'humantrack_messages_total{result="stored",route="sensorlogger"} 3.0' in text


def test_a_gap_reading_is_stored_with_its_batch_once_and_becomes_a_session_event(tmp_path):
    from server.store import LOGGER_GAP

    (m,) = messages(phone(), 1)
    start = m["payload"][0]["time"]
    m["payload"].append({"name": "gap", "time": start, "values": {"seconds": 12.5, "reason": "page hidden"}})
    bad = {**m, "messageId": m["messageId"] + 1, "payload": [{"name": "gap", "time": start, "values": {}}]}
    with client(tmp_path) as c:
        for _ in range(2):  # a resent message records its gap once
            r = c.post(URL, json=m)
            assert r.status_code == 200 and r.json()["ignored_readings"] == 0
        store = c.app.state.store
        (batch,) = store.phone_batches(m["sessionId"])
        assert batch.gaps == [(start, 12.5, "page hidden")]
        events = [e for e in store.session_output(m["sessionId"]).events if e.event == LOGGER_GAP]
        assert [(e.t_ns, e.value) for e in events] == [(start, 12.5)]
        r = c.post(URL, json=bad)
        assert r.status_code == 422 and r.json()["field"] == "payload[0].values.seconds"
