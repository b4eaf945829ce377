"""A tracker on a long-running server stays bounded: its lists of steps and β windows do not grow
with the length of the shift."""

from __future__ import annotations

from dataclasses import replace

from server.cli.bench_throughput import long_walk
from tracker.person import PersonTracker
from tracker.settings import TrackerSettings


def test_step_ends_and_beta_windows_stay_bounded_over_a_long_walk() -> None:
    rec = long_walk(900.0)
    tr = PersonTracker(replace(TrackerSettings(), beta_samples_max=5), rec.site)
    for item in rec.stream(1.0, fixes=True, ranges=False):
        tr.feed(item)
        tr.drain()
    tr.finish()
    tr.drain()
    front = tr._front
    assert front is not None
    steps = tr.counters["steps"]
    assert steps > 1000
    # Θ's 60 s window of step ends (about 2 steps a second), not the whole walk's
    assert len(front._step_ends) < 200
    assert tr.beta_learner.accepted > 5
    assert len(tr.beta_learner.samples) == 5
    assert tr.counters["beta_samples"] == tr.beta_learner.accepted
