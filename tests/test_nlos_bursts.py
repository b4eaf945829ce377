"""NLOS bursts (issue 9: never worse than the fixes, and never pulled off a good PDR by fixes that
all move one way for a few seconds): a rack or a body between the tag and the anchors moves every
fix of a stretch, and the guard must not take that for a PDR gone wrong."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from loggers import sim
from server.cli import bench_realphones as rb
from server.cli.bench_scenarios import poses_of
from tracker.person import run_tracker
from tracker.settings import TrackerSettings
from tracker.types import UwbFixes


@lru_cache(maxsize=1)
def _walk_with_bursts() -> tuple[sim.Recording, UwbFixes]:
    """The paper loop (seed 0) with 10 % of its time in 3 s bursts that move its fixes 3 m."""
    rec = sim.simulate(sim.SCENARIOS["paper_loop"](0), 0)
    f = rec.fixes
    tf = (np.asarray(f.t_ns) - f.t_ns[0]) / 1e9
    xy = rb.nlos_bursts(tf, np.column_stack([f.x, f.y]), 0.1, 3.0, 3.0, seed=0)
    return rec, UwbFixes(f.t_ns, xy[:, 0], xy[:, 1], f.z, f.quality)


def _errors(
    rec: sim.Recording, fixes: UwbFixes, settings: TrackerSettings | None
) -> tuple[float, float, int]:
    out = run_tracker(rec.imu.values(), fixes=fixes, settings=settings)
    t, xy, _ = poses_of(out, "fused")
    tr = rec.truth
    e = np.hypot(xy[:, 0] - np.interp(t, tr.t_ns, tr.x), xy[:, 1] - np.interp(t, tr.t_ns, tr.y))
    return float(e.mean()), float(np.percentile(e, 95)), sum(1 for ev in out.events if ev.event == "guard")


def test_the_fused_track_stays_on_its_pdr_through_nlos_bursts():
    rec, fixes = _walk_with_bursts()
    mean, p95, guards = _errors(rec, fixes, None)
    assert mean < 0.3 and p95 < 1.0, (mean, p95)  # 0.16 m and 0.40 m
    assert guards == 0
    # Acting after guard_s on every run, as before, the guard followed each burst in and out.
    old_mean, old_p95, old_guards = _errors(
        rec, fixes, TrackerSettings(guard_jump_s=TrackerSettings().guard_s)
    )
    assert old_p95 > 2.0 and old_guards >= 3, (old_mean, old_p95, old_guards)  # 0.61 m, 3.4 m, 5
