"""Safety on the live map (issue 11): fences as filled polygons coloured by kind, robots with their
radius, rings around persons inside a danger fence or in a proximity alert, and the events panel.
Data from a real :class:`SafetyEvaluator` through the adapter; a real viser server; one test in
headless Chromium that also saves docs/img/livemap-safety.png."""

from __future__ import annotations

import dataclasses
import math
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from browser import (
    ARTIFACTS,
    VIEWPORT,
    blob_near,
    browser_page,
    color_mask,
    dismiss_viser_toasts,
    have_chromium,
    project,
    screenshot,
)
from helpers import free_port
from shapely.geometry import Polygon

from loggers.fleet import DEMO_FENCES, DEMO_FLEET, agv_state
from loggers.sim import warehouse_site
from server.safety import SafetyState
from tracker.safety import PersonPose, RobotState, SafetyEvaluator, parse_fence
from tracker.units import NS_PER_S
from web.adapter import RuntimeAdapter
from web.livemap import LiveMap, LiveMapSettings, MapPerson, fence_mesh, site_extent, top_view_camera
from web.livemap.safety import fence_color
from web.livemap.settings import ALERT_RING_COLOR, DANGER_RING_COLOR, FENCE_COLORS, ROBOT_ALERT_COLOR

ROOT = Path(__file__).resolve().parents[1]
T0 = 1_700_000_000 * NS_PER_S
#: Seconds into the fleet's schedule: agv-1 mid-way along the middle aisle, clear of every fence.
AGV_T = 15.0
#: A work area in the cross aisle, beside the demo's danger and restricted fences.
WORK = {"name": "picking", "kind": "work", "region": {"type": "Polygon",
        "coordinates": [[[23.0, 6.0], [33.0, 6.0], [33.0, 8.2], [23.0, 8.2]]]}}  # fmt: skip


class _Svc:
    """What the adapter reads of ``server.safety.SafetyService``: ``state`` and ``evaluator``."""

    def __init__(self, ev: SafetyEvaluator, recent: list[Any]) -> None:
        self.evaluator = ev
        self.state = SafetyState(
            fences=ev.fences,
            robots=tuple(ev.robots()),
            inside={p: tuple(ev.inside(p)) for p in ev.persons() if ev.inside(p)},
            in_alert=frozenset(ev.in_alert()),
            recent=tuple(recent),
        )


class _Store:
    def persons(self) -> list[Any]:
        return [
            type("P", (), {"id": pid, "name": name})()
            for pid, name in (("ada", "Ada"), ("ben", "Ben"), ("cleo", "Cleo"))
        ]


def scenario() -> tuple[_Svc, list[MapPerson], int]:
    """Ada walks into the south dock (danger), Ben stands next to agv-1, Cleo works in the picking area.

    Evaluated by the real evaluator for 4 s at 10 Hz; returns the service stand-in, the persons as the
    map gets them, and the time of the last step (ns).
    """
    fences = [parse_fence(fid, body) for fid, body in {**DEMO_FENCES, "picking": WORK}.items()]
    ev = SafetyEvaluator(fences=fences)
    events: list[Any] = []
    t = T0
    for k in range(41):
        t = T0 + k * NS_PER_S // 10
        ada = (15.0 + 0.1 * k, 2.0)  # from x=15 to x=19: into dock-south (x > 17.5)
        robots = []
        for r in DEMO_FLEET:
            x, y, h, v = agv_state(r, AGV_T)
            robots.append(RobotState(r.id, t, x, y, h, r.radius_m, v))
        ax, ay, _, _ = agv_state(DEMO_FLEET[0], AGV_T)
        poses = [
            PersonPose("ada", t, *ada, 0.2),
            PersonPose("ben", t, ax + 1.5, ay + 0.4, 0.2),
            PersonPose("cleo", t, 27.0, 7.0, 0.2),
        ]
        events += ev.update(t, poses, robots)
    ben_xy = (ax + 1.5, ay + 0.4)
    views = [
        MapPerson(
            "ada",
            "Ada",
            19.0,
            2.0,
            heading=0.0,
            cov=np.diag([0.04, 0.04, 0.01]),
            activity="motion",
            speed=1.0,
        ),
        MapPerson("ben", "Ben", *ben_xy, heading=1.5, cov=np.diag([0.04, 0.04, 0.01]), activity="still"),
        MapPerson("cleo", "Cleo", 27.0, 7.0, heading=3.0, cov=np.diag([0.04, 0.04, 0.01]), activity="still"),
    ]
    return _Svc(ev, events), views, t


def test_fence_mesh_fills_a_concave_polygon_with_a_hole_exactly() -> None:
    outer = np.array([[0, 0], [10, 0], [10, 10], [6, 10], [6, 4], [0, 4]], dtype=float)  # an L
    hole = np.array([[7, 1], [9, 1], [9, 3], [7, 3]], dtype=float)
    verts, faces = fence_mesh((outer, hole))
    tri = verts[faces][:, :, :2].astype(float)
    cross = (tri[:, 1, 0] - tri[:, 0, 0]) * (tri[:, 2, 1] - tri[:, 0, 1]) - (tri[:, 1, 1] - tri[:, 0, 1]) * (
        tri[:, 2, 0] - tri[:, 0, 0]
    )
    assert np.all(cross > 0)  # every triangle faces up
    assert 0.5 * cross.sum() == pytest.approx(Polygon(outer, [hole]).area)  # 40 + 24 - 4: nothing more
    centroids = tri.mean(axis=1)
    assert not np.any(
        (centroids[:, 0] > 7) & (centroids[:, 0] < 9) & (centroids[:, 1] > 1) & (centroids[:, 1] < 3)
    )


def test_adapter_turns_the_service_state_into_fences_robots_highlights_and_event_rows() -> None:
    svc, _, t = scenario()
    ad = RuntimeAdapter(None, _Store(), clock=lambda: t, safety=lambda: svc)
    sv = ad.safety_view()
    assert sv is not None
    assert {f.id: f.kind for f in sv.fences} == {
        "charger-east": "danger", "dock-south": "danger", "battery-room": "restricted", "picking": "work",
    }  # fmt: skip
    circle = next(f for f in sv.fences if f.id == "charger-east")
    assert np.allclose(np.hypot(*(circle.rings[0] - (37.0, 12.1)).T), 2.0)
    assert sv.in_danger == {"ada"}  # cleo is in a work area: not highlighted
    assert sv.in_alert == {"ben"}
    robots = {r.id: r for r in sv.robots}
    assert robots["agv-1"].in_alert and not robots["agv-3"].in_alert
    assert robots["agv-3"].radius_m == 0.8
    assert any("Ada enters dock south (danger)" in r for r in sv.events)
    assert any("Ben near agv-1" in r for r in sv.events)
    assert ad.safety_view().fences is sv.fences  # the fence views are built once per fence set
    assert RuntimeAdapter(None, _Store(), safety=lambda: None).safety_view() is None


def test_event_rows_are_newest_first_by_the_events_times_not_the_order_they_came_in() -> None:
    svc, _, t = scenario()
    late = svc.state.recent[0]  # the oldest event, emitted again last (a person whose poses lag)
    svc.state = dataclasses.replace(svc.state, recent=(*svc.state.recent[1:], late))
    ad = RuntimeAdapter(None, _Store(), clock=lambda: t, safety=lambda: svc)
    rows = ad.safety_view().events
    times = [time.strptime(r.split(" ", 1)[0], "%H:%M:%S") for r in rows]
    assert late.time_ns < max(e.time_ns for e in svc.state.recent)  # came in last, not the newest
    assert times == sorted(times, reverse=True)


@pytest.fixture
def live_safety() -> Any:
    svc, views, t = scenario()
    ad = RuntimeAdapter(None, _Store(), clock=lambda: t, safety=lambda: svc)
    m = LiveMap(warehouse_site(), lambda: views, port=free_port(), safety_source=ad.safety_view)
    m.start()
    m._stop.set()
    m._thread.join()
    yield m, views
    m.stop()


def test_the_map_draws_fences_by_kind_robots_by_radius_and_rings_around_persons_at_risk(live_safety) -> None:
    m, views = live_safety
    m.update_once()
    layer = m.safety
    assert layer.fence_ids == ["charger-east", "dock-south", "battery-room", "picking"]
    meshes = [n for n in layer.fence_nodes if type(n).__name__ == "MeshHandle"]
    assert [tuple(n.color) for n in meshes] == [
        FENCE_COLORS["danger"], FENCE_COLORS["danger"], FENCE_COLORS["restricted"], FENCE_COLORS["work"]
    ]  # fmt: skip
    assert all(0 < n.opacity < 1 for n in meshes)  # translucent
    scales = layer.robot_discs.batched_scales
    assert np.allclose(scales[:3, 0], [r.radius_m for r in DEMO_FLEET]) and np.all(scales[3:] == 0)
    assert tuple(layer.robot_discs.batched_colors[0]) == ROBOT_ALERT_COLOR
    assert layer.highlighted == {"ada": "danger", "ben": "alert"}
    rings = {tuple(np.round(p[:2], 3)): tuple(c) for p, c, s in zip(
        layer.rings.batched_positions, layer.rings.batched_colors, layer.rings.batched_scales, strict=True
    ) if s[0] > 0}  # fmt: skip
    assert rings == {
        (19.0, 2.0): DANGER_RING_COLOR,
        tuple(np.round((views[1].x, views[1].y), 3)): ALERT_RING_COLOR,
    }
    assert "Ada enters dock south" in m.panel.events_md.content
    assert set(layer.robot_labels) == {"agv-1", "agv-2", "agv-3"}
    nodes_before = list(layer.fence_nodes)
    m.update_once()
    assert layer.fence_nodes == nodes_before  # unchanged fences are not sent again


def test_in_replay_the_map_keeps_the_fences_but_shows_no_live_robots_or_rings(live_safety) -> None:
    m, views = live_safety
    m.update_once()
    m.replay.session = object()  # replaying: the robots and alerts of now do not belong to then
    try:
        m.safety.draw(m.current_safety(), views, live=not m.replaying)
    finally:
        m.replay.session = None
    assert np.all(m.safety.robot_discs.batched_scales == 0)
    assert m.safety.highlighted == {} and len(m.safety.fence_nodes) == 12


@pytest.mark.browser
@pytest.mark.slow
@pytest.mark.skipif(not have_chromium(), reason="needs /usr/bin/chromium and playwright")
def test_fences_and_robots_show_in_headless_chromium_and_make_the_readme_picture(live_safety) -> None:
    m, views = live_safety
    m.update_once()
    s = LiveMapSettings()
    with browser_page() as page:
        page.goto(m.url)
        page.get_by_text("Safety events").first.wait_for(timeout=60_000)
        dismiss_viser_toasts(page)
        end = time.monotonic() + 40.0
        ext = site_extent(warehouse_site())
        aspect = VIEWPORT["width"] / VIEWPORT["height"]
        inset = s.panel_width_px / VIEWPORT["width"]
        pos, look, up = top_view_camera(ext, s.top_view_fov_rad, aspect, s.view_margin_m, inset)
        checks = {"dock-south": ((20.0, 1.2), "danger"), "battery-room": ((37.2, 22.5), "restricted"),
                  "picking": ((25.0, 7.0), "work")}  # fmt: skip
        while True:
            m.update_once()
            img = screenshot(page, "livemap-safety")
            found = {}
            for fid, ((x, y), kind) in checks.items():
                u, v = project(
                    (x, y, 0.0), pos, look, s.top_view_fov_rad, VIEWPORT["width"], VIEWPORT["height"], up
                )
                # a translucent fill over the white floor: the fence colour, lightened
                c = np.array(fence_color(kind), dtype=float)
                lit = tuple(int(x) for x in c + (1 - s.fence_opacity) * (255 - c))
                found[fid] = blob_near(color_mask(img, [lit], 60), u, v, 12)[0]
            robot_px = color_mask(img, [ROBOT_ALERT_COLOR], 60)
            ax, ay, _, _ = agv_state(DEMO_FLEET[0], AGV_T)
            ru, rv = project(
                (ax, ay, 0.5), pos, look, s.top_view_fov_rad, VIEWPORT["width"], VIEWPORT["height"], up
            )
            n_robot = blob_near(robot_px, ru, rv, 20)[0]
            if (min(found.values()) >= 30 and n_robot >= 30) or time.monotonic() > end:
                break
            time.sleep(1.0)
        time.sleep(6.0)  # labels come in last with software WebGL; the README picture has them
        dismiss_viser_toasts(page)
        m.update_once()
        screenshot(page, "livemap-safety")
    (ROOT / "docs" / "img").mkdir(parents=True, exist_ok=True)
    shutil.copyfile(ARTIFACTS / "livemap-safety.png", ROOT / "docs" / "img" / "livemap-safety.png")
    assert min(found.values()) >= 30, f"fence fills not seen where they are: {found}"
    assert n_robot >= 30, f"the alerted robot is not drawn at ({ru:.0f}, {rv:.0f}): {n_robot} px"
    assert math.isfinite(ru)
