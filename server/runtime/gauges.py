"""The runtime's Prometheus gauges, computed at scrape time (registered on :class:`server.prometheus.Metrics`).

- ``humantrack_queue_depth{queue}``: store writes waiting, runtime inbox, messages held for reordering
- ``humantrack_persons``: persons with a tracker
- ``humantrack_tracker_lag_seconds{person}``: latest sample-to-pose lag (s)
- ``humantrack_data_age_seconds{person}``: time since the person's newest data arrived (s)
- ``humantrack_runtime_events{event}``: the runtime's counters since start (messages fed, samples
  too late, poses, sessions re-tracked after late data, tracker errors, worker restarts, ...)
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from tracker.units import NS_PER_S as NS

if TYPE_CHECKING:
    from server.runtime.scheduler import Runtime


def runtime_gauges(rt: Runtime) -> dict[str, tuple[str, list[str], list[tuple[list[str], float]]]]:
    """The runtime's scrape-time gauges: ``{name: (help, labels, [(label values, value)])}``."""
    now = time.time_ns()
    views = rt.views()
    return {
        "humantrack_queue_depth": (
            "items waiting",
            ["queue"],
            [
                (["store"], float(rt.store.queue_depth)),
                (["runtime_inbox"], float(rt.inbox_depth)),
                (["runtime_held"], float(rt.held)),
            ],
        ),  # fmt: skip
        "humantrack_persons": ("persons with a tracker", [], [([], float(len(rt._persons)))]),
        "humantrack_tracker_lag_seconds": (
            "latest sample-to-pose lag per person",
            ["person"],
            [([v.person_id], v.lag_s) for v in views.values() if v.lag_s is not None],
        ),
        "humantrack_data_age_seconds": (
            "time since the person's newest data arrived",
            ["person"],
            [([v.person_id], (now - v.last_received_ns) / NS) for v in views.values() if v.last_received_ns],
        ),
        "humantrack_runtime_events": (
            "the runtime's counters since start",
            ["event"],
            [([k], float(v)) for k, v in dict(rt.counters).items()],
        ),
    }
