"""Offline, the tracker drains once per window of data (tracker.feeding.feed_windows): the track,
every step and every event are the same for any window length, to the last bit.

That needs every stage to carry its state across chunks exactly: the activity windows' running
sums, the standstill sums, Θ, the magnetometer calibration (each reading takes the calibration in
force when it was read) and the front end's histories (kept from the filter's time, not from the
newest sample, which a long chunk puts far ahead of the filter)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from loggers import sim
from server.cli.track import imu_pieces
from tracker.feeding import feed_windows, offline_order, windows
from tracker.person import PersonTracker, run_tracker


@lru_cache(maxsize=2)
def _walk(name: str):
    return sim.simulate(sim.SCENARIOS[name](1), 1)


def _run(rec, window_s: float, piece_s: float):
    items = offline_order(imu_pieces(rec.imu, piece_s), rec.fixes)
    tr = PersonTracker(site=rec.site)
    return feed_windows(tr, windows(items, window_s))


def _digest(out):
    """The fused track (time, position, heading, covariance: exact), the steps (times, extrema,
    samples) and the events but for the values of 'step' and 'beta' (a step that begins where a
    β window closes may take the β of either side: its reported length, and the PDR-only track,
    may differ; the fused track does not)."""
    fused = [(p.t_ns, p.x, p.y, repr(p.heading), p.cov.tobytes()) for p in out.poses if p.source == "fused"]
    steps = [(s.t_start_ns, s.t_end_ns, s.a_max, s.a_min, s.samples) for s in out.steps]
    events = sorted(
        (e.t_ns, e.event, "" if e.event in ("step", "beta") else str(e.value)) for e in out.events
    )
    return fused, steps, events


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
        assert got[0] == ref[0], window_s


def test_run_tracker_is_the_windowed_offline_run():
    rec = _walk("warehouse_aisles")
    chunks = imu_pieces(rec.imu, 1.0)
    a = run_tracker(chunks, fixes=rec.fixes, site=rec.site)
    b = _run(rec, 1.0, 1.0)
    assert _digest(a) == _digest(b)
    fused = np.array([[p.x, p.y] for p in a.poses if p.source == "fused"])
    assert len(fused) > 50 and np.isfinite(fused).all()
