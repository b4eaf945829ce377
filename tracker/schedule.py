"""When the filter may consume what has been fed: the horizon (phone clock, ns).

How the time lines meet:
- phone sensors are merged on the accelerometer's time line (:mod:`tracker.phone_streams`);
- UWB times are mapped into the phone clock with the clock offset (UWB master minus phone);
- the filter consumes steps and UWB data in time order, ``reorder_window_s`` behind the phone data,
  and holds a UWB fix until the step that contains it is known (at most ``max_uwb_hold_s``), so
  that the fix meets the position at its own time;
- if the phone stops, or has not started, UWB is processed on its own after ``imu_absent_s``.
"""

from __future__ import annotations

import numpy as np

from tracker.settings import TrackerSettings

#: The horizon at the end of the data (everything) and before any phone data (nothing).
END = int(np.iinfo(np.int64).max)
NEVER = int(np.iinfo(np.int64).min)


def horizon(
    finished: bool,
    uwb_first_t: int | None,
    uwb_last_t: int | None,
    imu_seen_t: int | None,
    released_t: int | None,
    open_step_since: int | None,
    s: TrackerSettings,
    uwb_delay_ns: int = 0,
) -> int:
    """Phone time (ns) up to which the filter may process steps and UWB data.

    finished: end of data; uwb_first_t, uwb_last_t: the first and newest UWB datum (phone clock);
    imu_seen_t: the newest phone sample of any sensor; released_t: phone time up to which samples
    have been processed; open_step_since: start of a step being detected (None: none open).
    All ns, phone clock; None: not yet.
    """
    if finished:
        return END
    reorder = int(s.reorder_window_s * 1e9)
    absent = int(s.imu_absent_s * 1e9)
    if uwb_last_t is not None and (
        (imu_seen_t is None and uwb_first_t is not None and uwb_last_t - uwb_first_t > absent)
        or (imu_seen_t is not None and uwb_last_t - imu_seen_t > absent)
    ):
        # No phone (yet, or any more): UWB alone.
        return uwb_last_t - reorder
    if released_t is None:
        return NEVER
    h = released_t - reorder
    if uwb_last_t is not None and imu_seen_t is not None and imu_seen_t - uwb_last_t <= absent:
        h = min(h, uwb_last_t)  # UWB active: wait until it has passed h too (it may come later)
    if uwb_delay_ns and uwb_last_t is not None and imu_seen_t is not None:
        # UWB has arrived this late behind the phone: wait as long for what may still come (sparse
        # fixes, whose last is too old to say that UWB is active, and a master that posts late).
        h = min(h, imu_seen_t - uwb_delay_ns)
    if open_step_since is not None:
        hold = int(s.max_uwb_hold_s * 1e9)
        h = min(h, max(open_step_since - 1, released_t - hold))
    return h
