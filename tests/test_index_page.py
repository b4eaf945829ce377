"""The overview page ``GET /``: persons with latest position and activity, sessions with track and
report links, the live-map link; a token is needed (the app with its store and runtime running)."""

from __future__ import annotations

import re
import time
from pathlib import Path

from server_fixtures import READ, SITE, client, fixes, messages, phone, wait_for


def test_index_needs_a_token_and_says_how_to_add_it(tmp_path: Path) -> None:
    with client(tmp_path) as c:
        r = c.get("/", headers={"authorization": ""})
        assert r.status_code == 401
        assert "?token=" in r.text and "text/html" in r.headers["content-type"]
        assert c.get("/?token=wrong", headers={"authorization": ""}).status_code == 401


def test_index_lists_persons_sessions_track_links_and_the_live_map(tmp_path: Path) -> None:
    with client(tmp_path, map_port=18123) as c:
        assert c.put("/api/v1/site", json=SITE).status_code in (200, 201, 204)
        p = phone(0, seconds_ago=20.0)
        assert c.put("/api/v1/persons/alice", json={"name": "Alice Example", "device_id": p.device_id,
                                                     "tag_id": p.tag_id}).status_code in (200, 201)  # fmt: skip
        for m in messages(p, 40):
            assert c.post("/api/v1/ingest/sensorlogger", json=m).status_code == 200
        assert c.post("/api/v1/ingest/uwb", json={"fixes": fixes(p, 10.0)}).status_code == 200
        wait_for(lambda: c.get("/api/v1/persons/alice").json().get("pose"), timeout=20.0)
        # The fixes arrive after the phone's data: the session is re-tracked and the pose jumps from
        # the phone-only start into the UWB frame. Read the page once the pose has settled, and
        # compare it with the poses read just before and just after it.
        last: list = [None]

        def settled() -> bool:
            pose = c.get("/api/v1/persons/alice").json().get("pose")
            same, last[0] = pose is not None and pose == last[0], pose
            if not same:
                time.sleep(0.3)
            return same

        wait_for(settled, timeout=20.0)
        before = c.get("/api/v1/persons/alice").json()["pose"]
        r = c.get(f"/?token={READ}", headers={"authorization": ""})
        assert r.status_code == 200 and "text/html" in r.headers["content-type"]
        html = r.text
        row = re.search(r'<tr data-person="alice">(.*?)</tr>', html, re.S)
        assert row is not None
        cells = re.findall(r"<td[^>]*>(.*?)</td>", row.group(1), re.S)
        assert cells[0] == "Alice Example"
        after = c.get("/api/v1/persons/alice").json()["pose"]
        x, y = float(cells[1]), float(cells[2])
        assert any(abs(x - q["x"]) < 2.0 and abs(y - q["y"]) < 2.0 for q in (before, after)), (
            x,
            y,
            before,
            after,
        )
        assert cells[3] in ("motion", "still", "unknown")
        assert f'data-session="{p.session_id}"' in html
        for src in ("fused", "pdr", "uwb"):
            assert f"/api/v1/sessions/{p.session_id}/track.csv?source={src}&amp;token={READ}" in html
        assert f"/api/v1/sessions/{p.session_id}/report.html?token={READ}" in html
        assert f'href="/map/?token={READ}"' in html  # the token-checked map proxy
        # the links work with the token they carry
        csv = c.get(f"/api/v1/sessions/{p.session_id}/track.csv?source=fused&token={READ}",
                    headers={"authorization": ""})  # fmt: skip
        assert csv.status_code == 200 and csv.text.startswith("time_ns,x,y")


def test_index_with_nothing_stored_says_so(tmp_path: Path) -> None:
    with client(tmp_path, map_port=0) as c:
        html = c.get(f"/?token={READ}", headers={"authorization": ""}).text
        assert "No persons yet" in html and "No sessions stored yet" in html
        assert 'id="live-map"' not in html
