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
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tracker.frames import horizontal_basis, mean, reference_axis, stack_columns, unit_rows
from tracker.settings import TrackerSettings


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
    e1, e2 = horizontal_basis(up, reference_axis(mean(up)))
    h = stack_columns(np.einsum("ij,ij->i", acc, e1), np.einsum("ij,ij->i", acc, e2))
    # A rotation of the phone by +Δ turns the phone-frame horizontal vector by −Δ: undo with R(Θ).
    c, s = np.cos(theta), np.sin(theta)
    g = stack_columns(c * h[:, 0] - s * h[:, 1], s * h[:, 0] + c * h[:, 1])
    g = g - mean(g)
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


@dataclass
class MountState:
    """What the tracker knows of the phone's carriage: the confirmed mode (None before one), the
    candidate mode and how many strides in a row agreed on it, δ_ref = θ − walking axis (mod π,
    rad) and the deviations from it of the last strides (rad)."""

    mode: str | None = None
    candidate: tuple[str, int] = ("", 0)
    delta_ref: float | None = None
    delta_off: list[float] = field(default_factory=list)


def mode_step(state: MountState, mode: str, confirm_strides: int) -> tuple[bool, str | None]:
    """One stride's mode (:func:`classify_mount`) into the state: the mode changes after
    ``confirm_strides`` strides that agree, and δ is then learned afresh.

    Returns (changed, the previous mode). Mutates ``state``.
    """
    cand, n = state.candidate
    n = n + 1 if mode == cand else 1
    state.candidate = (mode, n)
    if mode == state.mode or n < confirm_strides:
        return False, state.mode
    old = state.mode
    state.mode = mode
    state.delta_ref = None
    state.delta_off.clear()
    return True, old


def rotation_step(
    state: MountState, delta: float, rotation_rad: float, axis_weight: float, confirm_strides: int
) -> float | None:
    """One stride's δ = θ − walking axis (mod π, rad) into the state.

    δ within ``rotation_rad`` of δ_ref moves δ_ref by ``axis_weight`` of the difference (a running
    mean); ``confirm_strides`` strides in a row beyond it mean the phone was turned in the hand:
    returns that rotation (rad, the axial mean ½·atan2(Σ sin 2d, Σ cos 2d)) and forgets δ_ref.
    Else None. Mutates ``state``.
    """
    if state.delta_ref is None:
        state.delta_ref = delta
        return None
    off = axis_difference(delta, state.delta_ref)
    if abs(off) <= rotation_rad:
        state.delta_off.clear()
        state.delta_ref = state.delta_ref + axis_weight * off
        return None
    state.delta_off.append(off)
    if len(state.delta_off) < confirm_strides:
        return None
    c = float(np.mean(np.cos(2 * np.array(state.delta_off))))
    sn = float(np.mean(np.sin(2 * np.array(state.delta_off))))
    state.delta_off.clear()
    state.delta_ref = None
    return 0.5 * math.atan2(sn, c)


def stride_samples(
    fe: Any, t: int, stride_ns: int, min_samples: int
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64], float] | None:
    """The last stride's samples from the PDR front end (:class:`tracker.pdr.PdrFrontEnd`):
    times (N,) ns, specific force (N, 3) m/s² and "up" (N, 3) unit, both phone frame, and the
    gyroscope's RMS rate over it (rad/s). None with fewer than ``min_samples`` samples.

    t: the stride's end (phone ns); stride_ns: its duration (ns).
    """
    i0, i1 = fe.acc.index(t - stride_ns), fe.acc.index(t + 1)
    if i1 - i0 < min_samples:
        return None
    tt = fe.acc.t[i0:i1]
    acc = fe.acc.v[i0:i1]
    # "up" has a row at each accelerometer time (both series are appended with the same times):
    # the rows themselves, which is what interpolating at those times gives.
    t_first, t_last = int(tt[0]), int(tt[-1])
    u0, u1 = fe.up.index(t_first), fe.up.index(t_last + 1)
    up = fe.up.v[u0:u1]
    g0, g1 = fe.gyro.index(t_first), fe.gyro.index(t_last + 1)
    gy = fe.gyro.v[g0:g1]
    gyro_rms = float(np.sqrt(mean(np.add.reduce(gy * gy, axis=1)))) if len(gy) else 0.0  # np.sum of gy²
    return tt, acc, up, gyro_rms


def on_stride(
    state: MountState,
    fe: Any,
    t: int,
    stride_ns: int,
    heading: float,
    P: NDArray[np.float64],
    heading_known: bool,
    s: TrackerSettings,
) -> tuple[NDArray[np.float64], list[str]]:
    """Once per stride: the carrying mode, and the phone's rotation relative to the walk.

    - A new mode (:func:`mode_step`) into or out of 'swinging' gives the phone a new mean yaw
      relative to the walk: the heading's variance grows to ``guard_heading_sigma``² and the fixes
      re-learn it (a tilt alone changes nothing: Θ is the rate about the vertical, whatever the tilt).
    - A turn of the phone in the hand (:func:`rotation_step`, on δ = θ − :func:`stride_axis`, away
      from turns of more than ``mount_axis_max_turn``): the heading's variance grows to cover it,
      so that the fixes correct it at once instead of being gated. The axis is known modulo π and
      blurs in turns: the rotation is not applied, the heading is opened for the fixes to re-learn.

    fe: the PDR front end; t: the stride's end (phone ns); stride_ns: its duration (ns); heading:
    the filter's θ (rad, GF); P: (3, 3) its covariance. Mutates ``state``. Returns (P, the values
    of the ``mount`` events: the new mode, or 'rotated N deg').
    """
    events: list[str] = []
    stride = stride_samples(fe, t, stride_ns, s.mount_min_samples)
    if stride is None:
        return P, events
    tt, acc, up, gyro_rms = stride
    mode = classify_mount(mean(up), gyro_rms, s.mount_swing_rms)
    new, old = mode_step(state, mode, s.mount_confirm_strides)
    if new:
        events.append(mode)
        if old is not None and heading_known and "swinging" in (mode, old):
            P = P.copy()
            P[2, 2] = max(P[2, 2], s.guard_heading_sigma**2)
    if not heading_known or mode == "swinging" or not s.mount_rotation_rad:
        return P, events
    th0, th1 = fe.theta.index(int(tt[0])), fe.theta.index(int(tt[-1]) + 1)  # Θ has a row at each time too
    th = fe.theta.v[th0:th1, 0]
    if abs(float(th[-1] - th[0])) > s.mount_axis_max_turn:
        return P, events  # in a turn the centripetal acceleration tilts the axis
    ax = stride_axis(acc, up, th)
    if ax is None or ax[1] < s.mount_axis_min_ratio:
        return P, events
    delta = heading % math.pi - ax[0]
    rot = rotation_step(state, delta, s.mount_rotation_rad, s.mount_axis_weight, s.mount_confirm_strides)
    if rot is None:
        return P, events
    P = P.copy()
    P[2, 2] = max(P[2, 2], rot**2, s.guard_heading_sigma**2)
    events.append(f"rotated {math.degrees(rot):.0f} deg")
    return P, events
