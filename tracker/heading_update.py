"""Heading corrections, Section IV, Eq. 9–11: the UWB course, the magnetometer, the stride heading.

Pure functions, the UWB course's schedule (:class:`UwbCourse`) and the learner of the
magnetometer's shift (:class:`MagShift`); :class:`tracker.person.PersonTracker` decides when to
call them. Frames: GF
(x east, y north, θ from x counter-clockwise, rad); Θ is the gyro integral (rad, phone-time line).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from tracker import ekf, frames
from tracker.settings import TrackerSettings
from tracker.types import TrackerEvent

if TYPE_CHECKING:
    from tracker.pdr import PdrFrontEnd
    from tracker.uwb_history import UwbHistory

#: H of a heading measurement: Eq. 9, C = [0 0 1].
H_HEADING = np.array([[0.0, 0.0, 1.0]])
_H_HEADING_ROW = [0.0, 0.0, 1.0]


def uwb_course(
    pa: NDArray[np.float64],
    sig_a: float,
    pb: NDArray[np.float64],
    sig_b: float,
    theta_a: float,
    theta_b: float,
    s: TrackerSettings,
) -> tuple[float, float] | None:
    """Eq. 11, Section IV: the UWB course over a straight stretch, carried to its end by the gyro.

    z = atan2(Δy, Δx) + Θ(t_b) − (Θ(t_a) + Θ(t_b))/2 (the chord's course is the heading at
    mid-stretch); σ_z = √((σ_a² + σ_b²)/|Δ|² + ``uwb_heading_sigma_floor``²).
    pa, pb: (2,) averaged UWB positions at the stretch's ends (m, GF); sig_a, sig_b: their standard
    deviations (m); theta_a, theta_b: Θ at the ends (rad). Returns (z rad, σ_z rad), or None when
    the chord is shorter than ``uwb_heading_min_chord_m``.
    """
    d = pb - pa
    chord = float(np.hypot(*d))
    if chord < s.uwb_heading_min_chord_m:
        return None
    course = math.atan2(d[1], d[0])
    z = ekf.wrap(course + theta_b - 0.5 * (theta_b + theta_a))
    sig = math.sqrt((sig_a**2 + sig_b**2) / chord**2 + s.uwb_heading_sigma_floor**2)
    return z, sig


class UwbCourse:
    """When Eq. 11 measures: at most once per ``uwb_heading_window_s``·``uwb_heading_spacing``,
    over the last ``uwb_heading_window_s`` of a walk the IMU covers, with at least
    ``uwb_heading_min_steps`` steps, that turns by at most ``uwb_heading_max_turn``, between UWB
    positions of enough fixes (two at ``uwb_heading_two_fix_rate_hz`` and above, else one)."""

    def __init__(self, s: TrackerSettings) -> None:
        self.s = s
        self.last_t: int | None = None  # phone time (ns) of the last course measured

    def measure(self, t: int, fe: PdrFrontEnd, hist: UwbHistory) -> tuple[float, float, int] | None:
        """The course (:func:`uwb_course`) ending at phone time t (ns), from the front end's
        activity and Θ and the UWB history: (z rad, σ_z rad, the stretch's start t_a ns), or None
        when none is due or the stretch does not give one."""
        s = self.s
        if not fe.moving_at(t):
            return None
        if self.last_t is not None and t - self.last_t < s.uwb_heading_window_s * s.uwb_heading_spacing * 1e9:
            return None
        ta = t - int(s.uwb_heading_window_s * 1e9)
        if not fe.imu_covers(ta, t) or fe.steps_between(ta, t) < s.uwb_heading_min_steps:
            return None
        th_a, th_b = fe.theta.at_time(ta), fe.theta.at_time(t)
        if abs(th_b - th_a) > s.uwb_heading_max_turn:
            return None
        pa, pb = hist.position(ta), hist.position(t)
        need = 2 if hist.rate() >= s.uwb_heading_two_fix_rate_hz else 1
        if pa is None or pb is None or pa[2] < need or pb[2] < need:
            return None
        course = uwb_course(pa[0], pa[1], pb[0], pb[1], th_a, th_b, s)
        if course is None:
            return None
        self.last_t = t
        return course[0], course[1], ta


def _heading_alone(P: NDArray[np.float64], var: float) -> NDArray[np.float64]:
    """P (3, 3) with θ uncorrelated with the position and of variance ``var`` (rad²); a copy."""
    P = P.copy()
    P[2, :] = 0.0
    P[:, 2] = 0.0
    P[2, 2] = var
    return P


def heading_init(
    x: NDArray[np.float64], P: NDArray[np.float64], z: float, sig: float, s: TrackerSettings
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Section IV, initial pose: θ := z, uncorrelated, variance max(σ_z, ``heading_init_sigma_min``)².

    x: (3,) [m, m, rad]; P: (3, 3); z: the UWB course (rad); sig: its σ (rad). Returns (x, P).
    """
    x = x.copy()
    x[2] = z
    return x, _heading_alone(P, max(sig, s.heading_init_sigma_min) ** 2)


def heading_forget(P: NDArray[np.float64]) -> NDArray[np.float64]:
    """The heading unknown again (as before Section IV's initial pose): θ uncorrelated with the
    position, variance π². P: (3, 3). Returns P."""
    return _heading_alone(P, np.pi**2)


def course_update(
    x: NDArray[np.float64], P: NDArray[np.float64], z: float, sig: float, s: TrackerSettings
) -> ekf.Update:
    """Eq. 12 (heading row), Section IV: ν = wrap(z − θ), H = [0 0 1],
    R = ``uwb_heading_variance_factor``·σ_z², gated at ``gate_chi2_1d``.

    x: (3,); P: (3, 3); z: the UWB course (rad); sig: its σ (rad).
    """
    r = s.uwb_heading_variance_factor * sig**2
    return ekf.update_1d(x, P, float(ekf.wrap(z - x[2])), _H_HEADING_ROW, r, s.gate_chi2_1d)


def mag_update(
    x: NDArray[np.float64], P: NDArray[np.float64], z: float, spread: float, s: TrackerSettings
) -> ekf.Update:
    """Eq. 9–10, Section III.D: ν = wrap(z − θ), C = [0 0 1], R = σ_mag² + spread², gated at
    ``gate_chi2_1d``.

    x: (3,); P: (3, 3); z: magnetic heading plus the learned shift (rad, GF);
    spread: its disagreement with the gyro over the step (rad).
    """
    r = s.mag_heading_sigma**2 + spread**2
    return ekf.update_1d(x, P, float(ekf.wrap(z - x[2])), _H_HEADING_ROW, r, s.gate_chi2_1d)


def mag_shift_estimate(samples: Sequence[float], s: TrackerSettings) -> float | None:
    """Section IV: the constant shift between magnetic heading and the GF, a circular mean.

    samples: shifts z_UWB − ψ_mag (rad), the last ``mag_shift_samples_max``. Returns the mean
    (rad) once there are ``mag_shift_min_samples`` and their circular spread √(−2 ln R̄) is within
    ``mag_shift_max_spread``, else None.
    """
    a = np.array(samples)
    if len(a) < s.mag_shift_min_samples:
        return None
    c, sn = np.cos(a).mean(), np.sin(a).mean()
    r = float(np.hypot(c, sn))
    spread = math.sqrt(max(-2 * math.log(max(r, 1e-9)), 0.0))
    if spread > s.mag_shift_max_spread:
        return None
    return math.atan2(sn, c)


class MagShift:
    """Section IV: the constant shift (rad) between the magnetic heading and the GF, learned from
    the UWB courses (:func:`mag_shift_estimate` of the last ``mag_shift_samples_max``); ``value``
    None until they agree."""

    def __init__(self, s: TrackerSettings) -> None:
        self.s = s
        self.samples: list[float] = []
        self.value: float | None = None

    def add(self, t: int, shift: float) -> TrackerEvent | None:
        """One course's shift z_UWB − ψ_mag (rad, wrapped) at phone time t (ns). Returns the
        event 'mag_shift' (rad) when the estimate is new or moved by ``mag_shift_event_rad``."""
        s = self.s
        self.samples = (self.samples + [shift])[-s.mag_shift_samples_max :]
        new = mag_shift_estimate(self.samples, s)
        if new is None:
            return None
        old, self.value = self.value, new
        if old is None or abs(ekf.wrap(new - old)) > s.mag_shift_event_rad:
            return TrackerEvent(t, "mag_shift", round(new, 4))
        return None


def stride_heading(
    heading: float, tt: NDArray[np.float64], vv: NDArray[np.float64], theta_now: float
) -> float:
    """The walking direction: θ minus the pelvis sway, a line through Θ over the last stride.

    θ sways at the stride frequency; a least-squares line through Θ(t) over one stride averages the
    sway (one period) out and keeps a turn (the trend) without lag:
    θ_walk = θ − (Θ(now) − line(now)).
    heading: θ (rad); tt: (N,) times relative to now (s, ≤ 0); vv: (N,) Θ at them (rad);
    theta_now: Θ(now) (rad). Returns rad, wrapped.
    """
    tm, vm = frames.mean(tt), frames.mean(vv)
    dt_ = tt - tm
    slope = float(dt_ @ (vv - vm)) / max(float(dt_ @ dt_), 1e-12)
    icpt = vm - slope * tm  # the line at now (tt = 0)
    return float(ekf.wrap(heading - (theta_now - float(icpt))))


def walking_heading(
    heading: float, theta: Any, t: int, stride_ns: int, theta_now: float, s: TrackerSettings
) -> float:
    """The reported heading at a step's end t (ns): :func:`stride_heading` over the last stride
    (``stride_ns``) of the Θ series ``theta`` (a :class:`tracker.pdr.History`: ``.t`` ns, ``.v`` (N, 1)
    rad, ``.index``), or θ itself with fewer
    than ``stride_heading_min_samples`` samples. heading: θ (rad); theta_now: Θ(t) (rad)."""
    i0, i1 = theta.index(t - stride_ns), theta.index(t)
    if i1 - i0 < s.stride_heading_min_samples:
        return heading
    tt = (theta.t[i0:i1] - theta.t[i1 - 1]).astype(np.float64) / 1e9
    return stride_heading(heading, tt, theta.v[i0:i1, 0], theta_now)
