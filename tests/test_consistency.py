"""The filter stays consistent on a hand-held phone and never strays from good fixes (issue 9).

Walks from the simulator with fixes made from the true path, as the real-phone protocol makes them
from surveyed waypoints (1 Hz, 1 m noise, seeded), and a PDR made wrong on purpose.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from loggers import sim
from tracker.bias import StandstillBias
from tracker.mounting import axis_difference, classify_mount, stride_axis
from tracker.person import PersonTracker
from tracker.settings import TrackerSettings
from tracker.types import ImuChunk, TrackerOutput, UwbFixes

NS = 1_000_000_000


@lru_cache(maxsize=2)
def _rec(name: str = "paper_loop", seed: int = 1):
    return sim.simulate(sim.SCENARIOS[name](seed, mount="hand"), seed)


def _truth_fixes(rec, rate_hz: float = 1.0, sigma: float = 1.0, seed: int = 0) -> UwbFixes:
    """Fixes from the true path (phone clock) with Gaussian noise, as the real-phone bench makes them."""
    rng = np.random.default_rng(seed)
    t = np.arange(rec.truth.t_ns[0], rec.truth.t_ns[-1], int(NS / rate_hz))
    x = np.interp(t, rec.truth.t_ns, rec.truth.x) + rng.normal(0, sigma, len(t))
    y = np.interp(t, rec.truth.t_ns, rec.truth.y) + rng.normal(0, sigma, len(t))
    return UwbFixes(t, x, y, np.zeros(len(t)), np.full(len(t), np.nan))


def _track(rec, fixes: UwbFixes, settings: TrackerSettings, hook=None):
    """Feed IMU and fixes in time order (1 s pieces); ``hook(tracker)`` after every drain."""
    tr = PersonTracker(settings)
    items = [
        (int(c.t_ns[-1]), 0, c) for c in rec.stream(1.0, fixes=False, ranges=False) if isinstance(c, ImuChunk)
    ]
    edges = np.arange(int(fixes.t_ns[0]), int(fixes.t_ns[-1]) + NS, NS)
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        m = (fixes.t_ns >= a) & (fixes.t_ns < b)
        if m.any():
            f = UwbFixes(fixes.t_ns[m], fixes.x[m], fixes.y[m], fixes.z[m], fixes.quality[m])
            items.append((int(f.t_ns[-1]), 1, f))
    items.sort(key=lambda i: (i[0], i[1]))
    out = TrackerOutput()
    for _, kind, obj in items:
        if kind == 0:
            tr.feed_imu(obj)
        else:
            tr.feed_uwb_fixes(obj)
        out.extend(tr.drain())
        if hook is not None:
            hook(tr)
    tr.finish()
    out.extend(tr.drain())
    return tr, out


def _errors_at_fixes(rec, out: TrackerOutput, fixes: UwbFixes) -> tuple[float, float]:
    """Mean error (m) of the fused track and of the fixes alone, against the truth, at fix times."""
    fused = [p for p in out.poses if p.source == "fused" and p.trigger == "step"]
    t = np.array([p.t_ns for p in fused], dtype=float)
    X = np.array([p.x for p in fused])
    Y = np.array([p.y for p in fused])
    m = (fixes.t_ns >= t[0]) & (fixes.t_ns <= t[-1])
    tf = fixes.t_ns[m].astype(float)
    tx = np.interp(tf, rec.truth.t_ns, rec.truth.x)
    ty = np.interp(tf, rec.truth.t_ns, rec.truth.y)
    ef = np.hypot(np.interp(tf, t, X) - tx, np.interp(tf, t, Y) - ty)
    eu = np.hypot(fixes.x[m] - tx, fixes.y[m] - ty)
    return float(ef.mean()), float(eu.mean())


def _wrong_pdr(rec, **changes) -> TrackerSettings:
    """β 30 % too long and never learned."""
    return TrackerSettings().replace(beta_prior=1.3 * rec.beta, beta_window_steps=10**6, **changes)


def _overconfident(rec, factor: float = 10.0, beta_error: float = 0.3, **changes) -> TrackerSettings:
    """The wrong β, and PDR standard deviations ``factor`` times too small (issue 9 measured ~10 on a
    hand-held phone)."""
    d = TrackerSettings()
    return d.replace(
        beta_prior=(1.0 + beta_error) * rec.beta,
        beta_window_steps=10**6 if beta_error else TrackerSettings().beta_window_steps,
        gyro_heading_noise=d.gyro_heading_noise / factor,
        step_length_sigma_ratio=d.step_length_sigma_ratio / factor,
        motion_position_noise=d.motion_position_noise / factor,
        **changes,
    )


def test_a_slow_turn_during_a_short_standstill_is_not_taken_as_gyro_bias():
    rate = 100.0
    bias = np.array([0.004, -0.002, 0.003])
    b = StandstillBias(int(rate), 0.1, rate, prior_sigma=0.03, wander_rad=0.05)
    b.add(np.tile([0, 0, 9.81], (1000, 1)), np.tile(bias, (1000, 1)), np.ones(1000, bool))  # 10 s
    b.update()
    assert np.allclose(b.gyro, bias, atol=1e-3)
    # A 3 s standstill in which the hand turns the phone by 12° about the vertical.
    b.add(np.tile([0, 0, 9.81], (1, 1)), np.zeros((1, 3)), np.zeros(1, bool))  # motion ends it
    b.add(np.tile([0, 0, 9.81], (300, 1)), np.tile(bias + [0, 0, 0.07], (300, 1)), np.ones(300, bool))
    b.update()
    assert abs(b.gyro[2] - bias[2]) < 0.1 * 0.07  # barely moved: the long standstill pinned it
    # A second such turn, farther from the bias than the joint uncertainty allows: refused.
    b.add(np.tile([0, 0, 9.81], (1, 1)), np.zeros((1, 3)), np.zeros(1, bool))
    b.add(np.tile([0, 0, 9.81], (500, 1)), np.tile(bias + [0, 0, 0.09], (500, 1)), np.ones(500, bool))
    before = b.gyro.copy()
    b.update()
    assert b.rejected == 1
    assert np.array_equal(b.gyro, before)
    # The paper's rule takes it as the bias.
    paper = StandstillBias(int(rate), 0.1, rate, wander_rad=0.0)
    paper.add(np.tile([0, 0, 9.81], (300, 1)), np.tile(bias + [0, 0, 0.07], (300, 1)), np.ones(300, bool))
    paper.update()
    assert paper.gyro[2] > 0.07


def test_fix_noise_is_learned_from_what_the_pdr_cannot_explain():
    rec = _rec()
    fixes = _truth_fixes(rec)
    tr, _ = _track(rec, fixes, _overconfident(rec, q_adapt_rate=0.0))
    assert 0.8 < tr.fix.sigma < 1.25  # the truth is 1 m, whatever the PDR's errors
    # The same with a good PDR: the PDR's errors do not move the estimate.
    tr2, _ = _track(rec, fixes, TrackerSettings())
    assert abs(tr2.fix.sigma - tr.fix.sigma) < 0.1


def test_fixes_noisier_than_two_metres_are_not_taken_for_better():
    """1 Hz fixes of 3 m noise (a UWB master in heavy NLOS, a BLE source): the learned σ is the
    noise's (it stopped at 2 m before the ceiling was raised), and the fused track still beats
    the fixes."""
    rec = _rec()
    fixes = _truth_fixes(rec, sigma=3.0)
    tr, out = _track(rec, fixes, TrackerSettings())
    assert 2.4 < tr.fix.sigma < 3.75
    fused = [p for p in out.poses if p.source == "fused" and p.t_ns > rec.truth.t_ns[0] + 60 * NS]
    t = np.array([p.t_ns for p in fused])
    err = np.hypot(
        [p.x for p in fused] - np.interp(t, rec.truth.t_ns, rec.truth.x),
        [p.y for p in fused] - np.interp(t, rec.truth.t_ns, rec.truth.y),
    )
    assert float(np.mean(err)) < 0.7 * 3.0 * math.sqrt(math.pi / 2)  # the fixes' mean error


def _learned_sigma(corr_s: float, pair_s: float, sigma: float = 0.3, seed: int = 4) -> float:
    """fix_update.learn_fix_noise over 60 s of 10 Hz fixes of a still walker (the PDR explains
    nothing), noise ``sigma`` per axis correlated over ``corr_s`` (first-order Gauss-Markov)."""
    from tracker.fix_update import FixNoise, learn_fix_noise

    s = TrackerSettings(uwb_sigma_pair_s=pair_s, uwb_sigma_window=400)
    rng = np.random.default_rng(seed)
    rho = math.exp(-0.1 / corr_s) if corr_s else 0.0
    e, state, out = np.zeros(2), FixNoise.new(s), None
    for k in range(600):
        e = rho * e + math.sqrt(1 - rho**2) * rng.normal(0.0, sigma, 2)
        got = learn_fix_noise(state, k * NS // 10, float(e[0]), float(e[1]), True, s)
        out = got if got is not None else out
    return out


def test_the_fix_noise_is_learned_whole_when_consecutive_fixes_err_alike():
    # White noise: pairs half a second apart learn what consecutive ones do, the truth.
    assert abs(_learned_sigma(0.0, 0.5) - 0.3) < 0.03 and abs(_learned_sigma(0.0, 0.0) - 0.3) < 0.03
    # Noise correlated over 0.3 s: consecutive 10 Hz fixes (ρ 0.72) see half of it; pairs 0.5 s
    # apart (ρ 0.19) see ~90 %.
    assert _learned_sigma(0.3, 0.0) < 0.6 * 0.3
    assert _learned_sigma(0.3, 0.5) > 0.8 * 0.3


def test_beta_is_not_biased_up_by_noisy_one_hertz_fixes():
    rec = _rec()
    fixes = _truth_fixes(rec)
    tr, out = _track(rec, fixes, TrackerSettings())
    tm = (rec.truth.steps.t_start_ns + rec.truth.steps.t_end_ns) // 2
    late = out.steps[len(out.steps) // 2 :]
    ratio = []
    for s in late:
        j = int(np.argmin(np.abs(tm - (s.t_start_ns + s.t_end_ns) // 2)))
        ratio.append(s.length_m / rec.truth.steps.length_m[j])
    assert abs(float(np.median(ratio)) - 1.0) < 0.1


def test_process_noise_of_an_overconfident_pdr_grows_and_the_fix_nis_stays_near_chi_square():
    rec = _rec()
    fixes = _truth_fixes(rec)
    settings = _overconfident(rec, factor=3.0, beta_error=0.0)  # within the controller's range (q_scale_max)
    tr, out = _track(rec, fixes, settings)
    t_half = rec.truth.t_ns[0] + (rec.truth.t_ns[-1] - rec.truth.t_ns[0]) // 2
    late = np.array([n.d2 for n in out.nis if n.t_ns > t_half])
    above = float(np.mean(late > 2 * math.log(2)))  # a χ²(2) exceeds its median half of the time
    assert tr.fix.q_scale > 1.5
    assert 0.35 < above < 0.7  # about 46 fixes: ±0.07


def test_every_fix_update_records_its_nis():
    rec = _rec()
    fixes = _truth_fixes(rec)
    tr, out = _track(rec, fixes, TrackerSettings())
    assert len(out.nis) > 0.9 * len(fixes) - 5
    assert all(n.dof == 2 and n.d2 >= 0 for n in out.nis)
    assert sum(not n.accepted for n in out.nis) == tr.counters["uwb_gated"]


def test_the_guard_pulls_a_wrong_pdr_back_to_the_fixes():
    """A 30° heading error with a confident covariance, and β off by 30 %: the fused track must not
    stay worse than the fixes, and the guard says so in the events."""
    rec = _rec()
    fixes = _truth_fixes(rec)
    done = []

    def spoil(tr: PersonTracker) -> None:
        f = tr.fused
        if f.heading_known and not done:
            f.x = f.x.copy()
            f.x[2] += math.radians(30.0)
            P = f.P.copy()
            P[2, :] = P[:, 2] = 0.0
            P[2, 2] = math.radians(1.0) ** 2
            f.P = P
            done.append(True)

    settings = _wrong_pdr(rec, q_adapt_rate=0.0)
    tr, out = _track(rec, fixes, settings, hook=spoil)
    fused, alone = _errors_at_fixes(rec, out, fixes)
    assert done
    assert any(e.event == "guard" for e in out.events)
    assert fused < 1.1 * alone
    # the jump is drawn at once (the fused stream and the safety checks see it before the next step)
    drawn = {p.t_ns for p in out.poses if p.source == "fused" and p.trigger == "reinit"}
    assert {e.t_ns for e in out.events if e.event == "guard"} <= drawn
    done.clear()
    tr0, out0 = _track(rec, fixes, settings.replace(guard_min_fixes=0), hook=spoil)
    fused0, _ = _errors_at_fixes(rec, out0, fixes)
    assert not any(e.event == "guard" for e in out0.events)
    assert fused0 > fused


def test_stride_axis_finds_the_walking_axis_whatever_the_phone_yaw():
    n = 100
    tt = np.linspace(0, 1.1, n)
    psi = 0.7  # walking direction in the gyro frame
    fore = 1.5 * np.cos(2 * np.pi * 1.8 * tt)
    side = 0.3 * np.cos(np.pi * 1.8 * tt)
    aw = np.stack(
        [fore * math.cos(psi) - side * math.sin(psi), fore * math.sin(psi) + side * math.cos(psi)], 1
    )
    phi = 1.0 + 0.3 * np.sin(2 * np.pi * 0.9 * tt)  # the phone's yaw sways in the hand
    c, s = np.cos(-phi), np.sin(-phi)
    ah = np.stack([c * aw[:, 0] - s * aw[:, 1], s * aw[:, 0] + c * aw[:, 1]], 1)
    acc = np.column_stack([ah, np.full(n, 9.81)])
    up = np.tile([0.0, 0.0, 1.0], (n, 1))
    axis, ratio = stride_axis(acc, up, phi)
    assert abs(axis_difference(axis, psi)) < 0.05
    assert ratio > 5


def test_classify_mount_tells_in_front_upright_sideways_and_swinging():
    assert classify_mount(np.array([0.02, 0.8, 0.6]), 0.3, 1.5) == "in_front"
    assert classify_mount(np.array([0.1, 0.98, 0.1]), 0.3, 1.5) == "upright"
    assert classify_mount(np.array([0.97, 0.1, 0.2]), 0.3, 1.5) == "sideways"
    assert classify_mount(np.array([0.1, 0.98, 0.1]), 2.5, 1.5) == "swinging"


def test_the_carrying_mode_is_reported_in_the_events():
    rec = _rec()
    _, out = _track(rec, _truth_fixes(rec), TrackerSettings())
    modes = [e.value for e in out.events if e.event == "mount"]
    assert modes
    assert set(modes) <= {"in_front", "upright", "sideways", "swinging"} | {
        m for m in modes if str(m).startswith("rotated")
    }
