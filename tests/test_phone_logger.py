"""The phone logger: batching, the on-disk spool, retry with backoff, exactly-once delivery.

A small recording FastAPI app under a real uvicorn (in a thread, on a free port) stands in for
the server here, de-duplicating on (deviceId, sessionId, messageId) as the real one does; it can be
stopped (outage), made slow (timeouts) or made to refuse. The logger runs in-process, and in one
test as a separate process killed with SIGKILL and restarted on the same spool.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
import uvicorn
from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse, PlainTextResponse
from helpers import free_port

from loggers.phone_logger import (
    SENSORLOGGER_ROUTE,
    PhoneLogger,
    Spool,
    Uploader,
    UploaderSettings,
    backoff_delay,
    batch_readings_by_period,
)

FAST = UploaderSettings(batch_period_s=0.05, timeout_s=1.0, backoff_initial_s=0.02, backoff_max_s=0.2)


class FakeIngest:
    """Records every POST; stores each (deviceId, sessionId, messageId) once, like the real server."""

    def __init__(self) -> None:
        self.received: list[tuple[str, str, int]] = []
        self.stored: dict[tuple[str, str, int], dict[str, Any]] = {}
        self.delay_first: int = 0  # this many requests sleep delay_s before answering
        self.delay_s: float = 0.0
        self.refuse_ids: set[int] = set()
        self.token: str | None = None
        self.lock = threading.Lock()
        app = FastAPI()

        @app.post(SENSORLOGGER_ROUTE)
        async def ingest(request: Request) -> Any:
            if self.token and request.headers.get("authorization") != f"Bearer {self.token}":
                return PlainTextResponse("bad token", status_code=401)
            body = json.loads(await request.body())
            key = (body["deviceId"], body["sessionId"], int(body["messageId"]))
            with self.lock:
                self.received.append(key)
                slow = len(self.received) <= self.delay_first
            if slow:
                import asyncio

                await asyncio.sleep(self.delay_s)
            if key[2] in self.refuse_ids:
                return PlainTextResponse("payload[0].values.x: not a number", status_code=422)
            with self.lock:
                self.stored.setdefault(key, body)
            return JSONResponse({"ok": True})

        self.app = app
        self.port = free_port()
        self._server: uvicorn.Server | None = None
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self) -> None:
        config = uvicorn.Config(
            self.app, host="127.0.0.1", port=self.port, log_level="warning", lifespan="off"
        )
        self._server = uvicorn.Server(config)
        self._thread = threading.Thread(target=self._server.run, daemon=True)
        self._thread.start()
        deadline = time.monotonic() + 10
        while not self._server.started:
            assert time.monotonic() < deadline, "fake server did not start"
            time.sleep(0.01)

    def stop(self) -> None:
        assert self._server is not None and self._thread is not None
        self._server.should_exit = True
        self._thread.join(10)


@pytest.fixture
def fake() -> Any:
    f = FakeIngest()
    f.start()
    yield f
    f.stop()


def test_backoff_doubles_and_is_capped() -> None:
    s = UploaderSettings(backoff_initial_s=0.1, backoff_factor=2.0, backoff_max_s=1.0, backoff_jitter=0.0)
    assert [backoff_delay(n, s) for n in range(0, 7)] == [0.0, 0.1, 0.2, 0.4, 0.8, 1.0, 1.0]


def test_spool_keeps_pending_messages_across_reopen_and_never_takes_a_key_twice(tmp_path: Path) -> None:
    path = tmp_path / "spool.sqlite"
    spool = Spool(path)
    assert spool.put("/r", "k1", b"one") and spool.put("/r", "k2", b"two")
    assert not spool.put("/r", "k1", b"other body")
    assert spool.next_counter("m") == 0 and spool.next_counter("m") == 1
    spool.ack(spool.take(1)[0])
    spool.close()
    again = Spool(path)
    items = again.take(10)
    assert [(i.key, i.body) for i in items] == [("k2", b"two")]
    assert again.pending() == 1 and again.acknowledged() == 1
    assert not again.put("/r", "k1", b"one")  # acknowledged before the reopen: not queued again
    assert again.next_counter("m") == 2


def test_logger_makes_one_message_per_batch_period(fake: FakeIngest, tmp_path: Path) -> None:
    now = [0.0]
    settings = UploaderSettings(batch_period_s=0.049)
    up = Uploader(fake.url, None, tmp_path / "s.sqlite", settings)
    log = PhoneLogger(up, "phone-a", "sess-1", clock=lambda: now[0])
    # 80 Hz for 1 s, the clock advancing with the samples: ~0.05 s batches of 4 samples each.
    for i in range(80):
        now[0] = i / 80
        log.add("totalacceleration", 1_700_000_000_000_000_000 + i * 12_500_000, 0.1, 0.2, 9.8)
    log.flush()
    assert up.pending() == 20
    assert up.drain(10)
    ids = sorted(k[2] for k in fake.stored)
    assert ids == list(range(20))
    sizes = [len(fake.stored[("phone-a", "sess-1", i)]["payload"]) for i in ids]
    assert sum(sizes) == 80 and max(sizes) == 4
    assert up.stats.acknowledged == 20 and up.stats.retried == 0


def test_batches_by_sample_time_cover_every_reading_once() -> None:
    readings = [{"name": "gyroscope", "time": i * 12_500_000, "values": {}} for i in range(100)]
    batches = batch_readings_by_period(readings, 250_000_000)
    assert [len(b) for b in batches] == [20, 20, 20, 20, 20]
    assert [r for b in batches for r in b] == readings


def test_server_outage_loses_nothing_and_each_message_is_stored_once(
    fake: FakeIngest, tmp_path: Path
) -> None:
    up = Uploader(fake.url, None, tmp_path / "s.sqlite", FAST).start()
    log = PhoneLogger(up, "phone-b", "sess-2")
    for i in range(10):
        log.send_readings([{"name": "gyroscope", "time": i, "values": {"x": 0, "y": 0, "z": 0}}])
    assert up.wait_idle(10)
    fake.stop()  # outage
    for i in range(10, 30):
        log.send_readings([{"name": "gyroscope", "time": i, "values": {"x": 0, "y": 0, "z": 0}}])
    time.sleep(0.5)
    assert up.pending() == 20
    assert up.stats.retried >= 2
    fake.start()  # back, same port
    assert up.wait_idle(15)
    up.close()
    assert sorted(k[2] for k in fake.stored) == list(range(30))
    assert len(fake.stored) == 30


def test_slow_server_gets_retries_with_the_same_message_id_and_stores_once(
    fake: FakeIngest, tmp_path: Path
) -> None:
    fake.delay_first, fake.delay_s = 2, 1.5  # longer than the 0.5 s timeout below
    settings = UploaderSettings(batch_period_s=0.05, timeout_s=0.5, backoff_initial_s=0.02, backoff_max_s=0.1)
    up = Uploader(fake.url, None, tmp_path / "s.sqlite", settings)
    log = PhoneLogger(up, "phone-c", "sess-3")
    for i in range(5):
        log.send_readings([{"name": "gyroscope", "time": i, "values": {"x": 0, "y": 0, "z": 0}}])
    assert up.drain(20)
    counts = Counter(k[2] for k in fake.received)
    assert counts[0] >= 3  # two timeouts, then success
    assert sorted(k[2] for k in fake.stored) == [0, 1, 2, 3, 4]
    assert up.stats.retried == counts[0] - 1 and up.stats.acknowledged == 5


def test_refused_message_is_set_aside_with_the_reply_and_the_rest_continue(
    fake: FakeIngest, tmp_path: Path
) -> None:
    fake.refuse_ids = {1}
    up = Uploader(fake.url, None, tmp_path / "s.sqlite", FAST)
    log = PhoneLogger(up, "phone-d", "sess-4")
    for i in range(3):
        log.send_readings([{"name": "gyroscope", "time": i, "values": {"x": 0, "y": 0, "z": 0}}])
    assert up.drain(10)
    assert sorted(k[2] for k in fake.stored) == [0, 2]
    assert up.spool.rejected() == [("sl/phone-d/sess-4/1", 422, "payload[0].values.x: not a number")]
    assert Counter(k[2] for k in fake.received)[1] == 1  # not retried


def test_wrong_token_keeps_the_data_until_the_token_is_right(fake: FakeIngest, tmp_path: Path) -> None:
    fake.token = "right"
    spool_path = tmp_path / "s.sqlite"
    up = Uploader(fake.url, "wrong", spool_path, FAST)
    PhoneLogger(up, "phone-e", "sess-5").send_readings([{"name": "gyroscope", "time": 1, "values": {}}])
    assert not up.drain(0.5)
    assert up.stats.auth_failures >= 1 and "401" in up.stats.last_error
    up.close()
    up2 = Uploader(fake.url, "right", spool_path, FAST)
    assert up2.drain(10)
    assert list(fake.stored) == [("phone-e", "sess-5", 0)]


PRODUCER = textwrap.dedent(
    """
    import sys, time
    from loggers.phone_logger import PhoneLogger, Uploader, UploaderSettings, message_key
    url, spool, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
    up = Uploader(url, None, spool, UploaderSettings(batch_period_s=0.02, timeout_s=1.0,
                  backoff_initial_s=0.02, backoff_max_s=0.2)).start()
    log = PhoneLogger(up, "phone-k", "sess-k")
    for i in range(n):
        if not up.spool.known(message_key("phone-k", "sess-k", i)):
            readings = [{"name": "totalacceleration", "time": 1_700_000_000_000_000_000 + i * 250_000_000 + j,
                         "values": {"x": 0.0, "y": 0.0, "z": 9.81}} for j in range(20)]
            log.send_readings(readings, message_id=i)
            print("queued", i, flush=True)
        time.sleep(0.01)
    ok = up.close(30)
    print("done", ok, up.pending(), flush=True)
    """
)


def test_spool_survives_sigkill_of_the_logger_and_a_server_outage(fake: FakeIngest, tmp_path: Path) -> None:
    n = 200
    spool = tmp_path / "spool.sqlite"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-c", PRODUCER, fake.url, str(spool), str(n)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=env)
    assert proc.stdout is not None
    for line in proc.stdout:  # wait until it is well under way, then stop the server
        if line.startswith("queued 60"):
            break
    fake.stop()
    for line in proc.stdout:
        if line.startswith("queued 120"):
            break
    proc.send_signal(signal.SIGKILL)
    proc.wait(10)
    assert len(fake.stored) < 120  # the kill left messages unsent, in the spool
    fake.start()
    again = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)
    assert again.returncode == 0, again.stderr
    assert "done True 0" in again.stdout
    assert sorted(k[2] for k in fake.stored) == list(range(n))
    # No message made twice: each stored body is the one the first run spooled (20 readings).
    assert all(len(b["payload"]) == 20 for b in fake.stored.values())


def test_spool_scopes_keep_what_each_server_was_sent_apart(tmp_path):
    from loggers.phone_logger import server_scope

    path = tmp_path / "spool.sqlite"
    a, b = Spool(path, scope=server_scope("http://A:8000/")), Spool(path, scope=server_scope("http://b:8001"))
    assert a.put("/r", "k1", b"x") and a.put("/r", "k2", b"y")
    a.ack(a.take(1)[0])
    a.set_meta("run/f", "s1")
    assert a.known("k1") and not b.known("k1") and b.get_meta("run/f") is None
    assert b.put("/r", "k1", b"x")  # acknowledged by A, new to B
    assert [i.body for i in b.take(10)] == [b"x"] and b.pending() == 1 and a.pending() == 1
    assert Spool(path, scope="http://a:8000").known("k1")  # the same server, spelt differently
    assert a.acknowledged() == 1 and b.acknowledged() == 0
