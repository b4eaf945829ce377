"""β learning (Eq. 5): the Weinberg coefficient learnt from UWB stretches, outliers rejected."""

from __future__ import annotations

from tracker.settings import TrackerSettings
from tracker.steps import BetaLearner


def test_beta_learner_rejects_outliers_and_averages():
    bl = BetaLearner(TrackerSettings())
    for b in (0.45, 0.46, 0.44, 0.455, 0.445):
        assert bl.offer(b, 0.03)
    assert not bl.offer(0.8, 0.03)  # a bad UWB stretch
    assert not bl.offer(1.5, 0.03)  # implausible
    assert abs(bl.beta - 0.45) < 0.005
