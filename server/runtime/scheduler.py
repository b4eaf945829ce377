"""The scheduler: the runtime thread that holds, orders and feeds each person's data, and files outputs.

See :mod:`server.runtime` for the steps (clock mapping, reorder window, flush and publish, rebuild
after a restart). It only moves data; the trackers do the signal processing.
"""

from __future__ import annotations

import asyncio
import contextlib
import heapq
import itertools
import logging
import math
import queue
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from server.batches import PhoneBatch, UwbBatch
from server.config import Settings
from server.prometheus import Metrics
from server.runtime.backends import (
    WORKER_PARENT_CHECK_S,
    WORKER_WAIT_S,
    Command,
    DrainTag,
    LocalTrackers,
    Result,
    TrackerFactory,
    TrackerLike,
    WorkerTrackers,
    default_tracker_factory,
)
from server.runtime.clocks import CLOCK_RESEND_NS, ClockOffset
from server.runtime.gauges import runtime_gauges
from server.runtime.omlox import location
from server.runtime.views import LastSeenTracker, PersonView
from server.store import Store
from tracker.feeding import window_index
from tracker.types import (
    RELATIVE,
    ImuChunk,
    Pose,
    Site,
    TrackerEvent,
    TrackerOutput,
    TrackerSnapshot,
    UwbFixes,
    UwbRanges,
)
from tracker.units import NS_PER_S as NS

log = logging.getLogger("humantrack.runtime")


#: During a rebuild, drain a replayed person's tracker after this many messages (bounds memory).
REPLAY_DRAIN_EVERY = 200
#: ns: a rebuild from part of a session reads the messages (and UWB batches) whose first sample is
#: at most this much before the part's start, by the store's index on it (a message holds a second
#: or so; a longer one is left out), instead of reading every older one to test its end.
REBUILD_SPAN_MAX_NS = 600 * NS


@dataclass(order=True)
class _Item:
    key_ns: int  # newest sample time, source clock
    seq: int
    kind: str = field(compare=False)  # 'phone' | 'uwb'
    data: Any = field(compare=False)
    received_ns: int = field(compare=False)


@dataclass
class _RetrackJob:
    """A re-track under way (:meth:`Runtime._retrack`): the stored items still to feed the fresh
    tracker, fed a piece (``retrack_piece_s`` of data) at a time, the next one once the last one's
    drain is back; the person's live data waits meanwhile."""

    items: list[_Item]
    kind: str  # the late source's kind
    t_late: int  # the late data's oldest time (phone clock, ns)
    start: int | None  # phone time the fresh tracker starts at (None: the whole session)
    session_id: str
    shift: int  # the gross clock prior (ns): UWB items' keys less it are phone times
    pos: int = 0  # items[:pos] are fed
    outstanding: int = 0  # its drains sent, not back yet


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
    fed_max: dict[str, int] = field(default_factory=dict)  # kind -> newest data time fed (phone clock)
    late: tuple[str, int] | None = None  # a late source: its kind and its oldest late time
    retrack_due: bool = False  # the late source has caught up: re-track the session
    late_fed_wall: float = 0.0  # monotonic time the late source was last fed
    last_drain: float = 0.0  # monotonic time of the last drain
    drain_due_ns: int | None = None  # receive time of UWB data fed but not drained yet
    generation: int = 0  # the tracker's: a re-track starts a new one
    stale_before_ns: int | None = None  # an older generation's outputs are kept before this (None: none)
    retrack: _RetrackJob | None = None  # a re-track under way: live data waits until it is done

    @property
    def tracker(self) -> TrackerLike | LastSeenTracker:
        """The tracker (in this process) or what was last seen of it (it lives in a worker process)."""
        return self.local if self.local is not None else LastSeenTracker(self.snapshot)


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
            WorkerTrackers(settings.tracker_workers, settings.tracker_nice)
            if settings.tracker_workers > 0 and tracker_factory is None
            else LocalTrackers(self.factory)
        )
        self._cmds: dict[int, list[Command]] = {}
        self._outstanding = 0  # drains sent, results not yet back
        self._replaying = False
        self._retracking = False
        self._last_worker_check = 0.0
        self.site: Site | None = None
        self._inbox: queue.SimpleQueue[tuple[str, str, Any, int] | None] = queue.SimpleQueue()
        self._persons: dict[str, _Person] = {}
        # Who _release looks at each tick (not every person): held data, a late source, a drain due.
        self._watched: set[str] = set()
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
        self._last_retrack = -math.inf
        self.counters: dict[str, int] = {
            "late": 0, "fed_messages": 0, "poses": 0, "replayed_messages": 0, "tracker_errors": 0,
            "worker_restarts": 0, "retracks": 0, "retracked_messages": 0,
        }  # fmt: skip
        self.ready = threading.Event()
        self.error: BaseException | None = None
        if metrics is not None:
            metrics.add_gauges(lambda: runtime_gauges(self))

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
        """New site: new trackers use it, and every existing tracker gets it before its next data
        (a ``site`` command; the tracker keeps what it learned: β, magnetometer calibration, state)."""
        self.site = site
        self._inbox.put(("site", "", site, 0))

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
            if self._running and self._outstanding > self._backlog_max():
                # The tracker workers are far behind: take nothing new (the inbox fills and ingest
                # answers 503 + Retry-After) so that their queues do not grow without bound.
                time.sleep(tick)
                msg: tuple[str, str, Any, int] | tuple[()] | None = ()
            else:
                msg = self._take(tick)
            if msg is None or not self._running:
                stop = True
            try:
                self._release(
                    time.time_ns() - (0 if stop else int(self.settings.reorder_window_s * NS)), force=stop
                )
                self._send()
                self._handle(self.backend.poll())
                if stop:
                    self._wait_results()
                self._check_workers()
                self._flush()
            except Exception as e:  # noqa: BLE001 - one bad batch must not stop every person's tracking
                log.exception("runtime step failed")
                self.error = e

    def _take(self, timeout: float) -> tuple[str, str, Any, int] | tuple[()] | None:
        """Accept every message waiting (the first waited for up to ``timeout``); None once the
        stop sentinel came, else ()."""
        try:
            msg = self._inbox.get(timeout=timeout)
        except queue.Empty:
            return ()
        while msg is not None:
            if msg:
                self._accept(*msg)
            try:
                msg = self._inbox.get_nowait()
            except queue.Empty:
                return ()
        return None

    def _cmd(self, p: _Person, op: str, arg: Any) -> None:
        self._cmds.setdefault(p.shard, []).append((p.id, op, arg))

    def _drain(self, p: _Person, received_ns: int, replay: bool = False) -> None:
        p.last_drain, p.drain_due_ns = time.monotonic(), None
        self._cmd(
            p,
            "drain",
            DrainTag(received_ns, p.session_id, p.write_after_ns, replay or self._replaying, p.generation),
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
                self._watched.discard(pid)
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
        if kind == "site":
            for p in self._persons.values():
                self._cmd(p, "site", data)
            return
        if kind == "forget":
            p = self._persons.pop(person_id, None)
            if p is not None:
                self._cmd(p, "forget", None)
            self._watched.discard(person_id)
            return
        _, t1 = data.t_range()
        if t1 is None:
            return
        source = self._source(kind, data)
        self._clock(source).update(received_ns, t1)
        p = self._person(person_id)
        heapq.heappush(p.queues.setdefault(source, []), _Item(t1, next(self._seq), kind, data, received_ns))
        self._watched.add(person_id)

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

    def _release(self, watermark_ns: int, force: bool = False) -> None:
        """Feed every held item older than the watermark, and drain the persons that got data: at
        once after phone data, at most every ``runtime_uwb_drain_s`` after UWB data alone (a
        person's fixes come ten times a second, and until the phone's next message the tracker
        can take few of them; ``force``: drain every one now). Only persons with held data, a
        late source, a re-track under way or a drain due are looked at."""
        now = time.monotonic()
        period = self.settings.runtime_uwb_drain_s
        busy = self._behind()
        if busy:  # bigger batches cost the tracker less per sample: the workers catch up
            period = max(period, self.settings.runtime_busy_drain_s)
        for pid in list(self._watched):
            p = self._persons.get(pid)
            if p is None:
                self._watched.discard(pid)
                continue
            if p.retrack is not None:
                self._retrack_step(p, force)
                if p.retrack is not None:
                    continue  # its live data waits for the re-track's last piece
            fed: _Item | None = None
            phone = False
            while (item := self._next(p, watermark_ns)) is not None:
                self._feed(p, item)
                fed = item
                phone = phone or item.kind == "phone"
            if fed is not None:
                p.drain_due_ns = fed.received_ns
            if p.drain_due_ns is not None and ((phone and not busy) or force or now - p.last_drain >= period):
                self._drain(p, p.drain_due_ns)
            if p.late is not None and now - p.late_fed_wall > self.settings.late_source_s:
                p.retrack_due = True  # the late source's spool is over (it may end before the other)
            if p.retrack_due and self._may_retrack(now):
                self._retrack(p)
            idle = p.drain_due_ns is None and p.late is None and not p.retrack_due and p.retrack is None
            if idle and not any(p.queues.values()):
                self._watched.discard(pid)

    def _backlog_max(self) -> int:
        """Drains outstanding past which the runtime takes no new messages (``tracker_backlog``
        per person, at least ``tracker_backlog_min``)."""
        return max(self.settings.tracker_backlog_min, int(self.settings.tracker_backlog * len(self._persons)))

    def _behind(self) -> bool:
        """Whether the tracker workers are behind: more drains outstanding than persons."""
        return self._outstanding > max(len(self._persons), 1)

    def _may_retrack(self, now: float) -> bool:
        """Whether a due re-track may run now: not while the runtime is overloaded
        (``retrack_busy_inbox``), and at most ``retracks_per_s``; a re-track that waits stays due."""
        if self.inbox_depth > self.settings.retrack_busy_inbox:
            return False
        if now - self._last_retrack < 1.0 / self.settings.retracks_per_s:
            return False
        self._last_retrack = now
        return True

    def _handle(self, results: list[Result]) -> None:
        """File drained outputs (pending store writes, views, lag) and publish the live poses."""
        published: list[tuple[str, Pose]] = []
        for pid, tag, out, snap, err in results:
            p = self._persons.get(pid)
            if tag is not None:
                self._outstanding = max(0, self._outstanding - 1)
                if p is not None and p.retrack is not None and tag.replay and tag.generation == p.generation:
                    p.retrack.outstanding -= 1  # one of its pieces is back (or failed)
            if err is not None:
                self.counters["tracker_errors"] += 1
                self.error = RuntimeError(f"tracker for {pid}: {err}")
                continue
            if p is None or tag is None or out is None:
                continue  # forgotten while in flight
            published.extend(self._collect(p, tag, out, snap))
        if published:
            self._publish(published)

    def _fresh(self, p: _Person, stream: str, t: np.ndarray) -> int:
        """Index of the first sample newer than what ``stream`` already got (``t`` is time-ordered,
        as every batch is: 0 when all are new, ``len(t)`` when none is); advances the stream's time."""
        last = p.last_t.get(stream)
        k = 0 if last is None or not len(t) or t[0] > last else int(np.searchsorted(t, last, side="right"))
        if k:
            self.counters["late"] += k
            if self.metrics is not None:
                self.metrics.dropped.labels("late").inc(k)
        if k < len(t):
            p.last_t[stream] = int(t[-1])
        return k

    def _feed(self, p: _Person, item: _Item) -> None:
        self.counters["fed_messages"] += 1
        self._note_lateness(p, item)
        p.last_received_ns = max(p.last_received_ns or 0, item.received_ns)
        if item.kind == "phone":
            b: PhoneBatch = item.data
            p.phone_source = self._source("phone", b)
            if b.session_id != p.session_id:
                if p.session_id is not None:
                    self._drain(p, item.received_ns)  # the old session's outputs
                p.session_id = b.session_id
            for sensor, (t, xyz) in b.sensors.items():
                k = self._fresh(p, sensor, t)
                if k == 0 and len(t):
                    self._cmd(p, "imu", ImuChunk(sensor, t, xyz))
                elif k < len(t):
                    self._cmd(p, "imu", ImuChunk(sensor, t[k:], xyz[k:]))
        else:
            u: UwbBatch = item.data
            self._send_clock(p, self._source("uwb", u))
            if u.fixes is not None and len(u.fixes):
                f = u.fixes
                k = self._fresh(p, "uwb_fixes", f.t_ns)
                if k == 0:
                    self._cmd(p, "fixes", f)
                elif k < len(f.t_ns):
                    self._cmd(p, "fixes", UwbFixes(f.t_ns[k:], f.x[k:], f.y[k:], f.z[k:], f.quality[k:]))
            if u.ranges is not None and len(u.ranges):
                r = u.ranges
                k = self._fresh(p, "uwb_ranges", r.t_ns)
                if k == 0:
                    self._cmd(p, "ranges", r)
                elif k < len(r.t_ns):
                    self._cmd(p, "ranges", UwbRanges(r.t_ns[k:], r.anchor[k:], r.range_m[k:]))

    def _note_lateness(self, p: _Person, item: _Item) -> None:
        """A source is late when its data arrives ``late_source_s`` behind the person's other
        source (a phone's spool after a Wi-Fi outage, or a UWB master's). The tracker has then
        gone on without it (PDR-only, or UWB-only); once the late source has caught up, the
        session is re-tracked (:meth:`_retrack`); also when it has sent nothing for
        ``late_source_s`` (its spool ended before the other source's data)."""
        if self._replaying or self._retracking:
            return
        t0, t1 = item.data.t_range()
        if t0 is None or t1 is None:
            return
        if item.kind == "uwb":  # into the phone clock (the gross prior, if any)
            shift = int(p.clock_sent_ns or 0)
            t0, t1 = t0 - shift, t1 - shift
        other = p.fed_max.get("uwb" if item.kind == "phone" else "phone")
        late_ns = int(self.settings.late_source_s * NS)
        if other is not None and p.late is None and t0 < other - late_ns:
            p.late = (item.kind, t0)
        p.fed_max[item.kind] = max(p.fed_max.get(item.kind, t1), t1)
        if p.late is not None and p.late[0] == item.kind:
            p.late_fed_wall = time.monotonic()
        if p.late is not None and p.late[0] == item.kind and (other is None or t1 >= other - late_ns):
            p.retrack_due = True

    def _retrack(self, p: _Person) -> None:
        """Late data is in: a fresh tracker is fed the session's stored data in data-time order (as
        ``humantrack track`` would) and goes on live. It starts ``retrack_window_s`` before the late
        data's oldest time, and the stored live track is replaced from that time on; a session that
        began within the window (or a window of 0) is re-tracked whole, and its track becomes the
        offline one. The session's events say so (``retrack``: the late kind, and the seconds of
        warm-up when the session was not re-tracked whole)."""
        assert p.late is not None
        kind, t_late = p.late
        p.late, p.retrack_due = None, False
        sid = p.session_id
        person = next((x for x in self.store.persons() if x.id == p.id), None)
        if sid is None or person is None:
            return
        # The old tracker's outputs still in flight come back as an older generation's: kept
        # before the late time (the part the re-track does not replace), or not at all. Not
        # waited for: the workers' queues hold other persons' work (and earlier re-tracks').
        self._send()
        self._flush_person(p)  # what came back is stored before the part it replaces is cut
        window = int(self.settings.retrack_window_s * NS)
        start: int | None = None  # phone time the fresh tracker starts at (None: the whole session)
        shift = int(p.clock_sent_ns or 0)
        items: list[_Item] = []
        # One snapshot: ingest goes on meanwhile, and fixes stored after the phone messages were
        # read would be fed ahead of phone data that then comes to the tracker in its past.
        with self.store.snapshot():
            info = self.store.session(sid)
            if window and info.started_ns is not None and t_late - window > info.started_ns:
                start = t_late - window
                batches = self.store.phone_batches(sid, start, REBUILD_SPAN_MAX_NS)
            else:
                batches = self.store.phone_batches(sid)
            items += self._stored("phone", batches)
            if person.tag_id is not None:
                # the stretch's start in the master's clock (through the prior), less a margin
                first = (info.started_ns or 0) if start is None else start
                t0 = first + shift - int(self.settings.session_margin_s * NS)
                span = None if start is None else REBUILD_SPAN_MAX_NS
                items += self._stored("uwb", self.store.uwb_batches(person.tag_id, t0, None, span))
        p.generation += 1
        if start is None:
            self.store.clear_live(sid)
            p.stale_before_ns = None
        else:
            self.store.cut_live(sid, t_late)
            p.stale_before_ns = t_late
        p.queues.clear()  # held messages were stored before the snapshot: they are fed below
        items.sort(key=lambda it: (it.key_ns - (shift if it.kind == "uwb" else 0), it.seq))
        self._cmd(p, "forget", None)
        self._cmd(p, "new", self.site)
        if shift:  # the gross clock prior from before the late data (the late data skews it)
            self._cmd(p, "clock", float(shift))
        p.last_t, p.session_id = {}, None
        p.retrack = _RetrackJob(items, kind, t_late, start, sid, shift)
        self._retrack_step(p)

    def _retrack_step(self, p: _Person, force: bool = False) -> None:
        """Feed a re-track's next piece, once its last one is back (``force``: all that is left, at
        once: the runtime stops). Each piece is ``retrack_piece_s`` of data in data-time order, drained
        at its end, as offline (tracker.feeding.feed_windows): the stored track becomes the offline
        one, whatever order the data had come in, and the workers run the other persons' drains
        between pieces. After the last piece the person's live data is fed again."""
        job = p.retrack
        assert job is not None
        if job.outstanding > 0 and not force:
            return
        piece_ns = max(1, int(self.settings.retrack_piece_s * NS))
        self._retracking = True
        p.write_after_ns = None if job.start is None else job.t_late - 1  # the fresh tracker's output
        try:
            items, key = job.items, None
            while job.pos < len(items):
                item = items[job.pos]
                k = window_index(item.key_ns, item.kind == "uwb", piece_ns, job.shift)
                if key is not None and k != key:
                    self._drain(p, items[job.pos - 1].received_ns, replay=True)
                    job.outstanding += 1
                    if not force:
                        break
                self._feed(p, item)
                job.pos += 1
                key = k
            if job.pos >= len(items) and key is not None:
                self._drain(p, items[-1].received_ns, replay=True)
                job.outstanding += 1
            self._send()
        finally:
            self._retracking = False
            p.write_after_ns = None
        if job.pos < len(items):
            return
        p.retrack = None
        p.pending_session = job.session_id
        what = f"late {job.kind} data"
        if job.start is not None:
            what += f", re-tracked from {(job.t_late - job.start) / NS:.0f} s before it"
        p.pending.events.append(TrackerEvent(job.t_late, "retrack", what))
        self.counters["retracks"] += 1
        self.counters["retracked_messages"] += len(items)
        log.info("person %s: %s; session %s re-tracked from the store", p.id, what, job.session_id)

    def _stored(self, kind: str, batches: Iterable[PhoneBatch] | Iterable[UwbBatch]) -> list[_Item]:
        """Stored messages of one kind ('phone' | 'uwb') as items to feed (by their newest sample;
        one without any is left out)."""
        out = []
        for b in batches:
            t1 = b.t_range()[1]
            if t1 is not None:
                out.append(_Item(t1, next(self._seq), kind, b, b.received_ns))
        return out

    def _send_clock(self, p: _Person, uwb_source: str) -> None:
        """Tell the tracker the UWB master's clock minus the phone's: each is known against the
        server's receive times (server = source + offset), so master − phone = off_phone − off_uwb."""
        if p.late is not None or self._retracking:
            return  # late data skews the receive-time clocks: keep the prior as it was
        cp = self._clocks.get(p.phone_source) if p.phone_source else None
        cu = self._clocks.get(uwb_source)
        if cp is None or cu is None or cp.offset_ns is None or cu.offset_ns is None:
            return
        off = float(cp.offset_ns - cu.offset_ns)
        # A prior for gross offsets only (a clock not synchronised at all): smaller ones depend on
        # how the data happened to arrive, and the tracker learns the fixes' lag from the data.
        gross = self.settings.clock_prior_min_s * NS
        if abs(off) < gross:
            off = 0.0
        resend = max(gross, CLOCK_RESEND_NS)
        if p.clock_sent_ns is None or abs(off - p.clock_sent_ns) > resend:
            self._cmd(p, "clock", off)
            p.clock_sent_ns = off

    def _collect(
        self, p: _Person, tag: DrainTag, out: TrackerOutput, snap: TrackerSnapshot | None
    ) -> list[tuple[str, Pose]]:
        now = time.time_ns()
        stale = tag.generation != p.generation  # the output of a tracker a re-track replaced
        if stale:
            if p.stale_before_ns is None:
                return []
            out = _within(out, before_ns=p.stale_before_ns)
        elif tag.cut_ns is not None:
            out = _within(out, after_ns=tag.cut_ns)
        if p.pending_session != tag.session_id and (p.pending.poses or p.pending.steps or p.pending.events):
            self._flush_person(p)
        p.pending_session = tag.session_id
        p.pending.extend(out)
        if stale:  # stored only: neither published nor shown
            return []
        if tag.replay and p.retrack is not None:
            # A re-track's piece, tracked again from the store behind the live data: stored, not
            # shown. The view keeps the live state until the last piece is back (p.retrack is None
            # once it is sent), instead of the walk again from its start.
            self.counters["poses"] += len(out.poses)
            return []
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
        self.store.append_live(p.id, sid, out)

    def _flush(self, force: bool = False, wait: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last_flush < self.settings.track_flush_s:
            return
        self._last_flush = now
        for p in list(self._persons.values()):
            self._flush_person(p)
        if wait:
            with contextlib.suppress(Exception):
                self.store.wait_written()

    def _publish(self, poses: list[tuple[str, Pose]]) -> None:
        with self._sub_lock:
            subs = list(self._subscribers)
        if not subs:
            return
        now_ns = time.time_ns()
        # A track started with no UWB is in a frame of its own: not a position on the site, for
        # the map, the safety service or any other consumer of Locations (crs "local").
        poses = [(pid, pose) for pid, pose in poses if pose.trigger != RELATIVE]
        for loop, q, sources in subs:
            msgs = [location(pid, pose, now_ns) for pid, pose in poses if pose.source in sources]
            if msgs:
                with contextlib.suppress(RuntimeError):  # loop closed: subscriber gone
                    loop.call_soon_threadsafe(_offer, q, msgs)

    # ------------------------------------------------------------------ rebuild after restart

    def _rebuild(self) -> None:
        """Replay each person's newest stored data through a fresh tracker (see the module
        docstring): the last ``rebuild_window_s`` of it, each source on its own clock (0: the whole
        latest session, and the tag's data since it began). A rebuild from part of a session says
        so in its events (``rebuild``: the seconds of phone data replayed)."""
        self._replaying = True
        horizon = time.time_ns() - int(self.settings.replay_max_s * NS)
        margin = int(self.settings.session_margin_s * NS)
        window = int(self.settings.rebuild_window_s * NS)
        rebuilt: list[tuple[_Person, str, int, float]] = []  # the persons rebuilt from part of a session
        for person in self.store.persons():
            items: list[tuple[str, _Item]] = []
            start: int | None = None
            cut: tuple[str, int] | None = None  # (session, phone time) where a partial replay starts
            with self.store.snapshot():  # the phone's and the tag's data as of one moment (see _retrack)
                if person.device_id is not None:
                    sessions = [s for s in self.store.sessions(person.id) if s.last_received_ns >= horizon]
                    if sessions:
                        sid = sessions[0].id
                        start = sessions[0].started_ns
                        newest = self.store.newest_phone_t(sid) if window else None
                        if newest is not None and start is not None and newest - window > start:
                            start = newest - window
                            cut = (sid, start)
                            batches = self.store.phone_batches(sid, start, REBUILD_SPAN_MAX_NS)
                        else:
                            batches = self.store.phone_batches(sid)
                        items += [
                            (self._source("phone", it.data), it) for it in self._stored("phone", batches)
                        ]
                uwb_t0: int | None = None
                span: int | None = None
                if person.tag_id is not None and window:
                    # the last part of the tag's data, on its own clock (a master may count from
                    # its boot), if it was received within the horizon (server clock)
                    newest_uwb = self.store.newest_uwb(person.tag_id)
                    if newest_uwb is not None and newest_uwb[1] >= horizon:
                        uwb_t0, span = newest_uwb[0] - window - margin, REBUILD_SPAN_MAX_NS
                elif person.tag_id is not None:  # the whole session: its span, or the horizon
                    uwb_t0 = horizon if start is None else start - margin
                if person.tag_id is not None and uwb_t0 is not None:
                    stored = self._stored("uwb", self.store.uwb_batches(person.tag_id, uwb_t0, None, span))
                    items += [(self._source("uwb", it.data), it) for it in stored]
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
            if cut is not None:
                t_newest = max((it.key_ns for _, it in items if it.kind == "phone"), default=cut[1])
                t_event = p.write_after_ns if p.write_after_ns is not None else t_newest
                rebuilt.append((p, cut[0], t_event, (t_newest - cut[1]) / NS))
            p.write_after_ns = None
        self._replaying = False
        self._send()
        self._wait_results()
        for p, sid, t_event, span_s in rebuilt:
            if p.pending_session != sid:
                self._flush_person(p)
                p.pending_session = sid
            p.pending.events.append(TrackerEvent(t_event, "rebuild", round(span_s, 1)))
            log.info("person %s: tracker rebuilt from the last %.0f s of session %s", p.id, span_s, sid)
        self._flush(force=True)


def _within(out: TrackerOutput, after_ns: int | None = None, before_ns: int | None = None) -> TrackerOutput:
    """The poses, steps (by their end) and events of ``out`` strictly after ``after_ns`` and
    strictly before ``before_ns`` (None: no bound)."""
    lo = -(2**63) if after_ns is None else after_ns
    hi = 2**63 if before_ns is None else before_ns
    return TrackerOutput(
        [x for x in out.poses if lo < x.t_ns < hi],
        [s for s in out.steps if lo < s.t_end_ns < hi],
        [e for e in out.events if lo < e.t_ns < hi],
    )


def _offer(q: asyncio.Queue[list[dict[str, Any]]], msgs: list[dict[str, Any]]) -> None:
    """Put without blocking; a full queue (slow subscriber) loses its oldest entry."""
    if q.full():
        with contextlib.suppress(asyncio.QueueEmpty):
            q.get_nowait()
    q.put_nowait(msgs)
