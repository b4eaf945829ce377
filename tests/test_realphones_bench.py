"""The real-phone bench protocol (issue 9): waypoints to metres, fixes from the polyline, skipping."""

from __future__ import annotations

import math

import numpy as np

from server.cli import bench_realphones as rb


def test_waypoints_become_metres_east_and_north_of_the_first():
    lat0, lon0 = 49.4613, 11.1109
    d = 1.0 / 6_371_000.0  # one metre of latitude, in radians
    xy = rb.local_waypoints(
        [lat0, lat0 + math.degrees(10 * d), lat0], [lon0, lon0, lon0 + math.degrees(10 * d)]
    )
    assert np.allclose(xy[0], [0, 0])
    assert np.allclose(xy[1], [0, 10], atol=1e-6)
    assert np.allclose(xy[2], [10 * math.cos(math.radians(lat0)), 0], atol=1e-6)


def test_fixes_follow_the_waypoint_polyline_linearly_in_time():
    t = np.array([0.0, 10.0, 20.0])
    xy = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 5.0]])
    tf, f = rb.synthesise_fixes(t, xy, 1.0, 0.0)
    assert len(tf) == 20 and tf[0] == 0.0
    assert np.allclose(f[5], [5.0, 0.0]) and np.allclose(f[15], [10.0, 2.5])


def test_outliers_are_the_given_share_and_moved_two_to_five_metres():
    t = np.array([0.0, 1000.0])
    xy = np.zeros((2, 2))
    _, clean = rb.synthesise_fixes(t, xy, 10.0, 0.3)
    _, f = rb.synthesise_fixes(t, xy, 10.0, 0.3, outliers=0.05)
    moved = np.hypot(*(f - clean).T)
    share = float(np.mean(moved > 1e-3))
    assert 0.04 < share < 0.06
    assert moved[moved > 1e-3].min() >= 2.0 - 1e-3 and moved.max() <= 5.0 + 1e-3


def test_the_same_seed_gives_the_same_fixes():
    t = np.array([0.0, 30.0])
    xy = np.array([[0.0, 0.0], [20.0, 0.0]])
    assert np.array_equal(rb.synthesise_fixes(t, xy, 1.0, 1.0)[1], rb.synthesise_fixes(t, xy, 1.0, 1.0)[1])


def test_without_a_source_the_bench_says_so_and_skips(monkeypatch):
    monkeypatch.delenv(rb.ENV_VAR, raising=False)
    fig = rb.realphones_figures(rb.source_from(None))
    assert "missing" in fig and rb.ENV_VAR in fig["missing"]


def test_the_environment_variable_names_the_source(monkeypatch):
    monkeypatch.setenv(rb.ENV_VAR, "/somewhere")
    assert rb.source_from(None) == "/somewhere"
    assert rb.source_from("/given") == "/given"


def test_nis_figures_count_the_band_and_the_gated():
    from tracker.types import Innovation, TrackerOutput

    out = TrackerOutput(
        nis=[Innovation(0, 0.01, 2, True), Innovation(1, 1.0, 2, True), Innovation(2, 20.0, 2, False)]
    )
    mean, band, gated = rb.nis_figures(out)
    assert math.isclose(mean, 21.01 / 3)
    assert math.isclose(band, 1 / 3)
    assert gated == 1


def test_the_noise_seed_reaches_the_fixes_of_a_walk():
    """``--seed``: another draw of the fix noise on the same walk (the default is the scorer's)."""
    from pathlib import Path

    text = (Path(__file__).parent / "fixtures" / "getsensordata.txt").read_bytes()
    a, b = rb.run_walk(text, "w", 10.0, 0.3), rb.run_walk(text, "w", 10.0, 0.3, seed=rb.SEED)
    c = rb.run_walk(text, "w", 10.0, 0.3, seed=rb.SEED + 1)
    assert a is not None and b is not None and c is not None
    assert a.fixes_m == b.fixes_m and a.fused_m == b.fused_m
    assert c.fixes_m != a.fixes_m


def test_a_clock_shift_stamps_the_fixes_late(monkeypatch):
    """``--clock-shift``: the fixes as a master whose clock is off would stamp them (the fixes
    alone are still scored at their true times)."""
    from pathlib import Path

    import tracker.person

    seen = []
    real = tracker.person.run_tracker

    def spy(chunks, fixes=None, **kw):
        seen.append(np.asarray(fixes.t_ns))
        return real(chunks, fixes=fixes, **kw)

    monkeypatch.setattr(tracker.person, "run_tracker", spy)
    text = (Path(__file__).parent / "fixtures" / "getsensordata.txt").read_bytes()
    a, b = rb.run_walk(text, "w", 10.0, 0.3), rb.run_walk(text, "w", 10.0, 0.3, shift_s=0.0)
    c = rb.run_walk(text, "w", 10.0, 0.3, shift_s=3.0)
    assert a == b and c is not None
    assert np.all(np.abs(seen[2] - seen[0] - 3 * rb.NS_PER_S) <= 1)


def test_a_sensor_left_out_never_reaches_the_tracker(monkeypatch):
    """``--without gyroscope``: the walk as a phone without one would log it."""
    from pathlib import Path

    import tracker.person

    seen = []
    real = tracker.person.run_tracker

    def spy(chunks, fixes=None, **kw):
        chunks = list(chunks)
        seen.append({c.sensor for c in chunks})
        return real(chunks, fixes=fixes, **kw)

    monkeypatch.setattr(tracker.person, "run_tracker", spy)
    text = (Path(__file__).parent / "fixtures" / "getsensordata.txt").read_bytes()
    a = rb.run_walk(text, "w", 10.0, 0.3)
    b = rb.run_walk(text, "w", 10.0, 0.3, without=("gyroscope",))
    assert a is not None and b is not None
    assert "gyroscope" in seen[0] and seen[1] == seen[0] - {"gyroscope"}


def test_imu_holes_cut_every_sensor_at_the_same_times_and_keep_the_rest():
    from tracker.types import ImuChunk

    t0 = 1_000 * rb.NS_PER_S
    t = t0 + np.arange(0, 100 * rb.NS_PER_S, rb.NS_PER_S // 50)  # 100 s at 50 Hz
    acc = ImuChunk("totalacceleration", t, np.ones((len(t), 3)))
    gyro = ImuChunk("gyroscope", t[::2], np.zeros((len(t[::2]), 3)))
    a, g = rb.imu_holes([acc, gyro], t0, 40.0, 2.0)
    s = (a.t_ns - t0) / rb.NS_PER_S
    # holes at 20-22 s and 60-62 s: 2 s of 50 Hz each, the rest untouched
    assert len(a) == len(acc) - 2 * 100
    assert not np.any(((s >= 20) & (s < 22)) | ((s >= 60) & (s < 62)))
    assert np.any((s >= 19.9) & (s < 20)) and np.any((s >= 22) & (s < 22.1))
    assert np.array_equal(a.xyz, np.ones((len(a), 3)))
    sg = (g.t_ns - t0) / rb.NS_PER_S
    assert not np.any((sg >= 20) & (sg < 22)) and len(g) == len(gyro) - 2 * 50


def test_a_setting_of_ones_own_names_its_fixes_and_refuses_nonsense():
    import pytest

    assert rb.own_setting("0.2,1") == ("0.2 Hz, σ 1 m", 0.2, 1.0, 0.0)
    assert rb.own_setting("10,0.3,0.05") == ("10 Hz, σ 0.3 m, 5 % outliers", 10.0, 0.3, 0.05)
    for bad in ("1", "a,b", "0,1", "1,0", "1,1,1", "1,1,0.1,2", "nan,1"):
        with pytest.raises(ValueError, match="--fixes"):
            rb.own_setting(bad)
    with pytest.raises(SystemExit):
        rb.main(["/nowhere", "--fixes", "1"])


def test_a_phone_turned_keeps_its_vectors_lengths_and_angles():
    """``--rotate``: every sensor's vectors in a frame turned as one, the times as they were."""
    from tracker.types import ImuChunk

    t = np.arange(5, dtype=np.int64) * 10_000_000
    rng = np.random.default_rng(0)
    acc = ImuChunk("totalacceleration", t, rng.normal(size=(5, 3)))
    gyro = ImuChunk("gyroscope", t, rng.normal(size=(5, 3)))
    same = rb.rotate_phone([acc], (0.0, 0.0, 0.0))[0]
    assert np.allclose(same.xyz, acc.xyz) and np.array_equal(same.t_ns, t)
    a, g = rb.rotate_phone([acc, gyro], (37.0, -64.0, 123.0))
    assert np.allclose(np.linalg.norm(a.xyz, axis=1), np.linalg.norm(acc.xyz, axis=1))
    assert np.allclose(np.sum(a.xyz * g.xyz, axis=1), np.sum(acc.xyz * gyro.xyz, axis=1))
    assert not np.allclose(a.xyz, acc.xyz)
    landscape = rb.rotate_phone([ImuChunk("gyroscope", t[:1], np.array([[1.0, 0.0, 0.0]]))], (0, 0, 90))
    assert np.allclose(landscape[0].xyz, [[0.0, 1.0, 0.0]])


def test_nlos_bursts_move_runs_of_fixes_one_way_and_leave_the_rest():
    """``--nlos-bursts``: about the share of the time, each burst's fixes moved by the same
    vector of the given length; the same seed the same bursts."""
    tf = np.arange(0.0, 200.0, 0.1)
    fxy = np.zeros((len(tf), 2))
    out = rb.nlos_bursts(tf, fxy, 0.1, 3.0, 3.0, seed=7)
    moved = np.hypot(out[:, 0], out[:, 1]) > 0
    assert 0.05 < moved.mean() < 0.12  # bursts may overlap
    single = moved & (np.abs(np.hypot(out[:, 0], out[:, 1]) - 3.0) < 1e-2)
    assert single.sum() > 0.5 * moved.sum()
    # a burst is a run: the moved fixes change direction only where a burst starts or ends
    runs = np.flatnonzero(np.diff(moved.astype(int)) == 1)
    assert 4 <= len(runs) <= 7
    assert np.array_equal(out, rb.nlos_bursts(tf, fxy, 0.1, 3.0, 3.0, seed=7))
    assert not np.array_equal(out, rb.nlos_bursts(tf, fxy, 0.1, 3.0, 3.0, seed=8))
    assert np.array_equal(fxy, np.zeros((len(tf), 2)))  # the input untouched


def test_fix_gaps_leave_the_fixes_out_for_the_gap_every_period():
    tf = np.arange(0.0, 100.0, 0.1)
    keep = rb.fix_gaps(tf, 40.0, 10.0)
    gone = tf[~keep]
    assert np.isclose(gone.min(), 20.0) and gone.max() < 70.0 + 1e-9
    assert np.all(((gone >= 20) & (gone < 30)) | ((gone >= 60) & (gone < 70)))
    assert np.isclose((~keep).mean(), 0.2, atol=0.01)


def test_correlated_fix_noise_keeps_its_spread_and_lasts_as_long_as_asked():
    """``--fix-corr``: the same draws made first-order Gauss-Markov, the same σ, the lag-one
    correlation e^{−Δt/τ}; 0 leaves the protocol's white fixes bit for bit."""
    t = np.array([0.0, 4000.0])
    xy = np.zeros((2, 2))
    _, white = rb.synthesise_fixes(t, xy, 10.0, 0.3)
    _, again = rb.synthesise_fixes(t, xy, 10.0, 0.3, corr_s=0.0)
    assert np.array_equal(white, again)
    _, f = rb.synthesise_fixes(t, xy, 10.0, 0.3, corr_s=1.0)
    assert np.allclose(f.std(axis=0), 0.3, rtol=0.05)
    lag1 = np.corrcoef(f[1:, 0], f[:-1, 0])[0, 1]
    assert abs(lag1 - math.exp(-0.1)) < 0.01
    assert abs(np.corrcoef(white[1:, 0], white[:-1, 0])[0, 1]) < 0.02
    assert f[0, 0] == white[0, 0]  # the first error at its stationary spread already


def test_a_gyroscope_scale_error_scales_the_gyroscope_alone():
    from tracker.types import ImuChunk

    t = np.arange(3, dtype=np.int64)
    gyro = ImuChunk("gyroscope", t, np.array([[0.1, -0.2, 0.3]] * 3))
    acc = ImuChunk("accelerometer", t, np.array([[0.0, 0.0, 9.8]] * 3))
    g, a = rb.scale_gyroscope([gyro, acc], 1.05)
    assert np.allclose(g.xyz, gyro.xyz * 1.05) and np.array_equal(g.t_ns, t)
    assert a is acc


def test_fix_drops_lose_about_the_share_asked_and_the_same_ones_for_a_seed():
    tf = np.arange(0.0, 1000.0, 0.1)
    keep = rb.fix_drops(tf, 0.3, seed=5)
    assert 0.67 < keep.mean() < 0.73
    assert np.array_equal(keep, rb.fix_drops(tf, 0.3, seed=5))
    assert not np.array_equal(keep, rb.fix_drops(tf, 0.3, seed=6))
    assert rb.fix_drops(tf, 0.0, seed=5).all()


def test_the_robustness_options_refuse_nonsense():
    import pytest

    for args in (
        ["--rotate", "1,2"],
        ["--rotate", "a,b,c"],
        ["--nlos-bursts", "1,3,3"],
        ["--nlos-bursts", "0.1,0,3"],
        ["--fix-gaps", "10,15"],
        ["--fix-gaps", "nan,1"],
        ["--imu-holes", "2,40"],
        ["--imu-holes", "a,b"],
        ["--fix-corr", "-1"],
        ["--gyro-scale", "0"],
        ["--gyro-scale", "nan"],
        ["--fix-drop", "1"],
        ["--fix-drop", "-0.1"],
    ):
        with pytest.raises(SystemExit):
            rb.main(["/nowhere", *args])


def test_smoothed_scores_the_smoothed_track_beside_the_same_fused_one():
    """``--smoothed``: the smoothed track's figure, the causal one's unchanged."""
    from pathlib import Path

    text = (Path(__file__).parent / "fixtures" / "getsensordata.txt").read_bytes()
    a, b = rb.run_walk(text, "w", 1.0, 1.0), rb.run_walk(text, "w", 1.0, 1.0, smoothed=True)
    assert a is not None and b is not None
    assert a.smoothed_m is None and b.smoothed_m is not None and math.isfinite(b.smoothed_m)
    assert (a.fixes_m, a.fused_m) == (b.fixes_m, b.fused_m)
    assert b.smoothed_m != b.fused_m
