"""Activity detection, Eq. 1–2, Section III.A: standing still vs motion.

Eq. 1: cov(m_i, …, m_{i+k}) ≤ t_m  → standing still, for the accelerometer and the gyroscope
windows (the covariance of a 3-axis window is summarised by its trace, which does not depend on
how the phone is mounted). The paper's rule: still when one of the covariances is below its
threshold ('any'); 'all' requires both.
Eq. 2: k = 3 l, with l the number of samples in one walking step (adapted by the step detector).

The window ends at the sample being classified (causal). Its length k is set by the caller and may
change between calls; the last samples are carried over, so any chunking gives the same output, to
the last bit (see :meth:`ActivityDetector.classify`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from tracker.frames import row_dot


def window_cov_trace(x: NDArray[np.float64], k: int) -> NDArray[np.float64]:
    """Trace of the covariance of each window of ``k`` rows ending at each row, Eq. 1.

    x: (N, C) samples (rows in time order); rows before the first are taken as absent, so the first
    k−1 outputs use shorter windows. Returns (N,) in x's unit squared.
    """
    n = len(x)
    if n == 0:
        return np.zeros(0)
    hi = np.arange(1, n + 1)
    lo = np.maximum(0, hi - max(2, int(k)))
    return _cov_trace(x, hi, lo, (hi - lo).astype(float))


def _cov_trace(
    x: NDArray[np.float64],
    hi: NDArray[np.int64] | slice,
    lo: NDArray[np.int64] | slice,
    cnt: NDArray[np.float64],
) -> NDArray[np.float64]:
    """:func:`window_cov_trace` of the windows x[lo:hi] only (cnt = hi − lo as floats), from running
    sums over all of x: the same numbers for those windows. hi, lo: index arrays, or slices when
    they are runs of consecutive indices (cheaper to take)."""
    if len(cnt) == 0:
        return np.zeros(0)
    # Centre on the first row to keep the running sums well conditioned.
    xc = x - x[0]
    c1 = np.empty((len(x) + 1, x.shape[1]))
    c1[0] = 0.0
    np.cumsum(xc, axis=0, out=c1[1:])
    c2 = np.empty(len(x) + 1)
    c2[0] = 0.0
    np.cumsum(row_dot(xc, xc), out=c2[1:])
    s1 = c1[hi] - c1[lo]
    s2 = c2[hi] - c2[lo]
    # tr cov = Σ E[x²] − E[x]²
    tr = s2 / cnt - row_dot(s1, s1) / cnt**2
    return np.maximum(tr, 0.0)


def _windows(
    acc: NDArray[np.float64], gyro: NDArray[np.float64], ok: NDArray[np.bool_], m: int, k: int
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Eq. 1 over the windows of k rows ending at rows m, …, N−1 of acc, gyro (N, 3) (shorter where
    they would reach before row 0), from running sums that start at row 0. Returns the acc and
    gyro covariance traces (N−m,), the gyro window mean (N−m, 3) and whether the gyroscope had
    data over the whole window (N−m,)."""
    n = len(acc) - m
    hi_i = np.arange(m + 1, m + n + 1)
    lo_i = np.maximum(0, hi_i - k)
    cnt = (hi_i - lo_i).astype(float)
    hi = slice(m + 1, m + n + 1)
    lo = slice(m + 1 - k, m + 1 - k + n) if m + 1 - k >= 0 else lo_i
    va = _cov_trace(acc, hi, lo, cnt)
    vg = _cov_trace(gyro, hi, lo, cnt)
    c1 = np.empty((len(gyro) + 1, 3))
    c1[0] = 0.0
    np.cumsum(gyro, axis=0, out=c1[1:])
    mean_rate = (c1[hi] - c1[lo]) / cnt[:, None]
    okc = np.concatenate([[0], np.cumsum(~ok)])
    return va, vg, mean_rate, (okc[hi] - okc[lo]) == 0


#: Rows between the anchors of the running sums (see ActivityDetector.classify): the sums run
#: over at most this many rows more than the window.
ANCHOR_ROWS = 256

#: (rad/s)²: a live gyroscope's window always has more variance than this (noise alone is ~1e-5).
_DEAD_SENSOR_VAR = 1e-9


class ActivityDetector:
    """Online Eq. 1 classifier over accelerometer and gyroscope windows of length k (Eq. 2).

    acc_var, gyro_var: thresholds t_m, (m/s²)² and (rad/s)²; rule: 'any' or 'all'.
    """

    def __init__(
        self, acc_var: float, gyro_var: float, rule: str, k_max: int, acc_walk_factor: float = 4.0
    ) -> None:
        self.acc_walk_factor = acc_walk_factor
        if rule not in ("any", "all"):
            raise ValueError("activity rule must be 'any' or 'all'")
        self.acc_var = acc_var
        self.gyro_var = gyro_var
        self.rule = rule
        self.k_max = int(k_max)
        self._tail_acc = np.zeros((0, 3))
        self._tail_gyro = np.zeros((0, 3))
        self._tail_gyro_ok = np.zeros(0, dtype=bool)
        self._count = 0  # samples since the last reset
        self.hold: bool | None = None
        self._filled = 0

    def classify(
        self, acc: NDArray[np.float64], gyro: NDArray[np.float64], k: int
    ) -> tuple[NDArray[np.bool_], NDArray[np.float64], NDArray[np.float64]]:
        """Classify each sample.

        acc: (N, 3) m/s² phone frame; gyro: (N, 3) rad/s phone frame, NaN rows where missing;
        k: window length in samples. Returns (moving (N,) bool, acc trace (N,), gyro trace (N,)).

        Each window comes from running sums over the rows since its anchor: the row whose index
        since the last reset is the last multiple of ``ANCHOR_ROWS`` at least k_max − 1 rows before
        the window's end. Anchored by the window itself (not at the tail a chunk happens to
        carry), the sums, hence a window near a threshold, are the same bits however the samples
        were chunked.
        """
        n = len(acc)
        k = int(min(max(k, 4), self.k_max))
        ok = np.isfinite(gyro).all(axis=1)
        g = np.where(ok[:, None], gyro, 0.0)
        a_all = np.concatenate([self._tail_acc, acc])
        g_all = np.concatenate([self._tail_gyro, g])
        ok_all = np.concatenate([self._tail_gyro_ok, ok])
        m = len(a_all) - n  # rows carried
        first = self._count - m  # index since the reset of a_all's row 0 (an anchor)
        # Each window's sums start at its own anchor: the last multiple of ANCHOR_ROWS at least
        # k_max − 1 rows before the window's end (so at or before its start), or the reset.
        ends = self._count + np.arange(n)  # this call's rows, index since the reset
        anchors = np.maximum(0, (ends - (self.k_max - 1)) // ANCHOR_ROWS * ANCHOR_ROWS)
        cuts = [0, *(np.flatnonzero(np.diff(anchors)) + 1).tolist(), n]
        parts = []
        for i0, i1 in zip(cuts[:-1], cuts[1:], strict=True):
            o = int(anchors[i0]) - first  # the anchor's row in a_all
            parts.append(_windows(a_all[o : m + i1], g_all[o : m + i1], ok_all[o : m + i1], m + i0 - o, k))
        va, vg, mean_rate, gyro_window_ok = (
            np.concatenate([p[j] for p in parts]) if len(parts) > 1 else parts[0][j] for j in range(4)
        )
        # Norm of the window mean angular rate: a sustained turn, not noise or wobble.
        self.last_turn_rate = np.sqrt(np.add.reduce(mean_rate * mean_rate, axis=1))  # np.linalg.norm
        # A gyroscope window without any noise is a dead or synthetic sensor (real ones always show
        # noise), not a person standing still: it does not vote.
        gyro_window_ok &= vg > _DEAD_SENSOR_VAR
        still_a = va <= self.acc_var
        still_g = np.where(gyro_window_ok, vg <= self.gyro_var, still_a)
        if self.rule == "any":
            # The paper's rule, with one guard: a quiet gyroscope cannot call a window still whose
            # accelerometer covariance is that of walking (a steadily held phone turns little).
            still = still_a | (still_g & (va <= self.acc_walk_factor * self.acc_var))
        else:
            still = still_a & still_g
        if self.hold is not None:
            # After a gap the window refills: until it holds k samples the activity stays as it
            # was before the gap (short windows look still).
            filled = self._filled + np.arange(1, n + 1)
            moving_out = np.where(filled >= k, ~still, self.hold)
            self._filled += n
            if self._filled >= k:
                self.hold = None
        else:
            moving_out = ~still
        # Carry the rows from the next row's anchor.
        self._count += n
        anchor = max(0, (self._count - (self.k_max - 1)) // ANCHOR_ROWS * ANCHOR_ROWS)
        cut = anchor - first
        self._tail_acc, self._tail_gyro, self._tail_gyro_ok = a_all[cut:], g_all[cut:], ok_all[cut:]
        return moving_out, va, vg

    def reset(self, hold: bool | None = None) -> None:
        """Forget the window (after an IMU gap); ``hold``: the activity to report until the window
        has refilled (None: classify the short windows)."""
        self.hold = hold
        self._filled = 0
        self._count = 0
        self._tail_acc = np.zeros((0, 3))
        self._tail_gyro = np.zeros((0, 3))
        self._tail_gyro_ok = np.zeros(0, dtype=bool)
