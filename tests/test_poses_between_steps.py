"""The fused pose between steps: a worker standing still moves as the fixes correct the filter.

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


def test_standing_still_the_fused_pose_follows_the_fixes_about_once_a_second():
    rec, out = _run()
    fused = [p for p in out.poses if p.source == "fused"]
    steps = [p for p in fused if p.trigger == "step"]
    first_step = min(p.t_ns for p in steps)
    before = [p for p in fused if p.t_ns < first_step]
    assert before and before[0].trigger == "init"
    assert {p.trigger for p in before[1:]} == {"uwb"}
    gaps = np.diff([p.t_ns for p in before]) / NS
    assert gaps.min() >= 1.0 - 1e-9 and gaps.max() < 1.5  # at most once a second, no holes
    assert (first_step - before[0].t_ns) / NS > 10  # the standstill is drawn throughout
    # ... where the worker stands, as well as the fixes say
    tx, ty, _ = rec.truth_at(np.array([p.t_ns for p in before], dtype=np.int64))
    err = np.hypot(np.array([p.x for p in before]) - tx, np.array([p.y for p in before]) - ty)
    assert float(np.median(err)) < 0.5
    assert all(p.activity == "still" for p in before if p.t_ns < first_step - 2 * NS)


def test_walking_draws_at_steps_only_and_the_track_csv_rows_are_the_steps():
    rec, out = _run()
    fused = sorted((p for p in out.poses if p.source == "fused"), key=lambda p: p.t_ns)
    last_step = None
    for p in fused:
        if p.trigger == "step":
            last_step = p.t_ns
        elif p.trigger == "uwb" and last_step is not None:
            assert p.t_ns - last_step >= NS  # never within a second of a step
    steps = [p.t_ns for p in fused if p.trigger == "step"]
    mid = [p for p in fused if p.trigger != "step" and steps[0] < p.t_ns < steps[-1]]
    assert sum(p.activity == "still" for p in mid) >= 5  # the stop halfway is drawn
    assert len(mid) < 0.3 * len(steps)
    # The same filter: the per-step poses are those of a run that draws at steps only.
    _, ref = _run(TrackerSettings(fused_pose_between_steps_s=0.0))
    assert repr([p for p in out.poses if p.trigger == "step"]) == repr(
        [p for p in ref.poses if p.trigger == "step"]
    )
    assert not [p for p in ref.poses if p.source == "fused" and p.trigger != "step"]
