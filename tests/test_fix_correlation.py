"""The fix errors' correlation in time (tracker/fix_update.py: FixCorrelation): learned from what the
PDR cannot explain at two lags, it gives the noise its own level; white noise changes nothing."""

from __future__ import annotations

import math
from dataclasses import replace
from functools import lru_cache

import numpy as np
import pytest

from loggers import sim
from server.cli.bench_scenarios import position_errors
from tracker import fix_update
from tracker.person import PersonTracker, run_tracker
from tracker.settings import TrackerSettings
from tracker.types import UwbFixes

NS = 1_000_000_000
SIGMA = 0.3


def _ar1(n: int, rate_hz: float, tau_s: float, sigma: float, seed: int) -> np.ndarray:
    """(n, 2) errors of std sigma per axis, exponentially correlated over tau_s (0: white)."""
    rng = np.random.default_rng(seed)
    w = rng.normal(0.0, sigma, (n, 2))
    if tau_s <= 0:
        return w
    r = math.exp(-1.0 / (rate_hz * tau_s))
    e = np.empty_like(w)
    e[0] = w[0]
    for k in range(1, n):
        e[k] = r * e[k - 1] + math.sqrt(1.0 - r * r) * w[k]
    return e


def _learned(errors: np.ndarray, rate_hz: float, s: TrackerSettings) -> tuple[float, float]:
    """σ and τ learned by learn_fix_noise for a walker standing still (the PDR moves by nothing)
    with a known heading, whose fixes err by ``errors``: the medians of what they are over the
    second half (one value moves with the last seconds of correlated errors)."""
    state = fix_update.FixNoise.new(s)
    said, taus = [], []
    for k, (ex, ey) in enumerate(errors):
        got = fix_update.learn_fix_noise(state, int(k * NS / rate_hz), float(ex), float(ey), True, s)
        if got is not None and k >= len(errors) // 2:
            said.append(got)
            taus.append(state.corr.tau if state.corr is not None else float("nan"))
    return float(np.median(said)), float(np.median(taus))


def test_the_correlation_time_inverts_the_variogram_ratio() -> None:
    for tau in (0.05, 0.3, 1.0, 1.9):
        q = fix_update.variogram_ratio(tau, 0.1, 0.5)
        assert fix_update.correlation_time(q, 0.1, 0.5, 2.0) == pytest.approx(tau, abs=1e-6)
    assert fix_update.variogram_ratio(0.0, 0.1, 0.5) == 1.0
    assert fix_update.correlation_time(1.02, 0.1, 0.5, 2.0) == 0.0  # white (and noisier) at the short lag
    assert fix_update.correlation_time(0.19, 0.1, 0.5, 2.0) == 2.0  # beyond the longest τ allowed
    assert fix_update.correlation_time(0.5, 0.5, 0.5, 2.0) == 0.0  # one lag says nothing


@pytest.mark.parametrize("tau", [0.5, 1.0])
def test_correlated_errors_teach_their_correlation_time_and_the_noises_own_level(tau: float) -> None:
    s = TrackerSettings()
    e = _ar1(3000, 10.0, tau, SIGMA, seed=1)
    sigma, tau_learned = _learned(e, 10.0, s)
    assert tau_learned == pytest.approx(tau, rel=0.35)
    assert sigma == pytest.approx(SIGMA, rel=0.15)
    # Taken for white, the pairs half a second apart see only part of the noise.
    plain, _ = _learned(e, 10.0, replace(s, uwb_corr_learn=False))
    assert plain == pytest.approx(SIGMA * math.sqrt(1.0 - math.exp(-0.5 / tau)), rel=0.15)
    assert plain < 0.85 * sigma


def test_white_errors_and_a_1_hz_source_are_taken_as_white_to_the_bit() -> None:
    s = TrackerSettings()
    off = replace(s, uwb_corr_learn=False)
    for rate, tau in ((10.0, 0.0), (1.0, 1.0)):  # at 1 Hz there is no lag shorter than the pairs'
        e = _ar1(2000, rate, tau, SIGMA, seed=2)
        sigma, tau_learned = _learned(e, rate, s)
        assert tau_learned == 0.0
        assert sigma == _learned(e, rate, off)[0]


@lru_cache(maxsize=1)
def _walk() -> sim.Recording:
    return sim.simulate(sim.SCENARIOS["paper_loop"](0), 0)


def _fixes(rec: sim.Recording, tau_s: float, seed: int) -> UwbFixes:
    """The walk's fixes at their own times, at the true position plus SIGMA of noise correlated
    over tau_s (0: white), and nothing else (no solve, no NLOS)."""
    t = np.asarray(rec.fixes.t_ns)
    tp = rec.uwb_to_phone_ns(t)
    tr = rec.truth
    e = _ar1(len(t), 10.0, tau_s, SIGMA, seed)
    return UwbFixes(t, np.interp(tp, tr.t_ns, tr.x) + e[:, 0], np.interp(tp, tr.t_ns, tr.y) + e[:, 1])


def test_a_walk_with_fixes_correlated_over_a_second_is_tracked_better_than_taking_them_for_white() -> None:
    rec = _walk()
    fixes = _fixes(rec, 1.0, seed=4)
    errs, sigmas, taus = {}, {}, {}
    for learn in (True, False):
        tr = PersonTracker(replace(TrackerSettings(), uwb_corr_learn=learn), rec.site, rec.clock_offset_ns)
        for item in (*rec.imu.values(), fixes):
            tr.feed(item)
        tr.finish()
        out = tr.drain()
        errs[learn] = float(position_errors(rec, out)["time"]["fused"].mean())
        sigmas[learn] = tr.fix.sigma
        taus[learn] = [float(e.value) for e in out.events if e.event == "fix_corr"]
    assert errs[True] < 0.95 * errs[False]
    assert abs(sigmas[True] - SIGMA) < abs(sigmas[False] - SIGMA)
    # what was learned is in the events: the correlation time, which white fixes never show
    assert taus[True] and 0.3 < taus[True][-1] <= TrackerSettings().uwb_corr_tau_max_s and taus[False] == []


def test_white_fixes_give_the_same_track_to_the_bit_whether_the_correlation_is_learned_or_not() -> None:
    # The fix noise's sill, in isolation: the fix offset's pairs weigh by what is learned too
    # (``fix_offset_weigh_by_noise``, white pairs count fully once their correlation is known).
    rec = _walk()
    fixes = _fixes(rec, 0.0, seed=3)
    base = replace(TrackerSettings(), fix_offset_weigh_by_noise=False)
    outs = [
        run_tracker(rec.imu.values(), fixes=fixes, settings=replace(base, uwb_corr_learn=learn))
        for learn in (True, False)
    ]
    assert [repr(p) for p in outs[0].poses] == [repr(p) for p in outs[1].poses]
    assert len(outs[0].poses) > 1000


def test_a_hand_held_walk_is_not_given_fixes_worse_than_the_two_lags_can_tell() -> None:
    """``uwb_corr_sill_max`` 1.5: beyond τ ≈ 0.85 s, lags of 0.1 and 0.5 s cannot tell one τ from
    a longer one, and a larger sill only loosens the fixes. A hand-held phone's PDR drifts within
    seconds, and it needs their pull: the same hand-held walk with fixes correlated over 1 s is
    tracked better than with the cap at 2 (the value before; IPIN dev walks correlated over 1 s:
    worst walk 1.20 → 1.11× its fixes)."""
    rec = sim.simulate(sim.SCENARIOS["handheld_loop"](1), 1)
    fixes = _fixes(rec, 1.0, seed=4)
    errs = {}
    for cap in (TrackerSettings().uwb_corr_sill_max, 2.0):
        tr = PersonTracker(replace(TrackerSettings(), uwb_corr_sill_max=cap), rec.site, rec.clock_offset_ns)
        for item in (*rec.imu.values(), fixes):
            tr.feed(item)
        tr.finish()
        errs[cap] = float(position_errors(rec, tr.drain())["time"]["fused"].mean())
    assert TrackerSettings().uwb_corr_sill_max < 2.0
    assert errs[TrackerSettings().uwb_corr_sill_max] < 0.97 * errs[2.0]
