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


def _alternating_walk(rate: float, step_s: float, steps: int, strong: float, weak: float) -> np.ndarray:
    """Vertical acceleration of steps of ``step_s`` each, one period of a sine per step, the left
    and right steps of different strength (a hand-held phone's)."""
    return _sine_steps(rate, step_s, [strong if i % 2 == 0 else weak for i in range(steps)])


def _sine_steps(rate: float, step_s: float, amps: list[float]) -> np.ndarray:
    """Vertical acceleration of steps of ``step_s`` each, one period of a sine per step, of the
    amplitudes ``amps`` (m/s²) in turn."""
    n = int(round(step_s * rate))
    one = np.sin(2 * np.pi * np.arange(n) / n)
    return np.concatenate([one * a for a in amps])


def test_a_stride_long_l_does_not_merge_the_next_walks_steps():
    # A first walk of slow, strong 1.1 s "steps" (as an IPIN log's handling before its walk)
    # teaches l a stride; the real walk's weaker steps, 0.6 s long, end in valleys shallower than
    # 0.8 of the strong ones. Judged against that l they are not of the usual length and the
    # weak valleys are refused (two steps merge into one, which keeps l at a stride); against
    # at most the population's 1.5 Hz they are steps.
    rate = 50.0
    a = np.concatenate(
        [_alternating_walk(rate, 1.1, 12, 1.6, 1.6), _alternating_walk(rate, 0.6, 40, 1.6, 1.05)]
    )
    t = (np.arange(len(a)) * 1e9 / rate).astype(np.int64)
    moving = np.ones(len(a), dtype=bool)
    t_walk = int(12 * 1.1 * 1e9)

    def found(settings: TrackerSettings) -> int:
        steps = StepDetector(rate, settings).process(t, a, moving)
        return sum(1 for s in steps if s.t_start_ns > t_walk + 2e9)  # after the walk's first steps

    assert found(TrackerSettings()) >= 40 - 4 - 2
    assert found(TrackerSettings(rhythm_length_capped=False)) <= 25  # the lock this setting breaks


def _lobes(rate: float, pieces: list[tuple[float, float]]) -> np.ndarray:
    """Half-sine lobes of (amplitude m/s², seconds) one after the other."""
    return np.concatenate(
        [
            amp * np.sin(np.pi * np.arange(1, int(round(s * rate)) + 1) / (int(round(s * rate)) + 1))
            for amp, s in pieces
        ]
    )


def test_a_short_dip_before_the_valley_does_not_lose_the_step():
    # A phone in a trouser pocket (Oxford step-counter trace Pixel_Jamie_Hard_FrontPocket_1, as
    # the prefilter gives it): every other step, the far leg's, is a peak, a dip 0.22 s after the
    # peak began (too soon for a step, deep enough for a valley), a tiny bump and then its
    # valley. Refused at the dip, the step was lost (268 steps counted as 216); waiting for the
    # valley finds it.
    rate = 400.0
    regular = [(3.0, 0.25), (-3.0, 0.25)] * 6
    stride = [(3.8, 0.33), (-5.8, 0.21), (4.2, 0.17), (-2.3, 0.05), (0.3, 0.03), (-2.5, 0.26)]
    a = _lobes(rate, regular + stride * 20 + [(1.0, 0.2)])
    t = (np.arange(len(a)) * 1e9 / rate).astype(np.int64)
    moving = np.ones(len(a), dtype=bool)

    def found(settings: TrackerSettings) -> int:
        det = StepDetector(rate, settings)
        det.prefilter = lambda x: x.copy()  # the lobes as the prefilter gives them
        return len(det.process(t, a, moving))

    assert found(TrackerSettings()) >= 6 + 40 - 2
    assert found(TrackerSettings(short_valley_waits=False)) <= 6 + 20 + 2


def test_a_weak_step_among_strong_ones_is_a_step():
    # Every fifth step 0.35 of the others (a hand-held or swinging phone's step-to-step spread):
    # inside the walking rhythm 0.3 of the reference finds it; 0.5 (before the twenty-fourth
    # session) refused every one.
    rate = 100.0
    a = _sine_steps(rate, 0.55, [2.0, 2.0, 2.0, 2.0, 0.7] * 10)
    t = (np.arange(len(a)) * 1e9 / rate).astype(np.int64)
    moving = np.ones(len(a), dtype=bool)

    def found(settings: TrackerSettings) -> int:
        return len(StepDetector(rate, settings).process(t, a, moving))

    assert found(TrackerSettings()) >= 50 - 2
    assert found(TrackerSettings(rhythm_threshold_ratio=0.5)) <= 40 + 1
