"""Sensor Logger HTTP Push: one message body -> numpy arrays per sensor. The one parser of the protocol.

The body (the app's HTTP Push and MQTT schema)::

    {"messageId": 7, "sessionId": "...", "deviceId": "...",
     "payload": [{"name": "gyroscope", "time": 1698501144401773000, "values": {"x": .., "y": .., "z": ..}}, ...]}

``time`` is epoch ns (phone clock). Readings of the motion sensors in :data:`READING_NAMES` become
``(t_ns (N,) int64, xyz (N, 3) float64)`` per sensor; every other reading (location, battery, ...) is
counted in ``ignored``. The app's "Tap to Test Pushing" message (first reading named ``test``) is
recognised (``test=True``) whatever else it holds.

How (cost: see :func:`bench`): msgspec decodes the body against a typed schema in C, one pass, no
dict per reading; the columns are then built with one list per field and checked with numpy
(finite values, time order per sensor, distance from the server clock), with no Python per reading.
Anything the typed schema refuses -- NaN/Infinity literals (Python's JSON writes them), ``null``
or strings where numbers belong, numeric strings for ``time`` -- is read again by a slow path
that follows the rules below reading by reading. Both paths give the same result (a test forces
both on the same bodies).

Rules (unchanged from the server's pydantic models, so the HTTP replies do not change):

- Structure errors raise :class:`PushError` with ``kind="structure"`` and pydantic's wording,
  ``"payload[5].time: Field required"``, checked in pydantic's order (messageId, sessionId,
  deviceId, payload; per reading name, time, values). ``messageId`` and ``time`` are integers in
  [0, 2⁶³) given as a number or a string of digits; ids are 1..200 characters.
- A reading of a known sensor whose x, y or z is not a finite number (NaN, ±Infinity, null, a
  string, missing) is dropped and counted (``dropped``); the rest of the message is kept.
- With a server clock (``now_ns``), a known reading further than ``max_skew_ns`` from it, or one
  going backwards within its sensor's stream, raises ``kind="time"`` naming ``payload[i].time``.
- Not JSON at all: ``kind="json"``, ``"malformed JSON body: ..."``.

Sensor names and frames -- resolving the two copies this module replaces (server/parse.py and
loggers/formats.py disagreed), from Sensor Logger's own documentation (github.com/tszheichoi/
awesome-sensor-logger, UNITS.md "Accelerometer" / "Accelerometer Uncalibrated" / "Gravity" and
CROSSPLATFORM.md "Coordinate Differences" / "Unit Differences"):

- ``accelerometer`` is acceleration *without* gravity and ``TotalAcceleration`` the raw reading
  *with* gravity (Android); ``accelerometeruncalibrated`` is the raw, uncalibrated accelerometer,
  gravity included, so it is a ``totalacceleration`` stream (loggers/formats.py was right;
  server/parse.py filed it under the gravity-removed ``accelerometer``). The calibrated stream of
  a sensor is used when the message has one, else the uncalibrated (``uncalibrated`` lists which).
- Units: calibrated acceleration and gravity are m/s² on both platforms ("assumes g to be
  9.80665"); only the *uncalibrated* acceleration is in g on iOS with "Standardise Units & Frames"
  off (the default). Signs: with that setting off, iOS acceleration (uncalibrated too) and
  gravity differ from Android's by a negative sign on all three axes. So the right conversion is
  loggers/formats.py's: negate every acceleration stream, and scale by g only a gravity-included
  stream whose magnitude is about 1 -- not server/parse.py's, which scaled the gravity-removed
  accelerometer by g too and took a gravity reading in m/s² for Android.
- Detection, per message (:func:`detect_frame`): a gravity-included stream (totalacceleration,
  or gravity) with median magnitude in :data:`G_UNIT_BAND` means iOS unstandardised; gravity
  pointing against the total acceleration means iOS-signed gravity and accelerometer; a total
  acceleration in m/s² agreeing with gravity means Android's convention (which is also what iOS
  sends with the setting on). A message with neither stream proves nothing (None): the caller
  keeps the session's frame. :func:`to_android` applies a frame.

Pure: time comes in as an argument; no I/O, no global state.
"""

from __future__ import annotations

import json
import math
import re
import time
import timeit
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Annotated, Any

import msgspec
import numpy as np
from numpy.typing import NDArray

from tracker.types import SENSORS

#: Standard gravity, m/s² (Sensor Logger assumes it when converting g to m/s²).
STANDARD_GRAVITY = 9.80665
#: A gravity-included stream with median magnitude inside this band (in its own unit) is in g:
#: 1 g ± what walking adds or a tilted phone loses; m/s² data sits near 9.81, far outside.
G_UNIT_BAND = (0.5, 1.5)
#: Longest sessionId / deviceId accepted, characters (keeps ids usable as keys and labels).
ID_MAX_CHARS = 200
#: messageId and time fit SQLite's and numpy's int64.
INT64_LIMIT = 2**63
#: Name of the reading that marks the app's "Tap to Test Pushing" message.
TEST_READING_NAME = "test"
#: Frame labels (stored with a session): Android's convention (also iOS with "Standardise Units &
#: Frames" on), iOS unstandardised (uncalibrated acceleration in g, every acceleration negated),
#: iOS-signed accelerometer and gravity beside an m/s² total acceleration.
FRAME_ANDROID, FRAME_IOS_UNITS, FRAME_IOS_SIGN = "android", "ios_unstandardised", "ios_gravity_flipped"
#: Acceleration streams (negated together for iOS).
ACC_SENSORS = ("totalacceleration", "accelerometer", "gravity")

#: Sensor Logger reading name (lower case) -> (our sensor, is the uncalibrated form).
#: ``gravityuncalibrated`` is not a Sensor Logger sensor; the server has always accepted it.
READING_NAMES: dict[str, tuple[str, bool]] = {
    "totalacceleration": ("totalacceleration", False),
    "accelerometer": ("accelerometer", False),
    "gravity": ("gravity", False),
    "gyroscope": ("gyroscope", False),
    "magnetometer": ("magnetometer", False),
    "accelerometeruncalibrated": ("totalacceleration", True),
    "totalaccelerationuncalibrated": ("totalacceleration", True),
    "gravityuncalibrated": ("gravity", True),
    "gyroscopeuncalibrated": ("gyroscope", True),
    "magnetometeruncalibrated": ("magnetometer", True),
}
#: Stream codes: 2k is SENSORS[k] calibrated, 2k+1 its uncalibrated form.
_CODES: dict[str, int] = {n: 2 * SENSORS.index(s) + u for n, (s, u) in READING_NAMES.items()}
_N_CODES = 2 * len(SENSORS)
_INT_STRING = re.compile(r"[+-]?\d+(?:_\d+)*(?:\.0+)?", re.ASCII)

Times = NDArray[np.int64]
Values = NDArray[np.float64]
Sensors = dict[str, tuple[Times, Values]]


class PushError(ValueError):
    """A body that is not a usable Sensor Logger message. ``str()`` is ``"FIELD: what is wrong"``.

    field: the offending field ("payload[5].time", "sessionId", "body").
    kind: "json" (not JSON), "structure" (a field missing or mistyped), "time" (a timestamp far
    from the server clock or going backwards: meant for the person holding the phone).
    """

    def __init__(self, field: str, message: str, kind: str) -> None:
        self.field = field
        self.message = message
        self.kind = kind
        super().__init__(message if kind == "json" else f"{field}: {message}")


@dataclass(eq=False, slots=True)
class PushMessage:
    """One message, columnar. sensors: our sensor name -> (t_ns (N,) int64 epoch ns phone clock,
    xyz (N, 3) float64 in the units and frame the phone sent), in message order.

    uncalibrated: sensors taken from an ``...uncalibrated`` stream. dropped: known readings with a
    non-finite x, y or z. ignored: readings of other sensors, by name. test: the app's test push
    (nothing else is filled in)."""

    message_id: int
    session_id: str
    device_id: str
    sensors: Sensors = field(default_factory=dict)
    uncalibrated: tuple[str, ...] = ()
    dropped: int = 0
    ignored: dict[str, int] = field(default_factory=dict)
    test: bool = False

    @property
    def n_samples(self) -> int:
        return sum(len(t) for t, _ in self.sensors.values())

    @property
    def n_ignored(self) -> int:
        return sum(self.ignored.values())


# ----------------------------------------------------------------------------- typed schema (fast path)

_Int64 = Annotated[int, msgspec.Meta(ge=0, le=INT64_LIMIT - 1)]
_Id = Annotated[str, msgspec.Meta(min_length=1, max_length=ID_MAX_CHARS)]


class _Xyz(msgspec.Struct, gc=False):
    x: float | None = None
    y: float | None = None
    z: float | None = None


class _Reading(msgspec.Struct, gc=False):
    name: str
    time: _Int64
    values: _Xyz = msgspec.field(default_factory=_Xyz)


class _Message(msgspec.Struct, gc=False):
    messageId: _Int64
    sessionId: _Id
    deviceId: _Id
    payload: list[_Reading]


_DECODER = msgspec.json.Decoder(_Message)


def parse_push(body: bytes | str, now_ns: int | None = None, max_skew_ns: int | None = None) -> PushMessage:
    """Parse one HTTP Push body (see the module docstring for the rules).

    body: the raw request body (UTF-8 JSON). now_ns: the server clock, epoch ns, for the skew
    check (None: no skew check, e.g. reading a file). max_skew_ns: largest |time − now_ns|, ns.
    Raises :class:`PushError` and nothing else."""
    try:
        msg = _DECODER.decode(body)
    except (msgspec.DecodeError, msgspec.ValidationError):
        return parse_push_object(_loads(body), now_ns, max_skew_ns)
    payload = msg.payload
    if payload and payload[0].name == TEST_READING_NAME:
        return PushMessage(msg.messageId, msg.sessionId, msg.deviceId, test=True)
    n = len(payload)
    names = [r.name for r in payload]
    times = [r.time for r in payload]
    t = np.fromiter(times, np.int64, n)
    xs = [r.values.x for r in payload]
    ys = [r.values.y for r in payload]
    zs = [r.values.z for r in payload]
    xyz = np.empty((n, 3))
    xyz[:, 0] = xs  # None -> NaN
    xyz[:, 1] = ys
    xyz[:, 2] = zs
    # msgspec refuses NaN and Infinity literals and numbers beyond float range, so a value can only
    # be non-finite here where it was null or missing (None -> NaN): one sum says whether any was
    # (cheaper than looking for None in the lists; a sum that overflows only sends the message
    # down the per-run check)
    some_none = not math.isfinite(float(xyz.sum()))
    fast = _columns_in_runs(msg, names, times, t, xyz, some_none, now_ns, max_skew_ns)
    if fast is not None:
        return fast
    codes_l = [_CODES.get(nm, -1) for nm in names]
    return _columns(msg.messageId, msg.sessionId, msg.deviceId, names, codes_l, t, xyz, now_ns, max_skew_ns)


def _columns_in_runs(
    msg: _Message,
    names: list[str],
    times: list[int],
    t: Times,
    xyz: Values,
    some_none: bool,
    now_ns: int | None,
    max_skew_ns: int | None,
) -> PushMessage | None:
    """The common case with list operations in C and a numpy call or two, or None when it is not
    that case.

    The common case: each reading name is one run of consecutive readings (Sensor Logger sends
    sensor after sensor), each known stream under one name, every known value finite, no time
    error. Then each stream is a slice. times: ``t`` as Python ints."""
    n = len(names)
    runs: dict[int, tuple[int, int]] = {}
    ignored: dict[str, int] = {}
    starts: list[int] = []
    a = 0
    while a < n:
        name = names[a]
        b = a + names.count(name)  # no earlier run has this name: its own check below would have failed
        if names[a:b].count(name) != b - a:
            return None  # a name in several runs (interleaved sensors)
        c = _CODES.get(name, -1)
        if c == -1:
            c = _CODES.get(name.lower(), -1)
        if c == -1:
            ignored[name] = b - a
        elif c in runs:
            return None  # one stream under two names ("Gyroscope" and "gyroscope")
        else:
            runs[c] = (a, b)
        if a:
            starts.append(a)
        a = b
    if not runs:
        return None
    if some_none and (not ignored or not all(math.isfinite(float(xyz[a:b].sum())) for a, b in runs.values())):
        return None  # readings to drop
    back = t[1:] < t[:-1]
    for a in starts:  # a time going back where a run starts is not backwards
        back[a - 1] = False
    if np.count_nonzero(back):
        return None  # backwards inside a run: the general path judges (and names it)
    if now_ns is not None and max_skew_ns is not None:  # each run in time order: its ends are its extremes
        lo, hi = now_ns - max_skew_ns, now_ns + max_skew_ns
        for a, b in runs.values():
            if times[a] < lo or times[b - 1] > hi:
                return None
    sensors: Sensors = {}
    uncal: list[str] = []
    for c in sorted(runs):  # SENSORS' order, a calibrated stream (even code) before its uncalibrated form
        s = SENSORS[c >> 1]
        if c & 1:
            if s in sensors:
                continue
            uncal.append(s)
        a, b = runs[c]
        sensors[s] = (t[a:b], xyz[a:b])
    return PushMessage(msg.messageId, msg.sessionId, msg.deviceId, sensors, tuple(uncal), 0, ignored)


def _columns(
    message_id: int,
    session_id: str,
    device_id: str,
    names: list[str],
    codes_l: list[int],
    t: Times,
    xyz: Values,
    now_ns: int | None,
    max_skew_ns: int | None,
) -> PushMessage:
    """The vectorised half shared by both paths: group readings by stream, drop non-finite ones,
    check times, pick calibrated over uncalibrated. codes_l: stream code per reading (-1 unknown)."""
    ignored: dict[str, int] = {}
    if -1 in codes_l:
        for k, c in enumerate(codes_l):
            if c == -1:
                c = codes_l[k] = _CODES.get(names[k].lower(), -1)
                if c == -1:
                    ignored[names[k]] = ignored.get(names[k], 0) + 1
    codes = np.array(codes_l, dtype=np.int8)
    known = codes >= 0
    finite = np.isfinite(xyz).all(axis=1)
    bad_first = len(names)  # payload index of the first time error
    bad_skew = False
    if now_ns is not None and max_skew_ns is not None and len(t):
        skewed = np.flatnonzero(known & (np.abs(t - now_ns) > max_skew_ns))
        if len(skewed):
            bad_first, bad_skew = int(skewed[0]), True
    keep = known & finite
    dropped = int(np.count_nonzero(known & ~finite))
    streams: dict[int, NDArray[np.intp]] = {}
    present = np.flatnonzero(np.bincount(codes[keep], minlength=_N_CODES)) if keep.any() else ()
    for c in present:
        idx = np.flatnonzero(keep & (codes == c)) if len(present) > 1 else np.flatnonzero(keep)
        back = np.flatnonzero(t[idx[1:]] < t[idx[:-1]])
        if len(back) and int(idx[back[0] + 1]) < bad_first:
            bad_first, bad_skew = int(idx[back[0] + 1]), False
        streams[int(c)] = idx
    if bad_first < len(names):
        where = f"payload[{bad_first}].time"
        if bad_skew:
            raise PushError(where, _skew_text(int(t[bad_first]), max_skew_ns or 0), "time")
        raise PushError(where, f"{names[bad_first]} time goes backwards within the message", "time")
    sensors: Sensors = {}
    uncal: list[str] = []
    for k, s in enumerate(SENSORS):
        idx = streams.get(2 * k)
        if idx is None:
            idx = streams.get(2 * k + 1)
            if idx is None:
                continue
            uncal.append(s)
        sensors[s] = (t[idx], xyz[idx])
    return PushMessage(message_id, session_id, device_id, sensors, tuple(uncal), dropped, ignored)


def _skew_text(t: int, max_skew_ns: int) -> str:
    return (
        f"timestamp {t} ns is more than {max_skew_ns / 3.6e12:.0f} h from the server clock; "
        "check the clock of the device (times are epoch nanoseconds). An older recording can be "
        "sent with its times shifted to now (`humantrack replay FILE --time now`) or stored with "
        "its own times (`humantrack import FILE --db PATH`)"
    )


# ----------------------------------------------------------------------------- slow path (any JSON)


def _loads(body: bytes | str) -> Any:
    """Python's JSON (accepts NaN / Infinity literals, as the server always has)."""
    try:
        return json.loads(body)
    except (ValueError, RecursionError) as e:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        raise PushError("body", f"malformed JSON body: {e}", "json") from None
    except TypeError as e:
        raise PushError("body", f"malformed JSON body: {e}", "json") from None


_MISSING: Any = object()


def _int64(v: Any, where: str) -> int:
    """pydantic's lax int in [0, 2⁶³): ints, integral floats, digit strings (not booleans: JSON's
    true and false are not numbers); its messages."""
    if isinstance(v, bool):
        raise PushError(where, "Value error, must be an integer, not a boolean", "structure")
    if isinstance(v, float):
        if not math.isfinite(v):
            raise PushError(where, "Input should be a finite number", "structure")
        if not -INT64_LIMIT <= v < INT64_LIMIT:
            raise PushError(
                where, "Unable to parse input string as an integer, exceeded maximum size", "structure"
            )
        if v != int(v):
            raise PushError(
                where, "Input should be a valid integer, got a number with a fractional part", "structure"
            )
        v = int(v)
    elif isinstance(v, str):
        s = v.strip()
        if not _INT_STRING.fullmatch(s):
            raise PushError(
                where, "Input should be a valid integer, unable to parse string as an integer", "structure"
            )
        v = int(s.split(".", 1)[0])
    elif not isinstance(v, int):
        raise PushError(where, "Input should be a valid integer", "structure")
    if v < 0:
        raise PushError(where, "Input should be greater than or equal to 0", "structure")
    if v >= INT64_LIMIT:
        raise PushError(where, f"Input should be less than {INT64_LIMIT}", "structure")
    return v


def _id(obj: dict[str, Any], key: str) -> str:
    v = obj.get(key, _MISSING)
    if v is _MISSING:
        raise PushError(key, "Field required", "structure")
    if not isinstance(v, str):
        raise PushError(key, "Input should be a valid string", "structure")
    if not v:
        raise PushError(key, "String should have at least 1 character", "structure")
    if len(v) > ID_MAX_CHARS:
        raise PushError(key, f"String should have at most {ID_MAX_CHARS} characters", "structure")
    return v


def _finite(v: Any) -> float:
    """v as a float if it is a finite JSON number (not bool, not a string), else NaN."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        return math.nan
    try:
        return float(v)
    except OverflowError:  # an integer beyond float range
        return math.nan


def is_test_push(obj: Any) -> bool:
    """Sensor Logger's "Tap to Test Pushing": the first reading is named ``test``."""
    if not isinstance(obj, dict):
        return False
    payload = obj.get("payload")
    return (
        isinstance(payload, list)
        and len(payload) > 0
        and isinstance(payload[0], dict)
        and payload[0].get("name") == TEST_READING_NAME
    )


def parse_push_object(obj: Any, now_ns: int | None = None, max_skew_ns: int | None = None) -> PushMessage:
    """:func:`parse_push` of an already decoded body (e.g. a JSON Lines file read with ``json``)."""
    if is_test_push(obj):
        sid, did = obj.get("sessionId"), obj.get("deviceId")
        mid = obj.get("messageId")
        return PushMessage(
            mid if isinstance(mid, int) and not isinstance(mid, bool) else 0,
            sid if isinstance(sid, str) else "",
            did if isinstance(did, str) else "",
            test=True,
        )
    if not isinstance(obj, dict):
        raise PushError(
            "body", "Input should be a valid dictionary or instance of SensorLoggerMessage", "structure"
        )
    mid = obj.get("messageId", _MISSING)
    if mid is _MISSING:
        raise PushError("messageId", "Field required", "structure")
    message_id = _int64(mid, "messageId")
    session_id = _id(obj, "sessionId")
    device_id = _id(obj, "deviceId")
    payload = obj.get("payload", _MISSING)
    if payload is _MISSING:
        raise PushError("payload", "Field required", "structure")
    if not isinstance(payload, list):
        raise PushError("payload", "Input should be a valid list", "structure")
    n = len(payload)
    names: list[str] = []
    times = np.empty(n, dtype=np.int64)
    xyz = np.empty((n, 3))
    for i, r in enumerate(payload):
        where = f"payload[{i}]"
        if not isinstance(r, dict):
            raise PushError(
                where, "Input should be a valid dictionary or instance of SensorLoggerReading", "structure"
            )
        name = r.get("name", _MISSING)
        if name is _MISSING:
            raise PushError(f"{where}.name", "Field required", "structure")
        if not isinstance(name, str):
            raise PushError(f"{where}.name", "Input should be a valid string", "structure")
        tv = r.get("time", _MISSING)
        if tv is _MISSING:
            raise PushError(f"{where}.time", "Field required", "structure")
        times[i] = _int64(tv, f"{where}.time")
        v = r.get("values", {})
        if not isinstance(v, dict):
            raise PushError(f"{where}.values", "Input should be a valid dictionary", "structure")
        names.append(name)
        xyz[i] = (_finite(v.get("x")), _finite(v.get("y")), _finite(v.get("z")))
    codes_l = [_CODES.get(nm, -1) for nm in names]
    return _columns(message_id, session_id, device_id, names, codes_l, times, xyz, now_ns, max_skew_ns)


# ----------------------------------------------------------------------------- frames


def _median_norm(v: Values) -> float:
    return float(np.median(np.linalg.norm(v, axis=1))) if len(v) else math.nan


def _in_g(v: Values) -> bool:
    return G_UNIT_BAND[0] <= _median_norm(v) <= G_UNIT_BAND[1]


def detect_frame(sensors: Sensors) -> str | None:
    """Which acceleration convention one message uses; None when it carries no evidence.

    sensors: as :attr:`PushMessage.sensors` (the phone's units). A gravity-included stream
    (totalacceleration, gravity) with magnitude about 1 -> :data:`FRAME_IOS_UNITS`; gravity
    pointing against the total acceleration -> :data:`FRAME_IOS_SIGN`; a total acceleration in
    m/s² -> :data:`FRAME_ANDROID`; gravity alone in m/s² (either platform) or neither -> None."""
    tot = sensors.get("totalacceleration")
    grav = sensors.get("gravity")
    has_tot = tot is not None and len(tot[0]) > 0
    has_grav = grav is not None and len(grav[0]) > 0
    if (has_tot and _in_g(tot[1])) or (has_grav and _in_g(grav[1])):  # type: ignore[index]
        return FRAME_IOS_UNITS
    if not has_tot:
        return None
    if has_grav and float(np.dot(np.median(grav[1], axis=0), np.median(tot[1], axis=0))) < 0:  # type: ignore[index]
        return FRAME_IOS_SIGN
    return FRAME_ANDROID


def to_android(sensors: Sensors, frame: str | None) -> Sensors:
    """The sensors in Android's convention (m/s², gravity pointing up out of a phone lying face up).

    frame: from :func:`detect_frame` (or the session's, when this message gave None).
    :data:`FRAME_IOS_UNITS`: every acceleration stream negated, and a gravity-included one
    (totalacceleration, gravity) whose magnitude is about 1 scaled by :data:`STANDARD_GRAVITY` (the
    total acceleration of iOS unstandardised data is its uncalibrated accelerometer, in g; the
    gravity-removed accelerometer is m/s² on both platforms and only negated). :data:`FRAME_IOS_SIGN`:
    accelerometer and gravity negated. Gyroscope and magnetometer are unchanged. Returns a new
    dict; untouched arrays are shared."""
    out = dict(sensors)
    if frame == FRAME_IOS_UNITS:
        for s in ACC_SENSORS:
            if s in out:
                t, v = out[s]
                in_g = s != "accelerometer" and _in_g(v)  # judged by magnitude, as the file readers do
                out[s] = (t, v * (-STANDARD_GRAVITY if in_g else -1.0))
    elif frame == FRAME_IOS_SIGN:
        for s in ("accelerometer", "gravity"):
            if s in out:
                t, v = out[s]
                out[s] = (t, -v)
    return out


# ----------------------------------------------------------------------------- bench


def example_body(n_readings: int = 60, t0_ns: int = 1_700_000_000_000_000_000, seed: int = 0) -> bytes:
    """A typical message: ``n_readings`` readings of totalacceleration, gyroscope and magnetometer
    at 80 Hz in equal parts (what one phone sends every 0.25 s), values rounded to 5 decimals."""
    rng = np.random.default_rng(seed)
    names = ("totalacceleration", "gyroscope", "magnetometer")
    per = -(-n_readings // len(names))
    payload = []
    for k, name in enumerate(names):
        v = np.round(rng.normal(0.0, 1.0, (per, 3)) + (9.81 if k == 0 else 0.0), 5).tolist()
        for j in range(min(per, n_readings - k * per)):
            x, y, z = v[j]
            payload.append({"name": name, "time": t0_ns + j * 12_500_000, "values": {"x": x, "y": y, "z": z}})
    body = {"messageId": 1, "sessionId": "bench-session", "deviceId": "bench-device", "payload": payload}
    return json.dumps(body).encode()


def bench(
    n_readings: int = 60,
    number: int = 200,
    repeat: int = 30,
    others: dict[str, Callable[[bytes], Any]] | None = None,
    emit: Callable[[str], None] = print,
) -> dict[str, float]:
    """Print and return CPU µs per message of :func:`parse_push` (and of ``others``, same body).

    Process CPU time (not wall time, which on a shared machine counts other people's work), best
    of ``repeat`` short runs of ``number`` parses each (many short runs: a neighbour's burst on a
    shared machine spoils some of them, not the best). The skew check is on, as in the server."""
    body = example_body(n_readings)
    now = 1_700_000_000_000_000_000
    funcs: dict[str, Callable[[bytes], Any]] = {
        "parse_push": lambda b: parse_push(b, now, 86_400 * 10**9),
        "parse_push (slow path)": lambda b: parse_push_object(json.loads(b), now, 86_400 * 10**9),
    }
    funcs.update(others or {})
    out: dict[str, float] = {}
    for name, f in funcs.items():
        f(body)
        runs = timeit.repeat(lambda f=f: f(body), number=number, repeat=repeat, timer=time.process_time)
        us = min(runs) / number * 1e6
        out[name] = us
        emit(f"{name:40s} {us:8.1f} µs CPU/message ({n_readings} readings, {len(body)} bytes)")
    return out


if __name__ == "__main__":
    bench()
