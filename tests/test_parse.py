"""Ingest parsing (server/parse.py): bad numbers dropped and counted, structure errors 422 naming the
field, clock skew and backwards time refused, test pushes, iOS acceleration frames, UWB outside the site."""

from __future__ import annotations

import json
import time

import numpy as np
from server_fixtures import SITE, client, fixes, imu_body, messages, phone, stored_counts

SENSORLOGGER = "/api/v1/ingest/sensorlogger"
IMU = "/api/v1/ingest/imu"
UWB = "/api/v1/ingest/uwb"


def test_test_push_gets_200_and_stores_nothing(tmp_path):
    body = {"messageId": 0, "sessionId": "s", "deviceId": "d", "payload": [{"name": "test", "values": {}}]}
    with client(tmp_path) as c:
        r = c.post(SENSORLOGGER, json=body)
        assert r.status_code == 200 and r.json()["test"] is True
        assert stored_counts(c)["phone_messages"] == 0


def test_unknown_readings_are_ignored_and_counted(tmp_path):
    p = phone()
    (m,) = messages(p, 1)
    m["payload"] += [
        {"name": "location", "time": m["payload"][0]["time"], "values": {"latitude": 1.0, "longitude": 2.0}},
        {"name": "battery", "time": m["payload"][0]["time"], "values": {"batteryLevel": 0.5}},
    ]
    with client(tmp_path) as c:
        r = c.post(SENSORLOGGER, json=m)
        assert r.status_code == 200
        assert r.json()["ignored_readings"] == 2 and r.json()["samples"] == 60


def test_missing_field_is_422_naming_it(tmp_path):
    (m,) = messages(phone(), 1)
    del m["sessionId"]
    with client(tmp_path) as c:
        r = c.post(SENSORLOGGER, json=m)
        assert r.status_code == 422 and r.json()["field"] == "sessionId"
        m2 = dict(messages(phone(1), 1)[0], messageId="seven")
        r = c.post(SENSORLOGGER, json=m2)
        assert r.status_code == 422 and r.json()["field"] == "messageId"
        m3 = messages(phone(2), 1)[0]
        del m3["payload"][5]["time"]
        r = c.post(SENSORLOGGER, json=m3)
        assert r.status_code == 422 and r.json()["field"] == "payload[5].time"
        assert stored_counts(c)["phone_messages"] == 0


def test_nan_infinite_and_non_numeric_readings_are_dropped_counted_and_the_rest_kept(tmp_path):
    (m,) = messages(phone(), 1)
    m["payload"][0]["values"]["x"] = float("nan")
    m["payload"][1]["values"]["y"] = float("inf")
    m["payload"][2]["values"]["z"] = "abc"
    m["payload"][3]["values"]["x"] = None
    body = json.dumps(m).encode()  # Python's json writes NaN / Infinity literals
    with client(tmp_path) as c:
        r = c.post(SENSORLOGGER, content=body, headers={"content-type": "application/json"})
        assert r.status_code == 200
        assert r.json()["dropped"] == {"nonfinite": 4} and r.json()["samples"] == 56
        assert stored_counts(c)["phone_samples"] == 56
        assert 'humantrack_samples_dropped_total{reason="nonfinite"} 4.0' in c.get("/metrics").text


def test_timestamp_a_day_away_from_server_clock_is_refused_for_the_phone_user(tmp_path):
    (m,) = messages(phone(), 1)
    m["payload"][7]["time"] += 2 * 86400 * 10**9
    with client(tmp_path) as c:
        r = c.post(SENSORLOGGER, json=m)
        assert r.status_code == 499  # Sensor Logger shows this text to its user
        assert "payload[7].time" in r.text and "clock" in r.text
        assert stored_counts(c)["phone_messages"] == 0


def test_a_recording_from_last_week_is_refused_with_the_two_commands_that_take_it(tmp_path):
    (m,) = messages(phone(), 1)
    for r in m["payload"]:
        r["time"] -= 7 * 86400 * 10**9
    uwb = {"fixes": [{"tag": "t1", "time_ns": m["payload"][0]["time"], "x": 1.0, "y": 2.0}]}
    with client(tmp_path) as c:
        for reply in (c.post(SENSORLOGGER, json=m), c.post("/api/v1/ingest/uwb", json=uwb)):
            assert reply.status_code in (422, 499)
            assert "humantrack replay FILE --time now" in reply.text
            assert "humantrack import FILE --db PATH" in reply.text


def test_time_going_backwards_within_a_sensor_is_refused(tmp_path):
    (m,) = messages(phone(), 1)
    accs = [i for i, r in enumerate(m["payload"]) if r["name"] == "totalacceleration"]
    m["payload"][accs[4]]["time"] = m["payload"][accs[2]]["time"] - 1
    with client(tmp_path) as c:
        r = c.post(SENSORLOGGER, json=m)
        assert r.status_code == 499 and "backwards" in r.text and f"payload[{accs[4]}]" in r.text
        assert stored_counts(c)["phone_messages"] == 0


def test_ios_unstandardised_acceleration_is_converted_to_android_convention(tmp_path):
    # iOS with "Standardise Units & Frames" off (Sensor Logger's UNITS.md / CROSSPLATFORM.md): every
    # acceleration negated; the uncalibrated accelerometer (gravity included) in g, the calibrated
    # accelerometer and gravity in m/s². Phone lying face up.
    (m,) = messages(phone(), 1)
    t = m["payload"][0]["time"]

    def readings(name, x, y, z):
        return [{"name": name, "time": t + i, "values": {"x": x, "y": y, "z": z}} for i in range(3)]

    m["payload"] = [r for r in m["payload"] if r["name"] != "totalacceleration"]
    m["payload"] += readings("accelerometeruncalibrated", 0.0, 0.0, -1.0)
    m["payload"] += readings("gravity", 0.0, 0.0, -9.80665) + readings("accelerometer", 0.1, 0.0, 0.0)
    with client(tmp_path) as c:
        assert c.post(SENSORLOGGER, json=m).status_code == 200
        store = c.app.state.store
        (s,) = store.sessions()
        assert s.frame == "ios_unstandardised"
        (b,) = store.phone_batches(s.id)
        np.testing.assert_allclose(b.sensors["totalacceleration"][1], [[0.0, 0.0, 9.80665]] * 3)
        np.testing.assert_allclose(b.sensors["gravity"][1], [[0.0, 0.0, 9.80665]] * 3)
        np.testing.assert_allclose(b.sensors["accelerometer"][1], [[-0.1, 0.0, 0.0]] * 3)


def test_android_uncalibrated_accelerometer_is_the_total_acceleration_with_gravity(tmp_path):
    (m,) = messages(phone(), 1)
    for r in m["payload"]:
        if r["name"] == "totalacceleration":
            r["name"] = "accelerometerUncalibrated"
    with client(tmp_path) as c:
        assert c.post(SENSORLOGGER, json=m).status_code == 200
        (s,) = c.app.state.store.sessions()
        (b,) = c.app.state.store.phone_batches(m["sessionId"])
        assert "accelerometer" not in b.sensors and s.frame == "android"
        total = [
            [r["values"][k] for k in "xyz"] for r in m["payload"] if r["name"] == "accelerometerUncalibrated"
        ]
        assert b.sensors["totalacceleration"][1].tolist() == total


def test_columnar_bad_values_are_dropped_and_counted(tmp_path):
    b = imu_body()
    b["sensors"]["gyroscope"]["x"][3] = None
    b["sensors"]["gyroscope"]["z"][5] = "x"
    with client(tmp_path) as c:
        r = c.post(IMU, json=b).json()
        assert r["samples"] == 78 and r["dropped"] == {"nonfinite": 2}


def test_columnar_length_mismatch_is_422_naming_the_column(tmp_path):
    b = imu_body()
    b["sensors"]["gyroscope"]["y"] = [0.0] * 3
    with client(tmp_path) as c:
        r = c.post(IMU, json=b)
        assert r.status_code == 422 and r.json()["field"] == "sensors.gyroscope.y"
        assert c.app.state.store.counts()["phone_messages"] == 0


def test_columnar_time_backwards_and_far_times_are_422(tmp_path):
    b = imu_body()
    b["sensors"]["gyroscope"]["t_ns"][10] -= 10**9
    far = imu_body(message_id=2)
    far["sensors"]["gyroscope"]["t_ns"] = [t - 3 * 86400 * 10**9 for t in far["sensors"]["gyroscope"]["t_ns"]]
    with client(tmp_path) as c:
        r = c.post(IMU, json=b)
        assert r.status_code == 422 and r.json()["field"] == "sensors.gyroscope.t_ns"
        r = c.post(IMU, json=far)
        assert r.status_code == 422 and "clock" in r.json()["detail"]
        assert c.app.state.store.counts()["phone_messages"] == 0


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


def test_uwb_empty_message_and_missing_fields_are_422(tmp_path):
    with client(tmp_path) as c:
        assert c.post(UWB, json={}).status_code == 422
        r = c.post(UWB, json={"fixes": [{"tag": "1", "x": 1.0, "y": 2.0}]})
        assert r.status_code == 422 and r.json()["field"] == "fixes[0].time_ns"
