"""UWB data as it is fed: checked and queued for the filter (UWB master clock).

Pure checks on each datum; :class:`tracker.person.PersonTracker` owns the queues and counters.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from numpy.typing import NDArray

from tracker.types import UwbFixes, UwbRanges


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
