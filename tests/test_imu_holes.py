"""IMU holes (a logging app paused, a batch lost) while the fixes go on: the heading is taken for
lost past ``heading_lost_sigma`` and re-acquired from the walk; meanwhile the position moves along
the last heading (the UWB course that needs steps in its window: tests/test_uwb_course.py)."""

from __future__ import annotations

import math

import numpy as np

from loggers import sim
from tracker import accuracy, step_update
from tracker.feeding import feed_all, feed_windows, offline_order, windows
from tracker.person import PersonTracker
from tracker.settings import TrackerSettings
from tracker.types import ImuChunk

NS = 1_000_000_000


def _track_with_hole(rec, hole_s: tuple[float, float], settings: TrackerSettings | None = None):
    """Track ``rec`` live with every phone sensor cut over [hole_s) (s from the walk's start)."""
    t0 = int(rec.truth.t_ns[0])
    lo, hi = t0 + int(hole_s[0] * NS), t0 + int(hole_s[1] * NS)

    def cut():
        for item in rec.stream(0.25, fixes=True, ranges=False):
            if isinstance(item, ImuChunk):
                keep = (item.t_ns < lo) | (item.t_ns >= hi)
                if not keep.any():
                    continue
                item = ImuChunk(item.sensor, item.t_ns[keep], item.xyz[keep])
            yield item

    out = feed_all(PersonTracker(settings, rec.site), cut())
    return out.poses, out.events


def _fused_error(rec, poses, after_ns: int, before_ns: int) -> float:
    p = [x for x in poses if x.source == "fused" and after_ns <= x.t_ns < before_ns]
    t = np.array([x.t_ns for x in p])
    xy = np.array([[x.x, x.y] for x in p])
    e = accuracy.error_vs_time(t, xy, rec.truth.t_ns, np.stack([rec.truth.x, rec.truth.y], 1))
    return float(np.nanmean(e))


def _walk_1hz():
    """The paper's loop, belt-worn, with 1 Hz fixes (too sparse to give the heading back at once:
    the walk's shape and the UWB course do)."""
    return sim.simulate(sim.SCENARIOS["paper_loop"](0).with_uwb(rate_hz=1.0), 0)


def test_a_hole_in_the_walk_loses_the_heading_and_the_walk_gives_it_back():
    rec = _walk_1hz()
    poses, events = _track_with_hole(rec, (60.0, 63.0))
    t0 = int(rec.truth.t_ns[0])
    # (the simulator's phone has holes of its own: the one cut here, and it is judged at its end)
    lost = [e for e in events if e.event == "heading_lost" and 60 * NS <= e.t_ns - t0 <= 66 * NS]
    assert len(lost) == 1
    assert float(lost[0].value) > TrackerSettings().heading_lost_sigma
    again = [e for e in events if e.event == "heading_init" and e.t_ns > lost[0].t_ns]
    assert again and again[0].t_ns - lost[0].t_ns < 15 * NS  # a few metres of walking
    # After the heading is back, the track is as good as before the hole.
    before = _fused_error(rec, poses, t0 + 45 * NS, t0 + 60 * NS)
    after = _fused_error(rec, poses, again[0].t_ns + 5 * NS, again[0].t_ns + 45 * NS)
    assert after < 1.5 * before + 0.05


def test_a_short_hole_keeps_the_heading():
    """A hole that leaves σ_θ under the bound (0.3 s at ``no_imu_heading_noise``, 0.57 rad/√s) is
    bridged by the EKF: nothing is lost."""
    rec = _walk_1hz()
    _, events = _track_with_hole(rec, (60.0, 60.3))
    t0 = int(rec.truth.t_ns[0])
    assert not [e for e in events if e.event == "heading_lost" and 60 * NS <= e.t_ns - t0 <= 66 * NS]


def test_while_lost_the_position_moves_along_the_last_heading_and_diffuses():
    x = np.array([1.0, 2.0, 0.5])
    P = np.diag([0.1, 0.1, np.pi**2])
    ds, dth = 0.7, 0.2
    xn, Pn = step_update.predict(x, P, False, ds, dth, 0.05, 0.01, 0.0, directed=True)
    thm = 0.5 + 0.5 * dth
    assert np.allclose(xn[:2], [1.0 + ds * math.cos(thm), 2.0 + ds * math.sin(thm)])
    assert math.isclose(xn[2], 0.5 + dth)
    still, Ps = step_update.predict(x, P, False, ds, dth, 0.05, 0.01, 0.0)
    assert np.allclose(still[:2], x[:2])  # a heading never known: how far, not where
    assert np.allclose(Pn, Ps) and Pn[0, 0] >= P[0, 0] + ds**2 - 1e-12


def test_a_lost_heading_is_the_same_live_in_any_messages_and_offline():
    """The simulated hand-held walk whose phone has a hole of its own that loses the heading: the
    same poses, to the bit, live in 0.25 s and 1 s messages and in the offline windows."""
    from loggers.sim.scenarios import handheld_sparse

    rec = sim.simulate(handheld_sparse(0), 0)
    outs = [feed_all(PersonTracker(None, rec.site), rec.stream(c, fixes=True)) for c in (0.25, 1.0)]
    imu = [it for it in rec.stream(1.0, fixes=False) if isinstance(it, ImuChunk)]
    outs.append(feed_windows(PersonTracker(None, rec.site), windows(offline_order(imu, rec.fixes))))
    lost = [sum(e.event == "heading_lost" for e in o.events) for o in outs]
    assert lost[0] >= 1 and len(set(lost)) == 1
    tracks = [np.array([(p.t_ns, p.x, p.y, p.heading) for p in o.poses if p.source == "fused"]) for o in outs]
    assert all(np.array_equal(t, tracks[0], equal_nan=True) for t in tracks[1:])


def test_what_a_hole_leaves_of_the_heading_does_not_depend_on_how_often_it_is_predicted():
    """σ_θ² over a hole is the same in one prediction or in the many that 10 Hz fixes and steps
    make (a rate per prediction left a 2 s hole 0.7 rad with 1 Hz fixes and 0.2 with 10 Hz)."""
    S = TrackerSettings()
    one = step_update.heading_sigma(2.0, False, 1.0, S) ** 2
    many = sum(step_update.heading_sigma(0.05, False, 1.0, S) ** 2 for _ in range(40))
    assert math.isclose(one, many) and math.isclose(math.sqrt(one), S.no_imu_heading_noise * math.sqrt(2.0))
    assert math.sqrt(one) > S.heading_lost_sigma  # a 2 s hole loses the heading at any fix rate


def test_with_dense_fixes_a_lost_heading_comes_back_from_their_course():
    """10 Hz fixes: the heading lost in a 3 s hole is back at once from the last fixes' direction
    (``lost_heading_from_fixes``), where the walk's shape and the UWB course take seconds."""
    rec = sim.simulate(sim.SCENARIOS["paper_loop"](0), 0)
    t0 = int(rec.truth.t_ns[0])
    delays = {}
    for on in (True, False):
        _, events = _track_with_hole(rec, (60.0, 63.0), TrackerSettings().replace(lost_heading_from_fixes=on))
        lost = [e for e in events if e.event == "heading_lost" and 60 * NS <= e.t_ns - t0 <= 66 * NS]
        assert len(lost) == 1
        back = [e for e in events if e.event == "heading_init" and e.t_ns > lost[0].t_ns]
        delays[on] = (back[0].t_ns - lost[0].t_ns) / NS
    assert delays[True] < 1.0 < 2.0 < delays[False], delays  # 0.6 s against 2.9 s
