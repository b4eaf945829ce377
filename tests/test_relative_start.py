"""A track started with no UWB (a phone whose tag is not heard yet) is in a frame of its own, from
the origin with heading 0: it is never shown or streamed as a position on the site."""

from __future__ import annotations

import math

from server_fixtures import SITE, client, phone, wait_for

from loggers import sim
from server.cli.bench_scenarios import make_scenario
from server.cli.track import track_rows
from tracker.feeding import feed_all
from tracker.person import PersonTracker
from tracker.types import RELATIVE, UwbFixes
from web.adapter import RuntimeAdapter

SL = "/api/v1/ingest/sensorlogger"
NS = 1_000_000_000


def test_poses_before_the_first_fix_are_marked_relative_and_the_fix_places_the_track():
    rec = sim.simulate(make_scenario("paper_loop", 0), 0)
    late_ns = int(rec.truth.t_ns[0]) + 20 * NS  # the tag is first heard 20 s into the walk
    items = [
        it
        for it in rec.stream(0.25, fixes=True)
        if not (isinstance(it, UwbFixes) and int(it.t_ns[0]) < late_ns)
    ]
    tr = PersonTracker(site=rec.site)
    first_fix = next(k for k, it in enumerate(items) if isinstance(it, UwbFixes))
    feed_all(tr, items[:first_fix])  # the phone's first 20 s, no fix yet
    snap = tr.snapshot()
    assert snap.t_ns is not None and snap.relative and snap.steps > 0
    tr = PersonTracker(site=rec.site)
    out = feed_all(tr, items)
    early = [p for p in out.poses if p.source in ("fused", "pdr") and p.t_ns < late_ns - NS]
    late = [p for p in out.poses if p.source == "fused" and p.t_ns > late_ns + NS]
    assert early and {p.trigger for p in early} == {RELATIVE}
    assert late and RELATIVE not in {p.trigger for p in late}
    assert not tr.snapshot().relative
    # A report draws the placed track only; a phone alone keeps its own frame's.
    assert out.on_site("fused") == [p for p in out.by_source("fused") if p.trigger != RELATIVE]
    alone = feed_all(PersonTracker(site=rec.site), items[:first_fix])
    assert alone.on_site("fused") == alone.by_source("fused") != []
    # The track CSV's rows too (humantrack track, and the server's track.csv through on_site).
    rows = track_rows(out, "all")
    assert RELATIVE not in {p.trigger for p in rows} and {p.source for p in rows} == {"fused", "pdr", "uwb"}
    assert [p for p in out.poses if p.trigger != RELATIVE] == rows  # the tracker's order
    assert track_rows(alone, "fused") == alone.by_source("fused")


def test_a_phone_heard_before_its_tag_has_no_site_position_until_a_fix(tmp_path):
    p = phone(1, seconds_ago=14.0)
    with client(tmp_path) as c:
        c.put("/api/v1/site", json=SITE)
        c.put("/api/v1/persons/bob", json={"name": "Bob", "device_id": p.device_id, "tag_id": p.tag_id})
        ad = RuntimeAdapter(c.app.state.runtime, c.app.state.store)
        with c.websocket_connect("/api/v1/stream/positions?source=fused,pdr") as ws:
            for k in range(1, 25):  # 6 s of the phone, no UWB
                assert c.post(SL, json=p.message(p.t0_ns + k * 250_000_000)).status_code == 200
            bob = wait_for(lambda: (b := c.get("/api/v1/persons/bob").json())["steps"] and b, timeout=20.0)
            assert bob["frame"] == "relative" and bob["position"] is None and bob["pose"] is None
            assert bob["activity"] is not None  # what the phone says is still shown
            (off,) = ad.views()  # listed, not drawn on the site's map
            assert off.name == "Bob" and math.isnan(off.x) and math.isnan(off.y)
            for k in range(25, 49):  # then the phone and its tag together
                up = p.t0_ns + k * 250_000_000
                assert c.post(SL, json=p.message(up)).status_code == 200
                assert c.post("/api/v1/ingest/uwb", json={"fixes": p.fixes(up)}).status_code == 200
            # The first Location streamed is on the site: none of the relative track went out.
            loc = ws.receive_json()
            assert loc["properties"]["trigger"] != RELATIVE
        bob = wait_for(
            lambda: (b := c.get("/api/v1/persons/bob").json())["frame"] == "site" and b, timeout=20.0
        )
        assert bob["position"] is not None
        (v,) = wait_for(lambda: [w for w in ad.views() if math.isfinite(w.x)], timeout=20.0)
        assert v.person_id == "bob"
