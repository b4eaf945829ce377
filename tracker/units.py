"""Time units, defined once.

Every timestamp in humantrack is an integer count of nanoseconds (``t_ns``), as Sensor Logger and
Android's ``SensorEvent.timestamp`` give them; seconds are ``t_ns / NS_PER_S``.
"""

from __future__ import annotations

#: Nanoseconds in one second (ns/s). Timestamps are int64 ns; this converts them to and from s.
NS_PER_S = 1_000_000_000
