"""The simulator's hand-held phone (grip, re-grips, sway, the arm's damping) and its degraded UWB
fixes (sparse and noisy, lagging, biased along the track), measured from the simulated sensors."""

from __future__ import annotations

import math
from dataclasses import replace
from functools import cache

import numpy as np
import pytest

from loggers.sim import (
    GRAVITY,
    MOUNTS,
    SCENARIOS,
    HandHold,
    Recording,
    Scenario,
    UwbParams,
    handheld_sparse,
    lagging_fixes,
    paper_line,
    paper_loop,
    simulate,
)
from loggers.sim.params import Mount

#: A hand-held grip with nothing random: 35° left of the walking direction, 50° pitch, no re-grip,
#: no pitch or roll sway (which would turn the pitched top sideways), the default stride yaw sway.
STEADY = HandHold(
    pitch_deg=(50.0, 50.0),
    offset_deg=35.0,
    offset_sigma_deg=0.0,
    regrip_per_min=0.0,
    wander_deg=0.0,
    sway_stride_deg=(HandHold().sway_stride_deg[0], 0.0, 0.0),
    sway_step_deg=(0.0, 0.0, 0.0),
)


def _held(sc: Scenario, hold: HandHold) -> Scenario:
    """``sc`` with a hand-held phone of grip ``hold``, a perfect phone (no noise, bias drift or gaps)
    and an exact gravity stream (the split mode with no leak), for physics checks."""
    mount = replace(MOUNTS["handheld"], hold=hold)
    return sc.with_phone(
        mount=mount,
        acc_noise=0.0,
        gyro_noise=0.0,
        gyro_bias_walk=0.0,
        gap_prob_per_s=0.0,
        mag_noise_uT=0.0,
        gravity_mode="split",
        gravity_leak=0.0,
    )


def _quiet(sc: Scenario, mount: str | Mount) -> Scenario:
    return sc.with_phone(
        mount=mount,
        acc_noise=0.0,
        gyro_noise=0.0,
        gyro_bias_walk=0.0,
        gap_prob_per_s=0.0,
        mag_noise_uT=0.0,
        gravity_mode="split",
        gravity_leak=0.0,
    )


def compass(rec: Recording) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tilt-compensated compass of the phone's top (y) axis, from the magnetometer (iron removed,
    paper site: no racks) and the exact gravity stream: times (ns), heading of the top axis
    projected on the horizontal (rad, GF, unwrapped) and its pitch above the horizontal (rad)."""
    mag = rec.imu["magnetometer"]
    grav = rec.imu["gravity"]
    h = np.linalg.solve(rec.hidden["soft_iron"], (mag.xyz - rec.hidden["hard_iron_uT"]).T).T
    up = np.stack([np.interp(mag.t_ns, grav.t_ns, grav.xyz[:, j]) for j in range(3)], axis=1)
    up /= np.linalg.norm(up, axis=1, keepdims=True)
    n = h - np.sum(h * up, axis=1, keepdims=True) * up
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    w = np.cross(up, n)  # 90° CCW of magnetic north
    heading = rec.hidden["declination_rad"] + np.arctan2(w[:, 1], n[:, 1])
    return mag.t_ns, np.unwrap(heading), np.arcsin(np.clip(up[:, 1], -1.0, 1.0))


def wrap(a: np.ndarray) -> np.ndarray:
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def walk_heading_at(rec: Recording, t_ns: np.ndarray) -> np.ndarray:
    return np.interp(t_ns, rec.truth.t_ns, np.unwrap(rec.truth.heading))


def stride_phase_at(rec: Recording, t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The gait's stride phase π·(steps since the bout began) at t_ns, and where it is mid-bout
    (at least two steps from either end of a walking bout, where the gait envelope is 1)."""
    st = rec.truth.steps
    new_bout = np.concatenate([[True], st.t_start_ns[1:] != st.t_end_ns[:-1]])
    bout = np.cumsum(new_bout) - 1
    first = np.array([np.flatnonzero(bout == b)[0] for b in range(bout[-1] + 1)])
    last = np.array([np.flatnonzero(bout == b)[-1] for b in range(bout[-1] + 1)])
    k = np.clip(np.searchsorted(st.t_start_ns, t_ns, side="right") - 1, 0, len(st) - 1)
    frac = (t_ns - st.t_start_ns[k]) / (st.t_end_ns[k] - st.t_start_ns[k])
    inside = (frac >= 0) & (frac <= 1)
    mid = inside & (k - first[bout[k]] >= 2) & (last[bout[k]] - k >= 2)
    return np.pi * (k - first[bout[k]] + frac), mid


@cache
def steady_line(yaw_sway_deg: float | None = None, **changes: float) -> Recording:
    hold = STEADY if yaw_sway_deg is None else replace(STEADY, sway_stride_deg=(yaw_sway_deg, 0.0, 0.0))
    return simulate(_held(paper_line(2), replace(hold, **changes)), 2)


# ---------------------------------------------------------------------------------------------
# Defaults: what existed before is unchanged
# ---------------------------------------------------------------------------------------------


def test_new_fix_options_are_off_by_default_and_in_the_existing_scenarios() -> None:
    u = UwbParams()
    assert (u.fix_sigma_m, u.fix_lag_s, u.fix_along_track_bias_m) == (0.0, 0.0, 0.0)
    for name in ("paper_line", "paper_loop", "warehouse_aisles"):
        sc = SCENARIOS[name](0)
        assert (sc.uwb.fix_sigma_m, sc.uwb.fix_lag_s, sc.uwb.fix_along_track_bias_m) == (0.0, 0.0, 0.0)
        assert sc.phone.mount_spec().hold is None
    for name in ("paper_zup", "belt_upright", "pocket", "hand"):
        assert MOUNTS[name].hold is None
    # with the options off a fix is stamped at the epoch of the ranges it was solved from
    rec = simulate(paper_line(1), 1)
    assert np.isin(rec.fixes.t_ns, rec.all_ranges.t_ns).all()
    assert "hand_grips" not in rec.hidden


# ---------------------------------------------------------------------------------------------
# Hand-held phone
# ---------------------------------------------------------------------------------------------


def test_handheld_phone_points_its_top_at_the_grips_offset_from_the_walking_direction() -> None:
    rec = steady_line()
    t, heading, pitch = compass(rec)
    _, mid = stride_phase_at(rec, t)
    off = wrap(heading - walk_heading_at(rec, t))
    assert mid.sum() > 500
    # the walk's mean offset is the grip's (sway and tremor average out), standing still too
    assert abs(math.degrees(np.mean(off[mid])) - 35.0) < 1.0
    still = (t - rec.t_start_ns) < 14e9
    assert abs(math.degrees(np.median(off[still])) - 35.0) < 0.5
    # pitched 50° up (the scenario's random clip tilt adds a few degrees at most)
    assert abs(math.degrees(np.median(pitch[still])) - 50.0) < 8.0


def test_regrips_move_the_offset_and_pitch_to_each_new_grip() -> None:
    hold = replace(HandHold(), regrip_per_min=6.0, wander_deg=4.0)
    rec = simulate(_held(paper_loop(3), hold), 3)
    grips = rec.hidden["hand_grips"]
    assert len(grips["t_s"]) >= 4
    assert np.std(np.degrees(grips["offset_rad"])) > 5.0  # tens of degrees apart
    t, heading, pitch = compass(rec)
    ts = (t - rec.t_start_ns) / 1e9
    off = wrap(heading - walk_heading_at(rec, t))
    starts = np.concatenate([[0.0], grips["t_s"]])
    ends = np.concatenate([grips["t_s"], [rec.duration_s]])
    checked = 0
    for k, (a, b) in enumerate(zip(starts, ends, strict=True)):
        sel = (ts > a + hold.regrip_s + 0.5) & (ts < b - 0.5)
        if sel.sum() < 50:
            continue
        checked += 1
        # within the wander (4°), the sway's asymmetries and the clip tilt
        assert abs(math.degrees(np.median(wrap(off[sel] - grips["offset_rad"][k])))) < 8.0
        assert abs(math.degrees(np.median(pitch[sel] - grips["pitch_rad"][k]))) < 10.0
    assert checked >= 3


@pytest.mark.parametrize("sway_deg", [0.0, 5.0, 11.5])
def test_handheld_yaw_sways_at_stride_frequency_by_the_configured_amplitude(sway_deg: float) -> None:
    rec = steady_line(sway_deg)
    t, heading, _ = compass(rec)
    phase, mid = stride_phase_at(rec, t)
    resid = wrap(heading - walk_heading_at(rec, t))[mid]
    # least squares: resid = c + a cos(π s) + b sin(π s)
    basis = np.stack([np.ones(mid.sum()), np.cos(phase[mid]), np.sin(phase[mid])], axis=1)
    c, a, b = np.linalg.lstsq(basis, resid, rcond=None)[0]
    assert math.degrees(math.hypot(a, b)) == pytest.approx(sway_deg, abs=0.3 + 0.1 * sway_deg)
    if sway_deg:
        # in anti-phase with the pelvis's yaw cos(π s) (the thorax turns against it)
        assert a < 0 and abs(b) < 0.3 * abs(a)


def test_handheld_vertical_acceleration_is_the_body_centres_damped_and_delayed_by_the_arm() -> None:
    # a phone at the body centre (no lever arm) feels the pelvis's own vertical acceleration
    centre = Mount(MOUNTS["paper_zup"].rotation, offset_m=(0.0, 0.0, 0.0))
    belt = simulate(_quiet(paper_line(2), centre), 2)
    # the arm alone: no stride bob, no shake
    hand = steady_line(stride_acc_vertical=0.0, shake_acc=0.0)
    hold = STEADY

    def vertical(rec: Recording) -> tuple[np.ndarray, np.ndarray]:
        acc, grav = rec.imu["accelerometer"], rec.imu["gravity"]
        return acc.t_ns, np.sum((acc.xyz - rec.hidden["acc_bias"]) * grav.xyz, axis=1) / GRAVITY

    tb, vb = vertical(belt)
    th, vh = vertical(hand)
    assert np.array_equal(tb, th)  # same sample times: the same seed
    _, mid = stride_phase_at(hand, th)
    dt = float(np.median(np.diff(tb))) / 1e9
    idx = np.flatnonzero(mid)
    idx = idx[idx + 16 < len(vh)]
    corr = [np.corrcoef(vb[idx], vh[idx + k])[0, 1] for k in range(16)]
    best = int(np.argmax(corr))
    # a 6 Hz 2nd-order low-pass delays the ~1.8 Hz step by ~40 ms
    assert 0.02 < best * dt < 0.12
    ratio = np.std(vh[mid]) / np.std(vb[mid])
    assert 0.85 * hold.vertical_gain < ratio < hold.vertical_gain


# ---------------------------------------------------------------------------------------------
# Degraded fixes
# ---------------------------------------------------------------------------------------------


def _fix_errors(rec: Recording, shift_s: float) -> np.ndarray:
    """Distances (m) of each fix to the blinker's true position ``shift_s`` before its time stamp."""
    fx = rec.fixes
    tp = rec.uwb_to_phone_ns(fx.t_ns) - int(round(shift_s * 1e9))
    tx, ty = rec.tag_truth_at(tp)
    return np.hypot(fx.x - tx, fx.y - ty)


def _best_shift(rec: Recording) -> float:
    """The time shift (s) that puts the fixes closest to the blinker's true track (moving only)."""
    shifts = np.arange(-0.2, 0.61, 0.01)
    speed = np.interp(rec.uwb_to_phone_ns(rec.fixes.t_ns), rec.truth.t_ns, rec.truth.speed)
    walk = speed > 0.8
    return float(shifts[int(np.argmin([np.mean(_fix_errors(rec, s)[walk]) for s in shifts]))])


def test_lagged_fixes_trail_the_blinker_by_the_lag() -> None:
    base = paper_loop(4)
    plain = simulate(base, 4)
    lagged = simulate(base.with_uwb(fix_lag_s=0.25), 4)
    # the body's shadow already pushes plain fixes a little behind the walker
    assert 0.0 <= _best_shift(plain) < 0.2
    assert _best_shift(lagged) - _best_shift(plain) == pytest.approx(0.25, abs=0.03)
    # the same solves, stamped later; the last ones, stamped past the end, are dropped
    n = len(lagged.fixes)
    assert n < len(plain.fixes)
    assert np.array_equal(lagged.fixes.x, plain.fixes.x[:n])
    assert np.all(np.abs(lagged.fixes.t_ns - plain.fixes.t_ns[:n] - 250_000_000) <= 1)
    # the ranges are not delayed
    assert np.array_equal(lagged.ranges.t_ns, plain.ranges.t_ns)
    # and the lagging_fixes scenario is paper_loop's walk with the lag
    sc = lagging_fixes(4)
    assert sc.uwb.fix_lag_s == 0.2 and sc.plan == paper_loop(4).plan and sc.walker == paper_loop(4).walker


def test_along_track_bias_moves_fixes_behind_the_walker() -> None:
    base = paper_line(5)
    plain = simulate(base, 5)
    biased = simulate(base.with_uwb(fix_along_track_bias_m=0.4), 5)
    d = np.stack([biased.fixes.x - plain.fixes.x, biased.fixes.y - plain.fixes.y], axis=1)
    _, _, hd = plain.truth_at(plain.uwb_to_phone_ns(plain.fixes.t_ns))
    along = d[:, 0] * np.cos(hd) + d[:, 1] * np.sin(hd)
    across = -d[:, 0] * np.sin(hd) + d[:, 1] * np.cos(hd)
    assert np.median(along) == pytest.approx(-0.4, abs=0.01)
    assert np.median(np.abs(across)) < 0.01


def test_sparse_fixes_come_at_one_hertz_with_one_metre_of_noise() -> None:
    errs, dts = [], []
    for seed in (0, 1, 2):
        rec = simulate(handheld_sparse(seed), seed)
        fx = rec.fixes
        dts.append(np.diff(fx.t_ns) / 1e9)
        tx, ty = rec.tag_truth_at(rec.uwb_to_phone_ns(fx.t_ns))
        errs.append(np.stack([fx.x - tx, fx.y - ty], axis=1))
        assert len(fx) > 0.9 * rec.duration_s
    dt = np.concatenate(dts)
    e = np.concatenate(errs)
    assert np.median(dt) == pytest.approx(1.0, abs=0.01)
    assert len(e) > 250
    # σ = 1 m per axis on top of the master's own few centimetres
    assert np.all((np.std(e, axis=0) > 0.85) & (np.std(e, axis=0) < 1.2))
    assert np.all(np.abs(np.mean(e, axis=0)) < 0.25)
    assert handheld_sparse(0).phone.mount == "handheld"


def test_the_bench_holds_the_hand_held_and_lagging_scenarios_to_their_fixes() -> None:
    from server.cli.bench_scenarios import target_checks
    from server.cli.bench_settings import DEFAULT_SCENARIOS, HARD_FIXES

    assert set(HARD_FIXES) <= set(DEFAULT_SCENARIOS)

    def stats(fused_mean: float, fused_p95: float) -> dict:
        src = {"uwb": (1.0, 2.0), "fused": (fused_mean, fused_p95), "pdr": (5.0, 9.0)}
        return {"time": {k: {"mean": m, "p95": p} for k, (m, p) in src.items()}}

    better = target_checks(stats(0.9, 1.9), "handheld_sparse")
    assert better["fused_mean <= uwb_mean"]["holds"] and better["fused_p95 <= uwb_p95"]["holds"]
    worse_tail = target_checks(stats(0.9, 2.1), "handheld_sparse")
    assert worse_tail["fused_mean <= uwb_mean"]["holds"] and not worse_tail["fused_p95 <= uwb_p95"]["holds"]
    assert "fused_p95 <= uwb_p95" not in target_checks(stats(0.9, 2.1), "paper_line")
