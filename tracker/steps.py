"""Adaptive step detection and step length, Section III.C, Eq. 4–5.

Step detection: the vertical acceleration (bias and gravity removed) is low-pass prefiltered; the
two phases of the gait cycle give a peak and a valley around zero (Fig. 2). A step is a positive
lobe whose peak a_M reaches p_a followed by a negative lobe whose valley a_m reaches v_a, bounded by
the zero crossings around them. The thresholds adapt: p_a = 0.8·a_M, v_a = 0.8·a_m of the recent
steps, with floors below which a lobe is noise; l, the samples per step, is updated as the mean
number of samples of the detected steps. When walking slows down, the peaks shrink faster than 20 %
(the step length goes as the fourth root of the amplitude), so the reference relaxes whenever no
step is found for a while although the person moves; when the activity changes to standing still
the reference restarts from the floors (the paper's post-processing at activity changes).

Step length, Eq. 4 (Weinberg): Δs_n = β·(a_M,n − a_m,n)^¼.
β, Eq. 5: β = avg(β_1, …, β_n), each β_n from the UWB displacement over a run of steps
(:class:`BetaLearner`).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tracker import iir
from tracker.settings import TrackerSettings


def weinberg_length(beta: float, a_max: float, a_min: float) -> float:
    """Eq. 4: Δs = β·(a_M − a_m)^¼.

    beta: m/(m/s²)^¼; a_max, a_min: step peak and valley of the vertical acceleration, m/s².
    Returns the step length in metres.
    """
    return beta * max(a_max - a_min, 0.0) ** 0.25


@dataclass(frozen=True)
class RawStep:
    """A step as the detector finds it (times already corrected for the prefilter's delay)."""

    t_start_ns: int
    t_end_ns: int
    a_max: float
    a_min: float
    samples: int
    #: For a step found late by the post-processing: when it was found (its displacement is
    #: applied then, at a time that does not depend on how the stream was chunked).
    found_ns: int | None = None
    #: An estimated step inside an IMU gap (not measured): counted, moves the PDR-only track, but
    #: not the fused one (UWB knows better where the person went during the gap).
    bridged: bool = False


#: Lobes remembered since the last step, for the post-processing at a change to standing still.
_RECENT_LOBES = 16


class StepDetector:
    """Online adaptive step detector (Section III.C). Feed it in time order, any chunking.

    rate_hz: nominal accelerometer rate (Hz); settings: thresholds and plausible step durations.
    """

    def __init__(self, rate_hz: float, settings: TrackerSettings) -> None:
        self.s = settings
        self.rate_hz = rate_hz
        self.b, self.a = iir.butter2_lowpass(settings.step_lowpass_hz / (rate_hz / 2.0))
        # Prefilter delay at the initial step frequency: step times are shifted back by it.
        gd = iir.group_delay_at(self.b, self.a, settings.step_freq_init_hz, rate_hz)
        self.delay_ns = int(round(gd / rate_hz * 1e9))
        #: l: samples per walking step, initialised from the rate and 1.5 Hz.
        self.l = rate_hz / settings.step_freq_init_hz
        #: l0: the population's step (samples), the cap of "the usual length" (rhythm_length_capped).
        self.l0 = self.l
        self._zi: NDArray[np.float64] | None = None
        self._ref_max: list[float] = []
        self._ref_min: list[float] = []
        self._reset_lobe()
        self._phase = "idle"
        self._cand_start_i = 0
        self._cand_start_t = 0
        self._cand_max = 0.0
        self._last_end_i = 0
        self._last_relax_i = 0
        self._seen_max = 0.0  # largest peak / deepest valley since the last step (for relaxing)
        self._seen_min = 0.0
        self._recent: list[tuple[bool, int, int, int, int, float]] = []  # lobes since the last step
        self._i = 0  # absolute index of the next sample

    def _reset_lobe(self) -> None:
        self._lobe_sign: bool | None = None
        self._lobe_start_i = 0
        self._lobe_start_t = 0
        self._lobe_ext = 0.0

    def reset(self) -> None:
        """Forget the current lobe and candidate (after an IMU gap); l and β stay."""
        self._zi = None
        self._reset_lobe()
        self._phase = "idle"

    def restart_reference(self) -> list[RawStep]:
        """Activity changed to standing still: the weak last steps of the walk are looked at again
        (returned, in time order), and the thresholds go back to their floors."""
        steps = self._revisit()
        self._ref_max.clear()
        self._ref_min.clear()
        return steps

    @property
    def p_a(self) -> float:
        """Peak threshold p_a = 0.8·a_M of the weakest recent step (left and right steps differ,
        e.g. with the phone in a pocket), never below the floor."""
        if not self._ref_max:
            return self.s.min_peak
        return max(self.s.min_peak, self.s.threshold_ratio * min(self._ref_max))

    @property
    def v_a(self) -> float:
        """Valley threshold v_a = 0.8·a_m of the shallowest recent step, never above the floor."""
        if not self._ref_min:
            return self.s.min_valley
        return min(self.s.min_valley, self.s.threshold_ratio * max(self._ref_min))

    def open_since_ns(self) -> int | None:
        """Start time of a step that may still be in progress (None: no step can cover earlier
        data than what is processed). Used to hold UWB fixes until their step is known."""
        if self._phase == "peak":
            return self._cand_start_t - self.delay_ns
        if self._lobe_sign:
            return self._lobe_start_t - self.delay_ns
        return None

    def prefilter(self, a_v: NDArray[np.float64]) -> NDArray[np.float64]:
        """Low-pass prefilter (2nd-order Butterworth), state carried across chunks."""
        if len(a_v) == 0:
            return a_v.copy()
        if self._zi is None:
            self._zi = iir.biquad_zi(self.b, self.a) * a_v[0]
        out, self._zi = iir.biquad(self.b, self.a, a_v, self._zi)
        return out

    def process(
        self, t_ns: NDArray[np.int64], a_v: NDArray[np.float64], moving: NDArray[np.bool_]
    ) -> list[RawStep]:
        """Detect the steps completed in this chunk.

        t_ns: (N,) sample times; a_v: (N,) vertical acceleration, m/s², bias and gravity removed;
        moving: (N,) activity (Eq. 1) at each sample. Returns the steps, in time order.
        """
        n = len(t_ns)
        if n == 0:
            return []
        sig = self.prefilter(a_v)
        pos = sig > 0.0
        base = self._i
        self._i += n
        if self._lobe_sign is None:
            self._lobe_sign = bool(pos[0])
            self._lobe_start_i = base
            self._lobe_start_t = int(t_ns[0])
            self._lobe_ext = float(sig[0])
        # A new lobe starts wherever the sign differs from the previous sample's.
        prev = np.concatenate([[self._lobe_sign], pos[:-1]])
        change = np.flatnonzero(pos != prev)
        first_is_new = len(change) > 0 and change[0] == 0
        starts = change if first_is_new else np.concatenate([[0], change])  # the lobes' starts here
        seg_max = np.maximum.reduceat(sig, starts)
        seg_min = np.minimum.reduceat(sig, starts)
        steps: list[RawStep] = []
        # Per lobe in Python floats and ints (one conversion per array, not one per lobe).
        lobes = zip(
            starts.tolist(),
            pos[starts].tolist(),
            seg_max.tolist(),
            seg_min.tolist(),
            t_ns[starts].tolist(),
            moving[starts].tolist(),
            strict=True,
        )
        for j, (lo, sign, smax, smin, t_lo, mov) in enumerate(lobes):
            ext = smax if sign else smin
            if j > 0 or first_is_new:
                step = self._close_lobe(base + lo, t_lo, mov)
                if step is not None:
                    steps.append(step)
                self._lobe_sign = sign
                self._lobe_start_i = base + lo
                self._lobe_start_t = t_lo
                self._lobe_ext = ext
            else:
                self._lobe_ext = max(self._lobe_ext, ext) if sign else min(self._lobe_ext, ext)
        return steps

    def _close_lobe(self, end_i: int, end_t: int, moving: bool) -> RawStep | None:
        """The lobe that started at _lobe_start_i ended at end_i (exclusive): advance the step state."""
        s = self.s
        max_len = s.max_step_s * self.rate_hz
        min_len = s.min_step_s * self.rate_hz
        # Relax the reference when the person moves but no step has been found for a while.
        if (
            moving
            and (end_i - self._last_end_i) > s.threshold_relax_steps * self.l
            and (end_i - self._last_relax_i) > s.threshold_relax_steps * self.l
            and self._ref_max
        ):
            # The walk changed: shrink the reference, at once down to the lobes seen since the
            # last step if they are smaller.
            f = s.threshold_relax_factor
            self._ref_max = [min(v * f, max(self._seen_max, s.min_peak)) for v in self._ref_max]
            self._ref_min = [max(v * f, min(self._seen_min, s.min_valley)) for v in self._ref_min]
            self._last_relax_i = end_i
            self._seen_max, self._seen_min = 0.0, 0.0
        ext = self._lobe_ext
        if self._lobe_sign:
            self._seen_max = max(self._seen_max, ext)
        else:
            self._seen_min = min(self._seen_min, ext)
        self._recent.append((self._lobe_sign, self._lobe_start_i, self._lobe_start_t, end_i, end_t, ext))
        if len(self._recent) > _RECENT_LOBES:
            del self._recent[0]
        if self._lobe_sign:  # a positive lobe ended
            if self._phase == "peak":
                if end_i - self._cand_start_i > max_len:
                    self._phase = "idle"
                else:
                    self._cand_max = max(self._cand_max, ext)
                    return None
            # In the walking rhythm (the lobe starts where the last step ended) a weaker peak is
            # enough; the rhythm itself is the evidence.
            rhythm = self._ref_max and (self._lobe_start_i - self._last_end_i) <= s.rhythm_slack * self.l
            p_thr = max(s.min_peak, s.rhythm_threshold_ratio * min(self._ref_max)) if rhythm else self.p_a
            if ext >= p_thr:
                self._phase = "peak"
                self._cand_start_i = self._lobe_start_i
                self._cand_start_t = self._lobe_start_t
                self._cand_max = ext
            return None
        # A negative lobe ended.
        if self._phase != "peak":
            return None
        length = end_i - self._cand_start_i
        if length > max_len:
            self._phase = "idle"
            return None
        v_thr = self.v_a
        l_ref = min(self.l, self.l0) if s.rhythm_length_capped else self.l
        if self._ref_min and length >= s.rhythm_min_length * l_ref:
            # A step of the usual length: a weaker valley ends it (else two steps merge into one).
            v_thr = min(s.min_valley, s.rhythm_threshold_ratio * max(self._ref_min))
        if ext > v_thr:
            return None  # a shallow dip inside the peak phase: keep waiting for the valley
        if length < min_len and s.short_valley_waits:
            return None  # a dip before the step could have ended: its valley is still to come
        self._phase = "idle"
        if length < min_len or not moving:
            return None
        step = RawStep(
            t_start_ns=self._cand_start_t - self.delay_ns,
            t_end_ns=end_t - self.delay_ns,
            a_max=self._cand_max,
            a_min=ext,
            samples=int(length),
        )
        self._ref_max = (self._ref_max + [self._cand_max])[-s.threshold_memory :]
        self._ref_min = (self._ref_min + [ext])[-s.threshold_memory :]
        w = s.l_update_weight
        self.l = float(np.clip((1 - w) * self.l + w * length, min_len, max_len))
        self._last_end_i = end_i
        self._seen_max, self._seen_min = 0.0, 0.0
        self._recent.clear()
        return step

    def _revisit(self) -> list[RawStep]:
        """Post-processing at a change to standing still (Section III.C): the last steps of a walk
        are weaker than the reference (the walker slows down) and were refused; look at the lobes
        since the last step again with thresholds relaxed by ``post_threshold_ratio``."""
        s = self.s
        if not self._ref_max or not self._recent:
            return []
        p_a = max(s.min_peak, s.post_threshold_ratio * min(self._ref_max))
        v_a = min(s.min_valley, s.post_threshold_ratio * max(self._ref_min))
        min_len = s.min_step_s * self.rate_hz
        max_len = s.max_step_s * self.rate_hz
        out: list[RawStep] = []
        lobes = self._recent
        self._recent = []
        i = 0
        while i < len(lobes) - 1:
            sign, i0, t0, _, _, ext = lobes[i]
            if not sign or ext < p_a:
                i += 1
                continue
            # The valley: the next negative lobe deep enough, small lobes in between merged.
            peak = ext
            j = i + 1
            while j < len(lobes):
                sg, _, _, e_i, e_t, ex = lobes[j]
                if not sg and ex <= v_a:
                    length = e_i - i0
                    if length < min_len and s.short_valley_waits:
                        j += 1  # too soon for the step's valley (as in _close_lobe)
                        continue
                    if min_len <= length <= max_len:
                        out.append(RawStep(t0 - self.delay_ns, e_t - self.delay_ns, peak, ex, int(length)))
                    break
                if sg:
                    peak = max(peak, ex)
                j += 1
            i = j + 1
        return out


class BetaLearner:
    """Eq. 5: β = avg(β_1, …, β_n), learned online from UWB, robust to bad UWB stretches.

    Each β_n compares the UWB chord over a run of steps (at least ``beta_window_steps`` steps and
    ``beta_min_chord_m`` metres) with the PDR chord of the same steps at unit β:
    β_n = |p_UWB(t_b) − p_UWB(t_a)| / |Σ_j (a_M,j − a_m,j)^¼ · u(θ_j)|, with θ_j the gyro heading of
    step j (only heading differences matter). Comparing chords, not path lengths, keeps turns
    honest. A β_n outside the plausible range or far from the running median (MAD) is rejected;
    the average is weighted by the chord's UWB quality (inverse variance of β_n), and the prior
    ``beta_prior`` counts as one more sample of relative σ ``beta_prior_rel_sigma`` (where the
    paper's plain average lets the first noisy window replace the prior).
    """

    def __init__(self, settings: TrackerSettings) -> None:
        self.s = settings
        # (β_n, weight) of the last beta_samples_max windows accepted; ``accepted`` counts them all
        self.samples: deque[tuple[float, float]] = deque(maxlen=settings.beta_samples_max)
        self.accepted = 0
        self.beta: float | None = None
        self.rejected = 0

    def offer(self, beta_n: float, sigma_rel: float) -> bool:
        """Offer a β_n with relative standard deviation ``sigma_rel``; returns True if kept."""
        s = self.s
        if not (np.isfinite(beta_n) and s.beta_min <= beta_n <= s.beta_max):
            self.rejected += 1
            return False
        if len(self.samples) >= 3:
            vals = np.array([b for b, _ in self.samples])
            med = float(np.median(vals))
            mad = 1.4826 * float(np.median(np.abs(vals - med)))
            tol = s.beta_outlier_sigmas * max(mad, s.beta_outlier_floor * med, sigma_rel * med)
            if abs(beta_n - med) > tol:
                self.rejected += 1
                return False
        w = 1.0 / max(sigma_rel, 1e-3) ** 2
        self.samples.append((beta_n, w))
        self.accepted += 1
        vals = np.array(self.samples)
        num, den = float(np.sum(vals[:, 0] * vals[:, 1])), float(np.sum(vals[:, 1]))
        if s.beta_prior_rel_sigma > 0:  # the prior as one more sample of its own weight
            w0 = 1.0 / s.beta_prior_rel_sigma**2
            num, den = num + w0 * s.beta_prior, den + w0
        self.beta = num / den
        return True
