""":func:`simulate`: one scenario and seed -> a :class:`~loggers.sim.recording.Recording`, bit for bit
reproducible.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from loggers.sim.body import _body_motion, _phone_motion, _phone_streams
from loggers.sim.gait import _compile, _Phase, _wave
from loggers.sim.helpers import _rng, _wrap
from loggers.sim.params import GRID_HZ, TRUTH_HZ, Scenario, WalkerParams
from loggers.sim.recording import RangeTruth, Recording, StepTruth, Truth
from loggers.sim.uwb import _anchor_ranges, _simulate_uwb, master_solve
from tracker.types import (
    MOTION,
    STILL,
    UwbFixes,
    UwbRanges,
)
from tracker.units import NS_PER_S

# --------------------------------------------------------------------------------------------
# simulate
# --------------------------------------------------------------------------------------------


def simulate(scenario: Scenario, seed: int = 0) -> Recording:
    """Simulate a scenario. The same (scenario, seed) gives the same recording, bit for bit."""
    sc = scenario
    phases = _compile(sc, _rng(seed, "walk"))
    body = _body_motion(sc, phases, _rng(seed, "body"))
    motion = _phone_motion(sc, body, _rng(seed, "mount"))
    t0 = int(sc.start_epoch_ns)
    duration = float(body.t[-1])
    imu, hidden = _phone_streams(sc, body, motion, seed, t0)
    # UWB ranges, the master's fixes, UWB master clock
    uw = _simulate_uwb(sc, body, seed)
    t_uwb = _master_ns(sc, t0, uw.t_phone)
    ids = [a.id for a in sc.site.anchors]
    mask = np.isfinite(uw.ranges)
    ei, ai = np.nonzero(mask)
    all_ranges = UwbRanges(t_uwb[ei], tuple(ids[k] for k in ai), uw.ranges[ei, ai])
    range_truth = RangeTruth(
        uw.true[ei, ai], uw.bias[ei, ai], uw.shadowed[ei, ai], uw.nlos[ei, ai], uw.outlier[ei, ai]
    )
    anc = np.array([[a.x, a.y, a.z] for a in sc.site.anchors])
    xy, qual, ok = master_solve(uw.ranges, anc, sc.site.tag_height_m, sc.uwb.master_min_anchors)
    t_fix = t_uwb
    if sc.uwb.fix_along_track_bias_m or sc.uwb.fix_sigma_m or sc.uwb.fix_lag_s:
        t_fix, xy, ok = _degrade_fixes(sc, body.t, body.heading, uw.t_phone, xy, ok, seed, t0)
    all_fixes = UwbFixes(
        t_fix[ok], xy[ok, 0], xy[ok, 1], np.full(int(ok.sum()), sc.site.tag_height_m), qual[ok]
    )
    empty_f = UwbFixes(np.zeros(0, np.int64), np.zeros(0), np.zeros(0))
    empty_r = UwbRanges(np.zeros(0, np.int64), (), np.zeros(0))
    # truth at TRUTH_HZ
    nt = int(math.floor(duration * TRUTH_HZ)) + 1
    tt = np.arange(nt) / TRUTH_HZ
    x = np.interp(tt, body.t, body.cx)
    y = np.interp(tt, body.t, body.cy)
    hd = np.interp(tt, body.t, body.heading)
    yaw = np.interp(tt, body.t, body.yaw)
    act = np.where(_moving_at(tt, phases), MOTION, STILL)
    vx = np.gradient(body.cx, 1.0 / GRID_HZ)
    vy = np.gradient(body.cy, 1.0 / GRID_HZ)
    speed = np.interp(tt, body.t, np.hypot(vx, vy))
    lever = sc.uwb.lever_arm_m
    steps = _step_truth(phases, sc.walker, t0)
    truth = Truth(
        t_ns=t0 + np.round(tt * NS_PER_S).astype(np.int64),
        x=x,
        y=y,
        heading=_wrap(hd),
        yaw=yaw,
        activity=act,
        tag_x=x - lever * np.cos(yaw),
        tag_y=y - lever * np.sin(yaw),
        speed=speed,
        steps=steps,
    )
    hidden["phases"] = [(p.kind, p.t0, p.t1) for p in phases]
    return Recording(
        scenario=sc,
        seed=int(seed),
        site=sc.site,
        imu=imu,
        fixes=all_fixes if sc.uwb.fixes else empty_f,
        ranges=all_ranges if sc.uwb.ranges else empty_r,
        all_fixes=all_fixes,
        all_ranges=all_ranges,
        range_truth=range_truth,
        anchor_ranges=_anchor_ranges(sc, seed),
        truth=truth,
        beta=sc.walker.beta,
        clock_offset_ns=int(sc.uwb.clock_offset_ns),
        hidden=hidden,
        t_start_ns=t0,
        t_end_ns=t0 + int(round(duration * NS_PER_S)),
    )


def _degrade_fixes(
    sc: Scenario,
    t_grid: NDArray[np.float64],
    heading: NDArray[np.float64],
    t_epoch: NDArray[np.float64],
    xy: NDArray[np.float64],
    ok: NDArray[np.bool_],
    seed: int,
    t0_ns: int,
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.bool_]]:
    """The master's fixes as a real master reports them (:class:`~loggers.sim.params.UwbParams`):
    moved ``fix_along_track_bias_m`` backward along the body's heading, with ``fix_sigma_m`` white
    noise per axis, and stamped ``fix_lag_s`` after their ranges (UWB master clock, ns).

    t_grid, heading: the body's grid (s) and walking direction (rad).  t_epoch: (E,) epoch times
    (s from the start, phone clock).  xy: (E, 2) solved fixes, m, GF.  ok: (E,) solved.
    Returns (time stamps (E,) ns, xy (E, 2), ok (E,) without fixes stamped past the walk's end)."""
    u = sc.uwb
    xy = xy.copy()
    if u.fix_along_track_bias_m:
        hd = np.interp(t_epoch, t_grid, heading)
        xy -= u.fix_along_track_bias_m * np.stack([np.cos(hd), np.sin(hd)], axis=1)
    if u.fix_sigma_m:
        xy += _fix_noise(_rng(seed, "fix_noise"), t_epoch, u.fix_sigma_m, u.fix_noise_corr_s)
    t_rep = t_epoch + u.fix_lag_s
    return _master_ns(sc, t0_ns, t_rep), xy, ok & (t_rep <= float(t_grid[-1]))


def _fix_noise(
    rng: np.random.Generator, t_s: NDArray[np.float64], sigma: float, corr_s: float
) -> NDArray[np.float64]:
    """(E, 2) fix errors (m) at the epochs t_s (s): white with std ``sigma`` per axis, or with
    ``corr_s`` > 0 first-order Gauss-Markov (e_k = ρ e_{k−1} + √(1 − ρ²) w_k, ρ = e^(−Δt/corr_s)):
    the same std at every fix, correlated over ``corr_s``."""
    w = rng.normal(0.0, sigma, (len(t_s), 2))
    if corr_s <= 0 or len(t_s) == 0:
        return w
    rho = np.exp(-np.diff(t_s, prepend=t_s[0]) / corr_s)
    e = np.empty_like(w)
    e[0] = w[0]
    for k in range(1, len(w)):
        e[k] = rho[k] * e[k - 1] + math.sqrt(1.0 - rho[k] ** 2) * w[k]
    return e


def _master_ns(sc: Scenario, t0_ns: int, t_s: NDArray[np.float64]) -> NDArray[np.int64]:
    """UWB master clock (ns) of phone-clock times t_s (s from the start, epoch t0_ns): the
    scenario's clock offset and drift."""
    drift = sc.uwb.clock_drift_ppm * 1e-6
    return t0_ns + int(sc.uwb.clock_offset_ns) + np.round(t_s * (1.0 + drift) * NS_PER_S).astype(np.int64)


def _moving_at(t: NDArray[np.float64], phases: list[_Phase]) -> NDArray[np.bool_]:
    out = np.zeros(len(t), dtype=bool)
    for p in phases:
        if p.kind == "walk" and p.walk is not None:
            out |= (t >= p.walk.t_knots[0]) & (t < p.walk.t_knots[-1])
    return out


def _step_truth(phases: list[_Phase], walker: WalkerParams, t0_ns: int) -> StepTruth:
    wave = _wave(walker.harmonic2, walker.harmonic3, walker.harmonic3_phase)
    bouts = [p.walk for p in phases if p.kind == "walk" and p.walk is not None]
    if not bouts:
        z = np.zeros(0)
        zi = np.zeros(0, dtype=np.int64)
        return StepTruth(zi, zi, z, z, z, z, z)
    ts = np.concatenate([b.t_knots[:-1] for b in bouts])
    te = np.concatenate([b.t_knots[1:] for b in bouts])
    d = np.concatenate([b.d for b in bouts])
    return StepTruth(
        t_start_ns=t0_ns + np.round(ts * NS_PER_S).astype(np.int64),
        t_end_ns=t0_ns + np.round(te * NS_PER_S).astype(np.int64),
        length_m=np.concatenate([b.lengths for b in bouts]),
        peak_to_valley=d,
        a_max=d * wave.w_max,
        a_min=d * wave.w_min,
        mismatch=np.concatenate([b.mismatch for b in bouts]),
    )
