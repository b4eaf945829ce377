"""/healthz (liveness and readiness) and /metrics (Prometheus text format)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter
from fastapi.responses import Response
from prometheus_client import CONTENT_TYPE_LATEST

from server.deps import MetricsDep, RuntimeDep, StoreDep

router = APIRouter(tags=["health"])


@router.get("/healthz")
def healthz(store: StoreDep, runtime: RuntimeDep) -> dict[str, Any]:
    """ok: the store answers; ready: the trackers have been rebuilt after start."""
    return {
        "status": "ok",
        "ready": runtime.ready.is_set(),
        "schema_version": store.schema_version(),
        "runtime_error": None if runtime.error is None else repr(runtime.error),
        "counters": dict(runtime.counters),
    }


@router.get("/metrics", response_class=Response, responses={200: {"content": {"text/plain": {}}}})
def metrics(m: MetricsDep) -> Response:
    return Response(m.render(), media_type=CONTENT_TYPE_LATEST)
