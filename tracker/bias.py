"""Adaptive bias, Eq. 3, Section III.B: b = avg(m_j, …, m_{j+k}) over every standstill.

While the person stands still the gyroscope should read zero and the accelerometer only gravity, so
their averages over the standstill are the biases; gravity is then removed as a bias along the
vertical. Each standstill re-estimates them (the bias drifts with temperature).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def _sum_on(total: NDArray[np.float64], rows: NDArray[np.float64]) -> NDArray[np.float64]:
    """total + the rows' sum, added one row at a time (np.cumsum adds in sequence), so that the
    sums, hence the biases, are the same bits however the samples were chunked."""
    if len(rows) == 0:
        return total
    return np.cumsum(np.concatenate([total[None, :], rows]), axis=0)[-1]


class StandstillBias:
    """Running Eq. 3 averages over the current standstill.

    min_samples: samples a standstill needs before its average replaces the bias.
    max_gyro_bias: rad/s; a standstill whose gyro mean is larger is a slow turn, not a bias.
    rate_hz: sample rate (s of standstill = samples / rate).  prior_sigma: rad/s, per axis, the
    bias before any standstill (0 ± prior_sigma).  wander_rad: how far a held phone's attitude
    wanders over a standstill (rad): a standstill of T s then measures the bias to wander/T only.
    gate: χ²(3) bound on the distance between a standstill's mean and the current bias (in their
    joint uncertainty); a farther mean is a slow turn or handling, not the bias.

    The gyroscope bias is fused over the standstills by inverse variance (a scalar Kalman filter
    per axis): a long standstill with a steady phone pins it, a short one with a hand that turns
    the phone slightly barely moves it. The paper replaces the bias by each standstill's mean,
    which on a hand-held phone books a slow turn of a few degrees as a bias of several °/s.
    """

    def __init__(
        self,
        min_samples: int,
        max_gyro_bias: float,
        rate_hz: float = 100.0,
        prior_sigma: float = 0.03,
        wander_rad: float = 0.0,
        gate: float = 16.3,
    ) -> None:
        self.min_samples = int(min_samples)
        self.max_gyro_bias = max_gyro_bias
        self.rate_hz = rate_hz
        self.wander_rad = wander_rad
        self.gate = gate
        #: gyroscope bias (3,) rad/s, phone frame, and its variance per axis ((rad/s)²).
        self.gyro = np.zeros(3)
        self.gyro_var = prior_sigma**2
        #: standstill means refused as turns or handling.
        self.rejected = 0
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
        self._sum_acc = _sum_on(self._sum_acc, a)
        self._n_gyro += int(ok.sum())
        self._sum_gyro = _sum_on(self._sum_gyro, g[ok])

    def update(self) -> bool:
        """Replace the biases by the current standstill's averages if it is long enough.

        Returns True when the biases changed.
        """
        if self._n < self.min_samples:
            return False
        self.gravity = self._sum_acc / self._n
        if self._n_gyro >= self.min_samples:
            g = self._sum_gyro / self._n_gyro
            if np.linalg.norm(g) > self.max_gyro_bias:
                return True
            if self.wander_rad <= 0.0:
                self.gyro = g  # the paper: each standstill's mean replaces the bias
                return True
            T = self._n_gyro / self.rate_hz
            var_g = (self.wander_rad / T) ** 2
            d2 = float(np.sum((g - self.gyro) ** 2)) / (self.gyro_var + var_g)
            if d2 > self.gate:
                self.rejected += 1
                return True
            k = self.gyro_var / (self.gyro_var + var_g)  # K = P / (P + R)
            self.gyro = self.gyro + k * (g - self.gyro)
            self.gyro_var = (1.0 - k) * self.gyro_var
        return True
