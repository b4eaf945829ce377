"""PersonTracker: the whole pipeline on simulated walks and real Oxford traces."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from loggers import sim
from tracker import accuracy
from tracker.person import PersonTracker, run_tracker
from tracker.types import ImuChunk, UwbFixes

OXFORD = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "oxford-step-counter"


@lru_cache(maxsize=4)
def _rec(name: str = "paper_line", seed: int = 0):
    return sim.simulate(sim.SCENARIOS[name](seed), seed)


def _run(rec, chunk_s=0.25, fixes=None, ranges=False, settings=None):
    tr = PersonTracker(settings, rec.site)
    out = []
    for item in rec.stream(chunk_s, fixes=not ranges, ranges=ranges):
        if isinstance(item, ImuChunk):
            tr.feed_imu(item)
        elif isinstance(item, UwbFixes):
            tr.feed_uwb_fixes(item if fixes is None else fixes(item))
        else:
            tr.feed_uwb_ranges(item)
        out.append(tr.drain())
    tr.finish()
    out.append(tr.drain())
    poses = [p for o in out for p in o.poses]
    return tr, poses, [s for o in out for s in o.steps], [e for o in out for e in o.events]


def _mean_error(rec, poses, source):
    P = [p for p in poses if p.source == source]
    t = np.array([p.t_ns for p in P])
    xy = np.array([[p.x, p.y] for p in P])
    e = accuracy.error_vs_time(t, xy, rec.truth.t_ns, np.stack([rec.truth.x, rec.truth.y], 1))
    return float(np.nanmean(e))


def test_fused_beats_uwb_only_and_pdr_only_on_a_simulated_walk():
    rec = _rec()
    tr, poses, steps, _ = _run(rec)
    fused, uwb, pdr = (_mean_error(rec, poses, s) for s in ("fused", "uwb", "pdr"))
    assert fused < 0.9 * uwb
    assert fused < pdr
    assert len(steps) > 0.7 * rec.truth.step_count


def test_step_lengths_converge_without_body_information():
    rec = _rec("paper_loop")
    tr, poses, steps, events = _run(rec)
    assert any(e.event == "beta" for e in events)
    # Match detected steps to true steps by time; compare the second half (β learned by then).
    tm = (rec.truth.steps.t_start_ns + rec.truth.steps.t_end_ns) // 2
    late = steps[len(steps) // 2 :]
    err = []
    for s in late:
        j = int(np.argmin(np.abs(tm - (s.t_start_ns + s.t_end_ns) // 2)))
        err.append(s.length_m / rec.truth.steps.length_m[j] - 1)
    assert abs(np.median(err)) < 0.12


def test_a_uwb_outlier_is_gated():
    rec = _rec()
    t_mid = rec.fixes.t_ns[len(rec.fixes) // 2]

    def corrupt(f: UwbFixes) -> UwbFixes:
        x = f.x.copy()
        x[f.t_ns == t_mid] += 5.0
        return UwbFixes(f.t_ns, x, f.y, f.z, f.quality)

    tr, poses, _, events = _run(rec, fixes=corrupt)
    gated = [e for e in events if e.event == "uwb_gated"]
    assert any(abs(e.t_ns - (t_mid - tr.clock_offset_ns)) < 1e6 for e in gated)
    # The fused track does not jump toward it.
    fused = [p for p in poses if p.source == "fused"]
    t = np.array([p.t_ns for p in fused])
    i = int(np.searchsorted(t, t_mid))
    truth_x = np.interp(t[i], rec.truth.t_ns, rec.truth.x)
    assert abs(fused[i].x - truth_x) < 1.5


def test_raw_ranges_alone_track_the_walker():
    rec = _rec()
    tr, poses, _, _ = _run(rec, ranges=True)
    assert tr.counters["ranges"] > 1000
    assert _mean_error(rec, poses, "fused") < 0.5


def test_a_phone_that_stops_still_gives_uwb_only_positions():
    rec = _rec()
    tr = PersonTracker(None, rec.site)
    cut = rec.t_start_ns + int(30e9)
    for item in rec.stream(0.25):
        if isinstance(item, ImuChunk):
            if item.t_ns[0] < cut:
                tr.feed_imu(item)
        else:
            tr.feed_uwb_fixes(item)
    out = tr.drain()
    late_uwb = [p for p in out.poses if p.source == "uwb" and p.t_ns > cut + 5e9]
    assert len(late_uwb) > 100
    snap = tr.snapshot()
    assert snap.t_ns is not None and snap.t_ns > cut + 20e9


def test_nan_samples_are_dropped_and_counted():
    rec = _rec()
    tr = PersonTracker(None, rec.site)
    for k, item in enumerate(rec.stream(0.25)):
        if isinstance(item, ImuChunk):
            xyz = item.xyz.copy()
            if k % 10 == 0:
                xyz[0] = np.nan
            tr.feed_imu(ImuChunk(item.sensor, item.t_ns, xyz))
        else:
            tr.feed_uwb_fixes(item)
    tr.finish()
    assert tr.counters["imu_dropped_nonfinite"] > 10
    assert tr.counters["steps"] > 0.7 * rec.truth.step_count


def _run_windows(rec, chunk_s):
    """Feed window by window, UWB before the phone data of the same window (a UWB master that is
    ahead of the phone: the tracker holds it), draining after each window like the server."""
    tr = PersonTracker(None, rec.site)
    windows: list[list] = [[]]
    for item in rec.stream(chunk_s):
        if isinstance(item, ImuChunk) and windows[-1] and not isinstance(windows[-1][-1], ImuChunk):
            windows.append([])
        windows[-1].append(item)
    poses, steps = [], []
    for w in windows:
        for item in sorted(w, key=lambda it: isinstance(it, ImuChunk)):
            if isinstance(item, ImuChunk):
                tr.feed_imu(item)
            else:
                tr.feed_uwb_fixes(item)
        o = tr.drain()
        poses += o.poses
        steps += o.steps
    tr.finish()
    o = tr.drain()
    return tr, poses + o.poses, steps + o.steps, []


@lru_cache(maxsize=1)
def _short_gap_rec():
    # Phone gaps shorter than imu_absent_s: a longer one makes the tracker go UWB-only, and when
    # it notices depends on when data arrives.
    sc = sim.paper_line(0).with_phone(gap_s=(0.2, 1.0))
    return sim.simulate(sc, 0)


@lru_cache(maxsize=1)
def _reference_run():
    return _run_windows(_short_gap_rec(), 0.25)


@settings(max_examples=4, deadline=None)
@given(st.sampled_from([0.05, 0.13, 0.5, 1.0, 2.0]))
def test_chunking_does_not_change_results(chunk_s):
    rec = _short_gap_rec()
    _, p1, s1, _ = _reference_run()
    _, p2, s2, _ = _run_windows(rec, chunk_s)
    assert [s.t_end_ns for s in s1] == [s.t_end_ns for s in s2]
    f1 = np.array([[p.x, p.y] for p in p1 if p.source == "fused"])
    f2 = np.array([[p.x, p.y] for p in p2 if p.source == "fused"])
    assert f1.shape == f2.shape
    # Equal up to floating-point summation order (well under a millimetre).
    assert np.allclose(f1, f2, atol=1e-4)


def test_covariance_of_every_pose_is_symmetric_positive_definite():
    rec = _rec()
    _, poses, _, _ = _run(rec)
    for p in poses:
        if p.source == "uwb":
            continue
        assert np.allclose(p.cov, p.cov.T, atol=1e-9)
        assert np.all(np.linalg.eigvalsh(p.cov) > 0)


def test_split_gravity_and_any_mounting_are_handled():
    sc = sim.paper_line(2, mount="pocket").with_phone(gravity_mode="split")
    rec = sim.simulate(sc, 2)
    assert "gravity" in rec.imu
    tr, poses, steps, _ = _run(rec)
    assert len(steps) > 0.7 * rec.truth.step_count
    assert _mean_error(rec, poses, "fused") < _mean_error(rec, poses, "uwb")


def test_oxford_accelerometer_only_trace_yields_its_steps():
    f = sorted(OXFORD.glob("user1_armband_*.csv"))
    if not f:
        import pytest

        pytest.skip("Oxford data not present")
    d = np.loadtxt(f[0], delimiter=",")
    t = d[:, 0].astype(np.int64)
    chunks = [
        ImuChunk("totalacceleration", t[i : i + 100], d[i : i + 100, 1:4]) for i in range(0, len(t), 100)
    ]
    out = run_tracker(chunks)
    truth = int(d[-1, 5] - d[0, 5])
    assert abs(len(out.steps) - truth) / truth < 0.05
    assert len(out.by_source("pdr")) == len(out.steps)


def test_one_hertz_uwb_still_gives_the_heading_and_a_fused_track():
    sc = sim.paper_loop(1, mount="hand").with_uwb(rate_hz=1.0)
    rec = sim.simulate(sc, 1)
    tr, poses, _, events = _run(rec)
    assert any(e.event == "heading_init" for e in events)
    assert _mean_error(rec, poses, "fused") < 0.5
    assert _mean_error(rec, poses, "fused") < _mean_error(rec, poses, "pdr")


def test_a_gross_clock_prior_is_kept_for_the_whole_walk():
    # The server gives a tracker the offset of a clock not synchronised at all (>= 30 s). The
    # clock learner (off by default) bounds what it learns around that prior; it had clipped the
    # offset itself to ±clock_offset_max_s at the first fix while walking, throwing the prior away.
    rec = _rec("paper_loop", 0)
    shift = 90 * 1_000_000_000
    f = rec.fixes
    tr = PersonTracker(site=rec.site, clock_offset_ns=shift)
    from tracker.feeding import feed_windows, offline_order, windows

    late = UwbFixes(f.t_ns + shift, f.x, f.y, f.z, f.quality)
    out = feed_windows(tr, windows(offline_order(rec.imu_chunks(), late, None, shift), clock_offset_ns=shift))
    assert tr.clock_offset_ns == shift
    ref = run_tracker(rec.imu_chunks(), fixes=rec.fixes, site=rec.site)
    a = np.array([[p.x, p.y] for p in out.poses if p.source == "fused"])
    b = np.array([[p.x, p.y] for p in ref.poses if p.source == "fused"])
    assert len(a) == len(b) > 50
    assert float(np.max(np.hypot(*(a - b).T))) < 1e-6
    # run_tracker orders the master's data by the phone's clock through the prior too
    c = run_tracker(rec.imu_chunks(), fixes=late, site=rec.site, clock_offset_ns=shift)
    assert repr(c.poses) == repr(out.poses)
