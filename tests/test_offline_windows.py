"""Offline, the tracker drains once per window of data (tracker.feeding.feed_windows): the track,
every step and every event are the same for any window length, to the last bit.

That needs every stage to carry its state across chunks exactly: the activity windows' running
sums, the standstill sums, Θ, the magnetometer calibration (each reading takes the calibration in
force when it was read) and the front end's histories (kept from the filter's time, not from the
newest sample, which a long chunk puts far ahead of the filter); a pose's activity label is the
one at its own time, and a step takes its length (β) when it first moves the filter."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from loggers import sim
from tracker.feeding import feed_windows, imu_pieces, offline_order, windows
from tracker.person import PersonTracker, run_tracker


@lru_cache(maxsize=2)
def _walk(name: str):
    return sim.simulate(sim.SCENARIOS[name](1), 1)


def _run(rec, window_s: float, piece_s: float):
    items = offline_order(imu_pieces(rec.imu, piece_s), rec.fixes)
    tr = PersonTracker(site=rec.site)
    return feed_windows(tr, windows(items, window_s))


def _digest(out):
    """Every pose (repr: NaN headings compare equal), step and event."""
    events = sorted((e.t_ns, e.event, str(e.value)) for e in out.events)
    return repr(out.poses), list(out.steps), events


@pytest.mark.parametrize("name", ["warehouse_aisles", "handheld_sparse"])
def test_the_offline_track_is_the_same_for_any_drain_window(name):
    rec = _walk(name)
    ref = _digest(_run(rec, 1.0, 1.0))
    assert ref[0] and ref[1]
    assert any(e[1] == "activity" for e in ref[2])
    for window_s, piece_s in ((7.0, 1.0), (60.0, 60.0), (600.0, 0.25)):
        got = _digest(_run(rec, window_s, piece_s))
        assert got[1] == ref[1], window_s
        assert got[2] == ref[2], window_s
        assert got[0] == ref[0], window_s  # every pose: fused, PDR-only and UWB, with its label


def test_run_tracker_is_the_windowed_offline_run():
    rec = _walk("warehouse_aisles")
    chunks = imu_pieces(rec.imu, 1.0)
    a = run_tracker(chunks, fixes=rec.fixes, site=rec.site)
    b = _run(rec, 1.0, 1.0)
    assert _digest(a) == _digest(b)
    fused = np.array([[p.x, p.y] for p in a.poses if p.source == "fused"])
    assert {p.activity for p in a.poses if p.source == "uwb"} >= {"still", "motion"}
    assert len(fused) > 50 and np.isfinite(fused).all()
