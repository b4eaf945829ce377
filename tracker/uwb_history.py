"""The accepted UWB positions of the last seconds: chord ends for the UWB course (Eq. 11) and for
β (Eq. 5), and the UWB rate.

A small state record with its queries; :class:`tracker.person.PersonTracker` adds the fixes it
accepted (phone clock, GF metres) and asks for averaged positions at the ends of a stretch.
"""

from __future__ import annotations

import bisect
import itertools
import math
from collections import deque

import numpy as np
from numpy.typing import NDArray

from tracker.settings import TrackerSettings


class UwbHistory:
    """Accepted UWB positions (phone t ns, x m, y m, σ m), the last ``uwb_history_s``."""

    def __init__(self, settings: TrackerSettings) -> None:
        self.s = settings
        self.points: deque[tuple[int, float, float, float]] = deque()
        # The points' times again, and whether they are in order (then position() searches them;
        # a clock or lag update can make a fix's phone time go back a little).
        self._times: deque[int] = deque()
        self._ordered = True

    def __bool__(self) -> bool:
        return bool(self.points)

    def add(self, t: int, x: float, y: float, sigma: float) -> None:
        """One accepted position: phone time (ns), GF position (m), its σ per axis (m)."""
        if not self.points:
            self._ordered = True
        elif t < self._times[-1]:
            self._ordered = False
        self.points.append((t, x, y, sigma))
        self._times.append(t)

    def trim(self, t: int) -> None:
        """Forget positions older than ``uwb_history_s`` before t (ns)."""
        oldest = t - self.s.uwb_history_s * 1e9
        while self.points and self.points[0][0] < oldest:
            self.points.popleft()
            self._times.popleft()

    def rate(self) -> float:
        """UWB fixes per second (Hz), from the history: ``uwb_rate_default_hz`` until it holds
        ``uwb_rate_min_fixes``, at least ``uwb_rate_min_hz``."""
        h, s = self.points, self.s
        if len(h) < s.uwb_rate_min_fixes:
            return s.uwb_rate_default_hz
        span = (h[-1][0] - h[0][0]) / 1e9
        return max((len(h) - 1) / span, s.uwb_rate_min_hz) if span > 0 else s.uwb_rate_default_hz

    def _between(self, lo: int, hi: int) -> list[tuple[int, float, float, float]]:
        """The points with lo <= t <= hi (ns), oldest first: by two binary searches while the
        points are in time order."""
        if self._ordered:
            i, j = bisect.bisect_left(self._times, lo), bisect.bisect_right(self._times, hi)
            return list(itertools.islice(self.points, i, j))
        return [p for p in self.points if lo <= p[0] <= hi]

    def position(self, t: int) -> tuple[NDArray[np.float64], float, int] | None:
        """The average accepted position around t (ns), within max(``chord_end_halfwidth_s``, one
        fix interval): ((2,) m GF, σ of the mean √(mean σ²/n) m, n). Low-rate UWB: the nearest fix
        within ``uwb_nearest_fix_s``. None when there is none."""
        if not self.points:
            return None
        hw = int(max(self.s.chord_end_halfwidth_s, 1.0 / self.rate()) * 1e9)
        pts = [(x, y, s) for (_, x, y, s) in self._between(t - hw, t + hw)]
        if not pts:
            best = min(self.points, key=lambda h: abs(h[0] - t))
            if abs(best[0] - t) > self.s.uwb_nearest_fix_s * 1e9:
                return None
            pts = [(best[1], best[2], best[3])]
        # Means of a few points in plain floats (numpy's per-call cost would dominate).
        n = len(pts)
        mx = sum(p[0] for p in pts) / n
        my = sum(p[1] for p in pts) / n
        ms2 = sum(p[2] * p[2] for p in pts) / n
        return np.array([mx, my]), math.sqrt(ms2 / n), n

    def course(
        self, t: int, window_s: float, min_fixes: int, max_fixes: int
    ) -> tuple[float, float, int] | None:
        """The walking direction the accepted positions before t (ns) show: the least-squares
        velocity of x(t) and y(t) over the last ``max_fixes`` of them within ``window_s``, as
        (direction rad GF, its σ rad: the velocity's σ across it over the speed, the fixes' mean
        time ns: where that direction is measured). None with fewer than ``min_fixes`` or no
        spread in time."""
        lo = t - int(window_s * 1e9)
        pts = self._between(lo, t)[-max_fixes:]
        n = len(pts)
        if n < min_fixes:
            return None
        # Plain floats: a handful of points, where numpy's per-call cost would dominate.
        ts = [(p[0] - lo) / 1e9 for p in pts]
        tm = sum(p[0] - lo for p in pts) / n / 1e9
        xm = sum(p[1] for p in pts) / n
        ym = sum(p[2] for p in pts) / n
        stt = sum((u - tm) ** 2 for u in ts)
        if stt <= 0.0:
            return None
        vx = sum((u - tm) * (p[1] - xm) for u, p in zip(ts, pts, strict=True)) / stt
        vy = sum((u - tm) * (p[2] - ym) for u, p in zip(ts, pts, strict=True)) / stt
        speed = math.hypot(vx, vy)
        if speed <= 0.0:
            return None
        sigma_v = math.sqrt(sum(p[3] * p[3] for p in pts) / n / stt)  # per axis, of each slope
        return math.atan2(vy, vx), sigma_v / speed, lo + int(tm * 1e9)
