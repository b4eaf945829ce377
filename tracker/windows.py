"""A window of the last values with the same values kept sorted: a running median or trimmed
mean without sorting at each value (the fix-noise learners of tracker/fix_update.py and
tracker/fix_offset.py)."""

from __future__ import annotations

import bisect
from collections import deque


class SortedWindow:
    """The last ``n`` values in arrival order and the same values sorted."""

    def __init__(self, n: int) -> None:
        self.order: deque[float] = deque(maxlen=n)
        self.sorted: list[float] = []

    def __len__(self) -> int:
        return len(self.order)

    def add(self, v: float) -> None:
        """One value into the window (the oldest leaves when it is full)."""
        order, srt = self.order, self.sorted
        if len(order) == order.maxlen:
            del srt[bisect.bisect_left(srt, order[0])]
        order.append(v)
        bisect.insort(srt, v)

    def median(self) -> float:
        """The median of the window, as ``statistics.median`` of it (the window not empty)."""
        a, n = self.sorted, len(self.sorted)
        return a[n // 2] if n % 2 else (a[n // 2 - 1] + a[n // 2]) / 2

    def trimmed_mean(self, share: float) -> float:
        """The mean of the smallest ``share`` of the values (NaN when empty)."""
        m = max(1, int(len(self.sorted) * share))
        return sum(self.sorted[:m]) / m if self.sorted else float("nan")
