"""Values that cross module borders: phone samples, UWB data, the site, and what the tracker emits.

Frozen dataclasses only; pydantic lives at the HTTP boundary (server/), not here.

Conventions (../shared/DESIGN.md):
- Times are integer nanoseconds since the Unix epoch in the clock of the source that stamped them.
- Global frame (GF): metres, x from anchor 1 toward anchor 2, y to its left, z up; headings in
  radians, counter-clockwise from +x.
- Phone frame: as the phone reports it (Android axes).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

#: Phone sensor names, as Sensor Logger spells them.
#: totalacceleration: m/s², gravity included (what Android's raw accelerometer gives).
#: accelerometer: m/s², gravity removed (Sensor Logger's "accelerometer").
#: gravity: m/s², the gravity vector (pairs with ``accelerometer``).
#: gyroscope: rad/s.  magnetometer: µT.
SENSORS: tuple[str, ...] = ("totalacceleration", "accelerometer", "gravity", "gyroscope", "magnetometer")


def _arr(a: Any, dtype: Any, shape_tail: tuple[int, ...] = ()) -> np.ndarray:
    out = np.ascontiguousarray(a, dtype=dtype)
    if out.ndim != 1 + len(shape_tail) or out.shape[1:] != shape_tail:
        raise ValueError(f"expected shape (N, {', '.join(map(str, shape_tail))}), got {out.shape}")
    return out


@dataclass(frozen=True, eq=False)
class ImuChunk:
    """A run of samples of one phone sensor, in time order.

    sensor: one of :data:`SENSORS`.
    t_ns: (N,) int64, epoch ns, phone clock.
    xyz: (N, 3) float64, phone frame, unit of the sensor (m/s², rad/s, µT).
    """

    sensor: str
    t_ns: NDArray[np.int64]
    xyz: NDArray[np.float64]

    def __post_init__(self) -> None:
        if self.sensor not in SENSORS:
            raise ValueError(f"unknown sensor {self.sensor!r}; expected one of {SENSORS}")
        t = _arr(self.t_ns, np.int64)
        xyz = _arr(self.xyz, np.float64, (3,)) if len(t) else np.zeros((0, 3))
        if len(t) != len(xyz):
            raise ValueError(f"t_ns has {len(t)} samples but xyz has {len(xyz)}")
        object.__setattr__(self, "t_ns", t)
        object.__setattr__(self, "xyz", xyz)

    def __len__(self) -> int:
        return len(self.t_ns)


@dataclass(frozen=True, eq=False)
class UwbFixes:
    """Positions of one tag computed by the UWB master, in the GF.

    t_ns: (N,) int64, epoch ns, UWB master clock.
    x, y: (N,) metres, GF.  z: (N,) metres or NaN when unknown.
    quality: (N,) the master's quality figure (DWM1001 qf 0–100) or NaN when unknown.
    """

    t_ns: NDArray[np.int64]
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    z: NDArray[np.float64] | None = None
    quality: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        t = _arr(self.t_ns, np.int64)
        n = len(t)
        object.__setattr__(self, "t_ns", t)
        for name in ("x", "y", "z", "quality"):
            v = getattr(self, name)
            v = np.full(n, np.nan) if v is None else _arr(v, np.float64)
            if len(v) != n:
                raise ValueError(f"{name} has {len(v)} values but t_ns has {n}")
            object.__setattr__(self, name, v)

    def __len__(self) -> int:
        return len(self.t_ns)

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        # A tag's part of one master message holds a fix or two, and a numpy array pickles at
        # several µs each whatever its size: as Python lists, a fix crosses a process in a tenth
        # of that, bit for bit (floats and ints are exact in lists, NaN included).
        if len(self.t_ns) > _SMALL:
            return (UwbFixes, (self.t_ns, self.x, self.y, self.z, self.quality))
        cols = (self.t_ns.tolist(), self.x.tolist(), self.y.tolist(), self.z.tolist(), self.quality.tolist())
        return (_small_fixes, cols)

    @classmethod
    def trusted(
        cls,
        t_ns: NDArray[np.int64],
        x: NDArray[np.float64],
        y: NDArray[np.float64],
        z: NDArray[np.float64],
        quality: NDArray[np.float64],
    ) -> UwbFixes:
        """Fixes from arrays that are already what ``__post_init__`` makes (1-D, int64 times and
        float64 values, one length), without its checks: for parsers that checked them (µs per
        tag at ten messages a second per tag)."""
        f = object.__new__(cls)
        object.__setattr__(f, "t_ns", t_ns)
        object.__setattr__(f, "x", x)
        object.__setattr__(f, "y", y)
        object.__setattr__(f, "z", z)
        object.__setattr__(f, "quality", quality)
        return f


def _small_fixes(t: list[int], x: list[float], y: list[float], z: list[float], q: list[float]) -> UwbFixes:
    """Inverse of :meth:`UwbFixes.__reduce__` for small bundles (already checked when made)."""
    f64 = np.float64
    return UwbFixes.trusted(
        np.array(t, dtype=np.int64), np.array(x, dtype=f64), np.array(y, dtype=f64),
        np.array(z, dtype=f64), np.array(q, dtype=f64),
    )  # fmt: skip


#: Bundles up to this many values are pickled as Python lists (see UwbFixes.__reduce__).
_SMALL = 32


@dataclass(frozen=True, eq=False)
class UwbRanges:
    """Raw ranges from anchors to one tag.

    t_ns: (N,) int64, epoch ns, UWB master clock.
    anchor: (N,) anchor ids (str).
    range_m: (N,) metres.
    """

    t_ns: NDArray[np.int64]
    anchor: tuple[str, ...]
    range_m: NDArray[np.float64]

    def __post_init__(self) -> None:
        t = _arr(self.t_ns, np.int64)
        r = _arr(self.range_m, np.float64)
        a = tuple(str(s) for s in self.anchor)
        if not (len(t) == len(r) == len(a)):
            raise ValueError("t_ns, anchor and range_m must have the same length")
        object.__setattr__(self, "t_ns", t)
        object.__setattr__(self, "range_m", r)
        object.__setattr__(self, "anchor", a)

    def __len__(self) -> int:
        return len(self.t_ns)

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        if len(self.t_ns) > _SMALL:
            return (UwbRanges, (self.t_ns, self.anchor, self.range_m))
        return (_small_ranges, (self.t_ns.tolist(), self.anchor, self.range_m.tolist()))


def _small_ranges(t: list[int], anchor: tuple[str, ...], r: list[float]) -> UwbRanges:
    """Inverse of :meth:`UwbRanges.__reduce__` for small bundles."""
    g = object.__new__(UwbRanges)
    object.__setattr__(g, "t_ns", np.array(t, dtype=np.int64))
    object.__setattr__(g, "anchor", anchor)
    object.__setattr__(g, "range_m", np.array(r, dtype=np.float64))
    return g


@dataclass(frozen=True)
class Anchor:
    """A UWB anchor in the GF (metres)."""

    id: str
    x: float
    y: float
    z: float = 0.0


@dataclass(frozen=True)
class Rack:
    """A storage rack: an axis-aligned box on the floor, GF metres (steel: NLOS and magnetic disturbance)."""

    xmin: float
    ymin: float
    xmax: float
    ymax: float
    height: float = 2.5


@dataclass(frozen=True)
class Site:
    """The floor: anchors (required), racks, zones, tag height, optional floor-plan image.

    The JSON form is DESIGN.md's site file; :meth:`from_dict` and :meth:`to_dict` convert.
    """

    anchors: tuple[Anchor, ...]
    racks: tuple[Rack, ...] = ()
    zones: tuple[dict[str, Any], ...] = ()
    tag_height_m: float = 1.0
    floorplan: dict[str, Any] | None = None
    name: str = "site"

    def anchor(self, anchor_id: str) -> Anchor:
        for a in self.anchors:
            if a.id == anchor_id:
                return a
        raise KeyError(anchor_id)

    def anchor_xyz(self) -> dict[str, NDArray[np.float64]]:
        """Anchor id -> (3,) position in the GF."""
        return {a.id: np.array([a.x, a.y, a.z], dtype=float) for a in self.anchors}

    def bounds(self, margin: float = 0.0) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of anchors and racks, widened by ``margin`` metres."""
        xs = [a.x for a in self.anchors] + [r.xmin for r in self.racks] + [r.xmax for r in self.racks]
        ys = [a.y for a in self.anchors] + [r.ymin for r in self.racks] + [r.ymax for r in self.racks]
        if not xs:
            return (-margin, -margin, margin, margin)
        return (min(xs) - margin, min(ys) - margin, max(xs) + margin, max(ys) + margin)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Site:
        """Parse DESIGN.md's site JSON (already decoded). Raises ValueError naming the bad field."""
        if not isinstance(d, dict):
            raise ValueError("site: expected a JSON object")
        raw_anchors = d.get("anchors")
        if not isinstance(raw_anchors, list) or not raw_anchors:
            raise ValueError("site.anchors: expected a non-empty list of {id, x, y, z}")
        anchors = []
        for i, a in enumerate(raw_anchors):
            try:
                anchors.append(Anchor(str(a["id"]), float(a["x"]), float(a["y"]), float(a.get("z", 0.0))))
            except (KeyError, TypeError, ValueError) as e:
                raise ValueError(f"site.anchors[{i}]: expected {{id, x, y, z}} numbers ({e})") from e
        racks = []
        for i, r in enumerate(d.get("racks") or []):
            try:
                racks.append(
                    Rack(
                        float(r["xmin"]),
                        float(r["ymin"]),
                        float(r["xmax"]),
                        float(r["ymax"]),
                        float(r.get("height", 2.5)),
                    )
                )
            except (KeyError, TypeError, ValueError) as e:
                raise ValueError(f"site.racks[{i}]: expected {{xmin, ymin, xmax, ymax}} numbers ({e})") from e
        vals = [v for a in anchors for v in (a.x, a.y, a.z)] + [
            v for r in racks for v in (r.xmin, r.ymin, r.xmax, r.ymax)
        ]
        if not all(np.isfinite(vals)):
            raise ValueError("site: anchor and rack coordinates must be finite numbers")
        try:
            tag_h = float(d.get("tag_height_m", 1.0))
        except (TypeError, ValueError) as e:
            raise ValueError("site.tag_height_m: expected a number") from e
        zones = tuple(z for z in (d.get("zones") or []) if isinstance(z, dict))
        fp = d.get("floorplan")
        return cls(
            anchors=tuple(anchors),
            racks=tuple(racks),
            zones=zones,
            tag_height_m=tag_h,
            floorplan=fp if isinstance(fp, dict) else None,
            name=str(d.get("name", "site")),
        )

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "name": self.name,
            "anchors": [{"id": a.id, "x": a.x, "y": a.y, "z": a.z} for a in self.anchors],
            "racks": [
                {"xmin": r.xmin, "ymin": r.ymin, "xmax": r.xmax, "ymax": r.ymax, "height": r.height}
                for r in self.racks
            ],
            "zones": list(self.zones),
            "tag_height_m": self.tag_height_m,
        }
        if self.floorplan is not None:
            d["floorplan"] = self.floorplan
        return d


#: Activity labels.
STILL = "still"
MOTION = "motion"
UNKNOWN = "unknown"


#: The covariance of a pose whose covariance is unknown (each pose gets its own copy).
_NAN_COV = np.full((3, 3), np.nan)


#: The trigger of a pose of a track started with no UWB at all (see Pose): not on the site.
RELATIVE = "relative"


@dataclass(frozen=True, eq=False)
class Pose:
    """One estimate of a person's pose (the body centre), GF.

    source: 'fused' (EKF PDR+UWB), 'pdr' (PDR only) or 'uwb' (the UWB fix itself).
    t_ns: phone clock for fused/pdr (UWB fixes are mapped into it by the estimated clock offset).
    cov: (3, 3) covariance of [x, y, heading]; NaN-filled where unknown (uwb source).
    trigger: what produced it: 'step' (the paper's rate; the track CSV's rows), 'uwb' (a fix's
    correction while no step drew the fused pose for ``fused_pose_between_steps_s``), 'init',
    'reinit' (the guard or a lock-out moved the filter to the fixes), 'relative' (a step of a
    track started with no UWB at all: from the origin with heading 0, a frame of its own and not
    the site's, until the first fix places the person; not a position on the site).
    """

    t_ns: int
    x: float
    y: float
    heading: float
    source: str
    activity: str = UNKNOWN
    step_length: float = float("nan")
    beta: float = float("nan")
    cov: NDArray[np.float64] = field(default_factory=_NAN_COV.copy)
    trigger: str = "step"


@dataclass(frozen=True)
class StepEvent:
    """One detected walking step (Section III.C).

    t_start_ns, t_end_ns: the step's two bounding zero crossings, phone clock.
    a_max, a_min: peak and valley of the vertical acceleration (m/s², bias and gravity removed).
    omega_mean: mean bias-corrected vertical angular rate over the step (rad/s, CCW).
    length_m: Eq. 4 length with the β in force at the step.  samples: samples in the step.
    """

    t_start_ns: int
    t_end_ns: int
    a_max: float
    a_min: float
    omega_mean: float
    length_m: float
    samples: int


@dataclass(frozen=True)
class TrackerEvent:
    """Something the tracker learned or decided, as the ``--events`` CSV has it: time_ns,event,value.

    event: 'activity' (value 'still'|'motion'), 'step' (length m), 'beta' (new β), 'samples_per_step' (l),
    'gyro_bias' (rad/s), 'magcal' ('stable'|'lost'), 'mag_shift' (rad), 'uwb_gated' (Mahalanobis d²),
    'reinit' (reason), 'heading_init' (rad), 'heading_lost' (rad: the fused heading's σ after an IMU
    hole, when it was taken for lost, to be re-acquired), 'heading_reset' (degrees: the known heading set
    anew from the walk's shape, tracker/heading_path.py HeadingCheck), 'gap' (seconds), 'clock_offset' (s: a clock prior given to the tracker, UWB master minus phone), 'clock_found' (s: the
    clock offset found in the walk on top of the prior, tracker/clock.py), 'fix_lag' (s: the
    fixes' learned lag), 'fix_offset' ('along,cross' m: where the fixes sit on the walking body), 'fix_noise' (m: the UWB fix noise σ per axis learned, tracker/fix_update.py), 'fix_corr' (s: the fix errors' correlation time learned, 0 white), 'retrack' (the runtime re-tracked the session after late data), 'guard'
    ('reweight'|'reinit': the fused track stayed outside good fixes' noise), 'mount' (carrying mode
    'in_front'|'upright'|'sideways'|'swinging', or 'rotated N deg': the phone turned in the hand).
    """

    t_ns: int
    event: str
    value: str | float


@dataclass(frozen=True)
class Innovation:
    """The normalised innovation squared of one UWB correction, for consistency checks.

    t_ns: phone clock; d2: νᵀ S⁻¹ ν (χ² with ``dof`` degrees of freedom when the filter is
    consistent); dof: 2 for a fix, 1 for a range; accepted: False when the gate refused it.
    """

    t_ns: int
    d2: float
    dof: int
    accepted: bool


@dataclass
class TrackerOutput:
    """What a tracker emitted since the last drain."""

    poses: list[Pose] = field(default_factory=list)
    steps: list[StepEvent] = field(default_factory=list)
    events: list[TrackerEvent] = field(default_factory=list)
    nis: list[Innovation] = field(default_factory=list)

    def extend(self, other: TrackerOutput) -> None:
        self.poses.extend(other.poses)
        self.steps.extend(other.steps)
        self.events.extend(other.events)
        self.nis.extend(other.nis)

    def by_source(self, source: str) -> list[Pose]:
        return [p for p in self.poses if p.source == source]

    def on_site(self, source: str) -> list[Pose]:
        """The poses of ``source`` in the site's frame: without those of a track started with no UWB
        (trigger ``relative``), unless there are no others (a phone alone: the PDR in its own frame)."""
        ps = self.by_source(source)
        placed = [p for p in ps if p.trigger != RELATIVE]
        return placed if placed else ps


@dataclass(frozen=True, eq=False)
class TrackerSnapshot:
    """The latest state of one person's tracker, for maps and APIs (a copy; safe to read anywhere).

    t_ns: time of the latest estimate (phone clock); x, y, heading, cov: fused estimate (GF).
    speed: m/s over the last few steps.  data_t_ns: newest data time seen from any source.
    counters: samples in, dropped, UWB fixes in/gated, magnetometer readings rejected, ...
    relative: the track started with no UWB and no fix has placed it yet: x, y, heading are in a
    frame of its own (origin and heading 0 where the phone started), not the site's.
    """

    t_ns: int | None
    x: float
    y: float
    heading: float
    cov: NDArray[np.float64]
    activity: str
    speed: float
    beta: float
    step_length: float
    steps: int
    heading_known: bool
    data_t_ns: int | None
    counters: dict[str, int]
    pdr_xy: tuple[float, float] | None = None
    last_uwb_xy: tuple[float, float] | None = None
    relative: bool = False
