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
    #: UWB data that arrives behind the phone's (a master posting late, a slower network path) is
    #: waited for by as much as it has been late, up to this (s): the filter's horizon stays that far
    #: behind the phone's newest sample, so that late fixes are used at their own time, as offline;
    #: within imu_absent_s of the last UWB datum the filter waits for UWB anyway. Sparse fixes (one
    #: every 10 s, delivered 2 s late) otherwise landed behind the filter and moved the track by up
    #: to 12 m from the same data delivered on time ...
    uwb_delay_max_s: float = 3.0
    #: ... as late as the latest of the batches fed over this much phone time (s): a spike (a spool
    #: after a Wi-Fi outage, which the server re-tracks) is forgotten, and the live pose's latency
    #: comes back to the phone's.
    uwb_delay_memory_s: float = 30.0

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
    #: reference (left/right and step-to-step variation is larger than 20 %: a real hand-held or
    #: swinging phone's step can be a third of the one before). 0.5 before the twenty-fourth
    #: session; 0.3 on real phones: the Oxford step-counter dataset's 60 traces (five walkers,
    #: three phone makes, seven placements) 1.9 → 1.5 % mean |error| (0.4: 1.6 %, 0.2 and 0.0,
    #: the floors alone: 1.5 %), the IPIN dev walks' fused/fixes 0.605 / 0.396 / 0.264 → 0.605 /
    #: 0.384 / 0.256 (worst walk 0.81 / 0.52 / 0.48 → 0.82 / 0.54 / 0.47; 0.2 puts the 1 Hz worst
    #: at 0.84); the simulated walks find 2 more of 1 742 steps.
    rhythm_slack: float = 0.25
    rhythm_min_length: float = 0.7
    rhythm_threshold_ratio: float = 0.3
    #: "The usual length" above is judged against l, but at most the population's step
    #: (1/``step_freq_init_hz``): l can learn a stride (two steps merged, from handling or a slow
    #: walk before a walk), and then a walk's weaker steps are not of the usual length, their
    #: valleys are refused, and two steps merge into one, which keeps l at a stride. On the IPIN
    #: dev walks l starts each walk at 1.5–2× the walk's own (their logs begin with handling);
    #: with 2 s IMU holes every 30 s this had held l at a stride for the first 6 s of T02 rep 01
    #: (1.29× its fixes, now 0.60). A slow walker's steps (l above the cap) are no worse off:
    #: simulated walks at 0.45–1.3 m/s, four mountings, count the same steps but one pocket walk's
    #: 288 → 291 of 296, and the Oxford counts are the same (False: judged against l alone).
    rhythm_length_capped: bool = True
    #: Post-processing when the walk ends: the lobes since the last step are looked at again with
    #: thresholds of this fraction of the reference (the last steps of a walk are weaker).
    post_threshold_ratio: float = 0.4
    #: A valley that would end a step shorter than ``min_step_s`` is a dip inside the step (the
    #: other leg's heel strike felt by a phone in a trouser pocket): the step waits for the next
    #: valley (False: the step is refused there).
    short_valley_waits: bool = True
    #: Plausible step duration (s).
    min_step_s: float = 0.25
    max_step_s: float = 1.6
    #: Weight of each new step in the running mean of l (samples per step).
    l_update_weight: float = 0.2

    # --- step length, Eq. 4-5 ---------------------------------------------------------------------
    #: β before any UWB has been seen (Weinberg coefficient for an average adult, m/(m/s²)^¼).
    beta_prior: float = 0.47
    #: The prior's relative standard deviation: β is the inverse-variance weighted mean of the
    #: prior and the windows' β_n (Eq. 5 with the prior as one more sample). Weinberg's coefficient
    #: differs between adults and between phone mountings by a fifth or so. A window at 1 Hz fixes
    #: with 1 m noise measures β to ~10 %: alone it no longer replaces a sound prior by its noise,
    #: and four such windows already outweigh the prior sixteen to one. 0: the windows alone (the
    #: paper's plain average).
    beta_prior_rel_sigma: float = 0.2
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
    #: β windows remembered for Eq. 5's average and the outlier test: the last 1 000 (hours of
    #: walking), so that a tracker on a long-running server does not grow without bound.
    beta_samples_max: int = 1000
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
    #: Heading noise of a turn, as a fraction of the whole turn the gyroscope measured (a turn of
    #: Θ adds (ratio·Θ)² to the heading variance, shared by its predictions, step_update.turn_share):
    #: a phone gyroscope's scale-factor error (of the order of 1 %), phone fixed to the body ...
    turn_heading_sigma_ratio: float = 0.01
    #: ... and in a hand (mount modes in_front, swinging), where the hand turns the phone by more
    #: or less than the body turns: 6 % (chosen on the 20 dev walks over five noise seeds).
    turn_heading_sigma_ratio_handheld: float = 0.06
    #: A turn is one manoeuvre: its pieces (split at steps and fixes) count as one turn while
    #: they come within about this long (s), so the turn term does not depend on the fix rate.
    turn_heading_memory_s: float = 2.0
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
    #: Blinker lever arm: distance behind the body centre, along the heading (m). The paper puts
    #: the blinker on the belt and says no more: 0, the prior of the offset that
    #: tracker/fix_offset.py learns while walking (lever arm, body shadow and lag together).
    lever_arm_m: float = 0.0
    #: UWB fix noise until it is learned (m, per axis): pessimistic, a warehouse with NLOS, so that
    #: the first fixes of an unknown source are not over-trusted (a 1 m source taken for 0.3 m sets
    #: the first heading from noise and takes a minute to recover). Learned within
    #: uwb_sigma_min_pairs fixes (under a second at 10 Hz).
    uwb_sigma_init: float = 1.0
    #: Bounds of the learned fix noise (m, per axis). The floor: no source is better than a few
    #: centimetres. The ceiling only stops a runaway estimate: the 'pdr_diff' learner measures what
    #: the PDR cannot explain, so a ceiling below the fixes' real noise over-trusts them (the IPIN
    #: dev walks with 1 Hz fixes of σ 3 m: fused/fixes 0.70, worst walk 1.30, with a 2 m ceiling;
    #: 0.59 and 0.91 with 5 m; σ 5 m fixes: 1.06 and 0.70). A UWB master in heavy NLOS, or a BLE or
    #: Wi-Fi RTT source fed in as fixes, is that noisy.
    uwb_sigma_min: float = 0.05
    uwb_sigma_max: float = 5.0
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
    #: ... fixes paired at least this far apart (s): fix errors correlated over less (a master's
    #: smoothing, the body's shadow) have partly decorrelated, and the pair sees more of the fixes'
    #: noise than consecutive fixes at 10 Hz do (tracker/fix_update.py: learn_fix_noise). About a
    #: step: longer pairs see still more of it, but also more of a hand-held PDR's own error
    #: (simulated hand-held walks with 0.3 m noise correlated over 0.5 s: fused/UWB-only 0.90 with
    #: consecutive pairs, 0.76 at 0.5 s, 0.80 at 1.5 s; belt-worn 0.86, 0.69, 0.67). A 1 Hz source
    #: pairs consecutive fixes as before ...
    uwb_sigma_pair_s: float = 0.5
    #: ... and at most this far (s): over longer ones the PDR's own drift counts.
    uwb_sigma_max_gap_s: float = 2.0
    #: The fix errors' correlation in time (tracker/fix_update.py: FixCorrelation), from what the
    #: PDR cannot explain over two lags, consecutive fixes and the pairs above: a master that smooths
    #: its fixes, or the multipath of a place walked through slowly, makes errors that do not
    #: average out fix by fix, and a filter that takes them for white follows them. Learned and
    #: used (False: every fix's error independent, as Eq. 12 has it) ...
    uwb_corr_learn: bool = True
    #: ... over this many pairs of each lag (half a minute at 10 Hz: the ratio of two noisy means
    #: must be good to a few per cent to tell white noise from correlated) ...
    uwb_corr_window: int = 300
    #: ... from this many on ...
    uwb_corr_min_pairs: int = 100
    #: ... each the mean of its smallest share (NLOS outliers and the pairs they make left out) ...
    uwb_corr_trim: float = 0.8
    #: ... refitted every this many pairs (5 s at 10 Hz: the correlation of a source changes
    #: slowly, and a fit costs some 20 µs) ...
    uwb_corr_refit_pairs: int = 50
    #: ... where a ratio of the short lag's mean |d|² to the long lag's at or above this is white
    #: noise (the ratio's own noise over the window is a few hundredths, and the PDR's displacement
    #: over the long lag adds a little; errors correlated over 0.1 s would give 0.64 at 10 Hz, and
    #: raise σ by 0.3 %) ...
    uwb_corr_white_ratio: float = 0.8
    #: ... with a correlation time of at most this (s) ...
    uwb_corr_tau_max_s: float = 2.0
    #: ... and the noise's level (its sill, which pairs at the long lag see only in part) at most
    #: this factor over what they see: 1.5 is τ = 0.85 s with pairs 0.5 s apart, beyond which two
    #: lags of 0.1 and 0.5 s cannot tell one τ from a longer one (their ratio is 0.25 at 0.85 s,
    #: 0.24 at 1 s, 0.22 at 2 s, 0.20 for ever: within the ratio's own noise over the window and
    #: the PDR's over the long lag), so a larger factor is a guess at τ. 2.0 before the twentieth
    #: session: IPIN dev walks at 10 Hz, σ 0.3 m, fix noise correlated over 1 s and 2 s
    #: (`bench_realphones --fix-corr`): worst walk 1.20 and 1.19× its fixes, 1.11 and 1.14 at 1.5
    #: (pooled 0.857 → 0.859, 0.930 → 0.944; over 0.5 s 0.737 → 0.727, worst 1.08 → 1.01); the
    #: second simulator's belt and pocket walks correlated over 1–2 s lose 0.02–0.03 of UWB-only.
    uwb_corr_sill_max: float = 1.5
    #: The learned fix noise is reported (event 'fix_noise', m) when it has moved by this share of
    #: the value last reported: the median of 60 pairs wanders by a tenth or so within a few
    #: seconds, a quarter is the source or the place changing (the bench's simulated 10 Hz walks,
    #: whose fixes' noise follows the racks' NLOS: 6–14 events a minute; a 1 Hz walk: about one) ...
    uwb_sigma_report_rel: float = 0.25
    #: ... and its correlation time (event 'fix_corr', s) by this much, or from white to
    #: correlated and back.
    uwb_corr_report_s: float = 0.2
    #: Before the heading is known the noise comes from second differences of fixes whose two
    #: intervals differ by at most this share (a dropped fix breaks the even spacing).
    uwb_second_diff_spacing: float = 0.3
    #: ... and at most this long (s): over longer ones the walker's own acceleration counts.
    uwb_second_diff_max_gap_s: float = 0.25
    #: Initial raw-range noise (m); learned online (covariance matching, tracker/range_update.py) ...
    range_sigma_init: float = 0.2
    #: ... up to this (m): innovations also carry the PDR's error, which a larger bound would let
    #: the range noise absorb.
    range_sigma_max: float = 2.0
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
    guard_min_fixes: int = 4
    #: ... over at least this long (s: four fixes at 1 Hz, a few steps at 10 Hz) re-weights the
    #: filter, and re-initialises it if it goes on. 3 fixes over 3 s before the seventeenth
    #: session: a PDR gone wrong (a phone turned end for end) was then metres off 10 Hz fixes for
    #: 3 s. 4 over 1.5 s is the same at 1 Hz (fixes of σ 5 m, whose noise the first fixes do not
    #: know yet, set off 3 over 1.5 s: worst walk 1.04 → 1.30) and half the time at 10 Hz; it
    #: changed nothing on the IPIN dev walks at the issue's settings nor on the simulated walks
    #: but one (swinging paper_loop 0.449 → 0.445 of UWB-only); the phone turned by π at 80 s,
    #: 10 Hz 0.64 → 0.56; fixes every 5 s 1.01 → 0.985.
    guard_s: float = 1.5
    #: Heading uncertainty after a guard re-weighting (rad, ~30°): a consistent offset is most
    #: often a drifted heading.
    guard_heading_sigma: float = 0.5
    #: A run that began with a jump of the fixes away from a track they agreed with (the first
    #: fix outside differs from the last inside, at most ``guard_jump_gap_s`` before it, by
    #: |Δν|²/2σ² > guard_chi2) must last this long (s) before the guard, or the gate's lock-out,
    #: acts: a PDR gone wrong drifts away from the fixes (a heading 180° off at 1.4 m/s moves ν
    #: 0.28 m per 10 Hz fix), fixes that jump are an NLOS burst, a rack or a body between tag and
    #: anchors for a few seconds, which the guard followed after 1.5 s and then had to leave.
    #: A burst the filter was moved into (it lasted longer) ends with the fixes jumping back by
    #: its own jump: that is taken as the end, at guard_s. IPIN dev walks with NLOS bursts
    #: (bench_realphones --nlos-bursts 0.1,3,3: 10 % of the time in 3 s bursts of 3 m), 10 Hz
    #: fixes of 0.3 m: fused/fixes 0.95 -> 0.55 (worst walk 2.56 -> 1.20), with 5 % outliers as
    #: well 0.72 -> 0.32; 2 s bursts of 2 m 0.53 -> 0.48. What it costs: bursts of 1.5 m drag the
    #: track half-way in before they are refused, and its way back is a jump too, 0.64 -> 0.67;
    #: 8 s bursts of 2 m with outliers 0.44 -> 0.49 (worst 0.88 -> 1.44: the lock-out took the
    #: track into the burst 2.5 s later). 1 Hz fixes of 1 m cannot tell a 3 m jump from their
    #: noise (the same). The issue's settings, the simulated walks, the phones without a
    #: gyroscope and with IMU holes: the same to the bit.
    guard_jump_s: float = 4.0
    #: ... the last fix inside at most this long (s) before the run's first: over a longer gap in
    #: the fixes the PDR's drift counts, and the first fixes after it are no jump.
    guard_jump_gap_s: float = 1.5
    #: ... and by at least this much (m): a smaller jump is what a step applied at once, a turn
    #: without a gyroscope or fixes noisier than their learned σ do (the simulated paper loop
    #: without its gyroscope: a jump under a metre held the guard 2.5 s longer at 45 s, 1.06 ->
    #: 1.45 of its fixes; the IPIN burst figures above are the same with the floor).
    guard_jump_min_m: float = 1.0
    #: A burst the gate let through (no larger than the fixes' noise allows, which correlated
    #: noise raises): its fixes drag the track into it, the run that began with its jump ends,
    #: and when the burst ends the fixes jump back from a track they agree with, which the jump
    #: rule above took for a new burst and waited out, the track off meanwhile. A run whose
    #: first jump undoes the last one (within guard_chi2, at most ``guard_burst_memory_s``
    #: after it), after the accepted fixes had moved the track at least this share of that jump
    #: into it (0.5: nearer the burst than where it was), ends the burst ... IPIN dev walks, 10 Hz
    #: fixes (pooled, worst walk): 10 % of the time in 3 s bursts of 3 m 0.549 (1.20) → 0.485
    #: (0.96); 5 % in 2 s of 2 m 0.48 (1.05) → 0.455 (0.77); 1.5 m bursts 0.674 → 0.627; with
    #: the noise correlated over 0.5 s and 5 % in 2 s of 2 m 0.790 (1.25) → 0.753 (1.05); 8 s
    #: bursts 0.547 → 0.536; 1 Hz, the issue's settings, the simulated walks and the second
    #: simulator the same to the printed digit.
    guard_burst_end_drag: float = 0.5
    #: ... the last jump remembered this long (s): past the longest burst the jump rule waits
    #: out (``guard_jump_s``) and the 8 s bursts measured ...
    guard_burst_memory_s: float = 10.0
    #: ... and the guard acts on it after ``guard_min_fixes`` fixes and this long (s): the fixes
    #: are back where they agreed with the track before the burst, nothing to wait for.
    guard_burst_end_s: float = 0.0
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
    #: ... in which at least this many steps ended: Eq. 11 takes the chord for the walk's course,
    #: but between the fixes of a walker who stood (a blip of motion at the window's end) it is
    #: the fixes' noise (two 1 m fixes lie 2 m apart about one time in three). A walk covers the
    #: 2 m chord in 3 s in three steps or more.
    uwb_heading_min_steps: int = 3
    #: Fixes averaged at each end of a chord: half-width (s).
    chord_end_halfwidth_s: float = 0.3
    #: The fused pose is drawn at each step (the paper's rate), after a UWB correction when none
    #: has been drawn for this long (s), and at once after a re-initialisation: a worker standing
    #: still, or one the fixes pulled back, moves on the map's stream and in the safety checks as
    #: the fixes correct the filter, and a walker is drawn at the fixes' rate, not only at steps. A
    #: step comes every ~0.5 s, in which a walker goes 0.7 m and may turn a corner: drawn at steps
    #: only, the stream, the safety checks and a reader interpolating the track in time cut the
    #: corner between two steps' poses (on the 20 IPIN dev walks with 10 Hz fixes of 5 cm noise,
    #: fused/fixes at the waypoints 1.31 drawn at steps and after a second standing, 0.73 drawn
    #: every 0.1 s). 0.05: every fix of a master up to 20 Hz (a 10 Hz master's fixes come 0.1 s
    #: apart give or take its clock's jitter). 0: at steps only.
    fused_pose_between_steps_s: float = 0.05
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
    #: While the heading is unknown (or lost to an IMU hole and followed as it was), the position's
    #: variance grows with the PDR's chord since the last fix (|c|²/2 per axis: the walker went |c|
    #: in an unknown direction), not only by Δs² per step (a random walk): tracker/step_update.py
    #: chord_spread. Off: Δs² per step.
    unknown_heading_chord: bool = True
    #: Initial heading uncertainty once set from the UWB course (rad), floor.
    heading_init_sigma_min: float = 0.05
    #: The initial heading from the walk's shape (tracker/heading_path.py): the PDR's path in the
    #: gyro's frame fitted to the accepted fixes by a rotation (and a scale for the unlearned β),
    #: whichever of it and the UWB course comes first. Off: the course only.
    heading_path_init: bool = True
    #: ... over the fixes of at most this long (s): a phone gyro's heading drifts by hundredths
    #: of a radian in that time, and a hand's yaw wanders little more ...
    heading_path_window_s: float = 20.0
    #: ... or, when fewer than heading_path_init_min_fixes fixes fall inside it (a fix every
    #: 10–20 s, most refused as NLOS), over the last heading_path_init_min_fixes fixes of at most
    #: this long (s):
    #: the gyro's drift over a minute (hundredths of a radian per √s after its bias) is still well
    #: inside heading_path_max_sigma. Without it sparse fixes never give the heading (IPIN dev
    #: walks with a fix every 20 s: the heading never known, the track a random walk around them).
    heading_path_sparse_window_s: float = 60.0
    #: ... once at least this many fixes (a rotation, a scale and a translation are fitted: 3 leave
    #: 2 degrees of freedom for the residual, whose σ is floored at the fixes' own, so few fixes
    #: can only make σ_ψ larger; the extent below is what rules out a fit on fixes close together.
    #: With sparse fixes the 4th comes late: IPIN dev walks with fixes every 5 s, fused/fixes 1.13
    #: with 4, 1.01 with 3; at 0.5 Hz and faster the same within 0.003) ...
    heading_path_min_fixes: int = 3
    #: ... but the first heading (PathHeading) from 2 fixes already when their chord is long
    #: enough: two fit exactly, σ_ψ = √2·σ/(k·chord) from the fixes' σ alone, under
    #: heading_path_max_sigma only when the fixes are far apart (1 m fixes 1 s apart never are:
    #: the same tracks at 0.5 Hz and faster). IPIN dev walks with a fix every 5 s, σ 0.3 m: 0.90 →
    #: 0.84 m (the fixes interpolated 0.81 m); every 10 s 1.66 → 1.45 m, every 20 s 4.02 → 3.37 m;
    #: with 10 % outliers as well 1.13 → 1.10 m and 1.67 → 1.46 m.
    heading_path_init_min_fixes: int = 2
    #: ... span a path of at least this RMS extent about its centre (m): a walker who has gone a
    #: couple of steps, not one standing still in the fixes' noise ...
    heading_path_min_extent_m: float = 1.5
    #: ... and the fit's σ_ψ (from its own residual) is at most this (rad): about the UWB
    #: course's over a 3 m chord through 1 m fixes; the EKF refines it ...
    heading_path_max_sigma: float = 0.3
    #: ... with the path's scale k (β not learned yet) within these bounds: outside them the path
    #: and the fixes do not describe the same walk (a step detector off, fixes of another tag).
    heading_path_scale: tuple[float, float] = (0.5, 2.0)
    #: The heading checked against the walk's shape while it is known (tracker/heading_path.py,
    #: HeadingCheck): the same fit over the fixes of the last heading_check_path_m (and the same
    #: extent, σ and scale bounds) every heading_check_hop_s. When it puts the heading more than
    #: heading_check_rad away from the filter's, beyond gate_chi2_1d of both σ, in
    #: heading_check_confirm checks in a row, the filter's heading is wrong beyond what its
    #: linearisation can mend (a phone turned end for end in the hand: its gyro turns by π, the
    #: walker does not, and the principal axis of the gait is blind to π) and is set from the fit
    #: (event heading_reset, degrees). Off: the fixes and the guard alone.
    heading_check: bool = True
    #: ... over the fixes of the last this many metres walked (an RMS extent of 2.3 m along a
    #: straight line, above heading_path_min_extent_m) ...
    heading_check_path_m: float = 8.0
    #: ... and at most this long (s): fixes of a walker standing add no extent and dilute the
    #: fit's, whose measure is the RMS about the centre ...
    heading_check_window_s: float = 12.0
    #: ... every this long (s), on fixes at least heading_check_pair_s apart (the walk's shape
    #: needs no more; a fit costs per fix) ...
    heading_check_hop_s: float = 1.0
    heading_check_pair_s: float = 0.25
    #: ... a difference of at least this (rad, 57°): the EKF's linearisation and the fixes mend
    #: smaller ones ...
    heading_check_rad: float = 1.0
    heading_check_confirm: int = 2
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
    #: A clock offset between phone and master found in the walk (tracker/clock.py): the search
    #: range, ± (s; 0 = off). Offsets up to the server's clock_prior_min_s (30 s) are not given
    #: to the trackers (they depend on the delivery), so the search covers them.
    clock_search_s: float = 30.0
    #: Its grid (s): half a second over the whole range, then a tenth around the best, where a
    #: parabola refines the minimum.
    clock_search_grid_s: float = 0.5
    clock_search_fine_grid_s: float = 0.1
    #: Fixes per window (s), how often a window is evaluated (s), and how much of the gyroscope
    #: path after the window's end is waited for (s: fixes early by this much are fully seen).
    clock_search_window_s: float = 45.0
    clock_search_hop_s: float = 10.0
    #: After this many windows in a row with a clear minimum at the current offset, the hop
    #: doubles, at most this many times (10 s -> 40 s: the search costs a few % of the tracker).
    clock_search_calm_windows: int = 3
    clock_search_calm_doublings: int = 2
    clock_search_after_s: float = 20.0
    #: A window uses the steps the front end knew this long before the filter's time at its
    #: evaluation (s): a step is found a little after it ends, and live and offline must see the
    #: same steps.
    clock_search_step_known_s: float = 2.0
    #: Fixes a window needs, and at most (evenly thinned beyond: 10 Hz fixes say no more than 4 Hz
    #: ones about an offset of seconds: 60 in 45 s).
    clock_search_min_fixes: int = 20
    clock_search_max_fixes: int = 60
    #: Fixes farther than this many robust σ from the best fit are left out (NLOS).
    clock_search_outlier_sigmas: float = 3.0
    #: The smallest offset corrected (s): below, a lag is the fix offset's (tracker/fix_offset.py).
    clock_search_min_s: float = 1.0
    #: A window says something when its best J is at most this share of J's median over the grid
    #: (the path turned or changed speed: a straight walk fits every τ alike) ...
    clock_search_sharpness: float = 0.4
    #: ... and it is decisive when the best τ also fits at most this share of J(0) (mean squared
    #: residual) ...
    clock_search_max_ratio: float = 0.7
    #: ... by at least this likelihood ratio n·ΔJ/σ̂² (σ̂² = J(τ̂)/2: in units of the fixes' own noise;
    #: a grid of 300 τ searched, so far beyond a single χ²(1) test's 10).
    clock_search_min_lr: float = 40.0
    #: ... and beats every τ farther than this from it (s) by as much (a walk that repeats itself
    #: fits a shift by its period too: then it cannot say).
    clock_search_unique_s: float = 2.0
    #: Decisive windows must agree within this (s) over this span of their ends (s: half a
    #: window apart at least, so that they do not share most of their fixes); windows that say
    #: nothing between them do not count, one with a clear minimum at the current offset starts
    #: again.
    clock_search_agree_s: float = 0.5
    clock_search_confirm_s: float = 20.0
    #: An offset smaller than this (s) must be confirmed over a whole window instead
    #: (``clock_search_window_s``: the run's first and last windows share no fix, the offset is
    #: seen in two independent sets of fixes). A walker's own timing against the fixes' (a stop
    #: reached slowing down, a start a step late, the steps' segmentation) shifts a window's best
    #: fit by a second or two (runs of overlapping windows at 1.0-2.3 s, a lone window at 3.2 s,
    #: on the IPIN dev walks at their own clock): with half a window, dev walk T02 rep 04 with 1 Hz
    #: fixes of 0.3 m took three overlapping windows for a clock 1.2 s off and went from 0.73 to
    #: 1.75 times its fixes (2 of 80 walks at 4 noise seeds; none after). The cost: such offsets
    #: are found 25 s later, so on the 3-minute dev walks with 10 Hz fixes stamped 2 s late 4 of
    #: 20 are found instead of 18, stamped 1.5 s early 8 instead of 16.
    clock_search_small_s: float = 2.5
    #: Once an offset was found, learn what is left of it as the fixes' lag (tracker/lag.py).
    clock_found_learns_lag: bool = True
    #: The fixes' lag behind the walker (tracker/lag.py), learned from the data: on/off. Off by
    #: default: on the 20 IPIN dev walks (fixes made without lag) it learns the timing errors of
    #: the waypoint-linear fixes and the step segmentation and makes 10 Hz fixes worse (pooled
    #: fused/fixes 0.755 against 0.71); judged on real walks, it is opt-in until it is not.
    fix_lag_learn: bool = False
    #: ... its value until learned (s) ...
    fix_lag_prior_s: float = 0.0
    #: ... and its physical range (s): a master's latency and smoothing and the body's shadow make
    #: fixes late by up to about a second; earlier than half a second would be a clock error.
    fix_lag_min_s: float = -0.5
    fix_lag_max_s: float = 1.0
    #: Window of fixes per estimate (s): long enough at walking pace to hold a turn or a start/stop,
    #: where a lag shows; short enough for the PDR's drift to be an offset plus a linear drift.
    fix_lag_window_s: float = 20.0
    #: Windows start every this many seconds (half a window: overlapping).
    fix_lag_hop_s: float = 10.0
    #: Grid step of the lag search (s): a tenth of a step period.
    fix_lag_grid_s: float = 0.05
    #: A window counts only when its lag's standard deviation is below this (s): standstills and
    #: straight stretches at constant speed say nothing about the lag.
    fix_lag_max_sigma_s: float = 0.25
    #: Fixes needed in a window (a 1 Hz master gives 20 in a window).
    fix_lag_min_fixes: int = 10
    #: Fixes farther than this many robust σ from a window's first fit are dropped (NLOS).
    fix_lag_outlier_sigmas: float = 3.0
    #: Windows that counted before the lag is used, and the most recent ones kept for the median.
    fix_lag_min_windows: int = 3
    fix_lag_keep_windows: int = 15
    #: The median of the windows leaves the prior only when it is this many standard errors away
    #: (from the windows' MAD): a lag the walk cannot show clearly is not applied.
    fix_lag_significance: float = 3.0
    #: A physical lag (latency, smoothing, the body's shadow while walking) is the same from window
    #: to window: windows that disagree by more than this (robust σ, s) show timing errors of the
    #: path or the fixes that vary along the walk, not a lag, and the prior is kept.
    fix_lag_max_spread_s: float = 0.08
    #: How windows are combined: 'median' (of their lags, with the tests above) or 'pooled' (one
    #: least squares over all kept windows: the sum of their normalised cost curves).
    fix_lag_combine: str = "median"
    #: A new lag is reported as an event when it moved by this much since the last report (s).
    fix_lag_report_s: float = 0.02
    #: Learn where the fixes sit on the walker's body while walking (tracker/fix_offset.py): the
    #: lever arm, the body's shadow and the master's lag, as one body-frame offset (m).
    fix_offset_learn: bool = True
    #: Fix pairs this far apart (s): a turn takes a second or two; the PDR's displacement over a
    #: second is good to centimetres.
    fix_offset_pair_s: float = 1.0
    #: ... each pair's turn from the gyroscope (the fused heading at the earlier fix plus Θ's change
    #: to the later one) instead of the fused heading's change, which the same fixes correct: fixes
    #: that trail the walker at a turn turn the fused heading late too, and the offset hides in it
    #: (False: the fused heading's turn, before the twentieth session). The bench's hand-held
    #: walks: fused/UWB-only 0.702 → 0.632, with fixes 0.6 s late 0.830 → 0.693, belt-worn with
    #: fixes 0.6 s late 0.747 → 0.637; IPIN dev walks 1 Hz 0.612 → 0.605, 10 Hz the same.
    fix_offset_gyro_turn: bool = True
    #: Weigh each pair by its fix interval over the fix errors' decorrelation time (2τ, τ as
    #: tracker/fix_update.py's FixCorrelation learns it; 1 when they are white; the span until τ is
    #: known) instead of over the pair's span (False: one pair's worth per span, before the
    #: twenty-first session). Pairs that share no fix are independent when the errors are white,
    #: and a lag's offset is learned at the first turns: the second simulator's belt walk with
    #: fixes 0.15 s late 0.33 → 0.30 of the fixes, the bench's lagging_fixes 0.407 → 0.393 of
    #: UWB-only; the IPIN dev walks the same (README, "Pair weights").
    fix_offset_weigh_by_noise: bool = True
    #: Half-life of what the pairs taught (s): a wearer's offset changes when the phone is moved.
    fix_offset_half_life_s: float = 300.0
    #: Pairs farther than this many robust σ from the current fit are left out (NLOS).
    fix_offset_outlier_sigmas: float = 3.0
    #: Pairs in the running robust σ of the residuals, and pairs needed before any estimate.
    fix_offset_noise_pairs: int = 60
    fix_offset_min_pairs: int = 10
    #: Prior σ of the PDR's scale and heading error over a pair (1, rad): keeps the least squares
    #: solvable before the walk has turned.
    fix_offset_scale_prior: float = 0.1
    #: Apply the cross-track component too (a blinker worn on a hip). Off: on the 20 IPIN dev walks
    #: (hand-held phones) it learns the PDR's heading errors at turns, not an offset, and costs
    #: 0.06 of the pooled 10 Hz fused/fixes ratio; the along-track component is what lags show in.
    fix_offset_cross: bool = False
    #: Apply the offset standing still too (a body shadow and a lever arm stay; a lag goes).
    fix_offset_standing: bool = False
    #: Prior σ of the offset about the lever arm (m): where a blinker sits on a belt, and how much
    #: the body shadows it, is known to a few decimetres.
    fix_offset_prior_sigma_m: float = 0.3
    #: Physical range of the offset either way (m): a lever arm of decimetres, a body shadow of a
    #: few decimetres, a lag of up to about half a second at walking pace.
    fix_offset_max_m: float = 1.0
    #: ... but never ahead of the body centre by more than this (m). Latency, smoothing, the body's
    #: shadow and a blinker on the belt all put the fix behind; a fix that seems ahead is the PDR's
    #: own timing (a hand-held phone's steps are detected late), which moving the fixes would copy.
    fix_offset_max_ahead_m: float = 0.0
    #: A new offset is reported as an event when it moved by this much since the last report (m).
    fix_offset_report_m: float = 0.02
    #: Range epochs: ranges within this time form one multilateration epoch (s).
    range_epoch_s: float = 0.02
    #: Use raw ranges in the EKF when they arrive ('auto'), or always fixes ('fixes').
    uwb_mode: str = "auto"
    #: Fixes farther than this outside the site's bounds are rejected (m).
    site_margin_m: float = 20.0

    # --- constants of the shell (tracker/person.py) and its pure updates ---------------------------
    #: Accelerometer samples that start the front end: their median interval gives the IMU rate
    #: and their mean the initial gravity (at 50-200 Hz, a third to one second of data).
    start_samples: int = 64
    #: IMU rate assumed when the first samples give none (Hz), and the bounds of the measured one
    #: (phones log at 10-500 Hz; outside that the timestamps are wrong, not the rate).
    imu_rate_default_hz: float = 80.0
    imu_rate_min_hz: float = 10.0
    imu_rate_max_hz: float = 500.0
    #: A gravity sample farther than this from a user-acceleration sample is not interpolated onto
    #: it (s): gravity changes slowly (gravity_tau_s), so a longer gap than max_interp_gap_s is fine.
    gravity_interp_gap_s: float = 1.0
    #: Position variance of a filter before its first position (m²): "anywhere on the site".
    unknown_position_var: float = 1e4
    #: Covariance of a relative PDR start (no UWB at all): the origin and heading 0 are exact by
    #: definition; a small variance per axis (m², m², rad²) keeps P positive definite.
    relative_start_var: float = 0.01
    #: Heading random walk without gyroscope data (rad/√s): the 20 IPIN dev walks turn 0.8 rad
    #: RMS in 2 s (0.8/√2). A density, so that what a gap leaves of the heading does not depend
    #: on how many predictions fall in it: as a rate per second of each prediction (0.5 rad/s·dt)
    #: a 2 s gap left σ 0.5·2/√N, 0.7 with 1 Hz fixes and 0.2 with 10 Hz fixes and steps, and a
    #: heading gone wrong in the gap was kept as known.
    no_imu_heading_noise: float = 0.57
    #: The fused heading is taken for lost (event ``heading_lost``) when an interval without
    #: gyroscope data (an IMU hole: a logging app paused, a batch lost) leaves its standard
    #: deviation above this (rad, ~34°; a 2 s hole at no_imu_heading_noise leaves ~0.8). The
    #: EKF's linearisation in θ does not hold there: a step's displacement error Δs·δ has a second
    #: order Δs·δ²/2 of a third of it, and the first steps after the hole, in 1 m fixes, turned the
    #: heading anywhere with a variance that shrank as if measured (IPIN dev walks, 1 Hz fixes,
    #: 2 s cut out every 40 s: worst walk 1.56× its fixes, the guard acting tens of seconds
    #: later). It is re-acquired as at the walk's start (the walk's shape, the UWB course) or from
    #: the fixes' course (lost_heading_from_fixes), the position meanwhile moving along that
    #: course or else the last heading (step_update.predict's ``directed``).
    #: Above what an initialisation leaves (heading_path_max_sigma, a course's σ).
    heading_lost_sigma: float = 0.6
    #: A step taken with no gyroscope data (a phone without one, or a gap in its stream) while the
    #: heading is unknown moves the fused position along the walking direction that the accepted
    #: fixes show (UwbHistory.course: the least-squares velocity of the last
    #: ``no_gyro_course_max_fixes`` within ``no_gyro_course_window_s``, at least
    #: ``no_gyro_course_min_fixes``, to within ``no_gyro_course_max_sigma`` rad), with the step's
    #: noise across and along that course and the moving random walk (step_update.predict_along),
    #: instead of diffusing it by Δs² and ``no_imu_position_noise``: a random walk that follows
    #: the fixes trails a walker by most of a step. The window: a few seconds hold enough 1 Hz
    #: fixes to show a direction; at 10 Hz, 15 fixes (1.5 s) keep a turn from bending it for
    #: long (20 or more made the simulated loops worse than not steering at all: 1.12-1.21 of the
    #: fixes against 1.10-1.11).
    no_gyro_course_window_s: float = 4.0
    no_gyro_course_min_fixes: int = 3
    no_gyro_course_max_fixes: int = 15
    no_gyro_course_max_sigma: float = 0.5
    #: ... and that course's σ is taken as at least this (rad): a walker's direction within those
    #: seconds wanders by a few tens of degrees (sway, gentle turns), whatever the fixes' fit says.
    no_gyro_course_min_sigma: float = 0.2
    #: A heading lost to an IMU hole (heading_lost_sigma) is re-acquired from the direction the
    #: last fixes show (the same course, turned by Θ since the fixes' mean time), and until then
    #: a step moves along that direction instead of the last heading, when the fixes give it to
    #: within ``lost_heading_fix_sigma`` (rad): 15 fixes at 10 Hz and 0.3 m do (~0.15 rad), 1 Hz
    #: fixes of 1 m do not (~0.4 rad, worse than the last heading turned by the gyro). Before,
    #: the walk's shape and the UWB course took 3-7 s of walking to give it back. IPIN dev walks,
    #: holes of every sensor (bench_realphones --imu-holes), 10 Hz: 2 s every 40 s 0.449 -> 0.420,
    #: 1 s every 20 s 0.479 -> 0.445 of the fixes (with no_imu_heading_noise as a density).
    lost_heading_from_fixes: bool = True
    lost_heading_fix_sigma: float = 0.3
    #: Walking speed = the step lengths of this last window (s) divided by it ...
    speed_window_s: float = 3.0
    #: ... from the steps of this last history (s; longer than the window).
    speed_history_s: float = 5.0
    #: A master fix's quality figure that means "full quality" (the master reports 0-100), and the
    #: largest noise scale a low quality gives: σ × √(full / q), in [1, this].
    uwb_quality_full: float = 100.0
    uwb_quality_factor_max: float = 3.0
    #: Fixes are compared with ranges (mode 'auto': ranges preferred) while ranges have been seen
    #: within this (s); master fixes are then only drawn and kept for the UWB course.
    ranges_recent_s: float = 2.0
    #: Covariance matching clips an innovation at this many of its own standard deviations
    #: (Huber-like), so that outliers do not inflate the learned noise.
    uwb_sigma_clip_sigmas: float = 3.0
    #: The NIS controller counts at most this interval per fix (s): a long gap between fixes says
    #: nothing about the consistency in between.
    q_adapt_max_dt_s: float = 1.0
    #: A re-initialisation (lock-out or guard) sets the position standard deviation to at least
    #: this (m), and the lock-out sets the heading's to at least this (rad, ~17°).
    reinit_sigma_min_m: float = 0.3
    reinit_heading_sigma_min: float = 0.3
    #: A guard run is consistent while its spread is within this many fix σ (or lockout_max_spread_m).
    guard_spread_sigmas: float = 2.0
    #: Blinker height when the site gives none (m): a phone or tag at the hip.
    default_tag_height_m: float = 1.0
    #: Ranges an epoch needs for a multilaterated position (a 2-D position from ranges needs 3).
    range_min_anchors: int = 3
    #: The first position from ranges: (this × max(σ_r, range_init_sigma_min_m))² per axis.
    #: Multilateration from one epoch amplifies the range noise by the geometry (its DOP, ~2).
    range_init_sigmas: float = 2.0
    range_init_sigma_min_m: float = 0.2
    #: Floor of the σ attached to a multilaterated UWB-only point (m): our own least squares is
    #: never better than a few centimetres.
    range_fix_sigma_min_m: float = 0.05
    #: Accepted UWB positions kept for the UWB course and β chords (s).
    uwb_history_s: float = 20.0
    #: Low-rate UWB: the nearest accepted fix within this (s) stands for a chord end.
    uwb_nearest_fix_s: float = 1.0
    #: UWB rate assumed (Hz) until this many accepted fixes give one, and its floor (Hz).
    uwb_rate_default_hz: float = 10.0
    uwb_rate_min_fixes: int = 5
    uwb_rate_min_hz: float = 0.2
    #: At and above this UWB rate (Hz) each end of a UWB course needs two fixes; below, one is all
    #: there is within a chord end.
    uwb_heading_two_fix_rate_hz: float = 3.0
    #: Floor of a UWB course's standard deviation (rad, ~3°): the walk itself wavers around the
    #: chord by that much.
    uwb_heading_sigma_floor: float = 0.05
    #: A new UWB course is measured at most every this fraction of uwb_heading_window_s.
    uwb_heading_spacing: float = 0.5
    #: A UWB course's variance is this × σ²: successive courses are uwb_heading_spacing (half) a
    #: window apart and share the fixes of one end, so each fix enters two measurements; doubling
    #: the variance keeps its information from being counted twice.
    uwb_heading_variance_factor: float = 2.0
    #: Mag-shift samples (magnetic minus GF heading) kept for the circular mean.
    mag_shift_samples_max: int = 20
    #: A change of the learned mag shift larger than this is reported as an event (rad, ~1°).
    mag_shift_event_rad: float = 0.02
    #: Fewest accelerometer samples of a stride for the mounting classification.
    mount_min_samples: int = 8
    #: The walking heading is a line through Θ over the last stride; with fewer samples than this
    #: the raw θ is reported.
    stride_heading_min_samples: int = 4

    def replace(self, **changes: Any) -> TrackerSettings:
        """A copy with ``changes``; unknown names raise TypeError naming them."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise TypeError(f"unknown tracker settings: {', '.join(unknown)}")
        return replace(self, **changes)
