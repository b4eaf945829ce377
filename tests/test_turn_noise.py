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

#: The initial heading from the UWB course alone (not also from the walk's shape,
#: tracker/heading_path.py): both runs then start from the same heading, and what differs is the
#: turn term. With the walk's shape too (the default) the turn term still gives 1.02 m against
#: 1.08 m mean (p95 2.10 against 2.41 m), but on seed 0 0.975 m against 0.952 m: the walk's shape,
#: fitted over turns the gyroscope over-reads by 15 %, sets another initial heading. And the fix
#: offset's pairs take their turn from the fused heading: with the gyroscope's turn (the default,
#: ``fix_offset_gyro_turn``, which this gyroscope over-reads too) the turn term gives 1.041 m
#: against 1.087 m mean, but on seed 3 1.109 m against 1.099 m.
S = TrackerSettings(heading_path_init=False, fix_offset_gyro_turn=False)
OFF = replace(S, turn_heading_sigma_ratio=0.0, turn_heading_sigma_ratio_handheld=0.0)


def test_a_turn_adds_its_share_to_the_heading_variance():
    dt, q = 0.5, 2.0
    still = step_update.heading_sigma(dt, True, q, S)
    assert still == pytest.approx(S.gyro_heading_noise * math.sqrt(dt * q))
    turn2 = 0.8**2
    body = step_update.heading_sigma(dt, True, q, S, turn2, handheld=False)
    hand = step_update.heading_sigma(dt, True, q, S, turn2, handheld=True)
    assert body**2 == pytest.approx(still**2 + S.turn_heading_sigma_ratio**2 * turn2)
    assert hand**2 == pytest.approx(still**2 + S.turn_heading_sigma_ratio_handheld**2 * turn2)
    assert hand > body > still
    # without gyroscope data the heading is unknown at its own rate, turn or not
    assert step_update.heading_sigma(dt, False, q, S, turn2) == S.no_imu_heading_noise * math.sqrt(dt)
    # off: the gyroscope's random walk alone, exactly
    assert step_update.heading_sigma(dt, True, q, OFF, turn2, True) == still


def _whole_turn_share(pieces: int, settings: TrackerSettings, turn: float = math.pi / 2) -> float:
    """Σ of the pieces' shares (rad²) of one turn made at a steady rate over 1 s."""
    T, total = 0.0, 0.0
    for _ in range(pieces):
        T, share = step_update.turn_share(T, turn / pieces, 1.0 / pieces, settings)
        total += share
    return total


def test_a_turn_counts_as_one_however_the_fixes_split_it():
    """A quarter turn in one prediction, or split by steps and 1 Hz or 10 Hz fixes, adds about its
    whole square: the turn term does not fade with the fix rate."""
    whole = (math.pi / 2) ** 2
    assert _whole_turn_share(1, S) == pytest.approx(whole)
    for pieces in (2, 5, 10, 40):
        assert 0.8 * whole < _whole_turn_share(pieces, S) <= whole
    # counted piece by piece (no memory), ten pieces would add a tenth of it
    alone = replace(S, turn_heading_memory_s=0.0)
    assert _whole_turn_share(10, alone) == pytest.approx(whole / 10)
    # turning back adds nothing: a scale error cancels on the way back
    T, _ = step_update.turn_share(0.0, 0.5, 0.25, S)
    assert step_update.turn_share(T, -0.5, 0.25, S)[1] == 0.0
    # a turn long ago is forgotten
    T, _ = step_update.turn_share(0.0, 1.0, 0.5, S)
    assert step_update.turn_share(T, 0.1, 60.0, S)[1] == pytest.approx(0.01, rel=1e-6)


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
    seeds = (0, 1, 2, 3)
    on = [_errors(seed, S) for seed in seeds]
    off = [_errors(seed, OFF) for seed in seeds]
    assert all(a[0] < b[0] for a, b in zip(on, off, strict=True))  # every walk's mean
    assert np.mean([m for m, _ in on]) < 0.97 * np.mean([m for m, _ in off])  # 0.958 here
    assert np.mean([p for _, p in on]) < np.mean([p for _, p in off])
