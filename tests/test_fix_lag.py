"""The fixes' lag is learned from the data (tracker/lag.py), and delivery does not change the track."""

from __future__ import annotations

import collections
from functools import lru_cache

import numpy as np
import pytest

from loggers import sim
from tracker.lag import FixLag, LagWindow, combine_lags, estimate_lag
from tracker.person import PersonTracker
from tracker.settings import TrackerSettings
from tracker.types import ImuChunk, TrackerOutput, UwbFixes

S = TrackerSettings().replace(fix_lag_learn=True)
NS = 1_000_000_000


def _zigzag(seconds: float = 24.0, rate: float = 50.0) -> tuple[np.ndarray, np.ndarray]:
    """A walk at 1.2 m/s turning 90° every 6 s: times (ns) and path (m)."""
    t = np.arange(0.0, seconds, 1.0 / rate)
    heading = (np.floor(t / 6.0) % 2) * (np.pi / 2)
    v = 1.2 * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    xy = np.vstack([[0.0, 0.0], np.cumsum(v[:-1] / rate, axis=0)])
    return (t * NS).astype(np.int64), xy


def _fixes_of(t: np.ndarray, xy: np.ndarray, lag_s: float, rate: float, sigma: float, seed: int = 0):
    rng = np.random.default_rng(seed)
    tf = np.arange(t[0] + 1.2 * NS, t[-1] - 1.2 * NS, int(NS / rate), dtype=np.int64)
    ts = (t - t[0]).astype(float)
    z = np.stack([np.interp((tf - t[0]) - lag_s * NS, ts, xy[:, c]) for c in range(2)], axis=1)
    return tf, z + rng.normal(0.0, sigma, z.shape) + np.array([3.0, -2.0])


def test_a_window_with_turns_recovers_the_lag_of_noisy_fixes():
    t, xy = _zigzag()
    tf, z = _fixes_of(t, xy, 0.4, rate=10.0, sigma=0.3)
    w = estimate_lag(tf, z, t, xy, S)
    assert w is not None
    assert abs(w.tau_s - 0.4) < 3 * w.sigma_s + 0.02
    assert w.sigma_s < S.fix_lag_max_sigma_s


def test_standing_still_says_nothing_about_the_lag():
    t = np.arange(0, 24 * NS, NS // 50, dtype=np.int64)
    xy = np.zeros((len(t), 2))
    tf, z = _fixes_of(t, xy, 0.4, rate=10.0, sigma=0.3)
    w = estimate_lag(tf, z, t, xy, S)
    assert w is None or w.sigma_s > S.fix_lag_max_sigma_s


def test_the_lag_stays_at_the_prior_until_windows_agree_and_within_the_physical_range():
    agree = [LagWindow(0.3 + 0.01 * k, 0.1, 100) for k in range(4)]
    assert combine_lags(agree[:2], S) is None
    assert abs(combine_lags(agree, S) - 0.315) < 1e-9  # type: ignore[operator]
    scattered = [LagWindow(x, 0.1, 100) for x in (-0.4, 0.1, 0.5, 0.7)]
    assert combine_lags(scattered, S) == S.fix_lag_prior_s
    far = [LagWindow(1.4 + 0.01 * k, 0.1, 100) for k in range(4)]
    assert combine_lags(far, S) == S.fix_lag_max_s


def test_the_running_estimate_converges_within_a_minute_of_walking():
    t, xy = _zigzag(seconds=70.0)
    tf, z = _fixes_of(t, xy, 0.35, rate=10.0, sigma=0.3, seed=3)
    lag = FixLag(S)
    j = 0
    for k in range(1, len(t)):
        while j < len(tf) and tf[j] <= t[k]:
            lag.add_fix(int(tf[j]), float(z[j, 0]), float(z[j, 1]))
            j += 1
        d = xy[k] - xy[k - 1]
        lag.add_path(int(t[k]), float(d[0]), float(d[1]), True)
    assert abs(lag.lag_s - 0.35) < 0.1
    assert any(e.event == "fix_lag" for e in lag.events)


@lru_cache(maxsize=2)
def _rec(seed: int = 0):
    return sim.simulate(sim.SCENARIOS["paper_loop"](seed), seed)


def _poses(out: TrackerOutput) -> np.ndarray:
    return np.array([[p.t_ns, p.x, p.y] for p in out.poses if p.source == "fused"])


def _deliver(
    rec, chunk_s: float, uwb_delay_windows: int, settings=None, every_s: float = 0.0
) -> TrackerOutput:
    """Feed the recording with phone chunks of ``chunk_s`` and each UWB batch held back by
    ``uwb_delay_windows`` windows (a slower UWB path), draining after every message. every_s:
    only the fixes in the first 0.1 s of every ``every_s`` of the walk (sparse fixes; 0: all)."""
    tr = PersonTracker(settings, rec.site)
    out = TrackerOutput()
    held: list[list[UwbFixes]] = []
    t0 = int(rec.truth.t_ns[0])
    for item in rec.stream(chunk_s):
        if isinstance(item, ImuChunk):
            tr.feed_imu(item)
            out.extend(tr.drain())
            continue
        if every_s:
            k = (item.t_ns - t0) % int(every_s * 1e9) < 100_000_000
            item = UwbFixes(item.t_ns[k], item.x[k], item.y[k], item.z[k], item.quality[k])
        held.append([item])
        if len(held) > uwb_delay_windows:
            for f in held.pop(0):
                tr.feed_uwb_fixes(f)
                out.extend(tr.drain())
    for batch in held:
        for f in batch:
            tr.feed_uwb_fixes(f)
    tr.finish()
    out.extend(tr.drain())
    return out


@pytest.mark.parametrize("settings", [None, S], ids=["default", "lag_learned"])
def test_delivery_speed_and_chunking_do_not_change_the_track(settings):
    """The same data delivered in other chunks and with the UWB path a little slower (up to the
    tracker's reorder window) gives the same fused track."""
    rec = _rec()
    ref = _poses(_deliver(rec, 0.25, 0, settings))
    for chunk_s, delay in ((0.1, 0), (0.05, 1), (0.1, 2)):
        got = _poses(_deliver(rec, chunk_s, delay, settings))
        if settings is None:
            assert np.array_equal(got[:, 0], ref[:, 0])
        else:
            # A lag learned while fixes are queued moves them in the phone clock: one fix can land
            # before a step already applied in one delivery and after it in another, and a pose
            # drawn after a fix is then drawn or not (this walk since the lost heading comes back
            # from the fixes' course: one fix at 90 s, 3.2 cm for a few poses, then the same to
            # 1e-6 m). Compared where both have poses; the default (no lag learned) is exact.
            assert abs(len(got) - len(ref)) <= 0.005 * len(ref)
        t = ref[:, 0].astype(float)
        gx = np.interp(t, got[:, 0].astype(float), got[:, 1])
        gy = np.interp(t, got[:, 0].astype(float), got[:, 2])
        err = np.hypot(gx - ref[:, 1], gy - ref[:, 2])
        assert float(np.max(err)) < (0.02 if settings is None else 0.05)
        assert float(np.percentile(err, 99)) < 0.02


def test_delivery_speed_and_chunking_do_not_change_the_track_with_sparse_fixes():
    """The same with a fix every 10 s, where the heading comes from the walk's shape over two
    fixes and the position's variance from the chord walked between them, and with the UWB path
    up to 2 s slower than the phone's: that is longer than the tracker waits for UWB that looks
    active (a fix 10 s ago does not), so the horizon waits as long as UWB has been late
    (``uwb_delay_max_s``). Only the first fix, before any delay is known, lands late: the track
    is the same to 2 cm (it was up to 12 m off with the UWB path 1-2 s slower)."""
    rec = _rec()

    def on_site(out: TrackerOutput) -> np.ndarray:
        return np.array([[p.t_ns, p.x, p.y] for p in out.on_site("fused")])

    ref = on_site(_deliver(rec, 0.25, 0, every_s=10.0))
    assert len(ref) > 100
    for chunk_s, delay in ((0.1, 0), (0.05, 1), (1.0, 1), (1.0, 2), (0.5, 3)):
        got = on_site(_deliver(rec, chunk_s, delay, every_s=10.0))
        assert abs(len(got) - len(ref)) <= 2
        t = ref[:, 0].astype(float)
        gx = np.interp(t, got[:, 0].astype(float), got[:, 1])
        gy = np.interp(t, got[:, 0].astype(float), got[:, 2])
        assert float(np.max(np.hypot(gx - ref[:, 1], gy - ref[:, 2]))) < 0.02


def test_the_uwb_delay_waited_for_is_the_latest_of_the_last_half_minute_and_capped():
    """The horizon waits as long as UWB has come late behind the phone lately: the most over the
    batches fed in the last ``uwb_delay_memory_s`` of phone time, at most ``uwb_delay_max_s`` (a
    spool minutes late waits no more than that, and is forgotten)."""
    from tracker.uwb_intake import UwbIntake

    s = TrackerSettings()
    intake = UwbIntake(s, None)
    counts: dict[str, int] = collections.defaultdict(int)
    sec = 10**9

    def feed(t_s: float, phone_s: float) -> float:
        f = UwbFixes(np.array([int(t_s * sec)]), np.zeros(1), np.zeros(1))
        intake.add_fixes(f, 0.0, counts, int(phone_s * sec))
        return intake.delay_ns / sec

    assert feed(10.0, 9.0) == 0.0  # ahead of the phone: nothing to wait for
    assert feed(12.0, 14.0) == 2.0
    assert feed(40.0, 40.5) == 2.0  # the 2 s of 26 s ago still count
    assert feed(50.0, 50.2) == 0.5  # forgotten after 30 s: the latest since
    assert feed(60.0, 300.0) == s.uwb_delay_max_s  # a spool: capped
    assert feed(331.0, 331.1) == pytest.approx(0.1)
