"""Fences, robots, safety events and webhooks through the HTTP API (TestClient, real SQLite file)."""

from __future__ import annotations

import asyncio
import json
import math
import time

import httpx
import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from server_fixtures import AUTH, READ, READ_AUTH, SITE, client, phone, wait_for
from server_fixtures import settings as app_settings

from server.app import create_app
from server.webhooks import WebhookSender, WebhookSettings

SL = "/api/v1/ingest/sensorlogger"
SQUARE = {"type": "Polygon", "coordinates": [[[0, 0], [4, 0], [4, 4], [0, 4]]]}
#: Phone 0 of loggers.load walks a 3 m circle around (10, 8): this fence holds the whole circle.
AROUND_WALK = {
    "name": "aisle",
    "kind": "danger",
    "region": {"type": "Polygon", "coordinates": [[[2, 0], [18, 0], [18, 16], [2, 16]]]},
}


def _walk(c, p, seconds: float) -> None:
    for k in range(1, int(seconds * 4) + 1):
        up = p.t0_ns + k * 250_000_000
        assert c.post(SL, json=p.message(up)).status_code == 200
        assert c.post("/api/v1/ingest/uwb", json={"fixes": p.fixes(up)}).status_code == 200


def _send(c, method: str, url: str, obj, **kw):
    """Send a JSON body that may hold NaN or Infinity (Python's json writes them; httpx refuses)."""
    headers = {"content-type": "application/json", **kw.pop("headers", {})}
    return c.request(method, url, content=json.dumps(obj), headers=headers, **kw)


def _robots(rid: str = "agv1", x: float = 10.0, y: float = 8.0, **kw):
    return {"source": "fleet", "robots": [{"id": rid, "time_ns": time.time_ns(), "x": x, "y": y, **kw}]}


def test_fence_put_get_list_delete(tmp_path):
    with client(tmp_path) as c:
        site = dict(SITE, zones=[{"name": "dock", "polygon": [[0, 8], [5, 8], [5, 12], [0, 12]]}])
        assert c.put("/api/v1/site", json=site).status_code == 200
        r = c.put(
            "/api/v1/fences/press",
            json={"name": "press", "region": SQUARE, "kind": "danger", "exit_tolerance": 0.3},
        )
        assert r.status_code == 200, r.text
        assert r.json()["kind"] == "danger" and r.json()["exit_tolerance"] == 0.3
        got = c.get("/api/v1/fences/press", headers=READ_AUTH).json()
        assert got["region"]["type"] == "Polygon" and got["source"] == "api"
        circle = {"region": {"type": "Point", "coordinates": [10, 10]}, "radius": 2.5}
        assert c.put("/api/v1/fences/charger", json=circle).json()["radius"] == 2.5
        # the site's zone becomes a fence within a tick of the service
        ids = wait_for(
            lambda: (
                (ids := {f["id"] for f in c.get("/api/v1/fences").json()})
                >= {"zone:dock", "press", "charger"}
                and ids
            )
        )
        assert ids == {"zone:dock", "press", "charger"}
        assert c.delete("/api/v1/fences/press").status_code == 200
        assert c.get("/api/v1/fences/press").status_code == 404
        assert c.delete("/api/v1/fences/press").status_code == 404
        assert c.put("/api/v1/fences/x", json={"region": SQUARE}, headers=READ_AUTH).status_code == 403


def test_bad_fence_gets_422_naming_the_field_and_nothing_is_stored(tmp_path):
    bowtie = {"type": "Polygon", "coordinates": [[[0, 0], [4, 4], [4, 0], [0, 4]]]}
    cases = [
        ({"region": bowtie}, "region.coordinates", "self-intersecting"),
        (
            {"region": {"type": "Polygon", "coordinates": [[[0, 0], [1, 1]]]}},
            "region.coordinates[0]",
            "at least 3",
        ),
        (
            {"region": {"type": "Polygon", "coordinates": [[[0, 0], [1, 0], [1, math.inf]]]}},
            "region.coordinates[0][2][1]",
            "finite",
        ),
        ({"region": SQUARE, "exit_tolerance": -1}, "exit_tolerance", ">= 0"),
        ({"region": SQUARE, "tolerance_timeout": -0.5}, "tolerance_timeout", ">= 0"),
        ([1, 2], "body", "object"),
    ]
    with client(tmp_path) as c:
        for body, field, words in cases:
            r = _send(c, "PUT", "/api/v1/fences/bad", body)
            assert r.status_code == 422, (body, r.text)
            assert r.json()["field"] == field and words in r.json()["detail"], r.json()
        assert c.get("/api/v1/fences/bad").status_code == 404
        assert c.get("/api/v1/fences").json() == []


def test_robot_ingest_is_idempotent_per_message_and_checks_values(tmp_path):
    with client(tmp_path) as c:
        body = dict(_robots(radius_m=0.6, heading_rad=1.0, speed_mps=0.5), messageId=7)
        r = c.post("/api/v1/ingest/robots", json=body)
        assert r.status_code == 200 and r.json()["stored"] is True
        again = c.post("/api/v1/ingest/robots", json=body).json()
        assert again["duplicate"] is True and again["robots"] == 0
        (robot,) = c.get("/api/v1/robots", headers=READ_AUTH).json()["robots"]
        assert (robot["id"], robot["radius_m"], robot["speed_mps"]) == ("agv1", 0.6, 0.5)
        bad = [
            (_robots(x=math.nan), "robots[0].x"),
            (_robots(radius_m=-1), "robots[0].radius_m"),
            (_robots(speed_mps=1e6), "robots[0].speed_mps"),
            ({"source": "fleet", "robots": [{"id": "a", "time_ns": 5, "x": 0, "y": 0}]}, "robots[0].time_ns"),
            ({"source": "fleet", "robots": [{"id": "a", "x": 0, "y": 0}]}, "robots[0].time_ns"),
            ({"source": "fleet", "robots": []}, "robots"),
            ({"robots": [{"id": "a", "time_ns": time.time_ns(), "x": 0, "y": 0}]}, "source"),
        ]
        for b, field in bad:
            r = _send(c, "POST", "/api/v1/ingest/robots", b)
            assert r.status_code == 422 and r.json()["field"] == field, (b, r.text)
        assert (
            c.post(
                "/api/v1/ingest/robots", content=b"{nope", headers={"content-type": "application/json"}
            ).status_code
            == 400
        )
        assert c.post("/api/v1/ingest/robots", json=_robots(), headers=READ_AUTH).status_code == 403


def test_a_walk_raises_fence_and_proximity_events_on_the_streams_the_store_and_metrics(tmp_path):
    p = phone(seconds_ago=14)
    with client(tmp_path) as c:
        c.put("/api/v1/site", json=SITE)
        c.put("/api/v1/persons/alice", json={"device_id": p.device_id, "tag_id": p.tag_id})
        assert c.put("/api/v1/fences/aisle", json=AROUND_WALK).status_code == 200
        # a robot parked at the centre of the walker's 3 m circle, 2 m radius: threshold 4 m
        assert c.post("/api/v1/ingest/robots", json=_robots(radius_m=2.0)).status_code == 200
        with (
            c.websocket_connect(f"/api/v1/stream/fence_events?token={READ}") as fws,
            c.websocket_connect(f"/api/v1/stream/collision_events?token={READ}") as cws,
        ):
            _walk(c, p, 6)
            fence_ev = fws.receive_json()
            coll_ev = cws.receive_json()
        assert (fence_ev["event_type"], fence_ev["fence_id"], fence_ev["trackable_id"]) == (
            "region_entry",
            "aisle",
            "alice",
        )
        assert fence_ev["properties"]["kind"] == "danger" and fence_ev["entry_time"].endswith("Z")
        assert coll_ev["collision_type"] == "collision_start"
        assert coll_ev["collisions"] == [
            {"id": "alice", "object_type": "person"},
            {"id": "agv1", "object_type": "robot"},
        ]
        assert coll_ev["center_distance"] < 4.0 + 1.0
        got = wait_for(
            lambda: c.get("/api/v1/events?kind=fence&person=alice", headers=READ_AUTH).json()["events"]
        )
        assert got[0]["id"] == fence_ev["id"]
        prox = c.get("/api/v1/events?kind=proximity", headers=READ_AUTH).json()
        assert prox["events"][0]["id"] == coll_ev["id"]
        assert c.get(f"/api/v1/events?since_ns={prox['next_since_ns']}&kind=proximity").json()["events"] == []
        assert c.get("/api/v1/events?kind=bogus").status_code == 422
        assert c.get(f"/api/v1/events?session={p.session_id}").json()["events"]
        text = c.get("/metrics").text
        assert 'humantrack_safety_events_total{kind="fence",type="region_entry"} 1.0' in text
        assert "humantrack_robot_states_total 1.0" in text
        assert "humantrack_safety_event_latency_seconds_count" in text
    # a restart keeps the fences and the events
    with client(tmp_path) as c:
        assert [f["id"] for f in c.get("/api/v1/fences").json()] == ["aisle"]
        again = c.get("/api/v1/events?kind=fence", headers=READ_AUTH).json()["events"]
        assert again[0]["id"] == fence_ev["id"]


def test_safety_settings_apply_and_bad_ones_name_the_field(tmp_path):
    with client(tmp_path) as c:
        r = c.put("/api/v1/safety/settings", json={"proximity_m": 3.0, "person_proximity_m": 1.0})
        assert r.status_code == 200 and r.json()["proximity_m"] == 3.0
        assert c.get("/api/v1/safety/settings", headers=READ_AUTH).json()["person_proximity_m"] == 1.0
        for body, field in (
            ({"proximity_m": -1}, "proximity_m"),
            ({"proximity_m": "far"}, "proximity_m"),
            ({"warp": 1}, "warp"),
            ({"webhooks": ["ftp://x"]}, "webhooks"),
        ):
            r = c.put("/api/v1/safety/settings", json=body)
            assert r.status_code == 422 and r.json()["field"] == field, (body, r.text)
        assert c.get("/api/v1/safety/settings").json()["proximity_m"] == 3.0
    with client(tmp_path) as c:
        assert c.get("/api/v1/safety/settings").json()["proximity_m"] == 3.0


def test_webhooks_retry_with_back_off_and_a_dead_receiver_does_not_hold_up_another():
    calls: dict[str, int] = {"flaky": 0, "dead": 0, "ok": 0}
    got: list[str] = []
    dead_when_ok_done: list[int] = []

    def handler(request: httpx.Request) -> httpx.Response:
        host = request.url.host
        calls[host] += 1
        if host == "dead" or (host == "flaky" and calls["flaky"] <= 2):
            return httpx.Response(503)
        got.append(f"{host}:{request.read().decode()}")
        if host == "ok" and len([g for g in got if g.startswith("ok:")]) == 3:
            dead_when_ok_done.append(calls["dead"])
        return httpx.Response(200)

    counts: dict[str, int] = {}

    async def main() -> None:
        s = WebhookSender(
            ["http://flaky/h", "http://dead/h", "http://ok/h"],
            WebhookSettings(retries=3, backoff_s=0.01, max_backoff_s=0.02),
            count=lambda r, n: counts.__setitem__(r, counts.get(r, 0) + n),
            transport=httpx.MockTransport(handler),
        )
        await s.start()
        for i in range(3):
            s.offer({"id": str(i)})
        t0 = time.monotonic()
        while (counts.get("ok", 0) < 6 or counts.get("failed", 0) < 3) and time.monotonic() - t0 < 10:
            await asyncio.sleep(0.01)
        await s.stop()

    asyncio.run(main())
    assert [g for g in got if g.startswith("ok:")] == ['ok:{"id":"0"}', 'ok:{"id":"1"}', 'ok:{"id":"2"}']
    assert len([g for g in got if g.startswith("flaky:")]) == 3  # delivered after two 503s
    assert calls["flaky"] == 5 and counts["ok"] == 6
    assert counts["failed"] == 3 and calls["dead"] == 12  # each event: first attempt + 3 retries
    assert dead_when_ok_done[0] < 12  # the healthy receiver had everything before the dead one gave up


@pytest.fixture(scope="module")
def safety_app(tmp_path_factory):
    a = create_app(app_settings(tmp_path_factory.mktemp("safety-fuzz")))
    with TestClient(a):  # run the lifespan (store, runtime, safety service) for the whole module
        yield a


@given(
    body=st.one_of(
        st.binary(max_size=300),
        st.recursive(
            st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=8),
            lambda c: (
                st.lists(c, max_size=4)
                | st.dictionaries(
                    st.sampled_from(
                        [
                            "region",
                            "type",
                            "coordinates",
                            "radius",
                            "robots",
                            "id",
                            "x",
                            "y",
                            "time_ns",
                            "source",
                            "exit_tolerance",
                            "proximity_m",
                        ]
                    ),
                    c,
                    max_size=5,
                )
            ),
            max_leaves=20,
        ).map(lambda o: json.dumps(o).encode()),
    ),
    route=st.sampled_from(
        [("POST", "/api/v1/ingest/robots"), ("PUT", "/api/v1/fences/f"), ("PUT", "/api/v1/safety/settings")]
    ),
)
@settings(max_examples=200, deadline=None, suppress_health_check=list(HealthCheck), database=None)
def test_any_body_sent_to_a_safety_route_gets_a_4xx_or_is_accepted(safety_app, body, route):
    c = TestClient(safety_app, headers=AUTH)
    r = c.request(route[0], route[1], content=body, headers={"content-type": "application/json"})
    assert 400 <= r.status_code < 500 or r.status_code == 200, (r.status_code, r.text)
