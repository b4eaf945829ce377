"""Step detection (Section III.C) and the Weinberg step length (Eq. 4)."""

from __future__ import annotations

import numpy as np
from helpers import walk_signal

from tracker.settings import TrackerSettings
from tracker.steps import StepDetector, weinberg_length


def test_weinberg_length_is_beta_times_fourth_root():
    assert abs(weinberg_length(0.5, 3.0, -1.0) - 0.5 * 4.0**0.25) < 1e-12


def test_steps_of_a_regular_walk_are_all_found():
    t, a = walk_signal()
    det = StepDetector(80.0, TrackerSettings())
    steps = det.process(t, a, np.ones(len(t), dtype=bool))
    expected = 20.0 * 1.8
    assert abs(len(steps) - expected) <= 2
    # l adapts from the initial 80/1.5 samples to the walk's 80/1.8
    assert abs(det.l - 80 / 1.8) < 3


def test_no_steps_while_standing_still():
    t, a = walk_signal()
    det = StepDetector(80.0, TrackerSettings())
    assert det.process(t, a, np.zeros(len(t), dtype=bool)) == []


def test_chunking_does_not_change_the_steps():
    t, a = walk_signal(seconds=12.0)
    moving = np.ones(len(t), dtype=bool)
    whole = StepDetector(80.0, TrackerSettings()).process(t, a, moving)
    det = StepDetector(80.0, TrackerSettings())
    parts = []
    for lo in range(0, len(t), 7):
        parts += det.process(t[lo : lo + 7], a[lo : lo + 7], moving[lo : lo + 7])
    assert [(s.t_start_ns, s.t_end_ns) for s in parts] == [(s.t_start_ns, s.t_end_ns) for s in whole]


def test_slowing_down_does_not_lose_the_steps():
    # Amplitude halves (steps ~16 % shorter): the 0.8 thresholds alone would refuse them.
    t1, a1 = walk_signal(seconds=10, amp=3.0)
    t2, a2 = walk_signal(seconds=10, amp=1.2, freq=1.5, seed=1)
    t = np.concatenate([t1, t2 + t1[-1] + int(12.5e6)])
    a = np.concatenate([a1, a2])
    steps = StepDetector(80.0, TrackerSettings()).process(t, a, np.ones(len(t), dtype=bool))
    assert len(steps) >= 18 + 15 - 3
