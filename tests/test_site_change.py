"""A site change reaches every existing tracker (issue 11), in the runtime thread and in a worker process,
and the tracker keeps what it learned."""

from __future__ import annotations

import numpy as np
from server_fixtures import SITE, client, phone, wait_for

from server.runtime import DrainTag, WorkerTrackers
from tracker.person import PersonTracker
from tracker.types import Site, UwbFixes

SL = "/api/v1/ingest/sensorlogger"
#: The load site moved 100 m along +x (a fix there is far outside the old site's bounds).
MOVED = {**SITE, "name": "moved", "anchors": [{**a, "x": a["x"] + 100.0} for a in SITE["anchors"]]}


def _walk(c, p, k0: int, k1: int) -> None:
    for k in range(k0, k1):
        up = p.t0_ns + k * 250_000_000
        assert c.post(SL, json=p.message(up)).status_code == 200
        assert c.post("/api/v1/ingest/uwb", json={"fixes": p.fixes(up)}).status_code == 200


def test_put_site_while_a_person_is_tracked_changes_that_trackers_site_and_keeps_its_beta(tmp_path):
    p = phone(seconds_ago=40)
    with client(tmp_path, tracker_workers=0) as c:
        assert c.put("/api/v1/site", json=SITE).status_code == 200
        c.put("/api/v1/persons/alice", json={"device_id": p.device_id, "tag_id": p.tag_id})
        _walk(c, p, 1, 80)  # 20 s of walking
        rt = c.app.state.runtime
        tr = wait_for(lambda: rt._persons.get("alice") and rt._persons["alice"].local)
        assert isinstance(tr, PersonTracker)
        wait_for(lambda: tr.snapshot().steps > 10)
        beta, steps = tr.beta, tr.snapshot().steps
        assert tr.site is not None and tr.site.name == SITE["name"]
        new = dict(SITE, name="load-hall-2", zones=[{"name": "dock", "polygon": [[0, 0], [5, 0], [5, 5]]}])
        assert c.put("/api/v1/site", json=new).status_code == 200
        wait_for(lambda: tr.site is not None and tr.site.name == "load-hall-2")
        assert rt._persons["alice"].local is tr  # the same tracker object: nothing rebuilt
        assert tr.beta == beta  # learned state kept
        assert tr.site == Site.from_dict(new)
        _walk(c, p, 80, 100)
        wait_for(lambda: tr.snapshot().steps > steps)  # and it keeps tracking


def test_a_site_command_reaches_a_tracker_in_a_worker_process_without_resetting_it():
    t0 = 1_700_000_000_000_000_000

    def fix(k: int, x: float) -> UwbFixes:
        return UwbFixes(
            np.array([t0 + k * 100_000_000], np.int64),
            np.array([x]),
            np.array([10.0]),
            None,
            np.array([90.0]),
        )

    workers = WorkerTrackers(1)
    workers.start()
    try:
        cmds = [("w", "new", Site.from_dict(SITE)), ("w", "fixes", fix(1, 120.0))]
        cmds += [("w", "site", Site.from_dict(MOVED)), ("w", "fixes", fix(2, 120.0))]
        cmds += [("w", "drain", DrainTag(t0, None, None, False))]
        workers.send({0: cmds})
        (res,) = wait_for(lambda: workers.poll(timeout=0.5), timeout=30)
        _, _, _, snap, err = res
        assert err is None and snap is not None
        # the same spot: off the old site (refused), on the new one (taken); without the command, 2
        assert snap.counters["uwb_outside_site"] == 1
    finally:
        workers.close()
