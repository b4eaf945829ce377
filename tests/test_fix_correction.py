"""The fixes' side of the tracker (tracker/fix_correction.py): Eq. 12, the guard, the gate and the
lock-out, as the pure functions of tracker/fix_update.py give them."""

from __future__ import annotations

import numpy as np

from tracker import fix_update
from tracker.fix_correction import GATED, LOCKOUT, REINIT, REWEIGHT, UPDATED, FixCorrector
from tracker.settings import TrackerSettings
from tracker.step_update import FilterState

NS = 1_000_000_000


def _confident(s: TrackerSettings, heading_known: bool = True) -> FilterState:
    """A filter at the origin facing east, 5 cm and 1° sure of itself."""
    return FilterState(
        x=np.array([0.0, 0.0, 0.0]),
        P=np.diag([0.05**2, 0.05**2, np.radians(1.0) ** 2]),
        t=0,
        ready=True,
        heading_known=heading_known,
    )


def test_a_good_fix_is_the_pure_position_update() -> None:
    s = TrackerSettings()
    f, c = _confident(s), FixCorrector(s)
    x0, P0 = f.x.copy(), f.P.copy()
    u, res, _ = fix_update.position_update(x0, P0, (0.1, -0.05), 0.3, True, s)
    got = c.correct(f, NS, (0.1, -0.05), 0.3, moving=True)
    assert got.action == UPDATED and got.accepted and got.d2 == u.d2
    assert np.array_equal(got.res, res)
    assert np.array_equal(f.x, u.x) and np.array_equal(f.P, u.P)


def test_a_run_of_fixes_off_a_filter_that_keeps_its_error_reweights_it_then_reinitialises_it() -> None:
    """A PDR gone wrong: before each 10 Hz fix the filter is back where its PDR puts it, 30 cm sure
    of itself, and the fixes are 1 m off. Each fix passes the gate, but lies outside its own noise:
    the guard's run re-weights the filter toward them (the process-noise scale to its maximum),
    and as they stay off, re-initialises it. Each step as the pure functions give it."""
    s = TrackerSettings()
    c, run, actions = FixCorrector(s), fix_update.GuardRun(), []
    P0 = np.diag([0.3**2, 0.3**2, np.radians(1.0) ** 2])
    for k in range(1, 80):
        t = k * NS // 10
        f = FilterState(x=np.zeros(3), P=P0.copy(), t=t, ready=True, heading_known=True)
        u, res, _ = fix_update.position_update(f.x, f.P, (0.0, 1.0), 0.3, True, s)
        want, gx, gP = fix_update.guard(run, t, f.x, f.P, res, 0.3, True, s)
        got = c.correct(f, t, (0.0, 1.0), 0.3, moving=False)
        assert got.accepted and got.d2 == u.d2
        assert got.action == (UPDATED if want == "none" else want)
        assert np.array_equal(f.x, u.x if want == "none" else gx)
        assert np.array_equal(f.P, u.P if want == "none" else gP)
        actions.append(got.action)
        if got.action == REWEIGHT:
            assert c.q_scale == s.q_scale_max
        if got.action == REINIT:
            assert abs(f.x[1] - 1.0) < 1e-9  # at the run's mean fix
            break
    assert actions[-1] == REINIT and REWEIGHT in actions
    assert set(actions[: actions.index(REWEIGHT)]) == {UPDATED}


def test_scattered_refused_fixes_never_lock_the_filter_out() -> None:
    """NLOS outliers 2–5 m off in every direction: each is refused and none re-initialises."""
    s = TrackerSettings()
    f, c = _confident(s), FixCorrector(s)
    rng = np.random.default_rng(3)
    actions = set()
    for k in range(1, 60):
        a, r = rng.uniform(0, 2 * np.pi), rng.uniform(2.0, 5.0)
        got = c.correct(f, k * NS // 10, (r * np.cos(a), r * np.sin(a)), 0.3, moving=False)
        actions.add(got.action)
    assert actions == {GATED}
    assert np.hypot(f.x[0], f.x[1]) < 1e-9  # never moved


def test_a_consistent_run_of_refused_fixes_reinitialises_the_filter_at_the_last() -> None:
    """With the guard off, fixes 3 m off that keep being refused for ``lockout_s`` re-initialise
    the filter at the last one (the body centre ``lever_arm_m`` ahead of the blinker)."""
    s = TrackerSettings(guard_min_fixes=0)
    f, c = _confident(s), FixCorrector(s)
    actions = []
    for k in range(1, 40):
        actions.append(c.correct(f, k * NS // 10, (0.0, 3.0), 0.3, moving=False).action)
        if actions[-1] == LOCKOUT:
            break
    assert actions[-1] == LOCKOUT and set(actions[:-1]) == {GATED}
    assert np.allclose(f.x[:2], [s.lever_arm_m, 3.0])
    assert REINIT not in actions


def _after_agreeing(s: TrackerSettings, offset, seconds: float):
    """A confident filter fed 1 s of 10 Hz fixes on it, then fixes at ``offset(k)`` (m north, k the
    fix's index since) for ``seconds``, then fixes on it again for 2 s: each fix's action, and the
    time since the first fix off (s)."""
    f, c = _confident(s), FixCorrector(s)
    out = []
    for k in range(1, 11):
        c.correct(f, k * NS // 10, (0.0, 0.0), 0.3, moving=False)
    n = int(round(seconds * 10))
    for k in range(n + 20):
        y = offset(k) if k < n else 0.0
        got = c.correct(f, (11 + k) * NS // 10, (0.0, y), 0.3, moving=False)
        out.append((k / 10, got.action, float(f.x[1])))
    return out


def test_fixes_that_jump_away_from_a_track_they_agreed_with_are_waited_out_as_an_nlos_burst() -> None:
    """A burst of 3 s, 3 m off: refused throughout, the filter never goes into it (the guard and
    the gate's lock-out acted after 1.5 and 2.5 s before), and the fixes after it agree again."""
    s = TrackerSettings()
    out = _after_agreeing(s, lambda k: 3.0, 3.0)
    assert {a for _, a, _ in out[:30]} == {GATED}
    assert max(abs(y) for _, _, y in out) < 0.05
    assert {a for _, a, _ in out[30:]} == {UPDATED}
    # The same burst lasting on: the guard follows it once it has lasted guard_jump_s.
    out = _after_agreeing(s, lambda k: 3.0, 8.0)
    first = next(t for t, a, _ in out if a not in (GATED, UPDATED))
    assert s.guard_jump_s <= first < s.guard_jump_s + 0.3
    off = _after_agreeing(s.replace(guard_jump_s=s.guard_s), lambda k: 3.0, 8.0)
    assert next(t for t, a, _ in off if a not in (GATED, UPDATED)) < s.lockout_s + 0.3


def test_fixes_that_drift_away_are_a_pdr_gone_wrong_and_the_guard_acts_as_before() -> None:
    """The fixes walk away from the filter at 2.8 m/s (a heading 180° off at 1.4 m/s): no jump, so
    the guard re-weights after guard_s, as for any run."""
    s = TrackerSettings()
    out = _after_agreeing(s, lambda k: 0.28 * (k + 1), 8.0)
    first = next(t for t, a, _ in out if a not in (GATED, UPDATED))
    assert first < s.guard_s + 1.0 < s.guard_jump_s


def test_the_process_noise_scale_learns_only_while_walking_with_a_known_heading() -> None:
    s = TrackerSettings()
    far = (0.0, 0.4)  # NIS ≈ 0.16 / (0.05² + 0.3²) ≈ 1.7 > 2 ln 2: "above", the scale grows
    for heading_known, moving, grows in ((True, True, True), (True, False, False), (False, True, False)):
        c = FixCorrector(s)
        for k in range(1, 20):
            c.correct(_confident(s, heading_known), k * NS // 10, far, 0.3, moving=moving)
        assert (c.q_scale > 1.0) == grows


def test_forgetting_the_fixes_keeps_what_was_learned_of_their_noise_and_the_pdr() -> None:
    s = TrackerSettings()
    c = FixCorrector(s)
    for k in range(200):  # a still walker, 10 Hz fixes with 0.3 m noise
        rng = np.random.default_rng(k)
        c.learn_noise(k * NS // 10, *rng.normal(0.0, 0.3, 2).tolist(), heading_known=True)
    c.q_scale = 3.0
    sigma = c.sigma
    assert abs(sigma - 0.3) < 0.08
    c.forget_fixes()
    assert c.sigma == sigma and c.q_scale == 3.0
    assert c.noise.prev is None and not c.noise.diff2


def test_the_jump_back_of_a_burst_the_gate_let_through_ends_it_at_once() -> None:
    """A burst no larger than the noise allows is let through by the gate and drags the track into
    it; when it ends, the fixes jump back by its jump from a track they agree with. That is the
    burst's end (``guard_burst_end_drag``), and the guard re-weights after guard_min_fixes fixes;
    the same jump back with the track left where it was is a new burst, waited out."""
    s = TrackerSettings()
    jump = np.array([0.0, 2.0])

    def fix(run: fix_update.GuardRun, k: int, nu) -> str:  # k: tenths of a second
        return fix_update.guard_action(run, k * NS // 10, np.asarray(nu, dtype=float), 0.3, s)

    for dragged in (True, False):
        run = fix_update.GuardRun()
        for k in range(10):
            fix(run, k, [0.0, 0.0])  # fixes on the track
        fix(run, 10, jump)  # the burst begins: a jump
        assert run.jumped
        share = 0.9 if dragged else 0.1  # how far accepted fixes moved the track into the burst
        run.moved(np.zeros(3), np.append(share * jump, 0.0))
        for k in range(11, 30):
            fix(run, k, [0.0, 0.1])  # the track in the burst, or the gate refusing it
        acts = [fix(run, k, -jump) for k in range(30, 80)]  # the burst ends
        first = next((i for i, a in enumerate(acts) if a != "none"), None)
        if dragged:
            assert run.ending and first == s.guard_min_fixes - 1
        else:
            assert not run.ending and first is not None and first / 10 >= s.guard_jump_s - 0.1
