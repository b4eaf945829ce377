"""The phone front end of one person: frames, activity (Eq. 1–2), bias (Eq. 3), steps (Eq. 4).

Turns merged phone samples (acceleration with gravity, angular rate, magnetic field, all phone
frame) into what the tracking filter needs: step events, the gyro heading integral Θ(t) over
every sample, the activity, and magnetometer headings. Processing is vectorised per chunk;
parameters that adapt (k = 3 l, the biases) change only at fixed sample counts of the stream
(``block_samples``), and every filter carries its state, so the output does not depend on how the
stream was cut into chunks.
"""

from __future__ import annotations

import bisect
from array import array
from dataclasses import dataclass, field
from dataclasses import replace as dc_replace

import numpy as np
from numpy.typing import NDArray

from tracker.activity import ActivityDetector
from tracker.bias import StandstillBias
from tracker.frames import (
    GravityLowPass,
    mean,
    project_horizontal,
    reference_axis,
    stack_columns,
    unit_rows,
    vertical,
)
from tracker.magcal import OnlineMagCal
from tracker.settings import TrackerSettings
from tracker.steps import RawStep, StepDetector
from tracker.types import MOTION, STILL, UNKNOWN, TrackerEvent

#: Up to this many samples, :meth:`Series.covers` checks the gaps in Python (fewer calls than numpy).
_COVERS_LOOP_MAX = 32


#: Step ends kept before trimming to Θ's window is tried (amortises the trim; not a parameter).
STEP_ENDS_TRIM_AT = 64


@dataclass
class FrontEndOutput:
    """What one call of :meth:`PdrFrontEnd.process` produced."""

    steps: list[RawStep] = field(default_factory=list)
    events: list[TrackerEvent] = field(default_factory=list)


class History:
    """A bounded time series (t_ns, values) for interpolation by the filter (Θ, up vector).

    Amortised appends into a buffer that is compacted when full; keeps at least ``keep_ns``.
    gap_ns: the gap the filter asks :meth:`covers` about most (ns); the series keeps the times
    where such gaps start, so that the question costs two binary searches (None: not kept).
    """

    def __init__(self, width: int, keep_ns: int, gap_ns: int | None = None, hot: bool = False) -> None:
        self._t = np.zeros(1024, dtype=np.int64)
        self._v = np.zeros((1024, width))
        self._n = 0
        self.keep_ns = keep_ns
        # The times again for the scalar lookups (bisect on a Python sequence is several times
        # cheaper than numpy's searchsorted on one Python int): a list where the filter looks up
        # at every prediction (``hot``: Θ), else an int64 array (8 B a sample against ~40 B; the
        # lists were half of a tracker's memory, ~0.8 MiB, at 1 000 persons 0.8 GiB).
        self._tl: list[int] | array[int] = [] if hot else array("q")
        # Scalar lookups of column 0 since the last append (the filter asks for Θ at the same
        # times for its two tracks): t -> value.
        self._memo: dict[int | float, float] = {}
        self.gap_ns = gap_ns
        # Times of the samples followed by a gap longer than gap_ns (increasing).
        self._gap_starts: list[int] = []

    @property
    def t(self) -> NDArray[np.int64]:
        return self._t[: self._n]

    @property
    def v(self) -> NDArray[np.float64]:
        return self._v[: self._n]

    def append(self, t: NDArray[np.int64], v: NDArray[np.float64], floor_ns: int | None = None) -> None:
        """Add samples (times increasing, after the last). floor_ns: the time up to which the
        consumer has used the series (None: unknown); nothing newer than keep_ns before it, or
        before the new samples, is dropped."""
        m = len(t)
        if m == 0:
            return
        if self._n + m > len(self._t):
            # Compact: drop what is older than keep_ns before the consumer's time and the new
            # samples, then grow if still needed. (Not before the newest sample: the filter may
            # be a long chunk behind the front end, and what it finds must not depend on how the
            # data was chunked or when it was drained.)
            ref = int(t[0]) if floor_ns is None else min(int(t[0]), floor_ns)
            cut = int(np.searchsorted(self._t[: self._n], ref - self.keep_ns))
            keep = self._n - cut
            size = max(len(self._t), (3 * (keep + m)) // 2)  # compacted again after keep / 2 more
            nt = np.zeros(size, dtype=np.int64)
            nv = np.zeros((size, self._v.shape[1]))
            nt[:keep] = self._t[cut : self._n]
            nv[:keep] = self._v[cut : self._n]
            self._t, self._v, self._n = nt, nv, keep
            del self._tl[:cut]
            if self._tl:
                del self._gap_starts[: bisect.bisect_left(self._gap_starts, self._tl[0])]
        if self.gap_ns is not None:
            tt = np.concatenate([self._t[self._n - 1 : self._n], t])  # with the last one before
            self._gap_starts.extend(tt[:-1][np.diff(tt) > self.gap_ns].tolist())
        self._t[self._n : self._n + m] = t
        if isinstance(self._tl, list):
            self._tl.extend(t.tolist())
        else:
            self._tl.frombytes(np.ascontiguousarray(t, dtype=np.int64).tobytes())
        self._memo.clear()
        self._v[self._n : self._n + m] = v.reshape(m, -1)
        self._n += m

    def index(self, t: int) -> int:
        """``np.searchsorted(self.t, t)``: the first sample at or after t (ns), by bisect."""
        return bisect.bisect_left(self._tl, t)

    @property
    def last_t(self) -> int | None:
        return int(self._t[self._n - 1]) if self._n else None

    def covers(self, t0: int, t1: int, slack_ns: int, max_gap_ns: int | None = None) -> bool:
        """Whether the series spans [t0, t1 − slack_ns] (ns): it starts at or before t0, its last
        sample is at most ``slack_ns`` before t1 and, with ``max_gap_ns``, no two samples in
        between are farther apart than that, and t1 is not past the last sample. Without the
        last two tests an interval over a gap would count as covered or not depending on whether
        the samples after the gap had arrived yet (a time past the last sample may be the start
        of a gap: the tracker takes UWB alone while the phone is silent), and the same recording
        would track differently live and offline."""
        tl = self._tl
        if not (bool(tl) and tl[0] <= t0 and t1 <= tl[-1] + slack_ns):
            return False
        if max_gap_ns is None:
            return True
        if t1 > tl[-1]:
            return False
        if max_gap_ns == self.gap_ns and not self._gap_starts:
            return True
        i = max(bisect.bisect_right(tl, t0) - 1, 0)  # the last sample at or before t0
        j = min(bisect.bisect_left(tl, t1), len(tl) - 1)  # the first at or after t1 (or the last)
        if max_gap_ns == self.gap_ns:
            # A gap starts at some k in [i, j) iff a gap start time lies in [t_i, t_j) (a gap's
            # first sample is earlier than the next one, so times and indices order alike).
            g = self._gap_starts
            return bisect.bisect_left(g, tl[i]) == bisect.bisect_left(g, tl[j])
        if j - i <= _COVERS_LOOP_MAX:  # a prediction's span: a few samples, faster in Python
            return all(tl[k + 1] - tl[k] <= max_gap_ns for k in range(i, j))
        return int(np.diff(self._t[i : j + 1]).max()) <= max_gap_ns

    def _at_scalar(self, t: float, col: int) -> float:
        """:meth:`at` of one time (ns) in a non-empty series."""
        tl, vv, n = self._tl, self._v, self._n
        i = bisect.bisect_left(tl, t)
        if i <= 0:
            return float(vv[0, col])
        if i >= n:
            return float(vv[n - 1, col])
        t0, t1 = tl[i - 1], tl[i]
        v0, v1 = float(vv[i - 1, col]), float(vv[i, col])
        w = (float(t) - t0) / (t1 - t0) if t1 > t0 else 0.0
        return v0 + w * (v1 - v0)

    def at(self, t: float | NDArray[np.float64], col: int = 0) -> NDArray[np.float64] | float:
        """Linear interpolation of column ``col`` (held constant outside the span)."""
        n = self._n
        scalar = isinstance(t, (int, float, np.integer, np.floating))
        if n == 0:
            return 0.0 if scalar else np.zeros_like(np.asarray(t, dtype=float))
        if scalar:
            # Scalar: a binary search, no array conversion (the filter asks per step and per fix).
            return self.at_time(t) if col == 0 else self._at_scalar(t, col)  # type: ignore[arg-type]
        return self.at_rows(np.asarray(t), (col,))[..., 0]

    def at_time(self, t: int) -> float:
        """:meth:`at` of column 0 at one time t (ns), remembered until the next append (the
        filter asks for Θ at the same times for its two tracks)."""
        v = self._memo.get(t)
        if v is None:
            v = self._memo[t] = self._at_scalar(t, 0) if self._n else 0.0
        return v

    def at_rows(
        self, t: NDArray[np.int64] | NDArray[np.float64], cols: tuple[int, ...]
    ) -> NDArray[np.float64]:
        """:meth:`at` of the times t (any shape, ns) for several columns: (*t.shape, len(cols)).

        np.interp on the stretch of the series that brackets t (the same numbers as on all of it,
        without converting up to a minute of history per call)."""
        n = self._n
        t = np.asarray(t)
        if n == 0:
            return np.zeros((*t.shape, len(cols)))
        tt = self._t[:n]
        base = tt[0]
        if t.size:
            j0 = max(int(tt.searchsorted(t.min())) - 1, 0)
            j1 = min(int(tt.searchsorted(t.max(), side="right")) + 1, n)
        else:
            j0, j1 = 0, n
        x = (t - base).astype(np.float64)
        xp = (tt[j0:j1] - base).astype(np.float64)
        cols_at = [np.interp(x, xp, self._v[j0:j1, c]) for c in cols]
        return stack_columns(*cols_at) if t.ndim == 1 else np.stack(cols_at, axis=-1)


#: Runs without gyroscope data kept before the oldest are trimmed (older than Θ's window).
NO_GYRO_TRIM_AT = 64


class PdrFrontEnd:
    """Online Section III processing of one phone.

    settings: thresholds; rate_hz: nominal accelerometer rate (estimated by the caller from the
    first samples).
    """

    def __init__(self, settings: TrackerSettings, rate_hz: float) -> None:
        s = settings
        self.s = s
        self.rate_hz = rate_hz
        self.gravity = GravityLowPass(s.gravity_tau_s, rate_hz)
        self.k_max = int(np.ceil(s.window_steps * s.max_step_s * rate_hz)) + 1
        self.activity = ActivityDetector(
            s.still_acc_var, s.still_gyro_var, s.activity_rule, self.k_max, s.still_acc_walk_factor
        )
        self.bias = StandstillBias(
            int(s.bias_min_still_s * rate_hz),
            s.max_gyro_bias,
            rate_hz,
            s.gyro_bias_prior_sigma,
            s.gyro_bias_wander_rad,
            s.gyro_bias_gate_chi2,
        )
        self.steps = StepDetector(rate_hz, s)
        self.magcal = OnlineMagCal(s.magcal)
        self.k = int(round(s.window_steps * self.steps.l))
        self.theta = History(
            1, int(60e9), int(s.imu_gap_s * 1e9), hot=True
        )  # gyro heading integral Θ(t), rad
        self.up = History(3, int(60e9))  # unit vertical in the phone frame
        self.acc = History(3, int(10e9))  # specific force, phone frame (m/s²), for the mounting
        self.gyro = History(3, int(10e9))  # bias-corrected rate, phone frame (rad/s)
        self.mag = History(3, int(30e9))  # magnetometer: [phi (rad, unwrapped NaN-free), valid, ok]
        self._mag_axis: int | None = None
        self._theta_last = 0.0
        # Runs of samples without gyroscope data (no gyroscope at all, or its gaps): first and
        # last sample time (ns) of each, in order; Θ does not turn over them (see gyro_missing).
        self._nogyro_t0: list[int] = []
        self._nogyro_t1: list[int] = []
        self._t_last: int | None = None
        self._n = 0  # samples processed (absolute index, for block boundaries)
        # Phone time up to which the filter has consumed steps and fixes (its horizon; None: not
        # yet): the histories keep their windows from here, however far ahead the samples are.
        self.filter_t: int | None = None
        self._floor: int | None = None
        self.moving = False
        self.activity_label = UNKNOWN
        self.last_step_end_ns: int | None = None
        self._act_t: list[int] = []  # times where the (causal) activity changed ...
        self._act_v: list[bool] = []  # ... and the new state (True: moving)
        self._act_start: tuple[int, bool] | None = None  # the first sample's time and state
        self._step_ends: list[int] = []  # end times of the steps found
        self._gap_end_ns: int | None = None  # first sample after the last IMU gap
        self._bridge: tuple[int | None, int] | None = None  # (last step end, gap end) to bridge
        self._recent_steps: list[RawStep] = []
        self._still_run_start: int | None = None
        self.counters = {"imu_samples": 0, "imu_gaps": 0, "mag_samples": 0, "mag_rejected": 0}
        self._interp_gap_ns = int(s.max_interp_gap_s * 1e9)
        self._imu_gap_ns = int(s.imu_gap_s * 1e9)

    def _history_floor(self, first_t: int) -> int:
        """The time from which the histories keep their windows for a release starting at
        ``first_t`` (ns): the filter's time, or the release's start if the filter has not reached
        it (it has not consumed the release yet, however long the release is)."""
        return first_t if self.filter_t is None else min(self.filter_t, first_t)

    # -- accelerometer + gyroscope ---------------------------------------------------------------
    def process(
        self, t: NDArray[np.int64], acc: NDArray[np.float64], gyro: NDArray[np.float64]
    ) -> FrontEndOutput:
        """Process merged samples.

        t: (N,) ns phone clock, increasing; acc: (N, 3) m/s² phone frame, gravity included;
        gyro: (N, 3) rad/s phone frame (NaN rows where no gyroscope sample was near).
        """
        out = FrontEndOutput()
        if len(t) == 0:
            return out
        # Split at IMU gaps (the filters restart) and at block boundaries (parameters adapt).
        gap_ns = int(self.s.imu_gap_s * 1e9)
        prev = self._t_last if self._t_last is not None else int(t[0])
        dt_all = np.diff(np.concatenate([[prev], t]))
        gaps = np.flatnonzero(dt_all > gap_ns)
        B = self.s.block_samples
        first_boundary = (B - self._n % B) % B
        blocks = np.arange(first_boundary if first_boundary else B, len(t), B)
        gap_at = set(gaps.tolist())
        self._floor = self._history_floor(int(t[0]))
        cuts = sorted({0, len(t), *gap_at, *blocks.tolist()})  # np.unique of them, in Python ints
        for lo, hi in zip(cuts[:-1], cuts[1:], strict=True):
            if lo in gap_at:
                self._gap(int(t[lo]), float(dt_all[lo]) / 1e9, out)
            self._segment(t[lo:hi], acc[lo:hi], gyro[lo:hi], out)
            if self._n % B == 0:
                self._block_boundary(int(t[hi - 1]), out)
        return out

    def _gap(self, t_ns: int, seconds: float, out: FrontEndOutput) -> None:
        self.counters["imu_gaps"] += 1
        self._gap_end_ns = t_ns
        # Walking into a gap: if walking goes on after it, the steps inside are bridged.
        self._bridge = (self.last_step_end_ns, t_ns) if self.moving and self._recent_steps else None
        out.events.append(TrackerEvent(t_ns, "gap", round(seconds, 3)))
        self.steps.reset()
        self.activity.reset(hold=self.moving)
        self._t_last = None

    def _segment(
        self, t: NDArray[np.int64], acc: NDArray[np.float64], gyro: NDArray[np.float64], out: FrontEndOutput
    ) -> None:
        n = len(t)
        self._n += n
        self.counters["imu_samples"] += n
        g_lp = self.gravity(acc)
        up = unit_rows(g_lp)
        # Eq. 3: gravity (with the accelerometer bias along the vertical) is a bias measured at rest.
        if self.bias.gravity is not None:
            g_mag = float(np.linalg.norm(self.bias.gravity))
            a_v = vertical(acc, up) - g_mag
        else:
            a_v = vertical(acc, up) - np.sqrt(np.add.reduce(g_lp * g_lp, axis=1))  # np.linalg.norm
        gyro_c = gyro - self.bias.gyro
        nan = np.isnan(gyro_c)
        gyro_0 = np.where(nan, 0.0, gyro_c)  # rows without gyroscope data: 0
        if nan.any():
            self._note_no_gyro(t, nan.any(axis=1))
        w_v = vertical(gyro_0, up)
        # Θ: the gyro heading, integrated over every sample (turns while standing are kept).
        prev = self._t_last if self._t_last is not None else int(t[0])
        dt = np.diff(np.concatenate([[prev], t])).astype(np.float64) / 1e9
        dt = np.minimum(np.maximum(dt, 0.0), self.s.max_interp_gap_s)  # np.clip's numbers
        # Summed on from the last value (np.cumsum adds in sequence): the same bits in any chunking.
        theta = np.cumsum(np.concatenate([[self._theta_last], w_v * dt]))[1:]
        self._theta_last = float(theta[-1])
        self._t_last = int(t[-1])
        floor = self._floor
        self.theta.append(t, theta, floor)
        self.up.append(t, up, floor)
        self.acc.append(t, acc, floor)
        self.gyro.append(t, gyro_0, floor)
        moving, _, _ = self.activity.classify(acc, gyro_c, self.k)
        # Eq. 3 only where the phone is at rest: standing still and not turning (a turn in place
        # is "still" for the activity, but its rate is no bias; a hand's wobble averages out).
        quiet = ~moving & ~(self.activity.last_turn_rate > self.s.max_gyro_bias)
        self.bias.add(acc, gyro, quiet)
        if self.activity_label == UNKNOWN:
            self.activity_label = MOTION if bool(moving[0]) else STILL
            out.events.append(TrackerEvent(int(t[0]), "activity", self.activity_label))
            self.moving = bool(moving[0])
            self._act_start = (int(t[0]), self.moving)
        # Steps in pieces between activity changes, so that the post-processing at a change
        # happens at that sample whatever the chunking.
        changes = set(np.flatnonzero(moving != np.concatenate([[self.moving], moving[:-1]])).tolist())
        bounds = sorted({0, n, *changes})
        for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
            if lo in changes:
                self._activity_change(int(t[lo]), bool(moving[lo]), out)
            steps = self.steps.process(t[lo:hi], a_v[lo:hi], moving[lo:hi])
            if steps and self._bridge is not None:
                steps = self._bridge_gap(steps[0]) + steps
            for st in steps:
                if st.found_ns is None:
                    self._recent_steps = (self._recent_steps + [st])[-4:]
                self.last_step_end_ns = st.t_end_ns
                # Known from their end, or (estimated ones) from when they were found.
                self._step_ends.append(st.t_end_ns if st.found_ns is None else st.found_ns)
            self._trim_step_ends()
            out.steps.extend(steps)
        self.moving = bool(moving[-1])

    def _note_no_gyro(self, t: NDArray[np.int64], missing: NDArray[np.bool_]) -> None:
        """Record the runs of rows of t without gyroscope data; a run that goes on from the last
        segment's last row extends that run (so any chunking gives the same runs)."""
        edges = np.flatnonzero(np.diff(np.concatenate([[False], missing, [False]]).astype(np.int8)))
        t0s, t1s = self._nogyro_t0, self._nogyro_t1
        prev = self._t_last  # set by the caller after this: still the last segment's last row
        for a, b in zip(edges[0::2].tolist(), edges[1::2].tolist(), strict=True):
            if a == 0 and t1s and prev is not None and t1s[-1] == prev:
                t1s[-1] = int(t[b - 1])
            else:
                t0s.append(int(t[a]))
                t1s.append(int(t[b - 1]))
        if len(t0s) > NO_GYRO_TRIM_AT and self._floor is not None:
            cut = bisect.bisect_left(t1s, self._floor - self.theta.keep_ns)
            del t0s[:cut], t1s[:cut]

    def gyro_missing(self, t0: int, t1: int) -> bool:
        """Whether a sample in [t0, t1] (ns) had no gyroscope data: Θ does not say how the phone
        turned then (a phone without a gyroscope, or a gap in its stream), however well the
        accelerometer covers the interval."""
        i = bisect.bisect_left(self._nogyro_t1, t0)  # the first run ending at or after t0
        return i < len(self._nogyro_t0) and self._nogyro_t0[i] <= t1

    def imu_covers(self, t0: int, t1: int) -> bool:
        """Whether the IMU says how the phone turned over [t0, t1] (ns): Θ covers it (samples
        within ``max_interp_gap_s`` of both ends, no gap over ``imu_gap_s`` between) and every
        sample in it had gyroscope data (:meth:`gyro_missing`)."""
        return self.theta.covers(t0, t1, self._interp_gap_ns, self._imu_gap_ns) and not self.gyro_missing(
            t0, t1
        )

    def _activity_change(self, t_i: int, now_moving: bool, out: FrontEndOutput) -> None:
        """An activity change at t_i, with the post-processing of Section III.C: a change to
        standing still looks at the last lobes again and is dated back to the end of the last step
        (the window needed k samples to see it)."""
        self._act_t.append(t_i)
        self._act_v.append(now_moving)
        if now_moving:
            label_t = t_i
            self.activity_label = MOTION
        else:
            window_ns = int(self.k / self.rate_hz * 1e9)
            label_t = t_i - window_ns
            if self._gap_end_ns is not None:
                label_t = max(label_t, self._gap_end_ns)  # not back across a gap
            if self.last_step_end_ns is not None:
                label_t = max(label_t, self.last_step_end_ns)
            label_t = min(label_t, t_i)
            self.activity_label = STILL
            late = [dc_replace(st, found_ns=t_i) for st in self.steps.restart_reference()]
            if late:
                out.steps.extend(late)
                # Known only from when they were found (t_i), whatever the chunking.
                self._step_ends.extend(t_i for _ in late)
                self._trim_step_ends()
                self.last_step_end_ns = late[-1].t_end_ns
                label_t = max(label_t, late[-1].t_end_ns)
        self.moving = now_moving
        out.events.append(TrackerEvent(label_t, "activity", MOTION if now_moving else STILL))

    def _bridge_gap(self, first: RawStep) -> list[RawStep]:
        """Steps inside an IMU gap the person walked through: the walk before the gap and the first
        step after it are known; the span between them is filled with steps of the recent cadence
        and amplitude (an estimate: found when the first step after the gap is)."""
        last_end, gap_end = self._bridge  # type: ignore[misc]
        self._bridge = None
        recent = self._recent_steps
        if last_end is None or not recent:
            return []
        dur = float(np.mean([r.t_end_ns - r.t_start_ns for r in recent]))
        span = first.t_start_ns - last_end
        if first.t_start_ns - gap_end > 2 * dur or span < 0.5 * dur:
            return []  # walking did not simply go on through the gap
        n = int(round(span / dur))
        if n < 1:
            return []
        a_max = float(np.mean([r.a_max for r in recent]))
        a_min = float(np.mean([r.a_min for r in recent]))
        edges = np.linspace(last_end, first.t_start_ns, n + 1).astype(np.int64)
        self.counters["gap_steps"] = self.counters.get("gap_steps", 0) + n
        return [
            RawStep(
                int(a),
                int(b),
                a_max,
                a_min,
                int(round((b - a) / 1e9 * self.rate_hz)),
                found_ns=first.t_end_ns,
                bridged=True,
            )
            for a, b in zip(edges[:-1], edges[1:], strict=True)
        ]

    def activity_at(self, t_ns: int) -> str:
        """The causal activity label at time t_ns (:data:`MOTION`, :data:`STILL`, or
        :data:`UNKNOWN` before the first sample): what the front end knew then, not now, so that a
        pose's label does not depend on how far the samples have been processed."""
        if self._act_start is None or t_ns < self._act_start[0]:
            return UNKNOWN
        i = bisect.bisect_right(self._act_t, t_ns)
        return MOTION if (self._act_v[i - 1] if i else self._act_start[1]) else STILL

    def moving_at(self, t_ns: int) -> bool:
        """The causal activity (Eq. 1) at time t_ns: True while moving."""
        i = bisect.bisect_right(self._act_t, t_ns)
        return self._act_v[i - 1] if i else False

    def _trim_step_ends(self) -> None:
        """Forget step ends older than Θ's window before the filter's time (or the newest end,
        if earlier), keeping the last one before it (the filter asks about times within seconds
        of its data; a long-running server's tracker must not grow by a step a second). Not
        before the newest end alone: a long chunk puts it far ahead of the filter."""
        e = self._step_ends
        if len(e) > STEP_ENDS_TRIM_AT:
            ref = e[-1] if self._floor is None else min(e[-1], self._floor)
            cut = bisect.bisect_left(e, ref - self.theta.keep_ns)
            if cut > 1:
                del e[: cut - 1]

    def steps_between(self, t0: int, t1: int) -> int:
        """How many steps ended in (t0, t1] (ns), as :meth:`last_step_end_before` knows them."""
        e = self._step_ends
        return bisect.bisect_right(e, t1) - bisect.bisect_right(e, t0)

    def last_step_end_before(self, t_ns: int) -> int | None:
        """End time of the last step that ended at or before t_ns."""
        i = bisect.bisect_right(self._step_ends, t_ns)
        return self._step_ends[i - 1] if i else None

    def _block_boundary(self, t_ns: int, out: FrontEndOutput) -> None:
        """Adapt k = 3 l (Eq. 2) and the biases (Eq. 3) at a fixed sample count."""
        k = int(round(self.s.window_steps * self.steps.l))
        if k != self.k:
            self.k = k
            out.events.append(TrackerEvent(t_ns, "samples_per_step", round(self.steps.l, 2)))
        old_gyro = self.bias.gyro.copy()
        if self.bias.update():
            if self.bias.gravity is not None:
                out.events.append(
                    TrackerEvent(t_ns, "acc_bias", round(float(np.linalg.norm(self.bias.gravity)), 4))
                )
            if not np.array_equal(old_gyro, self.bias.gyro):
                out.events.append(
                    TrackerEvent(t_ns, "gyro_bias", round(float(np.linalg.norm(self.bias.gyro)), 5))
                )

    # -- magnetometer ----------------------------------------------------------------------------
    def process_mag(self, t: NDArray[np.int64], mag: NDArray[np.float64]) -> list[TrackerEvent]:
        """Section III.D: horizontal field, online calibration, Eq. 7 heading of the phone.

        t: (N,) ns; mag: (N, 3) µT phone frame, all at times the accelerometer already covers.
        """
        if len(t) == 0 or self.up.last_t is None:
            return []
        self.counters["mag_samples"] += len(t)
        up = self.up.at_rows(t, (0, 1, 2))
        up = unit_rows(up)
        if self._mag_axis is None:
            self._mag_axis = reference_axis(up[0])
        h = project_horizontal(mag, up, self._mag_axis)
        yaw = np.asarray(self.theta.at(t), dtype=float)
        phi, valid = self.magcal.add_apply(t, h, yaw)
        self.counters["mag_rejected"] += int(np.count_nonzero(np.isfinite(phi) & ~valid))
        self.mag.append(
            t,
            stack_columns(np.where(np.isnan(phi), 0.0, phi), valid.astype(float), yaw),
            self._history_floor(int(t[0])),
        )
        return [TrackerEvent(int(tt), "magcal", what) for tt, what in self.magcal.drain_events()]

    def mag_heading(self, t0: int, t1: int) -> tuple[float, float] | None:
        """The phone's magnetic yaw at t1 from the readings in [t0, t1], each carried to t1 by the
        gyro (φ_i + Θ(t1) − Θ(t_i)), circular mean; returns (yaw, circular spread) or None."""
        if len(self.mag.t) == 0:
            return None  # (readings taken before the calibration was stable are not valid)
        i0, i1 = self.mag.index(t0), self.mag.index(t1 + 1)
        if i1 - i0 < 3:
            return None
        v = self.mag.v[i0:i1]
        ok = v[:, 1] > 0.5
        if np.count_nonzero(ok) < max(3, 0.6 * (i1 - i0)):
            return None
        th1 = self.theta.at_time(t1)
        ang = v[ok, 0] + (th1 - v[ok, 2])
        c, s = mean(np.cos(ang)), mean(np.sin(ang))
        r = float(np.hypot(c, s))
        spread = float(np.sqrt(max(-2.0 * np.log(max(r, 1e-9)), 0.0)))
        return float(np.arctan2(s, c)), spread
