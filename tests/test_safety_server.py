"""A real uvicorn process with ``--webhook``: a walk past a fence and a robot reaches a real HTTP
receiver on localhost, and the events and fences are still there after a restart."""

from __future__ import annotations

import json
import subprocess
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import httpx
from helpers import free_port
from server_fixtures import SITE, WRITE, phone, start_server, wait_for

HEADERS = {"authorization": f"Bearer {WRITE}"}
AROUND_WALK = {
    "name": "aisle",
    "kind": "danger",
    "region": {"type": "Polygon", "coordinates": [[[2, 0], [18, 0], [18, 16], [2, 16]]]},
}


def stop(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        proc.wait(30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


class Receiver(BaseHTTPRequestHandler):
    got: list[dict] = []
    fail_first = 1  # answer 500 to the first request: the server must retry

    def do_POST(self) -> None:  # noqa: N802 - http.server's name
        body = self.rfile.read(int(self.headers["content-length"]))
        if Receiver.fail_first > 0:
            Receiver.fail_first -= 1
            self.send_response(500)
        else:
            Receiver.got.append(json.loads(body))
            self.send_response(204)
        self.end_headers()

    def log_message(self, *args: object) -> None:
        pass


def test_webhook_gets_the_events_and_they_survive_a_restart(tmp_path):
    hook = ThreadingHTTPServer(("127.0.0.1", free_port()), Receiver)
    threading.Thread(target=hook.serve_forever, daemon=True).start()
    db = tmp_path / "data" / "h.db"
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    p = phone(seconds_ago=14)
    proc = start_server(db, port, "--webhook", f"http://127.0.0.1:{hook.server_port}/hook")
    try:
        with httpx.Client(base_url=base, headers=HEADERS, timeout=10) as c:
            c.put("/api/v1/site", json=SITE).raise_for_status()
            c.put(
                "/api/v1/persons/alice", json={"device_id": p.device_id, "tag_id": p.tag_id}
            ).raise_for_status()
            c.put("/api/v1/fences/aisle", json=AROUND_WALK).raise_for_status()
            robot = {"id": "agv1", "time_ns": time.time_ns(), "x": 10.0, "y": 8.0, "radius_m": 2.0}
            c.post(
                "/api/v1/ingest/robots", json={"source": "fleet", "messageId": 1, "robots": [robot]}
            ).raise_for_status()
            for k in range(1, 25):
                up = p.t0_ns + k * 250_000_000
                c.post("/api/v1/ingest/sensorlogger", json=p.message(up)).raise_for_status()
                c.post("/api/v1/ingest/uwb", json={"fixes": p.fixes(up)}).raise_for_status()
            types = wait_for(
                lambda: (
                    {e.get("event_type") or e.get("collision_type") for e in Receiver.got}
                    >= {"region_entry", "collision_start"}
                ),
                timeout=20,
            )
            assert types
            stored = wait_for(lambda: c.get("/api/v1/events").json()["events"], timeout=10)
            assert {e["id"] for e in stored} >= {
                e["id"] for e in Receiver.got if e.get("collision_type") != "colliding"
            }
            assert 'humantrack_webhook_deliveries_total{result="retried"} 1.0' in c.get("/metrics").text
    finally:
        stop(proc)
    proc = start_server(db, port)
    try:
        with httpx.Client(base_url=base, headers=HEADERS, timeout=10) as c:
            again = c.get("/api/v1/events").json()["events"]
            assert {e["id"] for e in again} >= {e["id"] for e in stored}  # more may come while stopping
            assert [f["id"] for f in c.get("/api/v1/fences").json()] == ["aisle"]
    finally:
        stop(proc)
        hook.shutdown()
