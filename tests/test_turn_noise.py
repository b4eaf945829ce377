"""The heading noise of a turn (``turn_heading_sigma_ratio``): a turn the gyroscope measured is only
as good as the gyroscope's scale factor, and in a hand, as the hand turning with the body."""

from __future__ import annotations

import math
from dataclasses import replace
from functools import cache

import numpy as np
import pytest

from loggers.sim import handheld_sparse, simulate
from tracker import step_update
from tracker.person import run_tracker
from tracker.settings import TrackerSettings
from tracker.types import ImuChunk

S = TrackerSettings()
OFF = replace(S, turn_heading_sigma_ratio=0.0, turn_heading_sigma_ratio_handheld=0.0)


def test_a_turn_adds_its_share_to_the_heading_variance():
    dt, q = 0.5, 2.0
    still = step_update.heading_sigma(dt, True, q, S)
    assert still == pytest.approx(S.gyro_heading_noise * math.sqrt(dt * q))
    turn = 0.8
    body = step_update.heading_sigma(dt, True, q, S, turn, handheld=False)
    hand = step_update.heading_sigma(dt, True, q, S, -turn, handheld=True)
    assert body**2 == pytest.approx(still**2 + (S.turn_heading_sigma_ratio * turn) ** 2)
    assert hand**2 == pytest.approx(still**2 + (S.turn_heading_sigma_ratio_handheld * turn) ** 2)
    assert hand > body > still
    # without gyroscope data the heading is unknown at its own rate, turn or not
    assert step_update.heading_sigma(dt, False, q, S, turn) == S.no_imu_heading_rate_sigma * dt
    # off: the gyroscope's random walk alone, exactly
    assert step_update.heading_sigma(dt, True, q, OFF, turn, True) == still


@cache
def _errors(seed: int, settings: TrackerSettings) -> tuple[float, float]:
    """Mean and p95 error (m) of the fused track at its poses' times, on a hand-held walk with 1 Hz
    fixes of 1 m, recorded by a gyroscope that over-reads every rotation by 15 %."""
    rec = simulate(handheld_sparse(seed), seed)
    imu = dict(rec.imu)
    g = imu["gyroscope"]
    imu["gyroscope"] = ImuChunk("gyroscope", g.t_ns, g.xyz * 1.15)
    out = run_tracker(imu.values(), fixes=rec.fixes, settings=settings)
    fused = [p for p in out.poses if p.source == "fused"]
    t = np.array([p.t_ns for p in fused])
    err = np.hypot(
        np.array([p.x for p in fused]) - np.interp(t, rec.truth.t_ns, rec.truth.x),
        np.array([p.y for p in fused]) - np.interp(t, rec.truth.t_ns, rec.truth.y),
    )
    return float(err.mean()), float(np.percentile(err, 95))


def test_fixes_correct_the_turns_of_a_gyroscope_with_a_scale_error():
    """With the turn term, the fixes pull a mis-scaled turn back within a few fixes; without it
    the filter trusts every turn to the gyroscope's random walk and the track stays off."""
    on = [_errors(seed, S) for seed in (0, 1)]
    off = [_errors(seed, OFF) for seed in (0, 1)]
    assert np.mean([m for m, _ in on]) < 0.95 * np.mean([m for m, _ in off])
    assert np.mean([p for _, p in on]) < np.mean([p for _, p in off])
