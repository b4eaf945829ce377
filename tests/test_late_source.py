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
from server.runtime import Runtime
from server.store import Person, Store
from tracker.person import PersonTracker, run_tracker
from tracker.types import ImuChunk, UwbFixes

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


def _served(tmp: Path, order: list[PhoneBatch | UwbBatch]):
    rec, _, _ = _walk()
    store = Store(tmp / "ht.sqlite").open()
    try:
        store.put_site(rec.site)
        store.put_person(Person("w", device_id="ph", tag_id="tag"))
        rt = Runtime(store, Settings(tracker_workers=0))
        rt.start(rebuild=False)
        rt.ready.wait(10)
        for b in order:
            if isinstance(b, PhoneBatch):
                asyncio.run(store.ingest_phone(b, False))
                rt.submit_phone("w", b)
            else:
                asyncio.run(store.ingest_uwb([b], False))
                rt.submit_uwb("w", b)
            time.sleep(0.002)
        rt.stop()
        store.wait_written()
        out = store.session_output("s1")
        return np.array([[p.t_ns, p.x, p.y] for p in out.poses if p.source == "fused"]), out, rt.counters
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
    got, out, counters = _served(tmp_path, order)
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
