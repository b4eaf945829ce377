"""``humantrack demo``'s workers as a real phone would be: a worker's shift is one session (issue 12,
item 6). The demo's worker streams post through real HTTP to ``humantrack serve`` (its own process,
a real SQLite file) for longer than several laps of a short loop; the server must then hold one
session per worker, spanning the whole run, with every message stored.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import httpx
from served import READ, TOKEN, Server

from server.cli.demo import WorkerStream, make_workers

#: Small closed loops (m) in the open area of the warehouse site: a lap takes ~20 s, so a run of
#: RUN_S seconds walks each of them several times.
SHORT_LOOPS = (
    ((3.0, 2.0), (7.0, 2.0), (7.0, 3.2), (3.0, 3.2)),
    ((22.0, 2.0), (26.0, 2.0), (26.0, 3.2), (22.0, 3.2)),
)
WORKERS = 2
RUN_S = 48.0


def test_demo_workers_walking_several_laps_make_one_session_each(tmp_path: Path) -> None:
    workers = make_workers(WORKERS, seed=3, loops=SHORT_LOOPS)
    lap_s = max(w.recording.duration_s for w in workers)
    assert 2.0 * lap_s < RUN_S, f"a lap takes {lap_s:.1f} s: the run would not walk two"
    server = Server(tmp_path)
    server.start()
    try:
        with httpx.Client(base_url=server.url, headers={"Authorization": f"Bearer {TOKEN}"}) as c:
            for w in workers:
                c.put(f"/api/v1/persons/{w.person_id}", json={"name": w.name, "device_id": w.device_id,
                                                               "tag_id": w.tag_id}).raise_for_status()  # fmt: skip
        stop = threading.Event()
        streams = [WorkerStream(w, server.url, TOKEN, stop) for w in workers]
        for s in streams:
            s.start()
        time.sleep(RUN_S)
        stop.set()
        for s in streams:
            s.join(timeout=15.0)
        assert all(s.laps >= 2 for s in streams), [s.laps for s in streams]
        assert all(s.failed == 0 and s.acknowledged == s.sent for s in streams), [
            s.last_error for s in streams
        ]
        r = httpx.get(server.url + "/api/v1/sessions", headers={"Authorization": f"Bearer {READ}"})
        r.raise_for_status()
        sessions = r.json()
    finally:
        server.stop()
    by_person: dict[str, list[dict]] = {}
    for s in sessions:
        by_person.setdefault(s["person_id"], []).append(s)
    assert sorted(by_person) == sorted(w.person_id for w in workers), sessions
    for pid, ss in by_person.items():
        assert len(ss) == 1, f"{pid} has {len(ss)} sessions: {[s['id'] for s in ss]}"
        span_s = (ss[0]["ended_ns"] - ss[0]["started_ns"]) / 1e9
        assert span_s > 2.0 * lap_s, (pid, span_s, lap_s)
    phone_sent = sum(s.sent_by_route.get("sensorlogger", 0) for s in streams)
    assert sum(s["n_messages"] for s in sessions) == phone_sent  # no lap's message taken for a repeat
