"""Step detection (Section III.C), Weinberg length (Eq. 4), β learning (Eq. 5), activity (Eq. 1-2)."""

from __future__ import annotations

import numpy as np

from tracker.activity import ActivityDetector, window_cov_trace
from tracker.settings import TrackerSettings
from tracker.steps import BetaLearner, StepDetector, weinberg_length


def _walk(rate=80.0, freq=1.8, seconds=20.0, amp=2.5, seed=0):
    rng = np.random.default_rng(seed)
    n = int(seconds * rate)
    t = (np.arange(n) / rate * 1e9).astype(np.int64)
    ph = 2 * np.pi * freq * np.arange(n) / rate
    a = amp * (np.sin(ph) + 0.3 * np.sin(2 * ph + 0.5)) + rng.normal(0, 0.1, n)
    return t, a


def test_weinberg_length_is_beta_times_fourth_root():
    assert abs(weinberg_length(0.5, 3.0, -1.0) - 0.5 * 4.0**0.25) < 1e-12


def test_steps_of_a_regular_walk_are_all_found():
    t, a = _walk()
    det = StepDetector(80.0, TrackerSettings())
    steps = det.process(t, a, np.ones(len(t), dtype=bool))
    expected = 20.0 * 1.8
    assert abs(len(steps) - expected) <= 2
    # l adapts from the initial 80/1.5 samples to the walk's 80/1.8
    assert abs(det.l - 80 / 1.8) < 3


def test_no_steps_while_standing_still():
    t, a = _walk()
    det = StepDetector(80.0, TrackerSettings())
    assert det.process(t, a, np.zeros(len(t), dtype=bool)) == []


def test_chunking_does_not_change_the_steps():
    t, a = _walk(seconds=12.0)
    moving = np.ones(len(t), dtype=bool)
    whole = StepDetector(80.0, TrackerSettings()).process(t, a, moving)
    det = StepDetector(80.0, TrackerSettings())
    parts = []
    for lo in range(0, len(t), 7):
        parts += det.process(t[lo : lo + 7], a[lo : lo + 7], moving[lo : lo + 7])
    assert [(s.t_start_ns, s.t_end_ns) for s in parts] == [(s.t_start_ns, s.t_end_ns) for s in whole]


def test_slowing_down_does_not_lose_the_steps():
    # Amplitude halves (steps ~16 % shorter): the 0.8 thresholds alone would refuse them.
    t1, a1 = _walk(seconds=10, amp=3.0)
    t2, a2 = _walk(seconds=10, amp=1.2, freq=1.5, seed=1)
    t = np.concatenate([t1, t2 + t1[-1] + int(12.5e6)])
    a = np.concatenate([a1, a2])
    steps = StepDetector(80.0, TrackerSettings()).process(t, a, np.ones(len(t), dtype=bool))
    assert len(steps) >= 18 + 15 - 3


def test_window_covariance_trace_known_answer():
    x = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    tr = window_cov_trace(x, 4)
    assert abs(tr[-1] - 1.0) < 1e-12  # variance of 0,2,0,2


def test_activity_detector_tells_still_from_motion():
    rng = np.random.default_rng(0)
    still = np.tile([0.0, 0.0, 9.81], (400, 1)) + rng.normal(0, 0.03, (400, 3))
    t, a = _walk(seconds=5)
    walk = np.tile([0.0, 0.0, 9.81], (len(a), 1))
    walk[:, 2] += a
    acc = np.vstack([still, walk])
    gyro = np.vstack([rng.normal(0, 0.005, (400, 3)), rng.normal(0, 0.3, (len(a), 3))])
    det = ActivityDetector(0.12, 0.015, "any", 400)
    moving, _, _ = det.classify(acc, gyro, 120)
    assert not moving[50:400].any()
    assert moving[400 + 120 :].all()


def test_beta_learner_rejects_outliers_and_averages():
    bl = BetaLearner(TrackerSettings())
    for b in (0.45, 0.46, 0.44, 0.455, 0.445):
        assert bl.offer(b, 0.03)
    assert not bl.offer(0.8, 0.03)  # a bad UWB stretch
    assert not bl.offer(1.5, 0.03)  # implausible
    assert abs(bl.beta - 0.45) < 0.005
