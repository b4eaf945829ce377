"""Event latency of a running ``humantrack serve``: from the sample that causes a safety event to the
event on the WebSocket stream (issue 11: p99 < 300 ms).

Starts a server on a free localhost port (temporary SQLite file), walks N synthetic phones
(loggers.load.SyntheticPhone: Sensor Logger messages every 0.25 s, UWB fixes at 10 Hz, clocks = true
time) in real time around their circles, with a fence over half of each circle (an entry and an exit
every lap) and a robot parked on each circle's edge (a proximity alert every lap). For each event
on ``/api/v1/stream/fence_events`` and ``/collision_events``, the client side figure takes as the
cause the first posted message of that person whose newest sample is at or after the event's
``time_ns`` (latency = arrival on the stream − the moment that message was posted): an upper bound,
since a step's pose is computed only once later samples end the step. The server side figure is the
``humantrack_safety_event_latency_seconds`` histogram: the runtime's sample-to-pose lag of the
drain that produced the pose plus the time from its publication to the event being sent.

    PYTHONPATH=$PWD /work/venv/bin/python scripts/bench_safety_latency.py [--phones 10] [--seconds 40]
"""

from __future__ import annotations

import argparse
import asyncio
import bisect
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import httpx
import numpy as np
import websockets
from helpers import free_port  # noqa: E402  (tests/helpers.py: the one free-port helper)

from loggers.load import LOAD_SITE, SyntheticPhone
from loggers.load_figures import histogram_quantile

TOKEN = "latency-bench-token"


async def main_async(a: argparse.Namespace, base: str, ws_base: str) -> None:
    hdr = {"authorization": f"Bearer {TOKEN}"}
    t0 = time.time_ns()
    phones = [SyntheticPhone(i, t0 - t0 % 250_000_000) for i in range(a.phones)]
    async with httpx.AsyncClient(base_url=base, headers=hdr, timeout=30) as c:
        assert (await c.put("/api/v1/site", json=LOAD_SITE)).status_code == 200
        for p in phones:
            pid = f"w{p.index}"
            r = await c.put(f"/api/v1/persons/{pid}", json={"device_id": p.device_id, "tag_id": p.tag_id})
            assert r.status_code == 200, r.text
            half = [[p.cx, p.cy - 10], [p.cx + 10, p.cy - 10], [p.cx + 10, p.cy + 10], [p.cx, p.cy + 10]]
            body = {
                "name": f"half {pid}",
                "kind": "work",
                "region": {"type": "Polygon", "coordinates": [half]},
            }
            assert (await c.put(f"/api/v1/fences/half-{pid}", json=body)).status_code == 200
        posted: dict[str, list[tuple[int, float]]] = {
            f"w{p.index}": [] for p in phones
        }  # (newest sample ns, post wall s)
        arrivals: list[tuple[str, dict, float]] = []
        stop = asyncio.Event()

        async def listen(name: str) -> None:
            async with websockets.connect(f"{ws_base}/api/v1/stream/{name}?token={TOKEN}") as ws:
                while not stop.is_set():
                    try:
                        msg = await asyncio.wait_for(ws.recv(), 0.5)
                    except TimeoutError:
                        continue
                    arrivals.append((name, json.loads(msg), time.time()))

        listeners = [asyncio.ensure_future(listen(n)) for n in ("fence_events", "collision_events")]
        await asyncio.sleep(0.5)

        async def robots_loop() -> None:
            # a robot parked on each circle's far edge (the point at angle 0), re-sent every second
            while not stop.is_set():
                now = time.time_ns()
                rs = [
                    {"id": f"agv{p.index}", "time_ns": now, "x": p.cx + p.radius, "y": p.cy, "radius_m": 0.5}
                    for p in phones
                ]
                await c.post("/api/v1/ingest/robots", json={"source": "bench", "robots": rs})
                await asyncio.sleep(1.0)

        rtask = asyncio.ensure_future(robots_loop())
        start = time.monotonic()
        k = 0
        while time.monotonic() - start < a.seconds:
            k += 1
            due = start + k * 0.25
            await asyncio.sleep(max(0.0, due - time.monotonic()))
            up = phones[0].t0_ns + int((time.time_ns() - phones[0].t0_ns) // 250_000_000) * 250_000_000

            async def one(p: SyntheticPhone, up: int = up) -> None:
                msg = p.message(up)
                fx = p.fixes(up)
                sent = time.time()
                newest = []
                if msg is not None:
                    await c.post("/api/v1/ingest/sensorlogger", json=msg)
                    newest.append(max(int(r["time"]) for r in msg["payload"]))
                if fx:
                    await c.post("/api/v1/ingest/uwb", json={"fixes": fx})
                    newest.append(max(f["time_ns"] for f in fx))
                if newest:
                    posted[f"w{p.index}"].append((max(newest), sent))

            await asyncio.gather(*(one(p) for p in phones))
        await asyncio.sleep(1.5)
        metrics_text = (await c.get("/metrics")).text
        stop.set()
        rtask.cancel()
        await asyncio.gather(*listeners, return_exceptions=True)
    if a.dump:
        Path(a.dump).write_text("\n".join(json.dumps([n, e, t]) for n, e, t in arrivals))
    lat: dict[str, list[float]] = {"fence_events": [], "collision_events": []}
    for name, ev, arrived in arrivals:
        pid = ev["trackable_id"] if name == "fence_events" else ev["collisions"][0]["id"]
        rows = posted.get(pid, [])
        times = [t for t, _ in rows]
        i = bisect.bisect_left(times, ev["time_ns"])
        if i < len(rows) and not (name == "collision_events" and ev["collision_type"] == "colliding"):
            lat[name].append(arrived - rows[i][1])
    print(f"{a.phones} phones, {a.seconds:g} s, server with its defaults (one tracker worker)")
    name = "humantrack_safety_event_latency_seconds"
    q = [histogram_quantile(metrics_text, name, x) for x in (0.5, 0.99)]
    n = next(
        (line.split()[-1] for line in metrics_text.splitlines() if line.startswith(name + "_count")), "0"
    )
    if q[0] is not None:
        print(f"server side, receipt of the message that completed the pose -> event sent ({float(n):.0f} events): "
              f"p50 {q[0] * 1e3:.0f} ms, p99 {q[1] * 1e3:.0f} ms")  # fmt: skip
    print(
        "client side, first message holding the pose's time -> event received (includes the tracker's step"
        " detection delay: a step's pose exists only once the step has ended):"
    )
    for name, v in lat.items():
        if not v:
            print(f"{name}: no events")
            continue
        x = np.array(v) * 1e3
        print(
            f"{name}: {x.size} events, sample-to-stream latency p50 {np.percentile(x, 50):.0f} ms, p99 {np.percentile(x, 99):.0f} ms, max {x.max():.0f} ms"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--phones", type=int, default=10)
    ap.add_argument("--seconds", type=float, default=40.0)
    ap.add_argument("--dump", help="write every event received (JSON lines) here")
    a = ap.parse_args()
    port = free_port()
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "server.cli", "serve", "--db", str(Path(tmp) / "h.db"), "--port", str(port),
               "--map-port", "0", "--token", TOKEN, "--read-token", TOKEN + "-read"]  # fmt: skip
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL)
        try:
            base = f"http://127.0.0.1:{port}"
            for _ in range(600):
                try:
                    if httpx.get(base + "/healthz", timeout=1).json().get("ready"):
                        break
                except (httpx.HTTPError, ValueError):
                    pass
                time.sleep(0.1)
            asyncio.run(main_async(a, base, f"ws://127.0.0.1:{port}"))
        finally:
            proc.terminate()
            proc.wait(30)


if __name__ == "__main__":
    main()
