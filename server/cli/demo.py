"""``humantrack demo``: the whole system on one command.

Starts the real server (``server.app.create_app`` under uvicorn, in this process) on an embedded
SQLite file in a data folder, the live map, a simulated warehouse (anchors, racks), and simulated
workers. Each worker's phone posts Sensor Logger push messages and a simulated UWB master posts the
worker's fixes, through real HTTP to the real ingest routes with the write token, paced to the wall
clock. Every worker walks a closed loop through the aisles (walking, a picking stop facing a rack,
turns at the corners) and walks it again and again, without a break, until Ctrl-C (or ``--duration``
seconds): a worker's shift is one session, as a real phone's would be. A simulated
fleet (loggers.fleet) drives AGVs along the aisles and puts danger zones around their stops, so the
demo raises real fence and proximity events.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from tracker.units import NS_PER_S

#: Seconds of samples per phone message (Sensor Logger's default push period is similar).
PHONE_BATCH_S = 0.25
#: Seconds of UWB fixes per master message.
UWB_BATCH_S = 0.25
#: Time between the last sample of one lap and the first of the next (s): one phone sample period
#: at the simulator's 100 Hz, so the stream goes on without a gap in the same session.
LAP_GAP_S = 0.01
#: HTTP timeout of the simulated devices (s).
HTTP_TIMEOUT_S = 10.0
#: How long to wait for the server to come up (s).
STARTUP_TIMEOUT_S = 60.0

#: Closed loops through the warehouse aisles of ``loggers.sim.warehouse_site`` (start point first;
#: the walk returns to it). Racks fill y 4–5.2, 9–10.2, 14–15.2, 19–20.2 at x 6–19 and 21–34.
LOOPS: tuple[tuple[tuple[float, float], ...], ...] = (
    ((3.0, 2.0), (37.0, 2.0), (37.0, 7.1), (3.0, 7.1)),
    ((20.0, 7.1), (37.0, 7.1), (37.0, 12.1), (20.0, 12.1)),
    ((3.0, 12.1), (20.0, 12.1), (20.0, 17.1), (3.0, 17.1)),
    ((20.0, 17.1), (37.0, 17.1), (37.0, 22.5), (20.0, 22.5)),
    ((3.0, 17.1), (3.0, 22.5), (20.0, 22.5), (20.0, 17.1)),
    ((37.0, 2.0), (37.0, 22.5), (20.0, 22.5), (20.0, 2.0)),
)
#: Walking speeds (m/s) of successive workers, the picking stop (s) each loop has (the worker
#: turns to face the rack, picks, turns back), and the pause at the start corner (s).
SPEEDS = (1.2, 1.0, 1.35, 1.1, 1.25, 0.95)
PICK_STOP_S = 4.0
PICK_TURN_DEG = 90.0
CORNER_PAUSE_S = 2.0
NAMES = ("Ada", "Bruno", "Chiara", "Dev", "Elena", "Farid", "Greta", "Hugo", "Ines", "Jonas")


@dataclass
class Worker:
    """One simulated worker: registry ids and one lap of simulated data (phone clock of the sim)."""

    person_id: str
    name: str
    device_id: str
    tag_id: str
    recording: Any  # loggers.sim.Recording
    phone_messages: list[dict[str, Any]]


def _wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def make_scenario(i: int, seed: int, loops: tuple[tuple[tuple[float, float], ...], ...] = LOOPS) -> Any:
    """Worker ``i``'s closed loop as a ``loggers.sim.Scenario`` (a warehouse_aisles person and phone).

    Odd loops of the second round are walked the other way round. After the second leg the worker
    turns to the rack, picks and turns back; the last leg is followed by a turn in place back to the
    start heading and a short pause, so one lap follows another without a jump, in one session.
    """
    from loggers.sim import Stop, Turn, Walk, warehouse_aisles

    pts = list(loops[i % len(loops)])
    if (i // len(loops)) % 2 == 1:
        pts = [pts[0], *reversed(pts[1:])]
    shift = 0.6 * (i // len(loops))  # later rounds walk a little to the side of the first
    pts = [(x, y + shift) for x, y in pts]
    speed = SPEEDS[i % len(SPEEDS)]
    legs: list[Any] = []
    ring = [*pts[1:], pts[0]]
    for k, (x, y) in enumerate(ring):
        legs.append(Walk(x, y, speed))
        if k == 1:
            legs += [Turn(PICK_TURN_DEG), Stop(PICK_STOP_S), Turn(-PICK_TURN_DEG)]
    start_heading = math.degrees(math.atan2(pts[1][1] - pts[0][1], pts[1][0] - pts[0][0]))
    last = math.degrees(math.atan2(pts[0][1] - pts[-1][1], pts[0][0] - pts[-1][0]))
    legs += [Turn(_wrap_deg(start_heading - last)), Stop(CORNER_PAUSE_S)]
    base = warehouse_aisles(seed + i)
    sc = dataclasses.replace(
        base,
        name=f"demo{i + 1}",
        plan=tuple(legs),
        start_xy=pts[0],
        start_heading_deg=start_heading,
        reference=(*pts, pts[0]),
    )
    return sc.with_uwb(tag_id=f"tag-{i + 1}")


def make_workers(
    n: int, seed: int = 0, loops: tuple[tuple[tuple[float, float], ...], ...] = LOOPS
) -> list[Worker]:
    """Simulate one lap for each of ``n`` workers (deterministic for a seed); worker ``i`` walks
    ``loops[i % len(loops)]`` (closed loops of (x, y) m, start point first)."""
    from loggers.sim import simulate

    workers = []
    for i in range(n):
        rec = simulate(make_scenario(i, seed, loops), seed=seed + i)
        name = NAMES[i % len(NAMES)] + ("" if i < len(NAMES) else f" {i // len(NAMES) + 1}")
        msgs = list(rec.push_messages(PHONE_BATCH_S))
        workers.append(Worker(f"worker-{i + 1}", name, rec.device_id, rec.tag_id, rec, msgs))
    return workers


def lap_events(
    w: Worker, offset_ns: int, session_id: str, lap: int = 0
) -> list[tuple[int, str, dict[str, Any]]]:
    """Lap number ``lap`` of a shift as (send time epoch ns, route, JSON body), time-shifted by
    ``offset_ns``, in send order. All laps of a shift share ``session_id``; message ids go on from one
    lap to the next, so no lap's message is taken for a repeat of an earlier one.

    Phone messages are sent when their newest sample is due; UWB messages carry the fixes of
    ``UWB_BATCH_S`` seconds and are sent when their newest fix is due (on the phone's clock).
    """
    events: list[tuple[int, str, dict[str, Any]]] = []
    first_id = lap * len(w.phone_messages)
    for m in w.phone_messages:
        payload = [{**r, "time": int(r["time"]) + offset_ns} for r in m["payload"]]
        if not payload:
            continue
        body = {
            "messageId": first_id + int(m["messageId"]),
            "sessionId": session_id,
            "deviceId": w.device_id,
            "payload": payload,
        }
        events.append((max(r["time"] for r in payload), "sensorlogger", body))
    f = w.recording.fixes
    if len(f):
        due = w.recording.uwb_to_phone_ns(f.t_ns) + offset_ns
        win = (due - due[0]) // int(UWB_BATCH_S * NS_PER_S)
        for k in np.unique(win):
            idx = np.nonzero(win == k)[0]
            fixes = []
            for j in idx:
                fx: dict[str, Any] = {"tag": w.tag_id, "time_ns": int(f.t_ns[j]) + offset_ns,
                                      "x": float(f.x[j]), "y": float(f.y[j])}  # fmt: skip
                if math.isfinite(f.z[j]):
                    fx["z"] = float(f.z[j])
                if math.isfinite(f.quality[j]):
                    fx["quality"] = float(f.quality[j])
                fixes.append(fx)
            body = {"source": "demo-master", "messageId": f"{session_id}-{lap}-{int(k)}", "fixes": fixes}
            events.append((int(due[idx[-1]]), "uwb", body))
    events.sort(key=lambda e: e[0])
    return events


class WorkerStream(threading.Thread):
    """Streams one worker's shift to the server through HTTP, paced to the wall clock, until stopped:
    lap after lap of the worker's loop, all in one session (``session_id``)."""

    def __init__(self, worker: Worker, base_url: str, token: str | None, stop: threading.Event) -> None:
        super().__init__(name=f"demo-{worker.person_id}", daemon=True)
        self.worker = worker
        self.base_url = base_url.rstrip("/")
        self.token = token
        self.stop_event = stop
        self.sent = 0
        self.sent_by_route: dict[str, int] = {}
        self.acknowledged = 0
        self.failed = 0
        self.laps = 0
        self.last_error: str | None = None
        self.session_id = f"demo-{worker.person_id}-{time.time_ns() // NS_PER_S}"

    def run(self) -> None:
        w = self.worker
        rec = w.recording
        lap_ns = rec.t_end_ns - rec.t_start_ns + int(LAP_GAP_S * NS_PER_S)
        offset0 = time.time_ns() - rec.t_start_ns
        headers = {"Authorization": f"Bearer {self.token}"} if self.token else {}
        with httpx.Client(base_url=self.base_url, headers=headers, timeout=HTTP_TIMEOUT_S) as client:
            lap = 0
            while not self.stop_event.is_set():
                offset = offset0 + lap * lap_ns
                for due_ns, route, body in lap_events(w, offset, self.session_id, lap):
                    delay = (due_ns - time.time_ns()) / NS_PER_S
                    if delay > 0 and self.stop_event.wait(delay):
                        return
                    self._post(client, route, body)
                lap += 1
                self.laps = lap

    def _post(self, client: httpx.Client, route: str, body: dict[str, Any]) -> None:
        self.sent += 1
        self.sent_by_route[route] = self.sent_by_route.get(route, 0) + 1
        try:
            r = client.post(f"/api/v1/ingest/{route}", content=json.dumps(body))
        except httpx.HTTPError as e:
            self.failed += 1
            self.last_error = str(e)
            return
        if r.status_code == 200:
            self.acknowledged += 1
        else:
            self.failed += 1
            self.last_error = f"{r.status_code} {r.text[:200]}"


def register(base_url: str, token: str | None, workers: list[Worker]) -> None:
    """PUT each worker into the registry with their name, phone and tag."""
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    with httpx.Client(base_url=base_url, headers=headers, timeout=HTTP_TIMEOUT_S) as client:
        for w in workers:
            r = client.put(
                f"/api/v1/persons/{w.person_id}",
                json={"name": w.name, "device_id": w.device_id, "tag_id": w.tag_id},
            )
            r.raise_for_status()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--persons", type=int, default=5, help="simulated workers (default 5)")
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=8000, help="HTTP port (default 8000)")
    parser.add_argument(
        "--map-port",
        type=int,
        default=8080,
        help="internal live map port on 127.0.0.1 (default 8080; the map is served at /map/; 0: no map)",
    )
    parser.add_argument(
        "--data", type=Path, default=Path("data/demo"), help="data folder (default data/demo)"
    )
    parser.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    parser.add_argument("--seed", type=int, default=0, help="simulation seed (default 0)")


def run(args: argparse.Namespace) -> int:
    import uvicorn

    from loggers.fleet import DEMO_FLEET, FleetStream  # issue 11
    from loggers.sim import warehouse_site
    from server.app import create_app, tune_process
    from server.config import Settings
    from web.livemap import attach
    from web.livemap.hook import map_url

    if args.persons < 1:
        print("humantrack demo: --persons must be at least 1", file=sys.stderr)
        return 2
    data: Path = args.data
    data.mkdir(parents=True, exist_ok=True)
    site_path = data / "site.json"
    site_path.write_text(json.dumps(warehouse_site().to_dict(), indent=1))
    print(f"humantrack demo: simulating {args.persons} workers ...", flush=True)
    workers = make_workers(args.persons, args.seed)

    settings = Settings(
        db=data / "humantrack.db", host=args.host, port=args.port, map_port=args.map_port, site=site_path
    ).with_tokens(announce=False)
    tune_process(settings)
    app = create_app(settings)
    if settings.map_port > 0:
        attach(app, settings)
    server = uvicorn.Server(
        uvicorn.Config(app, host=settings.host, port=settings.port, log_level="warning", access_log=False)
    )
    server_thread = threading.Thread(target=server.run, name="uvicorn", daemon=True)
    server_thread.start()
    t0 = time.monotonic()
    while not server.started:
        if not server_thread.is_alive() or time.monotonic() - t0 > STARTUP_TIMEOUT_S:
            print("humantrack demo: the server did not start (is the port free?)", file=sys.stderr)
            return 1
        time.sleep(0.05)
    base = f"http://{settings.host}:{settings.port}"
    register(base, settings.token, workers)
    stop = threading.Event()
    streams = [WorkerStream(w, base, settings.token, stop) for w in workers]
    for s in streams:
        s.start()
    fleet = FleetStream(DEMO_FLEET, base, settings.token, stop)  # issue 11: AGVs and danger zones
    fleet.start()
    print(
        "\n".join(
            [
                "humantrack demo running:",
                f"  overview page : {base}/?token={settings.read_token}",
                f"  live map      : {map_url(settings) if settings.map_port > 0 else 'off (--map-port 0)'}",
                f"  API docs      : {base}/docs",
                f"  reports       : {base}/api/v1/sessions/<id>/report.html?token={settings.read_token}",
                f"  write token   : {settings.token}",
                f"  read token    : {settings.read_token}",
                f"  data folder   : {data}",
                "Ctrl-C stops it.",
            ]
        ),
        flush=True,
    )
    interrupted = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:
        interrupted.set()

    previous = signal.signal(signal.SIGTERM, on_signal)
    try:
        deadline = None if args.duration is None else time.monotonic() + args.duration
        while not interrupted.is_set():
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                break
            interrupted.wait(1.0 if left is None else min(1.0, left))
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        stop.set()
        for s in streams:
            s.join(timeout=HTTP_TIMEOUT_S)
        fleet.join(timeout=HTTP_TIMEOUT_S)
        server.should_exit = True
        server_thread.join(timeout=30.0)
    sent = sum(s.sent for s in streams)
    ok = sum(s.acknowledged for s in streams)
    failed = sum(s.failed for s in streams)
    print(f"humantrack demo: stopped; {sent} messages sent, {ok} acknowledged, {failed} failed", flush=True)
    print(
        f"humantrack demo: robots: {fleet.acknowledged} of {fleet.sent} fleet requests acknowledged",
        flush=True,
    )
    errors = {s.last_error for s in streams if s.last_error} | (
        {fleet.last_error} if fleet.last_error else set()
    )
    for e in sorted(errors)[:3]:
        print(f"  last error: {e}", flush=True)
    return 0
