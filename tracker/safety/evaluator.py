"""SafetyEvaluator: person poses and robot states in, fence and proximity events out.

The stateful shell around :mod:`tracker.safety.hysteresis` (as ``PersonTracker`` is around the EKF
functions): it keeps the newest pose of each person and state of each robot, the per-pair machine
states as (persons × fences), (persons × robots) and (persons × persons) arrays, and turns state
changes into :mod:`tracker.safety.events` values.

Uncertainty (issue 11): a person's position counts as a disc of radius
``min(uncertainty_k · σ, uncertainty_cap_m)``. For fences of the ``uncertain_kinds`` (danger,
restricted) and for proximity the signed distance is reduced by that radius, so an uncertain person
near a danger zone or a robot is inside (or in an alert) sooner and leaves later, never the reverse.

Time is an argument: a pair's machine advances at the time of the newest position involved (the
person's pose time, or the robot's), so results do not depend on how often :meth:`update` is
called or how positions are batched. ``update``'s own ``t_ns`` only ages robots out.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple, TypeVar

import numpy as np
from numpy.typing import NDArray

from tracker.safety.events import CollisionEvent, FenceEvent, SafetyEvent
from tracker.safety.geometry import Fence, FenceGeometry
from tracker.safety.hysteresis import (
    UNSET,
    FenceState,
    ProximityState,
    fence_state,
    fence_step,
    proximity_state,
    proximity_step,
)
from tracker.safety.settings import SafetySettings
from tracker.units import NS_PER_S


@dataclass(frozen=True)
class PersonPose:
    """A person's position: x, y (m, GF), sigma_m (m, 1σ of the position; NaN if unknown), t_ns."""

    id: str
    t_ns: int
    x: float
    y: float
    sigma_m: float = float("nan")


@dataclass(frozen=True)
class RobotState:
    """A robot's state (POST /api/v1/ingest/robots): x, y (m, GF), heading_rad (CCW from +x),
    radius_m (m; None: the settings' default), speed_mps (m/s), t_ns (ns, epoch)."""

    id: str
    t_ns: int
    x: float
    y: float
    heading_rad: float = float("nan")
    radius_m: float | None = None
    speed_mps: float = float("nan")


def pose_sigma(cov: Any) -> float:
    """1σ position error (m): sqrt of the larger eigenvalue of the xy block of a pose covariance
    (the omlox Location ``accuracy``); NaN when the covariance is unknown."""
    c = np.asarray(cov, dtype=float)
    if c.ndim != 2 or c.shape[0] < 2 or c.shape[1] < 2 or not np.isfinite(c[:2, :2]).all():
        return float("nan")
    return float(math.sqrt(max(float(np.linalg.eigvalsh(c[:2, :2]).max()), 0.0)))


S = TypeVar("S", FenceState, ProximityState)


def _resize(
    state: S, shape: tuple[int, int], keep_rows: NDArray[np.intp], keep_cols: NDArray[np.intp], blank: S
) -> S:
    """A state of ``shape`` whose [i, j] is ``state[keep_rows[i], keep_cols[j]]`` (or blank where −1)."""
    fields = []
    for old, new in zip(state, blank, strict=True):
        out = new.copy()
        ri = np.nonzero(keep_rows >= 0)[0]
        ci = np.nonzero(keep_cols >= 0)[0]
        if ri.size and ci.size:
            out[np.ix_(ri, ci)] = old[np.ix_(keep_rows[ri], keep_cols[ci])]
        fields.append(out)
    return type(state)(*fields)


def _blank_like(state: S, shape: tuple[int, int]) -> S:
    return fence_state(shape) if isinstance(state, FenceState) else proximity_state(shape)  # type: ignore[return-value]


class _Robots(NamedTuple):
    ids: list[str]
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    r: NDArray[np.float64]
    t: NDArray[np.int64]


class SafetyEvaluator:
    """Fences and proximity for every person and robot of one site (module docstring)."""

    def __init__(self, settings: SafetySettings | None = None, fences: Iterable[Fence] = ()) -> None:
        self.settings = settings or SafetySettings()
        self._pids: list[str] = []
        self._prow: dict[str, int] = {}
        self._px = np.zeros(0)
        self._py = np.zeros(0)
        self._psig = np.zeros(0)
        self._pt = np.zeros(0, np.int64)
        self._robots: dict[str, RobotState] = {}
        self._rids: list[str] = []
        self._rx = np.zeros(0)
        self._ry = np.zeros(0)
        self._rr = np.zeros(0)
        self._rt = np.zeros(0, np.int64)
        self._fences: tuple[Fence, ...] = ()
        self._geo = FenceGeometry(())
        self._fs = fence_state((0, 0))
        self._rs = proximity_state((0, 0))
        self._pp = proximity_state((0, 0))
        self.set_fences(fences)

    # --- configuration ------------------------------------------------------------------------------

    @property
    def fences(self) -> tuple[Fence, ...]:
        return self._fences

    def set_settings(self, settings: SafetySettings) -> None:
        """New settings from the next update on; every pair keeps its state."""
        self.settings = settings
        self.set_fences(self._fences)

    def set_fences(self, fences: Iterable[Fence]) -> None:
        """Replace the fence set. A fence whose id stays keeps its per-person states (a changed
        region applies from the next position on); a removed fence's stays end without an event."""
        fences = tuple(fences)
        ids = [f.id for f in fences]
        if len(set(ids)) != len(ids):
            raise ValueError("fences: duplicate fence id")
        old = {f.id: j for j, f in enumerate(self._fences)}
        cols = np.array([old.get(i, -1) for i in ids], dtype=np.intp)
        rows = np.arange(len(self._pids), dtype=np.intp)
        shape = (len(self._pids), len(fences))
        self._fs = _resize(self._fs, shape, rows, cols, fence_state(shape))
        self._fences = fences
        self._geo = FenceGeometry(fences)
        st = self.settings

        def pick(attr: str, default: float) -> NDArray[np.float64]:
            return np.array(
                [default if getattr(f, attr) is None else getattr(f, attr) for f in fences], dtype=float
            )

        self._tol = pick("exit_tolerance_m", st.exit_tolerance_m)
        self._timeout_ns = np.round(pick("tolerance_timeout_s", st.tolerance_timeout_s) * NS_PER_S).astype(
            np.int64
        )
        self._delay_ns = np.round(pick("exit_delay_s", st.exit_delay_s) * NS_PER_S).astype(np.int64)
        self._uncertain = np.array([f.kind in st.uncertain_kinds for f in fences], dtype=bool)

    # --- queries (for the map and the API) --------------------------------------------------------

    def persons(self) -> list[str]:
        return list(self._pids)

    def robots(self) -> list[RobotState]:
        """The robots' newest states, in first-seen order."""
        return [self._robots[r] for r in self._rids]

    def inside(self, person_id: str) -> list[str]:
        """Ids of the fences the person is in now."""
        i = self._prow.get(person_id)
        if i is None:
            return []
        return [self._fences[j].id for j in np.nonzero(self._fs.inside[i])[0]]

    def inside_all(self) -> dict[str, tuple[str, ...]]:
        """Every person inside at least one fence -> the ids of those fences (one numpy pass)."""
        out: dict[str, list[str]] = {}
        for i, j in zip(*np.nonzero(self._fs.inside), strict=True):
            out.setdefault(self._pids[i], []).append(self._fences[j].id)
        return {p: tuple(f) for p, f in out.items()}

    def in_alert(self) -> set[str]:
        """Persons and robots in an active proximity alert."""
        out: set[str] = set()
        for i, j in zip(*np.nonzero(self._rs.active), strict=True):
            out.update((self._pids[i], self._rids[j]))
        for i, j in zip(*np.nonzero(self._pp.active), strict=True):
            out.update((self._pids[i], self._pids[j]))
        return out

    # --- updates ------------------------------------------------------------------------------

    def forget_person(self, person_id: str) -> None:
        """Drop a person and its states (no events)."""
        i = self._prow.get(person_id)
        if i is None:
            return
        keep = np.array([k for k in range(len(self._pids)) if k != i], dtype=np.intp)
        self._drop_people(keep)

    def update(
        self, t_ns: int, persons: Sequence[PersonPose] = (), robots: Sequence[RobotState] = ()
    ) -> list[SafetyEvent]:
        """Take new poses and robot states (older than the stored ones are ignored), age robots out
        (no state for ``robot_stale_s`` before ``t_ns``), and return the events, in time order.

        Several poses of one person (or states of one robot) are taken one after the other in time
        order, as if given in separate calls, so that results do not depend on the batching.
        """
        rounds_p, rounds_r = _rounds(persons), _rounds(robots)
        events: list[SafetyEvent] = []
        for k in range(max(len(rounds_p), len(rounds_r), 1)):
            events += self._update_once(
                t_ns, rounds_p[k] if k < len(rounds_p) else (), rounds_r[k] if k < len(rounds_r) else ()
            )
        events.sort(key=_order)
        return events

    def _update_once(
        self, t_ns: int, persons: Sequence[PersonPose], robots: Sequence[RobotState]
    ) -> list[SafetyEvent]:
        st = self.settings
        fresh_p = self._take_persons(persons)
        self._take_robots(robots)
        events: list[SafetyEvent] = []
        events += self._age_robots(int(t_ns))
        fresh_ids = {r.id for r in robots}
        fresh_r = np.array([r in fresh_ids for r in self._rids], dtype=bool)
        if len(self._pids):
            infl = np.minimum(
                st.uncertainty_k * np.where(np.isfinite(self._psig), self._psig, st.unknown_sigma_m),
                st.uncertainty_cap_m,
            )
            if self._fences:
                events += self._fence_events(np.nonzero(fresh_p)[0], infl)
            if self._rids:
                events += self._robot_events(fresh_p, fresh_r, infl)
            if st.person_proximity_m is not None and len(self._pids) > 1:
                events += self._person_events(fresh_p, infl)
        events.sort(key=_order)
        return events

    # --- internals ----------------------------------------------------------------------------

    def restore_inside(self, stays: Iterable[tuple[str, str, int]]) -> int:
        """Start from stays known to be open, e.g. after a restart from the stored events: (person id,
        fence id, entry time ns). A fence not in force is skipped. The person has no position until
        their next pose: one inside raises no second region_entry, one outside raises the exit (after
        the fence's hysteresis) with the stored entry time and the dwell since. Returns stays restored."""
        col = {f.id: j for j, f in enumerate(self._fences)}
        stays = [(p, f, int(t)) for p, f, t in stays if f in col]
        self._add_persons([p for p, _, _ in stays if p not in self._prow])
        inside, entry = self._fs.inside, self._fs.entry_ns
        for p, f, t in stays:
            i, j = self._prow[p], col[f]
            inside[i, j] = True
            entry[i, j] = t
        return len(stays)

    def _take_persons(self, persons: Sequence[PersonPose]) -> NDArray[np.bool_]:
        self._add_persons([p.id for p in persons if p.id not in self._prow])
        fresh = np.zeros(len(self._pids), bool)
        for p in persons:
            i = self._prow[p.id]
            if not (math.isfinite(p.x) and math.isfinite(p.y)) or p.t_ns < self._pt[i]:
                continue
            self._px[i], self._py[i], self._psig[i], self._pt[i] = p.x, p.y, p.sigma_m, p.t_ns
            fresh[i] = True
        return fresh

    def _add_persons(self, new: list[str]) -> None:
        """Rows for persons not seen yet, with no position (NaN: no distance, no alert) and no state."""
        if new:
            for pid in dict.fromkeys(new):
                self._prow[pid] = len(self._pids)
                self._pids.append(pid)
            n, m = len(self._pids), len(self._px)
            grow = n - m
            self._px = np.concatenate([self._px, np.full(grow, np.nan)])
            self._py = np.concatenate([self._py, np.full(grow, np.nan)])
            self._psig = np.concatenate([self._psig, np.full(grow, np.nan)])
            self._pt = np.concatenate([self._pt, np.full(grow, np.iinfo(np.int64).min, np.int64)])
            rows = np.concatenate([np.arange(m), np.full(grow, -1)]).astype(np.intp)
            self._fs = _resize(
                self._fs,
                (n, len(self._fences)),
                rows,
                np.arange(len(self._fences), dtype=np.intp),
                fence_state((n, len(self._fences))),
            )
            self._rs = _resize(
                self._rs,
                (n, len(self._rids)),
                rows,
                np.arange(len(self._rids), dtype=np.intp),
                proximity_state((n, len(self._rids))),
            )
            self._pp = _resize(self._pp, (n, n), rows, rows, proximity_state((n, n)))

    def _take_robots(self, robots: Sequence[RobotState]) -> None:
        for r in robots:
            old = self._robots.get(r.id)
            if old is not None and r.t_ns < old.t_ns or not (math.isfinite(r.x) and math.isfinite(r.y)):
                continue
            if old is None:
                self._rids.append(r.id)
                n = len(self._pids)
                cols = np.concatenate([np.arange(len(self._rids) - 1), [-1]]).astype(np.intp)
                self._rs = _resize(
                    self._rs,
                    (n, len(self._rids)),
                    np.arange(n, dtype=np.intp),
                    cols,
                    proximity_state((n, len(self._rids))),
                )
            self._robots[r.id] = r
        st = self.settings
        self._rx = np.array([self._robots[r].x for r in self._rids], dtype=float)
        self._ry = np.array([self._robots[r].y for r in self._rids], dtype=float)
        self._rr = np.array(
            [
                st.robot_radius_m if self._robots[r].radius_m is None else self._robots[r].radius_m
                for r in self._rids
            ],
            dtype=float,
        )
        self._rt = np.array([self._robots[r].t_ns for r in self._rids], dtype=np.int64)

    def _age_robots(self, now_ns: int) -> list[SafetyEvent]:
        stale = self._rt < now_ns - int(round(self.settings.robot_stale_s * NS_PER_S))
        if not stale.any():
            return []
        out: list[SafetyEvent] = []
        for i, j in zip(*np.nonzero(self._rs.active & stale[None, :]), strict=True):
            out.append(
                CollisionEvent(
                    "collision_end",
                    self._pids[i],
                    self._rids[j],
                    "robot",
                    now_ns,
                    int(self._rs.start_ns[i, j]),
                    float("nan"),
                    float(self._rs.min_distance[i, j]),
                    float(self.settings.proximity_m + self._rr[j]),
                    end_time_ns=int(self._rt[j]),
                )
            )
        keep = np.nonzero(~stale)[0].astype(np.intp)
        for j in np.nonzero(stale)[0]:
            del self._robots[self._rids[j]]
        self._rids = [self._rids[j] for j in keep]
        n = len(self._pids)
        self._rs = _resize(
            self._rs, (n, len(keep)), np.arange(n, dtype=np.intp), keep, proximity_state((n, len(keep)))
        )
        self._rx, self._ry, self._rr, self._rt = (
            self._rx[keep],
            self._ry[keep],
            self._rr[keep],
            self._rt[keep],
        )
        return out

    def _drop_people(self, keep: NDArray[np.intp]) -> None:
        self._pids = [self._pids[k] for k in keep]
        self._prow = {p: i for i, p in enumerate(self._pids)}
        self._px, self._py, self._psig, self._pt = (
            self._px[keep],
            self._py[keep],
            self._psig[keep],
            self._pt[keep],
        )
        n = len(keep)
        self._fs = _resize(
            self._fs,
            (n, len(self._fences)),
            keep,
            np.arange(len(self._fences), dtype=np.intp),
            fence_state((n, len(self._fences))),
        )
        self._rs = _resize(
            self._rs,
            (n, len(self._rids)),
            keep,
            np.arange(len(self._rids), dtype=np.intp),
            proximity_state((n, len(self._rids))),
        )
        self._pp = _resize(self._pp, (n, n), keep, keep, proximity_state((n, n)))

    def _fence_events(self, rows: NDArray[np.intp], infl: NDArray[np.float64]) -> list[SafetyEvent]:
        if rows.size == 0:
            return []
        d = self._geo.signed_distance(self._px[rows], self._py[rows])
        d = d - infl[rows, None] * self._uncertain[None, :]
        sub = FenceState(*(a[rows] for a in self._fs))
        t = self._pt[rows, None]
        step = fence_step(
            sub,
            d,
            np.ones(d.shape, bool),
            t,
            self._tol[None, :],
            self._timeout_ns[None, :],
            self._delay_ns[None, :],
        )
        for full, part in zip(self._fs, step.state, strict=True):
            full[rows] = part
        out: list[SafetyEvent] = []
        for a, j in zip(*np.nonzero(step.entered), strict=True):
            f = self._fences[j]
            tt = int(t[a, 0])
            out.append(
                FenceEvent(f.id, "region_entry", self._pids[rows[a]], tt, tt, f.kind, fence_name=f.name)
            )
        for a, j in zip(*np.nonzero(step.exited), strict=True):
            f = self._fences[j]
            t_in, t_out = int(step.entry_time_ns[a, j]), int(step.exit_time_ns[a, j])
            out.append(
                FenceEvent(
                    f.id,
                    "region_exit",
                    self._pids[rows[a]],
                    int(t[a, 0]),
                    t_in,
                    f.kind,
                    exit_time_ns=t_out,
                    dwell_s=(t_out - t_in) / NS_PER_S,
                    fence_name=f.name,
                )
            )
        return out

    def _robot_events(
        self, fresh_p: NDArray[np.bool_], fresh_r: NDArray[np.bool_], infl: NDArray[np.float64]
    ) -> list[SafetyEvent]:
        st = self.settings
        valid = fresh_p[:, None] | fresh_r[None, :]
        if not valid.any():
            return []
        center = np.hypot(self._px[:, None] - self._rx[None, :], self._py[:, None] - self._ry[None, :])
        d = center - infl[:, None]
        thr = st.proximity_m + self._rr[None, :]
        t = np.maximum(self._pt[:, None], self._rt[None, :])
        step = proximity_step(
            self._rs,
            center,
            d,
            thr,
            valid,
            t,
            st.proximity_end_tolerance_m,
            int(round(st.proximity_end_timeout_s * NS_PER_S)),
            int(round(st.colliding_interval_s * NS_PER_S)),
        )
        self._rs = step.state
        return self._collisions(step, center, t, thr, lambda j: (self._rids[j], "robot"))

    def _person_events(self, fresh_p: NDArray[np.bool_], infl: NDArray[np.float64]) -> list[SafetyEvent]:
        st = self.settings
        n = len(self._pids)
        upper = np.triu(np.ones((n, n), bool), 1)
        valid = (fresh_p[:, None] | fresh_p[None, :]) & upper
        center = np.hypot(self._px[:, None] - self._px[None, :], self._py[:, None] - self._py[None, :])
        d = center - infl[:, None] - infl[None, :]
        thr = np.full((1, 1), float(st.person_proximity_m or 0.0))
        t = np.maximum(self._pt[:, None], self._pt[None, :])
        step = proximity_step(
            self._pp,
            center,
            d,
            thr,
            valid,
            t,
            st.proximity_end_tolerance_m,
            int(round(st.proximity_end_timeout_s * NS_PER_S)),
            int(round(st.colliding_interval_s * NS_PER_S)),
        )
        self._pp = step.state
        return self._collisions(step, center, t, thr, lambda j: (self._pids[j], "person"))

    def _collisions(
        self,
        step: Any,
        center: NDArray[np.float64],
        t: NDArray[np.int64],
        thr: NDArray[np.float64],
        other: Any,
    ) -> list[SafetyEvent]:
        out: list[SafetyEvent] = []
        thr_b = np.broadcast_to(thr, center.shape)
        for kind, mask in (
            ("collision_start", step.started),
            ("colliding", step.colliding),
            ("collision_end", step.ended),
        ):
            for i, j in zip(*np.nonzero(mask), strict=True):
                b_id, b_type = other(j)
                a_id = self._pids[i]
                if b_type == "person" and b_id < a_id:
                    a_id, b_id = b_id, a_id
                start = (
                    int(step.state.start_ns[i, j])
                    if kind != "collision_end"
                    else int(step.start_time_ns[i, j])
                )
                out.append(
                    CollisionEvent(
                        kind,
                        a_id,
                        b_id,
                        b_type,
                        int(t[i, j]),
                        start,
                        float(center[i, j]),
                        float(
                            step.min_distance[i, j]
                            if kind == "collision_end"
                            else step.state.min_distance[i, j]
                        ),
                        float(thr_b[i, j]),
                        end_time_ns=int(step.end_time_ns[i, j]) if kind == "collision_end" else None,
                    )
                )
        return out


P = TypeVar("P", PersonPose, RobotState)


def _rounds(items: Sequence[P]) -> list[list[P]]:
    """Split into rounds in which each id appears once: round k holds each id's k-th item by time."""
    by_id: dict[str, list[P]] = {}
    for it in items:
        by_id.setdefault(it.id, []).append(it)
    if all(len(v) == 1 for v in by_id.values()):
        return [list(items)] if items else []
    out: list[list[P]] = []
    for v in by_id.values():
        for k, it in enumerate(sorted(v, key=lambda i: i.t_ns)):
            if k == len(out):
                out.append([])
            out[k].append(it)
    return out


_RANK = {"region_exit": 0, "collision_end": 1, "region_entry": 2, "collision_start": 3, "colliding": 4}


def _order(ev: SafetyEvent) -> tuple[int, int, str, str]:
    if isinstance(ev, FenceEvent):
        return (ev.time_ns, _RANK[ev.event_type], ev.trackable_id, ev.fence_id)
    return (ev.time_ns, _RANK[ev.collision_type], ev.a_id, ev.b_id)


__all__ = ["PersonPose", "RobotState", "SafetyEvaluator", "pose_sigma", "UNSET"]
