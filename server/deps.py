"""FastAPI dependencies as ``Annotated`` aliases: the app's store, runtime, settings and metrics.

Everything lives on ``app.state`` (set by the lifespan in :mod:`server.app`); nothing module-level.
They are ``async`` because they do no I/O: FastAPI runs a plain ``def`` dependency in its thread
pool, and five thread hand-offs per request cost more than the request under load.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends
from starlette.requests import HTTPConnection

from server.config import Settings
from server.prometheus import Metrics
from server.runtime import Runtime
from server.store import Store


async def get_store(conn: HTTPConnection) -> Store:
    return conn.app.state.store


async def get_runtime(conn: HTTPConnection) -> Runtime:
    return conn.app.state.runtime


async def get_settings(conn: HTTPConnection) -> Settings:
    return conn.app.state.settings


async def get_metrics(conn: HTTPConnection) -> Metrics:
    return conn.app.state.metrics


StoreDep = Annotated[Store, Depends(get_store)]
RuntimeDep = Annotated[Runtime, Depends(get_runtime)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
MetricsDep = Annotated[Metrics, Depends(get_metrics)]
