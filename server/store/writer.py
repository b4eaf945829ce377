"""The one writer thread and its group commit.

Requests (functions of the writer's connection) queue up; the thread takes up to ``batch_max`` of
them, runs them in ONE transaction, each inside its own SAVEPOINT so that one failing request does
not spoil the others, and resolves each request's future only after COMMIT returned. If the
transaction itself fails, nobody is acknowledged.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import queue
import sqlite3
import threading
from collections.abc import Callable
from typing import Any, TypeVar

from server.errors import Unavailable

T = TypeVar("T")


class Writer:
    """The writer thread over one connection. ``start()``, ``submit(fn)``, ``stop()``."""

    def __init__(self, conn: sqlite3.Connection, batch_max: int) -> None:
        self.conn = conn
        self.batch_max = batch_max
        self._queue: queue.Queue[Any] = queue.Queue()
        self._thread: threading.Thread | None = None
        self._closed = True
        #: transactions committed and requests in them
        self.commits = 0
        self.committed_jobs = 0

    def start(self) -> None:
        self._closed = False
        self._thread = threading.Thread(target=self._loop, name="store-writer", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Finish the queued requests, then stop the thread (the connection stays open)."""
        self._closed = True
        self._queue.put(None)
        if self._thread is not None:
            self._thread.join()

    def _loop(self) -> None:
        conn = self.conn
        stop = False
        while not stop:
            job = self._queue.get()
            if job is None:
                break
            jobs = [job]
            while len(jobs) < self.batch_max:
                try:
                    nxt = self._queue.get_nowait()
                except queue.Empty:
                    break
                if nxt is None:
                    stop = True
                    break
                jobs.append(nxt)
            self._run_jobs(conn, jobs)

    def _run_jobs(self, conn: sqlite3.Connection, jobs: list[tuple[Callable[..., Any], Any]]) -> None:
        done: list[tuple[concurrent.futures.Future[Any], bool, Any]] = []
        try:
            conn.execute("BEGIN IMMEDIATE")
            for fn, fut in jobs:
                if not fut.set_running_or_notify_cancel():
                    continue
                conn.execute("SAVEPOINT job")
                try:
                    result = fn(conn)
                except Exception as e:  # noqa: BLE001 - handed to the waiting request
                    conn.execute("ROLLBACK TO job")
                    conn.execute("RELEASE job")
                    done.append((fut, False, e))
                else:
                    conn.execute("RELEASE job")
                    done.append((fut, True, result))
            conn.execute("COMMIT")
        except Exception as e:  # noqa: BLE001 - the whole transaction failed: nobody is acknowledged
            with contextlib.suppress(sqlite3.Error):
                conn.execute("ROLLBACK")
            for fut, _, _ in done:
                fut.set_exception(e)
            for _, fut in jobs:
                if not fut.done():
                    with contextlib.suppress(concurrent.futures.InvalidStateError):
                        fut.set_exception(e)
            return
        self.commits += 1
        self.committed_jobs += len(done)
        for fut, ok, value in done:
            if ok:
                fut.set_result(value)
            else:
                fut.set_exception(value)

    def submit(self, fn: Callable[[sqlite3.Connection], T]) -> concurrent.futures.Future[T]:
        """Run ``fn(conn)`` in the writer thread inside a transaction; the future resolves after COMMIT."""
        if self._closed:
            raise Unavailable("the store is closed")
        fut: concurrent.futures.Future[T] = concurrent.futures.Future()
        self._queue.put((fn, fut))
        return fut

    @property
    def queue_depth(self) -> int:
        return self._queue.qsize()
