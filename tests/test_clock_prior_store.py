"""A stored session re-tracks with the clock prior its live tracker had.

The runtime gives a tracker the UWB master's clock minus the phone's when the two differ grossly
(a master whose clock was never synchronised). Re-processing the stored session (a report's
counters, a tuning variant) used to run without it: the fixes then sat 90 s away from the walk.
The prior is in the session's events ('clock_offset'), and the re-track takes it from there.
"""

from __future__ import annotations

import asyncio
import time
from pathlib import Path

import numpy as np

from loggers import sim
from server.batches import PhoneBatch, UwbBatch
from server.config import Settings
from server.reports.from_store import reprocess
from server.runtime import Runtime
from server.store import Person, Store
from tracker.person import PersonTracker, run_tracker
from tracker.types import ImuChunk, UwbFixes

WINDOW_S = 0.25
DELAY_NS = 50_000_000  # network delay of every message
MASTER_AHEAD_NS = 90 * 1_000_000_000  # the master's clock minus the phone's (and the server's)


def _messages(rec):
    """The walk as phone messages and UWB batches in delivery order, the master's times 90 s ahead."""
    msgs: list[PhoneBatch | UwbBatch] = []
    n = 0
    for item in rec.stream(WINDOW_S):
        if isinstance(item, ImuChunk):
            t1 = int(item.t_ns[-1])
            msgs.append(PhoneBatch("ph", "s1", n, t1 + DELAY_NS, {item.sensor: (item.t_ns, item.xyz)}))
            n += 1
        else:
            assert isinstance(item, UwbFixes)
            f = UwbFixes(item.t_ns + MASTER_AHEAD_NS, item.x, item.y, item.z, item.quality)
            msgs.append(UwbBatch("tag", int(item.t_ns[-1]) + DELAY_NS, "master", f"u{n}", f))
            n += 1
    return msgs


def _fused(out) -> tuple[np.ndarray, np.ndarray]:
    """The fused poses in time order: times (ns) and (x, y) rows."""
    rows = sorted((p.t_ns, p.x, p.y) for p in out.poses if p.source == "fused")
    return np.array([r[0] for r in rows], dtype=np.int64), np.array([r[1:] for r in rows])


def test_a_reprocessed_session_takes_the_live_trackers_clock_prior(tmp_path: Path):
    rec = sim.simulate(sim.SCENARIOS["paper_line"](0), 0)
    messages = _messages(rec)
    store = Store(tmp_path / "ht.sqlite").open()
    try:
        store.put_site(rec.site)
        store.put_person(Person("w", device_id="ph", tag_id="tag"))
        rt = Runtime(store, Settings(tracker_workers=0))
        rt.start(rebuild=False)
        rt.ready.wait(10)
        for b in messages:
            if isinstance(b, PhoneBatch):
                asyncio.run(store.ingest_phone(b, False))
                rt.submit_phone("w", b)
            else:
                asyncio.run(store.ingest_uwb([b], False))
                rt.submit_uwb("w", b)
            time.sleep(0.002)
        rt.stop()
        store.wait_written()
        live = store.session_output("s1")
        priors = [float(e.value) for e in live.events if e.event == "clock_offset"]
        inputs = store.session_inputs("s1")
        reprocess(store, "s1", "again", {})
        t, again = _fused(store.session_output("s1", "again"))
    finally:
        store.close()
    # The live tracker was given the master's clock minus the phone's, and the events say so.
    assert priors and abs(priors[-1] - MASTER_AHEAD_NS / 1e9) < 0.1
    prior = round(priors[-1] * 1e9)
    assert inputs.clock_offset_ns == prior and inputs.fixes is not None
    assert len(inputs.fixes) == len(rec.fixes)  # the session's span, in the master's clock
    # The re-track with it is on the walk (without it: no fixes in the session's span, or 90 s off) ...
    tx, ty, _ = rec.truth_at(t)
    assert float(np.mean(np.hypot(again[:, 0] - tx, again[:, 1] - ty))) < 0.5
    # ... and it is the offline track with that prior.
    chunks = [
        ImuChunk(s, tt, xyz)
        for b in messages
        if isinstance(b, PhoneBatch)
        for s, (tt, xyz) in b.sensors.items()
    ]
    f = rec.fixes
    shifted = UwbFixes(f.t_ns + MASTER_AHEAD_NS, f.x, f.y, f.z, f.quality)
    t_ref, ref = _fused(run_tracker(chunks, fixes=shifted, site=rec.site, clock_offset_ns=prior))
    assert np.array_equal(t_ref, t)
    assert float(np.max(np.hypot(*(ref - again).T))) < 1e-9


def test_a_prior_given_before_any_data_is_in_the_events_at_the_first_datum():
    tr = PersonTracker()
    tr.clock_offset_ns = 5e9
    tr.clock_offset_ns = 5e9  # the same again: one event
    tr.feed(ImuChunk("accelerometer", np.array([7_000_000_000], dtype=np.int64), np.zeros((1, 3))))
    events = [e for e in tr.drain().events if e.event == "clock_offset"]
    assert [(e.t_ns, e.value) for e in events] == [(7_000_000_000, 5.0)]
