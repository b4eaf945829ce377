"""UWB data as it is fed: checked and queued for the filter (UWB master clock).

Pure checks on each datum (:func:`queue_fixes`, :func:`queue_ranges`), and :class:`UwbIntake`, the
queues of one person with the site they are checked against and the phone-clock times the data
reach; :class:`tracker.person.PersonTracker` keeps one and the counters.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from numpy.typing import NDArray

from tracker.settings import TrackerSettings
from tracker.types import Site, UwbFixes, UwbRanges


def queue_fixes(
    fixes: UwbFixes,
    bounds: tuple[float, float, float, float] | None,
    queue: deque[tuple[int, float, float, float]],
    counts: dict[str, int],
) -> list[int]:
    """Queue master fixes (t ns master clock, x m, y m, quality) that are finite, inside the site's
    ``bounds`` (x0, y0, x1, y1 m, GF; None: anywhere) and not older than the last one queued;
    count the others in ``counts``. Returns the accepted times (ns, master clock)."""
    ok = np.isfinite(fixes.x) & np.isfinite(fixes.y)
    counts["uwb_dropped_nonfinite"] += int((~ok).sum())
    q = np.where(np.isfinite(fixes.quality), fixes.quality, np.nan)
    accepted = []
    # Python numbers (.tolist()): iterating numpy arrays element by element costs more than the checks.
    cols = (fixes.t_ns[ok].tolist(), fixes.x[ok].tolist(), fixes.y[ok].tolist(), q[ok].tolist())
    for t, x, y, qq in zip(*cols, strict=True):
        if bounds is not None:
            x0, y0, x1, y1 = bounds
            if not (x0 <= x <= x1 and y0 <= y <= y1):
                counts["uwb_outside_site"] += 1
                continue
        if queue and t < queue[-1][0]:
            counts["uwb_late"] += 1
            continue
        queue.append((int(t), float(x), float(y), float(qq)))
        accepted.append(int(t))
    return accepted


def queue_ranges(
    ranges: UwbRanges,
    anchors: dict[str, NDArray[np.float64]],
    queue: deque[tuple[int, str, float]],
    counts: dict[str, int],
) -> list[int]:
    """Queue raw ranges (t ns master clock, anchor id, range m) that are finite and non-negative,
    to an anchor in ``anchors`` and not older than the last one queued; count the others.
    Returns the accepted times (ns, master clock)."""
    accepted = []
    t_all, r_all = np.asarray(ranges.t_ns).tolist(), np.asarray(ranges.range_m, dtype=float).tolist()
    for t, a, r in zip(t_all, ranges.anchor, r_all, strict=True):
        if not math.isfinite(r) or r < 0:
            counts["uwb_dropped_nonfinite"] += 1
            continue
        if a not in anchors:
            counts["ranges_unknown_anchor"] += 1
            continue
        if queue and t < queue[-1][0]:
            counts["uwb_late"] += 1
            continue
        queue.append((int(t), str(a), float(r)))
        accepted.append(int(t))
    return accepted


class UwbIntake:
    """The UWB data of one person fed and not yet consumed by the filter.

    ``fixes`` (t ns master clock, x m, y m, quality) and ``ranges`` (t ns master clock, anchor id,
    range m) are queued in time order, checked against the site (its anchors and its bounds, with
    ``site_margin_m``). ``first_t`` and ``last_t`` are the phone-clock times (ns) of the first and
    the newest datum queued, through the clock offset at the time it was fed; ``ranges_seen_t`` the
    phone time of the last epoch of raw ranges the filter consumed.
    """

    def __init__(self, s: TrackerSettings, site: Site | None) -> None:
        self.s = s
        self.fixes: deque[tuple[int, float, float, float]] = deque()
        self.ranges: deque[tuple[int, str, float]] = deque()
        self.first_t: int | None = None
        self.last_t: int | None = None
        self.ranges_seen_t: int | None = None
        self._delays: deque[tuple[int, int]] = deque()  # (phone time fed at, delay ns), delays decreasing
        self.set_site(site)

    def set_site(self, site: Site | None) -> None:
        """Check the data fed from now on against ``site`` (None: any anchor is unknown, any fix inside)."""
        self.anchors = site.anchor_xyz() if site is not None else {}
        self.bounds = site.bounds(self.s.site_margin_m) if site is not None else None

    def add_fixes(
        self, fixes: UwbFixes, offset_ns: float, counts: dict[str, int], phone_seen: int | None = None
    ) -> None:
        """Queue master fixes (:func:`queue_fixes`); offset_ns: UWB master minus phone clock (ns);
        phone_seen: the phone's newest sample fed so far (ns, phone clock; None: none)."""
        accepted = queue_fixes(fixes, self.bounds, self.fixes, counts)
        for t in accepted:
            self._note(t, offset_ns)
        self._note_delay(accepted, offset_ns, phone_seen)

    def add_ranges(
        self, ranges: UwbRanges, offset_ns: float, counts: dict[str, int], phone_seen: int | None = None
    ) -> None:
        """Queue raw ranges (:func:`queue_ranges`); offset_ns: UWB master minus phone clock (ns);
        phone_seen: as :meth:`add_fixes`."""
        accepted = queue_ranges(ranges, self.anchors, self.ranges, counts)
        for t in accepted:
            self._note(t, offset_ns)
        self._note_delay(accepted, offset_ns, phone_seen)

    def _note_delay(self, accepted: list[int], offset_ns: float, phone_seen: int | None) -> None:
        """The data's delay behind the phone: the phone's newest sample minus the batch's first
        datum (phone clock), at most ``uwb_delay_max_s``; :attr:`delay_ns` is the most over the
        last ``uwb_delay_memory_s`` (a monotone queue: a spike, a spool after an outage, is
        forgotten, and the live pose's latency comes back)."""
        if phone_seen is None:
            return
        memory = int(self.s.uwb_delay_memory_s * 1e9)
        q = self._delays
        while q and q[0][0] < phone_seen - memory:
            q.popleft()
        if accepted:
            late = min(phone_seen - int(accepted[0] - offset_ns), int(self.s.uwb_delay_max_s * 1e9))
            if late > 0:
                while q and q[-1][1] <= late:
                    q.pop()
                q.append((phone_seen, late))

    @property
    def delay_ns(self) -> int:
        """How far behind the phone's newest sample the UWB data has arrived (ns: the most over the
        batches fed in the last ``uwb_delay_memory_s`` of phone time, at most ``uwb_delay_max_s``):
        the filter's horizon waits that much for it (schedule.horizon)."""
        return self._delays[0][1] if self._delays else 0

    def _note(self, t_uwb: int, offset_ns: float) -> None:
        t = int(t_uwb - offset_ns)
        if self.first_t is None:
            self.first_t = t
        self.last_t = t if self.last_t is None else max(self.last_t, t)

    @property
    def queued(self) -> bool:
        """Whether fixes or ranges wait for the filter."""
        return bool(self.fixes or self.ranges)

    def shift(self, d_ns: float) -> None:
        """The clock offset moved by d_ns (ns): the data's phone times move by −d_ns."""
        if self.first_t is not None:
            self.first_t = int(self.first_t - d_ns)
        if self.last_t is not None:
            self.last_t = int(self.last_t - d_ns)

    def drop_before(self, floor_tu: int, lag_ns: int) -> int:
        """Drop the fixes whose time less the lag, and the ranges whose time, is before floor_tu
        (ns, master clock). Returns how many were dropped."""
        n = 0
        while self.fixes and self.fixes[0][0] - lag_ns < floor_tu:
            self.fixes.popleft()
            n += 1
        while self.ranges and self.ranges[0][0] < floor_tu:
            self.ranges.popleft()
            n += 1
        return n
