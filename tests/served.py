"""``humantrack serve`` in its own process (real uvicorn, a real SQLite file, a free port), for tests
that need the server as a user runs it: replay, the browser phone logger. ``tests/conftest.py`` gives
each test that asks for ``server`` one of its own.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import httpx
from helpers import free_port

TOKEN, READ = "write-tok", "read-tok"


class Server:
    """``humantrack serve`` in its own process; can be SIGKILLed and restarted on the same store."""

    def __init__(self, folder: Path) -> None:
        self.db = folder / "data" / "h.db"
        self.port = free_port()
        self.proc: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self) -> None:
        cmd = [
            sys.executable,
            "-m",
            "server.cli",
            "serve",
            "--db",
            str(self.db),
            "--port",
            str(self.port),
            "--map-port",
            "0",
            "--token",
            TOKEN,
            "--read-token",
            READ,
        ]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                if httpx.get(self.url + "/healthz", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                time.sleep(0.1)
        raise AssertionError("server did not start")

    def kill(self) -> None:
        assert self.proc is not None
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.kill()

    def get(self, path: str) -> Any:
        r = httpx.get(self.url + path, headers={"Authorization": f"Bearer {READ}"}, timeout=10)
        r.raise_for_status()
        return r.json()
