"""Activity detection, Eq. 1–2, Section III.A: standing still vs motion.

Eq. 1: cov(m_i, …, m_{i+k}) ≤ t_m  → standing still, for the accelerometer and the gyroscope
windows (the covariance of a 3-axis window is summarised by its trace, which does not depend on
how the phone is mounted). The paper's rule: still when one of the covariances is below its
threshold ('any'); 'all' requires both.
Eq. 2: k = 3 l, with l the number of samples in one walking step (adapted by the step detector).

The window ends at the sample being classified (causal). Its length k is set by the caller and may
change between calls; the last samples are carried over, so any chunking gives the same output.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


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
    np.cumsum(np.einsum("ij,ij->i", xc, xc), out=c2[1:])
    s1 = c1[hi] - c1[lo]
    s2 = c2[hi] - c2[lo]
    # tr cov = Σ E[x²] − E[x]²
    tr = s2 / cnt - np.einsum("ij,ij->i", s1, s1) / cnt**2
    return np.maximum(tr, 0.0)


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
        self.hold: bool | None = None
        self._filled = 0

    def classify(
        self, acc: NDArray[np.float64], gyro: NDArray[np.float64], k: int
    ) -> tuple[NDArray[np.bool_], NDArray[np.float64], NDArray[np.float64]]:
        """Classify each sample.

        acc: (N, 3) m/s² phone frame; gyro: (N, 3) rad/s phone frame, NaN rows where missing;
        k: window length in samples. Returns (moving (N,) bool, acc trace (N,), gyro trace (N,)).
        """
        n = len(acc)
        k = int(min(max(k, 4), self.k_max))
        ok = np.isfinite(gyro).all(axis=1)
        g = np.where(ok[:, None], gyro, 0.0)
        # Only the last k−1 samples of the tail matter for this call's windows.
        tail = max(k - 1, 0)
        a_all = np.concatenate(
            [self._tail_acc[len(self._tail_acc) - tail :] if tail else self._tail_acc[:0], acc]
        )
        g_all = np.concatenate(
            [self._tail_gyro[len(self._tail_gyro) - tail :] if tail else self._tail_gyro[:0], g]
        )
        ok_all = np.concatenate(
            [self._tail_gyro_ok[len(self._tail_gyro_ok) - tail :] if tail else self._tail_gyro_ok[:0], ok]
        )
        m = len(a_all) - n
        # The windows ending at this call's samples (indices into the running sums of a_all).
        hi_i = np.arange(m + 1, m + n + 1)
        lo_i = np.maximum(0, hi_i - k)
        cnt = (hi_i - lo_i).astype(float)
        # The same indices as slices where they are consecutive (hi always; lo once the tail is full).
        hi = slice(m + 1, m + n + 1)
        lo = slice(m + 1 - k, m + 1 - k + n) if m + 1 - k >= 0 else lo_i
        va = _cov_trace(a_all, hi, lo, cnt)
        vg = _cov_trace(g_all, hi, lo, cnt)
        # Norm of the window mean angular rate: a sustained turn, not noise or wobble.
        c1 = np.empty((len(g_all) + 1, 3))
        c1[0] = 0.0
        np.cumsum(g_all, axis=0, out=c1[1:])
        mean_rate = (c1[hi] - c1[lo]) / cnt[:, None]
        self.last_turn_rate = np.sqrt(np.add.reduce(mean_rate * mean_rate, axis=1))  # np.linalg.norm
        # The gyroscope only votes where its whole window had data.
        okc = np.concatenate([[0], np.cumsum(~ok_all)])
        gyro_window_ok = (okc[hi] - okc[lo]) == 0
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
        keep = self.k_max
        if len(a_all) >= keep:  # the windows' rows already end with the k_max newest (k <= k_max)
            self._tail_acc, self._tail_gyro, self._tail_gyro_ok = a_all[-keep:], g_all[-keep:], ok_all[-keep:]
        else:
            self._tail_acc = np.concatenate([self._tail_acc, acc])[-keep:]
            self._tail_gyro = np.concatenate([self._tail_gyro, g])[-keep:]
            self._tail_gyro_ok = np.concatenate([self._tail_gyro_ok, ok])[-keep:]
        return moving_out, va, vg

    def reset(self, hold: bool | None = None) -> None:
        """Forget the window (after an IMU gap); ``hold``: the activity to report until the window
        has refilled (None: classify the short windows)."""
        self.hold = hold
        self._filled = 0
        self._tail_acc = np.zeros((0, 3))
        self._tail_gyro = np.zeros((0, 3))
        self._tail_gyro_ok = np.zeros(0, dtype=bool)
