"""Warehouse simulator with ground truth: a walker with a phone on the belt and a UWB blinker.

What it simulates (``simulate(scenario, seed) -> Recording``):

- A walker following a plan of legs (:class:`Walk` to a point at a speed, :class:`Stop`,
  :class:`Turn` in place). Consecutive walks are one walking bout: corners are walked as circular
  arcs, speed changes within and between legs, start and stop steps are shorter. Each step is one
  period of a peaked vertical pelvis acceleration (a peak then a valley, two harmonics and a heel-strike
  transient) whose smooth peak-to-valley D relates to the step's true length L by the hidden Weinberg
  coefficient: ``L = beta * D**0.25 * (1 + mismatch)`` (paper Eq. 4). Forward surge at step frequency,
  lateral sway, pelvis yaw and roll at stride frequency, pitch at step frequency; standing still
  keeps a tiny sway; turns in place rotate the body with no steps.
- A phone rigidly mounted (belt upright, the paper's z-up, a trouser pocket with thigh swing, or held
  in the hand with wobble) reporting Android-frame specific force (``+9.81`` along the up axis at
  rest), angular rate (rad/s, right hand), and magnetic field (µT) with hard and soft iron and steel
  rack dipoles; own sample times per sensor with rate error, jitter and common gaps; biases (gyro
  bias random walk) and white noise. ``gravity_mode`` ``total`` gives one ``totalacceleration``
  stream; ``split`` gives ``accelerometer`` (gravity removed) + ``gravity`` like Sensor Logger, with
  an Android-like fused gravity estimate that leaks a little linear acceleration.
- UWB ranges from the anchors to a blinker on the back of the belt (lever arm behind the body
  centre) with Gaussian noise, body shadowing of anchors in front of the walker, rack NLOS (3D
  segment-box test), dropouts, rare outliers and outages; stamped in the UWB master clock (phone
  clock + offset, optional drift). A simulated master multilaterates each epoch with its own plain
  least squares (>= 3 anchors), as a cheap real master does.
- Ground truth: the body centre at 100 Hz (phone clock), heading, activity, per-step times and
  lengths, per-range flags, and the hidden parameters.

Everything is drawn from ``numpy.random.Generator`` streams derived from the seed (one stream per
component), so a seed reproduces a recording bit for bit. The scenario factories (:data:`SCENARIOS`)
take their own seed, which picks the person (β, step law), the phone (biases, iron, mount tilt) and
the day (declination, clock offset).

Frames: GF as DESIGN.md (x from anchor 1 to anchor 2, z up); body frame x forward, y left, z up;
phone frame Android axes, given by the mount as a rotation from phone to body axes.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicHermiteSpline
from scipy.optimize import brentq
from scipy.signal import lfilter

from tracker.types import (
    MOTION,
    SENSORS,
    STILL,
    Anchor,
    ImuChunk,
    Rack,
    Site,
    TrackerOutput,
    UwbFixes,
    UwbRanges,
)
from tracker.units import NS_PER_S

#: Standard gravity, m/s².
GRAVITY = 9.80665
#: Internal simulation grid rate (Hz); sensors are interpolated from it (error < 1e-2 m/s²).
GRID_HZ = 500.0
#: Truth output rate (Hz).
TRUTH_HZ = 100.0
#: Phone clock epoch of the start of every scenario unless the scenario says otherwise (ns).
DEFAULT_START_EPOCH_NS = 1_700_000_000_000_000_000
#: Shortest turn in place (s), however small the angle.
MIN_TURN_S = 0.4
#: Headings closer than this (rad) need no turn in place before walking.
HEADING_TOL_RAD = 1e-6
#: Targets closer than this (m) to the current position are skipped.
MIN_LEG_M = 0.01
#: An arc at a corner takes at most this fraction of the distance to the next target.
MAX_ARC_FRACTION = 0.4
#: Minimum number of steps in a walking bout.
MIN_STEPS = 2
#: Mismatch draws are clipped at this many standard deviations.
MISMATCH_CLIP_SIGMA = 3.0
#: Rack dipoles closer than this (m) are treated as at this distance (the phone is never inside a rack).
MIN_DIPOLE_DISTANCE_M = 0.3
#: Height of the rack dipoles above the floor (m), about a belt's height.
RACK_DIPOLE_HEIGHT_M = 1.0
#: Rate (Hz) at which the rack field is evaluated along the path (then interpolated).
RACK_FIELD_HZ = 20.0
#: Log-normal spread of the rack dipole strengths.
RACK_DIPOLE_SPREAD = 0.5
#: Number of random sinusoids in each still-sway / hand-wobble component, and their band (Hz).
SWAY_COMPONENTS = 3
SWAY_BAND_HZ = (0.05, 0.6)
WOBBLE_BAND_HZ = (0.3, 2.0)
#: Seconds of the low-pass of Android's fused gravity estimate.
GRAVITY_FUSION_TAU_S = 0.5
#: Iterations of the master's Gauss-Newton solve.
MASTER_ITERATIONS = 10
#: The master rejects a solve whose normal matrix determinant (m⁴, per anchor²) is below this.
MASTER_MIN_DET = 1e-6
#: The master rejects epochs whose visible anchors spread less than this (m) across their best line.
MASTER_MIN_SPREAD_M = 1.0
#: The master rejects fixes this far (m) outside the anchors' bounding box.
MASTER_BOUNDS_MARGIN_M = 10.0
#: DWM1001-like quality: 100 at zero residual, 0 at this RMS residual (m); scaled by anchor count.
QUALITY_RMS_ZERO_M = 0.5
QUALITY_FULL_ANCHORS = 5
#: Share of outliers that are too long (the rest too short).
OUTLIER_POSITIVE_SHARE = 0.8
#: Extra NLOS bias mean per additional rack crossed (fraction of the base mean).
NLOS_PER_EXTRA_RACK = 0.3
#: Minimum penetration (m) of an anchor-tag segment into a rack that counts as blocked.
NLOS_MIN_PENETRATION_M = 0.01

# --------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class WalkerParams:
    """The walker's hidden truth, which the tracker must learn without being told.

    beta: Weinberg coefficient: true step length ``L = beta * D**0.25 * (1 + mismatch)``, D the
    smooth peak-to-valley vertical pelvis acceleration of the step (m/s²).
    step_mismatch: standard deviation of the per-step multiplicative mismatch.
    step_length_base_m, step_length_per_speed_s: the walker's step length law ``L = base + k*v``
    (v in m/s); cadence follows as ``v / L``.
    speed_wobble, speed_wobble_corr: per-step multiplicative speed noise (std, AR(1) correlation).
    ramp_factors: step length factors of the first steps of a bout (reversed for the last steps).
    sway_yaw_deg, sway_roll_deg: pelvis yaw and roll amplitudes at stride frequency (half the step
    frequency); sway_pitch_deg at step frequency.  lateral_sway_m: lateral pelvis sway amplitude.
    forward_surge: forward speed oscillation amplitude as a fraction of the mean speed.
    harmonic2, harmonic3, harmonic3_phase: vertical waveform ``sin θ − h2 cos 2θ + h3 sin(3θ+φ3)``.
    impact_ratio, impact_hz, impact_tau_s: heel-strike transient (fraction of D, frequency, decay).
    turn_radius_m: radius of turns while walking.  turn_rate_deg_s: mean rate of turns in place.
    still_sway_m, still_sway_deg: standing sway (position and attitude amplitudes).
    """

    beta: float = 0.47
    step_mismatch: float = 0.03
    step_length_base_m: float = 0.45
    step_length_per_speed_s: float = 0.20
    speed_wobble: float = 0.04
    speed_wobble_corr: float = 0.8
    ramp_factors: tuple[float, ...] = (0.75, 0.9)
    sway_yaw_deg: float = 4.0
    sway_roll_deg: float = 2.0
    sway_pitch_deg: float = 1.5
    lateral_sway_m: float = 0.025
    forward_surge: float = 0.15
    harmonic2: float = 0.35
    harmonic3: float = 0.08
    harmonic3_phase: float = 0.4
    impact_ratio: float = 0.10
    impact_hz: float = 12.0
    impact_tau_s: float = 0.04
    turn_radius_m: float = 0.8
    turn_rate_deg_s: float = 90.0
    still_sway_m: float = 0.004
    still_sway_deg: float = 0.3

    def step_length(self, speed: float) -> float:
        """Nominal step length (m) at a walking speed (m/s)."""
        return self.step_length_base_m + self.step_length_per_speed_s * speed

    def cadence_hz(self, speed: float) -> float:
        """Nominal step frequency (Hz) at a walking speed (m/s)."""
        return speed / self.step_length(speed)


@dataclass(frozen=True)
class Mount:
    """How the phone sits on the body.

    rotation: (3, 3) phone axes in the body frame (columns: phone x, y, z in body x-forward,
    y-left, z-up), before the extra ``PhoneParams.mount_tilt_deg``.
    pivot_m: body-frame point (from the body centre) the phone swings about (thigh: the hip).
    offset_m: phone position from the pivot, body frame, before swinging.
    swing_deg: swing amplitude about the body's lateral axis at stride frequency (pocket: thigh).
    wobble_deg: random hand wobble amplitude (hand).
    """

    rotation: tuple[tuple[float, float, float], ...]
    pivot_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    offset_m: tuple[float, float, float] = (-0.10, 0.0, 0.0)
    swing_deg: float = 0.0
    wobble_deg: float = 0.0


def _rot_y(a: float) -> NDArray[np.float64]:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_x(a: float) -> NDArray[np.float64]:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _as_rows(m: NDArray[np.float64]) -> tuple[tuple[float, float, float], ...]:
    return tuple(tuple(float(v) for v in row) for row in m)  # type: ignore[return-value]


#: Phone z up, x forward (the paper's mounting), on the back of the belt.
_PAPER_ZUP = np.eye(3)
#: Phone y up, screen (z) facing backward, x to the walker's right: a belt clip on the back.
_BELT_UPRIGHT = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
#: Phone y up, screen facing forward, x left, tilted 40° forward and rolled 15°: front trouser pocket.
_POCKET = (
    _rot_x(math.radians(15.0))
    @ _rot_y(math.radians(40.0))
    @ np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
)
#: Phone screen up, top (y) forward and raised 30°, x right: held in front to read the screen.
_HAND = _rot_y(math.radians(-30.0)) @ np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])

#: Named mounts.
MOUNTS: dict[str, Mount] = {
    "paper_zup": Mount(_as_rows(_PAPER_ZUP)),
    "belt_upright": Mount(_as_rows(_BELT_UPRIGHT)),
    "pocket": Mount(
        _as_rows(_POCKET), pivot_m=(0.0, -0.12, 0.0), offset_m=(0.06, 0.0, -0.22), swing_deg=10.0
    ),
    "hand": Mount(_as_rows(_HAND), offset_m=(0.35, -0.05, 0.25), wobble_deg=2.0),
}


@dataclass(frozen=True)
class PhoneParams:
    """The phone: sample timing, sensor errors, mounting, gravity streams, magnetometer.

    rate_hz, gyro_rate_hz, mag_rate_hz: nominal rates of the accelerometer, gyroscope and
    magnetometer (each stream has its own sample times).  rate_error: std of each stream's true
    relative rate error.  jitter_ms: timestamp jitter std.  gap_prob_per_s, gap_s: rate and
    (min, max) length of gaps where no sensor delivers.
    acc_bias (m/s²), gyro_bias (rad/s): phone-frame biases; gyro_bias_walk: gyro bias random walk
    (rad/s/√s).  acc_noise (m/s²), gyro_noise (rad/s), mag_noise_uT: white noise std per axis.
    mount: a name of :data:`MOUNTS`, a :class:`Mount`, or a (3, 3) phone-to-body rotation.
    mount_tilt_deg: extra (roll, pitch) of the mount about the body axes (a clip is never exact).
    gravity_mode: 'total' (``totalacceleration``) or 'split' (``accelerometer`` + ``gravity``).
    gravity_leak: share of low-passed linear acceleration in the fused gravity estimate (split).
    hard_iron_uT: (3,) bias; soft_iron: (3, 3) matrix A in ``h = A R h_world + b``.
    has_magnetometer: whether a magnetometer stream exists.  nan_prob: share of samples replaced
    by NaN (to exercise a tracker's input checks).
    """

    rate_hz: float = 80.0
    gyro_rate_hz: float = 80.0
    mag_rate_hz: float = 50.0
    rate_error: float = 0.003
    jitter_ms: float = 1.5
    gap_prob_per_s: float = 0.01
    gap_s: tuple[float, float] = (0.2, 3.0)
    acc_bias: tuple[float, float, float] = (0.06, -0.04, 0.09)
    gyro_bias: tuple[float, float, float] = (0.012, -0.008, 0.015)
    gyro_bias_walk: float = 2e-4
    acc_noise: float = 0.08
    gyro_noise: float = 0.008
    mag_noise_uT: float = 0.4
    mount: str | Mount | tuple[tuple[float, float, float], ...] = "belt_upright"
    mount_tilt_deg: tuple[float, float] = (2.0, -3.0)
    gravity_mode: str = "total"
    gravity_leak: float = 0.05
    hard_iron_uT: tuple[float, float, float] = (8.0, -12.0, 5.0)
    soft_iron: tuple[tuple[float, float, float], ...] = (
        (1.05, 0.03, 0.0),
        (0.03, 0.96, 0.01),
        (0.0, 0.01, 1.0),
    )
    has_magnetometer: bool = True
    nan_prob: float = 0.0

    def mount_spec(self) -> Mount:
        """The mount as a :class:`Mount`."""
        if isinstance(self.mount, Mount):
            return self.mount
        if isinstance(self.mount, str):
            if self.mount not in MOUNTS:
                raise ValueError(f"unknown mount {self.mount!r}; expected one of {sorted(MOUNTS)}")
            return MOUNTS[self.mount]
        return Mount(_as_rows(np.asarray(self.mount, dtype=float)))

    def mount_rotation(self) -> NDArray[np.float64]:
        """(3, 3) phone axes in the body frame (columns), tilt included."""
        roll, pitch = (math.radians(v) for v in self.mount_tilt_deg)
        r = np.asarray(self.mount_spec().rotation, dtype=float)
        return _rot_x(roll) @ _rot_y(pitch) @ r


@dataclass(frozen=True)
class UwbParams:
    """UWB ranging and the master station.

    rate_hz, jitter_ms: epoch rate and timing jitter.  range_sigma: LOS range noise std (m).
    lever_arm_m: blinker behind the body centre, along the heading.
    shadow_bias_m, shadow_sigma_m: mean and std of the positive body-shadow bias of an anchor right
    in front of the walker (scaled by sqrt(cos) of its bearing off the heading; none behind);
    shadow_dropout_prob: extra dropout of shadowed anchors.
    nlos_bias_m: (min, max) of the rack NLOS bias; nlos_bias_mean, nlos_sigma_m: its gamma mean and
    std for one rack crossed; nlos_dropout_prob: extra dropout when blocked by a rack.
    dropout_prob: dropout of any range.  outlier_prob, outlier_m: rare gross errors (min, max size).
    outage_prob_per_s, outage_s: rate and (min, max) length of outages with no epochs at all.
    max_range_m: anchors farther than this are not heard.
    clock_offset_ns: UWB master clock minus phone clock; clock_drift_ppm: its drift.
    fixes, ranges: which the recording delivers (both are always simulated).  tag_id: the blinker.
    anchor_range_repeats: inter-anchor measurements per pair (for self-calibration).
    master_min_anchors: fewest ranges the master solves with.
    """

    rate_hz: float = 10.0
    jitter_ms: float = 2.0
    range_sigma: float = 0.08
    lever_arm_m: float = 0.10
    shadow_bias_m: float = 0.3
    shadow_sigma_m: float = 0.15
    shadow_dropout_prob: float = 0.05
    nlos_bias_m: tuple[float, float] = (0.3, 1.5)
    nlos_bias_mean: float = 0.7
    nlos_sigma_m: float = 0.35
    nlos_dropout_prob: float = 0.25
    dropout_prob: float = 0.03
    outlier_prob: float = 0.003
    outlier_m: tuple[float, float] = (3.0, 5.0)
    outage_prob_per_s: float = 0.0
    outage_s: tuple[float, float] = (1.0, 3.0)
    max_range_m: float = 60.0
    clock_offset_ns: int = 40_000_000
    clock_drift_ppm: float = 0.0
    fixes: bool = True
    ranges: bool = True
    tag_id: str = "tag1"
    anchor_range_repeats: int = 10
    master_min_anchors: int = 3


@dataclass(frozen=True)
class EarthField:
    """The Earth's field in the GF: horizontal strength toward ``declination_deg`` (CCW from GF +x,
    i.e. where magnetic north lies in the site frame) and vertical component (negative: downward)."""

    horizontal_uT: float = 20.0
    vertical_uT: float = -40.0
    declination_deg: float = 30.0

    def vector(self) -> NDArray[np.float64]:
        """(3,) field in the GF, µT."""
        d = math.radians(self.declination_deg)
        return np.array(
            [self.horizontal_uT * math.cos(d), self.horizontal_uT * math.sin(d), self.vertical_uT]
        )


# --------------------------------------------------------------------------------------------
# Plans and scenarios
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Walk:
    """Walk to (x, y) (GF, m), speed changing linearly from ``speed`` to ``speed_end`` (m/s)."""

    x: float
    y: float
    speed: float = 1.2
    speed_end: float | None = None


@dataclass(frozen=True)
class Stop:
    """Stand still for ``seconds``."""

    seconds: float


@dataclass(frozen=True)
class Turn:
    """Turn in place by ``angle_deg`` (CCW positive), at a mean rate (default: the walker's)."""

    angle_deg: float
    rate_deg_s: float | None = None


Leg = Walk | Stop | Turn


@dataclass(frozen=True)
class Scenario:
    """A site, a plan, and the walker, phone and UWB that carry it out.

    start_xy (m, GF) and start_heading_deg (CCW from +x): the body centre's initial pose.
    rack_mag_uT: field of one rack dipole at 1 m (µT); dipoles every ``rack_dipole_spacing_m`` along
    each rack.  reference: the paper's reference polyline for path errors (may be empty).
    A walk leg that does not start facing its target is preceded by a turn in place.
    """

    name: str
    site: Site
    plan: tuple[Leg, ...]
    start_xy: tuple[float, float]
    start_heading_deg: float = 0.0
    walker: WalkerParams = field(default_factory=WalkerParams)
    phone: PhoneParams = field(default_factory=PhoneParams)
    uwb: UwbParams = field(default_factory=UwbParams)
    earth: EarthField = field(default_factory=EarthField)
    rack_mag_uT: float = 25.0
    rack_dipole_spacing_m: float = 1.5
    start_epoch_ns: int = DEFAULT_START_EPOCH_NS
    reference: tuple[tuple[float, float], ...] = ()

    def waypoints(self) -> list[tuple[float, float]]:
        """The start and every walk target, in plan order."""
        return [self.start_xy] + [(leg.x, leg.y) for leg in self.plan if isinstance(leg, Walk)]

    def with_phone(self, **changes: Any) -> Scenario:
        """A copy with some :class:`PhoneParams` fields changed."""
        return replace(self, phone=replace(self.phone, **changes))

    def with_walker(self, **changes: Any) -> Scenario:
        """A copy with some :class:`WalkerParams` fields changed."""
        return replace(self, walker=replace(self.walker, **changes))

    def with_uwb(self, **changes: Any) -> Scenario:
        """A copy with some :class:`UwbParams` fields changed."""
        return replace(self, uwb=replace(self.uwb, **changes))


# --------------------------------------------------------------------------------------------
# Recording
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class StepTruth:
    """The true steps, in time order (phone clock).

    t_start_ns, t_end_ns: (N,) the step's upward zero crossings of the smooth vertical acceleration.
    length_m: (N,) true displacement of the body centre along the path.
    peak_to_valley: (N,) D = a_max − a_min of the smooth waveform (m/s²; heel-strike transient
    excluded).  a_max, a_min: (N,) its peak and valley.  mismatch: (N,) the Weinberg mismatch, so
    ``length_m == beta * peak_to_valley**0.25 * (1 + mismatch)``.
    """

    t_start_ns: NDArray[np.int64]
    t_end_ns: NDArray[np.int64]
    length_m: NDArray[np.float64]
    peak_to_valley: NDArray[np.float64]
    a_max: NDArray[np.float64]
    a_min: NDArray[np.float64]
    mismatch: NDArray[np.float64]

    def __len__(self) -> int:
        return len(self.t_start_ns)


@dataclass(frozen=True, eq=False)
class Truth:
    """Ground truth of the body centre at ``TRUTH_HZ`` (phone clock).

    t_ns: (N,) int64.  x, y: (N,) m, GF.  heading: (N,) rad in (−π, π], the body's heading (walking
    direction; pelvis sway excluded).  yaw: (N,) unwrapped pelvis yaw, sway included.
    activity: (N,) 'still' | 'motion' ('motion' from the first step's start to the last step's end
    of each bout; turns in place are 'still').  tag_x, tag_y: (N,) the blinker (lever arm behind).
    speed: (N,) m/s.  steps: the true steps.
    """

    t_ns: NDArray[np.int64]
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    heading: NDArray[np.float64]
    yaw: NDArray[np.float64]
    activity: NDArray[np.str_]
    tag_x: NDArray[np.float64]
    tag_y: NDArray[np.float64]
    speed: NDArray[np.float64]
    steps: StepTruth

    @property
    def step_count(self) -> int:
        return len(self.steps)

    @property
    def distance_m(self) -> float:
        """Walked distance (sum of true step lengths)."""
        return float(np.sum(self.steps.length_m))


@dataclass(frozen=True, eq=False)
class RangeTruth:
    """Per-range truth, aligned with ``Recording.all_ranges``.

    true_range_m: 3D anchor-blinker distance.  bias_m: shadow + NLOS + outlier part of the error.
    shadowed: anchor in the walker's front half-plane.  nlos: segment crosses a rack.
    outlier: a gross error was added.
    """

    true_range_m: NDArray[np.float64]
    bias_m: NDArray[np.float64]
    shadowed: NDArray[np.bool_]
    nlos: NDArray[np.bool_]
    outlier: NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class AnchorRanges:
    """Noisy inter-anchor ranges (repeated), for anchor self-calibration."""

    a: tuple[str, ...]
    b: tuple[str, ...]
    range_m: NDArray[np.float64]

    def rows(self) -> list[tuple[str, str, float]]:
        return [(a, b, float(r)) for a, b, r in zip(self.a, self.b, self.range_m, strict=True)]


class _Tracker(Protocol):
    def feed_imu(self, chunk: ImuChunk) -> Any: ...
    def feed_uwb_fixes(self, fixes: UwbFixes) -> Any: ...
    def feed_uwb_ranges(self, ranges: UwbRanges) -> Any: ...
    def drain(self) -> TrackerOutput: ...
    def finish(self) -> Any: ...


@dataclass(frozen=True, eq=False)
class Recording:
    """One simulated session: what the devices delivered, and the truth behind it.

    imu: sensor -> all its samples (names of :data:`tracker.types.SENSORS`; 'total' mode:
    totalacceleration, gyroscope[, magnetometer]; 'split': accelerometer, gravity, gyroscope[,
    magnetometer]).  fixes, ranges: what the UWB master delivers (UWB master clock; empty when
    ``UwbParams.fixes`` / ``ranges`` is off).  all_fixes, all_ranges: always both.
    range_truth: aligned with all_ranges.  anchor_ranges: inter-anchor ranges.
    beta: the hidden Weinberg coefficient.  clock_offset_ns: UWB master clock minus phone clock at
    the start.  hidden: other hidden truths (biases, iron, declination, mount rotation...).
    t_start_ns, t_end_ns: the session (phone clock).
    """

    scenario: Scenario
    seed: int
    site: Site
    imu: dict[str, ImuChunk]
    fixes: UwbFixes
    ranges: UwbRanges
    all_fixes: UwbFixes
    all_ranges: UwbRanges
    range_truth: RangeTruth
    anchor_ranges: AnchorRanges
    truth: Truth
    beta: float
    clock_offset_ns: int
    hidden: dict[str, Any]
    t_start_ns: int
    t_end_ns: int

    def __repr__(self) -> str:
        return (
            f"Recording({self.scenario.name!r}, seed={self.seed}, {self.duration_s:.1f} s, "
            f"{self.truth.step_count} steps, imu={ {k: len(v) for k, v in self.imu.items()} }, "
            f"fixes={len(self.fixes)}, ranges={len(self.ranges)}, beta={self.beta:.3f})"
        )

    @property
    def tag_id(self) -> str:
        return self.scenario.uwb.tag_id

    @property
    def duration_s(self) -> float:
        return (self.t_end_ns - self.t_start_ns) / NS_PER_S

    def uwb_to_phone_ns(self, t_uwb_ns: NDArray[np.int64] | int) -> NDArray[np.int64]:
        """The true phone-clock time of a UWB master timestamp (offset and drift removed)."""
        drift = self.scenario.uwb.clock_drift_ppm * 1e-6
        t = np.asarray(t_uwb_ns, dtype=np.int64) - self.clock_offset_ns - self.t_start_ns
        return self.t_start_ns + np.round(t / (1.0 + drift)).astype(np.int64)

    def imu_chunks(self, chunk_s: float = 0.25) -> Iterator[ImuChunk]:
        """All sensors interleaved in time order, as a live phone delivers them: for each window of
        ``chunk_s`` seconds (phone clock), one chunk per sensor that has samples in it."""
        for _, chunks in self._windows(chunk_s):
            yield from chunks

    def _windows(self, chunk_s: float) -> Iterator[tuple[int, list[ImuChunk]]]:
        w_ns = max(1, int(round(chunk_s * NS_PER_S)))
        n = int((self.t_end_ns - self.t_start_ns) // w_ns) + 2
        edges = self.t_start_ns + w_ns * np.arange(n + 1, dtype=np.int64)
        cuts = {name: np.searchsorted(c.t_ns, edges) for name, c in self.imu.items()}
        for k in range(n):
            out = []
            for name, c in self.imu.items():
                a, b = int(cuts[name][k]), int(cuts[name][k + 1])
                if b > a:
                    out.append(ImuChunk(name, c.t_ns[a:b], c.xyz[a:b]))
            yield int(edges[k + 1]), out

    def stream(
        self, chunk_s: float = 0.25, fixes: bool = True, ranges: bool = False
    ) -> Iterator[ImuChunk | UwbFixes | UwbRanges]:
        """Everything in live delivery order: each window's IMU chunks, then the UWB data whose true
        time falls in that window (the master's latency is under one window)."""
        sources: list[tuple[UwbFixes | UwbRanges, NDArray[np.int64]]] = []
        if fixes:
            sources.append((self.fixes, self.uwb_to_phone_ns(self.fixes.t_ns)))
        if ranges:
            sources.append((self.ranges, self.uwb_to_phone_ns(self.ranges.t_ns)))
        start = [0] * len(sources)
        for edge, chunks in self._windows(chunk_s):
            yield from chunks
            for i, (data, t_phone) in enumerate(sources):
                b = int(np.searchsorted(t_phone, edge))
                if b > start[i]:
                    yield _slice_uwb(data, start[i], b)
                    start[i] = b

    def feed(
        self, tracker: _Tracker, chunk_s: float = 0.25, fixes: bool = True, ranges: bool = False
    ) -> TrackerOutput:
        """Feed a ``PersonTracker`` the whole session live (see :meth:`stream`), finish it, and
        return everything it emitted."""
        out = TrackerOutput()
        for item in self.stream(chunk_s, fixes=fixes, ranges=ranges):
            if isinstance(item, ImuChunk):
                tracker.feed_imu(item)
            elif isinstance(item, UwbFixes):
                tracker.feed_uwb_fixes(item)
            else:
                tracker.feed_uwb_ranges(item)
            out.extend(tracker.drain())
        tracker.finish()
        out.extend(tracker.drain())
        return out

    def truth_at(self, t_ns: NDArray[np.int64] | int) -> tuple[Any, Any, Any]:
        """Body-centre (x, y, heading) at phone-clock times (interpolated; heading in (−π, π])."""
        tr = self.truth
        t = np.asarray(t_ns, dtype=np.int64) - tr.t_ns[0]
        tt = (tr.t_ns - tr.t_ns[0]).astype(float)
        tf = t.astype(float)
        x = np.interp(tf, tt, tr.x)
        y = np.interp(tf, tt, tr.y)
        h = _wrap(np.interp(tf, tt, np.unwrap(tr.heading)))
        if np.ndim(t_ns) == 0:
            return float(x), float(y), float(h)
        return x, y, h

    def tag_truth_at(self, t_ns: NDArray[np.int64] | int) -> tuple[Any, Any]:
        """Blinker (x, y) at phone-clock times (interpolated)."""
        tr = self.truth
        tf = (np.asarray(t_ns, dtype=np.int64) - tr.t_ns[0]).astype(float)
        tt = (tr.t_ns - tr.t_ns[0]).astype(float)
        return np.interp(tf, tt, tr.tag_x), np.interp(tf, tt, tr.tag_y)

    def push_messages(self, batch_s: float = 0.25) -> Iterator[dict[str, Any]]:
        """The phone's samples as Sensor Logger HTTP push messages (see tracker.formats)."""
        from tracker.formats import push_messages

        return push_messages(self.imu, self.device_id, self.session_id, batch_s)

    @property
    def session_id(self) -> str:
        return f"sim-{self.scenario.name}-{self.seed}"

    @property
    def device_id(self) -> str:
        return f"sim-phone-{self.scenario.name}"


def _slice_uwb(data: UwbFixes | UwbRanges, a: int, b: int) -> UwbFixes | UwbRanges:
    if isinstance(data, UwbFixes):
        return UwbFixes(data.t_ns[a:b], data.x[a:b], data.y[a:b], data.z[a:b], data.quality[a:b])
    return UwbRanges(data.t_ns[a:b], data.anchor[a:b], data.range_m[a:b])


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


# --------------------------------------------------------------------------------------------
# Gait waveform
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Wave:
    theta0: float  # phase of the upward zero crossing
    scale: float  # 1 / raw peak-to-valley
    w_max: float  # normalised peak
    w_min: float  # normalised valley
    phi_peak: float  # step phase (0..1) of the peak
    h2: float
    h3: float
    p3: float

    def raw(self, theta: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.sin(theta) - self.h2 * np.cos(2 * theta) + self.h3 * np.sin(3 * theta + self.p3)

    def __call__(self, phi: NDArray[np.float64]) -> NDArray[np.float64]:
        """Normalised vertical acceleration (peak-to-valley 1, zero at phase 0 and 1)."""
        return self.scale * self.raw(self.theta0 + 2 * np.pi * phi)


@lru_cache(maxsize=16)
def _wave(h2: float, h3: float, p3: float) -> _Wave:
    """One step of vertical pelvis acceleration: a peak then a valley, two zero crossings per period."""
    w = _Wave(0.0, 1.0, 0.0, 0.0, 0.0, h2, h3, p3)
    th = np.linspace(0.0, 2 * np.pi, 4097)
    v = w.raw(th)
    up = np.flatnonzero((v[:-1] < 0) & (v[1:] >= 0))
    down = np.flatnonzero((v[:-1] >= 0) & (v[1:] < 0))
    if len(up) != 1 or len(down) != 1:
        raise ValueError("gait waveform harmonics too strong: more than two zero crossings per step")
    i = int(up[0])
    theta0 = float(brentq(lambda x: float(w.raw(np.array(x))), th[i], th[i + 1]))
    fine = w.raw(theta0 + np.linspace(0.0, 2 * np.pi, 16385))
    pv = float(fine.max() - fine.min())
    return _Wave(
        theta0,
        1.0 / pv,
        float(fine.max()) / pv,
        float(fine.min()) / pv,
        float(np.argmax(fine)) / 16384.0,
        h2,
        h3,
        p3,
    )


# --------------------------------------------------------------------------------------------
# Paths and phases
# --------------------------------------------------------------------------------------------


#: Samples of the table of one smooth turn of the path.
TURN_TABLE_POINTS = 257


def _turn_table(h0: float, turn: float, length: float) -> tuple[NDArray[np.float64], ...]:
    """A smooth walking turn: curvature κ(u) = (turn/L)(1 − cos 2πu/L), so the yaw rate rises from
    and falls back to zero (no step in the gyroscope). Returns (u, dx, dy, h) tables from the start."""
    u = np.linspace(0.0, length, TURN_TABLE_POINTS)
    h = h0 + turn * (u / length - np.sin(2 * np.pi * u / length) / (2 * np.pi))
    c, s = np.cos(h), np.sin(h)
    du = np.diff(u)
    dx = np.concatenate([[0.0], np.cumsum(0.5 * (c[1:] + c[:-1]) * du)])
    dy = np.concatenate([[0.0], np.cumsum(0.5 * (s[1:] + s[:-1]) * du)])
    # trapezoid over TURN_TABLE_POINTS samples: ~1e-10 m error over a 5 m turn
    return u, dx, dy, h


class _Path:
    """A walking path of straight lines and smooth turns, parametrised by arc length."""

    def __init__(self, x: float, y: float, h: float) -> None:
        self.parts: list[
            tuple[float, float, float, float, float, tuple[NDArray[np.float64], ...] | None]
        ] = []
        self.end = (x, y, h)
        self.total = 0.0

    def add_line(self, length: float) -> None:
        x, y, h = self.end
        self.parts.append((self.total, length, x, y, h, None))
        self.total += length
        self.end = (x + length * math.cos(h), y + length * math.sin(h), h)

    def add_turn(self, turn: float, length: float) -> None:
        x, y, h = self.end
        tab = _turn_table(h, turn, length)
        self.parts.append((self.total, length, x, y, h, tab))
        self.total += length
        self.end = (x + float(tab[1][-1]), y + float(tab[2][-1]), h + turn)

    def eval(self, s: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
        s0 = np.array([p[0] for p in self.parts])
        i = np.clip(np.searchsorted(s0, s, side="right") - 1, 0, len(s0) - 1)
        x, y, h = np.empty_like(s), np.empty_like(s), np.empty_like(s)
        for k, (a, length, px, py, ph, tab) in enumerate(self.parts):
            m = i == k
            if not m.any():
                continue
            u = np.clip(s[m] - a, 0.0, length)
            if tab is None:
                x[m], y[m], h[m] = px + u * math.cos(ph), py + u * math.sin(ph), ph
            else:
                x[m] = px + np.interp(u, tab[0], tab[1])
                y[m] = py + np.interp(u, tab[0], tab[2])
                h[m] = np.interp(u, tab[0], tab[3])
        return x, y, h


def _build_path(
    start: tuple[float, float], heading: float, legs: Sequence[Walk], radius: float
) -> tuple[_Path, list[tuple[float, float]]]:
    """Lines between the targets; at each intermediate target a smooth turn (tightest radius
    ``radius``, length 2·radius·angle) until the walker faces the next target, so every target is
    passed exactly."""
    path = _Path(start[0], start[1], heading)
    ranges: list[tuple[float, float]] = []
    for j, leg in enumerate(legs):
        s_begin = path.total
        px, py, h = path.end
        qx, qy = leg.x, leg.y
        if j > 0:
            dist = math.hypot(qx - px, qy - py)
            r = min(radius, MAX_ARC_FRACTION * dist / 2.0)
            turn = float(_wrap(math.atan2(qy - py, qx - px) - h))
            if abs(turn) > HEADING_TOL_RAD and r > 0:
                for _ in range(50):
                    length = 2.0 * r * abs(turn)
                    tab = _turn_table(h, turn, length)
                    ex, ey = px + float(tab[1][-1]), py + float(tab[2][-1])
                    # turn further until the end heading h + turn points at the target
                    new = turn + float(_wrap(math.atan2(qy - ey, qx - ex) - (h + turn)))
                    if abs(new - turn) < 1e-12:
                        break
                    turn = new
                path.add_turn(turn, 2.0 * r * abs(turn))
        px, py, _ = path.end
        path.end = (px, py, math.atan2(qy - py, qx - px))
        path.add_line(math.hypot(qx - px, qy - py))
        path.end = (qx, qy, path.end[2])
        ranges.append((s_begin, path.total))
    return path, ranges


@dataclass
class _Phase:
    """One stretch of the plan: 'still', 'turn' or 'walk', from t0 to t1 (s from the start)."""

    kind: str
    t0: float
    t1: float
    x: float = 0.0
    y: float = 0.0
    heading: float = 0.0
    delta: float = 0.0
    walk: _WalkBout | None = None


@dataclass
class _WalkBout:
    path: _Path
    t_knots: NDArray[np.float64]  # (n+1,) step boundaries, s
    s_knots: NDArray[np.float64]  # (n+1,) arc length at the boundaries
    lengths: NDArray[np.float64]
    durations: NDArray[np.float64]
    d: NDArray[np.float64]  # peak-to-valley per step
    mismatch: NDArray[np.float64]
    spline: CubicHermiteSpline


def _make_bout(
    t0: float,
    start: tuple[float, float],
    heading: float,
    legs: Sequence[Walk],
    walker: WalkerParams,
    rng: np.random.Generator,
) -> _WalkBout:
    """Steps of one walking bout: lengths from speed (with wobble and ramps), scaled to the path."""
    path, leg_ranges = _build_path(start, heading, legs, walker.turn_radius_m)
    total = path.total
    bounds = np.array([b for _, b in leg_ranges])

    def speed_at(s: float) -> float:
        j = min(int(np.searchsorted(bounds, s, side="right")), len(legs) - 1)
        a, b = leg_ranges[j]
        leg = legs[j]
        v1 = leg.speed if leg.speed_end is None else leg.speed_end
        u = 0.0 if b <= a else min(max((s - a) / (b - a), 0.0), 1.0)
        return leg.speed + (v1 - leg.speed) * u

    ramp = walker.ramp_factors
    raw_len: list[float] = []
    raw_dur: list[float] = []
    pos, wob = 0.0, 0.0
    nominal = walker.step_length(max(leg.speed for leg in legs))
    while pos < total + 2 * nominal or len(raw_len) < MIN_STEPS + 2 * len(ramp):
        wob = walker.speed_wobble_corr * wob + math.sqrt(1 - walker.speed_wobble_corr**2) * float(
            rng.normal(0.0, walker.speed_wobble)
        )
        v = speed_at(min(pos, total)) * math.exp(wob)
        length = walker.step_length(v)
        i = len(raw_len)
        factor = ramp[i] if i < len(ramp) else 1.0
        raw_len.append(length * factor)
        raw_dur.append(length / v)
        pos += length * factor
    lens = np.asarray(raw_len)
    durs = np.asarray(raw_dur)
    # choose the step count whose end-ramped sum is closest to the path length
    best_n, best_err = MIN_STEPS, math.inf
    for n in range(MIN_STEPS, len(lens) + 1):
        e = _end_ramp(n, ramp)
        err = abs(float(np.sum(lens[:n] * e)) - total)
        if err < best_err:
            best_n, best_err = n, err
    n = best_n
    lengths = lens[:n] * _end_ramp(n, ramp)
    lengths *= total / float(np.sum(lengths))
    durations = durs[:n]
    mismatch = np.clip(
        rng.normal(0.0, walker.step_mismatch, n),
        -MISMATCH_CLIP_SIGMA * walker.step_mismatch,
        MISMATCH_CLIP_SIGMA * walker.step_mismatch,
    )
    d = (lengths / (walker.beta * (1.0 + mismatch))) ** 4  # Eq. 4 inverted: D = (L / (β(1+m)))⁴
    t_knots = t0 + np.concatenate([[0.0], np.cumsum(durations)])
    s_knots = np.concatenate([[0.0], np.cumsum(lengths)])
    s_knots[-1] = total
    vbar = lengths / durations
    deriv = np.zeros(n + 1)
    deriv[1:-1] = 0.5 * (vbar[:-1] + vbar[1:])
    deriv[1:-1] = np.minimum(deriv[1:-1], 3.0 * np.minimum(vbar[:-1], vbar[1:]))  # keep it monotone
    spline = CubicHermiteSpline(t_knots, s_knots, deriv)
    return _WalkBout(path, t_knots, s_knots, lengths, durations, d, mismatch, spline)


def _end_ramp(n: int, ramp: tuple[float, ...]) -> NDArray[np.float64]:
    e = np.ones(n)
    for j, f in enumerate(ramp[: max(0, n - len(ramp))]):
        e[n - 1 - j] = f
    return e


def _compile(sc: Scenario, rng: np.random.Generator) -> list[_Phase]:
    """The plan as phases in time: stills, turns in place, walking bouts (turns inserted before a
    bout that does not start facing its first target)."""
    w = sc.walker
    phases: list[_Phase] = []
    t = 0.0
    x, y = sc.start_xy
    h = math.radians(sc.start_heading_deg)
    plan = list(sc.plan)
    i = 0
    rate_default = math.radians(w.turn_rate_deg_s)

    def add_turn(delta: float, rate: float) -> None:
        nonlocal t, h
        dur = max(abs(delta) / rate, MIN_TURN_S)
        phases.append(_Phase("turn", t, t + dur, x, y, h, delta))
        t += dur
        h = h + delta

    while i < len(plan):
        leg = plan[i]
        if isinstance(leg, Stop):
            phases.append(_Phase("still", t, t + leg.seconds, x, y, h))
            t += leg.seconds
            i += 1
        elif isinstance(leg, Turn):
            rate = rate_default if leg.rate_deg_s is None else math.radians(leg.rate_deg_s)
            add_turn(math.radians(leg.angle_deg), rate)
            i += 1
        else:
            legs: list[Walk] = []
            px, py = x, y
            while i < len(plan) and isinstance(plan[i], Walk):
                wl = plan[i]
                assert isinstance(wl, Walk)
                if math.hypot(wl.x - px, wl.y - py) >= MIN_LEG_M:
                    legs.append(wl)
                    px, py = wl.x, wl.y
                i += 1
            if not legs:
                continue
            delta = float(_wrap(math.atan2(legs[0].y - y, legs[0].x - x) - h))
            if abs(delta) > HEADING_TOL_RAD:
                add_turn(delta, rate_default)
            h = math.atan2(legs[0].y - y, legs[0].x - x)
            bout = _make_bout(t, (x, y), h, legs, w, rng)
            t1 = float(bout.t_knots[-1])
            phases.append(_Phase("walk", t, t1, x, y, h, walk=bout))
            t = t1
            x, y = legs[-1].x, legs[-1].y
            h = bout.path.end[2]
    if not phases:
        raise ValueError("scenario plan is empty")
    return phases


# --------------------------------------------------------------------------------------------
# Body motion on the grid
# --------------------------------------------------------------------------------------------


@dataclass
class _Body:
    t: NDArray[np.float64]
    cx: NDArray[np.float64]
    cy: NDArray[np.float64]
    heading: NDArray[np.float64]  # base yaw (walking direction), unwrapped
    yaw: NDArray[np.float64]
    pitch: NDArray[np.float64]
    roll: NDArray[np.float64]
    az: NDArray[np.float64]  # vertical acceleration of the body centre
    stride: NDArray[np.float64]  # cumulative step phase (steps) within bouts
    env: NDArray[np.float64]  # gait envelope 0..1
    moving: NDArray[np.bool_]


def _body_motion(sc: Scenario, phases: list[_Phase], rng: np.random.Generator) -> _Body:
    w = sc.walker
    wave = _wave(w.harmonic2, w.harmonic3, w.harmonic3_phase)
    t_end = phases[-1].t1
    n = int(math.ceil(t_end * GRID_HZ)) + 1
    t = np.arange(n) / GRID_HZ
    cx, cy, hd = np.zeros(n), np.zeros(n), np.zeros(n)
    az, stride, env, lat = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    moving = np.zeros(n, dtype=bool)
    edges = np.array([p.t0 for p in phases[1:]])
    which = np.searchsorted(edges, t, side="right")
    for k, ph in enumerate(phases):
        m = which == k
        tm = t[m]
        if ph.kind == "still":
            cx[m], cy[m], hd[m] = ph.x, ph.y, ph.heading
        elif ph.kind == "turn":
            tau = np.clip((tm - ph.t0) / (ph.t1 - ph.t0), 0.0, 1.0)
            cx[m], cy[m] = ph.x, ph.y
            hd[m] = ph.heading + ph.delta * (
                tau - np.sin(2 * np.pi * tau) / (2 * np.pi)
            )  # raised-cosine rate
        else:
            b = ph.walk
            assert b is not None
            nst = len(b.lengths)
            i = np.clip(np.searchsorted(b.t_knots, tm, side="right") - 1, 0, nst - 1)
            phi = np.clip((tm - b.t_knots[i]) / b.durations[i], 0.0, 1.0)
            e = _smoothstep((tm - b.t_knots[0]) / b.durations[0]) * _smoothstep(
                (b.t_knots[-1] - tm) / b.durations[-1]
            )
            surge = w.forward_surge * b.lengths[i] / (2 * np.pi) * (1 - np.cos(2 * np.pi * phi)) * e
            s = np.clip(b.spline(tm) + surge, 0.0, b.path.total)
            px, py, ph_h = b.path.eval(s)
            cx[m], cy[m], hd[m] = px, py, ph_h
            # vertical: the step's smooth waveform plus a heel-strike transient after the peak
            dt_peak = tm - (b.t_knots[i] + wave.phi_peak * b.durations[i])
            impact = np.where(
                dt_peak >= 0,
                w.impact_ratio
                * np.exp(-dt_peak / w.impact_tau_s)
                * np.sin(2 * np.pi * w.impact_hz * dt_peak),
                0.0,
            )
            az[m] = b.d[i] * (wave(phi) + impact)
            stride[m] = i + phi
            env[m] = e
            lat[m] = w.lateral_sway_m * e * np.sin(np.pi * (i + phi))
            moving[m] = (tm >= b.t_knots[0]) & (tm <= b.t_knots[-1])
    hd = np.unwrap(hd)
    # lateral sway along the left normal, standing sway everywhere
    cx = cx - np.sin(hd) * lat + _random_sines(rng, t, w.still_sway_m, SWAY_BAND_HZ)
    cy = cy + np.cos(hd) * lat + _random_sines(rng, t, w.still_sway_m, SWAY_BAND_HZ)
    sway = math.radians(w.still_sway_deg)
    yaw = (
        hd
        + math.radians(w.sway_yaw_deg) * env * np.cos(np.pi * stride)
        + _random_sines(rng, t, sway, SWAY_BAND_HZ)
    )
    roll = math.radians(w.sway_roll_deg) * env * np.sin(np.pi * stride) + _random_sines(
        rng, t, sway, SWAY_BAND_HZ
    )
    pitch = math.radians(w.sway_pitch_deg) * env * np.sin(2 * np.pi * stride) + _random_sines(
        rng, t, sway, SWAY_BAND_HZ
    )
    return _Body(t, cx, cy, hd, yaw, pitch, roll, az, stride, env, moving)


@dataclass
class _PhoneMotion:
    r_wp: NDArray[np.float64]  # (N, 3, 3) phone axes in the world
    pos: NDArray[np.float64]  # (N, 3) phone position, GF
    f_p: NDArray[np.float64]  # (N, 3) specific force, phone frame
    w_p: NDArray[np.float64]  # (N, 3) angular rate, phone frame
    lin_p: NDArray[np.float64]  # (N, 3) linear acceleration, phone frame


def _phone_motion(sc: Scenario, body: _Body, rng: np.random.Generator) -> _PhoneMotion:
    mount = sc.phone.mount_spec()
    r_bp = sc.phone.mount_rotation()
    t = body.t
    dt = 1.0 / GRID_HZ
    r_wb = _rz(body.yaw) @ _ry(body.pitch) @ _rx(body.roll)
    swing = math.radians(mount.swing_deg) * body.env * np.sin(np.pi * body.stride)
    r_swing = _ry(swing)
    r_rel = r_swing if mount.swing_deg > 0 else None
    if mount.wobble_deg > 0:
        a = math.radians(mount.wobble_deg)
        r_wob = (
            _rz(_random_sines(rng, t, a, WOBBLE_BAND_HZ))
            @ _ry(_random_sines(rng, t, a, WOBBLE_BAND_HZ))
            @ _rx(_random_sines(rng, t, a, WOBBLE_BAND_HZ))
        )
        r_rel = r_wob if r_rel is None else r_rel @ r_wob
    r_body = r_wb if r_rel is None else r_wb @ r_rel
    r_wp = r_body @ r_bp
    lever_b = np.asarray(mount.pivot_m) + np.einsum("nij,j->ni", r_swing, np.asarray(mount.offset_m))
    lever_w = np.einsum("nij,nj->ni", r_wb, lever_b)
    centre = np.stack([body.cx, body.cy, np.full_like(t, sc.site.tag_height_m)], axis=1)
    pos = centre + lever_w
    acc_w = _second_derivative(lever_w, dt)
    acc_w[:, 0] += _second_derivative(body.cx, dt)
    acc_w[:, 1] += _second_derivative(body.cy, dt)
    acc_w[:, 2] += body.az
    r_pw = np.swapaxes(r_wp, 1, 2)
    lin_p = np.einsum("nij,nj->ni", r_pw, acc_w)
    f_p = lin_p + r_pw[:, :, 2] * GRAVITY  # specific force: a − g, g = (0, 0, −9.81)
    # angular rate from the attitude: Ω = Rᵀ Ṙ (skew), central difference
    dr = np.empty_like(r_wp)
    dr[1:-1] = (r_wp[2:] - r_wp[:-2]) / (2 * dt)
    dr[0], dr[-1] = dr[1], dr[-2]
    om = r_pw @ dr
    w_p = 0.5 * np.stack(
        [om[:, 2, 1] - om[:, 1, 2], om[:, 0, 2] - om[:, 2, 0], om[:, 1, 0] - om[:, 0, 1]], axis=1
    )
    return _PhoneMotion(np.ascontiguousarray(r_wp), pos, f_p, w_p, lin_p)


# --------------------------------------------------------------------------------------------
# Sensors
# --------------------------------------------------------------------------------------------


def _gaps(
    rng: np.random.Generator, duration: float, rate: float, span: tuple[float, float]
) -> NDArray[np.float64]:
    """(K, 2) random [start, end) intervals (s)."""
    k = int(rng.poisson(rate * duration))
    starts = np.sort(rng.uniform(0.0, duration, k))
    lens = rng.uniform(span[0], span[1], k)
    return np.stack([starts, starts + lens], axis=1) if k else np.zeros((0, 2))


def _sample_times(
    rng: np.random.Generator, duration: float, rate_hz: float, p: PhoneParams, gaps: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Sample times (s from the start) of one stream: true rate off nominal, jitter, gaps removed."""
    rate = rate_hz * (1.0 + float(rng.normal(0.0, p.rate_error)))
    period = 1.0 / rate
    n = int(duration * rate)
    jitter = np.clip(rng.normal(0.0, p.jitter_ms * 1e-3, n), -0.45 * period, 0.45 * period)
    t = np.sort(float(rng.uniform(0.0, period)) + period * np.arange(n) + jitter)
    t = t[(t >= 0.0) & (t <= duration)]
    keep = np.ones(len(t), dtype=bool)
    for a, b in gaps:
        keep &= ~((t >= a) & (t < b))
    return t[keep]


def _interp_cols(
    tq: NDArray[np.float64], t: NDArray[np.float64], v: NDArray[np.float64]
) -> NDArray[np.float64]:
    return np.stack([np.interp(tq, t, v[:, j]) for j in range(v.shape[1])], axis=1)


def _rack_dipoles(sc: Scenario, rng: np.random.Generator) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Dipole positions (M, 3) and moments (M, 3) (µT at 1 m on axis) along every rack."""
    pos, mom = [], []
    for r in sc.site.racks:
        length = max(r.xmax - r.xmin, r.ymax - r.ymin)
        k = max(1, int(round(length / sc.rack_dipole_spacing_m)))
        u = (np.arange(k) + 0.5) / k
        if r.xmax - r.xmin >= r.ymax - r.ymin:
            px, py = r.xmin + u * (r.xmax - r.xmin), np.full(k, 0.5 * (r.ymin + r.ymax))
        else:
            px, py = np.full(k, 0.5 * (r.xmin + r.xmax)), r.ymin + u * (r.ymax - r.ymin)
        pos.append(np.stack([px, py, np.full(k, RACK_DIPOLE_HEIGHT_M)], axis=1))
        d = rng.normal(size=(k, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        mom.append(d * (sc.rack_mag_uT * rng.lognormal(0.0, RACK_DIPOLE_SPREAD, k))[:, None])
    if not pos:
        return np.zeros((0, 3)), np.zeros((0, 3))
    return np.concatenate(pos), np.concatenate(mom)


def _rack_field(
    p: NDArray[np.float64], dip_pos: NDArray[np.float64], dip_m: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Field (N, 3) µT of the rack dipoles at points p (N, 3): B = (3(m·r̂)r̂ − m) / (2 r³)."""
    if len(dip_pos) == 0:
        return np.zeros_like(p)
    r = p[:, None, :] - dip_pos[None, :, :]
    d = np.maximum(np.linalg.norm(r, axis=2), MIN_DIPOLE_DISTANCE_M)
    rh = r / d[:, :, None]
    mr = np.sum(dip_m[None] * rh, axis=2)
    b = (3 * mr[:, :, None] * rh - dip_m[None]) / (2 * d[:, :, None] ** 3)
    return b.sum(axis=1)


def _phone_streams(
    sc: Scenario, body: _Body, mo: _PhoneMotion, seed: int, t0_ns: int
) -> tuple[dict[str, ImuChunk], dict[str, Any]]:
    p = sc.phone
    if p.gravity_mode not in ("total", "split"):
        raise ValueError(f"gravity_mode must be 'total' or 'split', not {p.gravity_mode!r}")
    duration = float(body.t[-1])
    rng_t = _rng(seed, "imu_times")
    gaps = _gaps(rng_t, duration, p.gap_prob_per_s, p.gap_s)
    ta = _sample_times(rng_t, duration, p.rate_hz, p, gaps)
    tg = _sample_times(rng_t, duration, p.gyro_rate_hz, p, gaps)
    tm = _sample_times(rng_t, duration, p.mag_rate_hz, p, gaps)
    # accelerometer
    rng_a = _rng(seed, "acc")
    f = _interp_cols(ta, body.t, mo.f_p)
    total = f + np.asarray(p.acc_bias) + rng_a.normal(0.0, p.acc_noise, f.shape)
    # gyroscope with a random-walk bias
    rng_g = _rng(seed, "gyro")
    w = _interp_cols(tg, body.t, mo.w_p)
    steps = np.diff(np.concatenate([[0.0], tg]))
    walk = np.cumsum(rng_g.normal(0.0, 1.0, w.shape) * (p.gyro_bias_walk * np.sqrt(steps))[:, None], axis=0)
    gyro = w + np.asarray(p.gyro_bias) + walk + rng_g.normal(0.0, p.gyro_noise, w.shape)
    # magnetometer: h = A Rᵀ (h_E + h_racks(p)) + b
    rng_m = _rng(seed, "mag")
    dip_pos, dip_m = _rack_dipoles(sc, rng_m)
    r_m = _interp_cols(tm, body.t, mo.r_wp.reshape(-1, 9)).reshape(-1, 3, 3)
    # the rack field changes slowly along the path: evaluate it at RACK_FIELD_HZ and interpolate
    t_f = np.arange(0.0, duration + 1.0 / RACK_FIELD_HZ, 1.0 / RACK_FIELD_HZ)
    field_f = _rack_field(_interp_cols(t_f, body.t, mo.pos), dip_pos, dip_m)
    h_world = sc.earth.vector()[None, :] + _interp_cols(tm, t_f, field_f)
    h_phone = np.einsum("nji,nj->ni", r_m, h_world)
    mag = (
        h_phone @ np.asarray(p.soft_iron).T
        + np.asarray(p.hard_iron_uT)
        + rng_m.normal(0.0, p.mag_noise_uT, h_phone.shape)
    )
    # NaN samples (optional)
    rng_n = _rng(seed, "nan")
    for arr in (total, gyro, mag):
        bad = rng_n.random(len(arr)) < p.nan_prob
        arr[bad] = np.nan
    ns = lambda tt: t0_ns + np.round(tt * NS_PER_S).astype(np.int64)  # noqa: E731
    imu: dict[str, ImuChunk] = {}
    if p.gravity_mode == "total":
        imu["totalacceleration"] = ImuChunk("totalacceleration", ns(ta), total)
    else:
        # Android's fused gravity: true gravity plus a little low-passed linear acceleration, norm g
        g_true = _interp_cols(ta, body.t, mo.r_wp[:, 2, :]) * GRAVITY
        lin = _interp_cols(ta, body.t, mo.lin_p)
        alpha = 1.0 / (GRAVITY_FUSION_TAU_S * p.rate_hz)
        leak = lfilter([alpha], [1.0, alpha - 1.0], lin, axis=0)
        g_est = g_true + p.gravity_leak * leak
        g_est *= GRAVITY / np.linalg.norm(g_est, axis=1, keepdims=True)
        imu["accelerometer"] = ImuChunk("accelerometer", ns(ta), total - g_est)
        imu["gravity"] = ImuChunk("gravity", ns(ta), g_est)
    imu["gyroscope"] = ImuChunk("gyroscope", ns(tg), gyro)
    if p.has_magnetometer:
        imu["magnetometer"] = ImuChunk("magnetometer", ns(tm), mag)
    hidden = {
        "acc_bias": np.asarray(p.acc_bias, dtype=float),
        "gyro_bias": np.asarray(p.gyro_bias, dtype=float),
        "gyro_bias_walk_end": walk[-1].copy() if len(walk) else np.zeros(3),
        "hard_iron_uT": np.asarray(p.hard_iron_uT, dtype=float),
        "soft_iron": np.asarray(p.soft_iron, dtype=float),
        "earth_field_uT": sc.earth.vector(),
        "declination_rad": math.radians(sc.earth.declination_deg),
        "mount_rotation": sc.phone.mount_rotation(),
        "rack_dipoles": (dip_pos, dip_m),
        "gaps_s": gaps,
    }
    return {k: imu[k] for k in SENSORS if k in imu}, hidden


def _rng(seed: int, component: str) -> np.random.Generator:
    """An independent generator per component, so switching one feature off changes nothing else."""
    key = int.from_bytes(component.encode(), "little") % (2**63)
    return np.random.default_rng([int(seed) & (2**63 - 1), key])


# --------------------------------------------------------------------------------------------
# UWB
# --------------------------------------------------------------------------------------------


def _segment_rack_hits(
    p: NDArray[np.float64], q: NDArray[np.float64], racks: Sequence[Rack]
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """For segments p→q (..., 3): number of racks crossed and total penetration (m) (slab test)."""
    count = np.zeros(np.broadcast_shapes(p.shape, q.shape)[:-1], dtype=np.int64)
    pen = np.zeros(count.shape)
    d = q - p
    length = np.linalg.norm(d, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        for r in racks:
            lo = np.array([r.xmin, r.ymin, 0.0])
            hi = np.array([r.xmax, r.ymax, r.height])
            t1 = (lo - p) * inv
            t2 = (hi - p) * inv
            # a zero direction component: inside the slab -> (−inf, inf), outside -> empty
            inside = (p >= lo) & (p <= hi)
            t1 = np.where(d == 0, np.where(inside, -np.inf, np.inf), t1)
            t2 = np.where(d == 0, np.where(inside, np.inf, -np.inf), t2)
            tmin = np.max(np.minimum(t1, t2), axis=-1)
            tmax = np.min(np.maximum(t1, t2), axis=-1)
            a = np.maximum(tmin, 0.0)
            b = np.minimum(tmax, 1.0)
            through = np.clip(b - a, 0.0, None) * length
            hit = through > NLOS_MIN_PENETRATION_M
            count += hit
            pen += np.where(hit, through, 0.0)
    return count, pen


def _gamma(
    rng: np.random.Generator, mean: NDArray[np.float64] | float, sd: float, shape: tuple[int, ...]
) -> NDArray[np.float64]:
    """Positive draws with the given mean and standard deviation."""
    mean = np.broadcast_to(np.asarray(mean, dtype=float), shape)
    k = (mean / sd) ** 2
    return rng.gamma(k, sd * sd / mean)


@dataclass
class _UwbSim:
    t_phone: NDArray[np.float64]  # (E,) epoch times, s from start, phone clock
    ranges: NDArray[np.float64]  # (E, A) NaN where missing
    true: NDArray[np.float64]
    bias: NDArray[np.float64]
    shadowed: NDArray[np.bool_]
    nlos: NDArray[np.bool_]
    outlier: NDArray[np.bool_]


def _simulate_uwb(sc: Scenario, body: _Body, seed: int) -> _UwbSim:
    u = sc.uwb
    site = sc.site
    rng = _rng(seed, "uwb")
    duration = float(body.t[-1])
    period = 1.0 / u.rate_hz
    n = int(duration * u.rate_hz)
    jitter = np.clip(rng.normal(0.0, u.jitter_ms * 1e-3, n), -0.45 * period, 0.45 * period)
    te = np.sort(float(rng.uniform(0.0, period)) + period * np.arange(n) + jitter)
    te = te[(te >= 0) & (te <= duration)]
    outages = _gaps(rng, duration, u.outage_prob_per_s, u.outage_s)
    keep = np.ones(len(te), dtype=bool)
    for a, b in outages:
        keep &= ~((te >= a) & (te < b))
    te = te[keep]
    cx = np.interp(te, body.t, body.cx)
    cy = np.interp(te, body.t, body.cy)
    yaw = np.interp(te, body.t, body.yaw)
    tag = np.stack(
        [
            cx - u.lever_arm_m * np.cos(yaw),
            cy - u.lever_arm_m * np.sin(yaw),
            np.full_like(cx, site.tag_height_m),
        ],
        axis=1,
    )
    anc = np.array([[a.x, a.y, a.z] for a in site.anchors])
    e, na = len(te), len(anc)
    diff = anc[None, :, :] - tag[:, None, :]
    true = np.linalg.norm(diff, axis=2)
    horiz = np.maximum(np.linalg.norm(diff[:, :, :2], axis=2), 1e-9)
    cos_a = (diff[:, :, 0] * np.cos(yaw)[:, None] + diff[:, :, 1] * np.sin(yaw)[:, None]) / horiz
    shadowed = cos_a > 0.0
    w_sh = np.sqrt(np.clip(cos_a, 0.0, 1.0))
    bias = w_sh * _gamma(rng, u.shadow_bias_m, u.shadow_sigma_m, (e, na))
    count, _ = _segment_rack_hits(tag[:, None, :], anc[None, :, :], site.racks)
    nlos = count > 0
    nlos_mean = u.nlos_bias_mean * (1.0 + NLOS_PER_EXTRA_RACK * np.maximum(count - 1, 0))
    nlos_b = np.clip(_gamma(rng, nlos_mean, u.nlos_sigma_m, (e, na)), *u.nlos_bias_m)
    bias = bias + np.where(nlos, nlos_b, 0.0)
    outlier = rng.random((e, na)) < u.outlier_prob
    sign = np.where(rng.random((e, na)) < OUTLIER_POSITIVE_SHARE, 1.0, -1.0)
    bias = bias + np.where(outlier, sign * rng.uniform(*u.outlier_m, (e, na)), 0.0)
    noise = rng.normal(0.0, u.range_sigma, (e, na))
    drop = rng.random((e, na)) < (
        u.dropout_prob
        + np.where(shadowed, u.shadow_dropout_prob, 0.0)
        + np.where(nlos, u.nlos_dropout_prob, 0.0)
    )
    drop |= true > u.max_range_m
    meas = np.maximum(true + noise + bias, 0.0)
    meas[drop] = np.nan
    return _UwbSim(te, meas, true, bias, shadowed, nlos, outlier)


def master_solve(
    ranges: NDArray[np.float64], anchors: NDArray[np.float64], tag_height: float, min_anchors: int = 3
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """A cheap UWB master: per epoch, plain least squares for (x, y) with known anchor and tag
    heights, from a linearised start and Gauss-Newton.

    ranges: (E, A) metres, NaN where missing.  anchors: (A, 3) GF.
    Returns xy (E, 2), quality (E,) DWM1001-like 0–100, ok (E,) solved (>= min_anchors, not all
    on one line, good geometry, inside the site).
    """
    e = len(ranges)
    m = np.isfinite(ranges)
    nvis = m.sum(axis=1)
    wgt = m.astype(float)
    rho2 = np.where(m, ranges**2 - (tag_height - anchors[None, :, 2]) ** 2, 0.0)
    ax, ay = anchors[None, :, 0], anchors[None, :, 1]
    # linear start: x² + y² − 2 xᵢ x − 2 yᵢ y + (xᵢ² + yᵢ²) = ρᵢ², unknowns (x, y, x²+y²)
    a = np.stack(
        [
            np.broadcast_to(-2 * ax, (e, len(anchors))),
            np.broadcast_to(-2 * ay, (e, len(anchors))),
            np.ones((e, len(anchors))),
        ],
        axis=2,
    )
    bvec = rho2 - ax**2 - ay**2
    ata = np.einsum("ea,eai,eaj->eij", wgt, a, a) + 1e-9 * np.eye(3)
    atb = np.einsum("ea,eai,ea->ei", wgt, a, bvec)
    ok = nvis >= min_anchors
    xy = np.zeros((e, 2))
    cen = np.array([ax.mean(), ay.mean()])
    if ok.any():
        with np.errstate(all="ignore"):
            sol = np.linalg.solve(ata[ok], atb[ok][:, :, None])[:, :, 0]
        xy[ok] = sol[:, :2]
    xy[~ok] = cen
    bad = ~np.all(np.isfinite(xy), axis=1)
    xy[bad] = cen
    dz2 = (tag_height - anchors[None, :, 2]) ** 2
    det = np.zeros(e)
    for _ in range(MASTER_ITERATIONS):
        dx = xy[:, 0:1] - ax
        dy = xy[:, 1:2] - ay
        pred = np.sqrt(dx**2 + dy**2 + dz2)
        res = np.where(m, pred - np.nan_to_num(ranges), 0.0)
        jx, jy = dx / pred, dy / pred
        h11 = np.sum(wgt * jx * jx, 1)
        h12 = np.sum(wgt * jx * jy, 1)
        h22 = np.sum(wgt * jy * jy, 1)
        g1 = np.sum(wgt * jx * res, 1)
        g2 = np.sum(wgt * jy * res, 1)
        det = h11 * h22 - h12 * h12
        sd = np.where(np.abs(det) > 1e-12, det, 1.0)
        step = np.stack([(h22 * g1 - h12 * g2) / sd, (h11 * g2 - h12 * g1) / sd], axis=1)
        step[np.abs(det) <= 1e-12] = 0.0
        xy = xy - step
    dx = xy[:, 0:1] - ax
    dy = xy[:, 1:2] - ay
    pred = np.sqrt(dx**2 + dy**2 + dz2)
    res = np.where(m, pred - np.nan_to_num(ranges), 0.0)
    rms = np.sqrt(np.sum(res**2, 1) / np.maximum(nvis, 1))
    xmin, xmax = anchors[:, 0].min() - MASTER_BOUNDS_MARGIN_M, anchors[:, 0].max() + MASTER_BOUNDS_MARGIN_M
    ymin, ymax = anchors[:, 1].min() - MASTER_BOUNDS_MARGIN_M, anchors[:, 1].max() + MASTER_BOUNDS_MARGIN_M
    ok &= det > MASTER_MIN_DET * np.maximum(nvis, 1) ** 2
    # visible anchors on one line leave a mirror ambiguity: such an epoch cannot be solved
    nv = np.maximum(nvis, 1)
    mx = np.sum(wgt * ax, 1) / nv
    my = np.sum(wgt * ay, 1) / nv
    sxx = np.sum(wgt * (ax - mx[:, None]) ** 2, 1) / nv
    syy = np.sum(wgt * (ay - my[:, None]) ** 2, 1) / nv
    sxy = np.sum(wgt * (ax - mx[:, None]) * (ay - my[:, None]), 1) / nv
    min_spread = np.sqrt(np.maximum(0.5 * (sxx + syy) - np.sqrt(0.25 * (sxx - syy) ** 2 + sxy**2), 0.0))
    ok &= min_spread > MASTER_MIN_SPREAD_M
    ok &= np.all(np.isfinite(xy), axis=1)
    ok &= (xy[:, 0] > xmin) & (xy[:, 0] < xmax) & (xy[:, 1] > ymin) & (xy[:, 1] < ymax)
    quality = (
        100.0
        * np.clip(1.0 - rms / QUALITY_RMS_ZERO_M, 0.0, 1.0)
        * np.clip((nvis - 2) / (QUALITY_FULL_ANCHORS - 2), 0.0, 1.0)
    )
    return xy, np.round(quality), ok


def _anchor_ranges(sc: Scenario, seed: int) -> AnchorRanges:
    """Every anchor pair measured ``anchor_range_repeats`` times: LOS noise, NLOS bias through racks."""
    u = sc.uwb
    rng = _rng(seed, "anchor_ranges")
    anc = sc.site.anchors
    xyz = np.array([[a.x, a.y, a.z] for a in anc])
    ii, jj = np.triu_indices(len(anc), k=1)
    true = np.linalg.norm(xyz[jj] - xyz[ii], axis=1)
    blocked, _ = _segment_rack_hits(xyz[ii], xyz[jj], sc.site.racks)
    k = u.anchor_range_repeats
    shape = (len(ii), k)
    bias = np.clip(_gamma(rng, u.nlos_bias_mean, u.nlos_sigma_m, shape), *u.nlos_bias_m)
    r = true[:, None] + rng.normal(0.0, u.range_sigma, shape) + np.where(blocked[:, None] > 0, bias, 0.0)
    a_ids = tuple(anc[i].id for i in ii for _ in range(k))
    b_ids = tuple(anc[j].id for j in jj for _ in range(k))
    return AnchorRanges(a_ids, b_ids, r.reshape(-1))


# --------------------------------------------------------------------------------------------
# simulate
# --------------------------------------------------------------------------------------------


def simulate(scenario: Scenario, seed: int = 0) -> Recording:
    """Simulate a scenario. The same (scenario, seed) gives the same recording, bit for bit."""
    sc = scenario
    phases = _compile(sc, _rng(seed, "walk"))
    body = _body_motion(sc, phases, _rng(seed, "body"))
    motion = _phone_motion(sc, body, _rng(seed, "mount"))
    t0 = int(sc.start_epoch_ns)
    duration = float(body.t[-1])
    imu, hidden = _phone_streams(sc, body, motion, seed, t0)
    # UWB ranges, the master's fixes, UWB master clock
    uw = _simulate_uwb(sc, body, seed)
    drift = sc.uwb.clock_drift_ppm * 1e-6
    t_uwb = (
        t0 + int(sc.uwb.clock_offset_ns) + np.round(uw.t_phone * (1.0 + drift) * NS_PER_S).astype(np.int64)
    )
    ids = [a.id for a in sc.site.anchors]
    mask = np.isfinite(uw.ranges)
    ei, ai = np.nonzero(mask)
    all_ranges = UwbRanges(t_uwb[ei], tuple(ids[k] for k in ai), uw.ranges[ei, ai])
    range_truth = RangeTruth(
        uw.true[ei, ai], uw.bias[ei, ai], uw.shadowed[ei, ai], uw.nlos[ei, ai], uw.outlier[ei, ai]
    )
    anc = np.array([[a.x, a.y, a.z] for a in sc.site.anchors])
    xy, qual, ok = master_solve(uw.ranges, anc, sc.site.tag_height_m, sc.uwb.master_min_anchors)
    all_fixes = UwbFixes(
        t_uwb[ok], xy[ok, 0], xy[ok, 1], np.full(int(ok.sum()), sc.site.tag_height_m), qual[ok]
    )
    empty_f = UwbFixes(np.zeros(0, np.int64), np.zeros(0), np.zeros(0))
    empty_r = UwbRanges(np.zeros(0, np.int64), (), np.zeros(0))
    # truth at TRUTH_HZ
    nt = int(math.floor(duration * TRUTH_HZ)) + 1
    tt = np.arange(nt) / TRUTH_HZ
    x = np.interp(tt, body.t, body.cx)
    y = np.interp(tt, body.t, body.cy)
    hd = np.interp(tt, body.t, body.heading)
    yaw = np.interp(tt, body.t, body.yaw)
    act = np.where(_moving_at(tt, phases), MOTION, STILL)
    vx = np.gradient(body.cx, 1.0 / GRID_HZ)
    vy = np.gradient(body.cy, 1.0 / GRID_HZ)
    speed = np.interp(tt, body.t, np.hypot(vx, vy))
    lever = sc.uwb.lever_arm_m
    steps = _step_truth(phases, sc.walker, t0)
    truth = Truth(
        t_ns=t0 + np.round(tt * NS_PER_S).astype(np.int64),
        x=x,
        y=y,
        heading=_wrap(hd),
        yaw=yaw,
        activity=act,
        tag_x=x - lever * np.cos(yaw),
        tag_y=y - lever * np.sin(yaw),
        speed=speed,
        steps=steps,
    )
    hidden["phases"] = [(p.kind, p.t0, p.t1) for p in phases]
    return Recording(
        scenario=sc,
        seed=int(seed),
        site=sc.site,
        imu=imu,
        fixes=all_fixes if sc.uwb.fixes else empty_f,
        ranges=all_ranges if sc.uwb.ranges else empty_r,
        all_fixes=all_fixes,
        all_ranges=all_ranges,
        range_truth=range_truth,
        anchor_ranges=_anchor_ranges(sc, seed),
        truth=truth,
        beta=sc.walker.beta,
        clock_offset_ns=int(sc.uwb.clock_offset_ns),
        hidden=hidden,
        t_start_ns=t0,
        t_end_ns=t0 + int(round(duration * NS_PER_S)),
    )


def _moving_at(t: NDArray[np.float64], phases: list[_Phase]) -> NDArray[np.bool_]:
    out = np.zeros(len(t), dtype=bool)
    for p in phases:
        if p.kind == "walk" and p.walk is not None:
            out |= (t >= p.walk.t_knots[0]) & (t < p.walk.t_knots[-1])
    return out


def _step_truth(phases: list[_Phase], walker: WalkerParams, t0_ns: int) -> StepTruth:
    wave = _wave(walker.harmonic2, walker.harmonic3, walker.harmonic3_phase)
    bouts = [p.walk for p in phases if p.kind == "walk" and p.walk is not None]
    if not bouts:
        z = np.zeros(0)
        zi = np.zeros(0, dtype=np.int64)
        return StepTruth(zi, zi, z, z, z, z, z)
    ts = np.concatenate([b.t_knots[:-1] for b in bouts])
    te = np.concatenate([b.t_knots[1:] for b in bouts])
    d = np.concatenate([b.d for b in bouts])
    return StepTruth(
        t_start_ns=t0_ns + np.round(ts * NS_PER_S).astype(np.int64),
        t_end_ns=t0_ns + np.round(te * NS_PER_S).astype(np.int64),
        length_m=np.concatenate([b.lengths for b in bouts]),
        peak_to_valley=d,
        a_max=d * wave.w_max,
        a_min=d * wave.w_min,
        mismatch=np.concatenate([b.mismatch for b in bouts]),
    )


# --------------------------------------------------------------------------------------------
# Sites and scenarios
# --------------------------------------------------------------------------------------------


def paper_site() -> Site:
    """The paper-like outdoor site: 6 anchors on the perimeter of a 30 m × 26 m area (anchor 1 at the
    origin, anchor 2 on +x, anchor 5 opposite anchor 2, anchor 3 and 6 at opposite corners)."""
    anchors = (
        Anchor("1", 0.0, 0.0, 2.2),
        Anchor("2", 15.0, 0.0, 2.0),
        Anchor("3", 30.0, 0.0, 2.4),
        Anchor("4", 30.0, 26.0, 2.1),
        Anchor("5", 15.0, 26.0, 2.3),
        Anchor("6", 0.0, 26.0, 2.0),
    )
    return Site(anchors=anchors, tag_height_m=1.0, name="paper-outdoor")


def warehouse_site() -> Site:
    """A 40 m × 25 m warehouse: four rows of steel racks (split by a cross aisle at x = 19..21),
    aisles 3.8 m wide, racks 2.5 m high, 8 anchors on the perimeter at 5–5.5 m."""
    anchors = (
        Anchor("1", 0.0, 0.0, 5.2),
        Anchor("2", 20.0, 0.0, 5.5),
        Anchor("3", 40.0, 0.0, 5.0),
        Anchor("4", 40.0, 12.5, 5.4),
        Anchor("5", 40.0, 25.0, 5.1),
        Anchor("6", 20.0, 25.0, 5.5),
        Anchor("7", 0.0, 25.0, 5.3),
        Anchor("8", 0.0, 12.5, 5.0),
    )
    racks = tuple(
        Rack(x0, y0, x1, y0 + 1.2, 2.5)
        for y0 in (4.0, 9.0, 14.0, 19.0)
        for x0, x1 in ((6.0, 19.0), (21.0, 34.0))
    )
    return Site(anchors=anchors, racks=racks, tag_height_m=1.0, name="warehouse")


#: Ranges the scenario seed draws a person from: β, step length per speed (s), the peak-to-valley
#: D (m/s²) at the reference speed (m/s), pelvis yaw sway (deg).
PERSON_BETA = (0.40, 0.55)
PERSON_STEP_PER_SPEED_S = (0.17, 0.23)
PERSON_D_AT_REF = (3.5, 5.5)
PERSON_REF_SPEED = 1.2
PERSON_SWAY_YAW_DEG = (3.0, 6.0)


def _people(seed: int, mount: str) -> tuple[WalkerParams, PhoneParams, UwbParams, EarthField]:
    """The person, phone and day a scenario seed picks (all inside realistic ranges)."""
    rng = np.random.default_rng([int(seed) & (2**63 - 1), 7])
    beta = float(rng.uniform(*PERSON_BETA))
    per_speed = float(rng.uniform(*PERSON_STEP_PER_SPEED_S))
    # the step law follows the body: at the reference speed, D lands in a realistic band
    d_ref = float(rng.uniform(*PERSON_D_AT_REF))
    base = beta * d_ref**0.25 - per_speed * PERSON_REF_SPEED
    walker = WalkerParams(
        beta=beta,
        step_length_base_m=base,
        step_length_per_speed_s=per_speed,
        sway_yaw_deg=float(rng.uniform(*PERSON_SWAY_YAW_DEG)),
    )
    sign = np.where(rng.random(3) < 0.5, -1.0, 1.0)
    soft = np.eye(3) + np.triu(rng.normal(0.0, 0.03, (3, 3)))
    soft = 0.5 * (soft + soft.T)
    phone = PhoneParams(
        acc_bias=tuple(float(v) for v in rng.normal(0.0, 0.08, 3)),  # type: ignore[arg-type]
        gyro_bias=tuple(float(v) for v in sign * rng.uniform(0.005, 0.02, 3)),  # type: ignore[arg-type]
        hard_iron_uT=tuple(float(v) for v in rng.normal(0.0, 10.0, 3)),  # type: ignore[arg-type]
        soft_iron=_as_rows(soft),
        mount=mount,
        mount_tilt_deg=(float(rng.normal(0.0, 3.0)), float(rng.normal(0.0, 3.0))),
    )
    uwb = UwbParams(clock_offset_ns=int(rng.choice([-1, 1]) * rng.uniform(20e6, 80e6)))
    earth = EarthField(declination_deg=float(rng.uniform(-180.0, 180.0)))
    return walker, phone, uwb, earth


def paper_line(seed: int = 0, mount: str = "paper_zup") -> Scenario:
    """Paper experiment 1: 15 s still near anchor 2, walk 25 m toward anchor 5 (speeding up), turn
    back, 10 s still, walk back (slowing down), 5 s still. 50 m in all; reference line anchor 2 → 5."""
    walker, phone, uwb, earth = _people(seed, mount)
    plan: tuple[Leg, ...] = (
        Stop(15.0),
        Walk(15.0, 12.0, 1.0, 1.1),
        Walk(15.0, 25.5, 1.4),
        Turn(180.0),
        Stop(10.0),
        Walk(15.0, 13.0, 1.3, 1.2),
        Walk(15.0, 0.5, 0.9),
        Stop(5.0),
    )
    return Scenario(
        "paper_line",
        paper_site(),
        plan,
        start_xy=(15.0, 0.5),
        start_heading_deg=90.0,
        walker=walker,
        phone=phone,
        uwb=uwb,
        earth=earth,
        reference=((15.0, 0.0), (15.0, 26.0)),
    )


def paper_loop(seed: int = 0, mount: str = "paper_zup") -> Scenario:
    """Paper experiment 2: 10 s still near anchor 6, a ~93 m loop to the opposite corner (anchor 3)
    and back by another way, pace changing, walking turns; 5 s still at the end."""
    walker, phone, uwb, earth = _people(seed, mount)
    plan: tuple[Leg, ...] = (
        Stop(10.0),
        Walk(5.0, 6.0, 1.2),
        Walk(28.5, 1.5, 1.5),
        Walk(28.5, 20.0, 1.1, 1.3),
        Walk(14.0, 14.0, 1.0),
        Walk(1.5, 24.5, 1.4, 1.0),
        Stop(5.0),
    )
    return Scenario(
        "paper_loop",
        paper_site(),
        plan,
        start_xy=(1.5, 24.5),
        start_heading_deg=-60.0,
        walker=walker,
        phone=phone,
        uwb=uwb,
        earth=earth,
        reference=((1.5, 24.5), (5.0, 6.0), (28.5, 1.5), (28.5, 20.0), (14.0, 14.0), (1.5, 24.5)),
    )


def warehouse_aisles(seed: int = 0, mount: str = "belt_upright") -> Scenario:
    """Aisles between steel racks: a serpentine through three aisles with picking stops, turns in
    place to face a rack, rack NLOS on ranges and magnetic disturbance near racks."""
    walker, phone, uwb, earth = _people(seed, mount)
    plan: tuple[Leg, ...] = (
        Stop(8.0),
        Walk(3.0, 7.1, 1.1),
        Walk(15.0, 7.1, 1.3),
        Stop(4.0),
        Turn(90.0),
        Stop(5.0),
        Turn(-90.0),
        Walk(37.0, 7.1, 1.4),
        Walk(37.0, 12.1, 1.2),
        Walk(20.0, 12.1, 1.2, 0.9),
        Stop(6.0),
        Turn(-120.0),
        Stop(3.0),
        Walk(20.0, 17.1, 1.0),
        Walk(30.0, 17.1, 1.2),
        Stop(4.0),
        Turn(-90.0),
        Stop(4.0),
        Walk(3.0, 17.1, 1.4, 1.2),
        Walk(3.0, 2.0, 1.1),
        Stop(5.0),
    )
    return Scenario(
        "warehouse_aisles",
        warehouse_site(),
        plan,
        start_xy=(2.0, 2.0),
        start_heading_deg=90.0,
        walker=walker,
        phone=phone,
        uwb=uwb,
        earth=earth,
        reference=((2.0, 2.0), *((leg.x, leg.y) for leg in plan if isinstance(leg, Walk))),
    )


#: Scenario factories by name: ``SCENARIOS[name](seed) -> Scenario``.
SCENARIOS: dict[str, Callable[..., Scenario]] = {
    "paper_line": paper_line,
    "paper_loop": paper_loop,
    "warehouse_aisles": warehouse_aisles,
}


# --------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------

TRUTH_HEADER = ("time_ns", "x", "y", "heading_rad", "activity")
TRUTH_STEPS_HEADER = ("t_start_ns", "t_end_ns", "length_m", "peak_to_valley", "a_max", "a_min")


def write_recording(rec: Recording, folder: str | Path) -> dict[str, Path]:
    """Write a recording in DESIGN.md's formats; returns {what: path}.

    phone.jsonl (Sensor Logger push messages, one per 0.25 s), uwb_fixes.csv, uwb_ranges.csv (when
    the scenario delivers them), site.json, anchor_ranges.csv, truth.csv
    (``time_ns,x,y,heading_rad,activity``), truth_steps.csv and meta.json (hidden parameters).
    """
    from tracker import formats

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    paths["phone"] = out / "phone.jsonl"
    formats.write_phone_jsonl(paths["phone"], rec.imu, rec.device_id, rec.session_id)
    if rec.scenario.uwb.fixes:
        paths["fixes"] = out / "uwb_fixes.csv"
        formats.write_uwb_fixes_csv(paths["fixes"], {rec.tag_id: rec.fixes})
    if rec.scenario.uwb.ranges:
        paths["ranges"] = out / "uwb_ranges.csv"
        formats.write_uwb_ranges_csv(paths["ranges"], {rec.tag_id: rec.ranges})
    paths["site"] = out / "site.json"
    formats.write_site(paths["site"], rec.site)
    paths["anchor_ranges"] = out / "anchor_ranges.csv"
    formats.write_anchor_ranges_csv(paths["anchor_ranges"], rec.anchor_ranges.rows())
    tr = rec.truth
    paths["truth"] = out / "truth.csv"
    with open(paths["truth"], "w", encoding="utf-8", newline="\n") as f:
        f.write(",".join(TRUTH_HEADER) + "\n")
        for row in zip(
            tr.t_ns.tolist(),
            tr.x.tolist(),
            tr.y.tolist(),
            tr.heading.tolist(),
            tr.activity.tolist(),
            strict=True,
        ):
            f.write(f"{row[0]},{row[1]!r},{row[2]!r},{row[3]!r},{row[4]}\n")
    st = tr.steps
    paths["truth_steps"] = out / "truth_steps.csv"
    with open(paths["truth_steps"], "w", encoding="utf-8", newline="\n") as f:
        f.write(",".join(TRUTH_STEPS_HEADER) + "\n")
        for i in range(len(st)):
            f.write(
                f"{int(st.t_start_ns[i])},{int(st.t_end_ns[i])},{float(st.length_m[i])!r},"
                f"{float(st.peak_to_valley[i])!r},{float(st.a_max[i])!r},{float(st.a_min[i])!r}\n"
            )
    paths["meta"] = out / "meta.json"
    meta = {
        "scenario": rec.scenario.name,
        "seed": rec.seed,
        "tag": rec.tag_id,
        "t_start_ns": rec.t_start_ns,
        "t_end_ns": rec.t_end_ns,
        "beta": rec.beta,
        "clock_offset_ns": rec.clock_offset_ns,
        "clock_drift_ppm": rec.scenario.uwb.clock_drift_ppm,
        "lever_arm_m": rec.scenario.uwb.lever_arm_m,
        "mount": rec.scenario.phone.mount if isinstance(rec.scenario.phone.mount, str) else "custom",
        "gravity_mode": rec.scenario.phone.gravity_mode,
        "step_count": rec.truth.step_count,
        "distance_m": rec.truth.distance_m,
        "reference": [list(p) for p in rec.scenario.reference],
        "hidden": {
            k: np.asarray(v).tolist()
            for k, v in rec.hidden.items()
            if k
            in (
                "acc_bias",
                "gyro_bias",
                "hard_iron_uT",
                "soft_iron",
                "earth_field_uT",
                "declination_rad",
                "mount_rotation",
            )
        },
    }
    with open(paths["meta"], "w", encoding="utf-8") as f:
        json.dump(meta, f, indent=2)
        f.write("\n")
    return paths
