"""``humantrack load``: N simulated phones (Sensor Logger HTTP Push, 80 Hz, a message every
``--push-period`` seconds, 1 s by default as in the app) and their tags' UWB fixes at 10 Hz, from
``--procs`` processes, against a running server.

Prints a table: phones, ingest latency p50/p99 (client side), the server's sample-to-pose lag
p50/p99 (from ``/metrics``, this run only), the server's CPU (cores) and peak RSS (psutil on the
server's process tree: ``--server-pid`` or whoever listens on the port), the generator's own CPU
(cores, so that it can be seen not to be the bottleneck), and samples lost or duplicated
(acknowledged against stored, from ``/api/v1/sessions``).

``--outage S``: a share ``--outage-share`` of the phones (0.2 by default) loses Wi-Fi for S
seconds once, at a seeded time in the middle half of the run, as in a warehouse's dead zone: the
app keeps its messages and sends them in order when the outage ends, while the UWB master goes on.
Their data comes late, and the server re-tracks those persons once it has caught up (the counts
of re-tracks and of the messages they fed are printed, from ``/metrics``).

The phone signal is a cheap synthetic walk (:class:`SyntheticPhone`: a person walking a circle
at about 1.2 m/s, about 1.8 steps/s; phone flat on the belt, device x forward); its UWB fixes are
the true position plus noise. Bodies are pre-encoded: before the run each phone's walk is made to
repeat every lap and one lap of messages is encoded (:class:`EncodedPhone`); during the run a
message costs patching its times in place (:meth:`Template.render`, ~50 µs for 240 readings).
Requests go over a minimal keep-alive HTTP/1.1 client on asyncio streams (:class:`RawHttp`, one
connection per phone): a general client such as httpx costs ~1-2 ms of CPU per request.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import multiprocessing as mp
import os
import time
import uuid
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from loggers.load_figures import ServerWatch, delta_quantile, find_server_pid, table, top_bucket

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
    lap_s: if given, the walk repeats exactly every ``lap_s`` seconds (one lap of the circle, a whole
    number of steps; the speed and the step rate move a little from the defaults) so that one lap of
    messages can be encoded once and replayed with shifted times (:class:`EncodedPhone`).
    """

    index: int
    t0_ns: int
    clock_offset_ns: int = 0
    uwb_offset_ns: int = 0
    device_id: str = ""
    session_id: str = ""
    tag_id: str = ""
    message_id: int = 0
    lap_s: float | None = None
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
        self.omega = SPEED_M_S / self.radius if self.lap_s is None else 2 * math.pi / self.lap_s
        # an even number of steps per lap: the hips sway once per stride
        self.step_hz = (
            STEP_HZ if self.lap_s is None else 2 * max(1, round(STEP_HZ * self.lap_s / 2)) / self.lap_s
        )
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
        up = GRAVITY + STEP_ACC_AMPL * np.sin(2 * math.pi * self.step_hz * s) + self.rng.normal(0, 0.05, n)
        sway = np.sin(math.pi * self.step_hz * s)  # hips sway once per stride (two steps)
        step = np.sin(2 * math.pi * self.step_hz * s)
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


# ----------------------------------------------------------------------------- pre-encoded bodies

#: Epoch-ns times in these bodies have this many digits (true from 2001 to 2286).
TIME_DIGITS = 19
_POW10 = 10 ** np.arange(TIME_DIGITS - 1, -1, -1, dtype=np.int64)
_DIGIT_OFFSETS = np.arange(TIME_DIGITS)
#: The encoded walk starts at this (phone-clock) time; bodies are shifted to the run's clock.
TEMPLATE_BASE_NS = 1_700_000_000_000_000_000


@dataclass
class Template:
    """One Sensor Logger body with its times as fixed-width digits patched in place.

    text: the body up to ``"messageId":`` (uint8, patched in place). at: (N,) byte offset of each
    time. t_ns: (N,) the times as encoded."""

    text: np.ndarray
    at: np.ndarray
    t_ns: np.ndarray

    def render(self, shift_ns: int, message_id: int) -> bytes:
        """The body with every time moved by ``shift_ns`` and this messageId (~10 µs, 240 readings)."""
        digits = ((self.t_ns + shift_ns)[:, None] // _POW10) % 10 + 48
        self.text[self.at[:, None] + _DIGIT_OFFSETS] = digits
        return self.text.tobytes() + b"%d}" % message_id


def encode_template(msg: dict[str, Any]) -> Template:
    """A :meth:`SyntheticPhone.message` as a :class:`Template` (JSON, Sensor Logger's schema)."""
    parts = [
        b'{"sessionId":%s,"deviceId":%s,"payload":['
        % (json.dumps(msg["sessionId"]).encode(), json.dumps(msg["deviceId"]).encode())
    ]
    off = len(parts[0])
    at: list[int] = []
    times: list[int] = []
    for i, r in enumerate(msg["payload"]):
        v = r["values"]
        pre = b'%s{"name":"%s","time":' % (b"," if i else b"", r["name"].encode())
        t = b"%d" % r["time"]
        if len(t) != TIME_DIGITS:
            raise ValueError(f"time {r['time']} does not have {TIME_DIGITS} digits")
        post = b',"values":{"x":%r,"y":%r,"z":%r}}' % (v["x"], v["y"], v["z"])
        at.append(off + len(pre))
        times.append(r["time"])
        off += len(pre) + len(t) + len(post)
        parts += [pre, t, post]
    parts.append(b'],"messageId":')
    text = np.frombuffer(b"".join(parts), dtype=np.uint8).copy()
    return Template(text, np.array(at, dtype=np.intp), np.array(times, dtype=np.int64))


def lap_seconds(p: SyntheticPhone, push_period_s: float) -> float:
    """One lap of the phone's circle at about walking speed, a whole number of push periods, of
    UWB fix periods and of sample periods (so that laps join without a seam)."""
    period_ns = int(round(push_period_s * 1e9))
    unit_ns = math.lcm(period_ns, FIX_PERIOD_NS, SAMPLE_PERIOD_NS)
    return max(1, round(2 * math.pi * p.radius / SPEED_M_S / (unit_ns / 1e9))) * unit_ns / 1e9


@dataclass
class EncodedPhone:
    """One phone's lap of Sensor Logger bodies and UWB fix fragments, encoded once before the run.

    Message k (from 0) holds the samples of true time [k, k+1) × push period after the start; it
    is the lap's template k mod C with times shifted by whole laps."""

    phone: SyntheticPhone
    push_period_s: float
    templates: list[Template]
    fix_prefix: bytes
    fix_suffixes: list[bytes]
    lap_ns: int

    @classmethod
    def build(cls, index: int, push_period_s: float, clock_offset_ns: int) -> EncodedPhone:
        probe = SyntheticPhone(index, TEMPLATE_BASE_NS)
        lap_s = lap_seconds(probe, push_period_s)
        p = SyntheticPhone(index, TEMPLATE_BASE_NS, clock_offset_ns=clock_offset_ns, lap_s=lap_s)
        period_ns = int(round(push_period_s * 1e9))
        n_msgs = int(round(lap_s / push_period_s))
        templates = []
        for k in range(n_msgs):
            msg = p.message(TEMPLATE_BASE_NS + (k + 1) * period_ns)
            if msg is None:
                raise ValueError(f"push period {push_period_s} s is shorter than one sample")
            templates.append(encode_template(msg))
        fixes = p.fixes(TEMPLATE_BASE_NS + int(round(lap_s * 1e9)))
        suffixes = [b',"x":%r,"y":%r,"z":1.0,"quality":90}' % (f["x"], f["y"]) for f in fixes]
        prefix = b'{"tag":%s,"time_ns":' % json.dumps(p.tag_id).encode()
        return cls(p, push_period_s, templates, prefix, suffixes, int(round(lap_s * 1e9)))

    def body(self, k: int, t0_ns: int) -> bytes:
        """Message k of a run whose true start is ``t0_ns`` (messageId k + 1, as the app counts)."""
        lap, j = divmod(k, len(self.templates))
        return self.templates[j].render(t0_ns - TEMPLATE_BASE_NS + lap * self.lap_ns, k + 1)

    def n_samples(self, k: int) -> int:
        return len(self.templates[k % len(self.templates)].t_ns)


# ----------------------------------------------------------------------------- worker process


@dataclass
class WorkerResult:
    sent: int = 0
    acked: int = 0
    duplicates: int = 0
    rejected: int = 0
    failed: int = 0
    retries: int = 0
    samples_sent: int = 0
    samples_acked: int = 0
    fixes_sent: int = 0
    fixes_acked: int = 0
    latencies_ms: list[float] = field(default_factory=list)
    uwb_latencies_ms: list[float] = field(default_factory=list)
    sessions: list[str] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    cpu_s: float = 0.0
    setup_s: float = 0.0
    outages: int = 0


class RawHttp:
    """One keep-alive HTTP/1.1 connection for POSTing JSON (Content-Length replies only).

    Reconnects on the next request after any error; a request that failed is not retried here
    (:func:`_post` retries, as the phone logger does). ``retry_after`` is the last reply's
    ``Retry-After`` (s), None without one.
    """

    def __init__(self, base_url: str, timeout_s: float) -> None:
        hostport = base_url.split("://", 1)[-1].split("/", 1)[0]
        host, _, port = hostport.rpartition(":")
        self.host, self.port = (host, int(port)) if host else (hostport, 80)
        self.timeout_s = timeout_s
        self._rw: tuple[asyncio.StreamReader, asyncio.StreamWriter] | None = None
        self.retry_after: float | None = None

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
        self.retry_after = None
        for line in lines[1:]:
            name, _, value = line.partition(":")
            name = name.strip().lower()
            if name == "content-length":
                length = int(value)
            elif name == "transfer-encoding":
                raise ValueError("chunked replies are not supported by the load client")
            elif name == "connection" and value.strip().lower() == "close":
                close = True
            elif name == "retry-after":
                with contextlib.suppress(ValueError):
                    self.retry_after = float(value)
        data = await reader.readexactly(length)
        if close:
            self.close()
        return status, data

    async def post(self, path: str, body: bytes) -> tuple[int, bytes]:
        """POST ``body`` (JSON bytes) to ``path``: (status, reply body)."""
        self.retry_after = None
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
#: Most UWB master posts in flight at once (one connection each): the master keeps its 10 Hz pace
#: while the server answers slower than 0.1 s.
MASTER_CONNECTIONS = 8


#: A post refused with 503 (back-pressure) or lost to a connection error is sent again, as the phone
#: logger and the UWB bridge do: after the reply's Retry-After (s; RETRY_DEFAULT_S without one),
#: until RETRY_GRACE_S after the run's end; then it counts as failed. A retry of a message that was
#: committed after all is answered as a duplicate and stored once.
RETRY_DEFAULT_S = 1.0
RETRY_GRACE_S = 10.0


async def _post(
    client: RawHttp, url: str, body: bytes, res: WorkerResult, lat: list[float], give_up_at: float
) -> dict[str, Any] | None:
    """POST until acknowledged or refused for good; the reply body, or None. ``give_up_at``:
    ``time.monotonic()`` after which a refused post is not retried."""
    res.sent += 1
    while True:
        t0 = time.perf_counter()
        try:
            status, data = await client.post(url, body)
        except Exception as e:  # noqa: BLE001 - retried, counted and reported
            status, data = 0, repr(e).encode()
        else:
            lat.append((time.perf_counter() - t0) * 1e3)
        if status == 200:
            res.acked += 1
            return json.loads(data)
        wait = client.retry_after if client.retry_after is not None else RETRY_DEFAULT_S
        if status in (0, 503) and time.monotonic() + wait < give_up_at:
            res.retries += 1
            await asyncio.sleep(wait)
            continue
        if status == 0 or status >= 500:
            res.failed += 1
        else:
            res.rejected += 1
        if len(res.errors) < 5:
            res.errors.append(f"{status or 'connection'} {data[:200]!r}")
        return None


@dataclass(frozen=True)
class WorkerConfig:
    """What one load process does: phones ``first`` .. ``first + count - 1``."""

    server: str
    token: str | None
    first: int
    count: int
    duration_s: float
    seed: int
    push_period_s: float = 1.0
    ingest: str = ""  # base URL the ingest posts go to ("": ``server``)
    outage_s: float = 0.0  # a Wi-Fi outage of this long for a share of the phones (0: none)
    outage_share: float = 0.2


async def _run_phones(
    cfg: WorkerConfig, phones: list[EncodedPhone], t0_ns: int, start_mono: float
) -> WorkerResult:
    res = WorkerResult(sessions=[e.phone.session_id for e in phones])
    q = f"?token={cfg.token}" if cfg.token else ""
    rng = np.random.default_rng(cfg.seed)
    end = start_mono + cfg.duration_s
    period = cfg.push_period_s

    async def phone_task(e: EncodedPhone, delay: float, outage: tuple[float, float] | None) -> None:
        client = RawHttp(cfg.ingest or cfg.server, REQUEST_TIMEOUT_S)
        spool: list[int] = []  # messages kept while the phone has no Wi-Fi

        async def send(k: int) -> None:
            res.samples_sent += e.n_samples(k)
            ack = await _post(
                client, "/api/v1/ingest/sensorlogger" + q, e.body(k, t0_ns), res, res.latencies_ms,
                end + RETRY_GRACE_S,
            )  # fmt: skip
            if ack is not None:
                res.samples_acked += ack.get("samples", 0)
                if ack.get("duplicate"):
                    res.duplicates += 1

        k = 0
        while True:
            due = start_mono + (k + 1) * period + delay  # after the message's last sample
            if due >= end:
                break
            await asyncio.sleep(max(0.0, due - time.monotonic()))
            if outage is not None and outage[0] <= due - start_mono < outage[1]:
                spool.append(k)
            else:
                for j in spool:  # the outage is over: the kept messages first, in order
                    await send(j)
                spool.clear()
                await send(k)
            k += 1
        for j in spool:
            await send(j)
        client.close()

    async def master_task() -> None:
        # A master posts every 0.1 s whether or not the last reply came: up to MASTER_CONNECTIONS
        # posts in flight, each on its own keep-alive connection.
        pool: asyncio.Queue[RawHttp] = asyncio.Queue()
        for _ in range(MASTER_CONNECTIONS):
            pool.put_nowait(RawHttp(cfg.ingest or cfg.server, REQUEST_TIMEOUT_S))
        source = f"load-master-{cfg.seed}-{uuid.uuid4().hex[:8]}".encode()  # message ids restart each run
        uwb_offset = int(rng.integers(-50_000_000, 50_000_000))
        inflight: set[asyncio.Task[None]] = set()

        async def post(body: bytes) -> None:
            client = await pool.get()
            try:
                ack = await _post(
                    client, "/api/v1/ingest/uwb" + q, body, res, res.uwb_latencies_ms, end + RETRY_GRACE_S
                )
            finally:
                pool.put_nowait(client)
            if ack is not None:
                res.fixes_acked += ack.get("fixes", 0)

        j = 0
        while True:
            due = start_mono + (j + 1) * MASTER_PERIOD_S
            if due >= end:
                break
            await asyncio.sleep(max(0.0, due - time.monotonic()))
            t = b"%d" % (t0_ns + uwb_offset + j * FIX_PERIOD_NS)
            fixes = b",".join(e.fix_prefix + t + e.fix_suffixes[j % len(e.fix_suffixes)] for e in phones)
            j += 1
            body = b'{"messageId":%d,"source":"%s","fixes":[%s]}' % (j, source, fixes)
            res.fixes_sent += len(phones)
            task = asyncio.create_task(post(body))
            inflight.add(task)
            task.add_done_callback(inflight.discard)
        await asyncio.gather(*inflight)
        while not pool.empty():
            pool.get_nowait().close()

    outages: list[tuple[float, float] | None] = [None] * len(phones)
    if cfg.outage_s > 0:
        lo, hi = 0.25 * cfg.duration_s, max(0.25 * cfg.duration_s, 0.75 * cfg.duration_s - cfg.outage_s)
        for i in range(len(phones)):
            t_out = float(rng.uniform(lo, hi))
            if rng.random() < cfg.outage_share:
                outages[i] = (t_out, t_out + cfg.outage_s)
    res.outages = sum(o is not None for o in outages)
    tasks = [phone_task(e, float(rng.uniform(0, period)), o) for e, o in zip(phones, outages, strict=True)]
    tasks.append(master_task())
    await asyncio.gather(*tasks)
    return res


def _worker_entry(cfg: WorkerConfig, ready: Any, start: Any, out: Any) -> None:
    """One load process: encode its phones, say ready, wait for the common start, run, report."""
    w0 = time.monotonic()
    rng = np.random.default_rng(cfg.seed)
    phones = [
        EncodedPhone.build(cfg.first + i, cfg.push_period_s, int(rng.integers(-80_000_000, 80_000_000)))
        for i in range(cfg.count)
    ]
    setup_s = time.monotonic() - w0
    ready.put(cfg.seed)
    t0_ns, start_wall = start.get()
    start_mono = time.monotonic() + (start_wall - time.time())
    c1 = time.process_time()
    res = asyncio.run(_run_phones(cfg, phones, t0_ns, start_mono))
    res.cpu_s = time.process_time() - c1
    res.setup_s = setup_s
    out.put(res.__dict__)


# ----------------------------------------------------------------------------- orchestration


#: Default Sensor Logger push period (s): the app's HTTP Push interval is a user setting, 1 s is typical.
DEFAULT_PUSH_PERIOD_S = 1.0


def run_load(
    server: str,
    phones: int,
    duration_s: float,
    token: str | None = None,
    processes: int = 2,
    register: bool = True,
    push_period_s: float = DEFAULT_PUSH_PERIOD_S,
    server_pid: int | None = None,
    ingest: str | None = None,
    outage_s: float = 0.0,
    outage_share: float = 0.2,
) -> dict[str, Any]:
    """Run the load and return the figures (see the module docstring).

    processes: load processes (phones split evenly; each also posts its phones' UWB fixes every
    0.1 s). server_pid: the server's pid for CPU and RSS (default: whoever listens on the port)."""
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
    processes = max(1, min(processes, phones))
    per = [phones // processes + (1 if i < phones % processes else 0) for i in range(processes)]
    ctx = mp.get_context("spawn")
    ready, out = ctx.Queue(), ctx.Queue()
    starts = [ctx.Queue() for _ in per]
    procs = []
    first = 0
    for i, n in enumerate(per):
        cfg = WorkerConfig(
            server, token, first, n, duration_s, i, push_period_s, ingest or "", outage_s, outage_share
        )
        p = ctx.Process(target=_worker_entry, args=(cfg, ready, starts[i], out))
        p.start()
        procs.append(p)
        first += n
    for _ in procs:
        ready.get()  # every phone's lap is encoded: the run costs only sending from here on
    with httpx.Client(base_url=server, headers=headers, timeout=30.0) as c:
        metrics_before = c.get("/metrics").text
    watch = ServerWatch(server_pid or find_server_pid(server))
    watch.start()
    t_start = time.monotonic()
    start_wall = time.time() + 0.5
    t0_ns = int(start_wall * 1e9)
    for q in starts:
        q.put((t0_ns, start_wall))
    results = [WorkerResult(**out.get()) for _ in procs]
    for p in procs:
        p.join()
    wall = time.monotonic() - t_start
    time.sleep(1.0)  # let the runtime feed the last messages
    watch.stop()
    total = WorkerResult()
    for r in results:
        for k in ("sent", "acked", "duplicates", "rejected", "failed", "retries", "samples_sent", "samples_acked",
                  "fixes_sent", "fixes_acked", "cpu_s", "setup_s", "outages"):  # fmt: skip
            setattr(total, k, getattr(total, k) + getattr(r, k))
        total.latencies_ms += r.latencies_ms
        total.uwb_latencies_ms += r.uwb_latencies_ms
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

    def ms(v: float | None) -> float | None:
        return None if v is None else _round(v * 1e3)

    def runtime_count(event: str) -> int | None:
        """A runtime counter's increase over the run (``humantrack_runtime_events``)."""
        name = f'humantrack_runtime_events{{event="{event}"}}'
        after = metric(name)
        before = next(
            (float(ln.split()[1]) for ln in metrics_before.splitlines() if ln.startswith(name + " ")), 0.0
        )
        return None if after is None else int(after - before)

    lag = "humantrack_sample_to_pose_seconds"
    ingest = "humantrack_ingest_latency_seconds"
    srv_label = 'route="sensorlogger"'
    cpu_metric = metric("process_cpu_seconds_total")
    return {
        "phones": phones,
        "push_period_s": push_period_s,
        "duration_s": duration_s,
        "processes": processes,
        "wall_s": round(wall, 1),
        "messages_sent": total.sent,
        "acknowledged": total.acked,
        "duplicates": total.duplicates,
        "rejected": total.rejected,
        "failed": total.failed,
        "retries": total.retries,
        "samples_sent": total.samples_sent,
        "samples_acknowledged": total.samples_acked,
        "samples_stored": stored,
        "samples_lost_or_duplicated": None if stored is None else stored - total.samples_acked,
        "fixes_sent": total.fixes_sent,
        "fixes_acknowledged": total.fixes_acked,
        "phones_with_outage": total.outages,
        "retracks": runtime_count("retracks"),
        "retracked_messages": runtime_count("retracked_messages"),
        "ingest_p50_ms": _round(_quantile(total.latencies_ms, 0.5)),
        "ingest_p99_ms": _round(_quantile(total.latencies_ms, 0.99)),
        "ingest_max_ms": _round(max(total.latencies_ms, default=None)),
        "uwb_ingest_p99_ms": _round(_quantile(total.uwb_latencies_ms, 0.99)),
        "server_ingest_p50_ms": ms(delta_quantile(metrics_before, text, ingest, 0.5, srv_label)),
        "server_ingest_p99_ms": ms(delta_quantile(metrics_before, text, ingest, 0.99, srv_label)),
        "sample_to_pose_p50_ms": ms(delta_quantile(metrics_before, text, lag, 0.5)),
        "sample_to_pose_p99_ms": ms(delta_quantile(metrics_before, text, lag, 0.99)),
        "sample_to_pose_top_bucket_ms": ms(top_bucket(text, lag)),
        "server_pid": watch.proc.pid if watch.proc else None,
        "server_cpu_s": _round(watch.cpu_s if watch.cpu_s is not None else cpu_metric),
        "server_cpu_cores": watch.cpu_cores,
        "server_main_process_cpu_s": _round(watch.main_cpu_s),
        "server_rss_peak_mib": _round(watch.peak_rss / 2**20) if watch.proc else None,
        "server_rss_mib": _round((metric("process_resident_memory_bytes") or 0) / 2**20),
        "generator_cpu_s": _round(total.cpu_s),
        "generator_cpu_cores": round(total.cpu_s / wall, 2),
        "generator_setup_s": _round(total.setup_s),
        "errors": total.errors[:5],
    }


def _quantile(values: list[float], q: float) -> float | None:
    return float(np.quantile(values, q)) if values else None


def _round(v: float | None) -> float | None:
    return None if v is None else round(v, 1)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--server", required=True, help="server base URL, e.g. http://127.0.0.1:8000")
    parser.add_argument(
        "--ingest",
        metavar="URL",
        help="base URL for the ingest posts (serve --ingest-workers: the ingest port; default --server)",
    )
    parser.add_argument("--phones", type=int, default=10)
    parser.add_argument("--duration", type=float, default=60.0, help="seconds")
    parser.add_argument(
        "--push-period",
        type=float,
        default=DEFAULT_PUSH_PERIOD_S,
        metavar="S",
        help=f"Sensor Logger push interval, seconds (default {DEFAULT_PUSH_PERIOD_S:g}, the app's typical setting)",
    )
    parser.add_argument(
        "--outage",
        type=float,
        default=0.0,
        metavar="S",
        help="a share of the phones (--outage-share) loses Wi-Fi for S seconds once, in the middle half of "
        "the run, and then sends what it kept (default 0: none)",
    )
    parser.add_argument(
        "--outage-share",
        type=float,
        default=0.2,
        metavar="F",
        help="share of the phones with an outage (0.2)",
    )
    parser.add_argument("--token", default=os.environ.get("HUMANTRACK_TOKEN"), help="write token")
    parser.add_argument(
        "--procs", "--processes", dest="processes", type=int, default=2, help="load processes"
    )
    parser.add_argument("--server-pid", type=int, help="server pid for CPU and RSS (default: found by port)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")


def run(args: argparse.Namespace) -> int:
    if args.push_period <= 0 or args.duration <= 0 or args.phones < 1:
        print("humantrack load: --phones, --duration and --push-period must be positive")
        return 2
    if args.outage < 0 or not 0 <= args.outage_share <= 1:
        print("humantrack load: --outage must be 0 or more and --outage-share within [0, 1]")
        return 2
    fig = run_load(
        args.server.rstrip("/"),
        args.phones,
        args.duration,
        args.token,
        args.processes,
        push_period_s=args.push_period,
        server_pid=args.server_pid,
        ingest=args.ingest.rstrip("/") if args.ingest else None,
        outage_s=args.outage,
        outage_share=args.outage_share,
    )
    if args.json:
        print(json.dumps(fig, indent=2))
    else:
        for k, v in fig.items():
            print(f"{k:28s} {v}")
        print()
        print(table([fig]))
    ok = fig["failed"] == 0 and fig["samples_lost_or_duplicated"] == 0
    return 0 if ok else 1
