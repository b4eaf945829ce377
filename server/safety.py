"""The safety service (issue 11): fences, robots and proximity for the running server.

It owns one :class:`tracker.safety.SafetyEvaluator` and feeds it from the runtime's position stream
(the same omlox Locations ``WS /api/v1/stream/positions`` sends: fused poses, ``accuracy`` as σ)
and from ``POST /api/v1/ingest/robots``. Everything that touches the evaluator runs in the event
loop, so it needs no lock. Each event is, in this order: sent to the WebSocket subscribers, queued
for the store's writer (with the person's current session), queued for the webhooks, counted.

Fences: the site JSON's ``zones`` (ids ``zone:<name>``) and the fences of the API (stored; an API
fence with a zone's id replaces it). A change applies to every person at once. The site is
re-read from the runtime once per tick, so a ``PUT /api/v1/site`` reaches the fences within
``TICK_S``.

Attach with :func:`install` (``create_app`` does); routes get the service with :data:`SafetyDep`.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import math
import time
from collections import deque
from collections.abc import Sequence
from typing import Annotated, Any

from fastapi import Depends, FastAPI
from prometheus_client import Counter, Histogram
from starlette.requests import HTTPConnection

from server.errors import BadInput, Unavailable
from server.prometheus import LATENCY_BUCKETS
from server.store.safety import StoredEvent
from server.webhooks import WebhookSender
from tracker.safety import (
    CollisionEvent,
    Fence,
    FenceError,
    FenceEvent,
    PersonPose,
    RobotState,
    SafetyEvaluator,
    SafetyEvent,
    SafetySettings,
    event_kind,
    fences_from_site_zones,
)

log = logging.getLogger("humantrack.safety")

#: Period (s) of the service's housekeeping: robots aged out, site zones re-read.
TICK_S = 1.0
#: Position-stream queue size for the service (Locations lists); larger than a WebSocket client's,
#: because a lost position could be a lost alert.
POSITION_QUEUE_MAX = 100_000
#: Per-subscriber event queue (lists of events); a slow subscriber loses the oldest.
EVENT_QUEUE_MAX = 10_000
#: The stream names and the event kind each carries.
STREAMS = {"fence_events": "fence", "collision_events": "proximity"}
#: Events kept in memory for the live map's panel (the newest; the store has them all).
RECENT_EVENTS = 50
#: The state the map reads (:class:`SafetyState`) is re-published at most every PUBLISH_MIN_S (s),
#: after an update that raised events at most every PUBLISH_EVENT_MIN_S (s: the map's rings follow an
#: alert within a frame, but 300 persons' batches do not copy the state hundreds of times a second);
#: a fence change and the 1 s tick publish at once. A copy costs ~0.6 ms for 300 persons, 50 fences, 20 robots.
PUBLISH_MIN_S = 0.1
PUBLISH_EVENT_MIN_S = 0.02
#: SafetySettings fields that PUT /api/v1/safety/settings may set (all of them).
SETTING_FIELDS = {f.name for f in dataclasses.fields(SafetySettings)}


def settings_schema() -> dict[str, Any]:
    """JSON schema of ``PUT /api/v1/safety/settings``: SafetySettings' fields with the checks of
    :func:`safety_settings_from` and ``SafetySettings.__post_init__``, and ``webhooks``."""
    props: dict[str, Any] = {}
    for f in dataclasses.fields(SafetySettings):
        if f.name == "uncertain_kinds":
            props[f.name] = {"type": "array", "items": {"type": "string"}}
        elif f.name == "default_kind":
            props[f.name] = {"type": "string", "minLength": 1}
        elif f.name == "person_proximity_m":
            props[f.name] = {"anyOf": [{"type": "number", "exclusiveMinimum": 0}, {"type": "null"}]}
        elif f.name == "colliding_interval_s":
            props[f.name] = {"type": "number", "exclusiveMinimum": 0}
        else:
            props[f.name] = {"type": "number", "minimum": 0}
    props["webhooks"] = {"type": "array", "items": {"type": "string", "pattern": "^https?://"}}
    return {"properties": props, "additionalProperties": False}


def safety_settings_from(values: dict[str, Any]) -> SafetySettings:
    """SafetySettings from a JSON object; BadInput naming the field on an unknown or bad value."""
    if not isinstance(values, dict):
        raise BadInput("body: must be a JSON object", field="body")
    unknown = sorted(set(values) - SETTING_FIELDS)
    if unknown:
        raise BadInput(
            f"{unknown[0]}: unknown setting (known: {', '.join(sorted(SETTING_FIELDS))})", field=unknown[0]
        )
    kw = dict(values)
    if "uncertain_kinds" in kw:
        if not isinstance(kw["uncertain_kinds"], list) or not all(
            isinstance(k, str) for k in kw["uncertain_kinds"]
        ):
            raise BadInput("uncertain_kinds: must be a list of strings", field="uncertain_kinds")
        kw["uncertain_kinds"] = tuple(kw["uncertain_kinds"])
    for k, v in kw.items():
        if k in ("uncertain_kinds", "default_kind") or (k == "person_proximity_m" and v is None):
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise BadInput(f"{k}: must be a number", field=k)
    if "default_kind" in kw and (not isinstance(kw["default_kind"], str) or not kw["default_kind"]):
        raise BadInput("default_kind: must be a non-empty string", field="default_kind")
    try:
        return SafetySettings(**kw)
    except ValueError as e:
        field = str(e).split(":", 1)[0]
        raise BadInput(str(e), field=field) from e


@dataclasses.dataclass(frozen=True)
class SafetyState:
    """A copy of the service's state for readers in other threads (the live map): replaced whole,
    never changed. inside: person id -> ids of the fences they are in; in_alert: persons and robots
    in a proximity alert; recent: the last events, oldest first."""

    fences: tuple[Fence, ...] = ()
    robots: tuple[RobotState, ...] = ()
    inside: dict[str, tuple[str, ...]] = dataclasses.field(default_factory=dict)
    in_alert: frozenset[str] = frozenset()
    recent: tuple[SafetyEvent, ...] = ()
    published_ns: int = 0


class SafetyMetrics:
    """The service's Prometheus series, registered once per app (a restarted lifespan reuses them)."""

    def __init__(self, registry: Any) -> None:
        r = registry
        self.events_total = Counter(
            "humantrack_safety_events", "safety events raised", ["kind", "type"], registry=r
        )
        self.robot_states_total = Counter("humantrack_robot_states", "robot states ingested", registry=r)
        self.webhook_total = Counter(
            "humantrack_webhook_deliveries",
            "webhook deliveries by result (ok, retried, failed, dropped)",
            ["result"],
            registry=r,
        )
        self.event_latency = Histogram(
            "humantrack_safety_event_latency_seconds",
            "receipt of the data that caused an event to the event on the stream (approximate: tracker lag + "
            "the time since the pose was published)",
            buckets=LATENCY_BUCKETS,
            registry=r,
        )


class SafetyService:
    """See the module docstring. ``await start()`` in the event loop after the runtime, ``await stop()``."""

    def __init__(self, store: Any, runtime: Any, webhooks: Sequence[str], metrics: SafetyMetrics) -> None:
        self.store = store
        self.runtime = runtime
        self.cli_webhooks = tuple(webhooks)
        self.evaluator = SafetyEvaluator()
        self.settings_json: dict[str, Any] = {}
        self._api_fences: dict[str, Fence] = {}
        self._zone_fences: list[Fence] = []
        self._site: Any = None
        self._subs: list[tuple[str, asyncio.Queue[list[dict[str, Any]]]]] = []
        self._tasks: list[asyncio.Task[None]] = []
        self._positions: asyncio.Queue[list[dict[str, Any]]] | None = None
        self.webhooks = WebhookSender(())
        self.running = False
        self._recent: deque[SafetyEvent] = deque(maxlen=RECENT_EVENTS)
        self.state = SafetyState()
        self._published_mono = -math.inf
        m = metrics
        self.events_total, self.robot_states_total = m.events_total, m.robot_states_total
        self.webhook_total, self.event_latency = m.webhook_total, m.event_latency

    # ---------------------------------------------------------------- lifecycle

    async def start(self) -> None:
        stored = self.store.safety_settings()
        self.settings_json = stored
        settings = safety_settings_from({k: v for k, v in stored.items() if k != "webhooks"})
        self.evaluator = SafetyEvaluator(settings)
        self._api_fences = {f.id: f for f in self.store.fences()}
        self._site = self.runtime.site
        self._zone_fences = self._zones(self._site)
        self._apply_fences()
        self._restore_stays()
        await self._start_webhooks()
        self._positions = self.runtime.subscribe({"fused"}, maxsize=POSITION_QUEUE_MAX)
        self._tasks = [asyncio.ensure_future(self._consume()), asyncio.ensure_future(self._tick())]
        self.running = True

    async def stop(self) -> None:
        self.running = False
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await t
        if self._positions is not None:
            self.runtime.unsubscribe(self._positions)
        await self.webhooks.stop()

    async def _start_webhooks(self) -> None:
        await self.webhooks.stop()
        urls = [*self.cli_webhooks, *self.settings_json.get("webhooks", [])]
        self.webhooks = WebhookSender(urls, count=lambda result, n: self.webhook_total.labels(result).inc(n))
        await self.webhooks.start()

    # ---------------------------------------------------------------- fences and settings

    def fences(self) -> list[Fence]:
        """The fences in force: site zones, then API fences (an API fence replaces a zone of its id)."""
        out = {f.id: f for f in self._zone_fences}
        out.update(self._api_fences)
        return list(out.values())

    def fence(self, fence_id: str) -> Fence | None:
        return next((f for f in self.fences() if f.id == fence_id), None)

    async def put_fence(self, fence: Fence) -> None:
        await self.store.put_fence(fence)
        self._api_fences[fence.id] = fence
        self._apply_fences()

    async def delete_fence(self, fence_id: str) -> bool:
        found = await self.store.delete_fence(fence_id)
        self._api_fences.pop(fence_id, None)
        self._apply_fences()
        return found

    async def put_settings(self, values: dict[str, Any]) -> dict[str, Any]:
        hooks = values.get("webhooks", [])
        if not isinstance(hooks, list) or not all(
            isinstance(u, str) and u.startswith(("http://", "https://")) for u in hooks
        ):
            raise BadInput("webhooks: must be a list of http(s) URLs", field="webhooks")
        settings = safety_settings_from({k: v for k, v in values.items() if k != "webhooks"})
        await self.store.put_safety_settings(values)
        self.settings_json = dict(values)
        self.evaluator.set_settings(settings)
        self._apply_fences()
        await self._start_webhooks()
        return self.settings_view()

    def settings_view(self) -> dict[str, Any]:
        d = dataclasses.asdict(self.evaluator.settings)
        d["uncertain_kinds"] = list(d["uncertain_kinds"])
        d["webhooks"] = list(self.settings_json.get("webhooks", []))
        d["cli_webhooks"] = len(self.cli_webhooks)
        return d

    def _zones(self, site: Any) -> list[Fence]:
        if site is None or not site.zones:
            return []
        try:
            return fences_from_site_zones(site.zones, self.evaluator.settings.default_kind)
        except FenceError as e:
            log.warning("site zones not used as fences: %s", e)
            return []

    def _apply_fences(self) -> None:
        self.evaluator.set_fences(self.fences())
        self._publish(force=True)

    def _restore_stays(self) -> None:
        """Who is inside which fence, from the stored events (the entries without an exit), so that a
        restart raises no second region_entry for a person already inside."""
        stays = []
        for e in self.store.open_stays():
            d = e.omlox
            try:
                # an entry's time_ns is its entry time, in full ns (entry_time is rounded to ms)
                stays.append((str(d["trackable_id"]), str(d["fence_id"]), int(d["time_ns"])))
            except (KeyError, TypeError, ValueError):
                log.warning("stored fence event %s not restored", d.get("id"))
        n = self.evaluator.restore_inside(stays)
        if n:
            log.info("restored %d open fence stays from the stored events", n)
            self._publish(force=True)

    def _publish(self, force: bool = False, events: bool = False) -> None:
        """Replace :attr:`state` (rate-limited as the constants say, unless ``force``)."""
        now = time.monotonic()
        if not force and now - self._published_mono < (PUBLISH_EVENT_MIN_S if events else PUBLISH_MIN_S):
            return
        self._published_mono = now
        ev = self.evaluator
        self.state = SafetyState(
            fences=tuple(ev.fences),
            robots=tuple(ev.robots()),
            inside=ev.inside_all(),
            in_alert=frozenset(ev.in_alert()),
            recent=tuple(self._recent),
            published_ns=time.time_ns(),
        )

    # ---------------------------------------------------------------- inputs

    async def ingest_robots(
        self, source: str, message_id: str | None, received_ns: int, robots: Sequence[RobotState]
    ) -> bool:
        """Store one robots message; if new, evaluate and emit. Returns whether it was new."""
        stored = await self.store.ingest_robots(source, message_id, received_ns, robots)
        if stored:
            self.robot_states_total.inc(len(robots))
            events = self.evaluator.update(time.time_ns(), (), robots)
            self._emit(events, {})
            self._publish(events=bool(events))
            for _ in events:
                self.event_latency.observe((time.time_ns() - received_ns) / 1e9)
        return stored

    def _on_locations(self, locs: list[dict[str, Any]]) -> None:
        poses, lag = [], {}
        for loc in locs:
            props = loc.get("properties", {})
            pid = props.get("person_id")
            x, y = loc["position"]["coordinates"][:2]
            acc = loc.get("accuracy")
            poses.append(
                PersonPose(
                    pid,
                    int(props["time_ns"]),
                    float(x),
                    float(y),
                    float(acc) if acc is not None else math.nan,
                )
            )
            lag[pid] = loc.get("timestamp_sent")
        if not poses:
            return
        events = self.evaluator.update(time.time_ns(), poses, ())
        self._emit(events, lag)
        self._publish(events=bool(events))

    async def _consume(self) -> None:
        assert self._positions is not None
        while True:
            locs = await self._positions.get()
            try:
                self._on_locations(locs)
            except Exception:  # noqa: BLE001 - one bad batch must not stop the safety evaluation
                log.exception("safety evaluation failed")

    async def _tick(self) -> None:
        while True:
            await asyncio.sleep(TICK_S)
            try:
                if self.runtime.site is not self._site:
                    self._site = self.runtime.site
                    self._zone_fences = self._zones(self._site)
                    self._apply_fences()
                self._emit(self.evaluator.update(time.time_ns(), (), ()), {})
                self._publish(force=True)
            except Exception:  # noqa: BLE001
                log.exception("safety tick failed")

    # ---------------------------------------------------------------- outputs

    def _emit(self, events: list[SafetyEvent], sent: dict[str, Any]) -> None:
        if not events:
            return
        now = time.time_ns()
        by_kind: dict[str, list[dict[str, Any]]] = {"fence": [], "proximity": []}
        rows = []
        for ev in events:
            self._recent.append(ev)
            d = ev.to_omlox()
            kind = event_kind(ev)
            by_kind[kind].append(d)
            view = self.runtime.view(ev.persons[0])
            rows.append((ev, view.session_id if view is not None else None))
            typ = ev.event_type if isinstance(ev, FenceEvent) else ev.collision_type
            self.events_total.labels(kind, typ).inc()
            self.webhooks.offer(d)
            pid = ev.trackable_id if isinstance(ev, FenceEvent) else ev.a_id
            if pid in sent and view is not None:
                self.event_latency.observe(
                    (view.lag_s or 0.0) + max(0.0, (now - _parse_sent(sent[pid], now)) / 1e9)
                )
        for kind, q in list(self._subs):
            if by_kind[kind]:
                _offer(q, by_kind[kind])
        self.store.add_events(rows)

    def subscribe(self, kind: str) -> asyncio.Queue[list[dict[str, Any]]]:
        q: asyncio.Queue[list[dict[str, Any]]] = asyncio.Queue(maxsize=EVENT_QUEUE_MAX)
        self._subs.append((kind, q))
        return q

    def unsubscribe(self, q: asyncio.Queue[list[dict[str, Any]]]) -> None:
        self._subs = [s for s in self._subs if s[1] is not q]

    def events(self, **kw: Any) -> list[StoredEvent]:
        return self.store.events(**kw)

    def snapshot(self) -> dict[str, Any]:
        """For the map and GET /api/v1/robots: robots, who is in which fence, who is in an alert."""
        ev = self.evaluator
        return {
            "robots": [_robot_json(r, ev.settings.robot_radius_m) for r in ev.robots()],
            "inside": {p: ev.inside(p) for p in ev.persons() if ev.inside(p)},
            "in_alert": sorted(ev.in_alert()),
        }


def _parse_sent(ts: Any, default: int) -> int:
    """A Location's ``timestamp_sent`` (ISO 8601 with ms, UTC) as epoch ns."""
    if not isinstance(ts, str):
        return default
    import calendar

    try:
        main, frac = ts.rstrip("Z").split(".")
        return (
            calendar.timegm(time.strptime(main, "%Y-%m-%dT%H:%M:%S")) * 1_000_000_000
            + int(frac[:3]) * 1_000_000
        )
    except ValueError:
        return default


def _robot_json(r: RobotState, default_radius: float) -> dict[str, Any]:
    return {
        "id": r.id,
        "time_ns": r.t_ns,
        "x": r.x,
        "y": r.y,
        "heading_rad": None if math.isnan(r.heading_rad) else r.heading_rad,
        "radius_m": default_radius if r.radius_m is None else r.radius_m,
        "speed_mps": None if math.isnan(r.speed_mps) else r.speed_mps,
    }


def _offer(q: asyncio.Queue[list[dict[str, Any]]], msgs: list[dict[str, Any]]) -> None:
    if q.full():
        with contextlib.suppress(asyncio.QueueEmpty):
            q.get_nowait()
    q.put_nowait(msgs)


# ---------------------------------------------------------------- wiring


def install(app: FastAPI, webhooks: Sequence[str] = ()) -> None:
    """Create the service when the app starts (after the store and runtime), stop it first at the end."""
    metrics = SafetyMetrics(app.state.metrics.registry)
    running: list[SafetyService] = []  # a stack: tests may nest lifespans of one app

    async def started(app: FastAPI) -> None:
        svc = SafetyService(app.state.store, app.state.runtime, webhooks, metrics)
        running.append(svc)
        app.state.safety = svc
        await svc.start()

    async def stopping(app: FastAPI) -> None:
        if running:
            await running.pop().stop()
            app.state.safety = running[-1] if running else None

    app.state.on_started.insert(0, started)
    app.state.on_stopping.append(stopping)


async def get_safety(conn: HTTPConnection) -> SafetyService:
    svc = getattr(conn.app.state, "safety", None)
    if svc is None or not svc.running:
        raise Unavailable("the safety service is not running")
    return svc


SafetyDep = Annotated[SafetyService, Depends(get_safety)]

__all__ = ["CollisionEvent", "SafetyDep", "SafetyService", "SafetyState", "install", "safety_settings_from"]
