"""The fused pose between steps: a worker standing still moves as the fixes correct the filter, and a
walker is drawn at the fixes' rate.

The paper draws a pose per step. Standing still there is no step, so before this the fused stream
(the WebSocket, the safety checks) showed nothing until the first step, and kept the last step's
pose while the fixes pulled the filter elsewhere (a re-initialisation while standing, a start).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from loggers import sim
from tracker.person import run_tracker
from tracker.settings import TrackerSettings

NS = 1_000_000_000


@lru_cache(maxsize=1)
def _walk():
    # paper_line: the worker stands for ~15 s with the tag on, then walks
    return sim.simulate(sim.SCENARIOS["paper_line"](0), 0)


def _run(settings: TrackerSettings | None = None):
    rec = _walk()
    return rec, run_tracker(rec.imu.values(), fixes=rec.fixes, site=rec.site, settings=settings)


def test_standing_still_the_fused_pose_follows_the_fixes_at_their_rate():
    rec, out = _run()
    fused = [p for p in out.poses if p.source == "fused"]
    steps = [p for p in fused if p.trigger == "step"]
    first_step = min(p.t_ns for p in steps)
    before = [p for p in fused if p.t_ns < first_step]
    assert before and before[0].trigger == "init"
    assert {p.trigger for p in before[1:]} == {"uwb"}
    gaps = np.diff([p.t_ns for p in before]) / NS
    # at the 10 Hz fixes' rate (at most every 0.05 s, fused_pose_between_steps_s), no holes
    assert gaps.min() >= 0.05 and gaps.max() < 0.5 and np.median(gaps) < 0.15
    assert (first_step - before[0].t_ns) / NS > 10  # the standstill is drawn throughout
    # ... where the worker stands, as well as the fixes say
    tx, ty, _ = rec.truth_at(np.array([p.t_ns for p in before], dtype=np.int64))
    err = np.hypot(np.array([p.x for p in before]) - tx, np.array([p.y for p in before]) - ty)
    assert float(np.median(err)) < 0.5
    assert all(p.activity == "still" for p in before if p.t_ns < first_step - 2 * NS)


def test_walking_is_drawn_between_steps_too_and_the_filter_is_the_same():
    """A step comes every ~0.5 s: between two steps the fused pose is drawn after the fixes'
    corrections too, so a reader interpolating the track in time does not cut a corner between
    two steps' poses. What is drawn does not change the filter: the per-step poses are those of
    a run that draws at steps only."""
    rec, out = _run()
    fused = sorted((p for p in out.poses if p.source == "fused"), key=lambda p: p.t_ns)
    steps = [p.t_ns for p in fused if p.trigger == "step"]
    mid = [p for p in fused if p.trigger != "step" and steps[0] < p.t_ns < steps[-1]]
    assert sum(p.activity == "still" for p in mid) >= 5  # the stop halfway is drawn
    assert sum(p.activity == "motion" for p in mid) > len(steps)  # and the walk between steps
    # a fix draws when no pose has been drawn for 0.05 s (fused_pose_between_steps_s)
    assert (
        min(b.t_ns - a.t_ns for a, b in zip(fused, fused[1:], strict=False) if b.trigger == "uwb")
        >= 0.05 * NS
    )
    # Every pose drawn at a fix is where the filter is after that fix: its time is a fix's.
    fix_t = {p.t_ns for p in out.poses if p.source == "uwb"}
    assert all(p.t_ns in fix_t for p in mid if p.trigger == "uwb")
    # The same filter: the per-step poses are those of a run that draws at steps only.
    _, ref = _run(TrackerSettings(fused_pose_between_steps_s=0.0))
    assert repr([p for p in out.poses if p.trigger == "step"]) == repr(
        [p for p in ref.poses if p.trigger == "step"]
    )
    assert not [p for p in ref.poses if p.source == "fused" and p.trigger != "step"]
