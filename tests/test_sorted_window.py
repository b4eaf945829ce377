"""SortedWindow: the running median and trimmed mean equal those of the last n values, sorted anew."""

from __future__ import annotations

import statistics

import numpy as np

from tracker.windows import SortedWindow


def test_median_and_trimmed_mean_equal_those_of_the_last_values_sorted_anew() -> None:
    rng = np.random.default_rng(0)
    w, seen = SortedWindow(25), []
    for v in rng.exponential(1.0, 200).tolist() + [3.0] * 30:  # ties too
        w.add(v)
        seen.append(v)
        last = seen[-25:]
        assert len(w) == len(last)
        assert w.median() == statistics.median(last)
        m = max(1, int(len(last) * 0.8))
        assert w.trimmed_mean(0.8) == sum(sorted(last)[:m]) / m
    assert np.isnan(SortedWindow(3).trimmed_mean(0.8))
