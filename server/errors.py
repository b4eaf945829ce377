"""Small named exceptions raised by routes, the store and the runtime, mapped to HTTP in one place
(:func:`install_handlers`).

Sensor Logger shows the text of an HTTP 499 reply to its user, so errors meant for the person holding
the phone carry ``for_phone=True`` and are answered 499 as plain text on the Sensor Logger route.
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, PlainTextResponse, Response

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


async def _validation_error(request: Request, exc: Exception) -> Response:
    if not isinstance(exc, RequestValidationError):
        raise exc
    errors = exc.errors()
    if any(e.get("type") == "json_invalid" for e in errors):
        return JSONResponse(error_body(400, "malformed JSON body"), status_code=400)
    first = errors[0] if errors else {"loc": ("body",), "msg": "invalid"}
    field = _loc_to_field(first.get("loc", ("body",)))
    detail = f"{field}: {first.get('msg', 'invalid')}"
    body = error_body(422, detail, field)
    body["errors"] = [{"field": _loc_to_field(e.get("loc", ())), "msg": e.get("msg")} for e in errors[:20]]
    return JSONResponse(body, status_code=422)


def install_handlers(app: FastAPI) -> None:
    """Map every named exception (and FastAPI's validation errors) to its HTTP reply."""
    app.add_exception_handler(HumantrackError, _humantrack_error)
    app.add_exception_handler(RequestValidationError, _validation_error)
