"""The prediction between corrections, Section IV, Eq. 8: heading by Θ, position by the step's share.

Pure functions and the small state records of the filter; :class:`tracker.person.PersonTracker`
keeps the records and calls the functions. A step's displacement is applied in pieces (Eq. 8 is
linear in Δs), so that a UWB fix inside a step meets the position at its own time.
Frames: GF (m, m, rad); times: phone clock (ns).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from tracker import ekf
from tracker.settings import TrackerSettings
from tracker.steps import RawStep
from tracker.types import Pose


@dataclass
class FilterState:
    """One EKF: state x = [x, y, θ] (m, m, rad, GF), covariance P (3, 3), the time it refers to
    (phone ns), whether the position is set and the heading known."""

    x: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    P: NDArray[np.float64] = field(default_factory=lambda: np.diag([1e4, 1e4, np.pi**2]))
    t: int | None = None
    ready: bool = False  # position set
    heading_known: bool = False
    #: The recent turn (rad), for the heading noise of a turn (:func:`turn_share`).
    turn: float = 0.0
    #: While the heading is unknown: the PDR's chord since the last fix in the gyro's frame (m)
    #: and the position variance added for it so far (m² per axis), :func:`chord_spread`.
    chord: tuple[float, float] = (0.0, 0.0)
    chord_var: float = 0.0

    def reset_chord(self) -> None:
        """A fix placed the position (or the heading became known): the chord starts again."""
        self.chord, self.chord_var = (0.0, 0.0), 0.0

    @classmethod
    def unknown(cls, s: TrackerSettings) -> FilterState:
        """Before the first position: anywhere (``unknown_position_var``), heading unknown (π²)."""
        return cls(P=np.diag([s.unknown_position_var, s.unknown_position_var, np.pi**2]))

    def copy_from(self, other: FilterState) -> None:
        """Take the other filter's state (the PDR-only track anchored at the fused one)."""
        self.x, self.P = other.x.copy(), other.P.copy()
        self.t, self.ready, self.heading_known = other.t, other.ready, other.heading_known
        self.turn = other.turn
        self.chord, self.chord_var = other.chord, other.chord_var

    def pose(
        self, source: str, trigger: str, activity: str, heading: float, step_length: float, beta: float
    ) -> Pose:
        """This filter's output at its time: position (m, GF), the heading reported (rad), its
        covariance, and what the caller knows (source, trigger, activity, step length m, β)."""
        return Pose(
            t_ns=int(self.t or 0),
            x=float(self.x[0]),
            y=float(self.x[1]),
            heading=heading,
            source=source,
            activity=activity,
            step_length=step_length,
            beta=beta,
            cov=self.P.copy(),
            trigger=trigger,
        )


@dataclass
class PendingStep:
    """A detected step while the filters apply it: its length once β is applied, and the fraction
    of its displacement each filter (fused, PDR-only) has already applied."""

    raw: RawStep
    length: float | None = None
    done: float = 0.0  # fraction of the displacement already applied by the fused filter
    pdr_done: float = 0.0  # ... and by the PDR-only filter

    @property
    def apply_t(self) -> int:
        """When the filter applies the step: its end, or when a late step was found."""
        return self.raw.t_end_ns if self.raw.found_ns is None else max(self.raw.found_ns, self.raw.t_end_ns)


def step_fraction(ps: PendingStep, t: int) -> float | None:
    """Fraction of step ``ps`` walked by phone time t (ns): linear in time within the step (Eq. 8
    is linear in Δs); a step found late counts whole at its apply time. None: not begun."""
    r = ps.raw
    if r.found_ns is not None:
        return 1.0 if t >= ps.apply_t else 0.0
    if r.t_start_ns < t:
        return min(1.0, (t - r.t_start_ns) / max(r.t_end_ns - r.t_start_ns, 1))
    return None


def turn_share(turn: float, dtheta: float, dt: float, s: TrackerSettings) -> tuple[float, float]:
    """The recent turn (rad) after one more prediction, and this prediction's share of its squared
    turn (rad²), for the turn term of the heading noise (:func:`heading_sigma`).

    A gyroscope's scale error (or a hand that turns more or less than the body) errs by a share of
    a whole turn, not independently in each piece of it: a turn is one manoeuvre. So the turn is
    accumulated, forgetting with the time constant ``turn_heading_memory_s``,
    T ← T·e^(−dt/τ) + Δθ, and each prediction adds T_new² − T_old² (0 when turning back), which
    sums to the whole turn's square however the turn was split (at steps, at 1 Hz or 10 Hz fixes).
    With ``turn_heading_memory_s`` 0 every piece counts alone (Δθ²).
    turn: T before (rad); dtheta: Δθ (rad); dt: the prediction's span (s)."""
    tau = s.turn_heading_memory_s
    if tau <= 0:
        return turn, dtheta * dtheta
    before = turn * math.exp(-dt / tau)
    after = before + dtheta
    return after, max(after * after - before * before, 0.0)


def heading_sigma(
    dt: float, covered: bool, q_scale: float, s: TrackerSettings, turn2: float = 0.0, handheld: bool = False
) -> float:
    """σ_Δθ (rad) over dt (s): ``gyro_heading_noise``·√(dt·scale) with gyroscope data, and the
    turn's share turn2 (rad², :func:`turn_share`) adds ``turn_heading_sigma_ratio``²·turn2
    (``_handheld`` in a hand) to its square; else ``no_imu_heading_noise``·√dt."""
    if not covered:
        return s.no_imu_heading_noise * math.sqrt(dt)
    k = s.turn_heading_sigma_ratio_handheld if handheld else s.turn_heading_sigma_ratio
    if k and turn2:
        return math.sqrt(s.gyro_heading_noise**2 * dt * q_scale + k * k * turn2)
    return s.gyro_heading_noise * math.sqrt(dt * q_scale)


def chord_spread(
    chord: tuple[float, float], added: float, ds: float, theta_mid: float
) -> tuple[tuple[float, float], float, float]:
    """The position variance (m² per axis) a step share adds while the heading is unknown.

    The steps say how far the walker went and the gyro how the direction turned, so the
    displacement since the last fix is the PDR's chord c = Σ Δs (cos Θ_m, sin Θ_m) (the gyro's
    frame) turned by the unknown heading: for a heading uniform on the circle its covariance is
    |c|²/2 per axis. A walker going straight for N steps of length L is up to N·L away, not
    √N·L: a variance of Δs² per step (a random walk, each step in a direction of its own) lets
    a fix 20 s later be gated, and the track never catches up with the walker (IPIN dev walks
    with a fix every 20 s: 28 m off, the fixes refused). Each share adds at least Δs² (the
    random walk's, which the sum of a few steps' chord need not reach) and, beyond what has been
    added since the last fix, up to |c|²/2. The same while a heading lost to an IMU hole is
    followed (``directed``): the position goes on along the last heading, which the hole may have
    left anywhere.

    chord: c before (m); added: variance added since the last fix (m²); ds: the share (m);
    theta_mid: Θ at mid-interval (rad). Returns (c after, added after, this share's variance)."""
    cx, cy = chord[0] + ds * math.cos(theta_mid), chord[1] + ds * math.sin(theta_mid)
    inc = max(ds * ds, 0.5 * (cx * cx + cy * cy) - added)
    return (cx, cy), added + inc, inc


def predict(
    x: NDArray[np.float64],
    P: NDArray[np.float64],
    heading_known: bool,
    ds: float,
    dtheta: float,
    sigma_ds: float,
    sigma_th: float,
    q_pos: float = 0.0,
    directed: bool = False,
    spread: float | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Eq. 8 (:func:`tracker.ekf.predict`) when the heading is known; else θ += Δθ and the position
    diffuses by Δs² (a step says how far, not where). ``directed``: the heading was lost (an IMU
    hole, ``heading_lost_sigma``) and θ is still the last one, turned by the gyro since: the
    position also moves by Δs along it. Most holes are walked straight or stood through (the dev
    walks' fused heading turns 0.1 rad or less over 2 s half of the time), and the diffusion
    lets the fixes pull where the walker turned.

    x: (3,) [m, m, rad]; P: (3, 3); ds: displacement Δs (m); dtheta: Θ change (rad);
    sigma_ds, sigma_th: their standard deviations (m, rad); q_pos: the position random walk
    (m², :func:`position_noise`) added after them; spread: the position variance of the
    displacement with the heading unknown (m² per axis, :func:`chord_spread`; None: Δs²).
    Returns (x, P).
    """
    if heading_known:
        return ekf.predict(x, P, ds, dtheta, sigma_ds, sigma_th, q_pos)
    x = x.copy()
    if directed and ds:
        thm = float(x[2]) + 0.5 * dtheta
        x[0] += ds * math.cos(thm)
        x[1] += ds * math.sin(thm)
    x[2] = ekf.wrap(float(x[2] + dtheta))
    Pn = ekf.diffuse(P, ds**2 if spread is None else spread, sigma_th**2)
    if q_pos:
        Pn[0, 0] += q_pos
        Pn[1, 1] += q_pos
    return x, Pn


def predict_along(
    x: NDArray[np.float64],
    P: NDArray[np.float64],
    ds: float,
    dtheta: float,
    course: float,
    sigma_course: float,
    sigma_ds: float,
    q_pos: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Eq. 8's displacement with the heading unknown, along the course the fixes show instead of
    θ (PersonTracker._fix_course): the position moves by Δs along ``course`` (rad GF) with
    variance Δs²·σ_course² across it and σ_Δs² along it, plus the random walk q_pos (m²) per
    axis; θ turns by Δθ (rad) and stays unknown (its variance untouched).

    x: (3,) [m, m, rad]; P: (3, 3); ds (m); sigma_course (rad); sigma_ds (m). Returns (x, P)."""
    c, sn = math.cos(course), math.sin(course)
    x = x.copy()
    x[0] += ds * c
    x[1] += ds * sn
    x[2] = ekf.wrap(float(x[2] + dtheta))
    a = sigma_ds * sigma_ds  # along the course
    b = ds * ds * sigma_course * sigma_course  # across it
    Pn = P.copy()
    Pn[0, 0] += a * c * c + b * sn * sn + q_pos
    Pn[1, 1] += a * sn * sn + b * c * c + q_pos
    Pn[0, 1] += (a - b) * c * sn
    Pn[1, 0] = Pn[0, 1]
    return x, Pn


def position_noise(
    dt: float,
    covered: bool,
    moving: bool,
    stepless: bool,
    heading_known: bool,
    handheld: bool,
    q_scale: float,
    s: TrackerSettings,
) -> float:
    """Position random-walk variance q (m²) added over dt (s), on top of the step's noise.

    - no gyroscope data, or moving while no step says where (heading unknown or no step detected
      for ``stepless_motion_s``): ``no_imu_position_noise``²·dt (any walking speed);
    - moving: ``motion_position_noise`` (``_handheld`` in a hand)²·dt·scale;
    - still: ``still_position_noise``²·dt.
    """
    if not covered:
        return s.no_imu_position_noise**2 * dt
    if moving and (stepless or not heading_known):
        return s.no_imu_position_noise**2 * dt
    if moving:
        mpn = s.motion_position_noise_handheld if handheld else s.motion_position_noise
        return mpn**2 * dt * q_scale
    return s.still_position_noise**2 * dt


def step_sigma(ds: float, q_scale: float, s: TrackerSettings) -> float:
    """σ_Δs (m) of a displacement ds (m): ``step_length_sigma_ratio``·Δs·√scale (Eq. 8's Q)."""
    return s.step_length_sigma_ratio * ds * math.sqrt(q_scale)


def take_step_share(
    steps: Iterable[PendingStep], t: int, fused: bool, length_of: Callable[[PendingStep], float]
) -> float:
    """Δs (m) the filter moves by up to phone time t (ns): the share of the first pending step it
    has not yet applied (Eq. 8 is linear in Δs). Estimated (bridged) steps move only the PDR-only
    track (fused False). length_of: the step's length (m, Eq. 4). Marks the share as applied."""
    for ps in steps:  # the first pending step this filter applies
        if not (fused and ps.raw.bridged):
            break
    else:
        return 0.0
    frac = step_fraction(ps, t)
    if frac is None:
        return 0.0
    share = max(frac - (ps.done if fused else ps.pdr_done), 0.0)
    # The length (hence the β it takes) only once the step moves the filter: a step found late is
    # pending from when it is found, which depends on how far the samples have been processed.
    ds = length_of(ps) * share if share > 0.0 else 0.0
    if fused:
        ps.done = frac
    else:
        ps.pdr_done = frac
    return ds


@dataclass
class StrideClock:
    """The last two detected steps' durations (ns), the stride they make (ns, 0 until two), and
    which step of the stride the last one was."""

    durs: list[int] = field(default_factory=list)
    stride_ns: int = 0
    parity: int = 0

    def add(self, dur_ns: int) -> bool:
        """One detected step of dur_ns; True at the end of each complete stride (every second step)."""
        self.durs = (self.durs + [dur_ns])[-2:]
        self.stride_ns = int(sum(self.durs)) if len(self.durs) == 2 else 0
        self.parity ^= 1
        return bool(self.stride_ns) and self.parity == 0


@dataclass
class StepRecord:
    """The steps the filter has applied: the last one's length (m), the ends (phone ns) and
    lengths of those within ``speed_history_s`` of the newest (for the walking speed), and the
    stride they make (:class:`StrideClock`, of the steps found in time)."""

    stride: StrideClock = field(default_factory=StrideClock)
    recent: deque[tuple[int, float]] = field(default_factory=deque)
    last_length: float = float("nan")

    def add(self, t_start: int, t_end: int, length: float, found_late: bool, s: TrackerSettings) -> bool:
        """One step applied, [t_start, t_end] ns of ``length`` m (found_late: found after its end,
        it does not time the stride). Returns True when it ends a stride (:meth:`StrideClock.add`)."""
        self.last_length = length
        self.recent.append((t_end, length))
        stride_end = not found_late and self.stride.add(t_end - t_start)
        while self.recent and self.recent[0][0] < t_end - s.speed_history_s * 1e9:
            self.recent.popleft()
        return stride_end

    def speed(self, t: int | None, s: TrackerSettings) -> float:
        """Walking speed (m/s) at phone time t (ns): the lengths of the steps that ended within
        ``speed_window_s`` before it, over that window; 0 without steps (or t None)."""
        if not self.recent or t is None:
            return 0.0
        w = s.speed_window_s
        return sum(length for te, length in self.recent if te >= t - w * 1e9) / w
