"""A restarted server rebuilds each tracker from the last part of its person's data, not all of it.

Replaying costs what tracking did: after a restart in the middle of a shift, a whole session per
person would keep the live map blind (and ingest answering 503 once the runtime's inbox is full)
for as long as the shift had lasted, times the persons over the cores. ``rebuild_window_s`` bounds
the replay to the newest stretch of each source; the session's events say the tracker was rebuilt
from part of it (``rebuild``), and the track it goes on with has found the walker again.
"""

from __future__ import annotations

import asyncio
import time
from pathlib import Path

import numpy as np

from loggers import sim
from server.batches import PhoneBatch, UwbBatch
from server.config import Settings
from server.reports.build import build_report
from server.reports.from_store import load_report_input
from server.runtime import Runtime
from server.store import Person, Store
from tracker.types import ImuChunk, UwbFixes

WINDOW_S = 0.25
NS = 1_000_000_000


def _stored_walk(store: Store, rec: sim.Recording) -> int:
    """Store the walk's phone messages and UWB batches as if the last arrived just now (the
    rebuild looks at sessions with recent data); returns how many messages."""
    items = list(rec.stream(WINDOW_S))
    t_end = max(int(it.t_ns[-1]) for it in items)
    now = time.time_ns()
    for n, item in enumerate(items):
        t1 = int(item.t_ns[-1])
        received = now - (t_end - t1)
        if isinstance(item, ImuChunk):
            asyncio.run(
                store.ingest_phone(
                    PhoneBatch("ph", "s1", n, received, {item.sensor: (item.t_ns, item.xyz)}), False
                )
            )
        else:
            assert isinstance(item, UwbFixes)
            asyncio.run(store.ingest_uwb([UwbBatch("tag", received, "master", f"u{n}", item)], False))
    store.wait_written()
    return len(items)


def _rebuild(tmp_path: Path, window_s: float, rec: sim.Recording, report: bool = False):
    """Store the walk, start a runtime that rebuilds from it, stop: (messages stored, messages
    replayed, the session's live output, its report or None)."""
    store = Store(tmp_path / f"ht-{window_s}.sqlite").open()
    try:
        store.put_site(rec.site)
        store.put_person(Person("w", device_id="ph", tag_id="tag"))
        n = _stored_walk(store, rec)
        rt = Runtime(store, Settings(tracker_workers=0, rebuild_window_s=window_s))
        rt.start(rebuild=True)
        assert rt.ready.wait(60)
        rt.stop()
        store.wait_written()
        built = build_report(load_report_input(store, "s1")) if report else None
        return n, rt.counters["replayed_messages"], store.session_output("s1"), built
    finally:
        store.close()


def test_a_restart_replays_only_the_newest_data_and_says_so(tmp_path: Path):
    rec = sim.simulate(sim.SCENARIOS["paper_loop"](0), 0)
    t_end = int(rec.truth.t_ns[-1])
    n, replayed, out, report = _rebuild(tmp_path, 30.0, rec, report=True)
    # ~30 s of the 96 s walk (and the UWB margin): a third of the messages
    assert 0.25 * n < replayed < 0.45 * n
    events = [e for e in out.events if e.event == "rebuild"]
    assert len(events) == 1 and 29.0 <= float(events[0].value) <= 30.5
    fused = sorted((p.t_ns, p.x, p.y) for p in out.poses if p.source == "fused")
    # nothing from before the window was tracked (the UWB data's 5 s margin, session_margin_s)
    assert fused[0][0] >= t_end - 36 * NS
    # The tracker started cold has found the walker again: over the last 10 s, within the fixes'
    # noise of the truth.
    t = np.array([r[0] for r in fused])
    xy = np.array([r[1:] for r in fused])
    last = t >= t_end - 10 * NS
    ex = xy[last, 0] - np.interp(t[last], rec.truth.t_ns, rec.truth.x)
    ey = xy[last, 1] - np.interp(t[last], rec.truth.t_ns, rec.truth.y)
    assert last.sum() > 20 and float(np.mean(np.hypot(ex, ey))) < 0.5
    # The report says the live track after the restart came from a tracker that saw 30 s.
    assert report is not None
    (said,) = report.json["data_quality"]["server"]
    assert said["event"] == "rebuild" and 29.0 <= said["value"] <= 30.5
    assert 'id="server-events"' in report.html and "from the 30 s of data before it" in report.html


def test_a_window_of_zero_replays_the_whole_session_as_before(tmp_path: Path):
    rec = sim.simulate(sim.SCENARIOS["paper_line"](0), 0)
    n, replayed, out, _ = _rebuild(tmp_path, 0.0, rec)
    assert replayed == n
    assert not [e for e in out.events if e.event == "rebuild"]
    # a window longer than the walk is the whole session too
    n2, replayed2, out2, _ = _rebuild(tmp_path, 3600.0, rec)
    assert (n2, replayed2) == (n, n)
    assert not [e for e in out2.events if e.event == "rebuild"]


def test_a_tag_alone_on_a_master_clock_counting_from_its_boot_is_rebuilt_from_its_newest_fixes(
    tmp_path: Path,
):
    """A person with a UWB tag and no phone, from a master whose clock counts from its boot (1 000 s
    in): the tag's data received within the horizon is replayed from its own newest time, not
    compared with the server clock's horizon (which is 56 years later)."""
    rec = sim.simulate(sim.SCENARIOS["paper_line"](0), 0)
    boot = int(rec.fixes.t_ns[0]) - 1000 * NS  # master time = data time - boot
    now = time.time_ns()
    store = Store(tmp_path / "ht.sqlite").open()
    try:
        store.put_person(Person("w", tag_id="tag"))
        t_end = int(rec.fixes.t_ns[-1])
        for k in range(0, len(rec.fixes.t_ns), 10):  # 1 s batches
            f = rec.fixes
            sl = slice(k, k + 10)
            fixes = UwbFixes(f.t_ns[sl] - boot, f.x[sl], f.y[sl], f.z[sl], f.quality[sl])
            received = now - (t_end - int(f.t_ns[sl][-1]))
            asyncio.run(store.ingest_uwb([UwbBatch("tag", received, "master", f"u{k}", fixes)], False))
        store.wait_written()
        rt = Runtime(store, Settings(tracker_workers=0, rebuild_window_s=30.0))
        rt.start(rebuild=True)
        assert rt.ready.wait(60)
        rt.stop()
        # about 30 s of the 78 s of fixes (and the 5 s margin), in 1 s batches
        assert 30 <= rt.counters["replayed_messages"] <= 37
        assert rt.counters["poses"] > 0
    finally:
        store.close()
