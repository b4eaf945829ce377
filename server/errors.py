"""Small named exceptions raised by routes, the store and the runtime, mapped to HTTP in one place
(:func:`install_handlers`), and documented in the OpenAPI schema in one place too
(:func:`document_errors`: every 4xx/5xx a route can answer, each with the :class:`ErrorBody` schema).

Sensor Logger shows the text of an HTTP 499 reply to its user, so errors meant for the person holding
the phone carry ``for_phone=True`` and are answered 499 as plain text on the Sensor Logger route.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from typing import Any

from fastapi import APIRouter, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, PlainTextResponse, Response
from fastapi.routing import APIRoute
from fastapi.utils import create_model_field
from pydantic import BaseModel, Field
from starlette.exceptions import HTTPException as StarletteHTTPException

#: Sensor Logger displays the body of a reply with this status to the phone's user.
SENSOR_LOGGER_MESSAGE_STATUS = 499


class HumantrackError(Exception):
    """Base: ``status`` is the HTTP status, ``detail`` the human text, ``field`` the offending field."""

    status: int = 400

    def __init__(self, detail: str, field: str | None = None, for_phone: bool = False) -> None:
        super().__init__(detail)
        self.detail = detail
        self.field = field
        self.for_phone = for_phone


class BadInput(HumantrackError):
    """The body parsed, but a value is unusable (timestamps out of range, going backwards, ...)."""

    status = 422


class NotFound(HumantrackError):
    """No such person, session, site ..."""

    status = 404


class NotRegistered(HumantrackError):
    """A phone or tag streamed while auto-registration is off."""

    status = 403


class Conflict(HumantrackError):
    """The request contradicts stored state (a session id already used by another phone, ...)."""

    status = 409


class Unauthorized(HumantrackError):
    """Missing or wrong token."""

    status = 401


class Forbidden(HumantrackError):
    """A read-only token used for writing."""

    status = 403


class BodyTooLarge(HumantrackError):
    """Request body over ``Settings.max_body_bytes``."""

    status = 413


class Unavailable(HumantrackError):
    """The store or runtime is shutting down."""

    status = 503


class Busy(Unavailable):
    """Back-pressure: too much is queued; the client should retry after ``retry_after_s`` seconds."""

    def __init__(self, detail: str, retry_after_s: int, field: str | None = None) -> None:
        super().__init__(detail, field)
        self.retry_after_s = retry_after_s


def error_headers(exc: HumantrackError) -> dict[str, str] | None:
    """Headers an error reply carries: ``WWW-Authenticate`` for 401, ``Retry-After`` for back-pressure."""
    if isinstance(exc, Unauthorized):
        return {"WWW-Authenticate": "Bearer"}
    if isinstance(exc, Busy):
        return {"Retry-After": str(exc.retry_after_s)}
    return None


class ErrorItem(BaseModel):
    """One of the problems of a refused request body or query."""

    field: str = Field(description="where: 'payload[3].time', 'person', 'body'")
    msg: str = Field(description="what is wrong with it")


class ErrorBody(BaseModel):
    """The JSON body of every error reply (4xx and 5xx)."""

    detail: str = Field(description="what went wrong, for a person to read")
    status: int = Field(description="the HTTP status again", ge=400, le=599)
    field: str | None = Field(None, description="the offending field, when there is one")
    errors: list[ErrorItem] | None = Field(None, description="every problem found (422 from validation)")


#: What each status means on this API (the description of its documented response).
ERROR_MEANINGS: dict[int, str] = {
    400: "malformed JSON body",
    401: "missing or wrong token",
    403: "the read token used for writing, or a phone or tag not registered (auto-registration off)",
    404: "no such person, session, fence or site",
    409: "the request contradicts stored state (a session id used by another phone, the live variant)",
    413: "request body over the size limit",
    422: "the body or a parameter is unusable; 'field' names it",
    503: "the store, runtime or safety service is shutting down, or too much is queued (back-pressure: retry after the Retry-After header's seconds)",
}
#: Extra statuses of single operations ((method, path) -> statuses), beyond what their shape implies
#: (see :func:`route_errors`).
ROUTE_ERRORS: dict[tuple[str, str], tuple[int, ...]] = {
    ("GET", "/api/v1/site"): (404,),
    ("POST", "/api/v1/ingest/sensorlogger"): (409,),
    ("POST", "/api/v1/ingest/imu"): (409,),
    ("POST", "/api/v1/sessions/{session_id}/reprocess"): (409,),
}
_PATH_PARAM = re.compile(r"\{[^}]+\}")


def route_errors(route: APIRoute) -> set[int]:
    """The error statuses ``route`` can answer, from its shape: 401/403/503 behind a token, 422 with
    parameters or a body, 400/413 with a body, 404 with a path parameter (but PUT), plus :data:`ROUTE_ERRORS`."""
    codes: set[int] = set()
    deps = {getattr(d.call, "__name__", "") for d in route.dependant.dependencies}
    methods = route.methods or set()
    has_body = route.body_field is not None or "requestBody" in (route.openapi_extra or {})
    if deps & {"require_read", "require_write"}:
        codes |= {401, 403, 503}
    if route.dependant.query_params or route.dependant.path_params or has_body:
        codes.add(422)
    if has_body or methods & {"POST", "PUT", "PATCH"}:
        codes |= {400, 413, 422}
    if _PATH_PARAM.search(route.path_format) and methods - {"PUT"}:  # PUT creates what is not there
        codes.add(404)
    for m in methods:
        codes |= set(ROUTE_ERRORS.get((m, route.path_format), ()))
    return codes


def document_errors(routers: Iterable[APIRouter]) -> None:
    """Document every error reply of every route of ``routers`` in the OpenAPI schema, with
    :class:`ErrorBody` (replacing FastAPI's own 422 schema, which is not what
    :func:`install_handlers` sends). Call it before the routers are included in the app."""
    for route in (r for router in routers for r in router.routes):
        if not isinstance(route, APIRoute) or not route.include_in_schema:
            continue
        responses = dict(route.responses)
        json_route = (
            route.response_class is JSONResponse
            or not isinstance(route.response_class, type)
            or (getattr(route.response_class, "media_type", None) == "application/json")
        )
        for code in sorted(route_errors(route)):
            if json_route:
                doc: dict[str, Any] = {"model": ErrorBody}
            else:  # an HTML or CSV route: its errors are JSON all the same
                doc = {
                    "content": {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorBody"}}}
                }
            responses.setdefault(code, {**doc, "description": ERROR_MEANINGS[code]})
        route.responses = responses
        # what APIRoute.__init__ derives from ``responses`` (FastAPI adds its own 422 schema unless
        # the route documents a 422 itself)
        route.response_fields = {
            code: create_model_field(name=f"Response_{code}_{route.unique_id}", type_=r["model"], mode="serialization")
            for code, r in responses.items()
            if isinstance(r, dict) and r.get("model") is not None
        }  # fmt: skip


def error_body(status: int, detail: str, field: str | None = None) -> dict[str, Any]:
    """The JSON body of every error reply."""
    body: dict[str, Any] = {"detail": detail, "status": status}
    if field is not None:
        body["field"] = field
    return body


def _is_sensor_logger(request: Request) -> bool:
    return request.url.path.endswith("/ingest/sensorlogger")


async def _humantrack_error(request: Request, exc: Exception) -> Response:
    if not isinstance(exc, HumantrackError):  # registered for this class only
        raise exc
    headers = error_headers(exc)
    if exc.for_phone and _is_sensor_logger(request):
        return PlainTextResponse(exc.detail, status_code=SENSOR_LOGGER_MESSAGE_STATUS, headers=headers)
    return JSONResponse(
        error_body(exc.status, exc.detail, exc.field), status_code=exc.status, headers=headers
    )


def _loc_to_field(loc: tuple[Any, ...] | list[Any]) -> str:
    """('body', 'payload', 3, 'time') -> 'payload[3].time'."""
    out = ""
    for part in loc:
        if part in ("body", "query", "path", "header") and not out:
            continue
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "body"


def _msg(e: Any) -> str:
    """pydantic's message, in JSON words where pydantic says Python's ('dictionary')."""
    return "must be a JSON object" if e.get("type") == "dict_type" else str(e.get("msg", "invalid"))


async def _validation_error(request: Request, exc: Exception) -> Response:
    if not isinstance(exc, RequestValidationError):
        raise exc
    errors = exc.errors()
    if any(e.get("type") == "json_invalid" for e in errors):
        return JSONResponse(error_body(400, "malformed JSON body"), status_code=400)
    first = errors[0] if errors else {"loc": ("body",), "msg": "invalid"}
    field = _loc_to_field(first.get("loc", ("body",)))
    detail = f"{field}: {_msg(first)}"
    body = error_body(422, detail, field)
    body["errors"] = [{"field": _loc_to_field(e.get("loc", ())), "msg": _msg(e)} for e in errors[:20]]
    return JSONResponse(body, status_code=422)


def allowed_methods(app: FastAPI, path: str) -> list[str]:
    """The methods the OpenAPI schema documents for ``path`` (every operation whose template matches)."""
    methods: set[str] = set()
    for template, ops in app.openapi().get("paths", {}).items():
        pattern = (
            "^" + _PATH_PARAM.sub("[^/]+", re.escape(template).replace(r"\{", "{").replace(r"\}", "}")) + "$"
        )
        if re.match(pattern, path):
            methods |= {m.upper() for m in ops}
    return sorted(methods)


async def _http_error(request: Request, exc: Exception) -> Response:
    """Starlette's own errors (no such route, method not allowed) in the same body as ours; a 405
    names every method the path has (Starlette names only those of the first route it matched)."""
    if not isinstance(exc, StarletteHTTPException):
        raise exc
    headers = dict(exc.headers or {})
    if exc.status_code == 405:
        headers["Allow"] = ", ".join(allowed_methods(request.app, request.url.path))
    return JSONResponse(
        error_body(exc.status_code, str(exc.detail)), status_code=exc.status_code, headers=headers
    )


def install_handlers(app: FastAPI) -> None:
    """Map every named exception (and FastAPI's validation errors) to its HTTP reply."""
    app.add_exception_handler(HumantrackError, _humantrack_error)
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(StarletteHTTPException, _http_error)
