"""What the runtime shows of a person to other threads: immutable views, replaced whole."""

from __future__ import annotations

from dataclasses import dataclass

from tracker.types import RELATIVE, Pose, TrackerSnapshot


@dataclass
class PersonView:
    """What the API and the map read about one person (replaced whole, never mutated)."""

    person_id: str
    session_id: str | None
    snapshot: TrackerSnapshot | None
    last_pose: Pose | None
    last_received_ns: int | None
    lag_s: float | None

    @property
    def relative(self) -> bool:
        """The track started with no UWB and no fix has placed it on the site yet."""
        return self.snapshot is not None and self.snapshot.relative

    @property
    def site_pose(self) -> Pose | None:
        """The last pose, when it is a position on the site (None while the track is relative)."""
        p = self.last_pose
        return None if p is None or self.relative or p.trigger == RELATIVE else p


class LastSeenTracker:
    """Read-only stand-in for a tracker in a worker process: its latest snapshot and counters."""

    def __init__(self, snap: TrackerSnapshot | None) -> None:
        self._snap = snap
        self.counters: dict[str, int] = dict(snap.counters) if snap is not None else {}

    def snapshot(self) -> TrackerSnapshot | None:
        return self._snap
