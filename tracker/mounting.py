"""How the phone is carried, and its rotation relative to the walking direction (issue 9, item 4).

The gyro heading Θ is the phone's yaw. It is the walker's heading plus a constant only while the
phone keeps its place on the body; a hand-held phone is turned to the face, tilted, swung, moved
to the other hand. Two pure functions look at one stride (two steps) of samples:

- :func:`stride_axis`: the walking axis from the principal axis of horizontal acceleration. The
  horizontal specific force, carried into the gyro frame by Θ (a_g = R(Θ) a_h), lives in a frame
  that does not turn with the phone (Θ follows every turn of the phone, in the hand or not). Its
  principal axis over a stride is the fore-aft axis of the gait, the walking direction modulo π,
  in that frame. So δ = θ − axis (mod π), the filter heading minus the walking axis, is constant
  while the phone keeps its place (a real turn moves both), and changes when the phone turns
  relative to the walker.
- :func:`classify_mount`: the carrying mode from the mean vertical in the phone frame and the
  rotation rate over the stride: 'in_front' (hand-held, screen up, as when reading), 'upright'
  (at the ear, in a shirt pocket, on a belt), 'sideways' (landscape, a trouser pocket on its
  edge), 'swinging' (a swinging hand or a trouser pocket: the phone rotates at the stride rate).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from tracker.frames import horizontal_basis, reference_axis, unit_rows


def stride_axis(
    acc: NDArray[np.float64], up: NDArray[np.float64], theta: NDArray[np.float64]
) -> tuple[float, float] | None:
    """Walking axis (rad, modulo π, in the gyro frame) and its eigenvalue ratio over one stride.

    acc: (N, 3) m/s² phone frame, gravity included; up: (N, 3) unit vertical, phone frame;
    theta: (N,) rad, the gyro heading Θ at the same samples. The horizontal acceleration (mean
    removed) is rotated by Θ into the gyro frame; the principal axis of its 2×2 covariance is the
    fore-aft axis. Returns (axis, λ1/λ2), or None with fewer than 8 samples.
    """
    if len(acc) < 8:
        return None
    up = unit_rows(up)
    e1, e2 = horizontal_basis(up, reference_axis(up.mean(axis=0)))
    h = np.stack([np.einsum("ij,ij->i", acc, e1), np.einsum("ij,ij->i", acc, e2)], axis=1)
    # A rotation of the phone by +Δ turns the phone-frame horizontal vector by −Δ: undo with R(Θ).
    c, s = np.cos(theta), np.sin(theta)
    g = np.stack([c * h[:, 0] - s * h[:, 1], s * h[:, 0] + c * h[:, 1]], axis=1)
    g = g - g.mean(axis=0)
    C = g.T @ g / len(g)
    w, v = np.linalg.eigh(C)  # ascending
    ratio = float(w[1] / w[0]) if w[0] > 1e-12 else float("inf")
    return math.atan2(float(v[1, 1]), float(v[0, 1])) % math.pi, ratio


#: Modes in which the phone is in a hand, not fixed to the body.
HANDHELD_MODES = ("in_front", "swinging")
#: A screen tilted less than 70° from horizontal (|up_z| ≥ cos 70°) is held in front to be read.
IN_FRONT_MIN_UP_Z = math.cos(math.radians(70.0))


def classify_mount(up_mean: NDArray[np.float64], gyro_rms: float, swing_rms: float) -> str:
    """The carrying mode of one stride.

    up_mean: (3,) mean unit vertical in the phone frame; gyro_rms: rad/s, RMS rotation rate over
    the stride (bias removed); swing_rms: the rate above which the phone is swinging (rad/s).
    """
    if gyro_rms >= swing_rms:
        return "swinging"
    u = np.abs(np.asarray(up_mean, dtype=float))
    n = float(np.linalg.norm(u))
    if n <= 0:
        return "unknown"
    u = u / n
    if u[2] >= max(u[0], u[1]) or u[2] >= IN_FRONT_MIN_UP_Z:
        return "in_front"
    return "upright" if u[1] >= u[0] else "sideways"


def axis_difference(a: float, b: float) -> float:
    """a − b for axes (angles modulo π), in [−π/2, π/2)."""
    return (a - b + math.pi / 2) % math.pi - math.pi / 2
