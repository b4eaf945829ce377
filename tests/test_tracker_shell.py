"""PersonTracker is a thin shell over pure updates: the function and object forms agree to the bit."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from loggers import sim
from tracker import ekf, fix_update, heading_update, range_update, step_update
from tracker.feeding import feed_all, offline_order
from tracker.person import PersonTracker
from tracker.settings import TrackerSettings
from tracker.types import ImuChunk, UwbFixes, UwbRanges
from tracker.uwb import fix_model, is_body_shadowed, range_model


@lru_cache(maxsize=2)
def _rec(name: str = "paper_loop", seed: int = 0):
    return sim.simulate(sim.SCENARIOS[name](seed), seed)


def test_pure_updates_run_by_hand_give_the_trackers_numbers_bit_for_bit() -> None:
    """UWB fixes alone (no phone): the prediction between fixes (Eq. 8 with no step, heading
    unknown), the fix noise learned without a heading and Eq. 12, run by hand with the pure
    functions, give the tracker's every NIS and its final state and covariance exactly."""
    rec, s = _rec(), TrackerSettings()
    tr = PersonTracker(s, rec.site)
    tr.feed(rec.fixes)
    tr.finish()
    out = tr.drain()
    assert tr.counters["guard"] == 0 and tr.counters["reinit"] == 0  # only Eq. 8 and Eq. 12 below
    x = P = None
    t_prev = 0
    nis = []
    uwb_sigma, noise = s.uwb_sigma_init, fix_update.FixNoise.new(s)
    for tu, fx, fy, q in zip(rec.fixes.t_ns, rec.fixes.x, rec.fixes.y, rec.fixes.quality, strict=True):
        t = int(tu - 0.0)  # master clock to phone clock, with the (zero) clock offset
        sigma = uwb_sigma * fix_update.quality_factor(float(q), s)
        if x is None:
            x, P, t_prev = np.array([fx, fy, 0.0]), np.diag([sigma**2, sigma**2, np.pi**2]), t
            continue
        if t > t_prev:
            dt = (t - t_prev) / 1e9
            sig_th = step_update.heading_sigma(dt, False, 1.0, s)
            x, P = step_update.predict(x, P, False, 0.0, 0.0, 0.0, sig_th)
            P = ekf.diffuse(P, step_update.position_noise(dt, False, False, True, False, False, 1.0, s), 0.0)
            t_prev = t
        # The fix noise, learned without a heading (second differences), for the next fix.
        learned = fix_update.learn_fix_noise(noise, t, float(fx), float(fy), False, s)
        uwb_sigma = learned if learned is not None else uwb_sigma
        u, _, _ = fix_update.position_update(x, P, np.array([fx, fy]), sigma, False, s)
        nis.append((t, u.d2, u.accepted))
        if u.accepted:
            x, P = u.x, u.P
    assert len(nis) > 100
    assert [(n.t_ns, n.d2, n.accepted) for n in out.nis] == nis
    assert np.array_equal(tr.fused.x, x)
    assert np.array_equal(tr.fused.P, P)


def _walking_tracker() -> PersonTracker:
    """A tracker half-way through a walk with fixes, its heading known."""
    rec = _rec()
    tr = PersonTracker(TrackerSettings(), rec.site)
    items = offline_order(rec.imu_chunks(), rec.fixes)
    for item in items[: len(items) // 2]:
        tr.feed(item)
        tr.drain()
    assert tr.fused.heading_known
    return tr


def test_the_trackers_fix_update_equals_the_pure_function() -> None:
    tr = _walking_tracker()
    f, s = tr.fused, tr.s
    z = f.x[:2] + np.array([0.12, -0.07])
    u, res, H = fix_update.position_update(f.x.copy(), f.P.copy(), z, 0.3, True, s)
    # The same with ekf.update and the lever-arm model: R = σ² I, gated at χ²(2).
    h, Hm = fix_model(f.x, s.lever_arm_m)
    ref = ekf.update(f.x, f.P, z - h, Hm, np.eye(2) * 0.3**2, s.gate_chi2_2d)
    assert np.array_equal(res, z - h) and np.array_equal(ref.x, u.x) and np.array_equal(ref.P, u.P)
    assert tr._position_update(f, int(f.t), z, 0.3)
    assert u.accepted and np.array_equal(f.x, u.x) and np.array_equal(f.P, u.P)


def test_the_uwb_course_update_is_ekf_update_with_twice_the_course_variance() -> None:
    tr = _walking_tracker()
    f, s = tr.fused, tr.s
    z, sig = float(f.x[2]) + 0.05, 0.08
    u = heading_update.course_update(f.x, f.P, z, sig, s)
    ref = ekf.update(
        f.x,
        f.P,
        np.array([ekf.wrap(z - f.x[2])]),
        np.array([[0.0, 0.0, 1.0]]),
        np.array([[2 * sig**2]]),
        s.gate_chi2_1d,
    )
    assert np.array_equal(u.x, ref.x) and np.array_equal(u.P, ref.P) and u.d2 == ref.d2


def test_a_range_update_is_ekf_update_with_the_range_model() -> None:
    tr = _walking_tracker()
    f, s = tr.fused, tr.s
    anchor = np.array([f.x[0] + 8.0, f.x[1] - 3.0, 2.5])
    pred, J = range_model(f.x[:2], float(f.x[2]), anchor, 1.0, s.lever_arm_m)
    r = pred + 0.1
    ru = range_update.range_update(f.x, f.P, anchor, r, 1.0, True, 0.2, 0.0, s)
    shadowed = bool(is_body_shadowed(f.x[:2], float(f.x[2]), anchor[:2]))
    var = 0.2**2 * s.shadow_variance_factor if shadowed else 0.2**2
    ref = ekf.update(f.x, f.P, np.array([r - pred]), J[None, :], np.array([[var]]), s.gate_chi2_1d)
    assert ru.update.accepted and np.array_equal(ru.update.x, ref.x) and np.array_equal(ru.update.P, ref.P)


def test_feed_of_any_item_equals_the_feed_by_kind() -> None:
    rec = _rec("warehouse_aisles")
    a = feed_all(
        PersonTracker(TrackerSettings(), rec.site), offline_order(rec.imu_chunks(), rec.fixes, rec.ranges)
    )
    tr = PersonTracker(TrackerSettings(), rec.site)
    poses = []
    for item in offline_order(rec.imu_chunks(), rec.fixes, rec.ranges):
        if isinstance(item, ImuChunk):
            tr.feed_imu(item)
        elif isinstance(item, UwbFixes):
            tr.feed_uwb_fixes(item)
        else:
            assert isinstance(item, UwbRanges)
            tr.feed_uwb_ranges(item)
        poses += tr.drain().poses
    tr.finish()
    poses += tr.drain().poses
    assert len(poses) > 1000
    assert repr(a.poses) == repr(poses)  # repr: NaN headings compare equal


def test_feeding_something_else_names_its_type() -> None:
    with pytest.raises(TypeError, match="dict"):
        PersonTracker().feed({"t": 1})  # type: ignore[arg-type]
