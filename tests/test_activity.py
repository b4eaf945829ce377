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


def _classify_in_chunks(acc, gyro, cuts, k, reset_at=()):
    det = ActivityDetector(0.12, 0.015, "any", 200)
    out = []
    bounds = sorted({0, len(acc), *cuts, *reset_at})
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        if a in reset_at:
            det.reset(hold=None)
        moving, va, vg = det.classify(acc[a:b], gyro[a:b], k)
        out.append(np.column_stack([moving, va, vg, det.last_turn_rate]))
    return np.vstack(out)


def test_activity_is_the_same_to_the_last_bit_for_any_chunking_also_while_refilling_after_a_reset():
    # After a reset the window refills; a tail shorter than k − 1 used to be cut to its last rows
    # (a negative slice start), so the windows right after a gap depended on the chunking.
    rng = np.random.default_rng(3)
    n = 1500
    acc = np.tile([0.0, 0.0, 9.81], (n, 1)) + rng.normal(0, 0.3, (n, 3))
    gyro = rng.normal(0, 0.1, (n, 3))
    gyro[700:720] = np.nan
    resets = (600,)
    ref = _classify_in_chunks(acc, gyro, [], 132, resets)
    for cuts in (
        [45, 645, 726, 806],
        [1, 2, 3, 601, 602, 1000],
        list(range(0, n, 80)),
        list(range(7, n, 333)),
    ):
        got = _classify_in_chunks(acc, gyro, cuts, 132, resets)
        np.testing.assert_array_equal(got, ref)
    # and the windows after the reset see only the rows since it
    want = window_cov_trace(acc[600:], 132)
    np.testing.assert_allclose(ref[600:, 1], want, rtol=1e-9, atol=1e-12)
