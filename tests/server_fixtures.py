"""Helpers shared by the server tests: an app on a temporary SQLite file, synthetic phone messages."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
from fastapi.testclient import TestClient

from loggers.load import LOAD_SITE, SyntheticPhone
from server.app import create_app
from server.config import Settings

WRITE = "test-write-token"
READ = "test-read-token"
AUTH = {"authorization": f"Bearer {WRITE}"}
READ_AUTH = {"authorization": f"Bearer {READ}"}


def settings(tmp_path: Path, **kw: Any) -> Settings:
    base: dict[str, Any] = dict(
        db=tmp_path / "data" / "h.db", token=WRITE, read_token=READ, reorder_window_s=0.0
    )
    base.update(kw)
    return Settings(**base)


@contextmanager
def client(tmp_path: Path, **kw: Any) -> Iterator[TestClient]:
    """A TestClient with the lifespan running (store and runtime open), write token as default header."""
    app = create_app(settings(tmp_path, **kw))
    with TestClient(app, headers=AUTH) as c:
        yield c


def phone(index: int = 0, seconds_ago: float = 30.0) -> SyntheticPhone:
    """A synthetic walking phone whose data starts ``seconds_ago`` before now."""
    t0 = time.time_ns() - int(seconds_ago * 1e9)
    return SyntheticPhone(index, t0 - t0 % 250_000_000)


def messages(p: SyntheticPhone, n: int) -> list[dict[str, Any]]:
    """n consecutive Sensor Logger messages (0.25 s each)."""
    return [m for k in range(1, n + 1) if (m := p.message(p.t0_ns + k * 250_000_000)) is not None]


def fixes(p: SyntheticPhone, seconds: float) -> list[dict[str, Any]]:
    return p.fixes(p.t0_ns + int(seconds * 1e9))


def wait_for(cond: Any, timeout: float = 10.0, period: float = 0.05) -> Any:
    """Poll ``cond()`` until truthy; return its value (AssertionError on timeout)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = cond()
        if v:
            return v
        time.sleep(period)
    raise AssertionError("condition not met in time")


SITE = LOAD_SITE


def stored_counts(c: TestClient) -> dict[str, int]:
    """Rows in the store per kind (phone_messages, phone_samples, uwb_batches, uwb_fixes, uwb_ranges)."""
    return c.app.state.store.counts()


def imu_body(n: int = 40, message_id: int = 1, **overrides: Any) -> dict[str, Any]:
    """A POST /api/v1/ingest/imu body: n accelerometer and gyroscope samples at 80 Hz from 1 s ago."""
    t0 = time.time_ns() - 10**9
    t = [t0 + i * 12_500_000 for i in range(n)]
    body = {
        "deviceId": "logger-1",
        "sessionId": "sess-imu",
        "messageId": message_id,
        "sensors": {
            "totalacceleration": {"t_ns": t, "x": [0.1] * n, "y": [0.2] * n, "z": [9.8] * n},
            "gyroscope": {"t_ns": list(t), "x": [0.0] * n, "y": [0.0] * n, "z": [0.01] * n},
        },
    }
    body.update(overrides)
    return body


def start_server(db: Path, port: int, *extra: str) -> subprocess.Popen:
    """``humantrack serve`` on ``db`` and ``port`` (tokens WRITE / READ, no map) in its own process,
    returned once /healthz says ready; ``extra``: more serve options."""
    cmd = [sys.executable, "-m", "server.cli", "serve", "--db", str(db), "--port", str(port), "--map-port", "0",
           "--token", WRITE, "--read-token", READ, *extra]  # fmt: skip
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=Path(__file__).parents[1]
    )
    end = time.monotonic() + 60
    while time.monotonic() < end:
        try:
            if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=1).json()["ready"]:
                return proc
        except (httpx.HTTPError, ValueError):
            pass
        if proc.poll() is not None:
            raise RuntimeError(proc.stderr.read().decode())
        time.sleep(0.1)
    raise RuntimeError("server did not start")
