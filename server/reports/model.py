"""What a session report is built from: plain values, no store, no HTTP.

:class:`ReportInput` holds everything :func:`server.reports.build.build_report` needs. The server fills
it from the store (:mod:`server.reports.from_store`); tests fill it by hand or from the simulator.

Conventions (../shared/DESIGN.md): times are epoch ns; positions metres in the global frame (GF).
Fused and PDR poses carry the phone clock; UWB poses are already mapped into it by the tracker.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tracker.safety import Fence, RobotState, SafetyEvent
from tracker.types import Pose, Site, StepEvent, TrackerEvent, UwbRanges

#: Track sources the tracker emits, in the order the report shows them.
SOURCES: tuple[str, ...] = ("fused", "uwb", "pdr")

#: Every track a variant may hold: the sources, and the fused track smoothed over the session
#: (tracker/smoother.py; a re-processing's, not the live tracker's), shown where it is given.
TRACKS: tuple[str, ...] = (*SOURCES, "smoothed")

#: Reference kinds accepted by :class:`Reference`.
REFERENCE_KINDS: tuple[str, ...] = ("polyline", "points", "track")

#: Most vertices / points a reference may have (a bound on what the network may send).
MAX_REFERENCE_POINTS = 2_000_000


@dataclass(frozen=True, eq=False)
class Track:
    """One track as columns.

    t_ns: (N,) int64 epoch ns.  x, y: (N,) metres, GF.  heading: (N,) rad (NaN if unknown).
    activity: (N,) labels ('still'|'motion'|'unknown').  step_length: (N,) metres (NaN if none).
    beta: (N,) β in force (NaN if none).
    """

    t_ns: NDArray[np.int64]
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    heading: NDArray[np.float64] | None = None
    activity: tuple[str, ...] | None = None
    step_length: NDArray[np.float64] | None = None
    beta: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        t = np.ascontiguousarray(self.t_ns, dtype=np.int64).reshape(-1)
        n = len(t)
        object.__setattr__(self, "t_ns", t)
        for name in ("x", "y", "heading", "step_length", "beta"):
            v = getattr(self, name)
            v = np.full(n, np.nan) if v is None else np.ascontiguousarray(v, dtype=np.float64).reshape(-1)
            if len(v) != n:
                raise ValueError(f"track.{name} has {len(v)} values but t_ns has {n}")
            object.__setattr__(self, name, v)
        act = ("unknown",) * n if self.activity is None else tuple(str(a) for a in self.activity)
        if len(act) != n:
            raise ValueError(f"track.activity has {len(act)} values but t_ns has {n}")
        object.__setattr__(self, "activity", act)

    def __len__(self) -> int:
        return len(self.t_ns)

    @property
    def xy(self) -> NDArray[np.float64]:
        """(N, 2) positions, GF metres."""
        return np.column_stack([self.x, self.y]) if len(self) else np.zeros((0, 2))

    @classmethod
    def from_poses(cls, poses: Iterable[Pose]) -> Track:
        """Columns from a list of :class:`tracker.types.Pose`, sorted by time (stable)."""
        ps = sorted(poses, key=lambda p: p.t_ns)
        return cls(
            t_ns=np.array([p.t_ns for p in ps], dtype=np.int64),
            x=np.array([p.x for p in ps], dtype=float),
            y=np.array([p.y for p in ps], dtype=float),
            heading=np.array([p.heading for p in ps], dtype=float),
            activity=tuple(p.activity for p in ps),
            step_length=np.array([p.step_length for p in ps], dtype=float),
            beta=np.array([p.beta for p in ps], dtype=float),
        )

    @classmethod
    def empty(cls) -> Track:
        return cls(t_ns=np.zeros(0, dtype=np.int64), x=np.zeros(0), y=np.zeros(0))


def as_track(v: Track | Sequence[Pose] | None) -> Track:
    """A :class:`Track` from a Track, a list of poses, or None (empty)."""
    if v is None:
        return Track.empty()
    if isinstance(v, Track):
        return v
    return Track.from_poses(v)


@dataclass(frozen=True, eq=False)
class Reference:
    """Ground truth for a session.

    kind: 'polyline' (a path, untimed: the paper's "line from anchor 2 to anchor 5"),
    'points' (timed reference points: stops, marks on the floor; ISO/IEC 18305 style) or
    'track' (a full timed track, e.g. the simulator's truth).
    xy: (N, 2) metres, GF.  t_ns: (N,) int64 epoch ns in the phone clock (None for a polyline).
    label: free text shown in the report ("line from anchor 2 to anchor 5").
    """

    kind: str
    xy: NDArray[np.float64]
    t_ns: NDArray[np.int64] | None = None
    label: str = ""

    def __post_init__(self) -> None:
        if self.kind not in REFERENCE_KINDS:
            raise ValueError(f"reference.kind: expected one of {REFERENCE_KINDS}, got {self.kind!r}")
        xy = np.ascontiguousarray(self.xy, dtype=np.float64)
        if xy.ndim != 2 or xy.shape[1] != 2:
            raise ValueError(f"reference.xy: expected (N, 2) positions, got shape {xy.shape}")
        if len(xy) > MAX_REFERENCE_POINTS:
            raise ValueError(f"reference: at most {MAX_REFERENCE_POINTS} points")
        if not np.all(np.isfinite(xy)):
            raise ValueError("reference.xy: positions must be finite numbers")
        minimum = 2 if self.kind == "polyline" else 1
        if len(xy) < minimum:
            raise ValueError(f"reference: a {self.kind} needs at least {minimum} point(s)")
        object.__setattr__(self, "xy", xy)
        if self.kind == "polyline":
            object.__setattr__(self, "t_ns", None)
            return
        if self.t_ns is None:
            raise ValueError(f"reference.t_ns: a {self.kind} reference needs a time for each point")
        t = np.ascontiguousarray(self.t_ns, dtype=np.int64).reshape(-1)
        if len(t) != len(xy):
            raise ValueError(f"reference.t_ns has {len(t)} times but there are {len(xy)} points")
        if self.kind == "track" and np.any(np.diff(t) <= 0):
            raise ValueError("reference.t_ns: a track's times must increase strictly")
        object.__setattr__(self, "t_ns", t)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Reference:
        """Parse the JSON form (see :meth:`to_dict`). Raises ValueError naming the bad field.

        ``{"kind": "polyline", "points": [[x, y], ...], "label": "..."}``
        ``{"kind": "points", "points": [{"t_ns": t, "x": x, "y": y}, ...]}``
        ``{"kind": "track", "t_ns": [...], "x": [...], "y": [...]}`` (or ``points`` as for "points")
        """
        if not isinstance(d, Mapping):
            raise ValueError("reference: expected a JSON object")
        kind = d.get("kind")
        label = str(d.get("label", ""))
        if kind not in REFERENCE_KINDS:
            raise ValueError(f"reference.kind: expected one of {REFERENCE_KINDS}, got {kind!r}")
        pts = d.get("points")
        try:
            if kind == "polyline":
                if not isinstance(pts, list):
                    raise ValueError("reference.points: expected a list of [x, y]")
                xy = np.array([[float(p[0]), float(p[1])] for p in pts], dtype=float).reshape(-1, 2)
                return cls("polyline", xy, None, label)
            if isinstance(pts, list):
                t = np.array([int(p["t_ns"]) for p in pts], dtype=np.int64)
                xy = np.array([[float(p["x"]), float(p["y"])] for p in pts], dtype=float).reshape(-1, 2)
            elif kind == "track" and all(k in d for k in ("t_ns", "x", "y")):
                t = np.array([int(v) for v in d["t_ns"]], dtype=np.int64)
                xs, ys = [float(v) for v in d["x"]], [float(v) for v in d["y"]]
                if not (len(t) == len(xs) == len(ys)):
                    raise ValueError("reference: t_ns, x and y must have the same length")
                xy = np.column_stack([xs, ys]) if len(xs) else np.zeros((0, 2))
            else:
                raise ValueError(
                    "reference.points: expected a list of {t_ns, x, y}"
                    + (" (or t_ns, x, y lists)" if kind == "track" else "")
                )
        except (KeyError, TypeError, IndexError, OverflowError) as e:
            raise ValueError(f"reference.points: malformed point ({type(e).__name__}: {e})") from e
        return cls(str(kind), xy, t, label)

    def to_dict(self) -> dict[str, Any]:
        """The JSON form :meth:`from_dict` reads."""
        if self.kind == "polyline":
            return {"kind": "polyline", "label": self.label, "points": self.xy.tolist()}
        assert self.t_ns is not None
        if self.kind == "track":
            return {
                "kind": "track",
                "label": self.label,
                "t_ns": self.t_ns.tolist(),
                "x": self.xy[:, 0].tolist(),
                "y": self.xy[:, 1].tolist(),
            }
        return {
            "kind": "points",
            "label": self.label,
            "points": [
                {"t_ns": int(t), "x": float(x), "y": float(y)}
                for t, (x, y) in zip(self.t_ns.tolist(), self.xy.tolist(), strict=True)
            ],
        }


@dataclass(frozen=True, eq=False)
class ActivityLabels:
    """True activity over time: ``labels[i]`` holds from ``t_ns[i]`` until ``t_ns[i+1]`` (the last to the end).

    t_ns: (N,) int64 epoch ns, phone clock, increasing.  labels: 'still' | 'motion'.
    """

    t_ns: NDArray[np.int64]
    labels: tuple[str, ...]

    def __post_init__(self) -> None:
        t = np.ascontiguousarray(self.t_ns, dtype=np.int64).reshape(-1)
        lab = tuple(str(s) for s in self.labels)
        if len(t) != len(lab):
            raise ValueError("labels: t_ns and labels must have the same length")
        if np.any(np.diff(t) < 0):
            raise ValueError("labels.t_ns must not decrease")
        object.__setattr__(self, "t_ns", t)
        object.__setattr__(self, "labels", lab)


@dataclass(frozen=True, eq=False)
class VariantData:
    """One processing of the session's raw data: what the tracker emitted with one set of settings.

    name: 'live' for what the server tracked as data came in, others for re-processing runs.
    settings: the TrackerSettings overrides used ({} = defaults).
    tracks: source ('fused'|'pdr'|'uwb', and 'smoothed' where it was made) -> Track (or list of Pose).
    counters: the tracker's counters (imu_samples, uwb_fixes, uwb_gated, mag_rejected, ...).
    magcal_state: the tracker's magcal_state() at the end (None if never calibrated).
    note: where the numbers come from, when it is not obvious (shown in the report).
    """

    name: str
    tracks: Mapping[str, Track | Sequence[Pose]]
    steps: Sequence[StepEvent] = ()
    events: Sequence[TrackerEvent] = ()
    settings: Mapping[str, Any] = field(default_factory=dict)
    counters: Mapping[str, int] = field(default_factory=dict)
    magcal_state: Mapping[str, Any] | None = None
    note: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "tracks", {s: as_track(self.tracks.get(s)) for s in TRACKS})
        object.__setattr__(self, "steps", tuple(sorted(self.steps, key=lambda s: s.t_end_ns)))
        object.__setattr__(self, "events", tuple(sorted(self.events, key=lambda e: e.t_ns)))
        object.__setattr__(self, "settings", dict(self.settings))
        object.__setattr__(self, "counters", {str(k): int(v) for k, v in self.counters.items()})

    def track(self, source: str) -> Track:
        return self.tracks[source]  # type: ignore[return-value]


@dataclass(frozen=True, eq=False)
class DataQualityInput:
    """Raw-data facts for the data-quality section.

    imu_times: sensor name -> (N,) int64 sample times (phone clock), as received.
    uwb_fix_times: (M,) int64 fix times (UWB master clock), None when the session has no UWB fixes.
    ranges: the raw UWB ranges, None when the master sent only fixes.
    logger_gaps: (start ns, seconds, reason) the logger reported having no data (the /phone page
    while hidden), in time order.
    """

    imu_times: Mapping[str, NDArray[np.int64]] = field(default_factory=dict)
    uwb_fix_times: NDArray[np.int64] | None = None
    ranges: UwbRanges | None = None
    logger_gaps: tuple[tuple[int, float, str], ...] = ()

    @classmethod
    def from_inputs(cls, inputs: Any) -> DataQualityInput:
        """From a session's tracker inputs (``server.store.SessionInputs`` or the like: ``chunks``,
        ``fixes``, ``ranges``)."""
        return cls(
            imu_times={c.sensor: c.t_ns for c in inputs.chunks},
            uwb_fix_times=None if inputs.fixes is None else inputs.fixes.t_ns,
            ranges=inputs.ranges,
            logger_gaps=tuple(
                sorted(g for b in getattr(inputs, "batches", ()) for g in getattr(b, "gaps", ()))
            ),
        )

    def __post_init__(self) -> None:
        object.__setattr__(
            self,
            "imu_times",
            {k: np.sort(np.asarray(v, dtype=np.int64).reshape(-1)) for k, v in self.imu_times.items()},
        )
        if self.uwb_fix_times is not None:
            object.__setattr__(self, "uwb_fix_times", np.sort(np.asarray(self.uwb_fix_times, dtype=np.int64)))


@dataclass(frozen=True)
class SessionMeta:
    """Who and when: session id, person, phone device id, UWB tag id, start (epoch ns), duration (s)."""

    session_id: str
    person: str | None = None
    device: str | None = None
    tag: str | None = None
    start_ns: int | None = None
    duration_s: float | None = None


@dataclass(frozen=True, eq=False)
class SafetyInput:
    """The session's safety data (issue 11): the fences in force (site zones and API fences), the
    session's fence and proximity events in time order, and every robot state (m, GF, epoch ns)
    within the session's span."""

    fences: Sequence[Fence] = ()
    events: Sequence[SafetyEvent] = ()
    robots: Sequence[RobotState] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "fences", tuple(self.fences))
        object.__setattr__(self, "events", tuple(sorted(self.events, key=lambda e: e.time_ns)))
        object.__setattr__(self, "robots", tuple(self.robots))


@dataclass(frozen=True, eq=False)
class ReportInput:
    """Everything a report is computed from. ``variants[0]`` is the main one; others are compared to it."""

    meta: SessionMeta
    variants: Sequence[VariantData]
    site: Site | None = None
    quality: DataQualityInput = field(default_factory=DataQualityInput)
    reference: Reference | None = None
    labels: ActivityLabels | None = None
    safety: SafetyInput | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "variants", tuple(self.variants))
