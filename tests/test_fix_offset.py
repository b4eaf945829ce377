"""Where the fixes sit on the walker's body is learned while walking (tracker/fix_offset.py), and a
filter lost in heading is found again by the guard (tracker/fix_update.run_spread)."""

from __future__ import annotations

import math

import numpy as np

from loggers import sim
from server.cli.bench_scenarios import make_scenario, position_errors
from tracker.fix_offset import FixOffset, pair_regressors
from tracker.fix_update import run_spread
from tracker.person import PersonTracker
from tracker.settings import TrackerSettings

NS = 1_000_000_000


def _walk(
    offset_along: float,
    seed: int = 0,
    sigma: float = 0.3,
    rate: float = 10.0,
    seconds: float = 240.0,
    decorrelation_s: float | None = None,
):
    """A walk at 1.2 m/s turning 90° every 6 s, fed to a FixOffset as fixes that sit
    ``offset_along`` m along the walk from the body (negative: behind) with white noise ``sigma``;
    decorrelation_s as the tracker passes it (None: weigh the pairs by their span)."""
    s = TrackerSettings()
    fo = FixOffset(s)
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, seconds, 1.0 / rate)
    th = (np.floor(t / 6.0) % 4) * (np.pi / 2)
    v = 1.2 * np.stack([np.cos(th), np.sin(th)], axis=1)
    p = np.vstack([[0.0, 0.0], np.cumsum(v[:-1] / rate, axis=0)])
    z = p + offset_along * np.stack([np.cos(th), np.sin(th)], axis=1) + rng.normal(0, sigma, p.shape)
    for k in range(len(t)):
        fo.add_fix(
            int(t[k] * NS),
            float(z[k, 0]),
            float(z[k, 1]),
            float(th[k]),
            float(p[k, 0]),
            float(p[k, 1]),
            decorrelation_s=decorrelation_s,
        )
    return fo


def test_a_pair_on_a_straight_walk_says_nothing_about_the_offset():
    g1, g2 = pair_regressors(0.3, 0.3, (1.2, 0.0))
    assert g1 == 0 and g2 == complex(1.2, 0.0)


def test_fixes_trailing_the_walker_are_learned_from_the_turns():
    fo = _walk(-0.35)
    assert abs(fo.along_m - (-0.35)) < 0.05
    assert fo.cross_m == 0.0  # the cross-track component is not applied by default


def test_white_fixes_weigh_each_pair_fully_and_teach_the_offset_at_the_first_turn():
    # 10 s of 10 Hz fixes, one turn. Pairs that share no fix are independent when the errors are
    # white (decorrelation 0); weighed by their span (None, as before), or when the errors'
    # correlation spans the pair (over 0.5 s), one pair's worth per second: the prior holds b back.
    def mean_after_one_turn(d: float | None) -> float:
        return float(
            np.mean([_walk(-0.35, seed=k, seconds=10.0, decorrelation_s=d).along_m for k in range(8)])
        )

    white, unknown, correlated = (mean_after_one_turn(d) for d in (0.0, None, 1.0))
    assert abs(white + 0.35) < 0.05
    assert unknown > -0.25 and correlated == unknown
    assert abs(_walk(-0.35, decorrelation_s=0.0).along_m + 0.35) < 0.05  # and right at the end


def test_fixes_on_the_body_leave_the_offset_at_its_prior():
    fo = _walk(0.0)
    assert abs(fo.along_m) < 0.05


def test_an_offset_ahead_of_the_walker_is_clipped_to_the_physical_range():
    fo = _walk(+0.4)
    assert fo.along_m <= TrackerSettings().fix_offset_max_ahead_m


def test_the_correction_moves_a_fix_forward_by_what_it_trails():
    fo = _walk(-0.35)
    dx, dy = fo.correction(math.pi / 2)
    assert abs(dx) < 1e-9 and abs(dy - 0.35) < 0.05


def test_nlos_outliers_do_not_move_the_offset():
    s = TrackerSettings()
    clean = _walk(-0.3, seed=1)
    fo = FixOffset(s)
    rng = np.random.default_rng(1)
    rate, seconds = 10.0, 240.0
    t = np.arange(0.0, seconds, 1.0 / rate)
    th = (np.floor(t / 6.0) % 4) * (np.pi / 2)
    v = 1.2 * np.stack([np.cos(th), np.sin(th)], axis=1)
    p = np.vstack([[0.0, 0.0], np.cumsum(v[:-1] / rate, axis=0)])
    z = p - 0.3 * np.stack([np.cos(th), np.sin(th)], axis=1) + rng.normal(0, 0.3, p.shape)
    bad = rng.random(len(t)) < 0.05
    ang = rng.uniform(0, 2 * np.pi, len(t))
    z[bad] += 4.0 * np.stack([np.cos(ang[bad]), np.sin(ang[bad])], axis=1)
    for k in range(len(t)):
        fo.add_fix(
            int(t[k] * NS), float(z[k, 0]), float(z[k, 1]), float(th[k]), float(p[k, 0]), float(p[k, 1])
        )
    assert abs(fo.along_m - clean.along_m) < 0.08


def test_lagging_fixes_are_learned_and_the_fused_track_improves():
    """The simulator's lagging fixes (0.2 s master latency): the learned offset puts the fixes
    behind the walker, and the fused track is closer to the truth than without learning."""
    rec = sim.simulate(make_scenario("lagging_fixes", 0), 0)
    errs = {}
    for learn in (False, True):
        tr = PersonTracker(TrackerSettings(fix_offset_learn=learn), rec.site)
        out = rec.feed(tr, chunk_s=0.25, fixes=True, ranges=False)
        errs[learn] = float(np.mean(position_errors(rec, out)["time"]["fused"]))
        if learn:
            assert tr.offset.along_m < -0.15
            assert any(e.event == "fix_offset" for e in out.events)
    assert errs[True] < 0.85 * errs[False]


def test_a_pairs_turn_is_the_gyroscopes_not_the_fused_headings_that_the_fixes_bend():
    """``fix_offset_gyro_turn``: a hand-held walk whose fixes are 0.6 s late. The fused heading
    turns late with the fixes at every corner, and an offset learned against its turn stays small;
    against the gyroscope's turn it comes out nearer the lag's −v·τ, and the track is better."""
    sc = sim.SCENARIOS["handheld_loop"](0).with_uwb(fix_lag_s=0.6)
    rec = sim.simulate(sc, 0)
    errs, along = {}, {}
    for gyro_turn in (False, True):
        tr = PersonTracker(TrackerSettings(fix_offset_gyro_turn=gyro_turn), rec.site)
        out = rec.feed(tr, chunk_s=0.25, fixes=True, ranges=False)
        errs[gyro_turn] = float(np.mean(position_errors(rec, out)["time"]["fused"]))
        along[gyro_turn] = tr.offset.along_m
    assert TrackerSettings().fix_offset_gyro_turn
    assert along[True] < along[False] - 0.15
    assert errs[True] < 0.85 * errs[False]


def test_a_drifting_run_of_good_fixes_is_consistent_and_scattered_nlos_is_not():
    t = np.arange(10, dtype=float) * 1e8
    drift = np.stack([0.5 + 1.2 * t / 1e9, 0.1 * t / 1e9], axis=1)  # a heading error at walking speed
    rng = np.random.default_rng(0)
    noisy = drift + rng.normal(0, 0.1, drift.shape)
    scattered = rng.uniform(-4, 4, drift.shape)
    assert run_spread(t, noisy) < 0.2
    assert run_spread(t, scattered) > 1.5


def test_a_first_fix_far_off_does_not_leave_the_filter_lost():
    """An NLOS first fix sets the start 5 m off and the heading from it goes wrong; the guard must
    find the walker again within seconds, not after the walk (the run of good fixes drifts: a mean
    alone called it scattered)."""
    from dataclasses import replace

    rec = sim.simulate(make_scenario("paper_loop", 0), 0)
    x = rec.fixes.x.copy()
    x[:3] += 5.0
    rec = replace(rec, fixes=replace(rec.fixes, x=x))
    out = rec.feed(PersonTracker(None, rec.site), chunk_s=0.25, fixes=True, ranges=False)
    fused = [p for p in out.poses if p.source == "fused"]
    t = np.array([p.t_ns for p in fused])
    late = t > rec.t_start_ns + 20 * NS
    tx, ty, _ = rec.truth_at(t[late])
    err = np.hypot(np.array([p.x for p in fused])[late] - tx, np.array([p.y for p in fused])[late] - ty)
    assert float(np.max(err)) < 1.0


def test_before_the_heading_is_known_the_fix_noise_comes_from_second_differences():
    """A walker at 1.2 m/s with 10 Hz fixes of 0.3 m: the noise is learned without a heading (the
    PDR's displacement has no direction yet), and not at all from 1 Hz fixes (the walker's own
    acceleration would count)."""
    from tracker.fix_update import FixNoise, learn_fix_noise

    s = TrackerSettings()
    rng = np.random.default_rng(3)
    for rate, expect in ((10.0, 0.3), (1.0, None)):
        st, sig = FixNoise.new(s), None
        for k in range(80):
            t = k / rate
            x, y = 1.2 * t + rng.normal(0, 0.3), 0.5 + rng.normal(0, 0.3)
            out = learn_fix_noise(st, int(t * NS), x, y, False, s)
            sig = out if out is not None else sig
        if expect is None:
            assert sig is None
        else:
            assert sig is not None and abs(sig - expect) < 0.06
