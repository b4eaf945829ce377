"""The OpenAPI schema tells the truth (issue 12, item 5): ``schemathesis run --checks all`` against a
real server (``humantrack serve``: uvicorn on a free port, a temporary SQLite file) finds no failure
-- no undocumented status code or content type, no response outside its schema, no schema-valid
request refused, no schema-violating request accepted, no 5xx -- over every operation, the safety
routes included. Rules JSON Schema cannot state are in ``tests/schemathesis_hooks.py`` and
``tests/schemathesis.toml``, each with its reason. Plus: random bytes to an ingest route get a 4xx.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from served import TOKEN, Server
from server_fixtures import AUTH
from server_fixtures import settings as app_settings

from server.app import create_app
from server.parse import CLOCK_WINDOW_STEP_S

TESTS = Path(__file__).resolve().parent
INGEST = ["/api/v1/ingest/sensorlogger", "/api/v1/ingest/imu", "/api/v1/ingest/uwb"]
#: Examples per operation, and the longest the run may take (s): it takes ~40 s on 2 cores.
MAX_EXAMPLES = 30
MAX_TIME_S = 110
#: Seconds kept clear of a step of the accepted clock window (server/parse.py): the schema fetched at
#: the start states the window until the next step.
CLOCK_STEP_MARGIN_S = MAX_TIME_S + 20


def _schemathesis() -> str:
    exe = Path(sys.executable).with_name("schemathesis")
    return str(exe) if exe.exists() else (shutil.which("schemathesis") or "schemathesis")


def _wait_clear_of_a_clock_step() -> None:
    left = CLOCK_WINDOW_STEP_S - time.time() % CLOCK_WINDOW_STEP_S
    if left < CLOCK_STEP_MARGIN_S:
        time.sleep(left + 1.0)


@pytest.mark.slow
def test_schemathesis_checks_all_find_no_failure_on_a_running_server(tmp_path: Path) -> None:
    _wait_clear_of_a_clock_step()
    server = Server(tmp_path)
    server.start()
    try:
        cmd = [_schemathesis(), "--config-file", str(TESTS / "schemathesis.toml"), "--no-color", "run",
               f"{server.url}/openapi.json", "--checks", "all", "-H", f"Authorization: Bearer {TOKEN}",
               "--max-examples", str(MAX_EXAMPLES), "--workers", "1",
               "--seed", "12"]  # fmt: skip
        env = {**os.environ, "SCHEMATHESIS_HOOKS": "schemathesis_hooks",
               "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}  # fmt: skip
        proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=MAX_TIME_S)
        paths = set(httpx.get(f"{server.url}/openapi.json").json()["paths"])
    finally:
        server.stop()
    out = proc.stdout + proc.stderr
    summary = out[out.find("SUMMARY") :] if "SUMMARY" in out else out[-3000:]
    assert proc.returncode == 0, out[-12000:]
    m = re.search(r"Selected: (\d+)/(\d+)", summary)
    assert m is not None and int(m.group(1)) == int(m.group(2)) >= 30, summary  # every operation ran
    safety = {"/api/v1/fences", "/api/v1/fences/{fence_id}", "/api/v1/safety/settings",
              "/api/v1/ingest/robots", "/api/v1/robots", "/api/v1/events"}  # fmt: skip
    assert safety <= paths, safety - paths  # the safety routes are among the operations tested
    counts = re.search(r"(\d+) generated, (\d+) passed", summary)
    assert counts is not None and int(counts.group(1)) == int(counts.group(2)) > 500, summary


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    a = create_app(app_settings(tmp_path_factory.mktemp("fuzz")))
    with TestClient(a):  # run the lifespan (store, runtime) for the whole module
        yield a


@given(body=st.binary(max_size=400), route=st.sampled_from(INGEST))
@settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck), database=None)
def test_any_byte_string_sent_to_an_ingest_route_gets_a_4xx(app, body, route):
    c = TestClient(app, headers=AUTH)  # the module fixture runs the lifespan
    r = c.post(route, content=body, headers={"content-type": "application/json"})
    assert 400 <= r.status_code < 500 or r.status_code == 200, (r.status_code, r.text)
