"""Simulator inputs: every constant of the simulator, the walker, mount, phone, UWB and earth-field
parameters, and the plan (:class:`Walk`, :class:`Stop`, :class:`Turn`) that makes a :class:`Scenario`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tracker.types import (
    Site,
)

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
#: Band (Hz) of the slow wander of a hand-held phone's yaw offset and pitch between re-grips: the
#: hand drifts over seconds to tens of seconds.
HAND_WANDER_BAND_HZ = (0.02, 0.15)
#: Band (Hz) of a hand-held phone's shake: the arm's response to heel strikes, and physiological
#: tremor (8–12 Hz; Elble & Koller, *Tremor*, 1990); the IPIN 2023 walks move up to ~12 Hz.
SHAKE_BAND_HZ = (3.0, 12.0)
#: Share of the walking shake left standing still: postural tremor, typically of order 0.01–0.1 m/s²
#: (0.05 × the default 1.2 m/s²).
SHAKE_STILL_SHARE = 0.05
#: Order of the arm's low-pass (Butterworth) that the hand's oscillations pass through.
ARM_FILTER_ORDER = 2
#: A re-grip's yaw offset is clipped at this many standard deviations.
GRIP_CLIP_SIGMA = 2.5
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
    hold: HandHold | None = None


@dataclass(frozen=True)
class HandHold:
    """A phone held in the hand in front of the chest, screen up, top toward the walking direction
    (texting / navigation pose), moving relative to the walker (a :class:`Mount` with ``hold`` set).

    The phone's attitude is not the pelvis's: with ψ the walking direction,
    ``R = Rz(ψ + offset(t) + sway_yaw(t)) · Rx(sway_roll(t)) · Ry(−pitch(t) + sway_pitch(t)) ·
    R_mount · R_shake(t)``: yaw about the vertical, roll about the horizontal forward axis, pitch
    about the lateral axis; ``R_mount`` (the mount's rotation, tilt included) has pitch 0.

    Grip (the slow part): the phone's top points ``offset`` (deg, CCW) off the walking direction and
    ``pitch`` (deg) above the horizontal. Each grip draws the offset from N(offset_deg,
    offset_sigma_deg) (clipped at :data:`GRIP_CLIP_SIGMA` σ) and the pitch uniformly in pitch_deg; a
    re-grip (the phone turned to the face, moved to the other hand, looked at again) comes at a
    Poisson rate of regrip_per_min and blends to the new grip over regrip_s (smoothstep). Between
    re-grips both wander by about wander_deg in :data:`HAND_WANDER_BAND_HZ`. The offset between a
    hand-held device's forward axis and the walking direction ("misalignment") is typically tens of
    degrees and changes when the phone is handled (e.g. Combettes & Renaudin, IEEE/ASME Trans.
    Mechatronics 2017).

    Sway (the gait part), all scaled by the gait envelope: (yaw, pitch, roll) amplitudes
    sway_stride_deg at stride frequency (half the step frequency) and sway_step_deg at step
    frequency. The stride terms are ``cos(π·stride + φ)`` with φ = sway_stride_phase_deg; the step
    terms ``sin(2π·stride)``. The pelvis's yaw is ``cos(π·stride)``: the hand's is against it (the
    thorax turns against the pelvis: Bruijn et al., Gait & Posture 2008), and its roll adds to the
    lateral sway's acceleration (as on the real walks). stride_acc_vertical (m/s²) is a vertical bob
    of the hand at stride frequency, ``sin(π·stride)`` (left and right steps differ).

    Shake: the hand's response to heel strikes, random sines in :data:`SHAKE_BAND_HZ`, shake_deg
    (deg, each phone axis) and shake_acc (m/s², each phone axis) while walking, scaled by the gait
    envelope down to :data:`SHAKE_STILL_SHARE` of it standing still (postural tremor).

    Arm: the pelvis's vertical acceleration, lateral sway and forward surge reach the hand through a
    causal Butterworth low-pass of :data:`ARM_FILTER_ORDER` at arm_cutoff_hz (a delay of tens of ms
    at step frequency) scaled by vertical_gain, lateral_gain and forward_gain; the walk's mean motion
    and turns pass unchanged.

    The defaults follow the IPIN 2023 Track 3 training walks 01–05 (hand-held Android phones;
    Torres-Sospedra et al., Zenodo 2023, doi 10.5281/zenodo.8362205), measured while walking with the
    phone in front (pitch 25–80°: 84 % of their walking time) by ``scripts/handheld_stats.py``, which
    prints the simulator's figures beside them. Medians over the 20 walks (simulated paper_loop,
    seeds 0–2): pitch 56° (51°; per-walk medians 46–65°); angle amplitudes (deg) about the vertical /
    the horizontal phone x / the horizontal forward axis, stride band 11.6 / 5.5 / 6.5 (11.8 / 6.1 /
    7.0), step band 2.3 / 2.1 / 2.1 (2.2 / 2.2 / 2.3), 3–12 Hz 0.6 / 0.5 / 0.5 (0.5 / 0.4 / 0.5);
    acceleration amplitudes (m/s²) vertical stride 0.71 (0.70), step 1.65 (1.69), 3–12 Hz 0.74
    (0.92); lateral stride 1.94 (1.88), step 0.86 (0.55); forward stride 1.10 (0.97), step 0.96
    (1.05). Pitch changes of > 10° within 2 s: 5.2 per minute (2.4; the walks also change pose,
    which this mount does not). The yaw offset and its re-grips cannot be measured there (no
    heading truth between the waypoints): offset_sigma_deg is a typical value.
    """

    pitch_deg: tuple[float, float] = (45.0, 65.0)
    offset_deg: float = 0.0
    offset_sigma_deg: float = 20.0
    regrip_per_min: float = 2.0
    regrip_s: float = 1.0
    wander_deg: float = 12.0
    sway_stride_deg: tuple[float, float, float] = (11.5, 5.5, 6.5)
    sway_stride_phase_deg: tuple[float, float, float] = (180.0, -90.0, 90.0)
    sway_step_deg: tuple[float, float, float] = (2.3, 2.0, 2.0)
    stride_acc_vertical: float = 0.75
    shake_deg: float = 0.75
    shake_acc: float = 1.2
    arm_cutoff_hz: float = 6.0
    vertical_gain: float = 0.65
    lateral_gain: float = 1.0
    forward_gain: float = 0.5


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
#: Phone screen up, top (y) forward, x right (flat; a hand-held phone's pitch is its grip's).
_FLAT_TOP_FORWARD = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
#: Phone screen up, top (y) forward and raised 30°, x right: held in front to read the screen.
_HAND = _rot_y(math.radians(-30.0)) @ _FLAT_TOP_FORWARD
#: Phone top (y) forward, x up, screen (z) toward the body (left: the right hand): held at the side.
_SWINGING = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])

#: Named mounts.
MOUNTS: dict[str, Mount] = {
    "paper_zup": Mount(_as_rows(_PAPER_ZUP)),
    "belt_upright": Mount(_as_rows(_BELT_UPRIGHT)),
    "pocket": Mount(
        _as_rows(_POCKET), pivot_m=(0.0, -0.12, 0.0), offset_m=(0.06, 0.0, -0.22), swing_deg=10.0
    ),
    "hand": Mount(_as_rows(_HAND), offset_m=(0.35, -0.05, 0.25), wobble_deg=2.0),
    # held in front of the chest to be read, with grip, sway, shake and the arm's damping
    "handheld": Mount(_as_rows(_FLAT_TOP_FORWARD), offset_m=(0.35, -0.05, 0.25), hold=HandHold()),
    # in the right hand of a swinging arm: a pendulum from the shoulder (0.45 m above the body
    # centre, 0.2 m to the right), hand 0.65 m below it, swinging ±20° at stride frequency (typical
    # arm swing at 1–1.5 m/s is 30–45° peak to peak at the shoulder)
    "swinging": Mount(
        _as_rows(_SWINGING), pivot_m=(0.0, -0.20, 0.45), offset_m=(0.0, 0.0, -0.65), swing_deg=20.0
    ),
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

    The master's fixes (all off by default; ranges are never changed by these):
    fix_sigma_m: extra white noise (m, std per axis) on each fix, after the solve (1 Hz fixes with
    σ = 1 m are ``rate_hz=1.0, fix_sigma_m=1.0``: the range noise adds a few cm).
    fix_noise_corr_s: the ``fix_sigma_m`` noise correlated over this long (s; first-order
    Gauss-Markov from fix to fix; 0: white): a master that smooths its solutions, the multipath of
    a place, the body's shadow. Real fix errors are correlated from one 10 Hz fix to the next.
    fix_lag_s: master latency (s): a fix is stamped ``fix_lag_s`` after the ranges it was solved
    from, so it reports where the blinker was that long before its time stamp (fixes stamped past
    the end of the walk are dropped). Real masters lag by some 0.1–0.3 s (solve and report cycle).
    fix_along_track_bias_m: the body's shadow as an along-track bias of the fix (m): each fix is
    moved this far backward along the body's heading (anchors in front read long, which pushes a
    multilateration behind the walker; the range-level shadow bias above does this implicitly).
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
    fix_sigma_m: float = 0.0
    fix_noise_corr_s: float = 0.0
    fix_lag_s: float = 0.0
    fix_along_track_bias_m: float = 0.0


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
# Plans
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
