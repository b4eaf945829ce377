"""Ingest bodies: pydantic models at the HTTP boundary and their conversion into store records.

One rule for bad numbers, everywhere: a reading (or columnar sample, or UWB fix/range) whose
x, y or z (range_m) is not a finite number -- NaN, ±Infinity, null, a string, missing -- is dropped
and counted (reply field ``dropped``, metric ``humantrack_samples_dropped_total``); the rest of the
message is stored. Structure errors (missing or mistyped envelope fields, a reading without a
``name`` or integer ``time``) are 422 naming the field, and nothing is stored. Timestamps further
than ``max_clock_skew_s`` from the server clock, or going backwards inside one sensor's (one tag's)
stream within a message, are 422 too.

Logger gaps: a reading named ``gap`` (:data:`GAP_READING`, sent by the browser page at /phone
when it was hidden) ``{"name": "gap", "time": START_NS, "values": {"seconds": S, "reason": TEXT}}``
says the logger had no data for S seconds from START_NS. It is kept with the batch
(``PhoneBatch.gaps``) and recorded as a ``logger_gap`` event of the session.

iOS without "Standardise Units & Frames": Sensor Logger then sends CoreMotion's acceleration in g
with the opposite sign convention. Detected per message from the gravity reading (magnitude near
1 instead of 9.81, or pointing against ``totalacceleration``), remembered per session, and
converted to Android's convention (m/s², gravity pointing up) before storing. (loggers/formats.py
did not exist when this was written; if it grows the same function, one of the two should go.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Annotated, Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from server.errors import BadInput
from server.store import PhoneBatch, UwbBatch
from tracker.types import SENSORS, Site, UwbFixes, UwbRanges

#: Standard gravity (m/s²): iOS unstandardised acceleration is in units of g.
G = 9.80665
#: |gravity| below this (in the sensor's unit) means the reading is in g, not m/s².
G_UNIT_THRESHOLD = 3.0
#: Acceleration-type sensors (converted together for iOS).
ACC_SENSORS = ("accelerometer", "gravity", "totalacceleration")
#: Sensor Logger names we use -> (our sensor, is the uncalibrated form).
READING_NAMES: dict[str, tuple[str, bool]] = {s: (s, False) for s in SENSORS} | {
    s + "uncalibrated": (s, True) for s in SENSORS
}
#: The reading a logger sends for a time it had no data (see the module docstring).
GAP_READING = "gap"
#: Longest gap a logger may report (s): a day, the clock-skew limit's order.
GAP_MAX_S = 86400.0
#: Longest gap reason kept (characters).
GAP_REASON_MAX = 100
#: Frame labels stored with a session.
FRAME_ANDROID, FRAME_IOS_UNITS, FRAME_IOS_SIGN = "android", "ios_unstandardised", "ios_gravity_flipped"


# ----------------------------------------------------------------------------- models

#: An epoch-nanosecond time or a message counter: fits SQLite's and numpy's int64.
Int64 = Annotated[int, Field(ge=0, lt=2**63)]


class SensorLoggerReading(BaseModel):
    """One reading of a Sensor Logger HTTP Push message."""

    model_config = ConfigDict(extra="allow")
    name: str = Field(description="sensor name, e.g. accelerometer, gyroscope, location")
    time: Int64 = Field(description="epoch ns, phone clock")
    values: dict[str, Any] = Field(default_factory=dict, description="x, y, z for the motion sensors")


class SensorLoggerMessage(BaseModel):
    """Sensor Logger's HTTP Push body, unchanged."""

    model_config = ConfigDict(extra="allow")
    messageId: Int64
    sessionId: str = Field(min_length=1, max_length=200)
    deviceId: str = Field(min_length=1, max_length=200)
    payload: list[SensorLoggerReading]


class ImuColumns(BaseModel):
    """One sensor's samples as columns of equal length."""

    t_ns: list[Int64]
    x: list[Any]
    y: list[Any]
    z: list[Any]


class ImuMessage(BaseModel):
    """Our loggers' compact columnar batch."""

    deviceId: str = Field(min_length=1, max_length=200)
    sessionId: str = Field(min_length=1, max_length=200)
    messageId: Int64
    sensors: dict[str, ImuColumns]


class UwbFixIn(BaseModel):
    tag: str | int
    time_ns: Int64
    x: Any = None
    y: Any = None
    z: Any = None
    quality: Any = None


class UwbRangeIn(BaseModel):
    tag: str | int
    time_ns: Int64
    anchor: str | int
    range_m: Any = None


class UwbMessage(BaseModel):
    """UWB master data: fixes and/or ranges of any number of tags."""

    messageId: int | str | None = None
    source: str = Field("master", min_length=1, max_length=200, description="which master (dedup scope)")
    fixes: list[UwbFixIn] = Field(default_factory=list)
    ranges: list[UwbRangeIn] = Field(default_factory=list)


def validate(model: type[BaseModel], obj: Any) -> Any:
    """``model.model_validate(obj)`` with errors turned into :class:`BadInput` naming the field."""
    try:
        return model.model_validate(obj)
    except ValidationError as e:
        err = e.errors()[0]
        loc = err.get("loc", ())
        fname = ""
        for part in loc:
            fname += f"[{part}]" if isinstance(part, int) else (f".{part}" if fname else str(part))
        raise BadInput(f"{fname or 'body'}: {err.get('msg', 'invalid')}", field=fname or "body") from e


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

    return resolve(schema)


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


def _check_time(t: int, now_ns: int, skew_ns: int, where: str) -> None:
    if abs(t - now_ns) > skew_ns:
        raise BadInput(
            f"{where}: timestamp {t} ns is more than {skew_ns / 3.6e12:.0f} h from the server clock; "
            "check the clock of the device (times are epoch nanoseconds). An older recording can be "
            "sent with its times shifted to now (`humantrack replay FILE --time now`) or stored with "
            "its own times (`humantrack import FILE --db PATH`)",
            field=where,
            for_phone=True,
        )


def is_test_push(obj: Any) -> bool:
    """Sensor Logger's "Tap to Test Pushing": the first reading is named ``test``."""
    if not isinstance(obj, dict):
        return False
    payload = obj.get("payload")
    return (
        isinstance(payload, list)
        and len(payload) > 0
        and isinstance(payload[0], dict)
        and payload[0].get("name") == "test"
    )


def detect_frame(sensors: dict[str, tuple[np.ndarray, np.ndarray]]) -> str | None:
    """Which acceleration convention a message uses (None when it carries no gravity reading)."""
    g = sensors.get("gravity")
    if g is None or not len(g[0]):
        return None
    gm = np.median(g[1], axis=0)
    if float(np.linalg.norm(gm)) < G_UNIT_THRESHOLD:
        return FRAME_IOS_UNITS
    tot = sensors.get("totalacceleration")
    if tot is not None and len(tot[0]) and float(np.dot(gm, np.median(tot[1], axis=0))) < 0:
        return FRAME_IOS_SIGN
    return FRAME_ANDROID


def standardise(sensors: dict[str, tuple[np.ndarray, np.ndarray]], frame: str | None) -> None:
    """Convert acceleration sensors in place to Android's convention (m/s², gravity pointing up)."""
    if frame == FRAME_IOS_UNITS:
        for s in ACC_SENSORS:
            if s in sensors:
                t, v = sensors[s]
                sensors[s] = (t, v * -G)
    elif frame == FRAME_IOS_SIGN:
        for s in ("accelerometer", "gravity"):
            if s in sensors:
                t, v = sensors[s]
                sensors[s] = (t, -v)


def _to_arrays(rows: list[tuple[int, float, float, float]]) -> tuple[np.ndarray, np.ndarray]:
    a = np.array(rows, dtype=np.float64).reshape(-1, 4) if rows else np.zeros((0, 4))
    t = np.array([r[0] for r in rows], dtype=np.int64)
    return t, np.ascontiguousarray(a[:, 1:])


def sensorlogger_batch(
    msg: SensorLoggerMessage, received_ns: int, skew_s: float, frame_hint: str | None
) -> tuple[PhoneBatch, ParseStats]:
    """Convert a Sensor Logger message. frame_hint: the session's frame when the message has no gravity."""
    stats = ParseStats()
    skew_ns = int(skew_s * 1e9)
    rows: dict[tuple[str, bool], list[tuple[int, float, float, float]]] = {}
    gaps: list[tuple[int, float, str]] = []
    for i, r in enumerate(msg.payload):
        if r.name.lower() == GAP_READING:
            gaps.append(_gap(r, i, received_ns, skew_ns))
            continue
        key = READING_NAMES.get(r.name.lower())
        if key is None:
            stats.ignored_readings += 1
            continue
        _check_time(r.time, received_ns, skew_ns, f"payload[{i}].time")
        xyz = [finite(r.values.get(c)) for c in ("x", "y", "z")]
        if any(v is None for v in xyz):
            stats.drop("nonfinite")
            continue
        lst = rows.setdefault(key, [])
        if lst and r.time < lst[-1][0]:
            raise BadInput(
                f"payload[{i}].time: {r.name} time goes backwards within the message",
                field=f"payload[{i}].time",
                for_phone=True,
            )
        lst.append((r.time, xyz[0], xyz[1], xyz[2]))  # type: ignore[arg-type]
    sensors: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for s in SENSORS:
        chosen = rows.get((s, False)) or rows.get((s, True))
        if chosen:
            sensors[s] = _to_arrays(chosen)
    frame = detect_frame(sensors) or frame_hint
    standardise(sensors, frame)
    batch = PhoneBatch(
        device_id=msg.deviceId,
        session_id=msg.sessionId,
        message_id=msg.messageId,
        received_ns=received_ns,
        sensors=sensors,
        frame=frame,
        dropped=stats.n_dropped,
        gaps=gaps,
    )
    return batch, stats


def _gap(r: SensorLoggerReading, i: int, received_ns: int, skew_ns: int) -> tuple[int, float, str]:
    """(start ns, seconds, reason) of a ``gap`` reading; 422 naming the value when it is not usable."""
    where = f"payload[{i}]"
    _check_time(r.time, received_ns, skew_ns, f"{where}.time")
    seconds = finite(r.values.get("seconds"))
    if seconds is None or not 0.0 <= seconds <= GAP_MAX_S:
        raise BadInput(
            f"{where}.values.seconds: a gap needs its length in seconds (0 to {GAP_MAX_S:.0f})",
            field=f"{where}.values.seconds",
        )
    reason = r.values.get("reason", "")
    return r.time, seconds, str(reason)[:GAP_REASON_MAX] if isinstance(reason, str) else ""


def _column(values: list[Any], where: str) -> np.ndarray:
    return np.array([np.nan if (f := finite(v)) is None else f for v in values], dtype=np.float64)


def imu_batch(msg: ImuMessage, received_ns: int, skew_s: float) -> tuple[PhoneBatch, ParseStats]:
    """Convert our columnar batch; unknown sensor names are ignored (counted)."""
    stats = ParseStats()
    skew_ns = int(skew_s * 1e9)
    sensors: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name, cols in msg.sensors.items():
        where = f"sensors.{name}"
        if name not in SENSORS:
            stats.ignored_readings += 1
            continue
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
                _check_time(int(t[k]), received_ns, skew_ns, f"{where}.t_ns[{k}]")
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
    skew_ns = int(skew_s * 1e9)
    bounds = site.bounds(margin_m) if site is not None else None
    anchors = {a.id for a in site.anchors} if site is not None else None
    fixes: dict[str, list[tuple[int, float, float, float, float]]] = {}
    ranges: dict[str, list[tuple[int, str, float]]] = {}
    for i, f in enumerate(msg.fixes):
        _check_time(f.time_ns, received_ns, skew_ns, f"fixes[{i}].time_ns")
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
        _check_time(r.time_ns, received_ns, skew_ns, f"ranges[{i}].time_ns")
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
