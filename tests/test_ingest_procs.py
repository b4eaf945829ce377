"""Ingest in several processes (``serve --ingest-workers``) and back-pressure (503 + Retry-After)."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import httpx
import psutil
from helpers import free_port
from server_fixtures import READ, SITE, WRITE, client, messages, phone, stored_counts, wait_for

HEADERS = {"authorization": f"Bearer {WRITE}"}


def test_a_full_runtime_inbox_answers_503_with_retry_after_and_stores_nothing(tmp_path):
    with client(tmp_path, runtime_inbox_max=-1, retry_after_s=3) as c:
        r = c.post("/api/v1/ingest/sensorlogger", json=messages(phone(), 1)[0])
        assert r.status_code == 503 and r.headers["retry-after"] == "3"
        assert "retry later" in r.json()["detail"]
        r = c.post(
            "/api/v1/ingest/uwb", json={"fixes": [{"tag": "t", "time_ns": time.time_ns(), "x": 1, "y": 1}]}
        )
        assert r.status_code == 503 and r.headers["retry-after"] == "3"
        assert stored_counts(c)["phone_messages"] == 0 and stored_counts(c)["uwb_batches"] == 0


def test_a_full_store_writer_queue_answers_503(tmp_path):
    with client(tmp_path, ingest_queue_max=-1) as c:
        r = c.post("/api/v1/ingest/sensorlogger", json=messages(phone(), 1)[0])
        assert r.status_code == 503 and r.headers["retry-after"] == "1"


def start(db: Path, port: int, ingest_port: int) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "server.cli", "serve", "--db", str(db), "--port", str(port), "--map-port", "0",
           "--token", WRITE, "--read-token", READ, "--ingest-workers", "2", "--ingest-port", str(ingest_port)]  # fmt: skip
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=Path(__file__).parents[1]
    )
    wait_for(lambda: _up(port) and _up(ingest_port), timeout=90, period=0.2)
    # each ingest process binds the port itself: the first one up answers before the second listens
    wait_for(lambda: len(ingest_pids(proc, ingest_port)) == 2, timeout=90, period=0.2)
    return proc


def _up(port: int) -> bool:
    try:
        return httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=1).status_code == 200
    except httpx.HTTPError:
        return False


def ingest_pids(proc: subprocess.Popen, ingest_port: int) -> list[int]:
    """The server's children listening on the ingest port."""
    out = []
    for ch in psutil.Process(proc.pid).children():
        try:
            if any(c.laddr.port == ingest_port and c.status == "LISTEN" for c in ch.net_connections("tcp")):
                out.append(ch.pid)
        except psutil.NoSuchProcess:
            pass
    return out


def test_ingest_processes_store_and_track_and_a_kill_9_of_any_server_process_loses_nothing_acknowledged(
    tmp_path,
):
    db = tmp_path / "data" / "h.db"
    port, iport = free_port(), free_port()
    api, ing = f"http://127.0.0.1:{port}", f"http://127.0.0.1:{iport}"
    p = phone(seconds_ago=40)
    msgs = messages(p, 120)
    acked: dict[int, int] = {}

    def send(upto: int, kill_at: int | None = None, victim=None) -> None:
        """Post messages until each is acknowledged (retrying as the phone does); kill at ``kill_at``."""
        with httpx.Client(base_url=ing, headers=HEADERS, timeout=5) as c:
            for i in range(upto):
                if i == kill_at:
                    victim()
                while msgs[i]["messageId"] not in acked:
                    try:
                        r = c.post("/api/v1/ingest/sensorlogger", json=msgs[i])
                    except httpx.HTTPError:
                        time.sleep(0.2)
                        continue
                    if r.status_code == 200:
                        acked[msgs[i]["messageId"]] = 0 if r.json()["duplicate"] else r.json()["samples"]
                    else:
                        assert r.status_code == 503, r.text
                        time.sleep(0.2)

    proc = start(db, port, iport)
    try:
        with httpx.Client(base_url=api, headers=HEADERS, timeout=10) as c:
            c.put("/api/v1/site", json=SITE).raise_for_status()
            c.put(
                "/api/v1/persons/alice", json={"device_id": p.device_id, "tag_id": p.tag_id}
            ).raise_for_status()
            r = httpx.get(ing + "/api/v1/persons", headers=HEADERS)
            assert r.status_code == 404 and str(port) in r.json()["detail"]  # only ingest on this port
            r = httpx.post(
                ing + "/api/v1/ingest/sensorlogger", json=msgs[0], headers={"authorization": "Bearer x"}
            )
            assert r.status_code == 401
            pids = ingest_pids(proc, iport)
            assert len(pids) == 2  # start() waited for both

            send(60, kill_at=30, victim=lambda: os.kill(pids[0], signal.SIGKILL))
            wait_for(lambda: len(ingest_pids(proc, iport)) == 2, timeout=60, period=0.2)  # replaced
            s = wait_for(
                lambda: (x := c.get(f"/api/v1/sessions/{p.session_id}").json())["n_messages"] == 60 and x
            )
            assert s["n_samples"] == sum(acked.values())
            # Tracked: a phone with no UWB has a track of its own (frame "relative", no site pose).
            alice = wait_for(
                lambda: (a := c.get("/api/v1/persons/alice").json()).get("steps") and a, timeout=20
            )
            assert alice["frame"] == "relative" and alice["pose"] is None
        old = ingest_pids(proc, iport)
        os.kill(proc.pid, signal.SIGKILL)  # the main process: the ingest processes must go with it
        proc.wait()
        wait_for(lambda: not any(psutil.pid_exists(x) for x in old), timeout=20)
        conn = sqlite3.connect(db)
        stored = dict(conn.execute("SELECT message_id, n_samples FROM phone_batches").fetchall())
        conn.close()
        assert all(stored.get(mid) == n for mid, n in acked.items() if n)
        proc = start(db, port, iport)
        send(120)
        with httpx.Client(base_url=api, headers=HEADERS, timeout=10) as c:
            s = c.get(f"/api/v1/sessions/{p.session_id}").json()
            assert s["n_messages"] == 120 and s["n_samples"] == sum(acked.values()) == 120 * 60
    finally:
        proc.kill()
        proc.wait()
