"""PersonTracker: the online pipeline of one person (Sections III–IV), PDR + UWB in an EKF.

Feed phone chunks and UWB fixes or ranges in any chunking; drain poses, steps and events.

    tr = PersonTracker(TrackerSettings(), site)
    tr.feed(ImuChunk("totalacceleration", t, xyz)); tr.feed(fixes)
    out = tr.drain()           # poses 'fused' and 'pdr' per step, 'uwb' per fix; steps; events
    tr.finish(); out = tr.drain()

How the time lines meet: :mod:`tracker.schedule` (phone samples merged by
:mod:`tracker.phone_streams`; UWB in the phone clock through the clock offset; steps and UWB
consumed in time order, a fix held until its step is known: Eq. 8 is applied in pieces).
The pure updates: :mod:`tracker.step_update` (Eq. 8), :mod:`tracker.fix_update` and
:mod:`tracker.range_update` (Eq. 12), :mod:`tracker.heading_update` (Eq. 9–11), :mod:`tracker.beta`
(Eq. 5), :mod:`tracker.mounting`; this class keeps the state and calls them in time order.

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

import numpy as np
from numpy.typing import NDArray

from tracker import beta, ekf, fix_update, heading_update, mounting, range_update, schedule, step_update
from tracker.clock_offset import ClockOffset
from tracker.feeding import FeedItem, feed_offline
from tracker.fix_correction import LOCKOUT, REINIT, REWEIGHT, UPDATED, FixCorrector
from tracker.fix_offset import FixOffset
from tracker.heading_path import HeadingCheck, PathHeading
from tracker.lag import FixLag
from tracker.pdr import PdrFrontEnd
from tracker.phone_streams import PhoneStreams, imu_rate
from tracker.settings import TrackerSettings
from tracker.smoother import SmootherLog
from tracker.step_update import FilterState, PendingStep
from tracker.steps import BetaLearner, weinberg_length
from tracker.types import (
    MOTION,
    RELATIVE,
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
from tracker.uwb import multilaterate
from tracker.uwb_history import UwbHistory
from tracker.uwb_intake import UwbIntake

#: The tracker's own counters (the front end adds its own: samples, gaps, magnetometer readings).
COUNTERS = (
    *("imu_samples", "imu_dropped_nonfinite", "imu_dropped_backwards", "imu_gaps", "mag_samples"),
    *("mag_rejected", "steps", "uwb_fixes", "uwb_dropped_nonfinite", "uwb_outside_site", "uwb_gated"),
    *("uwb_late", "ranges", "ranges_gated", "ranges_unknown_anchor", "reinit", "guard", "mag_updates"),
    "mag_gated",
    "uwb_clock_dropped",
)


class PersonTracker:
    """The online tracker of one person. See the module docstring.

    settings: TrackerSettings; site: anchors (needed for raw ranges) and bounds (fixes far outside
    are refused); clock_offset_ns: prior of UWB master clock minus phone clock; smooth: log the
    fused filter for :meth:`smoothed` (offline only: the log grows with the walk).
    """

    def __init__(
        self,
        settings: TrackerSettings | None = None,
        site: Site | None = None,
        clock_offset_ns: int = 0,
        smooth: bool = False,
    ) -> None:
        self.s = settings or TrackerSettings()
        self._smooth = SmootherLog() if smooth else None  # the fused filter's log (tracker/smoother.py)
        self.site = site
        # UWB master minus phone clock: the prior, what the fixes teach, what the walk shows.
        self.clock = ClockOffset(self.s, clock_offset_ns)
        self._phone = PhoneStreams(self.s)
        self._counts: dict[str, int] = dict.fromkeys(COUNTERS, 0)
        self._front: PdrFrontEnd | None = None
        self._released_t: int | None = None  # phone time up to which IMU samples are processed
        self._steps: deque[PendingStep] = deque()
        self._uwb = UwbIntake(self.s, site)  # the fixes and ranges queued (UWB clock)
        self._out = TrackerOutput()
        self.fused = FilterState.unknown(self.s)
        self.pdr = FilterState.unknown(self.s)
        self._pdr_anchored = False
        self.beta_learner = BetaLearner(self.s)
        self.beta = self.s.beta_prior
        self.lag = FixLag(self.s)  # the fixes' lag behind the walker (tracker/lag.py)
        self.offset = FixOffset(self.s)  # where the fixes sit on the body (tracker/fix_offset.py)
        self._path_cum = (0.0, 0.0)  # the fused filter's path, integrated (m, GF)
        # What the fixes teach (tracker/fix_correction.py): their noise, the PDR's process-noise
        # scale, the guard's and the gate's runs.
        self.fix = FixCorrector(self.s)
        # Carrying mode and the phone's rotation relative to the walking direction (_mount_stride).
        self._mount = mounting.MountState()
        self._range = range_update.RangeNoise(self.s.range_sigma_init)
        self._uwb_hist = UwbHistory(self.s)
        self._beta = beta.BetaWindows()
        self._heading_lost = False  # lost after an IMU hole, not re-acquired yet (_lose_heading)
        self._in_hole = False  # the fused filter was predicted across an interval without gyroscope
        self._course = heading_update.UwbCourse(self.s)  # Eq. 11's schedule
        self._path_heading = PathHeading(self.s)  # the initial heading from the walk's shape
        self._heading_check = HeadingCheck(self.s)  # ... and the known heading checked against it
        self._mag_shift = heading_update.MagShift(self.s)
        self._record = step_update.StepRecord()  # the steps applied: speed, stride, last length
        self._fused_drawn_t: int | None = None  # phone time of the last fused pose drawn
        self._last_uwb_xy: tuple[float, float] | None = None
        self._finished = False
        self._dirty = False
        self._phone_fed = False  # phone samples fed since the last release
        self._relative = False  # tracks started at the origin because no UWB had been seen
        # What both filters' predictions over the same interval share (see _advance_filter).
        self._interval: tuple[int, int, bool, float, bool, bool] | None = None

    @property
    def clock_offset_ns(self) -> float:
        """UWB master clock minus phone clock (ns): the prior given, plus what is learned
        (``clock_learn_rate``, off by default) within ±``clock_offset_max_s`` of it, plus an
        offset of seconds found in the walk (:mod:`tracker.clock`, event ``clock_found``)."""
        return self.clock.ns

    @clock_offset_ns.setter
    def clock_offset_ns(self, value: float) -> None:
        """A new prior (the server's, from both clocks against its own). A change is in the events
        ('clock_offset', s) at the newest phone time, or at the next datum's before any, so that a
        re-track of the stored session (:mod:`server.reports.from_store`) takes the same prior."""
        self.clock.set_prior(value)
        self._note_clock_prior(self._phone.last_seen())

    def _note_clock_prior(self, t: int | None) -> None:
        ev = self.clock.prior_event(t)
        if ev is not None:
            self._out.events.append(ev)

    def set_site(self, site: Site | None) -> None:
        """Use ``site`` from the next datum on (anchors for raw ranges, bounds for fixes).

        Everything learned stays: β, the magnetometer calibration, the filter state and its history.
        """
        self.site = site
        self._uwb.set_site(site)

    # ------------------------------------------------------------------------------------------
    # feeding
    # ------------------------------------------------------------------------------------------
    def feed(self, item: FeedItem) -> None:
        """Buffer one item: phone samples of one sensor, UWB master fixes or raw anchor ranges."""
        if self.clock.event_due and len(item.t_ns):
            uwb = not isinstance(item, ImuChunk)
            self._note_clock_prior(int(item.t_ns[0]) - (int(self.clock.prior_ns) if uwb else 0))
        if isinstance(item, ImuChunk):
            self.feed_imu(item)
        elif isinstance(item, UwbFixes):
            self.feed_uwb_fixes(item)
        elif isinstance(item, UwbRanges):
            self.feed_uwb_ranges(item)
        else:
            raise TypeError(f"cannot feed a {type(item).__name__} to a PersonTracker")

    def feed_imu(self, chunk: ImuChunk) -> None:
        """Phone samples of one sensor (any chunk size; each sensor's stream in time order)."""
        bad, back = self._phone.add(chunk.sensor, chunk.t_ns, chunk.xyz)
        self._counts["imu_dropped_nonfinite"] += bad
        self._counts["imu_dropped_backwards"] += back
        self._dirty = True
        self._phone_fed = True

    def feed_uwb_fixes(self, fixes: UwbFixes) -> None:
        """UWB master positions (GF, master clock). Non-finite and far-off-site fixes are refused."""
        self._uwb.add_fixes(fixes, self.clock_offset_ns, self._counts, self._phone.last_seen())
        self._dirty = True

    def feed_uwb_ranges(self, ranges: UwbRanges) -> None:
        """Raw anchor ranges (master clock). Ranges to anchors the site does not know are counted."""
        self._uwb.add_ranges(ranges, self.clock_offset_ns, self._counts, self._phone.last_seen())
        self._dirty = True

    def finish(self) -> None:
        """End of data: process everything still held in the reorder buffers."""
        self._finished = True
        self._dirty = True
        self._phone_fed = True  # everything held is released now
        self._advance()

    def smoothed(self) -> list[Pose]:
        """Every fused pose emitted so far, smoothed over all the data processed so far
        (:mod:`tracker.smoother`; source ``smoothed``). Needs ``smooth=True``; call it after
        :meth:`finish` for the whole recording's."""
        if self._smooth is None:
            raise ValueError("this tracker was made without smooth=True")
        self._advance()
        return self._smooth.smoothed_poses(self.fused.x, self.fused.P, self.s.heading_path_max_sigma)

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
        data_t = max([t for t in (self._released_t, self._uwb.last_t) if t is not None], default=None)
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
            step_length=self._record.last_length,
            steps=self._counts["steps"],
            heading_known=f.heading_known,
            data_t_ns=data_t,
            counters=self._all_counters(),
            pdr_xy=(float(self.pdr.x[0]), float(self.pdr.x[1])) if self.pdr.ready else None,
            last_uwb_xy=self._last_uwb_xy,
            relative=self._relative,
        )

    @property
    def mag_shift(self) -> float | None:
        """The shift (rad) between the magnetic heading and the GF learned from UWB, None before."""
        return self._mag_shift.value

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
        c["beta_samples"] = self.beta_learner.accepted
        return c

    # ------------------------------------------------------------------------------------------
    # the engine
    # ------------------------------------------------------------------------------------------
    def _advance(self) -> None:
        if not self._dirty:
            return
        self._dirty = False
        self._release_imu()
        self._run_filter()

    def _release_imu(self) -> None:
        """Run the phone samples every stream has passed through the PDR front end (Section III)."""
        if not self._phone_fed:
            return  # nothing fed since the last release: it would release nothing
        self._phone_fed = False
        rel = self._phone.release(self._finished, self._front is not None)
        if rel is None:
            return
        t, acc = rel
        if self._front is None:
            self._front = PdrFrontEnd(self.s, imu_rate(t, self.s))
            self._front.gravity.reset_to(acc[: self.s.start_samples].mean(axis=0))
        fe = self._front.process(t, acc, self._phone.gyro_at(t))
        self._released_t = int(t[-1])
        tm, vm = self._phone.done_upto(int(t[-1]))
        self._out.events.extend(self._front.process_mag(tm, vm))
        self._out.events.extend(fe.events)
        theta = self._front.theta
        for st in fe.steps:
            ps = PendingStep(st)
            self._steps.append(ps)
            if not st.bridged:  # the gyroscope path (tracker/clock.py), at the prior β
                mid = theta.at_time((st.t_start_ns + st.t_end_ns) // 2)
                length = weinberg_length(self.s.beta_prior, st.a_max, st.a_min)
                self.clock.search.add_step(ps.apply_t, st.t_start_ns, st.t_end_ns, length, mid)

    # -- the filter's horizon ------------------------------------------------------------------
    def _horizon(self) -> int:
        """Phone time up to which the filter may process steps and UWB data."""
        open_since = self._front.steps.open_since_ns() if self._front is not None else None
        return schedule.horizon(
            self._finished,
            self._uwb.first_t,
            self._uwb.last_t,
            self._phone.last_seen(),
            self._released_t,
            open_since,
            self.s,
            self._uwb.delay_ns,
        )

    def _run_filter(self) -> None:
        horizon = self._horizon()
        self._interval = None  # the front end has moved on since the last run
        while True:
            if self.clock.floor_tu is not None:
                self._drop_before_clock_floor()
            cands = []
            if self._steps and self._steps[0].apply_t <= horizon:
                cands.append((self._steps[0].apply_t, 1, "step"))
            uwb = self._uwb
            if uwb.fixes:
                tf = int(uwb.fixes[0][0] - self.clock_offset_ns) - self.lag.lag_ns
                if tf <= horizon:
                    cands.append((tf, 0, "fix"))
            if uwb.ranges:
                tr = int(uwb.ranges[0][0] - self.clock_offset_ns)
                if tr <= horizon:
                    cands.append((tr, 0, "range"))
            if not cands:
                break
            t, _, kind = min(cands)
            if kind == "step":
                self._on_step(self._steps.popleft())
            elif kind == "fix":
                tu, x, y, q = uwb.fixes.popleft()
                tp = int(tu - self.clock_offset_ns)  # phone time, the lag not applied
                self.lag.add_fix(tp, x, y)
                self.clock.search.add_fix(tp, x, y)
                self._on_fix(t, x, y, q)
            else:
                self._on_range_epoch(horizon)
            self._evaluate_beta_windows(t)
            self.clock.search.tick(t)
            if self.clock.search.found is not None:
                self._apply_clock_found(t)
                horizon = self._horizon()  # the UWB data's phone times moved
        if self._front is not None and schedule.NEVER < horizon < schedule.END:
            self._front.filter_t = horizon
        self._out.events.extend(self.lag.events)  # lag: 'fix_lag' events
        self.lag.events.clear()
        self._out.events.extend(self.offset.events)  # 'fix_offset' events
        self.offset.events.clear()
        self._out.events.extend(self.fix.events)  # 'fix_noise' and 'fix_corr' events
        self.fix.events.clear()

    # -- prediction ------------------------------------------------------------------------------
    def _theta(self, t: int) -> float:
        return self._front.theta.at_time(t) if self._front is not None else 0.0

    def _imu_covers(self, t0: int, t1: int) -> bool:
        return self._front is not None and self._front.imu_covers(t0, t1)

    def _length(self, ps: PendingStep) -> float:
        if ps.length is None:
            ps.length = weinberg_length(self.beta, ps.raw.a_max, ps.raw.a_min)
        return ps.length

    def _advance_filter(self, f: FilterState, t: int, displacement: bool = True) -> None:
        """Predict filter ``f`` to time t: heading by Θ, position by the pending step's share."""
        ft = f.t
        if ft is None:
            f.t = t
            return
        if t <= ft:
            return
        s = self.s
        dt = (t - ft) / 1e9
        iv = self._interval
        if iv is not None and iv[0] == ft and iv[1] == t:
            # The other filter was just predicted over the same interval (at a fix, at a step).
            _, _, covered, dtheta, moving, stepless = iv
        else:
            covered = self._imu_covers(ft, t)
            dtheta = self._theta(t) - self._theta(ft) if covered else 0.0
            moving, stepless = self._motion_at(t)
            self._interval = (ft, t, covered, dtheta, moving, stepless)
        fused = f is self.fused
        ds = step_update.take_step_share(self._steps, t, fused, self._length) if displacement else 0.0
        if fused and not f.heading_known and self.s.heading_path_init:
            if covered:
                self._path_heading.add_path(ds, self._theta(t) - 0.5 * dtheta)
            else:
                self._path_heading.reset()  # the path has a hole
        if fused and f.heading_known and s.heading_check:
            if covered:
                self._heading_check.add_path(ds, self._theta(t) - 0.5 * dtheta)
            else:
                self._heading_check.reset()
        sigma_ds = step_update.step_sigma(ds, self.fix.q_scale, s)
        handheld = self._mount.mode in mounting.HANDHELD_MODES
        f.turn, turn2 = step_update.turn_share(f.turn, dtheta, dt, s)
        sig_th = step_update.heading_sigma(dt, covered, self.fix.q_scale, s, turn2, handheld)
        if f.heading_known and fused and ds:
            thm = float(f.x[2]) + 0.5 * dtheta
            disp = self.fix.noise.disp
            disp[0] += ds * math.cos(thm)
            disp[1] += ds * math.sin(thm)
        q = step_update.position_noise(
            dt, covered, moving, stepless, f.heading_known, handheld, self.fix.q_scale, s
        )
        directed = fused and self._heading_lost
        course = self._fix_course(t, directed, covered) if fused and ds and not f.heading_known else None
        x_before, P_before = f.x, f.P
        if course is not None:
            mpn = s.motion_position_noise_handheld if handheld else s.motion_position_noise
            f.x, f.P = step_update.predict_along(
                f.x, f.P, ds, dtheta, course[0], course[1], sigma_ds, mpn**2 * dt
            )
        else:
            spread = None
            if fused and ds and covered and not f.heading_known and s.unknown_heading_chord:
                f.chord, f.chord_var, spread = step_update.chord_spread(
                    f.chord, f.chord_var, ds, self._theta(t) - 0.5 * dtheta
                )
            f.x, f.P = step_update.predict(
                f.x, f.P, f.heading_known, ds, dtheta, sigma_ds, sig_th, q, directed, spread
            )
        if fused and self._smooth is not None:
            follows = course is None and (f.heading_known or directed)
            diffused = ds if course is None and not f.heading_known and not directed else None
            self._smooth.predicted(x_before, P_before, f.x, f.P, follows, diffused)
        if fused and f.heading_known and not self._relative:
            if not covered:
                self._in_hole = True
            elif self._in_hole:  # the gyroscope is back: what did the hole leave of the heading?
                self._in_hole = False
                if f.P[2, 2] > s.heading_lost_sigma**2:
                    self._lose_heading(t)
        if fused:  # lag: the PDR path, for the fix-lag estimator (tracker/lag.py)
            thm = float(f.x[2]) - 0.5 * dtheta
            dx, dy = ds * math.cos(thm), ds * math.sin(thm)
            self.lag.add_path(t, dx, dy, f.heading_known)
            self._path_cum = (self._path_cum[0] + dx, self._path_cum[1] + dy)
        f.t = t

    def _fix_course(self, t: int, lost: bool, covered: bool) -> tuple[float, float, int] | None:
        """The direction the last fixes show (:meth:`UwbHistory.course`) for a fused filter whose
        heading is unknown: (rad GF, σ rad, at least ``no_gyro_course_min_sigma``, the fixes' mean
        time ns), or None (keep :func:`step_update.predict`'s diffusion, or the last heading when
        it was lost). Without gyroscope data (``no_gyro_course_*``), or with the heading lost to an
        IMU hole (``lost_heading_from_fixes``) when the fixes give it to within
        ``lost_heading_fix_sigma``."""
        s = self.s
        if lost:
            if not s.lost_heading_from_fixes:
                return None
            limit = s.lost_heading_fix_sigma
        elif covered:
            return None
        else:
            limit = s.no_gyro_course_max_sigma
        c = self._uwb_hist.course(
            t, s.no_gyro_course_window_s, s.no_gyro_course_min_fixes, s.no_gyro_course_max_fixes
        )
        if c is None or c[1] > limit:
            return None
        return c[0], max(c[1], s.no_gyro_course_min_sigma), c[2]

    # -- steps -------------------------------------------------------------------------------------
    def _on_step(self, ps: PendingStep) -> None:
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
        if self._record.add(r.t_start_ns, r.t_end_ns, L, r.found_ns is not None, self.s):
            self._mount_stride(r.t_end_ns)
        self._out.steps.append(step)
        self._out.events.append(TrackerEvent(r.t_end_ns, "step", round(L, 4)))
        self._mag_update(r.t_start_ns, r.t_end_ns)
        if not self._pdr_anchored:
            self.pdr.copy_from(self.fused)
        if not r.bridged:
            self._beta.steps.append((r, 0.5 * (th0 + th1)))
        if not r.bridged:  # an estimated step in an IMU gap is counted, not drawn
            self._emit(self.fused, "fused", "step", L)
            self._emit(self.pdr, "pdr", "step", L)
        beta.close_window(
            self._beta, self._uwb_hist.position, self.fix.noise.known(self.s), self.beta, self.s
        )

    def _mount_stride(self, t: int) -> None:
        """Once per stride: the carrying mode and the phone's rotation in the hand
        (:func:`tracker.mounting.on_stride`, events ``mount``)."""
        if self._front is None:
            return
        f = self.fused
        f.P, events = mounting.on_stride(
            self._mount,
            self._front,
            t,
            self._record.stride.stride_ns,
            float(f.x[2]),
            f.P,
            f.heading_known,
            self.s,
        )
        self._out.events.extend(TrackerEvent(t, "mount", v) for v in events)

    @property
    def mount_mode(self) -> str | None:
        """The carrying mode detected (:func:`tracker.mounting.classify_mount`), None before one."""
        return self._mount.mode

    def _ensure_started(self, t: int) -> None:
        """With no UWB at all, the tracks start at the origin with heading 0 (relative PDR)."""
        if self.fused.ready or self._uwb.queued or self._uwb_hist:
            return
        for f in (self.fused, self.pdr):
            f.x = np.zeros(3)
            f.P = np.diag([self.s.relative_start_var] * 3)
            f.t = t
            f.ready = True
            f.heading_known = True
        self._relative = True

    def _emit(self, f: FilterState, source: str, trigger: str, L: float = float("nan")) -> None:
        if not f.ready or f.t is None:
            return
        # A step is motion, also one found late, after the change to standing still.
        act = MOTION if trigger == "step" else (self._front.activity_at(f.t) if self._front else UNKNOWN)
        heading = float("nan")
        if f.heading_known:
            # θ is the pelvis yaw, which sways at the stride frequency; the person's heading (the
            # walking direction) is its average over the last stride (two steps).
            heading = float(f.x[2])
            if trigger == "step" and self._front is not None and self._record.stride.stride_ns:
                heading = heading_update.walking_heading(
                    heading,
                    self._front.theta,
                    int(f.t),
                    self._record.stride.stride_ns,
                    self._theta(int(f.t)),
                    self.s,
                )
        if self._relative:
            trigger = RELATIVE  # not a position on the site (see Pose)
        pose = f.pose(source, trigger, act, heading, L, self.beta)
        self._out.poses.append(pose)
        if f is self.fused:
            self._fused_drawn_t = int(f.t)
            if self._smooth is not None:
                self._smooth.emitted(pose)

    def _draw_between_steps(self, trigger: str) -> None:
        """The fused pose after a UWB correction, while no step has drawn it for
        ``fused_pose_between_steps_s`` (trigger 'uwb'), or after a re-initialisation (at once)."""
        every = self.s.fused_pose_between_steps_s
        f = self.fused
        if not every or not f.ready or f.t is None:
            return
        last = self._fused_drawn_t
        if trigger == "uwb" and last is not None and f.t - last < every * 1e9:
            return
        self._emit(f, "fused", trigger)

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
        for f in (self.fused, self.pdr):
            if not (f.ready and f.heading_known):
                continue
            u = heading_update.mag_update(f.x, f.P, z, spread, self.s)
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
        act = self._front.activity_at(t) if self._front else UNKNOWN
        self._out.poses.append(Pose(t, x, y, float("nan"), "uwb", act, beta=self.beta, trigger="uwb"))

    def _on_fix(self, t: int, x: float, y: float, q: float) -> None:
        self._emit_uwb(t, x, y)
        sigma = self.fix.sigma * fix_update.quality_factor(q, self.s)
        use_ranges = (
            self.s.uwb_mode == "auto"
            and self._uwb.ranges_seen_t is not None
            and t - self._uwb.ranges_seen_t < self.s.ranges_recent_s * 1e9
        )
        z: tuple[float, float] = (x, y)
        f = self.fused
        if self._relative:
            # UWB arrived after a relative PDR start: the UWB frame takes over.
            self._relative = False
            f.ready = False
            f.heading_known = False
            self._heading_lost = False
            self._pdr_anchored = False
            self._path_heading.reset()
        if not f.ready:
            f.x = np.array([x, y, 0.0])
            f.P = np.diag([sigma**2, sigma**2, np.pi**2])
            f.t = t
            f.ready = True
            f.reset_chord()
            self._uwb_hist.add(t, x, y, sigma)
            self._out.events.append(TrackerEvent(t, "reinit", "init"))
            self._draw_between_steps("init")
            return
        self._advance_filter(f, t)
        self._advance_filter(self.pdr, t)
        if use_ranges:
            self._uwb_hist.add(t, x, y, sigma)
            self._uwb_hist.trim(t)
            return
        if f.heading_known and self.s.heading_check and self._imu_covers(t, t):
            wrong = self._heading_check.add_fix(
                t, x, y, self.fix.sigma, self._theta(t), float(f.x[2]), float(f.P[2, 2])
            )
            if wrong is not None:
                self._reset_heading(t, *wrong)
        self.fix.learn_noise(t, x, y, f.heading_known)  # from what the PDR cannot explain
        if f.heading_known:
            walking = self._walking(t)
            if walking:
                # The pairs' decorrelation: 2τ of the fix errors once learned (0: white); until then,
                # or when it is not learned, the pair's span (taking them for white before it is
                # known made real hand-held walks with errors correlated over 1 s worse: 10 Hz
                # 0.86 → 0.88 of the fixes, worst walk 1.11 → 1.24).
                corr = self.fix.noise.corr
                decorrelation = 2.0 * corr.tau if corr is not None and corr.known else None
                self.offset.add_fix(t, x, y, float(f.x[2]), *self._path_cum, self._theta(t), decorrelation)
            if walking or self.s.fix_offset_standing:
                dx, dy = self.offset.correction(float(f.x[2]))
                z = (x + dx, y + dy)
        else:
            self.offset.break_run()
        accepted = self._position_update(f, t, z, sigma)
        if accepted:
            f.reset_chord()
            self._uwb_hist.add(t, x, y, sigma)
            self._uwb_hist.trim(t)
            if not f.heading_known and self._heading_lost:
                self._heading_from_fix_course(t)
            if not f.heading_known and self.s.heading_path_init:
                self._heading_from_path(t, x, y)
            self._uwb_heading(t)
            self._draw_between_steps("uwb")

    def _drop_before_clock_floor(self) -> None:
        """UWB data from before the time the clock was moved at (see _apply_clock_found)."""
        self._counts["uwb_clock_dropped"] += self._uwb.drop_before(self.clock.floor_tu, self.lag.lag_ns)

    def _apply_clock_found(self, t: int) -> None:
        """The walk showed the fixes ``clock.search.found`` seconds off (:mod:`tracker.clock`): move the
        offset by it. What was learned from the fixes at their wrong times goes (their body-frame
        offset, the fix noise's pairs, the lag), UWB data now before the filter's time is dropped
        (the stretch had its fixes, at the wrong times), and the fused position is loosened to the
        fixes' noise so that the next ones place it (event ``clock_found``: the offset found, s)."""
        d = self.clock.take_found()
        self._uwb.shift(d)
        f = self.fused
        # UWB data now before the filter's time, queued or still to come, is dropped (at the
        # master-clock time it maps to: whatever has arrived yet, the same data goes).
        self.clock.floor_tu = int((f.t if f.t is not None else t) + self.clock_offset_ns)
        self.offset = FixOffset(self.s)
        # A clock found off: what is left of it (a few tenths of a second) is learned as a lag.
        self.lag = FixLag(self.s.replace(fix_lag_learn=self.s.clock_found_learns_lag or self.s.fix_lag_learn))
        self.fix.forget_fixes()
        if f.ready:
            f.x, f.P = fix_update.guard_reinit(f.x, f.P, np.zeros(2), 2.0 * self.fix.sigma, self.s)
        self._out.events.append(TrackerEvent(t, "clock_found", round(self.clock.found_ns / 1e9, 3)))

    def _motion_at(self, t: int) -> tuple[bool, bool]:
        """(moving, stepless) at phone time t (ns): the causal activity, and no step ended within
        ``stepless_motion_s`` before t (so a step says nothing of where the walker goes)."""
        fe = self._front
        if fe is None:
            return False, True
        last = fe.last_step_end_before(t)
        return fe.moving_at(t), last is None or t - last > self.s.stepless_motion_s * 1e9

    def _walking(self, t: int) -> bool:
        """Walking at phone time t (ns), for the fixes' offset: the IMU is there at t (over a gap,
        whether it is must not depend on whether the samples after the gap have arrived yet), and
        the activity is motion or a step ended within ``stepless_motion_s`` (a blip of 'still'
        between two steps does not move the fixes by the whole offset)."""
        if self._front is None:
            return False
        iv = self._interval
        if iv is not None and iv[1] == t:
            # the filters were just predicted to t: [ft, t] covered means t is, and the motion
            # at t is known
            _, _, covered, _, moving, stepless = iv
        else:
            covered = False
            moving, stepless = self._motion_at(t)
        if not (covered or self._imu_covers(t, t)):
            return False
        return moving or not stepless

    def _position_update(self, f: FilterState, t: int, z: tuple[float, float], sigma: float) -> bool:
        """Eq. 12 with one fix and what it teaches (:meth:`FixCorrector.correct`): the events and
        counters of what it did, and the pose drawn at once after a jump. Returns True when the
        fix moved the filter (an update, or the guard's re-weighting or re-initialisation)."""
        fe = self._front
        heading = float(f.x[2])  # before the update: the clock learner's walking direction
        c = self.fix.correct(f, t, z, sigma, f.heading_known and fe is not None and fe.moving_at(t))
        self._out.nis.append(Innovation(t, c.d2, 2, c.accepted))
        action = c.action
        if action == UPDATED:
            self._learn_clock(f, heading, c.res)
            return True
        if action in (REWEIGHT, REINIT):
            # Never worse than the fixes: a consistent run of fixes outside their own noise
            # re-weighted the filter, and as it went on, re-initialised it.
            self._counts["guard"] += 1
            self._counts["reinit"] += action == REINIT
            self._out.events.append(TrackerEvent(t, "guard", action))
            self._draw_between_steps("reinit")  # the jump is seen at once
            return True
        self._counts["uwb_gated"] += 1
        self._out.events.append(TrackerEvent(t, "uwb_gated", round(c.d2, 2)))
        if action == LOCKOUT:
            # Gating must not lock the filter out: consistent fixes that kept being refused.
            self._counts["reinit"] += 1
            self._out.events.append(TrackerEvent(t, "reinit", "uwb_lockout"))
            self._draw_between_steps("reinit")
        return False

    def _learn_clock(self, f: FilterState, heading: float, res: NDArray[np.float64]) -> None:
        """Clock offset: the fix is where the person was e seconds earlier, ν ≈ −v e
        (:func:`tracker.fix_update.clock_offset_step`; heading: θ before the fix's update, rad)."""
        if not self.s.clock_learn_rate:
            return  # off (the default): the offset stays the prior
        if not f.heading_known or self._front is None or not self._front.moving_at(int(f.t or 0)):
            return
        if len(self.beta_learner.samples) < self.s.clock_min_beta_samples:
            return
        speed = self.snapshot_speed()
        if speed < self.s.clock_min_speed:
            return
        self.clock.learn(res, heading, speed)

    def snapshot_speed(self) -> float:
        """Walking speed (m/s): the step lengths of the last ``speed_window_s``."""
        return self._record.speed(self.fused.t, self.s)

    def _heading_from_path(self, t: int, x: float, y: float) -> None:
        """The initial heading from the walk's shape (:mod:`tracker.heading_path`), at an accepted
        fix while the heading is unknown (event ``heading_init``, the same as from the course)."""
        if not self._imu_covers(t, t):
            self._path_heading.reset()
            return
        fit = self._path_heading.add_fix(t, x, y, self.fix.sigma)
        if fit is None:
            return
        psi, sig = fit
        self._init_heading(t, float(ekf.wrap(self._theta(t) + psi)), sig)

    def _heading_from_fix_course(self, t: int) -> None:
        """A heading lost to an IMU hole, back from the direction the last fixes show
        (:meth:`_fix_course`) turned by Θ since their mean time, while walking (dense fixes; event
        ``heading_init``)."""
        c = self._fix_course(t, lost=True, covered=True)
        if c is None or not self._imu_covers(c[2], t):
            return
        if self._front is None or not self._front.moving_at(t):
            return
        z = float(ekf.wrap(c[0] + self._theta(t) - self._theta(c[2])))
        self._init_heading(t, z, c[1])

    def _lose_heading(self, t: int) -> None:
        """An IMU hole left the fused heading's σ above ``heading_lost_sigma`` (judged when the
        gyroscope is back: a phone without one keeps what the fixes taught): it is unknown again
        (:func:`tracker.heading_update.heading_forget`) and re-acquired from the walk as at the
        start; meanwhile the position moves along the last heading (event ``heading_lost``: the σ
        it had, rad)."""
        f = self.fused
        sigma = math.sqrt(float(f.P[2, 2]))
        f.P = heading_update.heading_forget(f.P)
        f.heading_known = False
        f.reset_chord()
        self._heading_lost = True
        self.offset.break_run()
        self._out.events.append(TrackerEvent(t, "heading_lost", round(sigma, 3)))

    def _reset_heading(self, t: int, z: float, sig: float) -> None:
        """The walk's shape puts the known heading far from the filter's
        (:class:`tracker.heading_path.HeadingCheck`): it is set from the walk's shape (z rad, σ
        rad), as at the start (event ``heading_reset``: the change, degrees)."""
        f = self.fused
        change = math.degrees(float(ekf.wrap(z - float(f.x[2]))))
        f.x, f.P = heading_update.heading_init(f.x, f.P, z, sig, self.s)
        self.offset.break_run()
        self._out.events.append(TrackerEvent(t, "heading_reset", round(change, 1)))

    def _init_heading(self, t: int, z: float, sig: float) -> None:
        """Section IV: the fused heading is set (z rad, σ rad), and the PDR track starts from it."""
        f = self.fused
        self._heading_lost = False
        self._heading_check.reset()
        f.x, f.P = heading_update.heading_init(f.x, f.P, z, sig, self.s)
        f.heading_known = True
        f.reset_chord()
        self._path_heading.reset()
        self._out.events.append(TrackerEvent(t, "heading_init", round(z, 4)))
        if not self._pdr_anchored:
            self.pdr.copy_from(f)  # f is ready: its position came first
            self._pdr_anchored = True

    def _uwb_heading(self, t: int) -> None:
        """Eq. 11: the UWB course over a straight stretch as a heading measurement (and the heading
        initialisation, Section IV)."""
        s = self.s
        if self._front is None:
            return
        course = self._course.measure(t, self._front, self._uwb_hist)
        if course is None:
            return
        z, sig, ta = course
        f = self.fused
        m = self._front.mag_heading(ta, t)  # None unless calibrated readings cover [ta, t]
        if m is not None and m[1] < s.mag_gyro_consistency:
            ev = self._mag_shift.add(t, ekf.wrap(z - m[0]))
            if ev is not None:
                self._out.events.append(ev)
        if not f.heading_known:
            self._init_heading(t, z, sig)
            return
        u = heading_update.course_update(f.x, f.P, z, sig, s)
        if u.accepted:
            f.x, f.P = u.x, u.P

    # -- raw ranges --------------------------------------------------------------------------------
    def _on_range_epoch(self, horizon: int) -> None:
        """One epoch of ranges (same master time within range_epoch_s): UWB-only multilateration
        and, in 'auto' mode, one scalar EKF update per anchor."""
        t0u = self._uwb.ranges[0][0]
        epoch = range_update.pop_epoch(self._uwb.ranges, int(self.s.range_epoch_s * 1e9))
        t = int(t0u - self.clock_offset_ns)
        self._uwb.ranges_seen_t = t
        self._counts["ranges"] += len(epoch)
        tag_z = self.site.tag_height_m if self.site is not None else self.s.default_tag_height_m
        anchors = np.array([self._uwb.anchors[a] for _, a, _ in epoch])
        rng = np.array([r for _, _, r in epoch])
        f = self.fused
        if not f.ready:
            if len(epoch) >= self.s.range_min_anchors:
                init = range_update.range_init(anchors, rng, tag_z, self._range.sigma, self.s)
                if init is not None:
                    f.x, f.P = init
                    f.t = t
                    f.ready = True
                    self._out.events.append(TrackerEvent(t, "reinit", "init"))
                    self._draw_between_steps("init")
            return
        if self.s.uwb_mode != "auto":
            return
        self._advance_filter(f, t)
        self._advance_filter(self.pdr, t)
        s = self.s
        rn = self._range
        f.x, f.P, rn.sigma, rn.shadow_bias, gated = range_update.epoch_update(
            f.x, f.P, anchors, rng, tag_z, f.heading_known, rn.sigma, rn.shadow_bias, s
        )
        self._counts["ranges_gated"] += gated
        if gated < len(epoch):
            f.reset_chord()
            self._draw_between_steps("uwb")
        if not self._uwb.fixes and len(epoch) >= self.s.range_min_anchors:
            # No master fixes: the UWB-only track and the UWB history come from multilateration.
            res = multilaterate(anchors, rng, tag_z, x0=f.x[:2])
            if res is not None and res.ok:
                x, y = float(res.xy[0]), float(res.xy[1])
                self._emit_uwb(t, x, y)
                self._uwb_hist.add(t, x, y, max(self._range.sigma, s.range_fix_sigma_min_m))
                self._uwb_hist.trim(t)
                self._uwb_heading(t)

    # -- β (Eq. 5) ---------------------------------------------------------------------------------
    def _evaluate_beta_windows(self, now: int) -> None:
        """β samples from the windows whose end has passed (:func:`tracker.beta.due_samples`)."""
        if not self._beta.closed:
            return
        for tb, sample in beta.due_samples(self._beta, now, self._uwb_hist.position, self.fix.sigma, self.s):
            if self.beta_learner.offer(*sample):
                assert self.beta_learner.beta is not None
                self.beta = self.beta_learner.beta
                self._out.events.append(TrackerEvent(tb, "beta", round(self.beta, 4)))


def run_tracker(
    chunks: Iterable[ImuChunk],
    fixes: UwbFixes | None = None,
    ranges: UwbRanges | None = None,
    site: Site | None = None,
    settings: TrackerSettings | None = None,
    clock_offset_ns: int = 0,
    smooth: bool = False,
) -> TrackerOutput:
    """Run a whole recording through a PersonTracker (offline): IMU chunks (any pieces, or each
    sensor whole: cut on the window grid, :func:`tracker.feeding.imu_pieces`) in time order, UWB
    interleaved by phone-clock time (:func:`tracker.feeding.offline_order`; clock_offset_ns: UWB
    master minus phone, the prior), drained once per window of data
    (:func:`tracker.feeding.feed_windows`). Returns everything it emitted; with ``smooth``, the
    fused poses smoothed as well (:meth:`PersonTracker.smoothed`, source ``smoothed``)."""
    tracker = PersonTracker(settings, site, clock_offset_ns, smooth=smooth)
    out = feed_offline(tracker, chunks, fixes, ranges, clock_offset_ns)
    if smooth:
        out.poses.extend(tracker.smoothed())
    return out


__all__ = ["PersonTracker", "run_tracker", "MOTION", "STILL"]
