"""Crash script: start ``humantrack serve``, stream N simulated phones, ``kill -9`` a server
process mid-stream, restart the server, and compare acknowledged with stored sample counts.

    python scripts/crash_test.py [--phones 20] [--before 10] [--after 10]
                                 [--ingest-workers 2] [--tracker-workers 2] [--kill main|ingest|tracker]

``--kill main`` (default) kills the main process (store, runtime, API; its ingest and tracker
processes exit with it); ``ingest`` one ingest process (``--ingest-workers`` > 0; it is replaced);
``tracker`` a tracker worker (it is replaced). The server is restarted either way, so that the
second phase also checks the store after a restart. Prints acknowledged and stored samples per
phase and exits 1 if an acknowledged sample is missing.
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


def _start(
    db: Path, port: int, ingest_workers: int, tracker_workers: int, wait_s: float = 60.0
) -> subprocess.Popen:
    """Start ``humantrack serve`` and wait up to ``wait_s`` for it to say ready (its trackers rebuilt)."""
    cmd = [sys.executable, "-m", "server.cli", "serve", "--db", str(db), "--port", str(port), "--map-port", "0",
           "--token", TOKEN, "--read-token", TOKEN + "-read", "--ingest-workers", str(ingest_workers),
           "--ingest-port", str(port + 1), "--tracker-workers", str(tracker_workers)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL)
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=1).json()["ready"] and (
                not ingest_workers
                or httpx.get(f"http://127.0.0.1:{port + 1}/healthz", timeout=1).status_code == 200
            ):
                return proc
        except (httpx.HTTPError, ValueError):
            pass
        time.sleep(0.1)
    proc.kill()
    raise RuntimeError(f"server not ready after {wait_s:.0f} s")


def _victim(proc: subprocess.Popen, which: str, ingest_port: int) -> int:
    """The pid to kill: the main process, an ingest process (listening on the ingest port) or the
    tracker worker (the other spawned child)."""
    if which == "main":
        return proc.pid
    import psutil

    for ch in psutil.Process(proc.pid).children():
        listens = any(c.laddr.port == ingest_port and c.status == "LISTEN" for c in ch.net_connections("tcp"))
        spawned = "spawn_main" in " ".join(ch.cmdline())
        if (which == "ingest" and listens) or (which == "tracker" and spawned and not listens):
            return ch.pid
    raise RuntimeError(f"no {which} process found")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--phones", type=int, default=20)
    ap.add_argument("--before", type=float, default=10.0, help="seconds streamed before the kill")
    ap.add_argument("--after", type=float, default=10.0, help="seconds streamed after the restart")
    ap.add_argument("--ingest-workers", type=int, default=0, help="serve --ingest-workers (default 0)")
    ap.add_argument("--tracker-workers", type=int, default=1, help="serve --tracker-workers (default 1)")
    ap.add_argument(
        "--ready-timeout", type=float, default=600.0, help="seconds the restart may take to be ready"
    )
    ap.add_argument("--kill", choices=("main", "ingest", "tracker"), default="main", help="which process")
    a = ap.parse_args()
    if a.kill == "ingest" and a.ingest_workers < 1:
        ap.error("--kill ingest needs --ingest-workers 1 or more")
    db = Path(tempfile.mkdtemp()) / "data" / "h.db"
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    ingest = f"http://127.0.0.1:{port + 1}" if a.ingest_workers else None
    proc = _start(db, port, a.ingest_workers, a.tracker_workers)
    import threading

    result: dict = {}
    t = threading.Thread(
        target=lambda: result.update(run_load(url, a.phones, a.before + 8, TOKEN, ingest=ingest))
    )
    t.start()
    time.sleep(a.before + 5)  # the load generator needs a few seconds to start its processes
    victim = _victim(proc, a.kill, port + 1)
    os.kill(victim, signal.SIGKILL)
    print(f"kill -9 {victim} ({a.kill} process)")
    if a.kill != "main":
        t.join()
        time.sleep(2.0)  # the runtime writes what it holds; the server stays up
        proc.terminate()
    proc.wait()
    t.join()
    conn = sqlite3.connect(db)
    (stored_before,) = conn.execute("SELECT COALESCE(SUM(n_samples), 0) FROM phone_batches").fetchone()
    conn.close()
    acked = result.get("samples_acknowledged", 0)
    print(f"killed after ~{a.before:.0f} s: acknowledged {acked} samples, stored {stored_before}")
    t_restart = time.monotonic()
    proc = _start(db, port, a.ingest_workers, a.tracker_workers, a.ready_timeout)
    print(
        f"restarted: ready after {time.monotonic() - t_restart:.1f} s (the trackers rebuilt from the store)"
    )
    try:
        after = run_load(url, a.phones, a.after, TOKEN, register=False, ingest=ingest)
        print(f"after restart: acknowledged {after['samples_acknowledged']}, stored {after['samples_stored']}, "
              f"failed {after['failed']}")  # fmt: skip
    finally:
        proc.kill()
    ok = stored_before >= acked and after["samples_lost_or_duplicated"] == 0
    print("OK: no acknowledged sample lost" if ok else "FAILED: acknowledged samples missing")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
