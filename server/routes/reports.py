"""Session reports, references, activity labels and re-processing (issue 5).

- ``GET  /api/v1/sessions/{id}/report.html``: one self-contained page (read token).
- ``GET  /api/v1/sessions/{id}/report.json``: the same numbers for machines (read token).
- ``POST /api/v1/sessions/{id}/reference``: a reference polyline, timed points or a timed track.
- ``POST /api/v1/sessions/{id}/labels``: true activity over time (for the confusion matrix).
- ``POST /api/v1/sessions/{id}/reprocess``: run the stored raw data through the tracker again with
  some settings changed; the result is stored as a new variant that the report shows side by side.

Routes parse and validate, call :mod:`server.reports.from_store` and :func:`build_report`, and
return. They are plain ``def`` so the CPU-bound work runs in the thread pool, not on the event loop.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Body, Path
from fastapi.responses import HTMLResponse, JSONResponse
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, StrictFloat

from server.auth import ReadAuth, WriteAuth
from server.deps import StoreDep
from server.errors import BadInput
from server.parse import _not_bool
from server.reports import Reference, ReportInput, build_report, report_json
from server.reports import from_store as fs

router = APIRouter(prefix="/api/v1/sessions", tags=["reports"])

#: An epoch-ns time of a reference or a label: a signed 64-bit integer (not a boolean).
SignedInt64 = Annotated[int, Field(ge=-(2**63), le=2**63 - 1), BeforeValidator(_not_bool)]
SessionId = Annotated[str, Path(min_length=1, max_length=200, description="session id")]


class TimedPoint(BaseModel):
    """A reference point: where the person was (GF metres) at ``t_ns`` (epoch ns, phone clock)."""

    model_config = ConfigDict(extra="forbid")
    t_ns: SignedInt64
    x: StrictFloat
    y: StrictFloat


#: Which fields each reference kind needs (JSON Schema ``anyOf``: Reference.from_dict's rules).
_REFERENCE_FORMS: list[dict[str, Any]] = [
    {"properties": {"kind": {"const": "polyline"},
                    "points": {"type": "array", "minItems": 2, "items": {"type": "array"}}},
     "required": ["points"]},
    {"properties": {"kind": {"enum": ["points", "track"]},
                    "points": {"type": "array", "minItems": 1, "items": {"type": "object"}}},
     "required": ["points"]},
    {"properties": {"kind": {"const": "track"}, "points": {"not": {}},
                    "t_ns": {"type": "array", "minItems": 1}, "x": {"type": "array", "minItems": 1},
                    "y": {"type": "array", "minItems": 1}},
     "required": ["t_ns", "x", "y"]},
]  # fmt: skip


class ReferenceBody(BaseModel):
    """A reference. ``polyline``: ``points`` as ``[[x, y], ...]`` (untimed path);
    ``points``: ``points`` as ``[{t_ns, x, y}, ...]``; ``track``: either form of timed points, or the
    columns ``t_ns``, ``x``, ``y`` (of one length). At least one point."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"anyOf": _REFERENCE_FORMS})
    kind: Literal["polyline", "points", "track"]
    label: str = Field("", max_length=200)
    points: list[tuple[StrictFloat, StrictFloat]] | list[TimedPoint] | None = None
    t_ns: list[SignedInt64] | None = None
    x: list[StrictFloat] | None = None
    y: list[StrictFloat] | None = None


class LabelsBody(BaseModel):
    """True activity: ``labels[i]`` ('still' | 'motion') holds from ``t_ns[i]`` until ``t_ns[i+1]``
    (``t_ns`` and ``labels`` of one length, ``t_ns`` increasing)."""

    model_config = ConfigDict(extra="forbid")
    t_ns: list[SignedInt64]
    labels: list[Literal["still", "motion"]]


class ReprocessBody(BaseModel):
    """``settings``: TrackerSettings fields to change (nested ``magcal`` as an object of its fields);
    ``variant``: the name to store the result under (default ``reprocess-N``)."""

    model_config = ConfigDict(extra="forbid")
    settings: dict[str, Any] = Field(default_factory=dict, json_schema_extra=fs.settings_schema())
    variant: str | None = Field(None, pattern=fs.VARIANT_NAME.pattern)


def _input(store: Any, session_id: str) -> ReportInput:
    try:
        return fs.load_report_input(store, session_id)
    except ValueError as e:  # a stored reference or labels document that no longer parses
        raise BadInput(f"stored data for this session cannot be reported: {e}") from e


@router.get("/{session_id}/report.html", response_class=HTMLResponse, summary="Session report (HTML)")
def get_report_html(session_id: SessionId, store: StoreDep, _auth: ReadAuth) -> HTMLResponse:
    """One self-contained HTML page: figures inline, no external URL, prints well."""
    rep = build_report(_input(store, session_id))
    return HTMLResponse(
        rep.html,
        headers={"Content-Disposition": f'inline; filename="report-{_safe(session_id)}.html"'},
    )


@router.get("/{session_id}/report.json", summary="Session report (JSON)")
def get_report_json(session_id: SessionId, store: StoreDep, _auth: ReadAuth) -> JSONResponse:
    """Every number of the HTML report."""
    return JSONResponse(report_json(_input(store, session_id)))


@router.post("/{session_id}/reference", status_code=201, summary="Set the session's reference")
def post_reference(
    session_id: SessionId, body: Annotated[ReferenceBody, Body()], store: StoreDep, _auth: WriteAuth
) -> dict[str, Any]:
    """Store the ground truth the report scores the tracks against (replaces an earlier one)."""
    try:
        ref = Reference.from_dict(body.model_dump(exclude_none=True))
    except ValueError as e:
        raise BadInput(str(e), field=_field_of(e)) from e
    fs.put_reference(store, session_id, ref)
    return {"session": session_id, "kind": ref.kind, "points": len(ref.xy), "label": ref.label}


@router.post("/{session_id}/labels", status_code=201, summary="Set the session's true activity labels")
def post_labels(
    session_id: SessionId, body: Annotated[LabelsBody, Body()], store: StoreDep, _auth: WriteAuth
) -> dict[str, Any]:
    """Store true activity over time; the report then shows the confusion matrix (Tables I–II)."""
    try:
        labels = fs.labels_from_dict(body.model_dump())
    except ValueError as e:
        raise BadInput(str(e), field=_field_of(e)) from e
    fs.put_labels(store, session_id, labels)
    return {"session": session_id, "labels": len(labels.labels)}


@router.post("/{session_id}/reprocess", status_code=201, summary="Re-process the session with other settings")
def post_reprocess(
    session_id: SessionId, body: Annotated[ReprocessBody, Body()], store: StoreDep, _auth: WriteAuth
) -> dict[str, Any]:
    """Run the stored raw data through the tracker with ``settings`` changed; store it as a variant.

    Unknown setting names or values of the wrong type: 422 naming the field. Raw data is never modified.
    """
    store.session(session_id)  # 404 before any work
    variant = body.variant
    if variant == fs.LIVE:
        raise BadInput(
            f"variant: {fs.LIVE!r} is the runtime's own track; choose another name", field="variant"
        )
    if variant is None:
        existing = set(store.variants(session_id))
        n = 1
        while f"reprocess-{n}" in existing:
            n += 1
        variant = f"reprocess-{n}"
    try:
        return fs.reprocess(store, session_id, variant, body.settings)
    except fs.SettingsError as e:
        raise BadInput(str(e), field=f"settings.{e.field}") from e
    except fs.TrackerRunError as e:
        raise BadInput(str(e), field="settings") from e
    except ValueError as e:  # the variant name
        raise BadInput(str(e), field="variant") from e


def _field_of(e: Exception) -> str:
    """The field a model error names ("reference.points: ..." -> "points")."""
    head = str(e).split(":")[0].strip()
    return head.split(".", 1)[1] if "." in head else head


def _safe(name: str) -> str:
    """A session id usable in a file name (and in an HTTP header: ASCII only)."""
    return "".join(c if (c.isascii() and c.isalnum()) or c in "-_." else "_" for c in name)[:80]
