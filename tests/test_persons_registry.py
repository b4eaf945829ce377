"""PUT /api/v1/persons/{id}: registering one person leaves everyone else's tracker alone (issue 12.4)."""

from __future__ import annotations

from server_fixtures import SITE, client, phone

from loggers.load import STEP_HZ

SL = "/api/v1/ingest/sensorlogger"
UWB = "/api/v1/ingest/uwb"


def test_putting_a_person_without_device_or_tag_keeps_the_other_persons_trackers(tmp_path) -> None:
    """ann has a phone and no tag, ben a tag and no phone. Registering carol with a name only must not
    restart their trackers: ann's step count and ben's UWB fix count run on over the whole walk."""
    walker, tagged = phone(0, seconds_ago=25), phone(1, seconds_ago=25)
    seconds = 20.0
    with client(tmp_path) as c:
        c.put("/api/v1/site", json=SITE)
        assert c.put("/api/v1/persons/ann", json={"device_id": walker.device_id}).status_code == 200
        assert c.put("/api/v1/persons/ben", json={"tag_id": tagged.tag_id}).status_code == 200
        n = int(seconds * 4)
        for k in range(1, n + 1):
            up = walker.t0_ns + k * 250_000_000
            assert c.post(SL, json=walker.message(up)).status_code == 200
            assert c.post(UWB, json={"fixes": tagged.fixes(up)}).status_code == 200
            if k == n // 2:
                r = c.put("/api/v1/persons/carol", json={"name": "Carol"})
                assert r.status_code == 200 and r.json()["device_id"] is None
        c.app.state.runtime.stop()  # feed everything held
        persons = {p["id"]: p for p in c.get("/api/v1/persons").json()}
        ben = c.app.state.runtime.view("ben").snapshot
    assert set(persons) == {"ann", "ben", "carol"}
    assert persons["ann"]["device_id"] == walker.device_id and persons["ben"]["tag_id"] == tagged.tag_id
    # A restarted tracker would have counted only the second half of the walk.
    assert persons["ann"]["steps"] >= 0.8 * STEP_HZ * seconds
    assert ben.counters["uwb_fixes"] >= 0.9 * seconds * 10  # 10 fixes/s for the whole walk


def test_putting_a_device_still_takes_it_from_its_previous_person_and_restarts_both(tmp_path) -> None:
    """The fix must not stop a moved device from restarting the trackers it concerns."""
    p = phone(0, seconds_ago=10)
    with client(tmp_path) as c:
        c.put("/api/v1/persons/ann", json={"device_id": p.device_id})
        forgotten: list[str] = []
        runtime = c.app.state.runtime
        real = runtime.forget
        runtime.forget = lambda pid: (forgotten.append(pid), real(pid))[1]
        c.put("/api/v1/persons/dan", json={"tag_id": "t-dan"})
        assert forgotten == ["dan"]
        c.put("/api/v1/persons/eve", json={"device_id": p.device_id})
        assert sorted(forgotten[1:]) == ["ann", "eve"]
        assert {x["id"]: x["device_id"] for x in c.get("/api/v1/persons").json()}["ann"] is None
