"""The site: anchors, racks, zones (DESIGN.md's site JSON) and anchor self-calibration."""

from __future__ import annotations

import math
from typing import Any

from fastapi import APIRouter, Body
from pydantic import BaseModel, ConfigDict, Field, StrictFloat

from server.auth import ReadAuth, WriteAuth
from server.deps import RuntimeDep, StoreDep
from server.errors import BadInput, NotFound
from server.parse import Id, inline_schema, validate
from tracker.types import Site

router = APIRouter(prefix="/api/v1/site", tags=["site"])


class AnchorIn(BaseModel):
    model_config = ConfigDict(extra="allow")
    id: Id
    x: StrictFloat = Field(description="m, GF")
    y: StrictFloat = Field(description="m, GF")
    z: StrictFloat = Field(0.0, description="m, above the floor")


class RackIn(BaseModel):
    model_config = ConfigDict(extra="allow")
    xmin: StrictFloat
    ymin: StrictFloat
    xmax: StrictFloat
    ymax: StrictFloat
    height: StrictFloat = Field(2.5, description="m")


class SiteIn(BaseModel):
    """DESIGN.md's site JSON (what Site.from_dict reads; checked with this model first)."""

    model_config = ConfigDict(extra="allow")
    name: Any = Field(None, description="shown as text")
    anchors: list[AnchorIn] = Field(min_length=1)
    racks: list[RackIn] | None = None
    zones: list[Any] | None = Field(None, description="fences of the site (objects; others are ignored)")
    tag_height_m: StrictFloat | None = Field(None, description="m (default 1.0)")
    floorplan: Any = Field(
        None, description="the floor-plan image and its placement (an object; anything else is ignored)"
    )


class AnchorRange(BaseModel):
    a: str | int
    b: str | int
    range_m: StrictFloat = Field(gt=0, description="m, between anchors a and b (a != b)")


class CalibrateIn(BaseModel):
    ranges: list[AnchorRange] = Field(min_length=1, description="inter-anchor ranges (repeats allowed)")
    anchor_z: dict[str, float] | float | None = Field(None, description="known anchor heights, m")
    order: list[str] | None = Field(None, description="GF order: first = anchor 1 (origin), second = x axis")
    store: bool = Field(True, description="store the result as the site's anchors (racks and zones kept)")


@router.get("")
def get_site(_: ReadAuth, store: StoreDep) -> dict[str, Any]:
    site = store.site()
    if site is None:
        raise NotFound("no site stored yet: PUT /api/v1/site with DESIGN.md's site JSON")
    return site.to_dict()


@router.put("", summary="store the site (DESIGN.md's site JSON)")
def put_site(
    _: WriteAuth,
    store: StoreDep,
    runtime: RuntimeDep,
    body: dict[str, Any] = Body(..., json_schema_extra=inline_schema(SiteIn)),
) -> dict[str, Any]:
    validate(SiteIn, body)
    try:
        site = Site.from_dict(body)
    except (ValueError, TypeError, AttributeError, KeyError) as e:
        raise BadInput(f"site: {e}" if not str(e).startswith("site") else str(e), field="site") from e
    store.put_site(site)
    runtime.set_site(site)
    return site.to_dict()


@router.post("/calibrate", summary="anchor positions from inter-anchor ranges (self-calibration)")
def calibrate(body: CalibrateIn, _: WriteAuth, store: StoreDep, runtime: RuntimeDep) -> dict[str, Any]:
    from tracker.uwb import calibrate_anchors

    for i, r in enumerate(body.ranges):
        if not math.isfinite(r.range_m) or r.range_m <= 0:
            raise BadInput(
                f"ranges[{i}].range_m: must be a positive finite number", field=f"ranges[{i}].range_m"
            )
        if str(r.a) == str(r.b):
            raise BadInput(f"ranges[{i}]: a and b are the same anchor", field=f"ranges[{i}].b")
    try:
        cal = calibrate_anchors(
            [(str(r.a), str(r.b), r.range_m) for r in body.ranges], anchor_z=body.anchor_z, order=body.order
        )
    except (ValueError, KeyError) as e:
        raise BadInput(f"ranges: {e}", field="ranges") from e
    old = store.site()
    new = cal.to_site(tag_height_m=old.tag_height_m if old else 1.0, name=old.name if old else "site")
    if old is not None:
        new = Site(new.anchors, old.racks, old.zones, old.tag_height_m, old.floorplan, old.name)
    if body.store:
        store.put_site(new)
        runtime.set_site(new)
    return {
        "site": new.to_dict(),
        "rms_m": cal.rms,
        "order": list(cal.order),
        "pair_residuals": [{"a": a, "b": b, "residual_m": v} for (a, b), v in cal.pair_residuals.items()],
        "stored": body.store,
    }
