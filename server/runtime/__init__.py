"""The runtime: one ``tracker.person.PersonTracker`` per person, fed in time order.

Ingest routes hand over data only after it is committed (:meth:`Runtime.submit_phone`,
:meth:`Runtime.submit_uwb`); the runtime thread does the rest. The trackers themselves run in
``Settings.tracker_workers`` worker processes, each person always on the same one (sharded by a
hash of the person id), so that tracking uses the other cores and does not hold the GIL that
ingest needs; with ``tracker_workers=0`` (or a custom tracker factory) they run in the runtime
thread. Either way the runtime thread sends each worker one list of commands per step (feed
chunks, drain) and gets back each drained person's output and snapshot:

1. Each source's clock (a phone, a UWB master) is mapped onto the server clock by a running
   minimum of ``receive time - newest sample time`` over the last ``clock_window`` messages (the
   minimum-delay estimate: the offset plus the smallest network delay seen).
2. Every message waits in its person's heap, keyed by its newest sample time on the server clock,
   until ``reorder_window_s`` has passed, then is fed in key order: phone and UWB data interleaved
   in time, messages that arrived out of order put back in order. Samples older than what a
   sensor stream already got (a message later than the window, a replayed duplicate) are dropped
   from the live feed and counted ``late``; they stay in the store for re-processing.
3. New poses, steps and events are written to the store in chunks every ``track_flush_s``,
   published to WebSocket subscribers, and each person's snapshot is replaced (readers such as the
   API and the live map get a consistent copy, never a tracker half-way through an update).

On start, each person's tracker is rebuilt by replaying their newest stored raw data (the last
``rebuild_window_s`` of their latest session and of their tag's data; 0: all of the session), and
any poses the previous process computed but had not yet written are written then, so the stored
track continues without a gap (event ``rebuild`` when only part of the session was replayed).

The tracker is the only thing that does signal processing; this package only moves data.

Modules: :mod:`.scheduler` (the ``Runtime`` and its thread: hold, order, feed, flush, rebuild),
:mod:`.backends` (trackers in this thread or in worker processes; the command protocol),
:mod:`.clocks` (source clock -> server clock), :mod:`.views` (``PersonView``, what the API and the
map read), :mod:`.gauges` (Prometheus gauges read at scrape time), :mod:`.omlox` (Location objects
for the WebSocket stream).
"""

from server.runtime.backends import (
    Command,
    DrainTag,
    LocalTrackers,
    Result,
    TrackerFactory,
    TrackerLike,
    WorkerTrackers,
    default_tracker_factory,
    run_commands,
)
from server.runtime.clocks import ClockOffset
from server.runtime.omlox import location
from server.runtime.scheduler import Runtime
from server.runtime.views import LastSeenTracker, PersonView

__all__ = [
    "ClockOffset",
    "Command",
    "DrainTag",
    "LastSeenTracker",
    "LocalTrackers",
    "PersonView",
    "Result",
    "Runtime",
    "TrackerFactory",
    "TrackerLike",
    "WorkerTrackers",
    "default_tracker_factory",
    "location",
    "run_commands",
]
