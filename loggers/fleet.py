"""A simulated robot fleet for the demo and the tests: AGVs that drive along the aisles of
``loggers.sim.warehouse_site`` and stop, posted to ``POST /api/v1/ingest/robots``, and the danger
zones around their stations.

:func:`agv_state` is pure (the route and a time in, a state out); :class:`FleetStream` posts the
fleet's states at ``FLEET_HZ`` through real HTTP, paced to the wall clock, like the demo's workers.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Any

import httpx

from tracker.units import NS_PER_S

#: How often the fleet manager reports (Hz); real ones send 1–10 Hz.
FLEET_HZ = 5.0
#: HTTP timeout of the fleet manager (s).
HTTP_TIMEOUT_S = 10.0


@dataclass(frozen=True)
class AgvRoute:
    """An AGV driving ``waypoints`` (m, site frame) to the end and back, forever, at ``speed_mps``,
    stopping ``stop_s`` at each end (loading, charging). ``radius_m``: the robot's footprint."""

    id: str
    waypoints: tuple[tuple[float, float], ...]
    speed_mps: float = 1.0
    stop_s: float = 6.0
    radius_m: float = 0.6
    phase_s: float = 0.0

    def _legs(self) -> list[float]:
        return [math.dist(a, b) for a, b in zip(self.waypoints, self.waypoints[1:], strict=False)]

    @property
    def period_s(self) -> float:
        """One round trip: out, stop, back, stop (s)."""
        return 2 * (sum(self._legs()) / self.speed_mps + self.stop_s)


def agv_state(route: AgvRoute, t_s: float) -> tuple[float, float, float, float]:
    """(x, y, heading_rad, speed_mps) of the AGV ``t_s`` seconds into its schedule."""
    legs = route._legs()
    length = sum(legs)
    drive = length / route.speed_mps
    u = (t_s + route.phase_s) % route.period_s
    pts = list(route.waypoints)
    if u < drive:
        s = u * route.speed_mps
    elif u < drive + route.stop_s:
        return (*pts[-1], _heading(pts[-2], pts[-1]), 0.0)
    elif u < 2 * drive + route.stop_s:
        s = length - (u - drive - route.stop_s) * route.speed_mps
    else:
        return (*pts[0], _heading(pts[1], pts[0]), 0.0)
    back = u >= drive
    for (a, b), d in zip(zip(pts, pts[1:], strict=False), legs, strict=True):
        if s <= d or (a, b) == (pts[-2], pts[-1]):
            f = min(max(s / d, 0.0), 1.0) if d > 0 else 0.0
            x, y = a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])
            h = _heading(b, a) if back else _heading(a, b)
            return (x, y, h, route.speed_mps)
        s -= d
    raise AssertionError("unreachable")


def _heading(a: tuple[float, float], b: tuple[float, float]) -> float:
    return math.atan2(b[1] - a[1], b[0] - a[0])


#: The demo fleet in ``loggers.sim.warehouse_site``: one AGV along the middle aisle (y = 12.1), one
#: along the cross aisle (x = 20), one along the front aisle (y = 2): where the demo's workers walk.
DEMO_FLEET: tuple[AgvRoute, ...] = (
    AgvRoute("agv-1", ((3.0, 12.1), (37.0, 12.1)), speed_mps=1.0, stop_s=8.0),
    AgvRoute("agv-2", ((20.0, 2.0), (20.0, 22.5)), speed_mps=0.8, stop_s=6.0, phase_s=10.0),
    AgvRoute("agv-3", ((5.0, 2.0), (35.0, 2.0)), speed_mps=1.2, stop_s=10.0, radius_m=0.8, phase_s=25.0),
)

#: Danger zones around the fleet's stops (where the AGVs load and charge) and a restricted area, as
#: omlox Fence bodies keyed by fence id.
DEMO_FENCES: dict[str, dict[str, Any]] = {
    "charger-east": {
        "name": "charger east",
        "kind": "danger",
        "region": {"type": "Point", "coordinates": [37.0, 12.1]},
        "radius": 2.0,
    },
    "dock-south": {
        "name": "dock south",
        "kind": "danger",
        "region": {"type": "Polygon", "coordinates": [[[17.5, 0.5], [22.5, 0.5], [22.5, 3.5], [17.5, 3.5]]]},
    },
    "battery-room": {
        "name": "battery room",
        "kind": "restricted",
        "region": {
            "type": "Polygon",
            "coordinates": [[[35.0, 20.5], [39.5, 20.5], [39.5, 24.5], [35.0, 24.5]]],
        },
    },
}


def fleet_message(routes: tuple[AgvRoute, ...], t_ns: int, t0_ns: int, message_id: int) -> dict[str, Any]:
    """The ``POST /api/v1/ingest/robots`` body for the fleet at ``t_ns`` (schedule started at ``t0_ns``)."""
    robots = []
    for r in routes:
        x, y, h, v = agv_state(r, (t_ns - t0_ns) / NS_PER_S)
        robots.append(
            {
                "id": r.id,
                "time_ns": t_ns,
                "x": round(x, 3),
                "y": round(y, 3),
                "heading_rad": round(h, 4),
                "radius_m": r.radius_m,
                "speed_mps": v,
            }
        )
    return {"source": "demo-fleet", "messageId": message_id, "robots": robots}


class FleetStream(threading.Thread):
    """Posts the fleet's states at ``FLEET_HZ`` to a server until ``stop`` is set."""

    def __init__(
        self,
        routes: tuple[AgvRoute, ...],
        base_url: str,
        token: str | None,
        stop: threading.Event,
        fences: bool = True,
    ) -> None:
        super().__init__(name="demo-fleet", daemon=True)
        self.routes = routes
        self.base_url = base_url.rstrip("/")
        self.token = token
        self.stop_event = stop
        self.fences = fences
        self.sent = 0
        self.acknowledged = 0
        self.last_error: str | None = None

    def run(self) -> None:
        headers = {"Authorization": f"Bearer {self.token}"} if self.token else {}
        t0 = time.time_ns()
        period = 1.0 / FLEET_HZ
        with httpx.Client(base_url=self.base_url, headers=headers, timeout=HTTP_TIMEOUT_S) as c:
            if self.fences:
                for fid, fence in DEMO_FENCES.items():
                    self._send(lambda fid=fid, fence=fence: c.put(f"/api/v1/fences/{fid}", json=fence))
            k = 0
            while not self.stop_event.is_set():
                k += 1
                body = fleet_message(self.routes, time.time_ns(), t0, k)
                self._send(lambda body=body: c.post("/api/v1/ingest/robots", json=body))
                self.stop_event.wait(max(0.0, t0 / NS_PER_S + k * period - time.time()))

    def _send(self, fn: Any) -> None:
        self.sent += 1
        try:
            r = fn()
        except httpx.HTTPError as e:
            self.last_error = str(e)
            return
        if r.status_code == 200:
            self.acknowledged += 1
        else:
            self.last_error = f"{r.status_code} {r.text[:200]}"
