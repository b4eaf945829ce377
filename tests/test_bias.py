"""Sensor bias (tracker/bias.py): gyroscope bias and gravity from the standstill average."""

from __future__ import annotations

import numpy as np

from tracker.bias import StandstillBias


def test_standstill_average_is_the_bias():
    rng = np.random.default_rng(1)
    b = StandstillBias(min_samples=50, max_gyro_bias=0.1)
    gyro = np.array([0.01, -0.02, 0.005]) + rng.normal(0, 0.003, (200, 3))
    acc = np.array([0.0, 0.0, 9.8]) + rng.normal(0, 0.05, (200, 3))
    still = np.ones(200, dtype=bool)
    still[:20] = False  # walking first: only the standstill after it counts
    b.add(acc, gyro, still)
    assert b.update()
    assert np.allclose(b.gyro, [0.01, -0.02, 0.005], atol=0.002)
    assert abs(np.linalg.norm(b.gravity) - 9.8) < 0.02
