"""β learning (Eq. 5): the Weinberg coefficient learnt from UWB stretches, outliers rejected."""

from __future__ import annotations

import numpy as np
import pytest

from tracker.settings import TrackerSettings
from tracker.steps import BetaLearner


def test_beta_learner_rejects_outliers_and_averages():
    bl = BetaLearner(TrackerSettings())
    for b in (0.45, 0.46, 0.44, 0.455, 0.445):
        assert bl.offer(b, 0.03)
    assert not bl.offer(0.8, 0.03)  # a bad UWB stretch
    assert not bl.offer(1.5, 0.03)  # implausible
    assert abs(bl.beta - 0.45) < 0.005


def test_one_noisy_window_does_not_replace_the_prior_and_many_windows_do():
    """β is the inverse-variance mean of the prior and the windows: a window of 10 % noise moves
    β a fifth of the way from the prior (σ 20 %), twenty such windows take it to theirs."""
    s = TrackerSettings()
    assert s.beta_prior == 0.47 and s.beta_prior_rel_sigma == 0.2
    bl = BetaLearner(s)
    assert bl.offer(0.38, 0.1)
    assert bl.beta == pytest.approx((0.47 * 25 + 0.38 * 100) / 125)  # 0.452, not 0.38
    plain = BetaLearner(s.replace(beta_prior_rel_sigma=0.0))
    assert plain.offer(0.38, 0.1) and plain.beta == pytest.approx(0.38)  # the paper's plain average
    rng = np.random.default_rng(0)
    for b in 0.38 * (1 + 0.03 * rng.standard_normal(19)):
        bl.offer(float(b), 0.1)
    assert bl.accepted == 20 and abs(bl.beta - 0.38) < 0.01
