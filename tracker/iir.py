"""The two small IIR filters of the front end, without scipy.signal: a 2nd-order Butterworth
low-pass (the step prefilter, Section III.C) and a first-order low-pass (gravity, Section III).

scipy.signal costs about 0.8 s to import (its array-API wrappers parse docstrings at import), more
than a shift's worth of filtering; every ``humantrack track``, test and demo process paid it. The
filters here are the same equations as ``scipy.signal.butter``, ``group_delay``, ``lfilter_zi``
and ``lfilter`` (direct form II transposed, the operations in lfilter's order, so the outputs
agree with scipy's to the last bit or nearly); tests compare them with scipy.
"""

from __future__ import annotations

import cmath
import math

import numpy as np
from numpy.typing import NDArray


def butter2_lowpass(wn: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """2nd-order Butterworth low-pass, ``scipy.signal.butter(2, wn)``: (b (3,), a (3,)), a[0] = 1.

    wn: cut-off as a fraction of the Nyquist frequency (0 < wn < 1). The analogue prototype
    s² + √2 s + 1, pre-warped (K = tan(π wn / 2)) and mapped by the bilinear transform.
    """
    if not 0.0 < wn < 1.0:
        raise ValueError("wn must be in (0, 1)")
    k = math.tan(math.pi * wn / 2.0)
    k2 = k * k
    norm = 1.0 / (1.0 + math.sqrt(2.0) * k + k2)
    b0 = k2 * norm
    return np.array([b0, 2.0 * b0, b0]), np.array(
        [1.0, 2.0 * (k2 - 1.0) * norm, (1.0 - math.sqrt(2.0) * k + k2) * norm]
    )


def group_delay_at(b: NDArray[np.float64], a: NDArray[np.float64], f_hz: float, fs_hz: float) -> float:
    """Group delay (samples) of H = B/A at f_hz, ``scipy.signal.group_delay((b, a), [f], fs)``:
    τ(ω) = Re(Σ n bₙ e^{−jωn} / B) − Re(Σ n aₙ e^{−jωn} / A), ω = 2π f / fs."""
    w = 2.0 * math.pi * f_hz / fs_hz
    z = [cmath.exp(-1j * w * n) for n in range(max(len(b), len(a)))]
    B = sum(c * z[n] for n, c in enumerate(b))
    A = sum(c * z[n] for n, c in enumerate(a))
    dB = sum(n * c * z[n] for n, c in enumerate(b))
    dA = sum(n * c * z[n] for n, c in enumerate(a))
    return float((dB / B).real - (dA / A).real)


def biquad_zi(b: NDArray[np.float64], a: NDArray[np.float64]) -> NDArray[np.float64]:
    """``scipy.signal.lfilter_zi`` for a 2nd-order section (a[0] = 1): the state (2,) of the
    filter's steady response to a unit step, so that a signal starting at x₀ starts with x₀·zi."""
    g = (b[0] + b[1] + b[2]) / (1.0 + a[1] + a[2])  # DC gain: y = x = 1 in steady state gives y = g
    z1 = b[2] - a[2] * g
    z0 = b[1] - a[1] * g + z1
    return np.array([z0, z1])


def biquad(
    b: NDArray[np.float64], a: NDArray[np.float64], x: NDArray[np.float64], zi: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``scipy.signal.lfilter(b, a, x, zi=zi)`` for one 2nd-order section (a[0] = 1), direct form II
    transposed: y = z₀ + b₀x; z₀ ← z₁ + b₁x − a₁y; z₁ ← b₂x − a₂y. x: (N,); zi: (2,).
    Returns (y (N,), the final state (2,))."""
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    a1, a2 = float(a[1]), float(a[2])
    z0, z1 = float(zi[0]), float(zi[1])
    out = []
    append = out.append
    for v in x.tolist():
        y = z0 + b0 * v
        z0 = z1 + v * b1 - y * a1
        z1 = v * b2 - y * a2
        append(y)
    return np.array(out, dtype=float), np.array([z0, z1])


def first_order(
    alpha: float, x: NDArray[np.float64], zi: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``scipy.signal.lfilter([α], [1, α − 1], x, axis=0, zi=zi)``: y[n] = α x[n] + (1 − α) y[n−1]
    per column, in direct form II transposed (y = z + αx; z ← −(α − 1) y).

    x: (N, C); zi: (1, C), the state z = (1 − α) y[−1]. Returns (y (N, C), the final state (1, C))."""
    a1 = alpha - 1.0
    cols = []
    state = []
    for c, z in enumerate(zi[0].tolist()):
        col = []
        append = col.append
        for v in x[:, c].tolist():
            y = z + alpha * v
            z = v * 0.0 - y * a1
            append(y)
        cols.append(col)
        state.append(z)
    return np.array(cols, dtype=float).T.reshape(x.shape), np.array([state])
