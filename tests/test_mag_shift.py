"""MagShift: the shift between the magnetic heading and the GF, learned from UWB courses."""

from __future__ import annotations

import math

import numpy as np

from tracker.heading_update import MagShift
from tracker.settings import TrackerSettings


def test_the_shift_is_learned_once_the_courses_agree_and_reported_when_it_moves() -> None:
    s = TrackerSettings()
    ms = MagShift(s)
    rng = np.random.default_rng(0)
    events = []
    for i in range(s.mag_shift_samples_max):
        ev = ms.add(i, 0.5 + float(rng.normal(0.0, 0.01)))
        events.append(ev)
        if i + 1 < s.mag_shift_min_samples:
            assert ms.value is None and ev is None
    assert math.isclose(ms.value or 0.0, 0.5, abs_tol=0.02)
    reported = [e for e in events if e is not None]
    assert reported[0].event == "mag_shift" and reported[0].t_ns == s.mag_shift_min_samples - 1
    # Small moves of the estimate are not events; the shift learned stays within the window.
    assert len(reported) < len(events) // 2
    # The site changes its magnetic field: the new shift takes over the window, and is reported.
    later = [ms.add(100 + i, -1.0) for i in range(s.mag_shift_samples_max)]
    assert math.isclose(ms.value or 0.0, -1.0, abs_tol=1e-9)
    assert any(e is not None and math.isclose(float(e.value), -1.0) for e in later)


def test_scattered_courses_teach_no_shift() -> None:
    s = TrackerSettings()
    ms = MagShift(s)
    for i, v in enumerate(np.linspace(-3.0, 3.0, s.mag_shift_samples_max)):
        assert ms.add(i, float(v)) is None
    assert ms.value is None
