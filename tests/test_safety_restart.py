"""After a restart, who is inside which fence comes back from the stored events (issue 11): a person
already inside gets no second region_entry, and their exit still comes, with the stored entry time."""

from __future__ import annotations

from server_fixtures import READ_AUTH, SITE, client, phone, wait_for

from tracker.safety import PersonPose, SafetyEvaluator, parse_fence
from tracker.units import NS_PER_S as NS

T0 = 1_700_000_000 * NS
SQUARE = {"name": "press", "kind": "danger",
          "region": {"type": "Polygon", "coordinates": [[[0, 0], [4, 0], [4, 4], [0, 4]]]}}  # fmt: skip
#: Phone 0 of loggers.load walks a 3 m circle around (10, 8): this fence holds the whole circle.
AROUND_WALK = {"name": "aisle", "kind": "danger",
               "region": {"type": "Polygon", "coordinates": [[[2, 0], [18, 0], [18, 16], [2, 16]]]}}  # fmt: skip


def test_a_restored_stay_raises_no_second_entry_and_its_exit_carries_the_stored_entry_time() -> None:
    ev = SafetyEvaluator(fences=[parse_fence("press", SQUARE)])
    assert ev.restore_inside([("ada", "press", T0), ("ada", "gone-fence", T0)]) == 1
    assert ev.inside("ada") == ["press"]
    out = []
    for k in range(1, 31):  # 3 s inside at 10 Hz
        out += ev.update(T0 + k * NS // 10, [PersonPose("ada", T0 + k * NS // 10, 2.0, 2.0, 0.1)], ())
    assert out == []
    t_out = T0 + 4 * NS
    for k in range(0, 100):  # then well outside for 10 s: the exit comes after the hysteresis
        t = t_out + k * NS // 10
        out += ev.update(t, [PersonPose("ada", t, 10.0, 10.0, 0.1)], ())
    (exit_,) = out
    assert exit_.event_type == "region_exit" and exit_.entry_time_ns == T0 and exit_.exit_time_ns == t_out
    assert exit_.dwell_s == 4.0


def test_without_the_restore_the_same_walk_would_enter_again() -> None:
    ev = SafetyEvaluator(fences=[parse_fence("press", SQUARE)])
    out = ev.update(T0, [PersonPose("ada", T0, 2.0, 2.0, 0.1)], ())
    assert [e.event_type for e in out] == ["region_entry"]


def _walk(c, p, k0: int, k1: int) -> None:
    for k in range(k0, k1):
        up = p.t0_ns + k * 250_000_000
        assert c.post("/api/v1/ingest/sensorlogger", json=p.message(up)).status_code == 200
        assert c.post("/api/v1/ingest/uwb", json={"fixes": p.fixes(up)}).status_code == 200


def test_a_server_restart_rebuilds_who_is_inside_from_the_stored_events(tmp_path) -> None:
    p = phone(seconds_ago=20)

    def entries(c) -> list[dict]:
        evs = c.get("/api/v1/events?kind=fence&person=alice", headers=READ_AUTH).json()["events"]
        return [e for e in evs if e["event_type"] == "region_entry"]

    with client(tmp_path) as c:
        c.put("/api/v1/site", json=SITE)
        c.put("/api/v1/persons/alice", json={"device_id": p.device_id, "tag_id": p.tag_id})
        assert c.put("/api/v1/fences/aisle", json=AROUND_WALK).status_code == 200
        _walk(c, p, 1, 25)
        (first,) = wait_for(lambda: entries(c))
    with client(tmp_path) as c:
        svc = c.app.state.safety
        assert svc.evaluator.inside("alice") == ["aisle"]  # before any new data
        assert svc.state.inside == {"alice": ("aisle",)}  # and on the map's copy
        _walk(c, p, 25, 50)
        wait_for(lambda: svc.evaluator.persons() and svc.evaluator._pt[svc.evaluator._prow["alice"]] > 0)
        c.app.state.runtime.stop()
        assert [e["id"] for e in entries(c)] == [first["id"]]  # still the one entry
