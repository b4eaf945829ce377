"""A real uvicorn process on a free port: stream through HTTP, SIGKILL it mid-stream, restart, and
check that every acknowledged sample is stored and that the track continues."""

from __future__ import annotations

import csv
import io
import os
import signal
import sqlite3
import threading
import time

import httpx
from helpers import free_port
from server_fixtures import SITE, WRITE, phone, start_server

HEADERS = {"authorization": f"Bearer {WRITE}"}


def test_kill_9_loses_no_acknowledged_sample_and_the_track_continues(tmp_path):
    db = tmp_path / "data" / "h.db"
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    p = phone(seconds_ago=40)
    msgs = [p.message(p.t0_ns + k * 250_000_000) for k in range(1, 121)]  # 30 s of walking
    fixes = [p.fixes(p.t0_ns + k * 250_000_000) for k in range(1, 121)]
    acked: dict[int, int] = {}
    proc = start_server(db, port)
    try:
        with httpx.Client(base_url=base, headers=HEADERS, timeout=5) as c:
            c.put("/api/v1/site", json=SITE).raise_for_status()
            c.put(
                "/api/v1/persons/alice", json={"device_id": p.device_id, "tag_id": p.tag_id}
            ).raise_for_status()

        def stream(upto: int) -> None:
            with httpx.Client(base_url=base, headers=HEADERS, timeout=5) as c:
                for i in range(upto):
                    if i + 1 in acked:
                        continue
                    try:
                        c.post("/api/v1/ingest/uwb", json={"messageId": i + 1, "fixes": fixes[i]})
                        r = c.post("/api/v1/ingest/sensorlogger", json=msgs[i])
                    except httpx.HTTPError:
                        return
                    if r.status_code == 200:
                        acked[msgs[i]["messageId"]] = r.json()["samples"] if not r.json()["duplicate"] else 0
                    time.sleep(0.02)

        t = threading.Thread(target=stream, args=(80,))
        t.start()
        while len(acked) < 40 and t.is_alive():
            time.sleep(0.01)
        time.sleep(0.5)  # let the live track reach the store
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        t.join()
        n_before = len(acked)
        assert 40 <= n_before < 80

        conn = sqlite3.connect(db)
        stored = dict(conn.execute("SELECT message_id, n_samples FROM phone_batches").fetchall())
        conn.close()
        assert all(stored.get(mid) == n for mid, n in acked.items() if n), (
            "an acknowledged message is missing"
        )

        proc = start_server(db, port)
        with httpx.Client(base_url=base, headers=HEADERS, timeout=10) as c:
            before = c.get(f"/api/v1/sessions/{p.session_id}/track.csv?source=fused").text
            t_before = max(int(r["time_ns"]) for r in csv.DictReader(io.StringIO(before)))
            stream(120)  # the rest (and the unacknowledged ones again: idempotent)
            time.sleep(1.0)
            s = c.get(f"/api/v1/sessions/{p.session_id}").json()
            assert s["n_messages"] == 120 and s["n_samples"] == 120 * 60
            after = list(
                csv.DictReader(io.StringIO(c.get(f"/api/v1/sessions/{p.session_id}/track.csv").text))
            )
            times = [int(r["time_ns"]) for r in after]
            assert times == sorted(times) and len(set(times)) == len(times)  # no pose stored twice
            assert max(times) > t_before + 5 * 10**9  # the track went on after the restart
            person = c.get("/api/v1/persons/alice").json()
            assert person["pose"]["t_ns"] >= max(times) - 10**9
    finally:
        proc.kill()
        proc.wait()
