"""Ingest: Sensor Logger HTTP Push, our columnar IMU batches, UWB master data.

Each route: check the token (a dependency, before the body is read), read and parse the body,
convert it (server.parse), commit it (the store's writer), hand it to the runtime, reply.
A 200 reply means committed. The same ``(deviceId, sessionId, messageId)`` again is answered 200
with ``"duplicate": true`` and stored once. When too much is queued (the store's writer or the
runtime's inbox past ``ingest_queue_max`` / ``runtime_inbox_max``) the reply is 503 with
``Retry-After`` and nothing is stored. The ingest processes (:mod:`server.ingest_procs`) call the
same functions (:func:`phone`, :func:`imu`, :func:`uwb`) in the main process.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from typing import Any

from fastapi import APIRouter, Request

from server.auth import WriteAuth
from server.batches import PhoneBatch, UwbBatch
from server.config import Settings
from server.deps import MetricsDep, RuntimeDep, SettingsDep, StoreDep
from server.errors import Busy, HumantrackError
from server.parse import (
    ImuMessage,
    ParseStats,
    SensorLoggerMessage,
    UwbMessage,
    body_schema,
    imu_batch,
    json_body,
    parse_uwb,
    sensorlogger_batch,
    validate,
)
from server.prometheus import Metrics
from server.runtime import Runtime
from server.store import IngestResult, Store

router = APIRouter(prefix="/api/v1/ingest", tags=["ingest"])


async def read_json(request: Request) -> Any:
    """The request body decoded as JSON (the size limit is enforced by the app's body middleware)."""
    return json_body(await request.body())


def _reply(res: IngestResult, stats: ParseStats, samples: int) -> dict[str, Any]:
    return {
        "status": "ok",
        "stored": res.stored,
        "duplicate": not res.stored,
        "samples": samples if res.stored else 0,
        "dropped": stats.dropped,
        "ignored_readings": stats.ignored_readings,
        "person_id": res.person_id,
    }


def check_capacity(store: Store, runtime: Runtime, settings: Settings) -> None:
    """Back-pressure: :class:`Busy` (503 + Retry-After) when the writer or the runtime is too far behind."""
    if store.queue_depth > settings.ingest_queue_max:
        raise Busy(f"the store has {store.queue_depth} writes waiting; retry later", settings.retry_after_s)
    if runtime.inbox_depth > settings.runtime_inbox_max:
        raise Busy(f"the tracker runtime has {runtime.inbox_depth} messages waiting; retry later",
                   settings.retry_after_s)  # fmt: skip


async def phone(
    route: str, batch: PhoneBatch, stats: ParseStats, store: Store, runtime: Runtime, settings: Settings,
    metrics: Metrics,
) -> dict[str, Any]:  # fmt: skip
    """Commit a parsed phone message, hand it to the runtime, and the reply body."""
    check_capacity(store, runtime, settings)
    res = await store.ingest_phone(batch, settings.auto_register)
    metrics.messages.labels(route, "stored" if res.stored else "duplicate").inc()
    if res.stored:
        metrics.samples.labels("phone").inc(batch.n_samples)
        metrics.drop(stats.dropped)
        if res.person_id is not None:
            runtime.submit_phone(res.person_id, batch)
    return _reply(res, stats, batch.n_samples)


@contextlib.contextmanager
def _counting_rejects(metrics: MetricsDep, route: str) -> Iterator[None]:
    """Count a refused message (any HumantrackError inside) as ``rejected`` for ``route``, then re-raise."""
    try:
        yield
    except HumantrackError:
        metrics.messages.labels(route, "rejected").inc()
        raise


@router.post(
    "/sensorlogger",
    openapi_extra=body_schema(SensorLoggerMessage),
    summary="Sensor Logger HTTP Push (body unchanged)",
    responses={499: {"description": "a message for the phone's user (Sensor Logger shows it)"}},
)
async def ingest_sensorlogger(
    request: Request,
    _: WriteAuth,
    store: StoreDep,
    runtime: RuntimeDep,
    settings: SettingsDep,
    metrics: MetricsDep,
) -> dict[str, Any]:
    """Store one Sensor Logger message; 'test' pushes get 200 and are not stored."""
    received_ns = time.time_ns()
    with _counting_rejects(metrics, "sensorlogger"):
        parsed = sensorlogger_batch(
            await request.body(), received_ns, settings.max_clock_skew_s, store.session_frame
        )
        if parsed is None:
            metrics.messages.labels("sensorlogger", "test").inc()
            return {"status": "ok", "test": True}
        batch, stats = parsed
        return await phone("sensorlogger", batch, stats, store, runtime, settings, metrics)


@router.post("/imu", openapi_extra=body_schema(ImuMessage), summary="columnar IMU batch (our loggers)")
async def ingest_imu(
    request: Request,
    _: WriteAuth,
    store: StoreDep,
    runtime: RuntimeDep,
    settings: SettingsDep,
    metrics: MetricsDep,
) -> dict[str, Any]:
    """Store one columnar batch ``{deviceId, sessionId, messageId, sensors: {name: {t_ns, x, y, z}}}``."""
    received_ns = time.time_ns()
    return await imu(await request.body(), received_ns, store, runtime, settings, metrics)


async def imu(
    raw: bytes, received_ns: int, store: Store, runtime: Runtime, settings: Settings, metrics: Metrics
) -> dict[str, Any]:
    """The /imu route's work on a raw body (also called for the ingest processes)."""
    with _counting_rejects(metrics, "imu"):
        msg: ImuMessage = validate(ImuMessage, json_body(raw))
        batch, stats = imu_batch(msg, received_ns, settings.max_clock_skew_s)
        return await phone("imu", batch, stats, store, runtime, settings, metrics)


@router.post("/uwb", openapi_extra=body_schema(UwbMessage), summary="UWB master fixes and/or ranges")
async def ingest_uwb(
    request: Request,
    _: WriteAuth,
    store: StoreDep,
    runtime: RuntimeDep,
    settings: SettingsDep,
    metrics: MetricsDep,
) -> dict[str, Any]:
    """Store fixes ``{tag, time_ns, x, y, z?, quality?}`` and ranges ``{tag, time_ns, anchor, range_m}``.

    Fixes further than ``uwb_site_margin_m`` outside the site are rejected and counted
    (``dropped.outside_site``). With a ``messageId`` a repeat is stored once.
    """
    return await uwb(await request.body(), time.time_ns(), store, runtime, settings, metrics)


async def uwb(
    raw: bytes, received_ns: int, store: Store, runtime: Runtime, settings: Settings, metrics: Metrics
) -> dict[str, Any]:
    """The /uwb route's work on a raw body."""
    with _counting_rejects(metrics, "uwb"):
        batches, stats = parse_uwb(raw, received_ns, runtime.site, settings)
    return await store_uwb(batches, stats, store, runtime, settings, metrics)


async def store_uwb(
    batches: list[UwbBatch], stats: ParseStats, store: Store, runtime: Runtime, settings: Settings,
    metrics: Metrics,
) -> dict[str, Any]:  # fmt: skip
    """Commit a parsed UWB message's batches (also those an ingest process parsed), hand them to
    the runtime, and the reply body."""
    with _counting_rejects(metrics, "uwb"):
        check_capacity(store, runtime, settings)
        results = await store.ingest_uwb(batches, settings.auto_register) if batches else []
    new = [(b, r) for b, r in zip(batches, results, strict=True) if r.stored]
    metrics.messages.labels("uwb", "stored" if new or not batches else "duplicate").inc()
    metrics.drop(stats.dropped)
    for b, r in new:
        if r.person_id is not None:
            runtime.submit_uwb(r.person_id, b)
    n_fixes, n_ranges = sum(b.n_fixes for b, _ in new), sum(b.n_ranges for b, _ in new)
    if new:
        metrics.samples.labels("uwb_fix").inc(n_fixes)
        metrics.samples.labels("uwb_range").inc(n_ranges)
    return {
        "status": "ok",
        "stored": bool(new),
        "duplicate": bool(batches) and not new,
        "fixes": n_fixes,
        "ranges": n_ranges,
        "dropped": stats.dropped,
        "tags": {b.tag_id: r.person_id for b, r in zip(batches, results, strict=True)},
    }
