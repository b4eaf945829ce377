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
import os
import queue
import time
import zlib
from collections.abc import Callable
from typing import Any, NamedTuple, Protocol

from tracker.types import ImuChunk, Site, TrackerOutput, TrackerSnapshot, UwbFixes, UwbRanges

log = logging.getLogger("humantrack.runtime")


#: A worker process checks this often (s) whether the server process that started it is gone.
WORKER_PARENT_CHECK_S = 1.0
#: How long (s) start-up waits for the worker processes and stop() for outstanding results.
WORKER_WAIT_S = 120.0


class TrackerLike(Protocol):
    """What the runtime needs of a tracker (``tracker.person.PersonTracker``)."""

    def feed_imu(self, chunk: ImuChunk) -> None: ...
    def feed_uwb_fixes(self, fixes: UwbFixes) -> None: ...
    def feed_uwb_ranges(self, ranges: UwbRanges) -> None: ...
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
    (not published, no lag observed).
    """

    received_ns: int
    session_id: str | None
    cut_ns: int | None
    replay: bool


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
            elif op == "imu":
                trackers[pid].feed_imu(arg)
            elif op == "fixes":
                trackers[pid].feed_uwb_fixes(arg)
            elif op == "ranges":
                trackers[pid].feed_uwb_ranges(arg)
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


def _worker_main(inbox: Any, results: Any, parent_pid: int) -> None:
    """A tracker worker process: run command lists from ``inbox``, put result lists on ``results``.

    Exits on ``None`` or when the server process that started it is gone (also after ``kill -9``).
    """
    import tracker.person  # noqa: F401 - import before saying ready, not on the first person

    results.put("ready")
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
            results.put(out)


class WorkerTrackers:
    """The trackers in ``n`` worker processes; person -> worker by a CRC32 of the person id."""

    def __init__(self, n: int) -> None:
        ctx = mp.get_context("spawn")
        self.n = n
        self.results: Any = ctx.Queue()
        self.inboxes: list[Any] = [ctx.Queue() for _ in range(n)]
        self.procs = [
            ctx.Process(
                target=_worker_main, args=(q, self.results, os.getpid()), name=f"tracker-{i}", daemon=True
            )
            for i, q in enumerate(self.inboxes)
        ]
        self._backlog: list[Result] = []

    def start(self) -> None:
        """Start the processes and wait until each has imported the tracker."""
        for p in self.procs:
            p.start()
        ready = 0
        deadline = time.monotonic() + WORKER_WAIT_S
        while ready < self.n:
            item = self.results.get(timeout=max(0.1, deadline - time.monotonic()))
            if item == "ready":
                ready += 1
            else:
                self._backlog.extend(item)

    def shard(self, person_id: str) -> int:
        return zlib.crc32(person_id.encode()) % self.n

    def send(self, cmds: dict[int, list[Command]]) -> None:
        for i, batch in cmds.items():
            self.inboxes[i].put(batch)

    def poll(self, timeout: float | None = None) -> list[Result]:
        """Results that have arrived; with ``timeout``, wait that long for the first."""
        out, self._backlog = self._backlog, []
        try:
            item = self.results.get(timeout=timeout) if timeout and not out else self.results.get_nowait()
            while True:
                if item != "ready":
                    out.extend(item)
                item = self.results.get_nowait()
        except queue.Empty:
            pass
        return out

    def dead(self) -> list[int]:
        """Workers that died (their persons' trackers are gone)."""
        return [i for i, p in enumerate(self.procs) if not p.is_alive()]

    def restart(self, i: int) -> None:
        """Replace a dead worker (its trackers start from nothing)."""
        ctx = mp.get_context("spawn")
        self.inboxes[i] = ctx.Queue()
        self.procs[i] = ctx.Process(
            target=_worker_main,
            args=(self.inboxes[i], self.results, os.getpid()),
            name=f"tracker-{i}",
            daemon=True,
        )
        self.procs[i].start()

    def close(self) -> None:
        for q in self.inboxes:
            with contextlib.suppress(Exception):
                q.put(None)
        for p in self.procs:
            p.join(timeout=5.0)
            if p.is_alive():
                p.kill()
