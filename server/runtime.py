"""The runtime: one ``tracker.person.PersonTracker`` per person, fed in time order.

Ingest routes hand over data only after it is committed (:meth:`Runtime.submit_phone`,
:meth:`Runtime.submit_uwb`); the runtime thread does the rest. The trackers themselves run in
``Settings.tracker_workers`` worker processes, each person always on the same one (sharded by a
hash of the person id), so that tracking uses the other cores and does not hold the GIL that
ingest needs; with ``tracker_workers=0`` (or a custom tracker factory) they run in the runtime
thread. Either way the runtime thread sends each worker one list of commands per step (feed
chunks, drain) and gets back each drained person's output and snapshot:

1. Each source's clock (a phone, a UWB master) is mapped onto the server clock by a running
   minimum of ``receive time - newest sample time`` over the last ``clock_window`` messages (the
   minimum-delay estimate: the offset plus the smallest network delay seen).
2. Every message waits in its person's heap, keyed by its newest sample time on the server clock,
   until ``reorder_window_s`` has passed, then is fed in key order: phone and UWB data interleaved
   in time, messages that arrived out of order put back in order. Samples older than what a
   sensor stream already got (a message later than the window, a replayed duplicate) are dropped
   from the live feed and counted ``late``; they stay in the store for re-processing.
3. New poses, steps and events are written to the store in chunks every ``track_flush_s``,
   published to WebSocket subscribers, and each person's snapshot is replaced (readers such as the
   API and the live map get a consistent copy, never a tracker half-way through an update).

On start, each person's tracker is rebuilt by replaying their stored raw data (their latest
session and their tag's data since), and any poses the previous process computed but had not yet
written are written then, so the stored track continues without a gap.

The tracker is the only thing that does signal processing; this module only moves data.
"""

from __future__ import annotations

import asyncio
import contextlib
import heapq
import itertools
import logging
import math
import multiprocessing as mp
import os
import queue
import threading
import time
import zlib
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Protocol

import numpy as np

from server.config import Settings
from server.metrics import Metrics
from server.store import LIVE, PhoneBatch, Store, UwbBatch
from tracker.types import ImuChunk, Pose, Site, TrackerOutput, TrackerSnapshot, UwbFixes, UwbRanges
from tracker.units import NS_PER_S as NS

log = logging.getLogger("humantrack.runtime")

#: The phone-to-UWB clock offset is sent to a tracker again when it moved by more than this.
CLOCK_RESEND_NS = 5_000_000
#: During a rebuild, drain a replayed person's tracker after this many messages (bounds memory).
REPLAY_DRAIN_EVERY = 200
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


#: One tracker command: (person id, op, argument). op: 'new' (argument: site), 'forget', 'imu'
#: (ImuChunk), 'fixes' (UwbFixes), 'ranges' (UwbRanges), 'drain' (DrainTag).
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


class ClockOffset:
    """Source clock -> server clock, by the minimum of (receive time - data time) over a window."""

    def __init__(self, window: int) -> None:
        self._obs: deque[int] = deque(maxlen=window)
        self.offset_ns: int | None = None

    def update(self, received_ns: int, data_t_ns: int) -> int:
        d = received_ns - data_t_ns
        self._obs.append(d)
        if self.offset_ns is None or d < self.offset_ns or len(self._obs) == self._obs.maxlen:
            self.offset_ns = min(self._obs)
        return self.offset_ns

    def to_server(self, t_ns: int) -> int:
        return t_ns + (self.offset_ns or 0)


@dataclass(order=True)
class _Item:
    key_ns: int  # newest sample time, source clock
    seq: int
    kind: str = field(compare=False)  # 'phone' | 'uwb'
    data: Any = field(compare=False)
    received_ns: int = field(compare=False)


@dataclass
class PersonView:
    """What the API and the map read about one person (replaced whole, never mutated)."""

    person_id: str
    session_id: str | None
    snapshot: TrackerSnapshot | None
    last_pose: Pose | None
    last_received_ns: int | None
    lag_s: float | None


@dataclass
class _Person:
    id: str
    shard: int
    queues: dict[str, list[_Item]] = field(default_factory=dict)  # source -> heap by source time
    last_t: dict[str, int] = field(default_factory=dict)
    session_id: str | None = None
    pending: TrackerOutput = field(default_factory=TrackerOutput)
    pending_session: str | None = None
    last_received_ns: int | None = None
    last_pose: Pose | None = None
    lag_s: float | None = None
    write_after_ns: int | None = None  # during replay: only poses newer than this are written
    snapshot: TrackerSnapshot | None = None  # the latest one back from the tracker
    local: TrackerLike | None = None  # the tracker object when it runs in this process
    phone_source: str | None = None  # the clock source of the person's phone
    clock_sent_ns: float | None = None  # the last phone-to-UWB clock offset given to the tracker

    @property
    def tracker(self) -> TrackerLike | LastSeenTracker:
        """The tracker (in this process) or what was last seen of it (it lives in a worker process)."""
        return self.local if self.local is not None else LastSeenTracker(self.snapshot)


class LastSeenTracker:
    """Read-only stand-in for a tracker in a worker process: its latest snapshot and counters."""

    def __init__(self, snap: TrackerSnapshot | None) -> None:
        self._snap = snap
        self.counters: dict[str, int] = dict(snap.counters) if snap is not None else {}

    def snapshot(self) -> TrackerSnapshot | None:
        return self._snap


class Runtime:
    """Per-person trackers fed by one runtime thread. ``start()``, ``submit_*()``, ``stop()``."""

    def __init__(
        self,
        store: Store,
        settings: Settings,
        metrics: Metrics | None = None,
        tracker_factory: TrackerFactory | None = None,
    ) -> None:
        self.store = store
        self.settings = settings
        self.metrics = metrics
        self.factory = tracker_factory or default_tracker_factory
        self.backend: LocalTrackers | WorkerTrackers = (
            WorkerTrackers(settings.tracker_workers)
            if settings.tracker_workers > 0 and tracker_factory is None
            else LocalTrackers(self.factory)
        )
        self._cmds: dict[int, list[Command]] = {}
        self._outstanding = 0  # drains sent, results not yet back
        self._replaying = False
        self._last_worker_check = 0.0
        self.site: Site | None = None
        self._inbox: queue.SimpleQueue[tuple[str, str, Any, int] | None] = queue.SimpleQueue()
        self._persons: dict[str, _Person] = {}
        self._views: dict[str, PersonView] = {}
        self._clocks: dict[str, ClockOffset] = {}
        self._seq = itertools.count()
        self._thread: threading.Thread | None = None
        self._running = False
        self._subscribers: list[
            tuple[asyncio.AbstractEventLoop, asyncio.Queue[list[dict[str, Any]]], set[str]]
        ] = []
        self._sub_lock = threading.Lock()
        self._last_flush = 0.0
        self.counters: dict[str, int] = {
            "late": 0, "fed_messages": 0, "poses": 0, "replayed_messages": 0, "tracker_errors": 0,
            "worker_restarts": 0,
        }  # fmt: skip
        self.ready = threading.Event()
        self.error: BaseException | None = None
        if metrics is not None:
            metrics.add_gauges(self._gauges)

    # ------------------------------------------------------------------ lifecycle

    def start(self, rebuild: bool = True) -> None:
        """Start the worker; it first rebuilds every person's tracker from the store (``ready`` is set then)."""
        self.site = self.store.site()
        self.backend.start()
        self._running = True
        self._thread = threading.Thread(target=self._loop, args=(rebuild,), name="runtime", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Feed everything held, write pending outputs, stop the worker."""
        if not self._running:
            return
        self._running = False
        self._inbox.put(None)
        if self._thread is not None:
            self._thread.join()
        self._flush(force=True, wait=True)
        self.backend.close()

    def set_site(self, site: Site | None) -> None:
        """New site: trackers created from now on use it (existing ones keep theirs until restart)."""
        self.site = site

    def forget(self, person_id: str) -> None:
        """A person's registry entry changed: their tracker is rebuilt on their next data."""
        self._inbox.put(("forget", person_id, None, 0))

    # ------------------------------------------------------------------ input (any thread)

    def submit_phone(self, person_id: str, batch: PhoneBatch) -> None:
        """Hand over a committed phone message."""
        self._inbox.put(("phone", person_id, batch, batch.received_ns))

    def submit_uwb(self, person_id: str, batch: UwbBatch) -> None:
        """Hand over a committed UWB batch (one tag)."""
        self._inbox.put(("uwb", person_id, batch, batch.received_ns))

    # ------------------------------------------------------------------ output (any thread)

    def views(self) -> dict[str, PersonView]:
        """Every person's latest view (a shallow copy of the dict; the views are immutable)."""
        return dict(self._views)

    def view(self, person_id: str) -> PersonView | None:
        return self._views.get(person_id)

    def subscribe(self, sources: set[str], maxsize: int | None = None) -> asyncio.Queue[list[dict[str, Any]]]:
        """A queue receiving lists of omlox Location dicts for new poses of ``sources`` (call in the loop)."""
        q: asyncio.Queue[list[dict[str, Any]]] = asyncio.Queue(maxsize=maxsize or self.settings.ws_queue_max)
        with self._sub_lock:
            self._subscribers.append((asyncio.get_running_loop(), q, sources))
        return q

    def unsubscribe(self, q: asyncio.Queue[list[dict[str, Any]]]) -> None:
        with self._sub_lock:
            self._subscribers = [s for s in self._subscribers if s[1] is not q]

    @property
    def inbox_depth(self) -> int:
        return self._inbox.qsize()

    @property
    def held(self) -> int:
        return sum(len(h) for p in list(self._persons.values()) for h in list(p.queues.values()))

    # ------------------------------------------------------------------ worker

    def _loop(self, rebuild: bool) -> None:
        try:
            if rebuild:
                self._rebuild()
        except Exception as e:  # noqa: BLE001 - reported on /healthz; live tracking still starts
            log.exception("rebuilding trackers failed")
            self.error = e
        self.ready.set()
        tick = self.settings.runtime_tick_s
        stop = False
        while not stop:
            try:
                msg = self._inbox.get(timeout=tick)
            except queue.Empty:
                msg = ()
            while msg is not None:
                if msg:
                    self._accept(*msg)
                try:
                    msg = self._inbox.get_nowait()
                except queue.Empty:
                    break
            if msg is None or not self._running:
                stop = True
            try:
                self._release(time.time_ns() - (0 if stop else int(self.settings.reorder_window_s * NS)))
                self._send()
                self._handle(self.backend.poll())
                if stop:
                    self._wait_results()
                self._check_workers()
                self._flush()
            except Exception as e:  # noqa: BLE001 - one bad batch must not stop every person's tracking
                log.exception("runtime step failed")
                self.error = e

    def _cmd(self, p: _Person, op: str, arg: Any) -> None:
        self._cmds.setdefault(p.shard, []).append((p.id, op, arg))

    def _drain(self, p: _Person, received_ns: int, replay: bool = False) -> None:
        self._cmd(
            p, "drain", DrainTag(received_ns, p.session_id, p.write_after_ns, replay or self._replaying)
        )
        self._outstanding += 1

    def _send(self) -> None:
        if self._cmds:
            cmds, self._cmds = self._cmds, {}
            self.backend.send(cmds)

    def _wait_results(self) -> None:
        """Wait until every drain sent has come back (start-up replay, stop)."""
        deadline = time.monotonic() + WORKER_WAIT_S
        while self._outstanding > 0 and time.monotonic() < deadline:
            if self.backend.dead():
                break
            self._handle(self.backend.poll(timeout=0.5))

    def _check_workers(self) -> None:
        """A dead worker is replaced; its persons get new trackers on their next data (checked once a second)."""
        now = time.monotonic()
        if now - self._last_worker_check < WORKER_PARENT_CHECK_S:
            return
        self._last_worker_check = now
        dead = self.backend.dead()
        if not dead or not isinstance(self.backend, WorkerTrackers):
            return
        for i in dead:
            log.error("tracker worker %d died; restarting it (its persons' trackers start again)", i)
            self.error = RuntimeError(f"tracker worker {i} died")
            self.counters["worker_restarts"] += 1
            self.backend.restart(i)
            for pid in [pid for pid, p in self._persons.items() if p.shard == i]:
                del self._persons[pid]
        self._outstanding = 0  # results of the dead worker never come; the rest are handled as they come

    def _clock(self, source: str) -> ClockOffset:
        c = self._clocks.get(source)
        if c is None:
            c = self._clocks[source] = ClockOffset(self.settings.clock_window)
        return c

    def _person(self, person_id: str) -> _Person:
        p = self._persons.get(person_id)
        if p is None:
            p = self._persons[person_id] = _Person(person_id, self.backend.shard(person_id))
            self._cmd(p, "new", self.site)
        return p

    def _source(self, kind: str, data: Any) -> str:
        return ("phone:" + data.device_id) if kind == "phone" else ("uwb:" + data.source)

    def _accept(self, kind: str, person_id: str, data: Any, received_ns: int) -> None:
        if kind == "forget":
            p = self._persons.pop(person_id, None)
            if p is not None:
                self._cmd(p, "forget", None)
            return
        _, t1 = data.t_range()
        if t1 is None:
            return
        source = self._source(kind, data)
        self._clock(source).update(received_ns, t1)
        p = self._person(person_id)
        heapq.heappush(p.queues.setdefault(source, []), _Item(t1, next(self._seq), kind, data, received_ns))

    def _next(self, p: _Person, watermark_ns: int) -> _Item | None:
        """Pop the item with the smallest server-clock time <= watermark across the person's sources.

        Each source's heap is ordered by its own clock; they are merged with the current offsets
        (an offset may change while items wait, so keys are not frozen at arrival).
        """
        best: tuple[int, str] | None = None
        for source, h in p.queues.items():
            if h:
                k = self._clocks[source].to_server(h[0].key_ns)
                if k <= watermark_ns and (best is None or k < best[0]):
                    best = (k, source)
        return None if best is None else heapq.heappop(p.queues[best[1]])

    def _release(self, watermark_ns: int) -> None:
        """Feed every held item older than the watermark; one drain per person that got data."""
        for p in list(self._persons.values()):
            fed: _Item | None = None
            while (item := self._next(p, watermark_ns)) is not None:
                self._feed(p, item)
                fed = item
            if fed is not None:
                self._drain(p, fed.received_ns)

    def _handle(self, results: list[Result]) -> None:
        """File drained outputs (pending store writes, views, lag) and publish the live poses."""
        published: list[tuple[str, Pose]] = []
        for pid, tag, out, snap, err in results:
            if tag is not None:
                self._outstanding = max(0, self._outstanding - 1)
            if err is not None:
                self.counters["tracker_errors"] += 1
                self.error = RuntimeError(f"tracker for {pid}: {err}")
                continue
            p = self._persons.get(pid)
            if p is None or tag is None or out is None:
                continue  # forgotten while in flight
            published.extend(self._collect(p, tag, out, snap))
        if published:
            self._publish(published)

    def _fresh(self, p: _Person, stream: str, t: np.ndarray) -> np.ndarray:
        """Mask of samples newer than what ``stream`` already got; advances the stream's time."""
        last = p.last_t.get(stream)
        mask = np.ones(len(t), dtype=bool) if last is None else t > last
        late = int(len(t) - mask.sum())
        if late:
            self.counters["late"] += late
            if self.metrics is not None:
                self.metrics.dropped.labels("late").inc(late)
        if mask.any():
            p.last_t[stream] = int(t[mask][-1])
        return mask

    def _feed(self, p: _Person, item: _Item) -> None:
        self.counters["fed_messages"] += 1
        p.last_received_ns = max(p.last_received_ns or 0, item.received_ns)
        if item.kind == "phone":
            b: PhoneBatch = item.data
            p.phone_source = self._source("phone", b)
            if b.session_id != p.session_id:
                if p.session_id is not None:
                    self._drain(p, item.received_ns)  # the old session's outputs
                p.session_id = b.session_id
            for sensor, (t, xyz) in b.sensors.items():
                m = self._fresh(p, sensor, t)
                if m.all():
                    self._cmd(p, "imu", ImuChunk(sensor, t, xyz))
                elif m.any():
                    self._cmd(p, "imu", ImuChunk(sensor, t[m], xyz[m]))
        else:
            u: UwbBatch = item.data
            self._send_clock(p, self._source("uwb", u))
            if u.fixes is not None and len(u.fixes):
                f = u.fixes
                m = self._fresh(p, "uwb_fixes", f.t_ns)
                if m.any():
                    self._cmd(p, "fixes", UwbFixes(f.t_ns[m], f.x[m], f.y[m], f.z[m], f.quality[m]))
            if u.ranges is not None and len(u.ranges):
                r = u.ranges
                m = self._fresh(p, "uwb_ranges", r.t_ns)
                if m.any():
                    anchors = tuple(a for a, k in zip(r.anchor, m, strict=True) if k)
                    self._cmd(p, "ranges", UwbRanges(r.t_ns[m], anchors, r.range_m[m]))

    def _send_clock(self, p: _Person, uwb_source: str) -> None:
        """Tell the tracker the UWB master's clock minus the phone's: each is known against the
        server's receive times (server = source + offset), so master − phone = off_phone − off_uwb."""
        cp = self._clocks.get(p.phone_source) if p.phone_source else None
        cu = self._clocks.get(uwb_source)
        if cp is None or cu is None or cp.offset_ns is None or cu.offset_ns is None:
            return
        off = float(cp.offset_ns - cu.offset_ns)
        if p.clock_sent_ns is None or abs(off - p.clock_sent_ns) > CLOCK_RESEND_NS:
            self._cmd(p, "clock", off)
            p.clock_sent_ns = off

    def _collect(
        self, p: _Person, tag: DrainTag, out: TrackerOutput, snap: TrackerSnapshot | None
    ) -> list[tuple[str, Pose]]:
        now = time.time_ns()
        if tag.cut_ns is not None:
            cut = tag.cut_ns
            out = TrackerOutput(
                [x for x in out.poses if x.t_ns > cut],
                [s for s in out.steps if s.t_end_ns > cut],
                [e for e in out.events if e.t_ns > cut],
            )
        if p.pending_session != tag.session_id and (p.pending.poses or p.pending.steps or p.pending.events):
            self._flush_person(p)
        p.pending_session = tag.session_id
        p.pending.extend(out)
        if out.poses:
            lag = (now - tag.received_ns) / NS
            p.lag_s = lag
            p.last_pose = next(
                (x for x in reversed(out.poses) if x.source == "fused"), p.last_pose or out.poses[-1]
            )
            self.counters["poses"] += len(out.poses)
            if self.metrics is not None and not tag.replay:
                for _ in out.poses:
                    self.metrics.pose_lag.observe(lag)
        p.snapshot = snap
        if isinstance(self.backend, LocalTrackers):
            p.local = self.backend.trackers.get(p.id)
        self._views[p.id] = PersonView(p.id, tag.session_id, snap, p.last_pose, p.last_received_ns, p.lag_s)
        return [] if tag.replay else [(p.id, x) for x in out.poses]

    # ------------------------------------------------------------------ outputs

    def _flush_person(self, p: _Person) -> None:
        out, sid = p.pending, p.pending_session
        if not (out.poses or out.steps or out.events):
            return
        p.pending = TrackerOutput()
        pid = p.id

        def job(conn: Any) -> None:
            self.store.append_output(conn, pid, sid, LIVE, out)

        self.store.submit(job)

    def _flush(self, force: bool = False, wait: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last_flush < self.settings.track_flush_s:
            return
        self._last_flush = now
        for p in list(self._persons.values()):
            self._flush_person(p)
        if wait:
            with contextlib.suppress(Exception):
                self.store.write(lambda conn: None)

    def _publish(self, poses: list[tuple[str, Pose]]) -> None:
        with self._sub_lock:
            subs = list(self._subscribers)
        if not subs:
            return
        now_ns = time.time_ns()
        for loop, q, sources in subs:
            msgs = [location(pid, pose, now_ns) for pid, pose in poses if pose.source in sources]
            if msgs:
                with contextlib.suppress(RuntimeError):  # loop closed: subscriber gone
                    loop.call_soon_threadsafe(_offer, q, msgs)

    # ------------------------------------------------------------------ rebuild after restart

    def _rebuild(self) -> None:
        """Replay each person's recent stored data through a fresh tracker (see the module docstring)."""
        self._replaying = True
        horizon = time.time_ns() - int(self.settings.replay_max_s * NS)
        margin = int(self.settings.session_margin_s * NS)
        for person in self.store.persons():
            items: list[tuple[str, _Item]] = []
            start: int | None = None
            if person.device_id is not None:
                sessions = [s for s in self.store.sessions(person.id) if s.last_received_ns >= horizon]
                if sessions:
                    start = sessions[0].started_ns
                    for b in self.store.phone_batches(sessions[0].id):
                        _, t1 = b.t_range()
                        if t1 is not None:
                            items.append(
                                (
                                    self._source("phone", b),
                                    _Item(t1, next(self._seq), "phone", b, b.received_ns),
                                )
                            )
            if person.tag_id is not None:
                t0 = horizon if start is None else start - margin
                for u in self.store.uwb_batches(person.tag_id, t0, None):
                    items.append(
                        (
                            self._source("uwb", u),
                            _Item(u.t_range()[1], next(self._seq), "uwb", u, u.received_ns),
                        )
                    )
            if not items:
                continue
            for source, item in sorted(items, key=lambda si: si[1].received_ns):
                self._clock(source).update(item.received_ns, item.key_ns)
            p = self._person(person.id)
            p.write_after_ns = self.store.last_output_t(person.id)
            ordered = sorted(items, key=lambda si: (self._clocks[si[0]].to_server(si[1].key_ns), si[1].seq))
            for k, (_, item) in enumerate(ordered, 1):
                self._feed(p, item)
                self.counters["replayed_messages"] += 1
                if k % REPLAY_DRAIN_EVERY == 0 or k == len(ordered):
                    self._drain(p, item.received_ns, replay=True)
                    self._send()
            p.write_after_ns = None
        self._replaying = False
        self._send()
        self._wait_results()
        self._flush(force=True)

    # ------------------------------------------------------------------ metrics

    def _gauges(self) -> dict[str, tuple[str, list[str], list[tuple[list[str], float]]]]:
        now = time.time_ns()
        views = self.views()
        return {
            "humantrack_queue_depth": (
                "items waiting",
                ["queue"],
                [
                    (["store"], float(self.store.queue_depth)),
                    (["runtime_inbox"], float(self.inbox_depth)),
                    (["runtime_held"], float(self.held)),
                ],
            ),  # fmt: skip
            "humantrack_persons": ("persons with a tracker", [], [([], float(len(self._persons)))]),
            "humantrack_tracker_lag_seconds": (
                "latest sample-to-pose lag per person",
                ["person"],
                [([v.person_id], v.lag_s) for v in views.values() if v.lag_s is not None],
            ),
            "humantrack_data_age_seconds": (
                "time since the person's newest data arrived",
                ["person"],
                [
                    ([v.person_id], (now - v.last_received_ns) / NS)
                    for v in views.values()
                    if v.last_received_ns
                ],
            ),
        }


def _offer(q: asyncio.Queue[list[dict[str, Any]]], msgs: list[dict[str, Any]]) -> None:
    """Put without blocking; a full queue (slow subscriber) loses its oldest entry."""
    if q.full():
        with contextlib.suppress(asyncio.QueueEmpty):
            q.get_nowait()
    q.put_nowait(msgs)


def _iso(t_ns: int) -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(t_ns // NS)) + f".{(t_ns % NS) // 1_000_000:03d}Z"


def location(
    person_id: str, pose: Pose, sent_ns: int | None = None, provider_id: str | None = None
) -> dict[str, Any]:
    """An omlox-style Location object for a pose (DESIGN.md).

    position: GeoJSON Point [x, y] in the site's local frame (crs "local", metres); accuracy: m,
    sqrt of the larger eigenvalue of the xy covariance (omitted when unknown); true_heading:
    degrees, counter-clockwise from the site's +x axis (our GF convention, not compass degrees).
    """
    loc: dict[str, Any] = {
        "position": {"type": "Point", "coordinates": [round(pose.x, 4), round(pose.y, 4)]},
        "source": "humantrack",
        "provider_type": "uwb",
        "provider_id": provider_id or person_id,
        "timestamp_generated": _iso(pose.t_ns),
        "crs": "local",
        "properties": {
            "person_id": person_id,
            "source": pose.source,
            "activity": pose.activity,
            "trigger": pose.trigger,
            "time_ns": pose.t_ns,
        },
    }
    if sent_ns is not None:
        loc["timestamp_sent"] = _iso(sent_ns)
    cov = np.asarray(pose.cov, dtype=float)
    if cov.shape == (3, 3) and np.isfinite(cov[:2, :2]).all():
        loc["accuracy"] = round(float(math.sqrt(max(np.linalg.eigvalsh(cov[:2, :2]).max(), 0.0))), 4)
    if math.isfinite(pose.heading):
        loc["true_heading"] = round(math.degrees(pose.heading) % 360.0, 2)
    return loc
