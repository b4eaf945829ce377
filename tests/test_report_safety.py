"""The session report's safety part (issue 11): the zone table, the near-miss list and the trajectory
figure with fences and robot paths; from plain values with known answers, and from the store through
the report route after a tracked walk."""

from __future__ import annotations

import base64
import re
import time

import numpy as np
import pytest
from html_check import check_page
from server_fixtures import READ_AUTH, SITE, client, phone, wait_for

from server.reports import ReportInput, SessionMeta, Track, VariantData, build_report
from server.reports.model import SafetyInput
from tracker.safety import PersonPose, RobotState, SafetyEvaluator, parse_fence
from tracker.types import Anchor, Site
from tracker.units import NS_PER_S as NS

T0 = 1_700_000_000 * NS
#: A 20 m corridor; the walker goes along y = 0 at 1 m/s from x = 0 to x = 20 in 20 s.
CORRIDOR = Site(
    anchors=(Anchor("1", 0, -5, 3), Anchor("2", 20, -5, 3), Anchor("3", 20, 5, 3), Anchor("4", 0, 5, 3))
)
#: The danger fence spans x = 5..9: the walker is inside from t = 5 s to t = 9 s (4 s dwell).
PRESS = {"name": "press", "kind": "danger",
         "region": {"type": "Polygon", "coordinates": [[[5, -2], [9, -2], [9, 2], [5, 2]]]}}  # fmt: skip
#: Never entered: it is in the table with no entries.
DOCK = {"name": "dock", "kind": "work", "region": {"type": "Point", "coordinates": [18, 4]}, "radius": 1.0}
#: A robot parked at (14, 1.2), radius 0.5: threshold 2.5 m, closest approach 1.2 m at t = 14 s.
ROBOT = RobotState("agv-7", T0, 14.0, 1.2, 0.0, 0.5, 0.0)


def walk_session() -> ReportInput:
    fences = [parse_fence("press", PRESS), parse_fence("dock", DOCK)]
    ev = SafetyEvaluator(fences=fences)
    t = T0 + np.arange(0, 201) * (NS // 10)
    x = (t - T0) / NS * 1.0
    events, robots = [], []
    for ti, xi in zip(t, x, strict=True):
        r = RobotState(ROBOT.id, int(ti), ROBOT.x, ROBOT.y, 0.0, ROBOT.radius_m, 0.0)
        robots.append(r)
        events += ev.update(int(ti), [PersonPose("ada", int(ti), float(xi), 0.0, 0.05)], [r])
    track = Track(t_ns=t, x=x, y=np.zeros_like(x))
    return ReportInput(
        SessionMeta("walk", person="ada", start_ns=T0, duration_s=20.0),
        [VariantData("live", {"fused": track})],
        CORRIDOR,
        safety=SafetyInput(fences, events, robots),
    )


def test_zone_table_counts_entries_and_dwell_per_fence_including_a_fence_never_entered() -> None:
    sf = build_report(walk_session()).json["safety"]
    assert sf["available"] and sf["fences"] == 2 and sf["robots"] == ["agv-7"]
    press, dock = sf["zones"]
    assert (press["fence_id"], press["entries"], press["persons"]) == ("press", 1, ["ada"])
    assert press["total_dwell_s"] == pytest.approx(4.0, abs=0.5)  # the hysteresis holds the exit a little
    assert press["longest_dwell_s"] == press["total_dwell_s"]
    assert (dock["fence_id"], dock["entries"], dock["total_dwell_s"]) == ("dock", 0, 0.0)


def test_near_miss_list_has_every_alert_with_its_minimum_distance() -> None:
    (m,) = build_report(walk_session()).json["safety"]["near_misses"]
    assert (m["person"], m["other"], m["other_type"]) == ("ada", "agv-7", "robot")
    assert m["min_distance_m"] == pytest.approx(1.2, abs=0.01)  # abeam of the robot at x = 14
    assert m["threshold_m"] == pytest.approx(2.5)
    # inside 2.5 m from x = 14 − √(2.5² − 1.2²) ≈ 11.8 to 16.2 (4.4 s), give or take the hysteresis
    assert m["start_s"] == pytest.approx(11.8, abs=0.6)
    assert m["duration_s"] == pytest.approx(4.4, abs=1.0)


def test_the_page_shows_both_tables_and_the_trajectory_figure_gains_fences_and_robot_paths() -> None:
    data = walk_session()
    rep = build_report(data)
    check_page(rep.html)
    assert "Safety: zones and near misses" in rep.html
    assert re.search(r"<td>press</td><td>danger</td><td>1</td>", rep.html)
    assert re.search(r"<td>ada</td><td>agv-7 \(robot\)</td>", rep.html)
    without = build_report(ReportInput(data.meta, data.variants, data.site))
    assert not without.json["safety"]["available"] and "no safety data" in without.html

    def trajectory_png(html: str) -> np.ndarray:
        from io import BytesIO

        from PIL import Image

        src = re.search(r'alt="trajectory on the site plan" src="data:image/png;base64,([^"]+)"', html)
        assert src is not None
        with Image.open(BytesIO(base64.b64decode(src.group(1)))) as im:
            return np.asarray(im.convert("RGB"), dtype=int)

    with_img, without_img = trajectory_png(rep.html), trajectory_png(without.html)

    # the danger fence's translucent red: many pixels red-dominant only in the figure with fences
    def reddish(img: np.ndarray) -> int:
        r, g, b = img[..., 0], img[..., 1], img[..., 2]
        return int(((r > 200) & (g < 215) & (b < 215) & (r - g > 30) & (r - b > 30)).sum())

    assert reddish(with_img) > 1000 and reddish(without_img) < 200


def test_the_report_route_reads_events_fences_and_robots_of_the_session_from_the_store(tmp_path) -> None:
    p = phone(seconds_ago=14)
    around = {"name": "aisle", "kind": "danger",
              "region": {"type": "Polygon", "coordinates": [[[2, 0], [18, 0], [18, 16], [2, 16]]]}}  # fmt: skip
    with client(tmp_path) as c:
        c.put("/api/v1/site", json=SITE)
        c.put("/api/v1/persons/alice", json={"device_id": p.device_id, "tag_id": p.tag_id})
        assert c.put("/api/v1/fences/aisle", json=around).status_code == 200
        robot = {"id": "agv1", "time_ns": time.time_ns(), "x": 10.0, "y": 8.0, "radius_m": 2.0}
        assert c.post("/api/v1/ingest/robots", json={"source": "fleet", "robots": [robot]}).status_code == 200
        for k in range(1, 25):
            up = p.t0_ns + k * 250_000_000
            assert c.post("/api/v1/ingest/sensorlogger", json=p.message(up)).status_code == 200
            assert c.post("/api/v1/ingest/uwb", json={"fixes": p.fixes(up)}).status_code == 200
        wait_for(lambda: c.get(f"/api/v1/events?session={p.session_id}&kind=proximity").json()["events"])
        c.app.state.runtime.stop()
        doc = c.get(f"/api/v1/sessions/{p.session_id}/report.json", headers=READ_AUTH).json()
        sf = doc["safety"]
        assert sf["available"] and sf["robots"] == ["agv1"]
        (aisle,) = sf["zones"]
        assert (aisle["fence_id"], aisle["entries"], aisle["persons"]) == ("aisle", 1, ["alice"])
        assert aisle["total_dwell_s"] > 0  # still inside at the end: counted up to the end
        (miss,) = sf["near_misses"]
        assert miss["other"] == "agv1" and miss["min_distance_m"] < 4.0
        html = c.get(f"/api/v1/sessions/{p.session_id}/report.html", headers=READ_AUTH).text
        assert "aisle" in html and "agv1 (robot)" in html
