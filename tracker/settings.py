"""Every threshold of the tracker, named and documented, in one frozen dataclass.

Nothing here is person-specific: the tracker learns the walker (β, samples per step l, biases,
magnetometer calibration, UWB noise, clock offset) online. The values are physical or sensor
properties (phone noise floors, human gait ranges, UWB error levels), not tuned to one recording.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any

from tracker.magcal import MagCalSettings


@dataclass(frozen=True)
class TrackerSettings:
    """Settings of :class:`tracker.person.PersonTracker` (Fusion's ``FusionAhrsSettings`` style)."""

    # --- stream handling -------------------------------------------------------------------------
    #: Samples are released for processing once every sensor stream is this far past them, so that
    #: sensors (and UWB) arriving in separate messages are merged in time order.
    reorder_window_s: float = 0.3
    #: A gyroscope/magnetometer sample farther than this from an accelerometer sample is not
    #: interpolated onto it (the sensor is treated as missing there).
    max_interp_gap_s: float = 0.15
    #: A gap between accelerometer samples longer than this is an IMU gap: step detection restarts
    #: and the heading is not integrated across it.
    imu_gap_s: float = 0.5
    #: A gyroscope or magnetometer stream this far (s) behind the accelerometer has stopped (or,
    #: never seen, is absent): the accelerometer goes on without it. Sensors that arrive in
    #: separate messages, up to this far apart, are still merged exactly.
    sensor_absent_s: float = 5.0
    #: UWB data this far ahead of the newest IMU data is processed without waiting for the phone
    #: (a phone that stopped still gets UWB-only positions).
    imu_absent_s: float = 2.0
    #: Longest time a UWB fix waits for the step that contains it to be detected.
    max_uwb_hold_s: float = 1.2

    # --- frames (gravity, vertical axis) ----------------------------------------------------------
    #: Time constant of the gravity low-pass that finds "up" for any phone mounting (s).
    gravity_tau_s: float = 1.5

    # --- activity detection, Eq. 1-2 --------------------------------------------------------------
    #: t_m for the accelerometer: trace of the window covariance, (m/s²)².
    still_acc_var: float = 0.5
    #: t_m for the gyroscope: trace of the window covariance, (rad/s)².
    still_gyro_var: float = 0.015
    #: Eq. 1 rule: 'any' (the paper: still if one covariance is below its threshold) or 'all'.
    activity_rule: str = "any"
    #: With 'any', the gyroscope may call a window still only while the accelerometer covariance
    #: is below this multiple of its threshold (walking shakes far more; a steady phone turns little).
    still_acc_walk_factor: float = 4.0
    #: Window length k = window_steps · l (Eq. 2: k = 3 l).
    window_steps: float = 3.0
    #: Parameters (k, biases) change only at multiples of this many samples of the stream, so
    #: results do not depend on how the stream was chunked.
    block_samples: int = 512

    # --- adaptive bias, Eq. 3 ---------------------------------------------------------------------
    #: Minimum standstill before its average is used as the bias (s).
    bias_min_still_s: float = 1.0
    #: Largest plausible gyroscope bias (rad/s); a larger standstill mean is a slow turn, not a bias.
    max_gyro_bias: float = 0.1
    #: Gyro bias before any standstill, per axis (rad/s): a consumer MEMS gyroscope's residual bias
    #: is up to about 1-2 °/s.
    gyro_bias_prior_sigma: float = 0.03
    #: How far a held phone's attitude wanders during a standstill (rad, ~3°): the mean rate of a
    #: standstill of T s measures the bias to within wander/T, so short hand-held standstills
    #: barely move the bias (0: the paper's rule, each standstill's mean replaces it).
    gyro_bias_wander_rad: float = 0.05
    #: χ²(3) gate (p = 0.999) between a standstill's mean rate and the current bias: a farther mean
    #: is a slow turn in place or handling, not a bias.
    gyro_bias_gate_chi2: float = 16.3

    # --- step detection, Section III.C ------------------------------------------------------------
    #: Average human step frequency used to initialise l (Hz).
    step_freq_init_hz: float = 1.5
    #: Low-pass prefilter cut-off (Hz), 2nd-order Butterworth.
    step_lowpass_hz: float = 3.0
    #: Adaptive thresholds p_a = ratio·a_M, v_a = ratio·a_m of recent steps.
    threshold_ratio: float = 0.8
    #: Number of recent steps whose peaks and valleys set the reference a_M, a_m.
    threshold_memory: int = 4
    #: Floors under the adaptive thresholds (m/s²): below this a lobe is noise, never a step.
    min_peak: float = 0.4
    min_valley: float = -0.4
    #: If no step is accepted for this many step durations while moving, the reference relaxes.
    threshold_relax_steps: float = 1.5
    #: Factor applied to the reference at each relaxation.
    threshold_relax_factor: float = 0.6
    #: Walking rhythm: a lobe that starts within rhythm_slack·l of the last step's end, or a
    #: candidate step at least rhythm_min_length·l long, needs only rhythm_threshold_ratio of the
    #: reference (left/right and step-to-step variation is larger than 20 %).
    rhythm_slack: float = 0.25
    rhythm_min_length: float = 0.7
    rhythm_threshold_ratio: float = 0.5
    #: Post-processing when the walk ends: the lobes since the last step are looked at again with
    #: thresholds of this fraction of the reference (the last steps of a walk are weaker).
    post_threshold_ratio: float = 0.4
    #: Plausible step duration (s).
    min_step_s: float = 0.25
    max_step_s: float = 1.6
    #: Weight of each new step in the running mean of l (samples per step).
    l_update_weight: float = 0.2

    # --- step length, Eq. 4-5 ---------------------------------------------------------------------
    #: β before any UWB has been seen (Weinberg coefficient for an average adult, m/(m/s²)^¼).
    beta_prior: float = 0.47
    #: β_n from UWB: window of at least this many steps ...
    beta_window_steps: int = 5
    #: ... and at least this chord (m), judged on the PDR's chord (the UWB one is noisy) ...
    beta_min_chord_m: float = 3.0
    #: ... and long enough that the fixes' noise at its ends makes at most this relative error of
    #: the chord (σ_chord / chord): 1 Hz fixes with 1 m noise need ~8 m, 10 Hz with 0.3 m need 3 m.
    beta_max_rel_sigma: float = 0.1
    #: A window that has not reached its chord after this many steps drops its oldest step (a walk
    #: that turns back and forth keeps its chord short).
    beta_max_window_steps: int = 40
    #: Plausible β range; β_n outside it are rejected.
    beta_min: float = 0.2
    beta_max: float = 0.9
    #: Reject β_n farther than this many robust sigmas (MAD) from the running median.
    beta_outlier_sigmas: float = 3.0
    #: Relative floor of the robust sigma (a β_n within this fraction of the median is kept).
    beta_outlier_floor: float = 0.08
    #: Consecutive steps of one β window are at most this far apart (s): a missed step breaks it.
    beta_max_step_gap_s: float = 0.2
    #: Step-length noise as a fraction of the step (process noise Q) for a steady phone; the NIS
    #: controller (q_adapt_rate) scales it up for a hand-held one.
    step_length_sigma_ratio: float = 0.08

    # --- heading, magnetometer (Eq. 6-7, 9-10) ----------------------------------------------------
    #: Online magnetometer calibration (refits every 60 accepted readings, ~5 s at 50 Hz: the
    #: field changes slowly and each refit costs an eigen-solve).
    magcal: MagCalSettings = field(default_factory=lambda: MagCalSettings(refit_every=60))
    #: Gyro heading random walk (rad/√s) in Q, for a steady phone (scaled like the step noise).
    gyro_heading_noise: float = 0.01
    #: Rate (1/s) of the NIS consistency controller that scales the PDR process noise (heading,
    #: step length, walking position noise) so that the fixes' NIS stays χ²(2): ln s moves by at
    #: most rate/2 per second, so it adapts within a few seconds, a few fixes at 1 Hz (0: off).
    q_adapt_rate: float = 1.0
    #: Largest scale of those variances: 50 ≈ 7 × the standard deviations, a hand-held phone
    #: (sway, a turning hand, magnetic disturbance, missed and split steps: heading 0.07 rad/√s,
    #: step length 55 %) against a steady one.
    q_scale_max: float = 50.0
    #: Magnetometer heading noise r (rad) for Eq. 10.
    mag_heading_sigma: float = 0.12
    #: Shift between magnetic and GF heading: samples needed, and their allowed spread (rad).
    mag_shift_min_samples: int = 3
    mag_shift_max_spread: float = 0.25
    #: A step whose magnetometer heading change disagrees with the gyroscope by more than this
    #: (rad) is disturbed (steel racks) and not used.
    mag_gyro_consistency: float = 0.25

    # --- UWB (Eq. 11-12) --------------------------------------------------------------------------
    #: Blinker lever arm: distance behind the body centre, along the heading (m).
    lever_arm_m: float = 0.10
    #: Initial UWB fix noise (m, per axis); learned online from the innovations.
    uwb_sigma_init: float = 0.3
    uwb_sigma_min: float = 0.05
    uwb_sigma_max: float = 2.0
    #: Weight of each innovation in the learned UWB noise ('innovation' source) and in the range
    #: noise.
    uwb_sigma_learn_rate: float = 0.02
    #: Where the fix noise is learned from: 'pdr_diff', the fix-to-fix displacement minus the
    #: PDR's over the same interval (what the PDR cannot explain; immune to the filter's own
    #: errors), or 'innovation', covariance matching of the innovations (books PDR errors as fix
    #: noise when the PDR's covariance is too small).
    uwb_sigma_source: str = "pdr_diff"
    #: Fix pairs in the running median of the 'pdr_diff' estimate (a few seconds at 10 Hz, about
    #: a minute at 1 Hz: the noise level of a site changes slowly) ...
    uwb_sigma_window: int = 60
    #: ... pairs needed before it replaces uwb_sigma_init ...
    uwb_sigma_min_pairs: int = 8
    #: ... and the longest fix interval used (s): over longer ones the PDR's own drift counts.
    uwb_sigma_max_gap_s: float = 2.0
    #: Initial raw-range noise (m); learned online.
    range_sigma_init: float = 0.2
    #: Range variance factor for anchors in front of the walker (body shadowing).
    shadow_variance_factor: float = 4.0
    #: Learned body-shadow range bias is clamped to [0, this] (m).
    shadow_bias_max: float = 0.8
    #: Chi-square gates (probability 0.999) for 2-D fixes, scalar ranges and headings.
    gate_chi2_2d: float = 13.8
    gate_chi2_1d: float = 10.8
    #: Filter is lost when UWB keeps being gated this long and this consistently: re-initialise.
    lockout_s: float = 2.5
    lockout_min_fixes: int = 5
    lockout_max_spread_m: float = 1.0
    #: Guard "never worse than the fixes": a fix farther from the fused track than its own noise
    #: allows (|ν|²/σ² above this χ²(2) bound, p = 0.99) extends a run ...
    guard_chi2: float = 9.21
    #: ... and a consistent run of at least this many fixes (0: guard off) ...
    guard_min_fixes: int = 3
    #: ... over at least this long (s: a few fixes at 1 Hz, a few steps at 10 Hz, longer than an
    #: NLOS burst of body shadowing) re-weights the filter, and re-initialises it if it goes on.
    guard_s: float = 3.0
    #: Heading uncertainty after a guard re-weighting (rad, ~30°): a consistent offset is most
    #: often a drifted heading.
    guard_heading_sigma: float = 0.5
    #: Mounting (tracker.mounting): RMS rotation rate over a stride above which the phone swings
    #: (rad/s; a hand-held phone held to be read turns well under 1 rad/s, a swinging hand or a
    #: trouser pocket several).
    mount_swing_rms: float = 1.5
    #: Strides that must agree before a mode change or a rotation relative to the walk is taken.
    mount_confirm_strides: int = 3
    #: The walking axis is used only when the fore-aft acceleration clearly dominates (eigenvalue
    #: ratio of the stride's horizontal acceleration; in turns the centripetal part blurs it).
    mount_axis_min_ratio: float = 5.0
    #: ... and only on a straight stride (gyro heading change below this, rad, ~9°): in a turn the
    #: centripetal acceleration tilts the principal axis.
    mount_axis_max_turn: float = 0.15
    #: A change of heading relative to the walking axis larger than this (rad, 34°) is the phone
    #: turned in the hand; sway and the stride-to-stride scatter of the axis stay below it
    #: (0: rotation handling off) ...
    mount_rotation_rad: float = 0.6
    #: ... and the reference follows smaller changes with this weight per stride (the fixes also
    #: correct the heading).
    mount_axis_weight: float = 0.2
    #: Heading from UWB: chord of at least this (m) over a straight stretch (gyro turn below
    #: uwb_heading_max_turn rad), measured over windows of uwb_heading_window_s.
    uwb_heading_min_chord_m: float = 2.0
    uwb_heading_max_turn: float = 0.15
    uwb_heading_window_s: float = 3.0
    #: Fixes averaged at each end of a chord: half-width (s).
    chord_end_halfwidth_s: float = 0.3
    #: Position random walk when the IMU says nothing about motion (IMU missing) (m/√s).
    no_imu_position_noise: float = 1.0
    #: Position random walk while standing still (m/√s).
    still_position_noise: float = 0.02
    #: Moving this long without a detected step: the position random walk is the walking one.
    stepless_motion_s: float = 1.2
    #: Position random walk while moving, on top of the step noise (m/√s), phone fixed to the body
    #: (belt, pocket, at the ear) ...
    motion_position_noise: float = 0.05
    #: ... and in a hand (mount modes in_front, swinging): the hand moves the phone around the
    #: body by a decimetre or more within a stride, and the walk between steps is less even.
    motion_position_noise_handheld: float = 0.1
    #: Initial heading uncertainty once set from the UWB course (rad), floor.
    heading_init_sigma_min: float = 0.05
    #: Clock offset (UWB master minus phone) learning from the innovations along the walking
    #: direction: rate (0 = off) and bound (s). Off by default: with master fixes, body shadowing
    #: shifts fixes backwards along the walk just as a clock offset does, and the two cannot be told
    #: apart from the innovations. The offset prior (PersonTracker clock_offset_ns, which the server
    #: estimates from receive times) is always applied.
    clock_learn_rate: float = 0.0
    clock_offset_max_s: float = 0.5
    #: β samples needed before the clock offset is learned (a wrong β also biases along-track).
    clock_min_beta_samples: int = 5
    #: Minimum speed for clock-offset learning (m/s).
    clock_min_speed: float = 0.5
    #: Range epochs: ranges within this time form one multilateration epoch (s).
    range_epoch_s: float = 0.02
    #: Use raw ranges in the EKF when they arrive ('auto'), or always fixes ('fixes').
    uwb_mode: str = "auto"
    #: Fixes farther than this outside the site's bounds are rejected (m).
    site_margin_m: float = 20.0

    def replace(self, **changes: Any) -> TrackerSettings:
        """A copy with ``changes``; unknown names raise TypeError naming them."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise TypeError(f"unknown tracker settings: {', '.join(unknown)}")
        return replace(self, **changes)
