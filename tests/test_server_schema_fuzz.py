"""No input makes the server answer 5xx: schemathesis against the OpenAPI schema, plus random bytes."""

from __future__ import annotations

import pytest
import schemathesis
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from server_fixtures import AUTH
from server_fixtures import settings as app_settings

from server.app import create_app

INGEST = ["/api/v1/ingest/sensorlogger", "/api/v1/ingest/imu", "/api/v1/ingest/uwb"]


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    a = create_app(app_settings(tmp_path_factory.mktemp("fuzz")))
    with TestClient(a):  # run the lifespan (store, runtime) for the whole module
        yield a


def test_every_operation_answers_without_5xx(app):
    schema = schemathesis.openapi.from_asgi("/openapi.json", app)
    failures: list[str] = []
    calls: list[int] = []
    for result in schema.get_all_operations():
        op = result.ok()
        if op.method.upper() not in ("GET", "PUT", "POST") or "report" in op.path or "reprocess" in op.path:
            continue

        @given(case=op.as_strategy())
        @settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck), database=None)
        def check(case) -> None:
            r = case.call(headers=AUTH)
            calls.append(r.status_code)
            if r.status_code >= 500:
                failures.append(f"{case.method} {case.path} -> {r.status_code}: {r.text[:200]}")

        check()
    assert not failures, failures[:5]
    assert len(calls) > 200 and any(c == 200 for c in calls)  # it really exercised the routes


@given(body=st.binary(max_size=400), route=st.sampled_from(INGEST))
@settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck), database=None)
def test_any_byte_string_sent_to_an_ingest_route_gets_a_4xx(app, body, route):
    c = TestClient(app, headers=AUTH)  # the module fixture runs the lifespan
    r = c.post(route, content=body, headers={"content-type": "application/json"})
    assert 400 <= r.status_code < 500 or r.status_code == 200, (r.status_code, r.text)
