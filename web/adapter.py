"""From the server's runtime and store to what the live map draws.

The runtime keeps only each person's latest view (``server.runtime.PersonView``: a tracker snapshot
copy, the last fused pose, the last receive time); the map wants trails and recent fixes too. The
:class:`RuntimeAdapter` samples those views (from the map's thread, at the map's rate) and keeps a
short history per person: fused positions (the trail), PDR-only positions, raw UWB fixes and the
fixes the filter rejected. Rejected fixes are recognised by the tracker's ``uwb_gated`` counter
going up while its latest fix changed; when several fixes arrive between two samples only the
newest is seen, so the layers are a sampled view, not a complete record (the store has that).

It also reads stored sessions for the map's replay panel, and the safety service's published state
(:attr:`server.safety.SafetyService.state`, a copy replaced whole: fences, robots, who is inside which
fence, who is in an alert, the last events) for the map's fences, robots, highlights and events panel. It builds the values of ``web/views.py``
and does not import the map; :func:`web.livemap.hook.attach` puts the two together.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tracker.types import Site
from tracker.units import NS_PER_S as NS
from web.views import FenceView, MapPerson, ReplaySession, ReplayTrack, RobotView, SafetyView

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class AdapterSettings:
    """history_s: how much trail and layer history is kept.  max_points: per person and kind.
    names_refresh_s: how often person names are re-read from the store.
    site_check_s: how often the stored site is compared with what the map shows.
    danger_kinds: fence kinds whose occupants the map highlights.  circle_segments: vertices of a
    circular fence's outline (a 1 m circle drawn with 48 is off by < 3 mm).
    event_types_shown: the event types listed in the map's panel ('colliding' repeats while an alert
    lasts, so it is left out)."""

    history_s: float = 300.0
    max_points: int = 4000
    names_refresh_s: float = 5.0
    site_check_s: float = 2.0
    danger_kinds: tuple[str, ...] = ("danger",)
    circle_segments: int = 48
    event_types_shown: tuple[str, ...] = ("region_entry", "region_exit", "collision_start", "collision_end")


@dataclass
class _History:
    trail: deque[tuple[int, float, float]] = field(default_factory=deque)  # (pose t_ns, x, y)
    pdr: deque[tuple[int, float, float]] = field(default_factory=deque)  # (server ns, x, y)
    uwb: deque[tuple[int, float, float]] = field(default_factory=deque)
    gated: deque[tuple[int, float, float]] = field(default_factory=deque)
    last_pose_t: int | None = None
    last_pdr: tuple[float, float] | None = None
    last_uwb: tuple[float, float] | None = None
    gated_count: int = 0


def _push(d: deque[tuple[int, float, float]], item: tuple[int, float, float], cut: int, cap: int) -> None:
    d.append(item)
    while d and (d[0][0] < cut or len(d) > cap):
        d.popleft()


def _xy(d: deque[tuple[int, float, float]], since: int) -> np.ndarray:
    pts = [(x, y) for t, x, y in d if t >= since]
    return np.asarray(pts, dtype=float).reshape(-1, 2)


class RuntimeAdapter:
    """Runtime views -> ``MapPerson`` list; the store -> replay sessions.

    runtime: ``server.runtime.Runtime`` (``views()``, ``site``).  store: ``server.store.Store``.
    clock: server time in epoch ns (a parameter for tests).  safety: returns the running
    ``server.safety.SafetyService`` or None (it starts after the map is attached).
    """

    def __init__(
        self,
        runtime: Any,
        store: Any,
        settings: AdapterSettings | None = None,
        clock: Callable[[], int] = time.time_ns,
        safety: Callable[[], Any] | None = None,
    ) -> None:
        self.runtime = runtime
        self.store = store
        self.safety_source = safety
        self._fences_key: object = None
        self._fence_views: tuple[FenceView, ...] = ()
        self.settings = settings or AdapterSettings()
        self.clock = clock
        self._hist: dict[str, _History] = {}
        self._names: dict[str, str] = {}
        self._names_t = -math.inf

    def _name(self, person_id: str) -> str:
        now = time.monotonic()
        if person_id not in self._names or now - self._names_t > self.settings.names_refresh_s:
            try:
                self._names = {p.id: (p.name or p.id) for p in self.store.persons()}
            except Exception:  # noqa: BLE001 - a busy store must not break the map
                log.debug("cannot read person names", exc_info=True)
            self._names_t = now
        return self._names.get(person_id, person_id)

    def views(self) -> list[MapPerson]:
        """The current persons with trails (the map's ``source``)."""
        s = self.settings
        now = self.clock()
        keep_ns = int(s.history_s * NS)
        out: list[MapPerson] = []
        live = self.runtime.views()
        for pid in [p for p in self._hist if p not in live]:
            del self._hist[pid]
        for pid, v in live.items():
            snap = v.snapshot
            pose = v.last_pose
            if snap is None or snap.t_ns is None:
                continue
            age = None if v.last_received_ns is None else (now - v.last_received_ns) / NS
            if snap.relative:
                # A track started with no UWB is not on the site: listed, not drawn (x, y NaN).
                out.append(
                    MapPerson(
                        person_id=pid,
                        name=self._name(pid),
                        x=float("nan"),
                        y=float("nan"),
                        activity=snap.activity,
                        speed=float(snap.speed),
                        data_age_s=float(age) if age is not None else float("inf"),
                    )
                )
                continue
            h = self._hist.setdefault(pid, _History())
            x, y = float(snap.x), float(snap.y)
            if not (math.isfinite(x) and math.isfinite(y)):
                continue
            if h.last_pose_t != snap.t_ns:
                h.last_pose_t = snap.t_ns
                _push(h.trail, (snap.t_ns, x, y), snap.t_ns - keep_ns, s.max_points)
            if snap.pdr_xy is not None and snap.pdr_xy != h.last_pdr:
                h.last_pdr = snap.pdr_xy
                _push(h.pdr, (now, *snap.pdr_xy), now - keep_ns, s.max_points)
            gated = int(snap.counters.get("uwb_gated", 0))
            if snap.last_uwb_xy is not None and snap.last_uwb_xy != h.last_uwb:
                h.last_uwb = snap.last_uwb_xy
                target = h.gated if gated > h.gated_count else h.uwb
                _push(target, (now, *snap.last_uwb_xy), now - keep_ns, s.max_points)
            h.gated_count = gated
            t_arr = np.fromiter((t for t, _, _ in h.trail), dtype=np.int64, count=len(h.trail))
            trail = np.asarray([(a, b) for _, a, b in h.trail], dtype=float).reshape(-1, 2)
            layer_since = now - keep_ns
            out.append(
                MapPerson(
                    person_id=pid,
                    name=self._name(pid),
                    x=x,
                    y=y,
                    heading=float(snap.heading),
                    cov=np.asarray(snap.cov, dtype=float),
                    activity=snap.activity,
                    speed=float(snap.speed),
                    data_age_s=float(age) if age is not None else float("inf"),
                    trail=trail,
                    trail_age_s=(snap.t_ns - t_arr) / NS,
                    uwb_fixes=_xy(h.uwb, layer_since),
                    pdr_trail=_xy(h.pdr, layer_since) if pose is not None or h.pdr else None,
                    gated_fixes=_xy(h.gated, layer_since),
                )
            )
        return out

    # ------------------------------------------------------------------ replay

    def sessions(self) -> list[tuple[str, str]]:
        """Stored sessions as (id, label), newest first."""
        items = []
        for s in self.store.sessions():
            who = self._name(s.person_id) if s.person_id else s.device_id
            when = time.strftime("%Y-%m-%d %H:%M", time.localtime((s.started_ns or s.first_received_ns) / NS))
            items.append((s.id, f"{who} {when}"))
        return items

    def load_session(self, session_id: str) -> ReplaySession:
        """A stored session's fused, PDR-only and UWB tracks."""
        info = self.store.session(session_id)
        out = self.store.session_output(session_id)
        by: dict[str, list[Any]] = {"fused": [], "pdr": [], "uwb": []}
        for p in out.poses:
            if p.source in by and math.isfinite(p.x) and math.isfinite(p.y):
                by[p.source].append(p)
        for k in by:
            by[k].sort(key=lambda p: p.t_ns)
        fused = by["fused"]
        pid = info.person_id or info.device_id

        def arr(poses: list[Any]) -> tuple[np.ndarray, np.ndarray]:
            t = np.asarray([p.t_ns for p in poses], dtype=np.int64)
            return t, np.asarray([(p.x, p.y) for p in poses], dtype=float).reshape(-1, 2)

        t, xy = arr(fused)
        pdr_t, pdr_xy = arr(by["pdr"])
        uwb_t, uwb_xy = arr(by["uwb"])
        track = ReplayTrack(
            person_id=pid,
            name=self._name(pid),
            t_ns=t,
            xy=xy,
            heading=np.asarray([p.heading if math.isfinite(p.heading) else 0.0 for p in fused], dtype=float),
            activity=tuple(p.activity for p in fused),
            pdr_t_ns=pdr_t,
            pdr_xy=pdr_xy,
            uwb_t_ns=uwb_t,
            uwb_xy=uwb_xy,
        )
        return ReplaySession(session_id, (track,) if len(t) else ())

    def site(self) -> Site | None:
        """The site the runtime currently uses (changes after ``PUT /api/v1/site``)."""
        return getattr(self.runtime, "site", None) or self.store.site()

    # ------------------------------------------------------------------ safety

    def safety_view(self) -> SafetyView | None:
        """Fences, robots, highlights and recent events from the safety service (None without one)."""
        svc = self.safety_source() if self.safety_source is not None else None
        state = getattr(svc, "state", None)
        if state is None:
            return None
        s = self.settings
        if state.fences is not self._fences_key:
            self._fences_key = state.fences
            self._fence_views = tuple(fence_view(f, s.circle_segments) for f in state.fences)
        kinds = {f.id: f.kind for f in state.fences}
        now = self.clock()
        robots = tuple(
            RobotView(
                r.id,
                float(r.x),
                float(r.y),
                float(r.heading_rad),
                float(r.radius_m if r.radius_m is not None else svc.evaluator.settings.robot_radius_m),
                r.id in state.in_alert,
                max(0.0, (now - r.t_ns) / NS),
            )
            for r in state.robots
        )
        robot_ids = {r.id for r in robots}
        in_danger = frozenset(
            p for p, fs in state.inside.items() if any(kinds.get(f) in s.danger_kinds for f in fs)
        )
        # Newest first by the events' own times: the service emits them as each person's poses
        # come in, and one person's may come later than another's (or a fence exit is decided a
        # moment after the position that ended the stay), so emission order is not time order.
        # Ties: the later emitted first.
        rows = tuple(
            self._event_row(ev, state.fences)
            for ev in sorted(reversed(state.recent), key=lambda e: e.time_ns, reverse=True)
            if getattr(ev, "event_type", None) in s.event_types_shown
            or getattr(ev, "collision_type", None) in s.event_types_shown
        )
        return SafetyView(
            fences=self._fence_views,
            robots=robots,
            in_danger=in_danger,
            in_alert=frozenset(state.in_alert - robot_ids),
            events=rows,
            fences_key=self._fences_key,
        )

    def _event_row(self, ev: Any, fences: Any) -> str:
        """One line of the events panel: local time, what, who, where or how close."""
        when = time.strftime("%H:%M:%S", time.localtime(ev.time_ns / NS))
        if hasattr(ev, "event_type"):
            name = ev.fence_name or next((f.name for f in fences if f.id == ev.fence_id), "") or ev.fence_id
            what = "enters" if ev.event_type == "region_entry" else "leaves"
            dwell = f" after {ev.dwell_s:.0f} s" if ev.dwell_s is not None else ""
            return f"{when} {self._name(ev.trackable_id)} {what} {name} ({ev.kind}){dwell}"
        other = self._name(ev.b_id) if ev.b_type == "person" else ev.b_id
        if ev.collision_type == "collision_start":
            return f"{when} {self._name(ev.a_id)} near {other}: {ev.center_distance:.1f} m"
        return f"{when} {self._name(ev.a_id)} clear of {other} (closest {ev.min_distance:.1f} m)"


def fence_view(fence: Any, circle_segments: int) -> FenceView:
    """A ``tracker.safety.Fence`` as rings of GF points (a circle as a polygon of ``circle_segments``)."""
    if fence.center is not None:
        a = np.linspace(0.0, 2 * math.pi, circle_segments, endpoint=False)
        cx, cy = fence.center
        ring = np.column_stack([cx + fence.radius_m * np.cos(a), cy + fence.radius_m * np.sin(a)])
        return FenceView(fence.id, fence.name, fence.kind, (ring,))
    rings = tuple(np.asarray(r, dtype=float).reshape(-1, 2) for r in fence.rings)
    return FenceView(fence.id, fence.name, fence.kind, rings)
