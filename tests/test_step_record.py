"""StepRecord: the steps the filter has applied give the walking speed, the stride and the last length."""

from __future__ import annotations

import math

import pytest

from tracker.settings import TrackerSettings
from tracker.step_update import StepRecord

S = TrackerSettings()


def _walk(rec: StepRecord, n: int, dur_s: float, length: float, t0_s: float = 0.0) -> list[bool]:
    ends = []
    for i in range(n):
        t0 = int((t0_s + i * dur_s) * 1e9)
        ends.append(rec.add(t0, t0 + int(dur_s * 1e9), length, False, S))
    return ends


def test_every_second_step_ends_a_stride_and_a_step_found_late_does_not_time_it() -> None:
    rec = StepRecord()
    assert math.isnan(rec.last_length) and rec.speed(0, S) == 0.0
    assert _walk(rec, 4, 0.5, 0.7) == [False, True, False, True]
    assert rec.stride.stride_ns == int(1e9)
    assert not rec.add(int(2e9), int(2.6e9), 0.8, True, S)  # found late: no stride, but applied
    assert rec.last_length == 0.8 and rec.stride.stride_ns == int(1e9)


def test_the_speed_is_the_steps_of_the_last_window_over_its_length() -> None:
    rec = StepRecord()
    _walk(rec, 40, 0.5, 0.7)  # 1.4 m/s for 20 s
    t_end = int(20e9)
    # within a step's length over the window (a step ending at the window's start counts)
    assert rec.speed(t_end, S) == pytest.approx(1.4, abs=0.7 / S.speed_window_s + 1e-9)
    assert rec.speed(None, S) == 0.0
    # Standing still afterwards: the window empties.
    assert rec.speed(t_end + int((S.speed_window_s + 0.01) * 1e9), S) == 0.0


def test_only_the_steps_of_the_speed_history_are_kept() -> None:
    rec = StepRecord()
    n = int(3 * S.speed_history_s / 0.5)
    _walk(rec, n, 0.5, 0.7)
    newest = rec.recent[-1][0]
    assert rec.recent[0][0] >= newest - S.speed_history_s * 1e9
    assert len(rec.recent) <= S.speed_history_s / 0.5 + 1


def test_the_chord_spread_grows_with_the_distance_walked_straight_not_its_square_root():
    """With the heading unknown, N steps of L straight ahead put the walker N·L away in some
    direction: the variance added reaches (N·L)²/2 per axis (a heading uniform on the circle),
    never less than Δs² per share, and walking back adds no more than the random walk's floor."""
    from tracker.step_update import chord_spread

    chord, added = (0.0, 0.0), 0.0
    incs = []
    for _ in range(10):
        chord, added, inc = chord_spread(chord, added, 0.7, 0.3)
        incs.append(inc)
    assert abs(added - (10 * 0.7) ** 2 / 2) < 1e-9
    assert all(i >= 0.7**2 - 1e-12 for i in incs) and incs[-1] > incs[2]
    before = added
    for _ in range(10):  # back the same way: the chord shrinks, the variance does not
        chord, added, inc = chord_spread(chord, added, 0.7, 0.3 + math.pi)
        assert abs(inc - 0.49) < 1e-12
    assert abs(math.hypot(*chord)) < 1e-9 and added == pytest.approx(before + 10 * 0.49)
