"""Benchmark the live map: N persons moving, frames at 10 Hz, with a connected client draining
everything the map sends (a websocket client speaking viser's protocol, so serialising and sending
are paid for, as with a browser).

Prints frame time (mean, p50, p99, max), the frame rate achieved against the one asked for, the
process CPU the map takes (the synthetic source is a few vectorised numpy lines), and the bytes per
second sent to a client.

    /work/venv/bin/python scripts/bench_livemap.py --persons 300 --seconds 30
"""

from __future__ import annotations

import argparse
import asyncio
import math
import sys
import threading
import time
from pathlib import Path

import numpy as np
import psutil

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # helpers.free_port

from helpers import free_port  # noqa: E402

from loggers.sim import warehouse_site  # noqa: E402
from web.livemap import LiveMap, LiveMapSettings, MapPerson  # noqa: E402

#: Trail kept per synthetic person (s) and its sample period (s): a pose per step.
TRAIL_S = 60.0
TRAIL_DT_S = 0.5


class Crowd:
    """N persons walking circles in the warehouse; ``views()`` returns their current MapPersons."""

    def __init__(self, n: int, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        self.n = n
        self.cx = rng.uniform(5, 35, n)
        self.cy = rng.uniform(3, 22, n)
        self.r = rng.uniform(1.5, 4.0, n)
        self.w = rng.uniform(0.8, 1.5, n) / self.r * rng.choice([-1, 1], n)
        self.phase = rng.uniform(0, 2 * math.pi, n)
        self.t0 = time.monotonic()
        self.k = int(TRAIL_S / TRAIL_DT_S)
        self.ages = np.linspace(TRAIL_S, 0.0, self.k)

    def views(self) -> list[MapPerson]:
        t = time.monotonic() - self.t0
        tt = t - self.ages  # (K,)
        a = self.phase[:, None] + self.w[:, None] * tt[None, :]  # (N, K)
        xs = self.cx[:, None] + self.r[:, None] * np.cos(a)
        ys = self.cy[:, None] + self.r[:, None] * np.sin(a)
        heading = a[:, -1] + np.sign(self.w) * math.pi / 2
        cov = np.diag([0.09, 0.04, 0.01])
        return [
            MapPerson(
                f"p{i}",
                f"worker {i}",
                float(xs[i, -1]),
                float(ys[i, -1]),
                float(heading[i]),
                cov,
                "motion",
                float(abs(self.w[i]) * self.r[i]),
                0.2,
                np.column_stack([xs[i], ys[i]]),
                self.ages,
            )  # fmt: skip
            for i in range(self.n)
        ]


def drain_client(port: int, stop: threading.Event, counter: list[int]) -> None:
    """A websocket client with viser's subprotocol that receives and counts every byte."""
    import viser
    import websockets

    async def main() -> None:
        uri = f"ws://127.0.0.1:{port}"
        async with websockets.connect(uri, subprotocols=[f"viser-v{viser.__version__}"], max_size=None) as ws:
            while not stop.is_set():
                try:
                    msg = await asyncio.wait_for(ws.recv(), timeout=0.5)
                except TimeoutError:
                    continue
                except websockets.ConnectionClosed:
                    return
                counter[0] += len(msg)

    asyncio.run(main())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--persons", type=int, default=300)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--hz", type=float, default=10.0)
    args = ap.parse_args()

    crowd = Crowd(args.persons)
    source_s: list[float] = []

    def timed_source() -> list[MapPerson]:
        t = time.perf_counter()
        v = crowd.views()
        source_s.append(time.perf_counter() - t)
        return v

    live = LiveMap(
        warehouse_site(), timed_source, port=free_port(), settings=LiveMapSettings(update_hz=args.hz)
    )
    live.start()
    stop = threading.Event()
    received = [0]
    client = threading.Thread(target=drain_client, args=(live.port, stop, received), daemon=True)
    client.start()
    time.sleep(2.0)  # connect, first frames, capacity growth
    proc = psutil.Process()
    frames0, bytes0 = live.frames, received[0]
    cpu0 = proc.cpu_times()
    durations: list[float] = []
    t0 = time.monotonic()
    last = live.frames
    while time.monotonic() - t0 < args.seconds:
        time.sleep(0.05)
        if live.frames != last:
            last = live.frames
            durations.append(live.last_stats.seconds)
    wall = time.monotonic() - t0
    cpu1 = proc.cpu_times()
    frames = live.frames - frames0
    sent = received[0] - bytes0
    stop.set()
    live.stop()
    client.join(timeout=5)

    cpu = (cpu1.user + cpu1.system - cpu0.user - cpu0.system) / wall
    d = np.asarray(durations) * 1e3
    src = np.asarray(source_s[-frames:]) * 1e3 if frames else np.zeros(1)
    print(f"live map benchmark: {args.persons} persons, asked {args.hz:g} Hz, {wall:.1f} s, one client")
    print(f"  frames          : {frames} ({frames / wall:.2f} Hz achieved)")
    print(f"  frame time (ms) : mean {d.mean():.1f}  p50 {np.percentile(d, 50):.1f}  "
          f"p99 {np.percentile(d, 99):.1f}  max {d.max():.1f}  (source part: mean {src.mean():.1f})")  # fmt: skip
    print(f"  CPU             : {100 * cpu:.0f} % of one core (map + viser server + this script)")
    print(f"  sent to client  : {sent / wall / 1e6:.2f} MB/s")
    print(f"  machine         : {psutil.cpu_count()} cores, load average {psutil.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
