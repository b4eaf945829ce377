"""Frames, Section III: find "up" for any phone mounting and project onto the vertical.

The paper mounts the phone with its z axis vertical, so only z-acceleration and z-rate matter and
the magnetometer's x, y give the heading. A worker's phone may sit on a belt clip upright, flat, or
tilted in a pocket; here the vertical is found from gravity instead: a low-pass of the specific
force (it equals gravity whenever the phone is still, and its average over gait cycles while
walking). Acceleration and angular rate are projected on that vertical, the magnetometer onto the
horizontal plane, in a 2-D basis fixed to the phone. The paper's mounting is the case up = +z.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from tracker import iir


class GravityLowPass:
    """First-order low-pass of the specific force, per axis, carrying its state across chunks.

    tau_s: time constant (s); rate_hz: nominal sample rate (samples are treated as equally spaced).
    """

    def __init__(self, tau_s: float, rate_hz: float) -> None:
        self.alpha = 1.0 - np.exp(-1.0 / (tau_s * rate_hz))
        self._zi: NDArray[np.float64] | None = None

    def __call__(self, acc: NDArray[np.float64]) -> NDArray[np.float64]:
        """acc: (N, 3) m/s², phone frame, gravity included -> (N, 3) low-passed (gravity estimate)."""
        if len(acc) == 0:
            return acc.copy()
        if self._zi is None:
            # Start at the first sample: y[-1] = acc[0].
            self._zi = (1.0 - self.alpha) * acc[0][None, :]
        out, zf = iir.first_order(float(self.alpha), acc, self._zi)
        self._zi = zf
        return out

    def reset_to(self, g: NDArray[np.float64]) -> None:
        """Restart the filter at gravity vector ``g`` (3,) (e.g. a standstill mean, Eq. 3)."""
        self._zi = (1.0 - self.alpha) * np.asarray(g, dtype=float)[None, :]


def mean(x: NDArray[np.float64], axis: int = 0) -> NDArray[np.float64] | np.float64:
    """``np.mean(x, axis)``, the same numbers (its sum, ``np.add.reduce``, over the count) without
    its wrapper, which costs more than the sum for a step's or a stride's samples."""
    return np.add.reduce(x, axis=axis) / x.shape[axis]


def stack_columns(*cols: NDArray[np.float64]) -> NDArray[np.float64]:
    """``np.stack(cols, axis=1)`` for 1-D float arrays of one length: (N, len(cols)), without
    np.stack's set-up, which costs more than the copy for a chunk's samples."""
    out = np.empty((len(cols[0]), len(cols)))
    for i, c in enumerate(cols):
        out[:, i] = c
    return out


def unit_rows(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Normalise each row of (N, 3) ``v``; zero rows stay zero."""
    n = np.sqrt(np.add.reduce(v * v, axis=1, keepdims=True))  # np.linalg.norm's sum, without its wrapper
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def row_dot(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """The dot product of each row of ``a`` and ``b`` (N, C): (N,), column by column in order.

    Not ``np.einsum("ij,ij->i")``: its vectorised loop adds in an order that depends on where the
    rows lie in memory, so the same samples chunked differently differ in the last bit, and a
    step or an activity decision near its threshold with them."""
    out = a[:, 0] * b[:, 0]
    for c in range(1, a.shape[1]):
        out += a[:, c] * b[:, c]
    return out


def vertical(v: NDArray[np.float64], up: NDArray[np.float64]) -> NDArray[np.float64]:
    """Component of each row of ``v`` (N, 3) along the unit vertical ``up`` (N, 3) or (3,)."""
    return row_dot(v, up if up.shape == v.shape else np.broadcast_to(up, v.shape))


def reference_axis(up: NDArray[np.float64]) -> int:
    """The phone axis (0, 1, 2) least aligned with ``up`` (3,): its horizontal projection is the
    first axis of the phone's horizontal basis, well defined for any mounting."""
    return int(np.argmin(np.abs(up)))


def horizontal_basis(up: NDArray[np.float64], axis: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Right-handed horizontal basis (e1, e2) with (e1, e2, up) right-handed.

    up: (N, 3) unit vertical in the phone frame; axis: phone axis projected to give e1.
    Returns e1, e2: (N, 3) each.
    """
    ref = np.zeros(3)
    ref[axis] = 1.0
    # e1 = ref − (ref·up) up; ref·up of the unit axis is that axis' component of up.
    e1 = unit_rows(ref[None, :] - up[:, axis : axis + 1] * up)
    # e2 = up × e1, written out (np.cross's set-up costs more than the product for a few rows)
    u0, u1, u2 = up[:, 0], up[:, 1], up[:, 2]
    f0, f1, f2 = e1[:, 0], e1[:, 1], e1[:, 2]
    e2 = stack_columns(u1 * f2 - u2 * f1, u2 * f0 - u0 * f2, u0 * f1 - u1 * f0)
    return e1, e2


def project_horizontal(mag: NDArray[np.float64], up: NDArray[np.float64], axis: int) -> NDArray[np.float64]:
    """Magnetometer onto the horizontal plane (Section III.D uses the BF x, y plane).

    mag: (N, 3) µT phone frame; up: (N, 3) unit vertical, phone frame; axis: see reference_axis.
    Returns (N, 2) µT in the phone-fixed horizontal basis (e1, e2). A rotation of the phone by +Δ
    about the vertical turns this 2-D vector by −Δ.
    """
    e1, e2 = horizontal_basis(up, axis)
    return stack_columns(row_dot(mag, e1), row_dot(mag, e2))


def total_from_split(
    lin_t: NDArray[np.int64], lin: NDArray[np.float64], grav_t: NDArray[np.int64], grav: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Acceleration with gravity from Sensor Logger's ``accelerometer`` + ``gravity`` streams.

    lin: (N, 3) m/s² gravity removed at times lin_t; grav: (M, 3) m/s² at grav_t (interpolated onto
    lin_t). Returns (N, 3) m/s², gravity included.
    """
    g = np.stack([np.interp(lin_t, grav_t, grav[:, i]) for i in range(3)], axis=1)
    return lin + g
