"""PersonTracker: the online pipeline of one person (Sections III–IV), PDR + UWB in an EKF.

Feed phone chunks and UWB fixes or ranges in any chunking; drain poses, steps and events.

    tr = PersonTracker(TrackerSettings(), site)
    tr.feed_imu(ImuChunk("totalacceleration", t, xyz)); tr.feed_uwb_fixes(fixes)
    out = tr.drain()           # poses 'fused' and 'pdr' per step, 'uwb' per fix; steps; events
    tr.finish(); out = tr.drain()

How the time lines meet:
- phone sensors are merged on the accelerometer's time line (gyroscope and magnetometer
  interpolated), released once every active sensor stream has passed them;
- UWB times are mapped into the phone clock with the estimated clock offset (UWB master minus
  phone; a prior from the caller, refined online from the innovations along the walking direction);
- the filter consumes steps and UWB data in time order, ``reorder_window_s`` behind the phone data,
  and holds a UWB fix until the step that contains it is known, so that the fix is compared with
  the position at its own time: the step's displacement is applied in pieces (Eq. 8 is linear in Δs);
- if the phone stops, UWB is processed on its own after ``imu_absent_s``.

Heading: Θ, the gyro integral over every sample, drives the heading between corrections. The heading
is unknown until the UWB course over a straight stretch gives it (Section IV: initial pose from UWB);
until then the fused track follows UWB (steps diffuse the position instead of moving it along a
guessed heading). The magnetometer (Eq. 9–10) is used once its calibration is stable and the shift
between magnetic and GF heading has been learned from UWB courses.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from tracker import ekf
from tracker.mounting import HANDHELD_MODES, axis_difference, classify_mount, stride_axis
from tracker.pdr import PdrFrontEnd
from tracker.settings import TrackerSettings
from tracker.steps import BetaLearner, RawStep, weinberg_length
from tracker.types import (
    MOTION,
    STILL,
    UNKNOWN,
    ImuChunk,
    Innovation,
    Pose,
    Site,
    StepEvent,
    TrackerEvent,
    TrackerOutput,
    TrackerSnapshot,
    UwbFixes,
    UwbRanges,
)
from tracker.uwb import fix_model, is_body_shadowed, multilaterate, range_model

#: Samples that start the front end: their rate and mean (initial gravity).
_START_SAMPLES = 64


class _Stream:
    """Buffered samples of one phone sensor (time order enforced, non-finite dropped)."""

    def __init__(self, zero_is_invalid: bool = False) -> None:
        self.t = np.zeros(0, dtype=np.int64)
        self.v = np.zeros((0, 3))
        self.last_t: int | None = None
        self.zero_is_invalid = zero_is_invalid

    def add(self, t: NDArray[np.int64], v: NDArray[np.float64]) -> tuple[int, int]:
        """Append; returns (dropped non-finite or all-zero, dropped backwards)."""
        # A specific force of exactly (0, 0, 0) is a logging artefact (an Oxford trace starts with
        # one), not data: a phone at rest or walking always feels gravity.
        ok = np.isfinite(v).all(axis=1)
        if self.zero_is_invalid:
            ok &= (v != 0.0).any(axis=1)
        bad = len(ok) - int(np.count_nonzero(ok))
        if bad:
            t, v = t[ok], v[ok]
        if len(t) == 0:
            return bad, 0
        back = 0
        floor = self.last_t if self.last_t is not None else np.iinfo(np.int64).min
        if not (t[0] > floor and (len(t) == 1 or bool(np.all(t[1:] > t[:-1])))):
            # Keep only samples strictly after the last one (a stream going backwards is refused).
            run_max = np.maximum.accumulate(np.concatenate([[floor], t]))[:-1]
            fwd = t > run_max
            back = int((~fwd).sum())
            t, v = t[fwd], v[fwd]
        if len(t):
            self.t = np.concatenate([self.t, t])
            self.v = np.vstack([self.v, v])
            self.last_t = int(t[-1])
        return bad, back

    def take(self, upto: int) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Remove and return the samples with t <= upto."""
        i = int(np.searchsorted(self.t, upto, side="right"))
        t, v = self.t[:i], self.v[:i]
        self.t, self.v = self.t[i:], self.v[i:]
        return t, v

    def trim_before(self, t_ns: int) -> None:
        """Drop samples older than t_ns, but keep one before it (for interpolation)."""
        i = int(np.searchsorted(self.t, t_ns)) - 1
        if i > 0:
            self.t, self.v = self.t[i:], self.v[i:]


def _interp_rows(
    t: NDArray[np.int64], ts: NDArray[np.int64], vs: NDArray[np.float64], max_gap_ns: int
) -> NDArray[np.float64]:
    """Interpolate (M, 3) samples at times ts onto t; NaN where no sample lies within max_gap_ns."""
    out = np.full((len(t), 3), np.nan)
    if len(ts) == 0 or len(t) == 0:
        return out
    base = ts[0]
    tf = (t - base).astype(np.float64)
    tsf = (ts - base).astype(np.float64)
    for c in range(3):
        out[:, c] = np.interp(tf, tsf, vs[:, c])
    j = np.searchsorted(ts, t)
    left = ts[np.clip(j - 1, 0, len(ts) - 1)]
    right = ts[np.clip(j, 0, len(ts) - 1)]
    near = np.minimum(np.abs(t - left), np.abs(right - t))
    out[near > max_gap_ns] = np.nan
    return out


@dataclass
class _PendingStep:
    raw: RawStep
    length: float | None = None
    done: float = 0.0  # fraction of the displacement already applied by the fused filter
    pdr_done: float = 0.0  # ... and by the PDR-only filter

    @property
    def apply_t(self) -> int:
        """When the filter applies the step: its end, or when a late step was found."""
        return self.raw.t_end_ns if self.raw.found_ns is None else max(self.raw.found_ns, self.raw.t_end_ns)


@dataclass
class _Filter:
    """One EKF: state, covariance and the time it refers to."""

    x: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    P: NDArray[np.float64] = field(default_factory=lambda: np.diag([1e4, 1e4, np.pi**2]))
    t: int | None = None
    ready: bool = False  # position set
    heading_known: bool = False


class PersonTracker:
    """The online tracker of one person. See the module docstring.

    settings: TrackerSettings; site: anchors (needed for raw ranges) and bounds (fixes far outside
    are refused); clock_offset_ns: prior of UWB master clock minus phone clock.
    """

    def __init__(
        self, settings: TrackerSettings | None = None, site: Site | None = None, clock_offset_ns: int = 0
    ) -> None:
        self.s = settings or TrackerSettings()
        self.site = site
        self._anchors = site.anchor_xyz() if site is not None else {}
        self._bounds = site.bounds(self.s.site_margin_m) if site is not None else None
        self.clock_offset_ns = float(clock_offset_ns)
        self._streams = {
            "totalacceleration": _Stream(zero_is_invalid=True),
            "accelerometer": _Stream(),
            "gravity": _Stream(zero_is_invalid=True),
            "gyroscope": _Stream(),
            "magnetometer": _Stream(),
        }
        self._counts: dict[str, int] = {
            "imu_samples": 0,
            "imu_dropped_nonfinite": 0,
            "imu_dropped_backwards": 0,
            "imu_gaps": 0,
            "mag_samples": 0,
            "mag_rejected": 0,
            "steps": 0,
            "uwb_fixes": 0,
            "uwb_dropped_nonfinite": 0,
            "uwb_outside_site": 0,
            "uwb_gated": 0,
            "uwb_late": 0,
            "ranges": 0,
            "ranges_gated": 0,
            "ranges_unknown_anchor": 0,
            "reinit": 0,
            "guard": 0,
            "mag_updates": 0,
            "mag_gated": 0,
        }
        self._front: PdrFrontEnd | None = None
        self._released_t: int | None = None  # phone time up to which IMU samples are processed
        self._imu_last_t: int | None = None
        self._uwb_last_t: int | None = None  # phone-clock time of the newest UWB datum
        self._steps: deque[_PendingStep] = deque()
        self._fixes: deque[tuple[int, float, float, float]] = deque()  # UWB clock
        self._ranges: deque[tuple[int, str, float]] = deque()  # UWB clock
        self._out = TrackerOutput()
        self.fused = _Filter()
        self.pdr = _Filter()
        self._pdr_anchored = False
        self.beta_learner = BetaLearner(self.s)
        self.beta = self.s.beta_prior
        self._uwb_sigma = self.s.uwb_sigma_init
        # Fix noise from what the PDR cannot explain: fix-to-fix displacement minus the PDR's.
        self._disp_since_fix = np.zeros(2)
        self._prev_fix: tuple[int, float, float] | None = None
        self._fix_diff2: deque[float] = deque(maxlen=self.s.uwb_sigma_window)
        # PDR process-noise scale, adapted so that the fixes' NIS stays χ²(2) (see _adapt_q).
        self._q_scale = 1.0
        self._q_last_t: int | None = None
        # Carrying mode and the phone's rotation relative to the walking direction (_mount_stride).
        self._stride_parity = 0
        self.mount_mode: str | None = None
        self._mount_candidate: tuple[str, int] = ("", 0)
        self._delta_ref: float | None = None  # filter heading − walking axis (mod π)
        self._delta_off: list[float] = []  # deviations of the last strides from it
        # Fixes in a row whose innovation is outside their own noise (see _guard).
        self._guard_run: list[tuple[int, NDArray[np.float64]]] = []
        self._guard_reweighted = False
        self._range_sigma = self.s.range_sigma_init
        self._shadow_bias = 0.0
        self._uwb_hist: deque[tuple[int, float, float, float]] = deque()  # phone t, x, y, sigma (accepted)
        self._beta_steps: list[tuple[RawStep, float]] = []  # (step, Θ at mid-step)
        self._beta_windows: deque[tuple[int, int, float, float, float]] = deque()
        self._last_heading_t: int | None = None
        self._mag_shift_samples: list[float] = []
        self.mag_shift: float | None = None
        self._gated_run: list[tuple[int, NDArray[np.float64], NDArray[np.float64]]] = []
        self._recent_steps: deque[tuple[int, float]] = deque()
        self._last_step_len = float("nan")
        self._last_uwb_xy: tuple[float, float] | None = None
        self._ranges_seen_t: int | None = None
        self._finished = False
        self._dirty = False
        self._uwb_first_t: int | None = None
        self._imu_first_t: int | None = None
        self._step_durs: list[int] = []  # durations of the last two steps (a stride)
        self._stride_ns = 0
        self._relative = False  # tracks started at the origin because no UWB had been seen
        self._beta_window_sigma: dict[tuple[int, int], float] = {}

    def set_site(self, site: Site | None) -> None:
        """Use ``site`` from the next datum on (anchors for raw ranges, bounds for fixes).

        Everything learned stays: β, the magnetometer calibration, the filter state and its history.
        """
        self.site = site
        self._anchors = site.anchor_xyz() if site is not None else {}
        self._bounds = site.bounds(self.s.site_margin_m) if site is not None else None

    # ------------------------------------------------------------------------------------------
    # feeding
    # ------------------------------------------------------------------------------------------
    def feed_imu(self, chunk: ImuChunk) -> None:
        """Phone samples of one sensor (any chunk size; each sensor's stream in time order)."""
        bad, back = self._streams[chunk.sensor].add(chunk.t_ns, chunk.xyz)
        self._counts["imu_dropped_nonfinite"] += bad
        self._counts["imu_dropped_backwards"] += back
        self._dirty = True

    def feed_uwb_fixes(self, fixes: UwbFixes) -> None:
        """UWB master positions (GF, master clock). Non-finite and far-off-site fixes are refused."""
        ok = np.isfinite(fixes.x) & np.isfinite(fixes.y)
        self._counts["uwb_dropped_nonfinite"] += int((~ok).sum())
        q = np.where(np.isfinite(fixes.quality), fixes.quality, np.nan)
        for t, x, y, qq in zip(fixes.t_ns[ok], fixes.x[ok], fixes.y[ok], q[ok], strict=True):
            if self._bounds is not None:
                x0, y0, x1, y1 = self._bounds
                if not (x0 <= x <= x1 and y0 <= y <= y1):
                    self._counts["uwb_outside_site"] += 1
                    continue
            if self._fixes and t < self._fixes[-1][0]:
                self._counts["uwb_late"] += 1
                continue
            self._fixes.append((int(t), float(x), float(y), float(qq)))
            self._note_uwb_time(int(t))
        self._dirty = True

    def feed_uwb_ranges(self, ranges: UwbRanges) -> None:
        """Raw anchor ranges (master clock). Ranges to anchors the site does not know are counted."""
        for t, a, r in zip(ranges.t_ns, ranges.anchor, ranges.range_m, strict=True):
            if not np.isfinite(r) or r < 0:
                self._counts["uwb_dropped_nonfinite"] += 1
                continue
            if a not in self._anchors:
                self._counts["ranges_unknown_anchor"] += 1
                continue
            if self._ranges and t < self._ranges[-1][0]:
                self._counts["uwb_late"] += 1
                continue
            self._ranges.append((int(t), str(a), float(r)))
            self._note_uwb_time(int(t))
        self._dirty = True

    def finish(self) -> None:
        """End of data: process everything still held in the reorder buffers."""
        self._finished = True
        self._dirty = True
        self._advance()

    def drain(self) -> TrackerOutput:
        """Process what has been fed, and return everything emitted since the last drain.

        Feeding only buffers; the work happens here (and in finish and snapshot), so a message of
        several sensors is processed in one pass. The result does not depend on when it happens.
        """
        self._advance()
        out, self._out = self._out, TrackerOutput()
        return out

    # ------------------------------------------------------------------------------------------
    # state for maps and reports
    # ------------------------------------------------------------------------------------------
    def snapshot(self) -> TrackerSnapshot:
        """The latest state (processes what has been fed first)."""
        self._advance()
        f = self.fused
        speed = self.snapshot_speed()
        data_t = max([t for t in (self._imu_last_t, self._uwb_last_t) if t is not None], default=None)
        act = self._front.activity_label if self._front is not None else UNKNOWN
        return TrackerSnapshot(
            t_ns=f.t if f.ready else None,
            x=float(f.x[0]),
            y=float(f.x[1]),
            heading=float(f.x[2]) if f.heading_known else float("nan"),
            cov=f.P.copy(),
            activity=act,
            speed=speed if act == MOTION else 0.0,
            beta=self.beta,
            step_length=self._last_step_len,
            steps=self._counts["steps"],
            heading_known=f.heading_known,
            data_t_ns=data_t,
            counters=self._all_counters(),
            pdr_xy=(float(self.pdr.x[0]), float(self.pdr.x[1])) if self.pdr.ready else None,
            last_uwb_xy=self._last_uwb_xy,
        )

    def magcal_state(self) -> dict | None:
        """The magnetometer calibration (Fig. 3) or None before any magnetometer data."""
        if self._front is None or self._front.counters["mag_samples"] == 0:
            return None
        st = self._front.magcal.state()
        st["shift"] = self.mag_shift
        return st

    @property
    def counters(self) -> dict[str, int]:
        """What was fed, used, dropped and decided: samples, gaps, steps, UWB fixes and gating,
        magnetometer readings refused, β samples (a copy)."""
        return self._all_counters()

    def _all_counters(self) -> dict[str, int]:
        c = dict(self._counts)
        if self._front is not None:
            for k, v in self._front.counters.items():
                c[k] = c.get(k, 0) + v
        c["beta_rejected"] = self.beta_learner.rejected
        c["beta_samples"] = len(self.beta_learner.samples)
        return c

    # ------------------------------------------------------------------------------------------
    # the engine
    # ------------------------------------------------------------------------------------------
    def _note_uwb_time(self, t_uwb: int) -> None:
        t = int(t_uwb - self.clock_offset_ns)
        if self._uwb_first_t is None:
            self._uwb_first_t = t
        self._uwb_last_t = t if self._uwb_last_t is None else max(self._uwb_last_t, t)

    def _acc_source(self) -> str | None:
        if self._streams["totalacceleration"].last_t is not None:
            return "totalacceleration"
        if self._streams["accelerometer"].last_t is not None and self._streams["gravity"].last_t is not None:
            return "accelerometer"
        return None

    def _advance(self) -> None:
        if not self._dirty:
            return
        self._dirty = False
        self._release_imu()
        self._run_filter()

    def _release_imu(self) -> None:
        src = self._acc_source()
        if src is None:
            return
        streams = self._streams
        needed = [src] + (["gravity"] if src == "accelerometer" else [])
        latest = max(s.last_t for s in streams.values() if s.last_t is not None)
        absent_ns = int(self.s.sensor_absent_s * 1e9)
        if self._imu_first_t is None:
            self._imu_first_t = min(s.t[0] for s in streams.values() if len(s.t))
        if self._finished:
            upto = np.iinfo(np.int64).max
        else:
            upto = min(streams[n].last_t for n in needed)
            for name in ("gyroscope", "magnetometer"):
                last = streams[name].last_t
                if last is None:
                    # Not seen yet: it may still come (sensors arrive in separate messages);
                    # wait for it up to sensor_absent_s of data from the first sample.
                    if latest < self._imu_first_t + absent_ns:
                        return
                elif last >= latest - absent_ns:
                    upto = min(upto, last)
        if (
            self._front is None
            and not self._finished
            and int(np.searchsorted(streams[src].t, upto, side="right")) < _START_SAMPLES
        ):
            return  # the first samples give the rate and the initial gravity
        t, acc = streams[src].take(upto)
        if src == "accelerometer" and len(t):
            g = streams["gravity"]
            grav = _interp_rows(t, g.t, g.v, int(1e9))
            acc = acc + np.nan_to_num(grav, nan=0.0)
            ok = np.isfinite(grav).all(axis=1)
            t, acc = t[ok], acc[ok]
        if len(t) == 0:
            return
        if self._front is None:
            dt = np.diff(t[:_START_SAMPLES])
            dt = dt[dt > 0]
            rate = 1e9 / float(np.median(dt)) if len(dt) else 80.0
            self._front = PdrFrontEnd(self.s, float(np.clip(rate, 10.0, 500.0)))
            self._front.gravity.reset_to(acc[:_START_SAMPLES].mean(axis=0))
        max_gap = int(self.s.max_interp_gap_s * 1e9)
        gs = streams["gyroscope"]
        gyro = _interp_rows(t, gs.t, gs.v, max_gap)
        fe = self._front.process(t, acc, gyro)
        self._imu_last_t = int(t[-1])
        self._released_t = int(t[-1])
        for name in ("gyroscope", "gravity"):
            streams[name].trim_before(int(t[-1]) - max_gap)
        ms = streams["magnetometer"]
        tm, vm = ms.take(int(t[-1]))
        self._out.events.extend(self._front.process_mag(tm, vm))
        self._out.events.extend(fe.events)
        for st in fe.steps:
            self._steps.append(_PendingStep(st))

    # -- the filter's horizon ------------------------------------------------------------------
    def _horizon(self) -> int:
        """Phone time up to which the filter may process steps and UWB data."""
        if self._finished:
            return np.iinfo(np.int64).max
        reorder = int(self.s.reorder_window_s * 1e9)
        absent = int(self.s.imu_absent_s * 1e9)
        never = np.iinfo(np.int64).min
        uwb_t = self._uwb_last_t
        seen = [st.last_t for st in self._streams.values() if st.last_t is not None]
        imu_seen = max(seen) if seen else None
        if uwb_t is not None and (
            (imu_seen is None and self._uwb_first_t is not None and uwb_t - self._uwb_first_t > absent)
            or (imu_seen is not None and uwb_t - imu_seen > absent)
        ):
            # No phone (yet, or any more): UWB alone.
            return uwb_t - reorder
        imu_t = self._released_t
        if imu_t is None:
            return never
        h = imu_t - reorder
        if self._front is not None:
            open_since = self._front.steps.open_since_ns()
            if open_since is not None:
                hold = int(self.s.max_uwb_hold_s * 1e9)
                h = min(h, max(open_since - 1, imu_t - hold))
        return h

    def _run_filter(self) -> None:
        horizon = self._horizon()
        while True:
            cands = []
            if self._steps and self._steps[0].apply_t <= horizon:
                cands.append((self._steps[0].apply_t, 1, "step"))
            if self._fixes:
                tf = int(self._fixes[0][0] - self.clock_offset_ns)
                if tf <= horizon:
                    cands.append((tf, 0, "fix"))
            if self._ranges:
                tr = int(self._ranges[0][0] - self.clock_offset_ns)
                if tr <= horizon:
                    cands.append((tr, 0, "range"))
            if not cands:
                break
            t, _, kind = min(cands)
            if kind == "step":
                self._on_step(self._steps.popleft())
            elif kind == "fix":
                tu, x, y, q = self._fixes.popleft()
                self._on_fix(t, x, y, q)
            else:
                self._on_range_epoch(horizon)
            self._evaluate_beta_windows(t)

    # -- prediction ------------------------------------------------------------------------------
    def _theta(self, t: int) -> float:
        return float(self._front.theta.at(t)) if self._front is not None else 0.0

    def _imu_covers(self, t0: int, t1: int) -> bool:
        if self._front is None:
            return False
        th = self._front.theta
        return len(th.t) > 0 and th.t[0] <= t0 and t1 <= th.t[-1] + int(self.s.max_interp_gap_s * 1e9)

    def _length(self, ps: _PendingStep) -> float:
        if ps.length is None:
            ps.length = weinberg_length(self.beta, ps.raw.a_max, ps.raw.a_min)
        return ps.length

    def _advance_filter(self, f: _Filter, t: int, displacement: bool = True) -> None:
        """Predict filter ``f`` to time t: heading by Θ, position by the pending step's share."""
        if f.t is None:
            f.t = t
            return
        if t <= f.t:
            return
        dt = (t - f.t) / 1e9
        covered = self._imu_covers(f.t, t)
        dtheta = self._theta(t) - self._theta(f.t) if covered else 0.0
        ds = 0.0
        sigma_ds = 0.0
        # The pending step whose share moves this filter: estimated (bridged) steps move only the
        # PDR-only track.
        ps = None
        if displacement:
            for cand in self._steps:
                if not (cand.raw.bridged and f is self.fused):
                    ps = cand
                    break
        if ps is not None:
            r = ps.raw
            if r.found_ns is not None:
                frac = 1.0 if t >= ps.apply_t else 0.0
            elif r.t_start_ns < t:
                frac = min(1.0, (t - r.t_start_ns) / max(r.t_end_ns - r.t_start_ns, 1))
            else:
                frac = None
            if frac is not None:
                share = max(frac - (ps.done if f is self.fused else ps.pdr_done), 0.0)
                L = self._length(ps)
                ds = L * share
                sigma_ds = self.s.step_length_sigma_ratio * ds * math.sqrt(self._q_scale)
                if f is self.fused:
                    ps.done = frac
                else:
                    ps.pdr_done = frac
        sig_th = self.s.gyro_heading_noise * math.sqrt(dt * self._q_scale) if covered else 0.5 * dt
        if f.heading_known:
            if f is self.fused and ds:
                thm = float(f.x[2]) + 0.5 * dtheta
                self._disp_since_fix += (ds * math.cos(thm), ds * math.sin(thm))
            f.x, f.P = ekf.predict(f.x, f.P, ds, dtheta, sigma_ds, sig_th)
        else:
            # Heading unknown: a step says how far, not where; the position diffuses by it.
            f.x = f.x.copy()
            f.x[2] = ekf.wrap(float(f.x[2] + dtheta))
            f.P = ekf.diffuse(f.P, ds**2, sig_th**2)
        moving = self._front is not None and self._front.moving_at(t)
        last_step = self._front.last_step_end_before(t) if self._front is not None else None
        stepless = last_step is None or t - last_step > self.s.stepless_motion_s * 1e9
        if not covered:
            q = self.s.no_imu_position_noise**2 * dt
        elif moving and (stepless or not f.heading_known):
            # Moving, but no step says where (heading unknown) or no step is detected: the person
            # may walk at any walking speed.
            q = self.s.no_imu_position_noise**2 * dt
        elif moving:
            mpn = (
                self.s.motion_position_noise_handheld
                if self.mount_mode in HANDHELD_MODES
                else self.s.motion_position_noise
            )
            q = mpn**2 * dt * self._q_scale
        else:
            q = self.s.still_position_noise**2 * dt
        f.P = ekf.diffuse(f.P, q, 0.0)
        f.t = t

    # -- steps -------------------------------------------------------------------------------------
    def _on_step(self, ps: _PendingStep) -> None:
        r = ps.raw
        # Put it back at the head so that _advance_filter applies its remaining share.
        self._steps.appendleft(ps)
        L = self._length(ps)
        self._ensure_started(r.t_start_ns)
        # A step found late (the post-processing at the end of a walk) moves the filter when found.
        for f in (self.fused, self.pdr):
            self._advance_filter(f, ps.apply_t if f.t is None else max(ps.apply_t, f.t + 1))
        self._steps.popleft()
        th0, th1 = self._theta(r.t_start_ns), self._theta(r.t_end_ns)
        dur = max((r.t_end_ns - r.t_start_ns) / 1e9, 1e-3)
        step = StepEvent(r.t_start_ns, r.t_end_ns, r.a_max, r.a_min, (th1 - th0) / dur, L, r.samples)
        self._counts["steps"] += 1
        self._last_step_len = L
        self._recent_steps.append((r.t_end_ns, L))
        if r.found_ns is None:
            self._step_durs = (self._step_durs + [r.t_end_ns - r.t_start_ns])[-2:]
            self._stride_ns = int(sum(self._step_durs)) if len(self._step_durs) == 2 else 0
            self._stride_parity ^= 1
            if self._stride_ns and self._stride_parity == 0:
                self._mount_stride(r.t_end_ns)
        while self._recent_steps and self._recent_steps[0][0] < r.t_end_ns - 5e9:
            self._recent_steps.popleft()
        self._out.steps.append(step)
        self._out.events.append(TrackerEvent(r.t_end_ns, "step", round(L, 4)))
        self._mag_update(r.t_start_ns, r.t_end_ns)
        if not self._pdr_anchored:
            self.pdr.x, self.pdr.P = self.fused.x.copy(), self.fused.P.copy()
            self.pdr.t, self.pdr.ready, self.pdr.heading_known = (
                self.fused.t,
                self.fused.ready,
                self.fused.heading_known,
            )
        if not r.bridged:
            self._beta_steps.append((r, 0.5 * (th0 + th1)))
        if not r.bridged:  # an estimated step in an IMU gap is counted, not drawn
            self._emit(self.fused, "fused", "step", L)
            self._emit(self.pdr, "pdr", "step", L)
        self._maybe_close_beta_window()

    def _mount_stride(self, t: int) -> None:
        """Once per stride: the carrying mode, and the phone's rotation relative to the walk.

        - The mode (:func:`tracker.mounting.classify_mount`) changes after ``mount_confirm_strides``
          strides that agree (event ``mount``, the new mode). Into or out of 'swinging', the
          phone's mean yaw relative to the walk is new: the heading's variance grows to
          ``guard_heading_sigma``² and the fixes re-learn it (a tilt alone changes nothing: Θ is
          the rate about the vertical, whatever the tilt).
        - δ = θ − walking axis (mod π, :func:`tracker.mounting.stride_axis`) is constant while
          the phone keeps its place. When it departs from its running mean by more than
          ``mount_rotation_rad`` for ``mount_confirm_strides`` strides, the phone was turned in the
          hand by that much (event ``mount`` ``rotated N deg``): the heading's variance grows to
          cover it, so that the fixes correct it at once instead of being gated.
        """
        fe, s, f = self._front, self.s, self.fused
        if fe is None:
            return
        i0, i1 = np.searchsorted(fe.acc.t, [t - self._stride_ns, t + 1])
        if i1 - i0 < 8:
            return
        tt = fe.acc.t[i0:i1]
        acc = fe.acc.v[i0:i1]
        up = np.stack([np.asarray(fe.up.at(tt, c), dtype=float) for c in range(3)], axis=1)
        g0, g1 = np.searchsorted(fe.gyro.t, [tt[0], tt[-1] + 1])
        gy = fe.gyro.v[g0:g1]
        gyro_rms = float(np.sqrt(np.mean(np.sum(gy**2, axis=1)))) if len(gy) else 0.0
        mode = classify_mount(up.mean(axis=0), gyro_rms, s.mount_swing_rms)
        cand, n = self._mount_candidate
        n = n + 1 if mode == cand else 1
        self._mount_candidate = (mode, n)
        if mode != self.mount_mode and n >= s.mount_confirm_strides:
            changed = self.mount_mode is not None
            cand_old = self.mount_mode
            self.mount_mode = mode
            self._out.events.append(TrackerEvent(t, "mount", mode))
            self._delta_ref = None
            self._delta_off.clear()
            if changed and f.heading_known and "swinging" in (mode, cand_old):
                P = f.P.copy()
                P[2, 2] = max(P[2, 2], s.guard_heading_sigma**2)
                f.P = P
        if not f.heading_known or mode == "swinging" or not s.mount_rotation_rad:
            return
        th = np.asarray(fe.theta.at(tt), dtype=float)
        if abs(float(th[-1] - th[0])) > s.mount_axis_max_turn:
            return  # in a turn the centripetal acceleration tilts the axis
        ax = stride_axis(acc, up, th)
        if ax is None or ax[1] < s.mount_axis_min_ratio:
            return
        delta = float(f.x[2]) % math.pi - ax[0]
        if self._delta_ref is None:
            self._delta_ref = delta
            return
        off = axis_difference(delta, self._delta_ref)
        if abs(off) <= s.mount_rotation_rad:
            self._delta_off.clear()
            self._delta_ref = self._delta_ref + s.mount_axis_weight * off
            return
        self._delta_off.append(off)
        if len(self._delta_off) < s.mount_confirm_strides:
            return
        c = float(np.mean(np.cos(2 * np.array(self._delta_off))))
        sn = float(np.mean(np.sin(2 * np.array(self._delta_off))))
        rot = 0.5 * math.atan2(sn, c)
        self._delta_off.clear()
        self._delta_ref = None
        # The axis is known modulo π and blurs in turns: the rotation is not applied, the heading
        # is opened for the fixes to re-learn (they do within a few fixes).
        P = f.P.copy()
        P[2, 2] = max(P[2, 2], rot**2, s.guard_heading_sigma**2)
        f.P = P
        self._out.events.append(TrackerEvent(t, "mount", f"rotated {math.degrees(rot):.0f} deg"))

    def _ensure_started(self, t: int) -> None:
        """With no UWB at all, the tracks start at the origin with heading 0 (relative PDR)."""
        if self.fused.ready or self._fixes or self._ranges or self._uwb_hist:
            return
        for f in (self.fused, self.pdr):
            f.x = np.zeros(3)
            f.P = np.diag([0.01, 0.01, 0.01])
            f.t = t
            f.ready = True
            f.heading_known = True
        self._relative = True

    def _emit(self, f: _Filter, source: str, trigger: str, L: float = float("nan")) -> None:
        if not f.ready or f.t is None:
            return
        # A step is motion, also one found late, after the change to standing still.
        act = MOTION if trigger == "step" else (self._front.activity_label if self._front else UNKNOWN)
        heading = float("nan")
        if f.heading_known:
            # θ is the pelvis yaw, which sways at the stride frequency; the person's heading (the
            # walking direction) is its average over the last stride (two steps).
            heading = float(f.x[2])
            if trigger == "step" and self._front is not None and self._stride_ns:
                th = self._front.theta
                i0, i1 = np.searchsorted(th.t, [int(f.t) - self._stride_ns, int(f.t)])
                if i1 - i0 > 3:
                    # A line through Θ over the stride: the sway (one period) averages out, a
                    # turn (the trend) does not lag.
                    tt = (th.t[i0:i1] - th.t[i1 - 1]).astype(np.float64) / 1e9
                    vv = th.v[i0:i1, 0]
                    tm, vm = tt.mean(), vv.mean()
                    dt_ = tt - tm
                    slope = float(dt_ @ (vv - vm)) / max(float(dt_ @ dt_), 1e-12)
                    icpt = vm - slope * tm  # the line at t_end (tt = 0)
                    heading = float(ekf.wrap(heading - (self._theta(int(f.t)) - float(icpt))))
        self._out.poses.append(
            Pose(
                t_ns=int(f.t),
                x=float(f.x[0]),
                y=float(f.x[1]),
                heading=heading,
                source=source,
                activity=act,
                step_length=L,
                beta=self.beta,
                cov=f.P.copy(),
                trigger=trigger,
            )
        )

    # -- magnetometer (Eq. 9-10) -------------------------------------------------------------------
    def _mag_update(self, t0: int, t1: int) -> None:
        if self._front is None or self.mag_shift is None:
            return
        m = self._front.mag_heading(t0, t1)
        if m is None:
            return
        yaw, spread = m
        if spread > self.s.mag_gyro_consistency:
            self._counts["mag_rejected"] += 1
            return
        z = ekf.wrap(yaw + self.mag_shift)
        H = np.array([[0.0, 0.0, 1.0]])  # Eq. 9: C = [0 0 1]
        R = np.array([[self.s.mag_heading_sigma**2 + spread**2]])
        for f in (self.fused, self.pdr):
            if not (f.ready and f.heading_known):
                continue
            res = np.array([ekf.wrap(z - f.x[2])])
            u = ekf.update(f.x, f.P, res, H, R, self.s.gate_chi2_1d)
            if u.accepted:
                f.x, f.P = u.x, u.P
                if f is self.fused:
                    self._counts["mag_updates"] += 1
            elif f is self.fused:
                self._counts["mag_gated"] += 1

    # -- UWB fixes (Eq. 11-12) ---------------------------------------------------------------------
    def _emit_uwb(self, t: int, x: float, y: float) -> None:
        """A point of the UWB-only track (a master fix, or our multilateration of raw ranges)."""
        self._counts["uwb_fixes"] += 1
        self._last_uwb_xy = (x, y)
        act = self._front.activity_label if self._front else UNKNOWN
        self._out.poses.append(
            Pose(
                t_ns=t,
                x=x,
                y=y,
                heading=float("nan"),
                source="uwb",
                activity=act,
                beta=self.beta,
                trigger="uwb",
            )
        )

    def _on_fix(self, t: int, x: float, y: float, q: float) -> None:
        self._emit_uwb(t, x, y)
        sigma = self._uwb_sigma * self._quality_factor(q)
        use_ranges = (
            self.s.uwb_mode == "auto" and self._ranges_seen_t is not None and t - self._ranges_seen_t < 2e9
        )
        z = np.array([x, y])
        f = self.fused
        if self._relative:
            # UWB arrived after a relative PDR start: the UWB frame takes over.
            self._relative = False
            f.ready = False
            f.heading_known = False
            self._pdr_anchored = False
        if not f.ready:
            f.x = np.array([x, y, 0.0])
            f.P = np.diag([sigma**2, sigma**2, np.pi**2])
            f.t = t
            f.ready = True
            self._uwb_hist.append((t, x, y, sigma))
            self._out.events.append(TrackerEvent(t, "reinit", "init"))
            return
        self._advance_filter(f, t)
        self._advance_filter(self.pdr, t)
        if use_ranges:
            self._uwb_hist.append((t, x, y, sigma))
            self._trim_hist(t)
            return
        self._learn_fix_noise(t, x, y)
        accepted = self._position_update(f, t, z, sigma)
        if accepted:
            self._uwb_hist.append((t, x, y, sigma))
            self._trim_hist(t)
            self._uwb_heading(t)

    def _quality_factor(self, q: float) -> float:
        """Scale of the fix noise from the master's quality figure (0-100, NaN unknown)."""
        if not np.isfinite(q) or q <= 0:
            return 1.0
        return float(np.clip(math.sqrt(100.0 / q), 1.0, 3.0))

    def _position_update(self, f: _Filter, t: int, z: NDArray[np.float64], sigma: float) -> bool:
        if f.heading_known:
            h, H = fix_model(f.x, self.s.lever_arm_m)
        else:
            h, H = f.x[:2].copy(), np.array([[1.0, 0, 0], [0, 1.0, 0]])
        R = np.eye(2) * sigma**2
        res = z - h
        u = ekf.update(f.x, f.P, res, H, R, self.s.gate_chi2_2d)
        self._out.nis.append(Innovation(t, u.d2, 2, u.accepted))
        self._adapt_q(t, u.d2)
        if self._guard(f, t, res, sigma):
            return True
        if self.s.uwb_sigma_source == "innovation":
            self._learn_uwb_sigma(res, H @ f.P @ H.T, sigma)
        if not u.accepted:
            self._counts["uwb_gated"] += 1
            self._out.events.append(TrackerEvent(t, "uwb_gated", round(u.d2, 2)))
            self._gated_run.append((t, res, z))
            self._check_lockout(f, t)
            return False
        self._gated_run.clear()
        # Clock offset: the fix is where the person was e seconds earlier: ν ≈ −v e.
        self._learn_clock(f, res)
        f.x, f.P = u.x, u.P
        return True

    def _guard(self, f: _Filter, t: int, res: NDArray[np.float64], sigma: float) -> bool:
        """Never worse than the fixes: the fused track may not stay outside the fixes' own
        uncertainty for long.

        A fix whose innovation lies outside its own noise ellipse (|ν|²/σ² > ``guard_chi2``, the
        filter's covariance left out) extends a run; a fix inside ends it. A run of at least
        ``guard_min_fixes`` fixes over ``guard_s`` whose innovations agree (their spread within
        ``lockout_max_spread_m`` around their mean) means the PDR has gone wrong (a drifted
        heading, a wrong β) with a covariance too small to let the fixes pull it back:

        1. re-weight: the position variance grows by the mean innovation squared, the heading
           variance to at least ``guard_heading_sigma``², the process-noise scale to its maximum,
           and the fix is applied again (event ``guard`` ``reweight``);
        2. if the run goes on for as long again, re-initialise the position at the run's mean fix
           (event ``guard`` ``reinit``).

        Returns True when the fix was handled here (re-weighted or re-initialised)."""
        s = self.s
        if s.guard_min_fixes <= 0:
            return False
        if float(res @ res) / sigma**2 <= s.guard_chi2:
            self._guard_run.clear()
            self._guard_reweighted = False
            return False
        self._guard_run.append((t, res.copy()))
        run = self._guard_run
        if len(run) < s.guard_min_fixes or run[-1][0] - run[0][0] < s.guard_s * 1e9:
            return False
        r = np.array([v for _, v in run])
        mean = r.mean(axis=0)
        spread = float(np.sqrt(np.mean(np.sum((r - mean) ** 2, axis=1))))
        if spread > max(s.lockout_max_spread_m, 2.0 * sigma):
            del run[: len(run) // 2]  # scattered (NLOS): not a consistent offset
            return False
        if not self._guard_reweighted:
            P = f.P.copy()
            m2 = float(mean @ mean)
            P[0, 0] += m2
            P[1, 1] += m2
            P[2, 2] = max(P[2, 2], s.guard_heading_sigma**2)
            f.P = P
            self._q_scale = s.q_scale_max
            self._guard_reweighted = True
            run.clear()
            self._counts["guard"] += 1
            self._out.events.append(TrackerEvent(t, "guard", "reweight"))
            # The fix again, with the re-weighted covariance (same linearisation point).
            H = fix_model(f.x, s.lever_arm_m)[1] if f.heading_known else np.eye(2, 3)
            u = ekf.update(f.x, f.P, res, H, np.eye(2) * sigma**2, None)
            f.x, f.P = u.x, u.P
            return True
        x, y = (f.x[:2] + mean).tolist()
        f.x = np.array([x, y, f.x[2]])
        s2 = max(sigma, 0.3) ** 2
        f.P = np.diag([s2, s2, max(f.P[2, 2], s.guard_heading_sigma**2)])
        run.clear()
        self._guard_reweighted = False
        self._counts["guard"] += 1
        self._counts["reinit"] += 1
        self._out.events.append(TrackerEvent(t, "guard", "reinit"))
        return True

    def _adapt_q(self, t: int, d2: float) -> None:
        """Adapt the PDR's process noise to the fixes' NIS (a robust consistency controller).

        With the fix noise R learned apart (``_learn_fix_noise``), an NIS νᵀS⁻¹ν that is too large
        says that P, the PDR's covariance, is too small: a hand-held phone sways, its heading meets
        magnetic disturbance and the hand's turns, steps are missed or split. A consistent 2-D
        innovation exceeds the median of χ²(2), 2 ln 2, half of the time; the scale s of the
        heading, step-length and walking position noise follows that quantile (stochastic
        approximation, outliers count only as "above"): ln s += η Δt (1[d² > 2 ln 2] − ½), with
        s in [1, ``q_scale_max``] (1: the sensor-level noise of the settings)."""
        if not self.fused.heading_known or not self.s.q_adapt_rate:
            return
        last, self._q_last_t = self._q_last_t, t
        if last is None or self._front is None or not self._front.moving_at(t):
            return
        dt = min((t - last) / 1e9, 1.0)
        above = 1.0 if d2 > 2.0 * math.log(2.0) else 0.0
        ls = math.log(self._q_scale) + self.s.q_adapt_rate * dt * (above - 0.5)
        self._q_scale = float(np.clip(math.exp(ls), 1.0, self.s.q_scale_max))

    def _fix_noise_known(self) -> bool:
        """The fix noise has been learned (not the initial guess) or is learned otherwise."""
        return self.s.uwb_sigma_source != "pdr_diff" or len(self._fix_diff2) >= self.s.uwb_sigma_min_pairs

    def _learn_fix_noise(self, t: int, x: float, y: float) -> None:
        """Learn the fix noise from what the PDR cannot explain (``uwb_sigma_source`` 'pdr_diff').

        d = (z_k − z_{k−1}) − Δp_PDR over the same interval: the PDR's displacement between two
        close fixes is good to centimetres (its heading and scale errors grow with distance, and a
        fix interval is a step or less), so d is the difference of two fix errors, 2σ² per axis.
        |d|² / (2σ²) is χ²(2), median 2 ln 2: σ² = median(|d|²) / (4 ln 2) over the last
        ``uwb_sigma_window`` fixes (a median: NLOS outliers do not inflate it). Unlike covariance
        matching of the innovations, the filter's own error (a drifted heading, a wrong β) never
        enters: the learned noise cannot absorb PDR errors, and the fixes keep their pull."""
        f = self.fused
        prev = self._prev_fix
        disp = self._disp_since_fix
        self._prev_fix = (t, x, y)
        self._disp_since_fix = np.zeros(2)
        if self.s.uwb_sigma_source != "pdr_diff" or prev is None or not f.heading_known:
            return
        if t - prev[0] > self.s.uwb_sigma_max_gap_s * 1e9:
            return
        d2 = (x - prev[1] - disp[0]) ** 2 + (y - prev[2] - disp[1]) ** 2
        self._fix_diff2.append(d2)
        if len(self._fix_diff2) < self.s.uwb_sigma_min_pairs:
            return
        sig2 = float(np.median(np.fromiter(self._fix_diff2, float))) / (4.0 * math.log(2.0))
        self._uwb_sigma = float(np.clip(math.sqrt(sig2), self.s.uwb_sigma_min, self.s.uwb_sigma_max))

    def _learn_uwb_sigma(self, res: NDArray[np.float64], HPH: NDArray[np.float64], sigma: float) -> None:
        """Learn the UWB fix noise from the innovations, E[ννᵀ] = H P Hᵀ + R (covariance matching).
        Every fix counts, gated ones too, each innovation clipped at 3 σ (Huber-like), so that the
        gate cannot talk the estimate down."""
        s_tot = math.sqrt(max(float(np.trace(HPH)) / 2.0 + sigma**2, 1e-6))
        nu = float(np.hypot(res[0], res[1]))
        nu = min(nu, 3.0 * math.sqrt(2.0) * s_tot)
        r2 = nu**2 / 2.0 - float(np.trace(HPH)) / 2.0
        lr = self.s.uwb_sigma_learn_rate
        sig2 = (1 - lr) * self._uwb_sigma**2 + lr * max(r2, self.s.uwb_sigma_min**2)
        self._uwb_sigma = float(np.clip(math.sqrt(sig2), self.s.uwb_sigma_min, self.s.uwb_sigma_max))

    def _learn_clock(self, f: _Filter, res: NDArray[np.float64]) -> None:
        if not f.heading_known or self._front is None or not self._front.moving_at(int(f.t or 0)):
            return
        if len(self.beta_learner.samples) < self.s.clock_min_beta_samples:
            return
        speed = self.snapshot_speed()
        if speed < self.s.clock_min_speed:
            return
        v = speed * np.array([math.cos(f.x[2]), math.sin(f.x[2])])
        e = -float(res @ v) / float(v @ v)
        lim = self.s.clock_offset_max_s * 1e9
        self.clock_offset_ns = float(
            np.clip(self.clock_offset_ns + self.s.clock_learn_rate * e * 1e9, -lim, lim)
        )

    def snapshot_speed(self) -> float:
        """Walking speed (m/s): the step lengths of the last 3 s."""
        if not self._recent_steps or self.fused.t is None:
            return 0.0
        dist = sum(length for t, length in self._recent_steps if t >= self.fused.t - 3e9)
        return dist / 3.0

    def _check_lockout(self, f: _Filter, t: int) -> None:
        """Gating must not lock the filter out: consistent UWB that keeps being refused means the
        filter is lost; it re-initialises its position from UWB."""
        run = self._gated_run
        if len(run) < self.s.lockout_min_fixes or run[-1][0] - run[0][0] < self.s.lockout_s * 1e9:
            return
        res = np.array([r for _, r, _ in run])
        spread = float(np.sqrt(np.mean(np.sum((res - res.mean(axis=0)) ** 2, axis=1))))
        if spread > self.s.lockout_max_spread_m:
            # Inconsistent rejections (scattered NLOS): keep only the recent ones.
            del run[: len(run) // 2]
            return
        z = run[-1][2]
        x, y = float(z[0]), float(z[1])
        if f.heading_known:
            x += self.s.lever_arm_m * math.cos(f.x[2])
            y += self.s.lever_arm_m * math.sin(f.x[2])
        f.x = np.array([x, y, f.x[2]])
        s2 = max(self._uwb_sigma, 0.3) ** 2
        f.P = np.diag([s2, s2, max(f.P[2, 2], 0.3**2)])
        run.clear()
        self._counts["reinit"] += 1
        self._out.events.append(TrackerEvent(t, "reinit", "uwb_lockout"))

    def _trim_hist(self, t: int) -> None:
        while self._uwb_hist and self._uwb_hist[0][0] < t - 20e9:
            self._uwb_hist.popleft()

    def _uwb_pos(self, t: int) -> tuple[NDArray[np.float64], float, int] | None:
        """Average accepted UWB position around time t: (xy, sigma of the mean, n)."""
        if not self._uwb_hist:
            return None
        hw = int(max(self.s.chord_end_halfwidth_s, 1.0 / self._uwb_rate()) * 1e9)
        pts = [(x, y, s) for (tt, x, y, s) in self._uwb_hist if abs(tt - t) <= hw]
        if not pts:
            # Low-rate UWB: the nearest fix within one second.
            best = min(self._uwb_hist, key=lambda h: abs(h[0] - t))
            if abs(best[0] - t) > 1e9:
                return None
            pts = [(best[1], best[2], best[3])]
        a = np.array(pts)
        return a[:, :2].mean(axis=0), float(np.sqrt(np.mean(a[:, 2] ** 2) / len(a))), len(a)

    def _uwb_rate(self) -> float:
        """UWB fixes per second, from the accepted history (10 Hz until there is one)."""
        h = self._uwb_hist
        if len(h) < 5:
            return 10.0
        span = (h[-1][0] - h[0][0]) / 1e9
        return max((len(h) - 1) / span, 0.2) if span > 0 else 10.0

    def _uwb_heading(self, t: int) -> None:
        """Eq. 11: the UWB course over a straight stretch as a heading measurement (and the heading
        initialisation, Section IV)."""
        s = self.s
        if self._front is None or not self._front.moving_at(t):
            return
        if self._last_heading_t is not None and t - self._last_heading_t < s.uwb_heading_window_s * 0.5e9:
            return
        ta = t - int(s.uwb_heading_window_s * 1e9)
        if not self._imu_covers(ta, t):
            return
        if abs(self._theta(t) - self._theta(ta)) > s.uwb_heading_max_turn:
            return
        pa = self._uwb_pos(ta)
        pb = self._uwb_pos(t)
        need = 2 if self._uwb_rate() >= 3.0 else 1  # at 1-2 Hz one fix per end is all there is
        if pa is None or pb is None or pa[2] < need or pb[2] < need:
            return
        d = pb[0] - pa[0]
        chord = float(np.hypot(*d))
        if chord < s.uwb_heading_min_chord_m:
            return
        self._last_heading_t = t
        course = math.atan2(d[1], d[0])
        # Carried from mid-stretch to t by the gyro.
        z = ekf.wrap(course + self._theta(t) - 0.5 * (self._theta(t) + self._theta(ta)))
        sig = math.sqrt((pa[1] ** 2 + pb[1] ** 2) / chord**2 + 0.05**2)
        f = self.fused
        if self._front.magcal.stable:
            m = self._front.mag_heading(ta, t)
            if m is not None and m[1] < s.mag_gyro_consistency:
                self._learn_mag_shift(t, ekf.wrap(z - m[0]))
        if not f.heading_known:
            f.x = f.x.copy()
            f.x[2] = z
            P = f.P.copy()
            P[2, :] = 0.0
            P[:, 2] = 0.0
            P[2, 2] = max(sig, s.heading_init_sigma_min) ** 2
            f.P = P
            f.heading_known = True
            self._out.events.append(TrackerEvent(t, "heading_init", round(z, 4)))
            if not self._pdr_anchored:
                self.pdr.x, self.pdr.P = f.x.copy(), f.P.copy()
                self.pdr.t, self.pdr.ready, self.pdr.heading_known = f.t, True, True
                self._pdr_anchored = True
            return
        H = np.array([[0.0, 0.0, 1.0]])
        u = ekf.update(
            f.x, f.P, np.array([ekf.wrap(z - f.x[2])]), H, np.array([[2 * sig**2]]), s.gate_chi2_1d
        )
        if u.accepted:
            f.x, f.P = u.x, u.P

    def _learn_mag_shift(self, t: int, shift_n: float) -> None:
        """Section IV: the constant shift between magnetic heading and the GF, learned from UWB."""
        self._mag_shift_samples = (self._mag_shift_samples + [shift_n])[-20:]
        a = np.array(self._mag_shift_samples)
        if len(a) < self.s.mag_shift_min_samples:
            return
        c, sn = np.cos(a).mean(), np.sin(a).mean()
        r = float(np.hypot(c, sn))
        spread = math.sqrt(max(-2 * math.log(max(r, 1e-9)), 0.0))
        if spread <= self.s.mag_shift_max_spread:
            new = math.atan2(sn, c)
            if self.mag_shift is None or abs(ekf.wrap(new - self.mag_shift)) > 0.02:
                self._out.events.append(TrackerEvent(t, "mag_shift", round(new, 4)))
            self.mag_shift = new

    # -- raw ranges --------------------------------------------------------------------------------
    def _on_range_epoch(self, horizon: int) -> None:
        """One epoch of ranges (same master time within range_epoch_s): UWB-only multilateration
        and, in 'auto' mode, one scalar EKF update per anchor."""
        t0u = self._ranges[0][0]
        win = int(self.s.range_epoch_s * 1e9)
        epoch = []
        while self._ranges and self._ranges[0][0] - t0u <= win:
            epoch.append(self._ranges.popleft())
        t = int(t0u - self.clock_offset_ns)
        self._ranges_seen_t = t
        self._counts["ranges"] += len(epoch)
        tag_z = self.site.tag_height_m if self.site is not None else 1.0
        ids = [a for _, a, _ in epoch]
        anchors = np.array([self._anchors[a] for a in ids])
        rng = np.array([r for _, _, r in epoch])
        f = self.fused
        if not f.ready:
            if len(epoch) >= 3:
                res = multilaterate(anchors, rng, tag_z)
                if res is not None and res.ok:
                    f.x = np.array([res.xy[0], res.xy[1], 0.0])
                    s2 = max(self._range_sigma, 0.2) ** 2 * 4
                    f.P = np.diag([s2, s2, np.pi**2])
                    f.t = t
                    f.ready = True
                    self._out.events.append(TrackerEvent(t, "reinit", "init"))
            return
        if self.s.uwb_mode != "auto":
            return
        self._advance_filter(f, t)
        self._advance_filter(self.pdr, t)
        s = self.s
        for a, r in zip(ids, rng, strict=True):
            anc = self._anchors[a]
            pred, J = range_model(
                f.x[:2], float(f.x[2]), anc, tag_z, s.lever_arm_m if f.heading_known else 0.0
            )
            if not f.heading_known:
                J = J.copy()
                J[2] = 0.0
            var = self._range_sigma**2
            bias = 0.0
            shadowed = f.heading_known and bool(is_body_shadowed(f.x[:2], float(f.x[2]), anc[:2]))
            if shadowed:
                var *= s.shadow_variance_factor
                bias = self._shadow_bias
            res = np.array([r - bias - pred])
            u = ekf.update(f.x, f.P, res, J[None, :], np.array([[var]]), s.gate_chi2_1d)
            if not u.accepted:
                self._counts["ranges_gated"] += 1
                continue
            lr = s.uwb_sigma_learn_rate
            prior = float(J @ f.P @ J)
            if shadowed:
                self._shadow_bias = float(
                    np.clip(self._shadow_bias + lr * float(res[0]), 0.0, s.shadow_bias_max)
                )
            else:
                r2 = float(res[0] ** 2) - prior
                self._range_sigma = float(
                    np.clip(
                        math.sqrt((1 - lr) * self._range_sigma**2 + lr * max(r2, s.uwb_sigma_min**2)),
                        s.uwb_sigma_min,
                        s.uwb_sigma_max,
                    )
                )
            f.x, f.P = u.x, u.P
        if not self._fixes and len(epoch) >= 3:
            # No master fixes: the UWB-only track and the UWB history come from multilateration.
            res = multilaterate(anchors, rng, tag_z, x0=f.x[:2])
            if res is not None and res.ok:
                x, y = float(res.xy[0]), float(res.xy[1])
                self._emit_uwb(t, x, y)
                self._uwb_hist.append((t, x, y, max(self._range_sigma, 0.05)))
                self._trim_hist(t)
                self._uwb_heading(t)

    # -- β (Eq. 5) ---------------------------------------------------------------------------------
    def _maybe_close_beta_window(self) -> None:
        """Close a β window once it is long enough for its UWB chord to measure β.

        The length is judged on the PDR's own chord (β·Σq·u(θ)), never on the UWB chord: choosing
        windows by their noisy UWB chord would keep the ones that noise lengthened and bias β up
        (at 1 Hz fixes with 1 m noise by 30 %). A window needs ``beta_window_steps`` steps and a
        PDR chord of at least ``beta_min_chord_m`` and √2·σ_end / ``beta_max_rel_sigma`` (σ_end: the
        noise of the averaged fixes at its start), so noisy fixes make longer windows."""
        s = self.s
        steps = self._beta_steps
        if len(steps) < s.beta_window_steps:
            return
        # A window must be one continuous walk: steps close to each other.
        for i in range(1, len(steps)):
            if steps[i][0].t_start_ns - steps[i - 1][0].t_end_ns > self.s.beta_max_step_gap_s * 1e9:
                del steps[:i]
                return
        ta, tb = steps[0][0].t_start_ns, steps[-1][0].t_end_ns
        q = np.array([max(r.a_max - r.a_min, 0.0) ** 0.25 for r, _ in steps])
        th = np.array([m for _, m in steps])
        pdr_chord = float(np.hypot(np.sum(q * np.cos(th)), np.sum(q * np.sin(th))))
        pa = self._uwb_pos(ta)
        if pa is None or not self._fix_noise_known():
            del steps[0]
            return
        need = max(s.beta_min_chord_m, math.sqrt(2.0) * pa[1] / s.beta_max_rel_sigma)
        if self.beta * pdr_chord < need:
            if len(steps) > s.beta_max_window_steps:
                del steps[0]
            return
        self._beta_windows.append((ta, tb, pdr_chord, float(pa[0][0]), float(pa[0][1])))
        self._beta_window_sigma[(ta, tb)] = pa[1]
        steps.clear()

    def _evaluate_beta_windows(self, now: int) -> None:
        hw = int(self.s.chord_end_halfwidth_s * 1e9)
        while self._beta_windows and self._beta_windows[0][1] + hw <= now:
            ta, tb, pdr_chord, xa, ya = self._beta_windows.popleft()
            sig_a = self._beta_window_sigma.pop((ta, tb), self._uwb_sigma)
            pb = self._uwb_pos(tb)
            if pb is None or pdr_chord <= 0:
                continue
            # E|d + n|² = |d|² + 2(σ_a² + σ_b²) for end noises of σ per axis: the debiased chord.
            chord2 = (pb[0][0] - xa) ** 2 + (pb[0][1] - ya) ** 2 - 2.0 * (sig_a**2 + pb[1] ** 2)
            if chord2 <= 0.0:
                continue
            chord = math.sqrt(chord2)
            beta_n = chord / pdr_chord
            sig_rel = math.sqrt(sig_a**2 + pb[1] ** 2) / chord
            if self.beta_learner.offer(beta_n, sig_rel):
                assert self.beta_learner.beta is not None
                self.beta = self.beta_learner.beta
                self._out.events.append(TrackerEvent(tb, "beta", round(self.beta, 4)))


def _time_slices(t: NDArray[np.int64], step_ns: int = 250_000_000) -> list[slice]:
    """Non-empty slices of the sorted times ``t`` in windows of ``step_ns`` (a live delivery's
    batches)."""
    edges = np.arange(int(t[0]), int(t[-1]) + step_ns, step_ns)
    out, lo = [], 0
    for hi in np.searchsorted(t, edges[1:], side="right"):
        if hi > lo:
            out.append(slice(lo, int(hi)))
            lo = int(hi)
    return out


def run_tracker(
    chunks: Iterable[ImuChunk],
    fixes: UwbFixes | None = None,
    ranges: UwbRanges | None = None,
    site: Site | None = None,
    settings: TrackerSettings | None = None,
    clock_offset_ns: int = 0,
) -> TrackerOutput:
    """Run a whole recording through a PersonTracker (offline): IMU chunks in time order, UWB
    interleaved by time. Returns everything it emitted."""
    tr = PersonTracker(settings, site, clock_offset_ns)
    chunks = list(chunks)
    items: list[tuple[int, int, object]] = []
    for i, c in enumerate(chunks):
        if len(c):
            items.append((int(c.t_ns[-1]), 0, i))
    uwb_items: list[tuple[int, int, object]] = []
    if fixes is not None and len(fixes):
        for sl in _time_slices(fixes.t_ns):
            f = UwbFixes(fixes.t_ns[sl], fixes.x[sl], fixes.y[sl], fixes.z[sl], fixes.quality[sl])
            uwb_items.append((int(f.t_ns[-1]), 1, f))
    if ranges is not None and len(ranges):
        order = np.argsort(ranges.t_ns, kind="stable")
        t = ranges.t_ns[order]
        a = tuple(ranges.anchor[i] for i in order)
        r = ranges.range_m[order]
        for sl in _time_slices(t):
            uwb_items.append((int(t[sl.stop - 1]), 2, UwbRanges(t[sl], a[sl], r[sl])))
    allitems = sorted(items + uwb_items, key=lambda it: (it[0], it[1]))
    out = TrackerOutput()
    for _, kind, obj in allitems:
        if kind == 0:
            tr.feed_imu(chunks[obj])  # type: ignore[index]
        elif kind == 1:
            tr.feed_uwb_fixes(obj)  # type: ignore[arg-type]
        else:
            tr.feed_uwb_ranges(obj)  # type: ignore[arg-type]
        out.extend(tr.drain())
    tr.finish()
    out.extend(tr.drain())
    return out


__all__ = ["PersonTracker", "run_tracker", "MOTION", "STILL"]
