"""Registry, site, sessions, tracks, the position stream, /healthz and /metrics through the TestClient."""

from __future__ import annotations

import csv
import io
import math
import time

from server_fixtures import SITE, client, phone

SL = "/api/v1/ingest/sensorlogger"


def _walk(c, p, seconds: float) -> None:
    for k in range(1, int(seconds * 4) + 1):
        up = p.t0_ns + k * 250_000_000
        assert c.post(SL, json=p.message(up)).status_code == 200
        assert c.post("/api/v1/ingest/uwb", json={"fixes": p.fixes(up)}).status_code == 200


def _alice_walked(c, p) -> None:
    """The site, alice with the phone and its tag, a 10 s walk, everything held fed."""
    c.put("/api/v1/site", json=SITE)
    c.put("/api/v1/persons/alice", json={"device_id": p.device_id, "tag_id": p.tag_id})
    _walk(c, p, 10)
    c.app.state.runtime.stop()


def test_person_put_get_and_list_with_latest_pose(tmp_path):
    p = phone(seconds_ago=15)
    with client(tmp_path) as c:
        c.put("/api/v1/site", json=SITE)
        r = c.put(
            "/api/v1/persons/alice", json={"name": "Alice", "device_id": p.device_id, "tag_id": p.tag_id}
        )
        assert r.status_code == 200 and r.json()["name"] == "Alice"
        _walk(c, p, 10)
        c.app.state.runtime.stop()  # feed everything held
        (person,) = c.get("/api/v1/persons").json()
        assert person["id"] == "alice" and person["pose"]["source"] == "fused"
        x, y = person["pose"]["x"], person["pose"]["y"]
        tx, ty, _ = p.truth(__import__("numpy").array([person["pose"]["t_ns"]]))
        assert math.hypot(x - tx[0], y - ty[0]) < 2.0  # the fused pose is near the true walker
        assert person["activity"] in ("motion", "still") and person["data_age_s"] >= 0
        assert c.get("/api/v1/persons/alice").json()["device_id"] == p.device_id
        assert c.get("/api/v1/persons/nobody").status_code == 404


def test_assigning_a_device_takes_it_from_the_auto_registered_person(tmp_path):
    p = phone()
    with client(tmp_path) as c:
        c.post(SL, json=p.message(p.t0_ns + 250_000_000))
        assert [x["id"] for x in c.get("/api/v1/persons").json()] == [f"device-{p.device_id}"]
        c.put("/api/v1/persons/bob", json={"device_id": p.device_id})
        assert [x["id"] for x in c.get("/api/v1/persons").json()] == ["bob"]
        assert c.put("/api/v1/persons/bad id!", json={"name": "x"}).status_code == 422
        assert c.put("/api/v1/persons/empty", json={}).status_code == 422


def test_site_put_get_and_bad_site(tmp_path):
    with client(tmp_path) as c:
        assert c.get("/api/v1/site").status_code == 404
        assert c.put("/api/v1/site", json=SITE).status_code == 200
        got = c.get("/api/v1/site").json()
        assert [a["id"] for a in got["anchors"]] == ["1", "2", "3", "4"] and got["anchors"][1]["x"] == 40.0
        r = c.put("/api/v1/site", json={"anchors": [{"id": "1", "x": "far"}]})
        assert r.status_code == 422 and "anchors[0]" in r.json()["detail"]
        assert c.put("/api/v1/site", json={"anchors": "none"}).status_code == 422


def test_calibrate_recovers_anchor_geometry_from_ranges(tmp_path):
    pos = {"1": (0.0, 0.0), "2": (40.0, 0.0), "3": (40.0, 30.0), "4": (0.0, 30.0)}
    ranges = [{"a": a, "b": b, "range_m": math.dist(pos[a], pos[b])} for a in pos for b in pos if a < b]
    with client(tmp_path) as c:
        r = c.post("/api/v1/site/calibrate", json={"ranges": ranges})
        assert r.status_code == 200, r.text
        anchors = {a["id"]: (a["x"], a["y"]) for a in r.json()["site"]["anchors"]}
        for k, (x, y) in pos.items():
            assert math.hypot(anchors[k][0] - x, anchors[k][1] - y) < 1e-3
        assert c.get("/api/v1/site").json()["anchors"][2]["x"] == r.json()["site"]["anchors"][2]["x"]
        bad = c.post("/api/v1/site/calibrate", json={"ranges": [{"a": "1", "b": "1", "range_m": 3}]})
        assert bad.status_code == 422


def test_sessions_list_detail_track_csv_and_geojson(tmp_path):
    p = phone(seconds_ago=15)
    with client(tmp_path, track_flush_s=0.0) as c:
        _alice_walked(c, p)
        (s,) = c.get("/api/v1/sessions").json()
        assert s["id"] == p.session_id and s["n_samples"] == 40 * 60 and s["person_id"] == "alice"
        detail = c.get(f"/api/v1/sessions/{p.session_id}").json()
        assert detail["variants"] == ["live"]
        for source in ("fused", "pdr", "uwb"):
            r = c.get(f"/api/v1/sessions/{p.session_id}/track.csv?source={source}")
            assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
            rows = list(csv.DictReader(io.StringIO(r.text)))
            assert list(rows[0]) == [
                "time_ns",
                "x",
                "y",
                "heading_rad",
                "source",
                "activity",
                "step_length_m",
            ]
            assert {row["source"] for row in rows} == {source}
            times = [int(row["time_ns"]) for row in rows]
            assert times == sorted(times) and len(rows) > 5
        g = c.get(f"/api/v1/sessions/{p.session_id}/track.geojson").json()
        assert g["type"] == "FeatureCollection" and g["features"][0]["geometry"]["type"] == "LineString"
        assert c.get("/api/v1/sessions/nope").status_code == 404
        assert c.get(f"/api/v1/sessions/{p.session_id}/track.csv?source=bogus").status_code == 422


def test_position_stream_sends_omlox_locations(tmp_path):
    p = phone(seconds_ago=12)
    with client(tmp_path) as c:
        c.put("/api/v1/site", json=SITE)
        c.put("/api/v1/persons/alice", json={"device_id": p.device_id, "tag_id": p.tag_id})
        with c.websocket_connect("/api/v1/stream/positions?source=fused,uwb") as ws:
            _walk(c, p, 5)
            loc = ws.receive_json()
        assert loc["position"]["type"] == "Point" and len(loc["position"]["coordinates"]) == 2
        assert loc["crs"] == "local" and loc["provider_type"] == "uwb" and loc["provider_id"] == "alice"
        assert loc["properties"]["source"] in ("fused", "uwb") and loc["timestamp_generated"].endswith("Z")


def test_healthz_and_metrics(tmp_path):
    with client(tmp_path) as c:
        # ready turns true once the runtime (and its tracker workers) has started: wait for it
        deadline = time.monotonic() + 30.0
        while True:
            h = c.get("/healthz", headers={"authorization": ""}).json()
            if h["ready"] or time.monotonic() > deadline:
                break
            time.sleep(0.1)
        assert (
            h["status"] == "ok" and h["ready"] is True and h["schema_version"] == 2
        )  # initial, safety (issue 11)
        text = c.get("/metrics").text
        for name in ("humantrack_queue_depth", "process_resident_memory_bytes", "humantrack_persons"):
            assert name in text
        assert c.get("/docs").status_code == 200


def test_the_smoothed_track_of_a_session_live_and_reprocessed(tmp_path):
    import numpy as np

    p = phone(seconds_ago=15)
    with client(tmp_path, track_flush_s=0.0) as c:
        _alice_walked(c, p)
        url = f"/api/v1/sessions/{p.session_id}/track.csv"

        def rows(query: str) -> list[dict[str, str]]:
            r = c.get(f"{url}?{query}")
            assert r.status_code == 200, r.text
            return list(csv.DictReader(io.StringIO(r.text)))

        live = rows("source=smoothed")  # tracked again from the stored raw data, smoothed
        assert {row["source"] for row in live} == {"smoothed"} and len(live) > 5
        times = [int(row["time_ns"]) for row in live]
        assert times == sorted(times)
        tx, ty, _ = p.truth(np.array(times))
        err = np.hypot(
            np.array([float(r["x"]) for r in live]) - tx, np.array([float(r["y"]) for r in live]) - ty
        )
        assert err.max() < 2.0  # near the true walker, as the fused track
        r = c.post(f"/api/v1/sessions/{p.session_id}/reprocess", json={"variant": "again", "settings": {}})
        assert r.status_code == 201, r.text
        again = rows("source=smoothed&variant=again")  # kept with the variant
        assert [row["time_ns"] for row in again] == [row["time_ns"] for row in live]
        assert [row["x"] for row in again] == [row["x"] for row in live]
        fused = rows("source=fused&variant=again")  # the same data tracked offline
        assert {row["source"] for row in fused} == {"fused"}
        assert [row["time_ns"] for row in fused] == [row["time_ns"] for row in live]  # one per fused pose
