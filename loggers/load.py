"""``humantrack load``: N simulated phones (Sensor Logger HTTP Push at 80 Hz, a message every 0.25 s)
and their tags' UWB fixes at 10 Hz, from separate processes, against a running server.

Reports messages sent, acknowledged, rejected and failed, ingest latency p50/p99 (client side),
the server's sample-to-pose lag p50/p99 and memory (from ``/metrics``), and whether every
acknowledged sample is stored exactly once (from ``/api/v1/sessions``).

The phone signal is a cheap synthetic walk (:class:`SyntheticPhone`: a person walking a circle
at 1.2 m/s, 1.8 steps/s; phone flat on the belt, device x forward), computed with numpy, so that
300 phones cost the load generator little; its UWB fixes are the true position plus noise.
Requests go over a minimal keep-alive HTTP/1.1 client on asyncio streams (:class:`RawHttp`, one
connection per phone): a general client such as httpx costs ~1-2 ms of CPU per request, which at
300 phones (1200 requests/s) would take more than the machine's two cores from the server.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import multiprocessing as mp
import os
import time
import uuid
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Sample period of the phone sensors (80 Hz).
SAMPLE_PERIOD_NS = 12_500_000
#: Sensor Logger batch period (s).
BATCH_PERIOD_S = 0.25
#: UWB fix period (s) and the master's posting period (s).
FIX_PERIOD_NS = 100_000_000
MASTER_PERIOD_S = 0.1
#: Walking model.
SPEED_M_S = 1.2
STEP_HZ = 1.8
STEP_ACC_AMPL = 2.0  # m/s², vertical acceleration amplitude of a step
GRAVITY = 9.80665
EARTH_FIELD_UT = (20.0, 0.0, -40.0)  # µT, GF (x, y horizontal, z up)
FIX_NOISE_M = 0.10
GYRO_SWAY = 0.4  # rad/s, roll/pitch oscillation of the hips while walking
#: The load site: a 40 m x 30 m hall with four anchors.
LOAD_SITE: dict[str, Any] = {
    "name": "load-hall",
    "anchors": [
        {"id": "1", "x": 0.0, "y": 0.0, "z": 2.5},
        {"id": "2", "x": 40.0, "y": 0.0, "z": 2.5},
        {"id": "3", "x": 40.0, "y": 30.0, "z": 2.5},
        {"id": "4", "x": 0.0, "y": 30.0, "z": 2.5},
    ],
    "tag_height_m": 1.0,
}


@dataclass
class SyntheticPhone:
    """One walking person: Sensor Logger messages (phone clock) and UWB fixes (master clock).

    index: which phone (sets the circle and the seed). clock_offset_ns: phone clock minus true time.
    """

    index: int
    t0_ns: int
    clock_offset_ns: int = 0
    uwb_offset_ns: int = 0
    device_id: str = ""
    session_id: str = ""
    tag_id: str = ""
    message_id: int = 0
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(1000 + self.index)
        self.device_id = self.device_id or f"load-phone-{self.index}"
        self.session_id = self.session_id or f"load-{self.index}-{uuid.uuid4().hex[:8]}"
        self.tag_id = self.tag_id or f"load-tag-{self.index}"
        k = self.index
        self.radius = 3.0 + (k % 5)
        self.cx = 10.0 + (k * 7.3) % 20.0
        self.cy = 8.0 + (k * 3.1) % 14.0
        self.omega = SPEED_M_S / self.radius
        self.phase = (k * 0.7) % (2 * math.pi)
        self._next_sample_ns = self.t0_ns - self.t0_ns % SAMPLE_PERIOD_NS
        self._next_fix_ns = self.t0_ns - self.t0_ns % FIX_PERIOD_NS

    def truth(self, t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """True (x, y, heading) at true times."""
        s = (t_ns - self.t0_ns) / 1e9
        a = self.phase + self.omega * s
        return self.cx + self.radius * np.cos(a), self.cy + self.radius * np.sin(a), a + math.pi / 2

    def _samples(self, upto_ns: int) -> np.ndarray:
        t = np.arange(self._next_sample_ns, upto_ns, SAMPLE_PERIOD_NS, dtype=np.int64)
        if len(t):
            self._next_sample_ns = int(t[-1]) + SAMPLE_PERIOD_NS
        return t

    def message(self, upto_ns: int) -> dict[str, Any] | None:
        """The next Sensor Logger message with every sample before ``upto_ns`` (true time)."""
        t = self._samples(upto_ns)
        if not len(t):
            return None
        n = len(t)
        s = (t - self.t0_ns) / 1e9
        _, _, head = self.truth(t)
        up = GRAVITY + STEP_ACC_AMPL * np.sin(2 * math.pi * STEP_HZ * s) + self.rng.normal(0, 0.05, n)
        sway = np.sin(math.pi * STEP_HZ * s)  # hips sway once per stride (two steps)
        step = np.sin(2 * math.pi * STEP_HZ * s)
        acc = np.stack(
            [0.8 * step + self.rng.normal(0, 0.05, n), 0.6 * sway + self.rng.normal(0, 0.05, n), up], axis=1
        )
        gyro = np.stack(
            [GYRO_SWAY * sway + self.rng.normal(0, 0.01, n), 0.5 * GYRO_SWAY * step + self.rng.normal(0, 0.01, n),
             self.omega + self.rng.normal(0, 0.01, n)], axis=1
        )  # fmt: skip
        c, sn = np.cos(head), np.sin(head)
        bx, by, bz = EARTH_FIELD_UT
        mag = np.stack([c * bx + sn * by, -sn * bx + c * by, np.full(n, bz)], axis=1) + self.rng.normal(
            0, 0.3, (n, 3)
        )
        tp = (t + self.clock_offset_ns).tolist()
        payload: list[dict[str, Any]] = []
        for name, v in (("totalacceleration", acc), ("gyroscope", gyro), ("magnetometer", mag)):
            vals = np.round(v, 5).tolist()
            payload.extend(
                {"name": name, "time": ti, "values": {"x": x, "y": y, "z": z}}
                for ti, (x, y, z) in zip(tp, vals, strict=True)
            )
        self.message_id += 1
        return {
            "messageId": self.message_id,
            "sessionId": self.session_id,
            "deviceId": self.device_id,
            "payload": payload,
        }

    def fixes(self, upto_ns: int) -> list[dict[str, Any]]:
        """UWB fixes (master clock) due before ``upto_ns`` (true time)."""
        t = np.arange(self._next_fix_ns, upto_ns, FIX_PERIOD_NS, dtype=np.int64)
        if not len(t):
            return []
        self._next_fix_ns = int(t[-1]) + FIX_PERIOD_NS
        x, y, _ = self.truth(t)
        x = x + self.rng.normal(0, FIX_NOISE_M, len(t))
        y = y + self.rng.normal(0, FIX_NOISE_M, len(t))
        return [
            {"tag": self.tag_id, "time_ns": int(ti + self.uwb_offset_ns), "x": round(float(a), 4), "y": round(float(b), 4), "z": 1.0, "quality": 90}
            for ti, a, b in zip(t, x, y, strict=True)
        ]  # fmt: skip


# ----------------------------------------------------------------------------- worker process


@dataclass
class WorkerResult:
    sent: int = 0
    acked: int = 0
    duplicates: int = 0
    rejected: int = 0
    failed: int = 0
    samples_acked: int = 0
    fixes_sent: int = 0
    fixes_acked: int = 0
    latencies_ms: list[float] = field(default_factory=list)
    sessions: list[str] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)


class RawHttp:
    """One keep-alive HTTP/1.1 connection for POSTing JSON (Content-Length replies only).

    Reconnects on the next request after any error; a request that failed is not retried here
    (the caller counts it as failed: its data may or may not have been committed).
    """

    def __init__(self, base_url: str, timeout_s: float) -> None:
        hostport = base_url.split("://", 1)[-1].split("/", 1)[0]
        host, _, port = hostport.rpartition(":")
        self.host, self.port = (host, int(port)) if host else (hostport, 80)
        self.timeout_s = timeout_s
        self._rw: tuple[asyncio.StreamReader, asyncio.StreamWriter] | None = None

    async def _request(self, path: str, body: bytes) -> tuple[int, bytes]:
        if self._rw is None:
            self._rw = await asyncio.open_connection(self.host, self.port)
        reader, writer = self._rw
        writer.write(
            f"POST {path} HTTP/1.1\r\nhost: {self.host}\r\ncontent-type: application/json\r\n"
            f"content-length: {len(body)}\r\n\r\n".encode()
            + body
        )
        await writer.drain()
        head = await reader.readuntil(b"\r\n\r\n")
        lines = head.decode("latin-1").split("\r\n")
        status = int(lines[0].split(" ", 2)[1])
        length = 0
        close = False
        for line in lines[1:]:
            name, _, value = line.partition(":")
            name = name.strip().lower()
            if name == "content-length":
                length = int(value)
            elif name == "transfer-encoding":
                raise ValueError("chunked replies are not supported by the load client")
            elif name == "connection" and value.strip().lower() == "close":
                close = True
        data = await reader.readexactly(length)
        if close:
            self.close()
        return status, data

    async def post(self, path: str, body: bytes) -> tuple[int, bytes]:
        """POST ``body`` (JSON bytes) to ``path``: (status, reply body)."""
        try:
            return await asyncio.wait_for(self._request(path, body), self.timeout_s)
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        if self._rw is not None:
            self._rw[1].close()
            self._rw = None


#: Client-side request timeout (s).
REQUEST_TIMEOUT_S = 30.0


async def _post(client: RawHttp, url: str, body: bytes, res: WorkerResult) -> dict[str, Any] | None:
    t0 = time.perf_counter()
    res.sent += 1
    try:
        status, data = await client.post(url, body)
    except Exception as e:  # noqa: BLE001 - counted and reported
        res.failed += 1
        if len(res.errors) < 5:
            res.errors.append(repr(e))
        return None
    res.latencies_ms.append((time.perf_counter() - t0) * 1e3)
    if status == 200:
        res.acked += 1
        return json.loads(data)
    if status >= 500:
        res.failed += 1
    else:
        res.rejected += 1
    if len(res.errors) < 5:
        res.errors.append(f"{status} {data[:200]!r}")
    return None


async def _run_worker(
    server: str, token: str | None, first: int, count: int, duration_s: float, seed: int
) -> WorkerResult:
    res = WorkerResult()
    q = f"?token={token}" if token else ""
    rng = np.random.default_rng(seed)
    t0 = time.time_ns()
    uwb_offset = int(rng.integers(-50_000_000, 50_000_000))
    phones = [
        SyntheticPhone(
            first + i,
            t0,
            clock_offset_ns=int(rng.integers(-80_000_000, 80_000_000)),
            uwb_offset_ns=uwb_offset,
        )
        for i in range(count)
    ]
    res.sessions = [p.session_id for p in phones]
    end = time.monotonic() + duration_s

    async def phone_task(p: SyntheticPhone, delay: float) -> None:
        client = RawHttp(server, REQUEST_TIMEOUT_S)
        await asyncio.sleep(delay)
        nxt = time.monotonic()
        while time.monotonic() < end:
            nxt += BATCH_PERIOD_S
            msg = p.message(time.time_ns())
            if msg is not None:
                n = len(msg["payload"])
                ack = await _post(client, "/api/v1/ingest/sensorlogger" + q, json.dumps(msg).encode(), res)
                if ack is not None:
                    res.samples_acked += ack.get("samples", 0)
                    if ack.get("duplicate"):
                        res.duplicates += 1
                del n
            await asyncio.sleep(max(0.0, nxt - time.monotonic()))
        client.close()

    async def master_task() -> None:
        client = RawHttp(server, REQUEST_TIMEOUT_S)
        master = f"load-master-{seed}-{uuid.uuid4().hex[:8]}"  # message ids restart each run
        nxt = time.monotonic()
        mid = 0
        while time.monotonic() < end:
            nxt += MASTER_PERIOD_S
            now = time.time_ns()
            fixes = [f for p in phones for f in p.fixes(now)]
            if fixes:
                mid += 1
                body = json.dumps({"messageId": mid, "source": master, "fixes": fixes}).encode()
                res.fixes_sent += len(fixes)
                ack = await _post(client, "/api/v1/ingest/uwb" + q, body, res)
                if ack is not None:
                    res.fixes_acked += ack.get("fixes", 0)
            await asyncio.sleep(max(0.0, nxt - time.monotonic()))
        client.close()

    tasks = [phone_task(p, float(rng.uniform(0, BATCH_PERIOD_S))) for p in phones] + [master_task()]
    await asyncio.gather(*tasks)
    return res


def _worker_entry(args: tuple[str, str | None, int, int, float, int], out: Any) -> None:
    out.put(asyncio.run(_run_worker(*args)).__dict__)


# ----------------------------------------------------------------------------- orchestration


def _quantile(values: list[float], q: float) -> float | None:
    return float(np.quantile(values, q)) if values else None


def histogram_quantile(text: str, name: str, q: float, labels: str = "") -> float | None:
    """Quantile ``q`` of a histogram in a Prometheus ``/metrics`` scrape (linear within a bucket; s for
    the latency histograms), or None if empty.

    labels: a substring the bucket lines must contain (e.g. ``route="sensorlogger"``).
    """
    buckets: list[tuple[float, float]] = []
    for line in text.splitlines():
        if not line.startswith(name + "_bucket{") or labels not in line:
            continue
        le = line.split('le="', 1)[1].split('"', 1)[0]
        buckets.append((float("inf") if le == "+Inf" else float(le), float(line.rsplit(" ", 1)[1])))
    if not buckets or buckets[-1][1] <= 0:
        return None
    buckets.sort()
    total = buckets[-1][1]
    rank = q * total
    prev_le, prev_c = 0.0, 0.0
    for le, c in buckets:
        if c >= rank:
            if le == float("inf"):
                return prev_le
            return prev_le + (le - prev_le) * ((rank - prev_c) / max(c - prev_c, 1e-12))
        prev_le, prev_c = le, c
    return prev_le


def run_load(
    server: str,
    phones: int,
    duration_s: float,
    token: str | None = None,
    processes: int = 2,
    register: bool = True,
) -> dict[str, Any]:
    """Run the load and return the figures (see the module docstring)."""
    import httpx

    headers = {"authorization": f"Bearer {token}"} if token else {}
    with httpx.Client(base_url=server, headers=headers, timeout=30.0) as c:
        if c.get("/api/v1/site").status_code == 404:
            c.put("/api/v1/site", json=LOAD_SITE).raise_for_status()
        if register:
            for i in range(phones):
                c.put(
                    f"/api/v1/persons/load-{i}",
                    json={"device_id": f"load-phone-{i}", "tag_id": f"load-tag-{i}"},
                ).raise_for_status()
        metrics_before = c.get("/metrics").text
    processes = max(1, min(processes, phones))
    per = [phones // processes + (1 if i < phones % processes else 0) for i in range(processes)]
    ctx = mp.get_context("spawn")
    out = ctx.Queue()
    procs = []
    first = 0
    t_start = time.monotonic()
    for i, n in enumerate(per):
        p = ctx.Process(target=_worker_entry, args=((server, token, first, n, duration_s, i), out))
        p.start()
        procs.append(p)
        first += n
    results = [WorkerResult(**out.get()) for _ in procs]
    for p in procs:
        p.join()
    wall = time.monotonic() - t_start
    time.sleep(1.0)  # let the runtime feed the last messages
    total = WorkerResult()
    for r in results:
        for k in (
            "sent",
            "acked",
            "duplicates",
            "rejected",
            "failed",
            "samples_acked",
            "fixes_sent",
            "fixes_acked",
        ):
            setattr(total, k, getattr(total, k) + getattr(r, k))
        total.latencies_ms += r.latencies_ms
        total.sessions += r.sessions
        total.errors += r.errors
    try:
        with httpx.Client(base_url=server, headers=headers, timeout=60.0) as c:
            text = c.get("/metrics").text
            sessions = {s["id"]: s for s in c.get("/api/v1/sessions").json()}
        stored: int | None = sum(sessions[s]["n_samples"] for s in total.sessions if s in sessions)
    except httpx.HTTPError:  # the server is gone (the crash script killed it)
        text, stored = "", None

    def metric(name: str) -> float | None:
        for line in text.splitlines():
            if line.startswith(name + " "):
                return float(line.split()[1])
        return None

    lag50 = histogram_quantile(text, "humantrack_sample_to_pose_seconds", 0.5)
    lag99 = histogram_quantile(text, "humantrack_sample_to_pose_seconds", 0.99)
    srv50 = histogram_quantile(text, "humantrack_ingest_latency_seconds", 0.5)
    srv99 = histogram_quantile(text, "humantrack_ingest_latency_seconds", 0.99)
    del metrics_before
    return {
        "phones": phones,
        "duration_s": duration_s,
        "processes": processes,
        "wall_s": round(wall, 1),
        "messages_sent": total.sent,
        "acknowledged": total.acked,
        "duplicates": total.duplicates,
        "rejected": total.rejected,
        "failed": total.failed,
        "samples_acknowledged": total.samples_acked,
        "samples_stored": stored,
        "samples_lost_or_duplicated": None if stored is None else stored - total.samples_acked,
        "fixes_sent": total.fixes_sent,
        "fixes_acknowledged": total.fixes_acked,
        "ingest_p50_ms": _round(_quantile(total.latencies_ms, 0.5)),
        "ingest_p99_ms": _round(_quantile(total.latencies_ms, 0.99)),
        "server_ingest_p50_ms": _round(None if srv50 is None else srv50 * 1e3),
        "server_ingest_p99_ms": _round(None if srv99 is None else srv99 * 1e3),
        "sample_to_pose_p50_ms": _round(None if lag50 is None else lag50 * 1e3),
        "sample_to_pose_p99_ms": _round(None if lag99 is None else lag99 * 1e3),
        "server_rss_mib": _round((metric("process_resident_memory_bytes") or 0) / 2**20),
        "server_cpu_s": _round(metric("process_cpu_seconds_total")),
        "errors": total.errors[:5],
    }


def _round(v: float | None) -> float | None:
    return None if v is None else round(v, 1)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--server", required=True, help="server base URL, e.g. http://127.0.0.1:8000")
    parser.add_argument("--phones", type=int, default=10)
    parser.add_argument("--duration", type=float, default=60.0, help="seconds")
    parser.add_argument("--token", default=os.environ.get("HUMANTRACK_TOKEN"), help="write token")
    parser.add_argument("--processes", type=int, default=2, help="client processes")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")


def run(args: argparse.Namespace) -> int:
    fig = run_load(args.server.rstrip("/"), args.phones, args.duration, args.token, args.processes)
    if args.json:
        print(json.dumps(fig, indent=2))
    else:
        for k, v in fig.items():
            print(f"{k:28s} {v}")
    ok = fig["failed"] == 0 and fig["samples_lost_or_duplicated"] == 0
    return 0 if ok else 1
