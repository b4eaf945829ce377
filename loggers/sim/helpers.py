"""Small geometry helpers of the simulator (rotations, smooth ramps, derivatives, random sines) and
:func:`_rng`, one independent random stream per component of a seed.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from loggers.sim.params import SWAY_COMPONENTS

# --------------------------------------------------------------------------------------------
# Small geometry helpers
# --------------------------------------------------------------------------------------------


def _wrap(a: Any) -> Any:
    """Angle(s) wrapped to (−π, π]."""
    return -((-np.asarray(a) + np.pi) % (2 * np.pi) - np.pi)


def _smoothstep(u: NDArray[np.float64]) -> NDArray[np.float64]:
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def _rz(a: NDArray[np.float64]) -> NDArray[np.float64]:
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def _ry(a: NDArray[np.float64]) -> NDArray[np.float64]:
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def _rx(a: NDArray[np.float64]) -> NDArray[np.float64]:
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def _second_derivative(x: NDArray[np.float64], dt: float) -> NDArray[np.float64]:
    """Central second difference along axis 0 (edges repeated)."""
    d = np.empty_like(x)
    d[1:-1] = (x[2:] - 2.0 * x[1:-1] + x[:-2]) / (dt * dt)
    d[0], d[-1] = d[1], d[-2]
    return d


def _random_sines(
    rng: np.random.Generator, t: NDArray[np.float64], amplitude: float, band_hz: tuple[float, float]
) -> NDArray[np.float64]:
    """A smooth random signal of about ``amplitude`` peak: a sum of sinusoids in a band."""
    f = rng.uniform(*band_hz, SWAY_COMPONENTS)
    ph = rng.uniform(0.0, 2 * np.pi, SWAY_COMPONENTS)
    a = amplitude / SWAY_COMPONENTS * rng.uniform(0.5, 1.5, SWAY_COMPONENTS)
    return np.sum(a[:, None] * np.sin(2 * np.pi * f[:, None] * t[None, :] + ph[:, None]), axis=0)


def _rng(seed: int, component: str) -> np.random.Generator:
    """An independent generator per component, so switching one feature off changes nothing else."""
    key = int.from_bytes(component.encode(), "little") % (2**63)
    return np.random.default_rng([int(seed) & (2**63 - 1), key])
