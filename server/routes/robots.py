"""Robots: ``POST /api/v1/ingest/robots`` (fleet states) and ``GET /api/v1/robots`` (the latest ones).

Body: ``{"source": "fleet", "messageId"?: ..., "robots": [{"id", "time_ns", "x", "y",
"heading_rad"?, "radius_m"?, "speed_mps"?}]}`` (m, rad CCW from +x, m/s, epoch ns). The ingest
rules of the other routes hold: the write token; a value that cannot be used gets 422 naming the
field and nothing is stored; with a ``messageId`` a repeated message is stored once (200,
``"duplicate": true``).
"""

from __future__ import annotations

import math
import time
from typing import Annotated, Any

from fastapi import APIRouter, Request
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field

from server.auth import ReadAuth, WriteAuth
from server.deps import SettingsDep
from server.errors import BadInput
from server.parse import EpochNs, Number, _not_bool, body_schema, clock_window, validate
from server.routes.ingest import read_json
from server.safety import SafetyDep
from tracker.safety import RobotState

router = APIRouter(prefix="/api/v1", tags=["robots"])

#: Largest robot radius accepted (m): bigger is a typo or a unit error.
MAX_ROBOT_RADIUS_M = 20.0
#: Largest robot speed accepted (m/s).
MAX_ROBOT_SPEED_MPS = 20.0


class RobotIn(BaseModel):
    model_config = ConfigDict(extra="ignore")
    id: str = Field(min_length=1, max_length=200)
    time_ns: EpochNs
    x: Number = Field(description="m, site frame")
    y: Number = Field(description="m, site frame")
    heading_rad: Number | None = Field(None, description="rad, CCW from +x")
    radius_m: Number | None = Field(
        None, gt=0, le=MAX_ROBOT_RADIUS_M, description="m; default: the safety settings' robot_radius_m"
    )
    speed_mps: Number | None = Field(None, ge=0, le=MAX_ROBOT_SPEED_MPS, description="m/s")


class RobotsMessage(BaseModel):
    model_config = ConfigDict(extra="ignore")
    source: str = Field(min_length=1, max_length=200, description="the fleet manager sending")
    messageId: Annotated[int | str | None, BeforeValidator(_not_bool)] = Field(
        None, description="a repeat of the same (source, messageId) is stored once"
    )
    robots: list[RobotIn] = Field(min_length=1, max_length=10000)


def robot_states(msg: RobotsMessage, now_ns: int, max_skew_s: float) -> list[RobotState]:
    """Checked states; BadInput naming ``robots[i].<field>``."""
    out = []
    lo, hi = clock_window(now_ns, max_skew_s)
    for i, r in enumerate(msg.robots):
        for name in ("x", "y", "heading_rad", "radius_m", "speed_mps"):
            v = getattr(r, name)
            if v is not None and not math.isfinite(v):
                raise BadInput(f"robots[{i}].{name}: must be finite", field=f"robots[{i}].{name}")
        if not lo <= r.time_ns <= hi:
            raise BadInput(
                f"robots[{i}].time_ns: more than {max_skew_s:g} s from the server's clock",
                field=f"robots[{i}].time_ns",
            )
        if r.radius_m is not None and not 0 < r.radius_m <= MAX_ROBOT_RADIUS_M:
            raise BadInput(
                f"robots[{i}].radius_m: must be in (0, {MAX_ROBOT_RADIUS_M:g}] m",
                field=f"robots[{i}].radius_m",
            )
        if r.speed_mps is not None and not 0 <= r.speed_mps <= MAX_ROBOT_SPEED_MPS:
            raise BadInput(
                f"robots[{i}].speed_mps: must be in [0, {MAX_ROBOT_SPEED_MPS:g}] m/s",
                field=f"robots[{i}].speed_mps",
            )
        out.append(
            RobotState(
                r.id, r.time_ns, r.x, r.y,
                math.nan if r.heading_rad is None else r.heading_rad, r.radius_m,
                math.nan if r.speed_mps is None else r.speed_mps,
            )
        )  # fmt: skip
    return out


@router.post(
    "/ingest/robots", openapi_extra=body_schema(RobotsMessage), summary="robot states from a fleet manager"
)
async def ingest_robots(
    request: Request, _: WriteAuth, settings: SettingsDep, safety: SafetyDep
) -> dict[str, Any]:
    received_ns = time.time_ns()
    msg: RobotsMessage = validate(RobotsMessage, await read_json(request))
    states = robot_states(msg, received_ns, settings.max_clock_skew_s)
    mid = None if msg.messageId is None else str(msg.messageId)
    stored = await safety.ingest_robots(msg.source, mid, received_ns, states)
    return {"status": "ok", "stored": stored, "duplicate": not stored, "robots": len(states) if stored else 0}


@router.get("/robots", summary="the robots' latest states, and who is in a fence or an alert")
async def get_robots(_: ReadAuth, safety: SafetyDep) -> dict[str, Any]:
    return safety.snapshot()
