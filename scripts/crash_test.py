"""Crash script: start ``humantrack serve``, stream N simulated phones, ``kill -9`` the server
mid-stream, restart it, and compare acknowledged with stored sample counts.

    python scripts/crash_test.py [--phones 20] [--before 10] [--after 10]

Prints acknowledged and stored samples per phase and exits 1 if an acknowledged sample is missing.
"""

from __future__ import annotations

import argparse
import os
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

from loggers.load import run_load

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from helpers import free_port  # noqa: E402  (tests/helpers.py: the one free-port helper)

TOKEN = "crash-test-token"


def _start(db: Path, port: int) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "server.cli", "serve", "--db", str(db), "--port", str(port), "--map-port", "0",
           "--token", TOKEN, "--read-token", TOKEN + "-read"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL)
    for _ in range(600):
        try:
            if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=1).json()["ready"]:
                return proc
        except (httpx.HTTPError, ValueError):
            time.sleep(0.1)
    raise RuntimeError("server did not start")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--phones", type=int, default=20)
    ap.add_argument("--before", type=float, default=10.0, help="seconds streamed before the kill")
    ap.add_argument("--after", type=float, default=10.0, help="seconds streamed after the restart")
    a = ap.parse_args()
    db = Path(tempfile.mkdtemp()) / "data" / "h.db"
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    proc = _start(db, port)
    import threading

    result: dict = {}
    t = threading.Thread(target=lambda: result.update(run_load(url, a.phones, a.before + 8, TOKEN)))
    t.start()
    time.sleep(a.before + 5)  # the load generator needs a few seconds to start its processes
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    t0 = time.monotonic()
    t.join()
    del t0
    conn = sqlite3.connect(db)
    (stored_before,) = conn.execute("SELECT COALESCE(SUM(n_samples), 0) FROM phone_batches").fetchone()
    conn.close()
    acked = result.get("samples_acknowledged", 0)
    print(f"killed after ~{a.before:.0f} s: acknowledged {acked} samples, stored {stored_before}")
    proc = _start(db, port)
    try:
        after = run_load(url, a.phones, a.after, TOKEN, register=False)
        print(f"after restart: acknowledged {after['samples_acknowledged']}, stored {after['samples_stored']}, "
              f"failed {after['failed']}")  # fmt: skip
    finally:
        proc.kill()
    ok = stored_before >= acked and after["samples_lost_or_duplicated"] == 0
    print("OK: no acknowledged sample lost" if ok else "FAILED: acknowledged samples missing")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
