"""Served = offline: the runtime's track does not depend on delivery, even with one source minutes late.

In-process: a store, a runtime with trackers in its own thread, a simulated walk cut into phone
messages and UWB batches, delivered (a) in time order, (b) the phone's first half, then the fixes'
first half (a UWB master's spool after a Wi-Fi outage), then the rest, (c) the other way round.
Without the re-track, (b) ends 25 m off. The stored session track
must match ``run_tracker`` on the same data.
"""

from __future__ import annotations

import asyncio
import time
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from loggers import sim
from server.batches import PhoneBatch, UwbBatch
from server.config import Settings
from server.reports.build import build_report
from server.reports.from_store import load_report_input
from server.runtime import DrainTag, Runtime
from server.store import Person, Store
from tracker.person import PersonTracker, run_tracker
from tracker.types import ImuChunk, Pose, TrackerEvent, TrackerOutput, UwbFixes

WINDOW_S = 0.25
DELAY_NS = 50_000_000  # network delay of a message delivered live


@lru_cache(maxsize=1)
def _walk():
    rec = sim.simulate(sim.SCENARIOS["paper_line"](0), 0)
    phone: list[PhoneBatch] = []
    uwb: list[UwbBatch] = []
    sensors: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for item in rec.stream(WINDOW_S):
        if isinstance(item, ImuChunk):
            sensors[item.sensor] = (item.t_ns, item.xyz)
            continue
        assert isinstance(item, UwbFixes)
        if sensors:
            t1 = max(int(t[-1]) for t, _ in sensors.values())
            phone.append(PhoneBatch("ph", "s1", len(phone), t1 + DELAY_NS, sensors))
            sensors = {}
        uwb.append(UwbBatch("tag", int(item.t_ns[-1]) + DELAY_NS, "master", f"u{len(uwb)}", item))
    if sensors:
        t1 = max(int(t[-1]) for t, _ in sensors.values())
        phone.append(PhoneBatch("ph", "s1", len(phone), t1 + DELAY_NS, sensors))
    return rec, phone, uwb


def _offline(rec, phone: list[PhoneBatch]) -> np.ndarray:
    chunks = [c for b in phone for c in b.chunks()]
    out = run_tracker(chunks, fixes=rec.fixes, site=rec.site)
    return np.array([[p.t_ns, p.x, p.y] for p in out.poses if p.source == "fused"])


def _served(
    tmp: Path,
    order: list[PhoneBatch | UwbBatch],
    settings: Settings | None = None,
    report: bool = False,
    stored_while_reading: int = 0,
    sends: list[dict[int, list[tuple[str, str, object]]]] | None = None,
    retracks_before_stop: int = 0,
):
    """Deliver ``order`` to a runtime (each message stored, then submitted, as ingest does); the
    session's stored fused track, output and counters, and its report's HTML if asked.

    stored_while_reading: once the runtime has read a session's phone messages from the store,
    it waits until this many more messages have been delivered (ingest goes on meanwhile).
    sends: if given, every list of commands the runtime sends its trackers is appended to it.
    retracks_before_stop: wait (up to 10 s) for this many re-tracks to be done before stopping the
    runtime (its stop finishes one under way at once)."""
    rec, _, _ = _walk()
    store = Store(tmp / "ht.sqlite").open()
    delivered = [0]
    if stored_while_reading:
        read = store.phone_batches

        def reading(*args, **kwargs):
            batches = read(*args, **kwargs)
            until, deadline = delivered[0] + stored_while_reading, time.monotonic() + 10
            while delivered[0] < min(until, len(order)) and time.monotonic() < deadline:
                time.sleep(0.001)
            return batches

        store.phone_batches = reading  # type: ignore[method-assign]
    try:
        store.put_site(rec.site)
        store.put_person(Person("w", device_id="ph", tag_id="tag"))
        rt = Runtime(store, settings or Settings(tracker_workers=0))
        if sends is not None:
            send = rt.backend.send

            def sending(cmds):
                sends.append({k: list(v) for k, v in cmds.items()})
                return send(cmds)

            rt.backend.send = sending  # type: ignore[method-assign]
        rt.start(rebuild=False)
        rt.ready.wait(10)
        for b in order:
            if isinstance(b, PhoneBatch):
                asyncio.run(store.ingest_phone(b, False))
                rt.submit_phone("w", b)
            else:
                asyncio.run(store.ingest_uwb([b], False))
                rt.submit_uwb("w", b)
            delivered[0] += 1
            time.sleep(0.002)
        deadline = time.monotonic() + 10
        while rt.counters["retracks"] < retracks_before_stop and time.monotonic() < deadline:
            time.sleep(0.01)
        done_before_stop = rt.counters["retracks"]
        rt.stop()
        store.wait_written()
        out = store.session_output("s1")
        html = build_report(load_report_input(store, "s1")).html if report else None
        return (
            np.array([[p.t_ns, p.x, p.y] for p in out.poses if p.source == "fused"]),
            out,
            {**rt.counters, "retracks_before_stop": done_before_stop},
            html,
        )
    finally:
        store.close()


def _max_diff(a: np.ndarray, b: np.ndarray) -> float:
    assert a.shape == b.shape
    assert np.array_equal(a[:, 0], b[:, 0])
    return float(np.max(np.hypot(a[:, 1] - b[:, 1], a[:, 2] - b[:, 2])))


def _in_time_order(phone, uwb):
    return sorted(phone + uwb, key=lambda b: b.t_range()[1])


@pytest.mark.parametrize("case", ["in_order", "fixes_late", "phone_late"])
def test_the_served_track_equals_the_offline_track_whatever_the_delivery(tmp_path, case):
    rec, phone, uwb = _walk()
    ref = _offline(rec, phone)
    hp, hu = len(phone) // 2, len(uwb) // 2
    if case == "in_order":
        order = _in_time_order(phone, uwb)
    elif case == "phone_late":
        # The phone's first half arrives after the master's (its spool after a Wi-Fi outage).
        order = uwb[:hu] + phone[:hp] + _in_time_order(phone[hp:], uwb[hu:])
    else:
        # The master's first half arrives after the phone's: a spool after a Wi-Fi outage.
        t_mid = phone[hp - 1].received_ns
        late = [UwbBatch(u.tag_id, t_mid + DELAY_NS, u.source, u.message_id, u.fixes) for u in uwb[:hu]]
        order = phone[:hp] + late + _in_time_order(phone[hp:], uwb[hu:])
    got, out, counters, _ = _served(tmp_path, order)
    # Live drains after each message, a re-track once per window of data, offline once per 60 s:
    # the same track, to the last bit, when no source is missing as a stretch is drained. (A live
    # tracker is not finished when the server stops: the fixes after the phone's last processed
    # sample wait for the phone, while offline they are taken at the end; the fused poses drawn
    # after such fixes may be missing live.)
    tail = ref[:, 0] > got[-1, 0]
    assert (ref[-1, 0] - got[-1, 0]) < 2e9  # only the last second or two's poses
    assert _max_diff(got, ref[~tail]) < 1e-9
    retracks = [e for e in out.events if e.event == "retrack"]
    if case == "in_order":
        assert not retracks and counters["retracks"] == 0
    else:
        kind = "uwb" if case == "fixes_late" else "phone"
        assert [e.value for e in retracks] == [f"late {kind} data"] and counters["retracks"] == 1


def _late_in_mid_walk(phone: list[PhoneBatch], uwb: list[UwbBatch]):
    """The order of delivery when the phone's third quarter is spooled after a Wi-Fi outage: in
    time order, but that quarter after the fixes for it. Also the late messages."""
    hp, p3 = len(phone) // 2, 3 * len(phone) // 4
    t_a, t_b = phone[hp].t_range()[0], phone[p3].t_range()[0]
    t_spool = phone[p3].received_ns  # the spool is delivered when the outage ends
    late = [
        PhoneBatch(b.device_id, b.session_id, b.message_id, t_spool + DELAY_NS, b.sensors)
        for b in phone[hp:p3]
    ]
    order = (
        _in_time_order(phone[:hp], [u for u in uwb if u.t_range()[1] < t_a])
        + [u for u in uwb if t_a <= u.t_range()[1] < t_b]
        + late
        + _in_time_order(phone[p3:], [u for u in uwb if u.t_range()[1] >= t_b])
    )
    return order, late


@pytest.mark.parametrize(("window_s", "workers"), [(0.0, 0), (10.0, 0), (10.0, 1)])
def test_a_retrack_after_late_data_in_mid_walk_starts_a_window_before_it(tmp_path, window_s, workers):
    """The phone's third quarter arrives after the fixes for it (a Wi-Fi outage in mid-walk). With
    ``retrack_window_s`` the re-track starts that long before the late data and replaces the stored
    track from the late time on: what was stored before stays as it was (the offline track), and a
    tracker warmed up on 10 s of data goes on as well as the one that saw all of it. 0: the whole
    session, and the stored track is the offline one. The same with the trackers in a worker process."""
    rec, phone, uwb = _walk()
    ref = _offline(rec, phone)
    order, late = _late_in_mid_walk(phone, uwb)
    t_a = late[0].t_range()[0]
    settings = Settings(tracker_workers=workers, retrack_window_s=window_s)
    got, out, counters, html = _served(tmp_path, order, settings, report=True)
    (event,) = [e for e in out.events if e.event == "retrack"]
    t_late = event.t_ns
    assert abs(t_late - t_a) < 0.5e9
    n = order.index(late[-1]) + 1  # messages stored once the late source has caught up (to 2 s)
    assert np.all(np.diff(got[:, 0]) > 0) and np.diff(got[:, 0]).max() < 0.5e9  # no gap, no duplicate
    if window_s == 0:
        assert "the whole session re-tracked after late phone data" in html
        assert event.value == "late phone data" and n - 20 <= counters["retracked_messages"] <= n
        tail = ref[:, 0] > got[-1, 0]
        assert _max_diff(got, ref[~tail]) < 1e-9
        return
    assert event.value == "late phone data, re-tracked from 10 s before it"
    assert "after late phone data, re-tracked from 10 s before it (the track after it" in html
    # from 10 s before the walk's middle to where the late phone data ends: 10 + 19 of its first 58 s
    assert 0.4 * n < counters["retracked_messages"] < 0.6 * n
    before = got[:, 0] < t_late
    assert _max_diff(got[before], ref[ref[:, 0] < t_late]) < 1e-9  # kept as stored

    def err(a: np.ndarray) -> np.ndarray:
        t = rec.truth.t_ns
        return np.hypot(
            a[:, 1] - np.interp(a[:, 0], t, rec.truth.x), a[:, 2] - np.interp(a[:, 0], t, rec.truth.y)
        )

    e_got, e_ref = err(got[~before]), err(ref[ref[:, 0] >= t_late])
    assert e_got.mean() < e_ref.mean() + 0.1 and np.percentile(e_got, 95) < np.percentile(e_ref, 95) + 0.1


def test_messages_stored_while_a_retrack_reads_the_store_come_to_the_tracker_once_and_in_order(tmp_path):
    """Ingest goes on while a re-track reads the store: here 40 messages (5 s of data) are stored
    between its read of the phone messages and its read of the fixes. Both are read in one
    snapshot, so the re-track sees none of them and they come to the tracker live: the stored
    track is the offline one. (Read apart, those fixes came 5 s ahead of the phone data, were
    taken as UWB alone, and the track was metres off for 20 s.)"""
    rec, phone, uwb = _walk()
    ref = _offline(rec, phone)
    order, _ = _late_in_mid_walk(phone, uwb)
    settings = Settings(tracker_workers=0, retrack_window_s=0)
    got, out, counters, _ = _served(tmp_path, order, settings, stored_while_reading=40)
    assert counters["retracks"] == 1
    tail = ref[:, 0] > got[-1, 0]
    assert (ref[-1, 0] - got[-1, 0]) < 2e9
    assert _max_diff(got, ref[~tail]) < 1e-9


def test_a_retrack_is_fed_a_piece_at_a_time_and_the_persons_live_data_waits_for_it(tmp_path):
    """The re-track's stored data goes to the fresh tracker ``retrack_piece_s`` at a time, each piece
    in a send of its own and the next only once the last one's output is back: a tracker worker runs
    the other persons' live drains between pieces instead of after minutes of one person's data.
    The person's own live data waits until the last piece; the stored track is still the offline one."""
    rec, phone, uwb = _walk()
    ref = _offline(rec, phone)
    order, late = _late_in_mid_walk(phone, uwb)
    sends: list[dict[int, list[tuple[str, str, object]]]] = []
    settings = Settings(tracker_workers=0, retrack_window_s=0, retrack_piece_s=5.0)
    got, out, counters, _ = _served(tmp_path, order, settings, sends=sends)
    assert counters["retracks"] == 1
    tail = ref[:, 0] > got[-1, 0]
    assert _max_diff(got, ref[~tail]) < 1e-9

    def drains(cmds, replay: bool) -> list[DrainTag]:
        return [
            a
            for v in cmds.values()
            for _, op, a in v
            if op == "drain" and a.replay is replay and a.generation == 1
        ]

    pieces = [i for i, c in enumerate(sends) if drains(c, True)]
    assert all(len(drains(sends[i], True)) == 1 for i in pieces)  # a piece per send
    fed = late[-1].t_range()[1] - phone[0].t_range()[0]  # the data stored when the re-track began
    assert fed / 5e9 - 2 <= len(pieces) <= fed / 5e9 + 3
    live = [i for i, c in enumerate(sends) if drains(c, False)]
    assert live and min(live) > max(pieces)  # the fresh tracker's live drains come after the last piece


def test_a_retrack_finishes_when_no_more_data_comes(tmp_path):
    """The late data is the last that comes: half the phone's spool, then nothing (the phone is gone).
    The re-track, due once the spool has been silent for ``late_source_s``, still feeds all its
    pieces, with no new message to wake the person up, before the runtime stops."""
    rec, phone, uwb = _walk()
    order, late = _late_in_mid_walk(phone, uwb)
    cut = order.index(late[len(late) // 2]) + 1
    settings = Settings(tracker_workers=0, retrack_window_s=0, late_source_s=0.5)
    _, _, counters, _ = _served(tmp_path, order[:cut], settings, retracks_before_stop=1)
    assert counters["retracks_before_stop"] == 1


def test_when_the_tracker_is_drained_does_not_change_the_track_over_a_phone_gap():
    """A fix just after the phone's last sample, taken while the phone is silent (UWB alone), is
    predicted without gyroscope whether or not the samples after the gap have arrived by then."""
    rec = sim.simulate(sim.SCENARIOS["paper_line"](0), 0)
    items = list(rec.stream(WINDOW_S))

    def track(drain_after_fixes: bool) -> np.ndarray:
        tr = PersonTracker(site=rec.site)
        poses = []
        for item in items:
            tr.feed(item)
            if drain_after_fixes or isinstance(item, ImuChunk):
                poses += tr.drain().poses
        tr.finish()
        poses += tr.drain().poses
        return np.array([[p.t_ns, p.x, p.y] for p in poses if p.source == "fused"])

    assert _max_diff(track(True), track(False)) < 1e-6


def test_a_due_retrack_waits_while_the_runtime_is_overloaded_and_at_most_retracks_per_s(tmp_path):
    store = Store(tmp_path / "ht.sqlite").open()
    try:
        rt = Runtime(store, Settings(tracker_workers=0, retrack_busy_inbox=3, retracks_per_s=2.0))
        for _ in range(4):  # an overloaded server: more messages waiting than retrack_busy_inbox
            rt.submit_uwb("w", UwbBatch("tag", 0))
        assert not rt._may_retrack(100.0)
        while rt.inbox_depth:
            rt._inbox.get_nowait()
        assert rt._may_retrack(100.0)
        assert not rt._may_retrack(100.3)  # within 1 / retracks_per_s of the last
        assert rt._may_retrack(100.6)
    finally:
        store.close()


T0_NS = 1_700_000_000_000_000_000


def test_the_runtime_takes_no_new_messages_while_the_trackers_are_far_behind(tmp_path):
    store = Store(tmp_path / "ht.sqlite").open()
    try:
        rt = Runtime(store, Settings(tracker_workers=0, tracker_backlog=4.0, tracker_backlog_min=10))
        rt.start(rebuild=False)
        rt.ready.wait(10)
        rt._outstanding = 10**6  # drains sent to workers that never answer
        time.sleep(0.1)
        fix = UwbFixes(np.array([T0_NS]), np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1))
        for _ in range(5):
            rt.submit_uwb("w", UwbBatch("tag", T0_NS, fixes=fix))
        time.sleep(0.2)
        assert rt.inbox_depth == 5  # left waiting: ingest's back-pressure sees them
        assert rt._behind() and rt._backlog_max() == 10
        rt._outstanding = 0
        deadline = time.monotonic() + 5
        while rt.inbox_depth and time.monotonic() < deadline:
            time.sleep(0.02)
        assert rt.inbox_depth == 0  # taken once the workers caught up
        rt.stop()
    finally:
        store.close()


def test_outputs_of_a_tracker_a_retrack_replaced_are_kept_only_before_the_late_time(tmp_path):
    """A re-track does not wait for the old tracker's drains in flight (a worker's queue holds
    other persons' work, and earlier re-tracks'): when they come back, an older generation's, only
    what precedes the late time is kept, and none of it is published or shown."""
    store = Store(tmp_path / "ht.sqlite").open()
    try:
        rt = Runtime(store, Settings(tracker_workers=0))
        p = rt._person("w")
        p.generation, p.stale_before_ns = 1, T0_NS + 5 * 10**9
        poses = [
            Pose(T0_NS + k * 10**9, float(k), 0.0, 0.0, "fused", "motion", 0.7, 0.4, np.eye(3), "step")
            for k in range(10)
        ]
        events = [TrackerEvent(T0_NS + k * 10**9, "beta", 0.4) for k in range(10)]
        old = DrainTag(T0_NS, "s1", None, False, 0)
        assert rt._collect(p, old, TrackerOutput(poses, [], events), None) == []  # not published
        assert [x.t_ns for x in p.pending.poses] == [T0_NS + k * 10**9 for k in range(5)]
        assert len(p.pending.events) == 5 and "w" not in rt._views
        p.stale_before_ns = None  # a re-track of the whole session: none of it is kept
        p.pending = TrackerOutput()
        assert rt._collect(p, old, TrackerOutput(poses, [], events), None) == []
        assert not p.pending.poses and not p.pending.events
        new = DrainTag(T0_NS, "s1", None, False, 1)  # the fresh tracker's: kept, published
        assert len(rt._collect(p, new, TrackerOutput(poses, [], []), None)) == 10
        assert len(p.pending.poses) == 10 and "w" in rt._views
    finally:
        store.close()


class _ViewLog(dict):
    """The runtime's views, with every one it puts recorded."""

    def __init__(self) -> None:
        super().__init__()
        self.log: list = []

    def __setitem__(self, key, value) -> None:
        self.log.append(value)
        super().__setitem__(key, value)


def test_the_map_keeps_the_live_view_while_a_retrack_catches_up(tmp_path):
    """A re-track tracks the session again from the store, piece by piece, behind the live data:
    the view (the live map, /api/v1/persons) keeps the person's live state until it has caught up,
    instead of showing the walk again from its start."""
    rec, phone, uwb = _walk()
    hp, hu = len(phone) // 2, len(uwb) // 2
    t_mid = phone[hp - 1].received_ns
    late = [UwbBatch(u.tag_id, t_mid + DELAY_NS, u.source, u.message_id, u.fixes) for u in uwb[:hu]]
    order = phone[:hp] + late + _in_time_order(phone[hp:], uwb[hu:])
    logs: list[_ViewLog] = []
    marks: list[int] = []  # where in the log each re-track began
    start, retrack = Runtime.start, Runtime._retrack

    def starting(self, *args, **kwargs):
        self._views = _ViewLog()
        logs.append(self._views)
        return start(self, *args, **kwargs)

    def retracking(self, p):
        marks.append(len(self._views.log))
        return retrack(self, p)

    Runtime.start, Runtime._retrack = starting, retracking  # type: ignore[method-assign]
    try:
        _, _, counters, _ = _served(tmp_path, order, Settings(tracker_workers=0, retrack_piece_s=2.0))
    finally:
        Runtime.start, Runtime._retrack = start, retrack  # type: ignore[method-assign]
    assert counters["retracks"] == 1 and len(marks) == 1

    def shown(views) -> list[int]:
        return [v.snapshot.t_ns for v in views if v.snapshot is not None and v.snapshot.t_ns is not None]

    before, during = shown(logs[0].log[: marks[0]]), shown(logs[0].log[marks[0] :])
    assert before and during  # the re-track's last piece, and the live data after it
    assert min(during) >= before[-1], "the view went back to the re-track's start"
