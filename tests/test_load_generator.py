"""loggers/load.py: pre-encoded Sensor Logger bodies, their shifted times, retries after 503, and the run's
histogram figures."""

from __future__ import annotations

import asyncio
import json
import time

import numpy as np

from loggers.load import (
    FIX_PERIOD_NS,
    SAMPLE_PERIOD_NS,
    EncodedPhone,
    RawHttp,
    SyntheticPhone,
    WorkerConfig,
    WorkerResult,
    _post,
    _run_phones,
    encode_template,
    lap_seconds,
)
from loggers.load_figures import bucket_quantile, delta_quantile, histogram_buckets, table
from tracker.formats.sensorlogger_push import parse_push

T0 = 1_765_800_000_000_000_000


def test_a_template_renders_the_message_it_was_made_from_with_shifted_times():
    p = SyntheticPhone(2, T0)
    msg = p.message(T0 + 1_000_000_000)
    tpl = encode_template(msg)
    assert json.loads(tpl.render(0, 7)) == dict(msg, messageId=7)
    shifted = json.loads(tpl.render(123_456_789_012, 8))
    assert [r["time"] for r in shifted["payload"]] == [r["time"] + 123_456_789_012 for r in msg["payload"]]
    assert [r["values"] for r in shifted["payload"]] == [r["values"] for r in msg["payload"]]


def test_a_lap_is_whole_push_fix_and_sample_periods():
    for period in (1.0, 0.25, 0.3):
        lap_ns = round(lap_seconds(SyntheticPhone(3, T0), period) * 1e9)
        assert (
            lap_ns % round(period * 1e9) == 0
            and lap_ns % FIX_PERIOD_NS == 0
            and lap_ns % SAMPLE_PERIOD_NS == 0
        )


def test_encoded_phone_sends_every_sample_once_in_order_across_laps():
    e = EncodedPhone.build(1, 1.0, clock_offset_ns=5_000)
    n = len(e.templates)
    times: list[int] = []
    for k in range(2 * n + 1):
        m = parse_push(e.body(k, T0), T0 + (k + 1) * 10**9, 60 * 10**9)
        assert m.message_id == k + 1
        times += m.sensors["gyroscope"][0].tolist()
    steps = np.diff(times)
    assert set(steps.tolist()) == {SAMPLE_PERIOD_NS}  # no gap or repeat at the laps' seams
    assert times[0] == T0 + 5_000


def test_encoded_fixes_are_the_phones_walk_at_the_fix_times():
    e = EncodedPhone.build(4, 1.0, clock_offset_ns=0)
    p = SyntheticPhone(4, T0, lap_s=e.lap_ns / 1e9)
    x, y, _ = p.truth(np.array([T0 + 3 * FIX_PERIOD_NS]))
    fix = json.loads(e.fix_prefix + b"%d" % T0 + e.fix_suffixes[3])
    assert abs(fix["x"] - x[0]) < 1.0 and abs(fix["y"] - y[0]) < 1.0  # 0.1 m noise
    assert fix["tag"] == p.tag_id


HIST = """# TYPE h histogram
h_bucket{le="0.1"} %d
h_bucket{le="1.0"} %d
h_bucket{le="+Inf"} %d
"""


def test_run_quantiles_count_only_what_the_run_added():
    before = HIST % (100, 100, 100)  # the server's past: all fast
    after = HIST % (100, 200, 200)  # the run: 100 observations between 0.1 and 1 s
    assert histogram_buckets(after, "h") == {0.1: 100, 1.0: 200, float("inf"): 200}
    assert abs(delta_quantile(before, after, "h", 0.5) - 0.55) < 1e-9
    assert bucket_quantile({0.1: 0.0, 1.0: 0.0, float("inf"): 0.0}, 0.5) is None


def test_table_marks_a_lag_past_the_top_bucket_as_a_lower_bound():
    fig = {"phones": 5, "sample_to_pose_p99_ms": 5000.0, "sample_to_pose_top_bucket_ms": 5000.0}
    row = table([fig]).splitlines()[2]
    assert "≥ 5000" in row and row.startswith("| 5 |")


def _busy_then_ok_server(n_busy: int, retry_after: str):
    """A one-route HTTP server answering 503 + Retry-After ``n_busy`` times, then 200."""
    seen: list[bytes] = []

    async def handle(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        while True:
            try:
                head = await reader.readuntil(b"\r\n\r\n")
            except asyncio.IncompleteReadError:
                break
            n = int(head.lower().split(b"content-length:")[1].split(b"\r\n")[0])
            seen.append(await reader.readexactly(n))
            if len(seen) <= n_busy:
                body = b'{"detail": "busy"}'
                writer.write(b"HTTP/1.1 503 Service Unavailable\r\nretry-after: %s\r\ncontent-length: %d\r\n\r\n%s"
                             % (retry_after.encode(), len(body), body))  # fmt: skip
            else:
                body = b'{"stored": true, "samples": 3}'
                writer.write(b"HTTP/1.1 200 OK\r\ncontent-length: %d\r\n\r\n%s" % (len(body), body))
            await writer.drain()
        writer.close()

    return handle, seen


def test_a_post_refused_with_503_is_sent_again_after_retry_after_until_acknowledged():
    async def main() -> tuple[dict | None, WorkerResult, list[bytes], float]:
        handle, seen = _busy_then_ok_server(2, "0.05")
        server = await asyncio.start_server(handle, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        res, lat = WorkerResult(), []
        client = RawHttp(f"http://127.0.0.1:{port}", 5.0)
        t0 = time.monotonic()
        ack = await _post(client, "/x", b'{"a": 1}', res, lat, time.monotonic() + 5.0)
        waited = time.monotonic() - t0
        client.close()
        server.close()
        return ack, res, seen, waited

    ack, res, seen, waited = asyncio.run(main())
    assert ack == {"stored": True, "samples": 3}
    assert (res.sent, res.acked, res.retries, res.failed) == (1, 1, 2, 0)
    assert seen == [b'{"a": 1}'] * 3  # the same message each time
    assert waited >= 0.1  # twice the server's Retry-After


def test_a_post_still_refused_when_the_run_is_over_counts_as_failed():
    async def main() -> WorkerResult:
        handle, _ = _busy_then_ok_server(100, "0.05")
        server = await asyncio.start_server(handle, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        res = WorkerResult()
        client = RawHttp(f"http://127.0.0.1:{port}", 5.0)
        assert await _post(client, "/x", b"{}", res, [], time.monotonic() + 0.3) is None
        client.close()
        server.close()
        return res

    res = asyncio.run(main())
    assert res.acked == 0 and res.failed == 1 and 2 <= res.retries <= 6


def test_a_phone_in_a_wifi_outage_keeps_its_messages_and_sends_them_in_order_when_it_ends():
    """--outage: nothing from the phone during the outage, then what it kept, in order, before its
    next message; every message sent once; the master's fixes go on meanwhile."""
    got: list[tuple[float, bytes, bytes]] = []  # (receive time, path, body)

    async def handle(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        while True:
            try:
                head = await reader.readuntil(b"\r\n\r\n")
            except asyncio.IncompleteReadError:
                break
            n = int(head.lower().split(b"content-length:")[1].split(b"\r\n")[0])
            body = await reader.readexactly(n)
            got.append((time.monotonic(), head.split(b" ")[1], body))
            reply = b'{"stored": true, "samples": 1, "fixes": 1}'
            writer.write(b"HTTP/1.1 200 OK\r\ncontent-length: %d\r\n\r\n%s" % (len(reply), reply))
            await writer.drain()
        writer.close()

    async def main() -> tuple[WorkerResult, float]:
        server = await asyncio.start_server(handle, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        cfg = WorkerConfig(f"http://127.0.0.1:{port}", None, 0, 1, 3.0, 0, 0.25, "", 1.0, 1.0)
        start = time.monotonic()
        res = await _run_phones(cfg, [EncodedPhone.build(0, 0.25, 0)], T0, start)
        server.close()
        return res, start

    res, start = asyncio.run(main())
    assert res.outages == 1 and res.failed == 0
    phone = [(t - start, json.loads(b)["messageId"]) for t, path, b in got if b"sensorlogger" in path]
    fixes = [t - start for t, path, _ in got if b"uwb" in path]
    ids = [m for _, m in phone]
    assert sorted(ids) == ids == list(range(1, 12))  # messages 1..11 of 3 s at 0.25 s, once, in order
    gaps = np.diff([t for t, _ in phone])
    k = int(np.argmax(gaps))
    assert 0.9 < gaps[k] < 1.3  # the outage: a second with nothing from the phone ...
    assert np.all(gaps[k + 1 : k + 4] < 0.05)  # ... then what it kept, at once
    t_gap0, t_gap1 = phone[k][0], phone[k + 1][0]
    assert sum(t_gap0 < t < t_gap1 for t in fixes) >= 8  # the master posts on at 10 Hz
