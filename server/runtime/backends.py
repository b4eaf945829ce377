"""Where the trackers run: in the runtime thread or in worker processes, and the command protocol.

The runtime thread sends each backend one list of :data:`Command` per shard and step; the backend
runs them (:func:`run_commands`) and gives back one :data:`Result` per drain. ``LocalTrackers``
runs them in the calling thread; ``WorkerTrackers`` in ``n`` spawned processes, each person
always on the same one (a CRC32 of the person id).
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import multiprocessing.connection as mp_connection
import os
import queue
import signal
import time
import zlib
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any, NamedTuple, Protocol

from tracker.types import ImuChunk, Site, TrackerOutput, TrackerSnapshot, UwbFixes, UwbRanges

log = logging.getLogger("humantrack.runtime")


#: A worker process checks this often (s) whether the server process that started it is gone.
WORKER_PARENT_CHECK_S = 1.0
#: How long (s) start-up waits for the worker processes and stop() for outstanding results.
WORKER_WAIT_S = 120.0


class TrackerLike(Protocol):
    """What the runtime needs of a tracker (``tracker.person.PersonTracker``)."""

    def feed(self, item: ImuChunk | UwbFixes | UwbRanges) -> None: ...
    def drain(self) -> TrackerOutput: ...
    def snapshot(self) -> TrackerSnapshot: ...
    def set_site(self, site: Site | None) -> None: ...


TrackerFactory = Callable[[Site | None], TrackerLike]


def default_tracker_factory(site: Site | None) -> TrackerLike:
    """A ``PersonTracker`` with default settings."""
    from tracker.person import PersonTracker
    from tracker.settings import TrackerSettings

    return PersonTracker(settings=TrackerSettings(), site=site)


class DrainTag(NamedTuple):
    """What the runtime needs back with a drained output to file it.

    received_ns: server receive time of the newest message fed (for the sample-to-pose lag);
    session_id: the phone session the output belongs to; cut_ns: only outputs newer than this are
    kept (replay after a restart: the previous process already wrote the rest); replay: not live
    (not published, no lag observed); generation: the person's tracker generation (a re-track
    starts a new one; an older generation's output is the replaced tracker's).
    """

    received_ns: int
    session_id: str | None
    cut_ns: int | None
    replay: bool
    generation: int = 0


#: One tracker command: (person id, op, argument). op: 'new' (argument: site), 'site' (the new site
#: for an existing tracker), 'forget', 'imu' (ImuChunk), 'fixes' (UwbFixes), 'ranges' (UwbRanges),
#: 'clock' (offset ns), 'drain' (DrainTag).
Command = tuple[str, str, Any]
#: One result: (person id, tag, output, snapshot, error). tag is None for a failed non-drain op.
Result = tuple[str, DrainTag | None, TrackerOutput | None, TrackerSnapshot | None, str | None]


def run_commands(
    trackers: dict[str, TrackerLike], factory: TrackerFactory, cmds: list[Command]
) -> list[Result]:
    """Apply ``cmds`` in order to ``trackers`` (person id -> tracker); a result per 'drain' (or failure)."""
    results: list[Result] = []
    for pid, op, arg in cmds:
        try:
            if op == "new":
                trackers[pid] = factory(arg)
            elif op == "site":
                trackers[pid].set_site(arg)
            elif op == "forget":
                trackers.pop(pid, None)
            elif op in ("imu", "fixes", "ranges"):
                trackers[pid].feed(arg)
            elif op == "clock":
                # UWB master clock minus phone clock, from both clocks against the server's.
                trackers[pid].clock_offset_ns = float(arg)
            elif op == "drain":
                tr = trackers[pid]
                results.append((pid, arg, tr.drain(), tr.snapshot(), None))
            else:
                raise ValueError(f"unknown tracker command {op!r}")
        except Exception as e:  # noqa: BLE001 - one person's failure must not stop the others
            log.exception("tracker command %s for %s failed", op, pid)
            results.append((pid, arg if op == "drain" else None, None, None, f"{type(e).__name__}: {e}"))
    return results


class LocalTrackers:
    """The trackers in the calling thread (``tracker_workers=0``, or a custom tracker factory)."""

    def __init__(self, factory: TrackerFactory) -> None:
        self.factory = factory
        self.trackers: dict[str, TrackerLike] = {}
        self._results: list[Result] = []

    def start(self) -> None:
        """Import the tracker now (seconds of scipy import), not on the first person's data."""
        if self.factory is default_tracker_factory:
            import tracker.person  # noqa: F401

    def shard(self, person_id: str) -> int:
        return 0

    def send(self, cmds: dict[int, list[Command]]) -> None:
        for batch in cmds.values():
            self._results.extend(run_commands(self.trackers, self.factory, batch))

    def poll(self, timeout: float | None = None) -> list[Result]:
        out, self._results = self._results, []
        return out

    def dead(self) -> list[int]:
        return []

    def close(self) -> None:
        """Nothing to stop."""


def _worker_main(inbox: Any, results: Connection, parent_pid: int, nice: int = 0) -> None:
    """A tracker worker process: run command lists from ``inbox``, send result lists on ``results``.

    ``results`` is this worker's own pipe to the server (no lock shared with another process: a
    worker killed half-way through a send leaves only its own pipe truncated, which the server
    reads as the end of that worker). Exits on ``None`` or when the server process that started it
    is gone (also after ``kill -9``). ``nice`` is added to the process's niceness (``tracker_nice``).
    """
    # Ctrl-C in a terminal reaches every process of the group. The server stops its workers
    # itself (None on the inbox) once it has drained them; a worker that died of the signal would
    # lose its persons' last outputs, print a traceback and be restarted during the shutdown.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if nice and hasattr(os, "nice"):
        os.nice(nice)
    import tracker.person  # noqa: F401 - import before saying ready, not on the first person

    try:
        results.send("ready")
        trackers: dict[str, TrackerLike] = {}
        while True:
            try:
                cmds = inbox.get(timeout=WORKER_PARENT_CHECK_S)
            except queue.Empty:
                if os.getppid() != parent_pid:
                    return
                continue
            if cmds is None:
                return
            out = run_commands(trackers, default_tracker_factory, cmds)
            if out:
                results.send(out)
    except (BrokenPipeError, EOFError, OSError):
        return  # the server is gone


class WorkerTrackers:
    """The trackers in ``n`` worker processes; person -> worker by a CRC32 of the person id.

    Each worker has its own command queue and its own result pipe (read with
    ``multiprocessing.connection.wait``); both are replaced with the worker on :meth:`restart`, so
    a worker killed at any point (even while writing a result) wedges neither the others nor its
    replacement.
    """

    def __init__(self, n: int, nice: int = 0) -> None:
        self.n = n
        self.nice = nice
        self.inboxes: list[Any] = [None] * n
        self.conns: list[Connection | None] = [None] * n  # None: the pipe ended (worker dead)
        self.procs: list[Any] = [None] * n
        self._backlog: list[Result] = []

    def _spawn(self, i: int) -> None:
        ctx = mp.get_context("spawn")
        reader, writer = ctx.Pipe(duplex=False)
        self.inboxes[i] = ctx.Queue()
        self.procs[i] = ctx.Process(
            target=_worker_main,
            args=(self.inboxes[i], writer, os.getpid(), self.nice),
            name=f"tracker-{i}",
            daemon=True,
        )
        self.procs[i].start()
        writer.close()  # only the worker writes: its death is then the end of the pipe here
        self.conns[i] = reader

    def start(self) -> None:
        """Start the processes and wait until each has imported the tracker."""
        for i in range(self.n):
            self._spawn(i)
        self._wait_ready(list(range(self.n)))

    def _wait_ready(self, which: list[int]) -> None:
        waiting = set(which)
        deadline = time.monotonic() + WORKER_WAIT_S
        while waiting and time.monotonic() < deadline:
            self._read(waiting, max(0.0, deadline - time.monotonic()), waiting)
            waiting = {i for i in waiting if self.conns[i] is not None}
        if waiting:
            raise RuntimeError(f"tracker workers {sorted(waiting)} did not start in {WORKER_WAIT_S} s")

    def _read(self, which: set[int] | None, timeout: float, ready: set[int] | None = None) -> None:
        """Read what the workers in ``which`` (all: None) have sent, waiting up to ``timeout`` for the first.

        A "ready" removes the worker from ``ready``; a pipe that ended (the worker died, maybe half-way
        through a message) is closed and set to None.
        """
        live = {c: i for i, c in enumerate(self.conns) if c is not None and (which is None or i in which)}
        if not live:
            return
        for c in mp_connection.wait(list(live), timeout):
            i = live[c]  # type: ignore[index]
            try:
                while c.poll():  # type: ignore[union-attr]
                    item = c.recv()  # type: ignore[union-attr]
                    if item == "ready":
                        if ready is not None:
                            ready.discard(i)
                    else:
                        self._backlog.extend(item)
            except (EOFError, OSError):
                with contextlib.suppress(OSError):
                    c.close()  # type: ignore[union-attr]
                self.conns[i] = None

    def shard(self, person_id: str) -> int:
        return zlib.crc32(person_id.encode()) % self.n

    def send(self, cmds: dict[int, list[Command]]) -> None:
        for i, batch in cmds.items():
            self.inboxes[i].put(batch)

    def poll(self, timeout: float | None = None) -> list[Result]:
        """Results that have arrived; with ``timeout``, wait that long for the first."""
        self._read(None, timeout if timeout and not self._backlog else 0.0)
        out, self._backlog = self._backlog, []
        return out

    def dead(self) -> list[int]:
        """Workers that died or whose result pipe ended (their persons' trackers are gone)."""
        return [i for i, p in enumerate(self.procs) if not p.is_alive() or self.conns[i] is None]

    def restart(self, i: int) -> None:
        """Replace a dead worker, its command queue and its result pipe (its trackers start from nothing)."""
        p = self.procs[i]
        if p.is_alive():
            p.kill()
        p.join(timeout=5.0)
        c = self.conns[i]
        if c is not None:
            with contextlib.suppress(OSError):
                c.close()
        old = self.inboxes[i]
        old.cancel_join_thread()  # its feeder may be stuck on a pipe nobody reads any more
        old.close()
        self._spawn(i)  # its "ready" is read (and ignored) by poll(); commands wait in its queue meanwhile

    def close(self) -> None:
        for q in self.inboxes:
            with contextlib.suppress(Exception):
                q.put(None)
        for p in self.procs:
            p.join(timeout=5.0)
            if p.is_alive():
                p.kill()
        for c in self.conns:
            if c is not None:
                with contextlib.suppress(OSError):
                    c.close()
