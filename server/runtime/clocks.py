"""Clocks: each source's clock (a phone, a UWB master) mapped onto the server clock.

The offset is a running minimum of ``receive time - newest sample time`` over the last ``window``
messages (the minimum-delay estimate: the offset plus the smallest network delay seen).
"""

from __future__ import annotations

from collections import deque

#: Nanoseconds per second.

#: The phone-to-UWB clock offset is sent to a tracker again when it moved by more than this.
CLOCK_RESEND_NS = 5_000_000


class ClockOffset:
    """Source clock -> server clock, by the minimum of (receive time - data time) over a window."""

    def __init__(self, window: int) -> None:
        self._obs: deque[int] = deque(maxlen=window)
        self.offset_ns: int | None = None

    def update(self, received_ns: int, data_t_ns: int) -> int:
        d = received_ns - data_t_ns
        self._obs.append(d)
        if self.offset_ns is None or d < self.offset_ns or len(self._obs) == self._obs.maxlen:
            self.offset_ns = min(self._obs)
        return self.offset_ns

    def to_server(self, t_ns: int) -> int:
        return t_ns + (self.offset_ns or 0)
