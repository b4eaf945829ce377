"""The simulated AGV fleet: schedules that stay in the aisles, stop at the ends, raise real alerts,
and bodies the robots ingest route accepts."""

from __future__ import annotations

import time

import numpy as np
import pytest
from server_fixtures import client

from loggers.fleet import DEMO_FENCES, DEMO_FLEET, AgvRoute, agv_state, fleet_message
from loggers.sim import warehouse_site
from tracker.safety import PersonPose, RobotState, SafetyEvaluator, parse_fence


def test_an_agv_drives_out_stops_and_comes_back():
    r = AgvRoute("a", ((0.0, 0.0), (10.0, 0.0), (10.0, 5.0)), speed_mps=1.0, stop_s=4.0)
    assert r.period_s == pytest.approx(38.0)
    assert agv_state(r, 0.0)[:2] == pytest.approx((0.0, 0.0))
    assert agv_state(r, 12.0)[:2] == pytest.approx((10.0, 2.0))
    assert agv_state(r, 12.0)[2] == pytest.approx(np.pi / 2) and agv_state(r, 12.0)[3] == 1.0
    x, y, _, v = agv_state(r, 17.0)  # stopped at the end
    assert (x, y, v) == (10.0, 5.0, 0.0)
    x, y, h, _ = agv_state(r, 19.0 + 2.0)  # on the way back
    assert (x, y) == pytest.approx((10.0, 3.0)) and h == pytest.approx(-np.pi / 2)
    assert agv_state(r, 38.0)[:2] == pytest.approx((0.0, 0.0))


def test_the_demo_fleet_keeps_out_of_the_racks():
    site = warehouse_site()
    for r in DEMO_FLEET:
        for t in np.arange(0.0, r.period_s, 0.5):
            x, y, _, _ = agv_state(r, float(t))
            for k in site.racks:
                assert not (
                    k.xmin - r.radius_m < x < k.xmax + r.radius_m
                    and k.ymin - r.radius_m < y < k.ymax + r.radius_m
                ), (r.id, t)


def test_the_demo_fences_are_valid_and_an_agv_passing_a_worker_raises_an_alert():
    fences = [parse_fence(fid, body) for fid, body in DEMO_FENCES.items()]
    assert {f.kind for f in fences} == {"danger", "restricted"}
    ev = SafetyEvaluator(fences=fences)
    agv = DEMO_FLEET[0]
    t0 = 1_700_000_000_000_000_000
    out = []
    for k in range(int(agv.period_s * 10)):
        t = t0 + k * 100_000_000
        x, y, h, v = agv_state(agv, k / 10)
        out += ev.update(
            t, [PersonPose("picker", t, 20.0, 11.0, 0.2)], [RobotState(agv.id, t, x, y, h, agv.radius_m, v)]
        )
    types = [
        e.collision_type for e in out if hasattr(e, "collision_type") and e.collision_type != "colliding"
    ]
    assert types == ["collision_start", "collision_end"] * 2  # out and back


def test_fleet_messages_are_accepted_by_the_robots_route(tmp_path):
    with client(tmp_path) as c:
        now = time.time_ns()
        r = c.post("/api/v1/ingest/robots", json=fleet_message(DEMO_FLEET, now, now - 30 * 10**9, 1))
        assert r.status_code == 200 and r.json()["robots"] == len(DEMO_FLEET)
        for fid, body in DEMO_FENCES.items():
            assert c.put(f"/api/v1/fences/{fid}", json=body).status_code == 200
