"""UwbCourse: when the UWB course over a straight stretch is measured (Eq. 11), and what it measures."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from tracker.heading_update import UwbCourse
from tracker.settings import TrackerSettings

S = TrackerSettings()
SPEED = 1.4  # m/s
COURSE = math.radians(30.0)


def _front(
    turn_rate: float = 0.0, moving: bool = True, covered: bool = True, steps: int = 5
) -> SimpleNamespace:
    """A front end walking straight (Θ turning at turn_rate rad/s; ``steps`` steps in any window),
    duck-typed."""
    theta = SimpleNamespace(at_time=lambda t: turn_rate * t / 1e9)
    return SimpleNamespace(
        moving_at=lambda t: moving,
        imu_covers=lambda t0, t1: covered,
        steps_between=lambda t0, t1: steps,
        theta=theta,
    )


def _hist(n: int = 5, rate: float = 10.0) -> SimpleNamespace:
    """A UWB history along the course at SPEED: the mean of n fixes, σ 0.1 m."""
    u = np.array([math.cos(COURSE), math.sin(COURSE)])
    return SimpleNamespace(position=lambda t: (SPEED * t / 1e9 * u, 0.1, n), rate=lambda: rate)


def test_a_straight_walk_measures_its_course_once_per_window_and_spacing() -> None:
    c = UwbCourse(S)
    t = int(20e9)
    got = c.measure(t, _front(), _hist())
    assert got is not None
    z, sig, ta = got
    assert z == pytest.approx(COURSE, abs=1e-9) and 0 < sig < 0.2
    assert ta == t - int(S.uwb_heading_window_s * 1e9)
    wait = S.uwb_heading_window_s * S.uwb_heading_spacing
    assert c.measure(t + int(0.5 * wait * 1e9), _front(), _hist()) is None
    assert c.measure(t + int(wait * 1e9), _front(), _hist()) is not None


def test_no_course_in_a_turn_standing_still_over_an_imu_gap_without_steps_or_from_single_fixes_at_a_high_rate() -> (
    None
):
    t = int(20e9)
    turning = 2.0 * S.uwb_heading_max_turn / S.uwb_heading_window_s
    assert UwbCourse(S).measure(t, _front(turn_rate=turning), _hist()) is None
    assert UwbCourse(S).measure(t, _front(moving=False), _hist()) is None
    assert UwbCourse(S).measure(t, _front(covered=False), _hist()) is None
    # moving at the window's end after standing (a blip of motion): the chord is the fixes' noise
    assert UwbCourse(S).measure(t, _front(steps=S.uwb_heading_min_steps - 1), _hist()) is None
    assert UwbCourse(S).measure(t, _front(steps=S.uwb_heading_min_steps), _hist()) is not None
    assert UwbCourse(S).measure(t, _front(), _hist(n=1, rate=10.0)) is None
    assert UwbCourse(S).measure(t, _front(), _hist(n=1, rate=1.0)) is not None  # 1 Hz: one fix will do
    # A measurement refused does not count for the spacing.
    c = UwbCourse(S)
    assert c.measure(t, _front(moving=False), _hist()) is None and c.last_t is None


def test_the_course_is_carried_to_the_stretchs_end_by_the_gyro() -> None:
    """Turning slowly: the chord's course is the heading at mid-stretch; z is at its end."""
    rate = 0.5 * S.uwb_heading_max_turn / S.uwb_heading_window_s
    got = UwbCourse(S).measure(int(20e9), _front(turn_rate=rate), _hist())
    assert got is not None
    assert got[0] == pytest.approx(COURSE + 0.5 * rate * S.uwb_heading_window_s, abs=1e-9)
