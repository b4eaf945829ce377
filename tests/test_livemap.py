"""The live map: geometry it computes (ellipses, top view, trails, replay) and what it puts in the
viser scene for a given set of persons (a real viser server on a free port, no browser)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from browser import project
from helpers import free_port

from tracker.types import Anchor, Rack, Site, TrackerSnapshot
from web.adapter import RuntimeAdapter
from web.livemap import (
    PERSON_PALETTE,
    STALE_COLOR,
    LiveMap,
    LiveMapSettings,
    MapPerson,
    ReplaySession,
    ReplayTrack,
    ellipse_axes,
    load_floorplan,
    replay_views,
    site_extent,
    top_view_camera,
    trail_points,
)

SITE = Site(
    anchors=(Anchor("1", 0, 0, 3), Anchor("2", 30, 0, 3), Anchor("3", 30, 20, 3), Anchor("4", 0, 20, 3)),
    racks=(Rack(6, 4, 8, 16), Rack(14, 4, 16, 16)),
    zones=({"name": "dock", "xmin": 26, "ymin": 2, "xmax": 29, "ymax": 8},),
)


def view(i: int, x: float, y: float, age: float = 0.5, **kw: Any) -> MapPerson:
    return MapPerson(f"p{i}", f"worker {i}", x, y, heading=0.3, cov=np.diag([0.25, 0.04, 0.01]),
                      activity="motion", speed=1.2, data_age_s=age, **kw)  # fmt: skip


@pytest.fixture
def live() -> Any:
    m = LiveMap(SITE, list, port=free_port())
    m.start()
    m._stop.set()  # drive frames by hand: no background thread racing the assertions
    m._thread.join()
    m._last_trail_t = -math.inf  # the thread's frame must not throttle the first trail
    yield m
    m.stop()


# ------------------------------------------------------------------ pure geometry


def test_ellipse_of_a_diagonal_covariance_has_two_sigma_semi_axes() -> None:
    major, minor, angle = ellipse_axes(np.diag([4.0, 1.0, 0.1]), sigma=2.0)
    assert major == pytest.approx(4.0)
    assert minor == pytest.approx(2.0)
    assert math.cos(angle) == pytest.approx(1.0, abs=1e-9) or math.cos(angle) == pytest.approx(-1.0, abs=1e-9)


def test_ellipse_of_a_rotated_covariance_points_along_the_major_axis() -> None:
    th = math.radians(30)
    r = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    cov = r @ np.diag([9.0, 0.25]) @ r.T
    major, minor, angle = ellipse_axes(cov, sigma=2.0)
    assert (major, minor) == (pytest.approx(6.0), pytest.approx(1.0))
    assert math.tan(angle) == pytest.approx(math.tan(th))


def test_missing_or_nan_covariance_draws_no_ellipse() -> None:
    assert ellipse_axes(None, 2.0) is None
    assert ellipse_axes(np.full((3, 3), np.nan), 2.0) is None
    assert ellipse_axes(np.zeros((2, 2)), 2.0) is None


def test_top_view_shows_every_corner_of_the_site_left_of_the_panel() -> None:
    ext = site_extent(SITE)
    w, h, inset = 1280, 800, 340 / 1280
    fov = math.radians(30)
    pos, look, up = top_view_camera(ext, fov, w / h, 2.0, inset)
    us, vs = [], []
    for x in (ext[0], ext[2]):
        for y in (ext[1], ext[3]):
            u, v = project((x, y, 0.0), pos, look, fov, w, h, up)
            us.append(u)
            vs.append(v)
    assert min(us) > 0 and max(us) < w * (1 - inset)
    assert min(vs) > 0 and max(vs) < h
    # x grows to the right and y upwards on screen
    u0, v0 = project((0, 0, 0), pos, look, fov, w, h, up)
    u1, v1 = project((10, 10, 0), pos, look, fov, w, h, up)
    assert u1 > u0 and v1 < v0


def test_trail_keeps_only_the_chosen_seconds_and_is_decimated() -> None:
    xy = np.column_stack([np.arange(600.0), np.zeros(600)])
    v = view(0, 599, 0, trail=xy, trail_age_s=np.linspace(59.9, 0.0, 600))
    assert len(trail_points(v, 60.0, 1000)) == 600
    short = trail_points(v, 10.0, 1000)
    assert 95 <= len(short) <= 101 and short[-1, 0] == 599
    assert len(trail_points(v, 60.0, 50)) == 50


def _track(t0: int = 10**18) -> ReplayTrack:
    t = t0 + np.arange(0, 61) * 1_000_000_000  # one pose a second for 60 s, walking +x at 1 m/s
    return ReplayTrack("p1", "Ada", t, np.column_stack([np.arange(61.0), np.full(61, 5.0)]), np.zeros(61),
                       ("motion",) * 61)  # fmt: skip


def test_replay_interpolates_the_stored_track_and_its_trail() -> None:
    tr = _track()
    s = ReplaySession("s1", (tr,))
    (v,) = replay_views(s, int(tr.t_ns[0]) + 10_500_000_000, trail_s=5.0, remove_after_s=30.0)
    assert v.x == pytest.approx(10.5) and v.y == pytest.approx(5.0)
    assert v.speed == pytest.approx(1.0)
    assert v.trail[0, 0] == pytest.approx(6.0) and v.trail[-1, 0] == pytest.approx(10.5)
    assert replay_views(s, int(tr.t_ns[0]) - 1, 5.0, 30.0) == []
    late = replay_views(s, int(tr.t_ns[-1]) + 31_000_000_000, 5.0, 30.0)
    assert late == []
    (after,) = replay_views(s, int(tr.t_ns[-1]) + 10_000_000_000, 5.0, 30.0)
    assert after.data_age_s == pytest.approx(10.0)


def test_floor_plan_is_placed_by_origin_and_scale(tmp_path: Path) -> None:
    from PIL import Image

    Image.new("RGB", (200, 100), (10, 200, 30)).save(tmp_path / "plan.png")
    px, rect = load_floorplan(
        {"image": "plan.png", "origin": [-1.0, -2.0], "metres_per_pixel": 0.2}, tmp_path
    )
    assert px.shape == (100, 200, 3)
    assert rect == pytest.approx((-1.0, -2.0, 39.0, 18.0))
    with pytest.raises(ValueError, match="metres_per_pixel"):
        load_floorplan({"image": "plan.png", "metres_per_pixel": -1}, tmp_path)


# ------------------------------------------------------------------ the scene


def test_each_person_gets_their_own_colour_and_a_stale_one_turns_grey(live: LiveMap) -> None:
    views = [view(i, 2.0 + i, 3.0) for i in range(12)] + [view(12, 20.0, 10.0, age=7.0)]
    st = live.update_once(views)
    assert st.persons == 13 and st.stale == 1
    colors = live.scene.bodies.batched_colors[:13]
    assert len({tuple(c) for c in colors[:12]}) == 12
    assert {tuple(c) for c in colors[:12]} == set(PERSON_PALETTE)
    assert tuple(colors[12]) == STALE_COLOR
    assert np.allclose(live.scene.bodies.batched_positions[12], (20.0, 10.0, 0.0))
    assert live.scene.labels["p12"].text.startswith("worker 12 · no data")
    assert "worker 3 · motion · 1.2 m/s · 0 s" == live.scene.labels["p3"].text


def test_a_person_without_data_for_too_long_leaves_the_map(live: LiveMap) -> None:
    live.update_once([view(0, 1, 1), view(1, 2, 2)])
    assert set(live.scene.labels) == {"p0", "p1"}
    st = live.update_once([view(0, 1, 1), view(1, 2, 2, age=live.settings.remove_after_s + 1)])
    assert st.removed == 1 and set(live.scene.labels) == {"p0"}
    assert np.all(live.scene.bodies.batched_scales[1] == 0)  # the freed slot draws nothing


def test_a_person_with_no_uwb_fix_yet_is_listed_but_not_drawn(live: LiveMap) -> None:
    live._last_list_t = -math.inf
    off = MapPerson("p9", "worker 9", math.nan, math.nan, activity="motion", speed=1.1, data_age_s=0.5)
    st = live.update_once([view(0, 1, 1), off])
    assert st.persons == 1 and st.removed == 0 and set(live.scene.labels) == {"p0"}
    assert "worker 9 (not on the map: no UWB fix yet) | motion" in live.panel.persons_md.content
    assert "worker 9" not in live.panel.person_dd.options  # nothing to centre on
    live._last_list_t = -math.inf
    live.update_once([off])
    assert "worker 9 (not on the map" in live.panel.persons_md.content


def test_ellipse_and_heading_follow_the_snapshot(live: LiveMap) -> None:
    live.update_once([view(0, 5, 6)])
    s = live.scene.ellipses.batched_scales[0]
    assert s[0] == pytest.approx(1.0) and s[1] == pytest.approx(0.4)  # 2·√0.25, 2·√0.04
    w, _, _, z = live.scene.arrows.batched_wxyzs[0]
    assert 2 * math.atan2(z, w) == pytest.approx(0.3, abs=1e-6)


def test_three_hundred_persons_grow_the_batched_nodes(live: LiveMap) -> None:
    rng = np.random.default_rng(4)
    views = [view(i, *rng.uniform(0, 30, 2)) for i in range(300)]
    st = live.update_once(views)
    assert st.persons == 300 and live.scene.capacity >= 300
    assert len(live.scene.labels) == 300
    assert st.seconds < 1.0


def test_layers_switch_on_and_carry_the_fixes(live: LiveMap) -> None:
    fixes = np.array([[1.0, 1.0], [1.5, 1.2]])
    gated = np.array([[9.0, 9.0]])
    v = view(0, 1, 1, uwb_fixes=fixes, gated_fixes=gated, pdr_trail=np.array([[0, 0], [1, 0], [2, 0.5]]))
    live.update_once([v])
    assert not live.scene.uwb_layer.visible
    for layer in ("uwb", "gated", "pdr"):
        live.set_layer(layer, True)
    live.update_once([v])
    assert live.scene.uwb_layer.visible and live.scene.gated_layer.visible and live.scene.pdr_layer.visible
    assert np.allclose(live.scene.uwb_layer.points[:, :2], fixes)
    assert np.allclose(live.scene.gated_layer.points[:, :2], gated)
    assert live.scene.pdr_layer.points.shape == (2, 2, 3)
    live.set_layer("uwb", False)
    assert not live.scene.uwb_layer.visible


def test_trail_length_setting_shortens_the_drawn_trail(live: LiveMap) -> None:
    xy = np.column_stack([np.linspace(0, 59, 60), np.zeros(60)])
    v = view(0, 59, 0, trail=xy, trail_age_s=np.linspace(59, 0, 60))
    live.update_once([v])
    assert len(live.scene.trails.points) == 59
    live.set_trail_length(10.0)
    live.update_once([v])
    assert len(live.scene.trails.points) == 10


def test_replay_of_a_stored_session_replaces_the_live_persons(tmp_path: Path) -> None:
    tr = _track()
    m = LiveMap(SITE, lambda: [view(9, 1, 1)], port=free_port(), sessions=lambda: [("s1", "Ada 10:00")],
                load_session=lambda sid: ReplaySession(sid, (tr,)))  # fmt: skip
    m.start()
    m._stop.set()
    m._thread.join()
    try:
        assert "Ada 10:00 [s1]" in m.panel.session_dd.options
        m.choose_session("Ada 10:00 [s1]")
        assert m.replaying and m.panel.scrub.max == pytest.approx(60.0)
        m.replay_seek(20.0)
        m.update_once()
        assert set(m.scene.labels) == {"p1"}
        assert m.scene.bodies.batched_positions[0][0] == pytest.approx(20.0)
        m.set_replay_speed("10x")
        m.replay_play(True)
        m._last_tick -= 1.0  # one second of wall time passes
        m.update_once()
        assert m.scene.bodies.batched_positions[0][0] == pytest.approx(30.0, abs=0.5)
        m.choose_session("(live)")
        m.update_once()
        assert set(m.scene.labels) == {"p9"}
    finally:
        m.stop()


def test_a_new_site_redraws_the_floor(live: LiveMap) -> None:
    assert len(live.scene.floor_nodes) == 13  # grid, 2 racks, zone outline + name, 4 anchors + ids
    bigger = Site(anchors=SITE.anchors + (Anchor("5", 60, 0, 3),), racks=SITE.racks)
    live.set_site(bigger)
    assert live.scene.extent[2] == 60
    assert len(live.scene.floor_nodes) == 13  # grid, 2 racks, 5 anchors + ids
    assert live.site is bigger


# ------------------------------------------------------------------ adapter from the runtime


@dataclass
class _RView:
    person_id: str
    session_id: str | None
    snapshot: TrackerSnapshot | None
    last_pose: Any = None
    last_received_ns: int | None = None
    lag_s: float | None = None


@dataclass
class _Runtime:
    now: int
    views_: dict[str, _RView] = field(default_factory=dict)
    site: Site | None = None

    def views(self) -> dict[str, _RView]:
        return dict(self.views_)


class _Store:
    def persons(self) -> list[Any]:
        return [type("P", (), {"id": "w1", "name": "Ada"})()]


def _snap(t: int, x: float, gated: int = 0, uwb: tuple[float, float] | None = None) -> TrackerSnapshot:
    return TrackerSnapshot(t, x, 2.0, 0.0, np.eye(3) * 0.1, "motion", 1.0, 0.5, 0.7, 3, True, t,
                           {"uwb_gated": gated}, pdr_xy=(x, 2.5), last_uwb_xy=uwb)  # fmt: skip


def test_adapter_builds_trails_and_sorts_fixes_into_accepted_and_gated() -> None:
    rt = _Runtime(now=10**18)
    ad = RuntimeAdapter(rt, _Store(), clock=lambda: rt.now)
    for k in range(5):
        t = 10**18 + k * 500_000_000
        rt.now = t + 100_000_000
        gated = 1 if k >= 3 else 0  # the fourth fix was rejected
        rt.views_["w1"] = _RView("w1", "s", _snap(t, float(k), gated, (k + 0.1, 2.1)), last_received_ns=t)
        (v,) = ad.views()
    assert v.name == "Ada" and v.x == 4.0
    assert np.allclose(v.trail[:, 0], [0, 1, 2, 3, 4])
    assert np.allclose(v.trail_age_s, [2.0, 1.5, 1.0, 0.5, 0.0])
    assert v.data_age_s == pytest.approx(0.1)
    assert np.allclose(v.uwb_fixes[:, 0], [0.1, 1.1, 2.1, 4.1])
    assert np.allclose(v.gated_fixes[:, 0], [3.1])
    assert len(v.pdr_trail) == 5
    rt.views_.clear()
    assert ad.views() == []


def test_live_map_runs_its_own_thread_at_the_requested_rate() -> None:
    calls: list[float] = []

    def source() -> list[MapPerson]:
        import time

        calls.append(time.monotonic())
        return [view(0, 1, 1)]

    m = LiveMap(SITE, source, port=free_port(), settings=LiveMapSettings(update_hz=10.0))
    m.start()
    try:
        import time

        time.sleep(1.55)
    finally:
        m.stop()
    assert 12 <= len(calls) <= 18
    assert m.frames == len(calls)


def test_floor_plan_is_drawn_under_the_grid_with_its_top_row_at_the_top(tmp_path: Path) -> None:
    from PIL import Image

    px = np.full((100, 200, 3), 200, np.uint8)
    px[:10] = (255, 0, 0)  # the plan's top rows are red
    Image.fromarray(px).save(tmp_path / "plan.png")
    site = Site(
        anchors=SITE.anchors, floorplan={"image": "plan.png", "origin": [-5, -5], "metres_per_pixel": 0.25}
    )
    m = LiveMap(site, list, port=free_port(), floorplan_dir=tmp_path).start()
    try:
        plan = next(n for n in m.scene.floor_nodes if n.name == "/floor/plan")
        assert plan.render_width == pytest.approx(50.0) and plan.render_height == pytest.approx(25.0)
        assert tuple(plan.position) == pytest.approx((20.0, 7.5, -0.02))
        assert m.scene.extent == pytest.approx((-5.0, -5.0, 45.0, 20.0))
        assert tuple(plan.image[-1, 0]) == (255, 0, 0)  # sent flipped: viser's last row is +y
    finally:
        m.stop()


class _Camera:
    def __init__(self) -> None:
        self.position = np.array([15.0, 9.99, 40.0])
        self.look_at = np.array([15.0, 10.0, 0.0])
        self.up_direction = np.array([0.0, 0.0, 1.0])
        self.fov = 1.3
        self.image_width, self.image_height = 1280, 800


class _Client:
    def __init__(self, cid: int) -> None:
        self.client_id = cid
        self.camera = _Camera()
        self.camera.on_update = lambda cb: setattr(self, "on_camera", cb)  # type: ignore[attr-defined]

    def atomic(self) -> Any:
        import contextlib

        return contextlib.nullcontext()


def test_centre_and_follow_move_the_clients_camera_over_the_person(live: LiveMap) -> None:
    c = _Client(7)
    live.update_once([view(0, 3.0, 4.0), view(1, 20.0, 12.0)])
    live.panel.person_dd.value = "worker 1"
    live.panel.centre(c, live.panel.selected_person(), follow=False)
    assert tuple(c.camera.look_at) == (20.0, 12.0, 0.0)
    assert c.camera.position[2] == pytest.approx(40.0)  # same height and offset as before
    live.panel.centre(c, "p0", follow=True)
    assert tuple(c.camera.look_at) == (3.0, 4.0, 0.0)
    live.server.get_clients = lambda: {7: c}  # type: ignore[method-assign]
    live.update_once([view(0, 5.0, 4.5), view(1, 20.0, 12.0)])
    assert tuple(c.camera.look_at) == (5.0, 4.5, 0.0)
    live.panel.frame_client(c)  # "Top view" stops following and frames the site
    assert 7 not in live.panel.follow
    assert c.camera.fov == pytest.approx(live.settings.top_view_fov_rad)
    assert c.camera.position[2] > 30.0


def test_a_canvas_laid_out_late_is_framed_again_unless_the_user_moved_the_view(live: LiveMap) -> None:
    """A slow machine reports the canvas's real size after the reframe window: the top view follows
    it while the camera is where the framing put it, and leaves a view the user moved alone."""
    import dataclasses

    live.panel.settings = dataclasses.replace(
        live.panel.settings, reframe_window_s=0.0
    )  # every message "late"
    c = _Client(3)
    c.camera.image_width, c.camera.image_height = 300, 150  # a provisional size
    live.panel._on_connect(c)
    small = np.array(c.camera.position, dtype=float)
    c.camera.image_width, c.camera.image_height = 1280, 800  # the page laid out at last
    c.on_camera(c.camera)
    assert not np.allclose(c.camera.position, small)  # framed again for the real size
    framed = np.array(c.camera.position, dtype=float)
    c.camera.position = framed + np.array([3.0, 0.0, -10.0])  # the user zooms in
    c.camera.image_width = 1000
    c.on_camera(c.camera)
    assert np.allclose(c.camera.position, framed + np.array([3.0, 0.0, -10.0]))


def test_serve_starts_the_live_map_on_its_own_port_and_stops_it(tmp_path: Path) -> None:
    import httpx
    from fastapi.testclient import TestClient

    from server.app import create_app
    from server.config import Settings
    from web.livemap import attach

    settings = Settings(db=tmp_path / "h.db", auth=False, map_port=free_port())
    app = create_app(settings)
    attach(app, settings)
    with TestClient(app):
        live = app.state.livemap
        assert live.port == settings.map_port and live.site.anchors == ()
        page = httpx.get(f"http://127.0.0.1:{settings.map_port}/", timeout=10.0)
        assert page.status_code == 200 and "<html" in page.text.lower()
    assert app.state.livemap is None
    with pytest.raises(httpx.ConnectError):
        httpx.get(f"http://127.0.0.1:{settings.map_port}/", timeout=2.0)


def test_adapter_lists_and_loads_stored_sessions_for_replay(tmp_path: Path) -> None:
    from server_fixtures import client, fixes, messages, phone, wait_for

    with client(tmp_path) as c:
        p = phone(1, seconds_ago=20.0)
        c.put("/api/v1/persons/bob", json={"name": "Bob", "device_id": p.device_id, "tag_id": p.tag_id})
        for m in messages(p, 40):
            assert c.post("/api/v1/ingest/sensorlogger", json=m).status_code == 200
        assert c.post("/api/v1/ingest/uwb", json={"fixes": fixes(p, 10.0)}).status_code == 200
        app = c.app
        ad = RuntimeAdapter(app.state.runtime, app.state.store)
        # The view that appeared (a second call may fall between a drain's snapshots)
        (live_view,) = wait_for(lambda: ad.views(), timeout=20.0)
        assert live_view.name == "Bob" and live_view.data_age_s < 60
        stored = lambda: app.state.store.session_output(p.session_id).poses  # noqa: E731
        wait_for(lambda: len(stored()) > 5 and any(q.source == "uwb" for q in stored()), timeout=20.0)
        ((sid, label),) = ad.sessions()
        assert sid == p.session_id and label.startswith("Bob ")
        session = ad.load_session(sid)
        (track,) = session.tracks
        assert track.name == "Bob" and len(track.t_ns) > 5
        assert np.all(np.diff(track.t_ns) >= 0)
        assert track.uwb_xy is not None and len(track.uwb_xy) > 0
        t0, t1 = session.span_ns()
        (v,) = replay_views(session, (t0 + t1) // 2, 60.0, 120.0)
        assert v.person_id == "bob" and len(v.trail) >= 2
