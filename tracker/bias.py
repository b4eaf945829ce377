"""Adaptive bias, Eq. 3, Section III.B: b = avg(m_j, …, m_{j+k}) over every standstill.

While the person stands still the gyroscope should read zero and the accelerometer only gravity, so
their averages over the standstill are the biases; gravity is then removed as a bias along the
vertical. Each standstill re-estimates them (the bias drifts with temperature).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


class StandstillBias:
    """Running Eq. 3 averages over the current standstill.

    min_samples: samples a standstill needs before its average replaces the bias.
    max_gyro_bias: rad/s; a standstill whose gyro mean is larger is a slow turn, not a bias.
    """

    def __init__(self, min_samples: int, max_gyro_bias: float) -> None:
        self.min_samples = int(min_samples)
        self.max_gyro_bias = max_gyro_bias
        #: gyroscope bias (3,) rad/s, phone frame.
        self.gyro = np.zeros(3)
        #: mean specific force during standstill (3,) m/s², phone frame: gravity plus bias.
        self.gravity: NDArray[np.float64] | None = None
        self._n = 0
        self._n_gyro = 0
        self._sum_acc = np.zeros(3)
        self._sum_gyro = np.zeros(3)

    def add(self, acc: NDArray[np.float64], gyro: NDArray[np.float64], still: NDArray[np.bool_]) -> None:
        """Accumulate standstill samples.

        acc: (N, 3) m/s², gravity included; gyro: (N, 3) rad/s (NaN rows where missing);
        still: (N,) True where the activity detector says standing still. A motion sample ends the
        current standstill (its sums restart after it).
        """
        if len(still) == 0:
            return
        moving = np.flatnonzero(~still)
        if len(moving):
            start = moving[-1] + 1
            self._n = 0
            self._n_gyro = 0
            self._sum_acc[:] = 0.0
            self._sum_gyro[:] = 0.0
        else:
            start = 0
        a = acc[start:]
        g = gyro[start:]
        ok = np.isfinite(g).all(axis=1)
        self._n += len(a)
        self._sum_acc += a.sum(axis=0)
        self._n_gyro += int(ok.sum())
        self._sum_gyro += g[ok].sum(axis=0)

    def update(self) -> bool:
        """Replace the biases by the current standstill's averages if it is long enough.

        Returns True when the biases changed.
        """
        if self._n < self.min_samples:
            return False
        self.gravity = self._sum_acc / self._n
        if self._n_gyro >= self.min_samples:
            g = self._sum_gyro / self._n_gyro
            if np.linalg.norm(g) <= self.max_gyro_bias:
                self.gyro = g
        return True
