"""Activity detection (Eq. 1-2, Section III.A): window covariance trace, still versus motion."""

from __future__ import annotations

import numpy as np
from helpers import walk_signal

from tracker.activity import ActivityDetector, window_cov_trace


def test_window_covariance_trace_known_answer():
    x = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    tr = window_cov_trace(x, 4)
    assert abs(tr[-1] - 1.0) < 1e-12  # variance of 0,2,0,2


def test_activity_detector_tells_still_from_motion():
    rng = np.random.default_rng(0)
    still = np.tile([0.0, 0.0, 9.81], (400, 1)) + rng.normal(0, 0.03, (400, 3))
    t, a = walk_signal(seconds=5)
    walk = np.tile([0.0, 0.0, 9.81], (len(a), 1))
    walk[:, 2] += a
    acc = np.vstack([still, walk])
    gyro = np.vstack([rng.normal(0, 0.005, (400, 3)), rng.normal(0, 0.3, (len(a), 3))])
    det = ActivityDetector(0.12, 0.015, "any", 400)
    moving, _, _ = det.classify(acc, gyro, 120)
    assert not moving[50:400].any()
    assert moving[400 + 120 :].all()
