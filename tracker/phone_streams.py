"""The phone's sensor streams merged on the accelerometer's time line (Section III, input).

Each sensor arrives in its own chunks (any size, possibly in separate messages); samples are
buffered per sensor and released in time order once every active stream has passed them, the
gyroscope and gravity interpolated onto the accelerometer's times. :class:`PhoneStreams` is the
buffering state of :class:`tracker.person.PersonTracker`; it holds no filter state.
Times: phone clock (ns); values: (N, 3) in the phone frame (m/s², rad/s, µT).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from tracker.settings import TrackerSettings

_INT64_MIN = int(np.iinfo(np.int64).min)


class SensorStream:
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
        floor = self.last_t if self.last_t is not None else _INT64_MIN
        if not (t[0] > floor and (len(t) == 1 or bool((t[1:] > t[:-1]).all()))):
            # Keep only samples strictly after the last one (a stream going backwards is refused).
            run_max = np.maximum.accumulate(np.concatenate([[floor], t]))[:-1]
            fwd = t > run_max
            back = int((~fwd).sum())
            t, v = t[fwd], v[fwd]
        if len(t):
            self.t = np.concatenate([self.t, t])
            self.v = np.concatenate([self.v, v])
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


def interp_rows(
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
    left = ts[np.maximum(j - 1, 0)]  # 0 <= j <= len(ts)
    right = ts[np.minimum(j, len(ts) - 1)]
    near = np.minimum(np.abs(t - left), np.abs(right - t))
    out[near > max_gap_ns] = np.nan
    return out


class PhoneStreams:
    """The buffered streams of one phone and the rule that releases them.

    settings: ``sensor_absent_s`` (how long to wait for a stream not yet seen or stopped),
    ``start_samples``, ``gravity_interp_gap_s``, ``max_interp_gap_s``.
    """

    def __init__(self, settings: TrackerSettings) -> None:
        self.s = settings
        self.streams = {
            "totalacceleration": SensorStream(zero_is_invalid=True),
            "accelerometer": SensorStream(),
            "gravity": SensorStream(zero_is_invalid=True),
            "gyroscope": SensorStream(),
            "magnetometer": SensorStream(),
        }
        self.first_t: int | None = None  # the first sample of any stream

    def add(self, sensor: str, t: NDArray[np.int64], v: NDArray[np.float64]) -> tuple[int, int]:
        """Buffer samples of one sensor; returns (dropped non-finite or all-zero, dropped backwards)."""
        return self.streams[sensor].add(t, v)

    def last_seen(self) -> int | None:
        """The newest sample time of any stream (ns), None before any."""
        seen = [st.last_t for st in self.streams.values() if st.last_t is not None]
        return max(seen) if seen else None

    def acc_source(self) -> str | None:
        """The specific-force stream: 'totalacceleration', or 'accelerometer' (user acceleration)
        plus 'gravity'; None until one is seen."""
        if self.streams["totalacceleration"].last_t is not None:
            return "totalacceleration"
        if self.streams["accelerometer"].last_t is not None and self.streams["gravity"].last_t is not None:
            return "accelerometer"
        return None

    def release(self, finished: bool, started: bool) -> tuple[NDArray[np.int64], NDArray[np.float64]] | None:
        """Take the specific-force samples every active stream has passed: (t (N,) ns, acc (N, 3)
        m/s² phone frame, gravity included), or None when nothing can be released yet.

        finished: end of data (release everything); started: the front end exists (else wait for
        ``start_samples``, which give the rate and the initial gravity).
        """
        src = self.acc_source()
        if src is None:
            return None
        streams = self.streams
        needed = [src] + (["gravity"] if src == "accelerometer" else [])
        latest = max(s.last_t for s in streams.values() if s.last_t is not None)
        absent_ns = int(self.s.sensor_absent_s * 1e9)
        if self.first_t is None:
            self.first_t = min(s.t[0] for s in streams.values() if len(s.t))
        if finished:
            upto = np.iinfo(np.int64).max
        else:
            upto = min(streams[n].last_t for n in needed)
            for name in ("gyroscope", "magnetometer"):
                last = streams[name].last_t
                if last is None:
                    # Not seen yet: it may still come (sensors arrive in separate messages);
                    # wait for it up to sensor_absent_s of data from the first sample.
                    if latest < self.first_t + absent_ns:
                        return None
                elif last >= latest - absent_ns:
                    upto = min(upto, last)
        if (
            not started
            and not finished
            and int(np.searchsorted(streams[src].t, upto, side="right")) < self.s.start_samples
        ):
            return None  # the first samples give the rate and the initial gravity
        t, acc = streams[src].take(upto)
        if src == "accelerometer" and len(t):
            g = streams["gravity"]
            grav = interp_rows(t, g.t, g.v, int(self.s.gravity_interp_gap_s * 1e9))
            acc = acc + np.nan_to_num(grav, nan=0.0)
            ok = np.isfinite(grav).all(axis=1)
            t, acc = t[ok], acc[ok]
        if len(t) == 0:
            return None
        return t, acc

    def gyro_at(self, t: NDArray[np.int64]) -> NDArray[np.float64]:
        """The gyroscope (rad/s, phone frame) interpolated onto t; NaN rows where it is missing."""
        gs = self.streams["gyroscope"]
        return interp_rows(t, gs.t, gs.v, int(self.s.max_interp_gap_s * 1e9))

    def done_upto(self, t_last: int) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """After the samples up to t_last (ns) are processed: trim the interpolated streams, and
        take the magnetometer samples up to it (t ns, (M, 3) µT)."""
        max_gap = int(self.s.max_interp_gap_s * 1e9)
        for name in ("gyroscope", "gravity"):
            self.streams[name].trim_before(t_last - max_gap)
        return self.streams["magnetometer"].take(t_last)


def imu_rate(t: NDArray[np.int64], s: TrackerSettings) -> float:
    """The IMU rate (Hz) from the first ``start_samples`` times (ns): 1 / median interval,
    bounded to [``imu_rate_min_hz``, ``imu_rate_max_hz``] (``imu_rate_default_hz`` if none)."""
    dt = np.diff(t[: s.start_samples])
    dt = dt[dt > 0]
    rate = 1e9 / float(np.median(dt)) if len(dt) else s.imu_rate_default_hz
    return float(np.clip(rate, s.imu_rate_min_hz, s.imu_rate_max_hz))
