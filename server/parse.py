"""Ingest bodies: pydantic models at the HTTP boundary and their conversion into store records.

One rule for bad numbers, everywhere: a reading (or columnar sample, or UWB fix/range) whose
x, y or z (range_m) is not a finite number -- NaN, ±Infinity, null, a string, missing -- is dropped
and counted (reply field ``dropped``, metric ``humantrack_samples_dropped_total``); the rest of the
message is stored. Structure errors (missing or mistyped envelope fields, a reading without a
``name`` or integer ``time``) are 422 naming the field, and nothing is stored. Timestamps further
than ``max_clock_skew_s`` from the server clock, or going backwards inside one sensor's (one tag's)
stream within a message, are 422 too.

Sensor Logger's body is parsed by :mod:`tracker.formats.sensorlogger_push` (msgspec straight into
numpy columns, checked with numpy; no model object per reading). Its units and frames (iOS
without "Standardise Units & Frames": every acceleration negated, the uncalibrated accelerometer in
g) are converted there to Android's convention before storing; the frame is remembered per
session for messages that carry no evidence. The pydantic models below still describe that body
in the OpenAPI schema; they are not used to parse it.

Logger gaps: a reading named ``gap`` (:data:`GAP_READING`, sent by the browser page at /phone
when it was hidden) ``{"name": "gap", "time": START_NS, "values": {"seconds": S, "reason": TEXT}}``
says the logger had no data for S seconds from START_NS. It is kept with the batch
(``PhoneBatch.gaps``) and recorded as a ``logger_gap`` event of the session.
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Annotated, Any

import msgspec
import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, StrictFloat, ValidationError

from server.batches import PhoneBatch, UwbBatch
from server.errors import BadInput, HumantrackError
from tracker.formats.sensorlogger_push import (
    FRAME_ANDROID,
    FRAME_IOS_SIGN,
    FRAME_IOS_UNITS,
    ID_MAX_CHARS,
    READING_NAMES,
    PushError,
    detect_frame,
    is_test_push,
    parse_push,
    to_android,
)
from tracker.types import SENSORS, Site, UwbFixes, UwbRanges

__all__ = ["FRAME_ANDROID", "FRAME_IOS_SIGN", "FRAME_IOS_UNITS", "is_test_push"]


class MalformedJson(HumantrackError):
    """The body is not JSON."""

    status = 400


#: The reading a logger sends for a time it had no data (see the module docstring).
GAP_READING = "gap"
#: Longest gap a logger may report (s): a day, the clock-skew limit's order.
GAP_MAX_S = 86400.0
#: Longest gap reason kept (characters).
GAP_REASON_MAX = 100


# ----------------------------------------------------------------------------- models


def _not_bool(v: Any) -> Any:
    """JSON ``true``/``false`` are not numbers here (pydantic would take them for 1 and 0)."""
    if isinstance(v, bool):
        raise ValueError("must be an integer, not a boolean")
    return v


#: A tag or anchor id: a string or an integer (not a boolean).
Id = Annotated[str | int, BeforeValidator(_not_bool)]
#: A number: an integer or a float, not a boolean or a string.
Number = StrictFloat
#: A message counter: fits SQLite's and numpy's int64.
Int64 = Annotated[int, Field(ge=0, lt=2**63), BeforeValidator(_not_bool)]
#: Marks a time checked against the server clock: :func:`clock_window_schema` writes the window the
#: server accepts right now (:func:`clock_window`) into the served schema.
CLOCK_WINDOW = "x-humantrack-clock-window"
#: The accepted time window moves in steps of this (s), not with every tick of the clock: so the
#: window the OpenAPI schema states is exactly the one enforced until the next step, and a client
#: that reads the schema gets the answer it promises. The window always holds now ± max_clock_skew_s
#: and never more than now ± (max_clock_skew_s + step); the step is at most max_clock_skew_s.
CLOCK_WINDOW_STEP_S = 3600.0


def clock_window(now_ns: int, skew_s: float) -> tuple[int, int]:
    """The epoch-ns times ``[lo, hi]`` accepted at ``now_ns``: from the start of the current
    :data:`CLOCK_WINDOW_STEP_S` step minus ``skew_s`` to its end plus ``skew_s`` (s)."""
    step = max(1, int(min(CLOCK_WINDOW_STEP_S, skew_s) * 1e9))
    base = now_ns // step * step
    skew = int(skew_s * 1e9)
    return max(0, base - skew), min(2**63 - 1, base + step + skew)


def _center_half(now_ns: int, skew_s: float) -> tuple[int, int]:
    """:func:`clock_window` as (centre, half width), ns, for ``|t - centre| <= half`` checks."""
    lo, hi = clock_window(now_ns, skew_s)
    return (lo + hi) // 2, (hi - lo) // 2


#: An epoch-nanosecond time within ``max_clock_skew_s`` of the server clock.
EpochNs = Annotated[
    int,
    Field(ge=0, le=2**63 - 1, json_schema_extra={CLOCK_WINDOW: True},
          description="epoch ns; within max_clock_skew_s (default 24 h) of the server clock"),
    BeforeValidator(_not_bool),
]  # fmt: skip


def clock_window_schema(schema: dict[str, Any], now_ns: int, skew_s: float) -> dict[str, Any]:
    """A copy of the OpenAPI ``schema`` whose clock-checked times (:data:`CLOCK_WINDOW`) carry the
    window the server accepts at ``now_ns`` (epoch ns, :func:`clock_window`) as ``minimum``/``maximum``."""
    out = copy.deepcopy(schema)
    lo, hi = clock_window(now_ns, skew_s)

    def walk(node: Any) -> None:
        if isinstance(node, dict):
            if node.get(CLOCK_WINDOW) is True:
                node["minimum"], node["maximum"] = lo, hi
            for v in node.values():
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)

    walk(out)
    return out


#: Reading names Sensor Logger's motion sensors use (matched without case); others are ignored.
MOTION_READINGS = tuple(READING_NAMES)


class SensorLoggerReading(BaseModel):
    """One reading of a Sensor Logger HTTP Push message (the structure every reading must have)."""

    model_config = ConfigDict(extra="allow")
    name: str = Field(description="sensor name, e.g. accelerometer, gyroscope, location")
    time: Int64 = Field(description="epoch ns, phone clock")
    values: dict[str, Any] = Field(default_factory=dict, description="x, y, z for the motion sensors")


def _reading_schemas() -> list[dict[str, Any]]:
    """A reading's schema three times: a motion sensor's (time in the clock window; a reading whose
    x, y or z is not a finite number is dropped), a gap marker's, and any other sensor's (ignored
    and counted)."""
    motion, gap, other = (inline_schema(SensorLoggerReading) for _ in range(3))
    window = {
        CLOCK_WINDOW: True,
        "description": "epoch ns; within max_clock_skew_s (default 24 h) of the server clock",
    }
    motion["properties"]["name"].update(enum=list(MOTION_READINGS), description="motion sensor (any case)")
    motion["properties"]["time"].update(window)
    gap["properties"]["name"].update(const=GAP_READING, description="a time the logger had no data")
    gap["properties"]["time"].update(window)
    gap["properties"]["values"] = {
        "type": "object",
        "required": ["seconds"],
        "properties": {"seconds": {"type": "number", "minimum": 0, "maximum": GAP_MAX_S}, "reason": {}},
    }
    gap["required"] = ["name", "time", "values"]
    other["properties"]["name"].update({"not": {"enum": [*MOTION_READINGS, GAP_READING]}})
    other["description"] = "a reading of another sensor (location, battery, ...): ignored and counted"
    return [motion, gap, other]


class SensorLoggerMessage(BaseModel):
    """Sensor Logger's HTTP Push body, unchanged (the schema only: parsed by sensorlogger_push)."""

    model_config = ConfigDict(extra="allow")
    messageId: Int64
    sessionId: str = Field(min_length=1, max_length=ID_MAX_CHARS)
    deviceId: str = Field(min_length=1, max_length=ID_MAX_CHARS)
    payload: list[SensorLoggerReading]


class ImuColumns(BaseModel):
    """One sensor's samples as columns of equal length, ``t_ns`` not decreasing."""

    t_ns: list[EpochNs]
    x: list[Any]
    y: list[Any]
    z: list[Any]


class ImuMessage(BaseModel):
    """Our loggers' compact columnar batch; sensors other than :data:`SENSORS` are ignored."""

    deviceId: str = Field(min_length=1, max_length=200)
    sessionId: str = Field(min_length=1, max_length=200)
    messageId: Int64
    sensors: dict[str, Any] = Field(
        description=f"columns by sensor ({', '.join(SENSORS)}); other names are ignored"
    )

    def known_sensors(self) -> dict[str, ImuColumns]:
        """The columns of the sensors in :data:`SENSORS` (validated; :class:`BadInput` naming the field)."""
        out: dict[str, ImuColumns] = {}
        for name, cols in self.sensors.items():
            if name in SENSORS:
                try:
                    out[name] = ImuColumns.model_validate(cols)
                except ValidationError as e:
                    raise _bad_input(e, f"sensors.{name}") from e
        return out


class UwbFixIn(BaseModel):
    tag: Id
    time_ns: EpochNs
    x: Any = None
    y: Any = None
    z: Any = None
    quality: Any = None


class UwbRangeIn(BaseModel):
    tag: Id
    time_ns: EpochNs
    anchor: Id
    range_m: Any = None


class UwbMessage(BaseModel):
    """UWB master data: fixes and/or ranges of any number of tags (at least one of either)."""

    model_config = ConfigDict(
        json_schema_extra={"anyOf": [{"required": ["fixes"], "properties": {"fixes": {"minItems": 1}}},
                                     {"required": ["ranges"], "properties": {"ranges": {"minItems": 1}}}]}
    )  # fmt: skip
    messageId: Annotated[int | str | None, BeforeValidator(_not_bool)] = None
    source: str = Field("master", min_length=1, max_length=200, description="which master (dedup scope)")
    fixes: list[UwbFixIn] = Field(default_factory=list)
    ranges: list[UwbRangeIn] = Field(default_factory=list)


def validate(model: type[BaseModel], obj: Any) -> Any:
    """``model.model_validate(obj)`` with errors turned into :class:`BadInput` naming the field."""
    try:
        return model.model_validate(obj)
    except ValidationError as e:
        raise _bad_input(e) from e


def _bad_input(e: ValidationError, prefix: str = "") -> BadInput:
    err = e.errors()[0]
    fname = prefix
    for part in err.get("loc", ()):
        fname += f"[{part}]" if isinstance(part, int) else (f".{part}" if fname else str(part))
    return BadInput(f"{fname or 'body'}: {err.get('msg', 'invalid')}", field=fname or "body")


def _exact_schema(model: type[BaseModel], schema: dict[str, Any]) -> dict[str, Any]:
    """What pydantic cannot say about the bodies read by hand: which readings and sensors are checked
    (the motion sensors) and which are ignored whatever they hold (the others)."""
    if model is SensorLoggerMessage:
        schema["properties"]["payload"]["items"] = {"anyOf": _reading_schemas()}
    elif model is ImuMessage:
        schema["properties"]["sensors"].update(
            properties={s: inline_schema(ImuColumns) for s in SENSORS}, additionalProperties=True
        )
    return schema


def inline_schema(model: type[BaseModel]) -> dict[str, Any]:
    """The model's JSON schema with ``$defs`` inlined (for ``openapi_extra`` request bodies)."""
    schema = model.model_json_schema()
    defs = schema.pop("$defs", {})

    def resolve(node: Any) -> Any:
        if isinstance(node, dict):
            if "$ref" in node:
                return resolve(defs[node["$ref"].rsplit("/", 1)[1]])
            return {k: resolve(v) for k, v in node.items()}
        if isinstance(node, list):
            return [resolve(v) for v in node]
        return node

    return _exact_schema(model, resolve(schema))


def body_schema(model: type[BaseModel]) -> dict[str, Any]:
    """``openapi_extra`` documenting a JSON body read by hand from the request."""
    return {
        "requestBody": {"required": True, "content": {"application/json": {"schema": inline_schema(model)}}}
    }


# ----------------------------------------------------------------------------- conversion


@dataclass
class ParseStats:
    """What was dropped or ignored while converting a message."""

    dropped: dict[str, int] = field(default_factory=dict)
    ignored_readings: int = 0

    def drop(self, reason: str, n: int = 1) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + n

    @property
    def n_dropped(self) -> int:
        return sum(self.dropped.values())


def finite(v: Any) -> float | None:
    """v as a float if it is a finite JSON number (not bool, not a string), else None."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    f = float(v)
    return f if math.isfinite(f) else None


def _check_time(t: int, center_ns: int, half_ns: int, where: str) -> None:
    """``t`` (epoch ns) in the accepted window (:func:`_center_half`), or BadInput naming ``where``."""
    if abs(t - center_ns) > half_ns:
        raise BadInput(
            f"{where}: timestamp {t} ns is more than {half_ns / 3.6e12:.0f} h from the server clock; "
            "check the clock of the device (times are epoch nanoseconds). An older recording can be "
            "sent with its times shifted to now (`humantrack replay FILE --time now`) or stored with "
            "its own times (`humantrack import FILE --db PATH`)",
            field=where,
            for_phone=True,
        )


def sensorlogger_batch(
    body: bytes, received_ns: int, skew_s: float, frame_of: Callable[[str], str | None]
) -> tuple[PhoneBatch, ParseStats] | None:
    """Parse and convert one Sensor Logger HTTP Push body; None for the app's test push.

    body: the raw request body. received_ns: the server clock (epoch ns). skew_s: the largest
    allowed distance of a reading's time from it (s). frame_of: session id -> the frame remembered
    for it (used when this message carries no gravity evidence). The batch's ``frame`` is the one
    applied (None: unknown, stored as received). Raises :class:`MalformedJson` or
    :class:`BadInput` naming the field (``for_phone`` for time errors)."""
    try:
        msg = parse_push(body, *_center_half(received_ns, skew_s))
    except PushError as e:
        if e.kind == "json":
            raise MalformedJson(str(e)) from None
        raise BadInput(str(e), field=e.field, for_phone=e.kind == "time") from None
    if msg.test:
        return None
    frame = detect_frame(msg.sensors) or frame_of(msg.session_id)
    stats = ParseStats(ignored_readings=msg.n_ignored)
    if msg.dropped:
        stats.drop("nonfinite", msg.dropped)
    gaps = _gaps(body, *_center_half(received_ns, skew_s)) if msg.ignored.get(GAP_READING) else []
    if gaps:  # the gap readings are not sensor readings: not "ignored"
        stats.ignored_readings -= len(gaps)
    batch = PhoneBatch(
        device_id=msg.device_id,
        session_id=msg.session_id,
        message_id=msg.message_id,
        received_ns=received_ns,
        sensors=to_android(msg.sensors, frame),
        frame=frame,
        dropped=msg.dropped,
        gaps=gaps,
    )
    return batch, stats


def _gaps(body: bytes, center_ns: int, half_ns: int) -> list[tuple[int, float, str]]:
    """(start ns, seconds, reason) of each ``gap`` reading of a body that has some (rare: the columnar
    parser counts them as ignored readings); 422 naming the value when one is not usable."""
    out: list[tuple[int, float, str]] = []
    for i, r in enumerate(json.loads(body)["payload"]):
        if not isinstance(r, dict) or str(r.get("name", "")).lower() != GAP_READING:
            continue
        where = f"payload[{i}]"
        _check_time(int(r["time"]), center_ns, half_ns, f"{where}.time")
        values = r.get("values") if isinstance(r.get("values"), dict) else {}
        seconds = finite(values.get("seconds"))
        if seconds is None or not 0.0 <= seconds <= GAP_MAX_S:
            raise BadInput(
                f"{where}.values.seconds: a gap needs its length in seconds (0 to {GAP_MAX_S:.0f})",
                field=f"{where}.values.seconds",
            )
        reason = values.get("reason", "")
        out.append((int(r["time"]), seconds, reason[:GAP_REASON_MAX] if isinstance(reason, str) else ""))
    return out


def _column(values: list[Any], where: str) -> np.ndarray:
    return np.array([np.nan if (f := finite(v)) is None else f for v in values], dtype=np.float64)


def imu_batch(msg: ImuMessage, received_ns: int, skew_s: float) -> tuple[PhoneBatch, ParseStats]:
    """Convert our columnar batch; unknown sensor names are ignored (counted)."""
    stats = ParseStats()
    center_ns, skew_ns = _center_half(received_ns, skew_s)
    sensors: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    stats.ignored_readings += sum(1 for name in msg.sensors if name not in SENSORS)
    for name, cols in msg.known_sensors().items():
        where = f"sensors.{name}"
        n = len(cols.t_ns)
        for c in ("x", "y", "z"):
            if len(getattr(cols, c)) != n:
                raise BadInput(
                    f"{where}.{c}: has {len(getattr(cols, c))} values, t_ns has {n}", field=f"{where}.{c}"
                )
        t = np.array(cols.t_ns, dtype=np.int64)
        if n:
            if np.any(np.diff(t) < 0):
                raise BadInput(f"{where}.t_ns: time goes backwards within the message", field=f"{where}.t_ns")
            for k in (0, n - 1):
                _check_time(int(t[k]), center_ns, skew_ns, f"{where}.t_ns[{k}]")
        xyz = np.stack([_column(getattr(cols, c), f"{where}.{c}") for c in ("x", "y", "z")], axis=1)
        ok = np.isfinite(xyz).all(axis=1)
        if not ok.all():
            stats.drop("nonfinite", int((~ok).sum()))
        sensors[name] = (t[ok], np.ascontiguousarray(xyz[ok]))
    batch = PhoneBatch(
        msg.deviceId, msg.sessionId, msg.messageId, received_ns, sensors, FRAME_ANDROID, stats.n_dropped
    )
    return batch, stats


def uwb_batches(
    msg: UwbMessage, received_ns: int, skew_s: float, site: Site | None, margin_m: float, max_range_m: float
) -> tuple[list[UwbBatch], ParseStats]:
    """Split a UWB message per tag; drop (and count) non-finite or far-outside-the-site fixes."""
    stats = ParseStats()
    center_ns, skew_ns = _center_half(received_ns, skew_s)
    bounds = site.bounds(margin_m) if site is not None else None
    anchors = {a.id for a in site.anchors} if site is not None else None
    fixes: dict[str, list[tuple[int, float, float, float, float]]] = {}
    ranges: dict[str, list[tuple[int, str, float]]] = {}
    for i, f in enumerate(msg.fixes):
        _check_time(f.time_ns, center_ns, skew_ns, f"fixes[{i}].time_ns")
        x, y = finite(f.x), finite(f.y)
        if x is None or y is None:
            stats.drop("nonfinite")
            continue
        if bounds is not None and not (bounds[0] <= x <= bounds[2] and bounds[1] <= y <= bounds[3]):
            stats.drop("outside_site")
            continue
        z, q = finite(f.z), finite(f.quality)
        lst = fixes.setdefault(str(f.tag), [])
        if lst and f.time_ns < lst[-1][0]:
            raise BadInput(
                f"fixes[{i}].time_ns: tag {f.tag} time goes backwards", field=f"fixes[{i}].time_ns"
            )
        lst.append((f.time_ns, x, y, math.nan if z is None else z, math.nan if q is None else q))
    for i, r in enumerate(msg.ranges):
        _check_time(r.time_ns, center_ns, skew_ns, f"ranges[{i}].time_ns")
        d = finite(r.range_m)
        if d is None:
            stats.drop("nonfinite")
            continue
        if not 0.0 <= d <= max_range_m:
            stats.drop("bad_range")
            continue
        if anchors is not None and str(r.anchor) not in anchors:
            stats.drop("unknown_anchor")
            continue
        lst2 = ranges.setdefault(str(r.tag), [])
        if lst2 and r.time_ns < lst2[-1][0]:
            raise BadInput(
                f"ranges[{i}].time_ns: tag {r.tag} time goes backwards", field=f"ranges[{i}].time_ns"
            )
        lst2.append((r.time_ns, str(r.anchor), d))
    out: list[UwbBatch] = []
    mid = None if msg.messageId is None else str(msg.messageId)
    for tag in sorted(set(fixes) | set(ranges)):
        fx = fixes.get(tag)
        rg = ranges.get(tag)
        uf = None
        if fx:
            a = np.array(fx, dtype=np.float64)
            uf = UwbFixes(np.array([r[0] for r in fx], dtype=np.int64), a[:, 1], a[:, 2], a[:, 3], a[:, 4])
        ur = None
        if rg:
            ur = UwbRanges(
                np.array([r[0] for r in rg], dtype=np.int64),
                tuple(r[1] for r in rg),
                np.array([r[2] for r in rg], dtype=np.float64),
            )
        out.append(
            UwbBatch(
                tag_id=tag, received_ns=received_ns, source=msg.source, message_id=mid, fixes=uf, ranges=ur
            )
        )
    return out, stats


# ---------------------------------------------------------------------------------------------
# UWB master messages, columnar (issue 10): the common case without a Python object per fix
# ---------------------------------------------------------------------------------------------


class _FastFix(msgspec.Struct):
    tag: str | int
    time_ns: int
    x: float
    y: float
    z: float | None = None
    quality: float | None = None


class _FastRange(msgspec.Struct):
    tag: str | int
    time_ns: int
    anchor: str | int
    range_m: float


class _FastUwb(msgspec.Struct):
    messageId: int | str | None = None
    source: str = "master"
    fixes: list[_FastFix] = msgspec.field(default_factory=list)
    ranges: list[_FastRange] = msgspec.field(default_factory=list)


_FAST_UWB = msgspec.json.Decoder(_FastUwb)
_INT64_MAX = 2**63 - 1


def _fast_ids(values: list[str | int]) -> list[str] | None:
    """Ids as :class:`UwbMessage` stores them (``str`` of a string or an integer); None when one
    is outside 1..200 characters (the slow path words the error)."""
    out = [v if isinstance(v, str) else str(v) for v in values]
    return out if all(0 < len(v) <= 200 for v in out) else None


def _fast_times(values: list[int], center_ns: int, half_ns: int) -> NDArray[np.int64] | None:
    """Epoch-ns times as int64, or None when one is outside [0, 2⁶³) or the clock window."""
    if any(v < 0 or v > _INT64_MAX for v in values):
        return None
    t = np.array(values, dtype=np.int64)
    if len(t) and (int(t.min()) < center_ns - half_ns or int(t.max()) > center_ns + half_ns):
        return None
    return t


def _groups(tags: list[str]) -> dict[str, list[int] | NDArray[np.intp]]:
    """Indices of each tag's entries, in message order (a list for a tag's single entry, the
    common case, else an array)."""
    out: dict[str, list[int]] = {}
    for i, tag in enumerate(tags):
        out.setdefault(tag, []).append(i)
    return {tag: ix if len(ix) == 1 else np.array(ix, dtype=np.intp) for tag, ix in out.items()}


def uwb_batches_fast(
    raw: bytes,
    received_ns: int,
    skew_s: float,
    site: Site | None,
    margin_m: float,
    max_range_m: float,
) -> tuple[list[UwbBatch], ParseStats] | None:
    """:func:`uwb_batches` of a raw UWB body in one typed decode (msgspec) and numpy checks, with
    no Python object per fix beyond the decoded struct.

    Takes only the common, well-formed case: numbers where numbers belong, every time in the
    accepted window, each tag's times in order, ids of 1..200 characters. Anything else (NaN
    literals, ``null`` or strings for x/y, a bad time, not JSON at all) returns None, and the
    caller uses the validating path, which drops, counts and words the errors as before; both
    paths give the same batches (``tests/test_parse_uwb.py`` runs both on the same bodies)."""
    try:
        msg = _FAST_UWB.decode(raw)
    except (msgspec.DecodeError, msgspec.ValidationError):
        return None
    if (not msg.fixes and not msg.ranges) or not 0 < len(msg.source) <= 200:
        return None
    if isinstance(msg.messageId, int) and not 0 <= msg.messageId <= _INT64_MAX:
        return None
    center_ns, half_ns = _center_half(received_ns, skew_s)
    stats = ParseStats()
    fixes: dict[str, UwbFixes] = {}
    ranges: dict[str, UwbRanges] = {}
    if msg.fixes:
        f = msg.fixes
        tags = _fast_ids([r.tag for r in f])
        t = _fast_times([r.time_ns for r in f], center_ns, half_ns)
        if tags is None or t is None:
            return None
        nan = math.nan
        xyzq = np.array(
            [(r.x, r.y, nan if r.z is None else r.z, nan if r.quality is None else r.quality) for r in f],
            dtype=np.float64,
        )
        groups = _groups(tags)
        if any(len(ix) > 1 and bool(np.any(np.diff(t[ix]) < 0)) for ix in groups.values()):
            return None  # the slow path names the fix going backwards
        keep = np.isfinite(xyzq[:, 0]) & np.isfinite(xyzq[:, 1])
        if not keep.all():
            stats.drop("nonfinite", int((~keep).sum()))
        if site is not None:
            x0, y0, x1, y1 = site.bounds(margin_m)
            inside = (xyzq[:, 0] >= x0) & (xyzq[:, 0] <= x1) & (xyzq[:, 1] >= y0) & (xyzq[:, 1] <= y1)
            outside = keep & ~inside
            if outside.any():
                stats.drop("outside_site", int(outside.sum()))
            keep &= inside
        xyzq[:, 2:][~np.isfinite(xyzq[:, 2:])] = nan  # as the slow path's finite(): ±inf is no value
        cols = [np.ascontiguousarray(xyzq[:, c]) for c in range(4)]
        for tag, ix in groups.items():
            if len(ix) == 1:  # the common case, a fix per tag: views, no copies
                i = int(ix[0])
                if keep[i]:
                    sl = slice(i, i + 1)
                    fixes[tag] = UwbFixes.trusted(t[sl], *(c[sl] for c in cols))
                continue
            ix = ix[keep[ix]]
            if len(ix):
                fixes[tag] = UwbFixes.trusted(t[ix], *(c[ix] for c in cols))
    if msg.ranges:
        g = msg.ranges
        tags = _fast_ids([r.tag for r in g])
        anchors = _fast_ids([r.anchor for r in g])
        t = _fast_times([r.time_ns for r in g], center_ns, half_ns)
        if tags is None or anchors is None or t is None:
            return None
        d = np.array([r.range_m for r in g], dtype=np.float64)
        groups = _groups(tags)
        if any(len(ix) > 1 and bool(np.any(np.diff(t[ix]) < 0)) for ix in groups.values()):
            return None
        fin = np.isfinite(d)
        keep = fin.copy()
        if not fin.all():
            stats.drop("nonfinite", int((~fin).sum()))
        ok = (d >= 0.0) & (d <= max_range_m)
        if (keep & ~ok).any():
            stats.drop("bad_range", int((keep & ~ok).sum()))
        keep &= ok
        if site is not None:
            known = {a.id for a in site.anchors}
            on_site = np.array([a in known for a in anchors], dtype=bool)
            if (keep & ~on_site).any():
                stats.drop("unknown_anchor", int((keep & ~on_site).sum()))
            keep &= on_site
        for tag, ix in groups.items():
            ix = np.asarray(ix, dtype=np.intp)
            ix = ix[keep[ix]]
            if len(ix):
                ranges[tag] = UwbRanges(t[ix], tuple(anchors[i] for i in ix), d[ix])
    mid = None if msg.messageId is None else str(msg.messageId)
    out = [
        UwbBatch(
            tag_id=tag,
            received_ns=received_ns,
            source=msg.source,
            message_id=mid,
            fixes=fixes.get(tag),
            ranges=ranges.get(tag),
        )
        for tag in sorted(set(fixes) | set(ranges))
    ]
    return out, stats


def json_body(raw: bytes) -> Any:
    """A request body as JSON (NaN literals read, as Python writes them), or :class:`MalformedJson`."""
    try:
        return json.loads(raw)
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as e:
        raise MalformedJson(f"malformed JSON body: {e}") from e


def parse_uwb(
    raw: bytes, received_ns: int, site: Site | None, settings: Any
) -> tuple[list[UwbBatch], ParseStats]:
    """A UWB body's per-tag batches (``settings``: :class:`server.config.Settings`): the columnar path (:func:`server.parse.uwb_batches_fast`) for
    well-formed bodies, else the validating one, which drops, counts and words errors (4xx)."""
    args = (received_ns, settings.max_clock_skew_s, site, settings.uwb_site_margin_m, settings.max_range_m)
    fast = uwb_batches_fast(raw, *args)
    if fast is not None:
        return fast
    msg: UwbMessage = validate(UwbMessage, json_body(raw))
    if not msg.fixes and not msg.ranges:
        raise BadInput("fixes, ranges: a UWB message needs at least one fix or range", field="fixes")
    return uwb_batches(msg, *args)
