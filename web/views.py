"""The values the live map draws: one person now, and a stored session to replay.

Both ``web/adapter.py`` (which builds them from the server's runtime and store) and ``web/livemap/``
(which draws them) import this module, and neither imports the other. Frozen copies, safe to read
from any thread. Units: metres in the global frame (GF), radians, seconds, epoch nanoseconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True, eq=False)
class MapPerson:
    """What the map shows of one person: a copy, safe to read from any thread.

    person_id: stable id (registry).  name: shown in the label and the persons list.
    x, y: metres, GF (fused estimate).  heading: rad, CCW from +x.
    cov: (3, 3) covariance of [x, y, heading] or (2, 2) of [x, y]; None or NaN when unknown.
    activity: 'still' | 'motion' | 'unknown'.  speed: m/s.
    data_age_s: seconds since the newest data from any of the person's sources.
    trail: (K, 2) GF positions of the last seconds, oldest first.
    trail_age_s: (K,) seconds before now of each trail point; None spreads them evenly over 60 s.
    uwb_fixes: (M, 2) recent raw UWB fixes; pdr_trail: (P, 2) the PDR-only track;
    gated_fixes: (G, 2) UWB fixes the filter rejected. Each optional.
    """

    person_id: str
    name: str
    x: float
    y: float
    heading: float = float("nan")
    cov: NDArray[np.float64] | None = None
    activity: str = "unknown"
    speed: float = float("nan")
    data_age_s: float = 0.0
    trail: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))
    trail_age_s: NDArray[np.float64] | None = None
    uwb_fixes: NDArray[np.float64] | None = None
    pdr_trail: NDArray[np.float64] | None = None
    gated_fixes: NDArray[np.float64] | None = None


@dataclass(frozen=True, eq=False)
class ReplayTrack:
    """One person's stored track in a session, for replay.

    t_ns: (N,) int64 epoch ns, increasing.  xy: (N, 2) GF metres.  heading: (N,) rad.
    activity: N labels or empty.  pdr_t_ns/pdr_xy, uwb_t_ns/uwb_xy: the PDR-only and UWB-only tracks.
    """

    person_id: str
    name: str
    t_ns: NDArray[np.int64]
    xy: NDArray[np.float64]
    heading: NDArray[np.float64]
    activity: tuple[str, ...] = ()
    pdr_t_ns: NDArray[np.int64] | None = None
    pdr_xy: NDArray[np.float64] | None = None
    uwb_t_ns: NDArray[np.int64] | None = None
    uwb_xy: NDArray[np.float64] | None = None


@dataclass(frozen=True, eq=False)
class ReplaySession:
    """A stored session's tracks (what ``load_session`` returns)."""

    session_id: str
    tracks: tuple[ReplayTrack, ...]

    def span_ns(self) -> tuple[int, int]:
        """(first, last) time of any track, epoch ns; (0, 0) when empty."""
        ts = [t for tr in self.tracks for t in (tr.t_ns[:1].tolist() + tr.t_ns[-1:].tolist())]
        return (min(ts), max(ts)) if ts else (0, 0)


@dataclass(frozen=True, eq=False)
class FenceView:
    """One fence as the map draws it. rings: (K, 2) GF arrays, outer first then holes (a circle's
    outline when the fence is a circle).  kind: 'danger' | 'restricted' | 'work' | any label."""

    id: str
    name: str
    kind: str
    rings: tuple[NDArray[np.float64], ...]


@dataclass(frozen=True, eq=False)
class RobotView:
    """One robot now. x, y: metres GF; heading: rad (NaN unknown); radius_m: its footprint (m);
    in_alert: in a proximity alert with a person; data_age_s: seconds since its last state."""

    id: str
    x: float
    y: float
    heading: float
    radius_m: float
    in_alert: bool = False
    data_age_s: float = 0.0


@dataclass(frozen=True, eq=False)
class SafetyView:
    """What the map shows of the safety service: fences, robots, the persons to highlight and the
    last events, newest first, as short text rows (time, what, who, where).

    fences_key: changes when the fence set changes (the map redraws the fences only then).
    in_danger: persons inside a fence of a danger kind; in_alert: persons in a proximity alert.
    """

    fences: tuple[FenceView, ...] = ()
    robots: tuple[RobotView, ...] = ()
    in_danger: frozenset[str] = frozenset()
    in_alert: frozenset[str] = frozenset()
    events: tuple[str, ...] = ()
    fences_key: object = None
