"""Every file format humantrack reads and writes (../shared/DESIGN.md, "File formats").

Readers return the shared value types of :mod:`tracker.types`; writers write exactly DESIGN.md's
formats, so that what one writes the other reads back unchanged (floats are written in Python's
shortest round-trip form, NaN as an empty field).

Phone recordings (:func:`read_phone` detects which):

- Sensor Logger HTTP Push as JSON Lines: each line one push message
  ``{messageId, sessionId, deviceId, payload: [{name, time, values: {x, y, z}}, ...]}``, ``time`` in
  epoch ns (a number or a string). The app's "Tap to Test Pushing" message (first reading named
  ``test``) is ignored; so are readings of other sensors (location, battery, ...).
- Sensor Logger "Zipped CSV" export, as a folder or a .zip: ``Accelerometer.csv``, ``Gravity.csv``,
  ``Gyroscope.csv``, ``Magnetometer.csv``, ``TotalAcceleration.csv`` (and the ``...Uncalibrated``
  files), columns ``time,seconds_elapsed,z,y,x`` read by header name.
- GetSensorData / IPIN competition logfile: ``;``-separated ``ACCE;AppTs;SensorTs;x;y;z;acc``,
  ``GYRO;...``, ``MAGN;...``, ``POSI;t;counter;lat;lon;floor;building`` reference points, ``%``
  comments (the header's "Date of creation" gives the epoch of AppTs = 0).
- Oxford step-counter CSV (no header): ``t_ns_since_boot,ax,ay,az,app_steps,truth_steps[,hw_steps]``.

Sensor names follow :data:`tracker.types.SENSORS`. Sensor Logger's ``accelerometeruncalibrated``
is the raw accelerometer, gravity included, so it becomes ``totalacceleration`` when no calibrated
``totalacceleration`` exists; ``gyroscopeuncalibrated`` and ``magnetometeruncalibrated`` are used
only when their calibrated forms are missing.

Errors in a user's file raise :class:`FormatError` ("PATH:LINE: what was expected, what was found").
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
import zipfile
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta, timezone
from pathlib import Path
from typing import IO, Any, overload

import numpy as np
from numpy.typing import NDArray

from tracker.types import (
    SENSORS,
    ImuChunk,
    Pose,
    Site,
    TrackerEvent,
    UwbFixes,
    UwbRanges,
)
from tracker.units import NS_PER_S

#: Seconds of data in one push message (Sensor Logger's default batch period is 0.25 s).
DEFAULT_BATCH_S = 0.25
#: Standard gravity, m/s² (Sensor Logger assumes it when converting g to m/s²).
STANDARD_GRAVITY = 9.80665
#: A median acceleration magnitude inside this band (in the file's unit) means the unit is g.
G_UNIT_BAND = (0.5, 1.5)
#: GetSensorData: if AppTs − SensorTs spreads more than this (s), SensorTs is not usable.
GSD_MAX_CLOCK_SPREAD_S = 1.0
#: Characters of an offending line quoted in an error message.
QUOTE_CHARS = 80

#: Sensor Logger reading name -> (our sensor name, uncalibrated?).
SENSOR_LOGGER_NAMES: dict[str, tuple[str, bool]] = {
    "accelerometer": ("accelerometer", False),
    "gravity": ("gravity", False),
    "totalacceleration": ("totalacceleration", False),
    "gyroscope": ("gyroscope", False),
    "magnetometer": ("magnetometer", False),
    "accelerometeruncalibrated": ("totalacceleration", True),
    "totalaccelerationuncalibrated": ("totalacceleration", True),
    "gyroscopeuncalibrated": ("gyroscope", True),
    "magnetometeruncalibrated": ("magnetometer", True),
}
#: Name of the reading that marks the app's test push.
TEST_READING_NAME = "test"
#: GetSensorData line codes -> our sensor names.
GSD_CODES: dict[str, str] = {"ACCE": "totalacceleration", "GYRO": "gyroscope", "MAGN": "magnetometer"}
#: Time-zone abbreviations a Java ``Date.toString()`` may print, hours from UTC.
TZ_ABBREVIATIONS: dict[str, float] = {
    "UTC": 0, "GMT": 0, "Z": 0, "WET": 0, "WEST": 1, "BST": 1, "IST": 1, "CET": 1, "CEST": 2,
    "MET": 1, "MEST": 2, "EET": 2, "EEST": 3, "MSK": 3, "EST": -5, "EDT": -4, "PST": -8, "PDT": -7,
    "MST": -7, "MDT": -6, "JST": 9, "KST": 9, "AEST": 10, "AEDT": 11, "HKT": 8, "SGT": 8,
}  # fmt: skip

PHONE_KINDS = ("sensorlogger-jsonl", "sensorlogger-csv", "getsensordata", "oxford")
TRACK_HEADER = ("time_ns", "x", "y", "heading_rad", "source", "activity", "step_length_m")
EVENTS_HEADER = ("time_ns", "event", "value")
FIXES_HEADER = ("time_ns", "tag", "x", "y", "z", "quality")
RANGES_HEADER = ("time_ns", "tag", "anchor", "range_m")
ANCHOR_RANGES_HEADER = ("a", "b", "range_m")


class FormatError(ValueError):
    """A user's file is not in the expected format: ``str()`` is "PATH:LINE: what was expected, found".

    line is 1-based, or None when the problem is not on one line (a missing file, a missing part).
    """

    def __init__(self, path: str | Path, line: int | None, message: str) -> None:
        self.path = str(path)
        self.line = line
        self.message = message
        super().__init__(str(self))

    def __str__(self) -> str:
        where = self.path if self.line is None else f"{self.path}:{self.line}"
        return f"{where}: {self.message}"


def _quote(text: str) -> str:
    text = text.rstrip("\r\n")
    return repr(text if len(text) <= QUOTE_CHARS else text[:QUOTE_CHARS] + "...")


# --------------------------------------------------------------------------------------------
# Values the readers return
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ReferencePoint:
    """A timed reference point (GetSensorData ``POSI`` line).

    t_ns: epoch ns, phone clock.  lat, lon: as the file gives them (degrees in IPIN files).
    floor, building: ids or None.  counter: the file's running number or None.
    """

    t_ns: int
    lat: float
    lon: float
    floor: int | None = None
    building: int | None = None
    counter: int | None = None


class PushMessages(Sequence[dict[str, Any]]):
    """The push messages of a JSON Lines recording, in file order, kept as their text lines.

    Indexing and iteration give the decoded message (a dict); :meth:`raw` gives the line unchanged,
    for a replayer that resends exactly what the app sent. Keeping text, not dicts, keeps a
    one-hour recording in tens of megabytes.
    """

    def __init__(self, lines: list[str]) -> None:
        self.lines = lines

    def __len__(self) -> int:
        return len(self.lines)

    @overload
    def __getitem__(self, i: int) -> dict[str, Any]: ...
    @overload
    def __getitem__(self, i: slice) -> list[dict[str, Any]]: ...
    def __getitem__(self, i: int | slice) -> dict[str, Any] | list[dict[str, Any]]:
        if isinstance(i, slice):
            return [json.loads(s) for s in self.lines[i]]
        return json.loads(self.lines[i])

    def __iter__(self) -> Iterator[dict[str, Any]]:
        for s in self.lines:
            yield json.loads(s)

    def raw(self, i: int) -> str:
        """The i-th message exactly as the file has it (one JSON object, no newline)."""
        return self.lines[i]


@dataclass
class PhoneRecording:
    """A phone recording as read from a file.

    chunks: sensor name (:data:`tracker.types.SENSORS`) -> all its samples, sorted by time, duplicate
    timestamps dropped.  kind: one of :data:`PHONE_KINDS`.
    reference_points: POSI points (GetSensorData).  truth_steps / app_steps: Oxford step columns
    (last minus first of the ground-truth and of the Oxford app's own count).
    messages: the raw push messages (JSON Lines only), for resending unchanged.
    duplicates: samples dropped because their sensor already had a sample at that time.
    backwards: samples whose time was before the previous sample of the same sensor in the file.
    invalid: samples dropped as impossible (Oxford's all-zero start-up samples).
    ignored: reading names (or line codes) skipped, with counts.  test_messages: test pushes skipped.
    uncalibrated: sensors that came from an ``...uncalibrated`` stream.  platform: 'android', 'ios'
    or '' when the file does not say.  notes: anything else the reader wants a person to know.
    """

    path: str
    kind: str
    chunks: dict[str, ImuChunk]
    device_id: str = ""
    session_id: str = ""
    reference_points: list[ReferencePoint] = field(default_factory=list)
    truth_steps: int | None = None
    app_steps: int | None = None
    messages: PushMessages | None = None
    duplicates: int = 0
    backwards: int = 0
    invalid: int = 0
    ignored: dict[str, int] = field(default_factory=dict)
    test_messages: int = 0
    uncalibrated: tuple[str, ...] = ()
    platform: str = ""
    notes: list[str] = field(default_factory=list)

    @property
    def n_samples(self) -> int:
        return sum(len(c) for c in self.chunks.values())

    @property
    def t_start_ns(self) -> int | None:
        starts = [int(c.t_ns[0]) for c in self.chunks.values() if len(c)]
        return min(starts) if starts else None

    @property
    def t_end_ns(self) -> int | None:
        ends = [int(c.t_ns[-1]) for c in self.chunks.values() if len(c)]
        return max(ends) if ends else None

    @property
    def duration_s(self) -> float:
        t0, t1 = self.t_start_ns, self.t_end_ns
        return 0.0 if t0 is None or t1 is None else (t1 - t0) / NS_PER_S


@dataclass
class UwbData:
    """UWB data of a CSV file, per tag: fixes (``time_ns,tag,x,y[,z][,quality]``) or ranges
    (``time_ns,tag,anchor,range_m``); kind says which the file held."""

    path: str
    kind: str
    fixes: dict[str, UwbFixes] = field(default_factory=dict)
    ranges: dict[str, UwbRanges] = field(default_factory=dict)

    @property
    def tags(self) -> list[str]:
        return sorted(set(self.fixes) | set(self.ranges))


# --------------------------------------------------------------------------------------------
# Small parsing helpers
# --------------------------------------------------------------------------------------------

Row = tuple[int, list[str]]  # (1-based line number, fields)


def _column(path: str, rows: Sequence[Row], idx: int, kind: str, what: str) -> np.ndarray:
    """Column ``idx`` of ``rows`` as an array; kind 'i' int64, 'f' float64, 'F' float64 with ''→NaN.

    Converts the whole column at once (fast path); on failure finds the first bad value and raises
    a FormatError naming its line.
    """
    strs = [f[idx].strip() if idx < len(f) else "" for _, f in rows]
    dtype = np.int64 if kind == "i" else np.float64
    if kind == "F":
        strs = [s if s else "nan" for s in strs]
    try:
        return np.array(strs, dtype=str).astype(dtype) if strs else np.zeros(0, dtype)
    except (ValueError, OverflowError):
        pass
    out = np.empty(len(strs), dtype)
    for k, s in enumerate(strs):
        try:
            if kind == "i":
                try:
                    out[k] = int(s)
                except ValueError:
                    v = float(s)
                    if not math.isfinite(v):
                        raise
                    out[k] = round(v)
            else:
                out[k] = float(s)
        except (ValueError, OverflowError):
            line, fields = rows[k]
            raise FormatError(
                path, line, f"expected {what} (column {idx + 1}) to be a number, found {s!r}"
            ) from None
    return out


def _require_fields(path: str, rows: Iterable[Row], n: int, expected: str, sep: str) -> None:
    for line, f in rows:
        if len(f) < n:
            raise FormatError(path, line, f"expected {expected}, found {_quote(sep.join(f))}")


def _sorted_chunk(sensor: str, t: np.ndarray, xyz: np.ndarray) -> tuple[ImuChunk, int, int]:
    """Sort one sensor's samples by time (stable), drop repeated timestamps.

    Returns (chunk, duplicates dropped, samples that went backwards in file order)."""
    t = np.asarray(t, np.int64)
    xyz = np.asarray(xyz, np.float64).reshape(-1, 3)
    backwards = int(np.count_nonzero(np.diff(t) < 0))
    if backwards:
        order = np.argsort(t, kind="stable")
        t, xyz = t[order], xyz[order]
    keep = np.ones(len(t), bool)
    keep[1:] = np.diff(t) != 0
    dups = int(len(t) - np.count_nonzero(keep))
    if dups:
        t, xyz = t[keep], xyz[keep]
    return ImuChunk(sensor, t, xyz), dups, backwards


def _read_text(path: Path) -> str:
    try:
        with open(path, encoding="utf-8", errors="replace", newline="") as f:
            return f.read()
    except FileNotFoundError:
        raise FormatError(path, None, "no such file") from None
    except IsADirectoryError:
        raise FormatError(path, None, "expected a file, found a folder") from None
    except OSError as e:
        raise FormatError(path, None, f"cannot read the file ({e.strerror})") from None


def _open_out(path_or_file: str | Path | IO[str]) -> tuple[IO[str], bool]:
    if hasattr(path_or_file, "write"):
        return path_or_file, False  # type: ignore[return-value]
    return open(path_or_file, "w", encoding="utf-8", newline=""), True  # type: ignore[arg-type]


def _fmt(v: float) -> str:
    """Shortest round-trip text of a float; NaN as an empty field."""
    v = float(v)
    return "" if math.isnan(v) else repr(v)


# --------------------------------------------------------------------------------------------
# Phone recordings
# --------------------------------------------------------------------------------------------

_PHONE_EXPECTED = (
    "expected a phone recording: Sensor Logger push JSON Lines, a Sensor Logger zipped-CSV "
    "export (folder or .zip), a GetSensorData/IPIN logfile or an Oxford step-counter CSV"
)


def read_phone(path: str | Path) -> PhoneRecording:
    """Read a phone recording in any supported format (detected from its content).

    Raises FormatError for a missing, unreadable or malformed file."""
    p = Path(path)
    if p.is_dir():
        return _read_sensorlogger_export(p)
    if not p.exists():
        raise FormatError(p, None, "no such file or folder")
    if zipfile.is_zipfile(p):
        return _read_sensorlogger_export(p)
    text = _read_text(p)
    first_no, first = 0, ""
    for no, line in enumerate(text.splitlines(), 1):
        if line.strip():
            first_no, first = no, line.strip()
            break
    if not first:
        raise FormatError(p, None, f"{_PHONE_EXPECTED}; found an empty file")
    if first.startswith("{"):
        return _read_sensorlogger_jsonl(p, text)
    if first.startswith("%") or re.match(r"^[A-Z0-9]{4};", first):
        return _read_getsensordata(p, text)
    fields = first.split(",")
    if len(fields) >= 6 and re.fullmatch(r"-?\d+", fields[0].strip()):
        return _read_oxford(p, text)
    if "seconds_elapsed" in first or first.lower().startswith("time,"):
        raise FormatError(
            p, first_no, "this looks like one CSV of a Sensor Logger export: pass the export's folder or .zip"
        )
    raise FormatError(p, first_no, f"{_PHONE_EXPECTED}; found {_quote(first)}")


def _collect(
    streams: dict[str, tuple[np.ndarray, np.ndarray, bool]],
) -> tuple[dict[str, ImuChunk], int, int, tuple[str, ...]]:
    """Pick calibrated over uncalibrated streams per sensor, sort, de-duplicate.

    streams: source name -> (t_ns, (N, 3) xyz, uncalibrated?) keyed by *our* sensor name plus a
    suffix for the uncalibrated form ("gyroscope" / "gyroscope~u")."""
    chunks: dict[str, ImuChunk] = {}
    dups = back = 0
    uncal: list[str] = []
    for sensor in SENSORS:
        src = streams.get(sensor)
        if src is None or len(src[0]) == 0:
            src = streams.get(sensor + "~u")
            if src is None or len(src[0]) == 0:
                continue
            uncal.append(sensor)
        t, xyz, _ = src
        chunk, d, b = _sorted_chunk(sensor, np.asarray(t, np.int64), xyz)
        chunks[sensor] = chunk
        dups += d
        back += b
    return chunks, dups, back, tuple(uncal)


_MISSING: Any = object()
_JSONL_EXPECTED = "expected a Sensor Logger push message {messageId, sessionId, deviceId, payload: [...]}"


def _read_sensorlogger_jsonl(path: Path, text: str) -> PhoneRecording:
    """Push JSON Lines: json per line, readings appended to per-sensor lists, arrays at the end.

    The per-reading loop does no checking (it is the hot path of a one-hour file); anything odd
    raises inside it, and :func:`_check_message` then names the line and what was wrong."""
    spath = str(path)
    lines: list[str] = []
    buckets: dict[str, tuple[list[Any], list[Any]] | None] = {}  # reading name -> (times, xyz) or None
    by_key: dict[str, tuple[list[Any], list[Any]]] = {}  # source key -> (times, xyz)
    ignored: dict[str, int] = {}
    device_id = session_id = ""
    n_test = 0
    loads = json.loads
    for no, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s:
            continue
        try:
            msg = loads(s)
            payload = msg["payload"]
            if not isinstance(payload, list):
                raise TypeError
        except (json.JSONDecodeError, KeyError, TypeError):
            _check_message(spath, no, s)
            raise  # pragma: no cover - _check_message always raises here
        lines.append(s)
        if payload and isinstance(payload[0], dict) and payload[0].get("name") == TEST_READING_NAME:
            n_test += 1
            continue
        if not device_id and msg.get("deviceId") is not None:
            device_id = str(msg["deviceId"])
        if not session_id and msg.get("sessionId") is not None:
            session_id = str(msg["sessionId"])
        try:
            for r in payload:
                name = r["name"]
                b = buckets.get(name, _MISSING)
                if b is _MISSING:
                    target = SENSOR_LOGGER_NAMES.get(name.lower())
                    if target is None:
                        b = None
                    else:
                        key = target[0] + ("~u" if target[1] else "")
                        b = by_key.setdefault(key, ([], []))
                    buckets[name] = b
                if b is None:
                    ignored[name] = ignored.get(name, 0) + 1
                    continue
                v = r["values"]
                b[0].append(r["time"])
                b[1].append((v["x"], v["y"], v["z"]))
        except (KeyError, TypeError, AttributeError):
            _check_message(spath, no, s)
            raise  # pragma: no cover
    if not lines:
        raise FormatError(spath, None, f"{_JSONL_EXPECTED}; found no messages")
    streams: dict[str, tuple[np.ndarray, np.ndarray, bool]] = {}
    for key, (ts, vals) in by_key.items():
        try:
            t = _json_times(ts)
            xyz = np.array(vals, dtype=np.float64).reshape(-1, 3)
        except (ValueError, TypeError, OverflowError):
            for no, line in enumerate(text.splitlines(), 1):
                if line.strip():
                    _check_message(spath, no, line.strip(), values=True)
            raise
        streams[key] = (t, xyz, key.endswith("~u"))
    chunks, dups, back, uncal = _collect(streams)
    return PhoneRecording(
        path=spath,
        kind="sensorlogger-jsonl",
        chunks=chunks,
        device_id=device_id,
        session_id=session_id,
        messages=PushMessages(lines),
        duplicates=dups,
        backwards=back,
        ignored=ignored,
        test_messages=n_test,
        uncalibrated=uncal,
    )


def _is_number(v: Any) -> bool:
    """A JSON number, or a string holding one (Sensor Logger's JSON export writes strings)."""
    if isinstance(v, str):
        try:
            float(v)
        except ValueError:
            return False
        return True
    return isinstance(v, int | float) and not isinstance(v, bool)


def _time_ok(t: Any) -> bool:
    if isinstance(t, str):
        return re.fullmatch(r"\s*-?\d+\s*", t) is not None
    return _is_number(t) and math.isfinite(t)


def _check_message(spath: str, no: int, s: str, values: bool = False) -> None:
    """Raise the FormatError that says what is wrong with the message on line ``no`` (if anything).

    values: also check that times and x, y, z are numbers (the slow path after a failed conversion)."""
    try:
        msg = json.loads(s)
    except json.JSONDecodeError as e:
        raise FormatError(
            spath,
            no,
            f"{_JSONL_EXPECTED} as one JSON object per line; found invalid JSON ({e.msg}, column {e.colno})",
        ) from None
    if not isinstance(msg, dict) or not isinstance(msg.get("payload"), list):
        raise FormatError(spath, no, f"{_JSONL_EXPECTED}; found {_quote(s)}")
    payload = msg["payload"]
    if payload and isinstance(payload[0], dict) and payload[0].get("name") == TEST_READING_NAME:
        return
    for i, r in enumerate(payload):
        name = r.get("name") if isinstance(r, dict) else None
        if not isinstance(name, str):
            raise FormatError(
                spath,
                no,
                f"expected payload[{i}] to be a reading {{name, time, values}}; found {_quote(json.dumps(r))}",
            )
        if name.lower() not in SENSOR_LOGGER_NAMES:
            continue
        v = r.get("values")
        if "time" not in r or not isinstance(v, dict) or not all(c in v for c in "xyz"):
            raise FormatError(
                spath,
                no,
                f"expected payload[{i}] ({name}) to have time (epoch ns) and values {{x, y, z}}; found {_quote(json.dumps(r))}",
            )
        if values and not _time_ok(r["time"]):
            raise FormatError(
                spath, no, f"expected payload[{i}] ({name}) time in epoch nanoseconds; found {r['time']!r}"
            )
        if values and not all(_is_number(v[c]) for c in "xyz"):
            raise FormatError(
                spath,
                no,
                f"expected numbers in payload[{i}] ({name}) values {{x, y, z}}; found {v['x']!r}, {v['y']!r}, {v['z']!r}",
            )


def _json_times(ts: list[Any]) -> np.ndarray:
    """Epoch-ns times given as ints, digit strings or floats -> int64 (ValueError if any is not)."""
    try:
        return np.array(ts, dtype=np.int64)
    except (ValueError, OverflowError, TypeError):
        pass
    out = np.empty(len(ts), np.int64)
    for k, t in enumerate(ts):
        if not _time_ok(t):
            raise ValueError(f"bad time {t!r}")
        out[k] = int(t) if isinstance(t, str | int) else round(t)
    return out


#: Sensor Logger export file stem (lower case) -> source key.
_EXPORT_FILES: dict[str, str] = {
    "accelerometer": "accelerometer",
    "gravity": "gravity",
    "gyroscope": "gyroscope",
    "magnetometer": "magnetometer",
    "totalacceleration": "totalacceleration",
    "accelerometeruncalibrated": "totalacceleration~u",
    "gyroscopeuncalibrated": "gyroscope~u",
    "magnetometeruncalibrated": "magnetometer~u",
}


def _read_sensorlogger_export(path: Path) -> PhoneRecording:
    """Sensor Logger "Zipped CSV" export, unpacked (a folder) or not (a .zip)."""
    spath = str(path)
    files: dict[str, tuple[str, str]] = {}  # stem -> (display path, text)
    meta_text: tuple[str, str] | None = None
    if path.is_dir():
        entries = sorted(p for p in path.rglob("*.csv") if p.is_file())
        for p in entries:
            stem = p.stem.lower()
            if stem in _EXPORT_FILES and stem not in files:
                files[stem] = (str(p), _read_text(p))
            elif stem == "metadata" and meta_text is None:
                meta_text = (str(p), _read_text(p))
        names = [p.name for p in entries]
    else:
        try:
            with zipfile.ZipFile(path) as zf:
                names = [n for n in zf.namelist() if not n.endswith("/")]
                for n in sorted(names):
                    stem = Path(n).stem.lower()
                    if not n.lower().endswith(".csv"):
                        continue
                    if stem in _EXPORT_FILES and stem not in files:
                        files[stem] = (f"{spath}/{n}", zf.read(n).decode("utf-8", errors="replace"))
                    elif stem == "metadata" and meta_text is None:
                        meta_text = (f"{spath}/{n}", zf.read(n).decode("utf-8", errors="replace"))
        except (zipfile.BadZipFile, OSError) as e:
            raise FormatError(
                spath, None, f"expected a readable .zip of a Sensor Logger export ({e})"
            ) from None
    if not files:
        raise FormatError(
            spath,
            None,
            "expected a Sensor Logger export with Accelerometer.csv, Gravity.csv, Gyroscope.csv, "
            f"Magnetometer.csv or TotalAcceleration.csv; found {', '.join(sorted(names)[:10]) or 'no files'}",
        )
    streams: dict[str, tuple[np.ndarray, np.ndarray, bool]] = {}
    for stem, (fpath, text) in files.items():
        t, xyz = _read_export_csv(fpath, text)
        if len(t):
            key = _EXPORT_FILES[stem]
            streams[key] = (t, xyz, key.endswith("~u"))
    chunks, dups, back, uncal = _collect(streams)
    meta = _read_metadata(*meta_text) if meta_text else {}
    device_id = meta.get("device id") or meta.get("deviceid") or meta.get("device name") or ""
    return PhoneRecording(
        path=spath,
        kind="sensorlogger-csv",
        chunks=chunks,
        device_id=device_id,
        session_id=path.stem if not path.is_dir() else path.name,
        duplicates=dups,
        backwards=back,
        uncalibrated=uncal,
        platform=meta.get("platform", "").strip().lower(),
    )


def _read_export_csv(fpath: str, text: str) -> tuple[np.ndarray, np.ndarray]:
    """One export CSV (header ``time,seconds_elapsed,z,y,x``, read by name) -> (t_ns, xyz)."""
    rows: list[Row] = []
    header: list[str] | None = None
    header_no = 0
    for no, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        fields = line.split(",")
        if header is None:
            header = [h.strip().strip('"').lower() for h in fields]
            header_no = no
            continue
        rows.append((no, fields))
    if header is None:
        return np.zeros(0, np.int64), np.zeros((0, 3))
    missing = [c for c in ("time", "x", "y", "z") if c not in header]
    if missing:
        raise FormatError(
            fpath,
            header_no,
            f"expected a header naming time, x, y, z (Sensor Logger's time,seconds_elapsed,z,y,x); found {_quote(','.join(header))}",
        )
    idx = {c: header.index(c) for c in ("time", "x", "y", "z")}
    n = max(idx.values()) + 1
    _require_fields(
        fpath, rows, n, f"{len(header)} comma-separated values like the header {','.join(header)}", ","
    )
    t = _column(fpath, rows, idx["time"], "i", "time (epoch ns)")
    xyz = (
        np.column_stack([_column(fpath, rows, idx[c], "f", c) for c in ("x", "y", "z")])
        if rows
        else np.zeros((0, 3))
    )
    return t, xyz


def _read_metadata(fpath: str, text: str) -> dict[str, str]:
    rows = list(csv.reader(io.StringIO(text)))
    rows = [r for r in rows if any(c.strip() for c in r)]
    if len(rows) < 2:
        return {}
    return {k.strip().lower(): v.strip() for k, v in zip(rows[0], rows[1], strict=False)}


def _gsd_base_epoch_ns(header_lines: list[str]) -> tuple[int, str | None]:
    """Epoch ns of AppTimestamp 0 from the GetSensorData header ("% Date of creation: ...").

    Returns (epoch ns, note); (0, note) when the header gives no date."""
    months = {
        m: i
        for i, m in enumerate(
            ["jan", "feb", "mar", "apr", "may", "jun", "jul", "aug", "sep", "oct", "nov", "dec"], 1
        )
    }
    for line in header_lines:
        m = re.search(r"date of creation:\s*(.+)$", line, re.IGNORECASE)
        if not m:
            continue
        s = m.group(1).strip()
        # Java Date.toString(): "Mon Sep 05 16:50:35 GMT+02:00 2016"
        j = re.match(r"^\w{3}\s+(\w{3})\s+(\d{1,2})\s+(\d{1,2}):(\d{2}):(\d{2})\s+(\S+)\s+(\d{4})$", s)
        if j and j.group(1).lower() in months:
            mon, day, hh, mm, ss, tz, year = j.groups()
            offset_h = _tz_offset_hours(tz)
            note = None
            if offset_h is None:
                offset_h, note = 0.0, f"unknown time zone {tz!r} in the header's date: taken as UTC"
            local = datetime(int(year), months[mon.lower()], int(day), int(hh), int(mm), int(ss))
            utc = local.replace(tzinfo=timezone(timedelta(hours=offset_h)))
            return int(utc.timestamp()) * NS_PER_S, note
        try:
            d = datetime.fromisoformat(s)
        except ValueError:
            return 0, f"cannot read the header's date {s!r}: times start at the epoch"
        if d.tzinfo is None:
            d = d.replace(tzinfo=UTC)
        return int(round(d.timestamp() * NS_PER_S)), None
    return 0, "no 'Date of creation' in the header: times start at the epoch"


def _tz_offset_hours(tz: str) -> float | None:
    m = re.fullmatch(r"(?:GMT|UTC)?([+-])(\d{1,2}):?(\d{2})?", tz)
    if m:
        sign = 1 if m.group(1) == "+" else -1
        return sign * (int(m.group(2)) + int(m.group(3) or 0) / 60)
    return TZ_ABBREVIATIONS.get(tz.upper())


def _read_getsensordata(path: Path, text: str) -> PhoneRecording:
    spath = str(path)
    header: list[str] = []
    by_code: dict[str, list[Row]] = {c: [] for c in GSD_CODES}
    posi: list[Row] = []
    ignored: dict[str, int] = {}
    for no, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("%"):
            header.append(s)
            continue
        fields = s.split(";")
        code = fields[0].strip().upper()
        if not re.fullmatch(r"[A-Z0-9]{4}", code):
            raise FormatError(
                spath,
                no,
                f"expected a 'CODE;...' line (ACCE, GYRO, MAGN, POSI, ...) or a '%' comment; found {_quote(s)}",
            )
        if code in by_code:
            by_code[code].append((no, fields))
        elif code == "POSI":
            posi.append((no, fields))
        else:
            ignored[code] = ignored.get(code, 0) + 1
    base_ns, note = _gsd_base_epoch_ns(header)
    notes = [note] if note else []
    streams: dict[str, tuple[np.ndarray, np.ndarray, bool]] = {}
    for code, rows in by_code.items():
        if not rows:
            continue
        _require_fields(spath, rows, 6, f"'{code};AppTimestamp;SensorTimestamp;x;y;z[;accuracy]'", ";")
        app = _column(spath, rows, 1, "f", "AppTimestamp (s)")
        sens = _column(spath, rows, 2, "f", "SensorTimestamp (s)")
        xyz = np.column_stack(
            [_column(spath, rows, k, "f", f"{c} value") for k, c in zip((3, 4, 5), "xyz", strict=True)]
        )
        # SensorTimestamp spaces the samples accurately; AppTimestamp carries the common clock.
        offset = app - sens
        finite = np.isfinite(offset)
        spread = np.ptp(np.percentile(offset[finite], [5, 95])) if finite.any() else np.inf
        if np.isfinite(spread) and spread <= GSD_MAX_CLOCK_SPREAD_S:
            t_s = sens + np.median(offset[finite])
        else:
            t_s = app
            notes.append(f"{code}: SensorTimestamp unusable, AppTimestamp used")
        t_ns = base_ns + np.round(t_s * NS_PER_S).astype(np.int64)
        streams[GSD_CODES[code]] = (t_ns, xyz, False)
    refs: list[ReferencePoint] = []
    if posi:
        _require_fields(spath, posi, 5, "'POSI;Timestamp;Counter;Latitude;Longitude[;floor;building]'", ";")
        pt = _column(spath, posi, 1, "f", "Timestamp (s)")
        pc = _column(spath, posi, 2, "F", "Counter")
        plat = _column(spath, posi, 3, "f", "Latitude")
        plon = _column(spath, posi, 4, "f", "Longitude")
        pfl = _column(spath, posi, 5, "F", "floor ID")
        pbu = _column(spath, posi, 6, "F", "building ID")
        for k in range(len(posi)):
            refs.append(
                ReferencePoint(
                    t_ns=base_ns + int(round(pt[k] * NS_PER_S)),
                    lat=float(plat[k]),
                    lon=float(plon[k]),
                    floor=None if math.isnan(pfl[k]) else int(pfl[k]),
                    building=None if math.isnan(pbu[k]) else int(pbu[k]),
                    counter=None if math.isnan(pc[k]) else int(pc[k]),
                )
            )
    if not streams and not refs:
        raise FormatError(
            spath, None, "expected ACCE, GYRO or MAGN lines in a GetSensorData logfile; found none"
        )
    chunks, dups, back, uncal = _collect(streams)
    device = ""
    for h in header:
        m = re.match(r"%\s*Model:\s*(.+)$", h)
        if m:
            device = m.group(1).strip()
    return PhoneRecording(
        path=spath,
        kind="getsensordata",
        chunks=chunks,
        device_id=device,
        session_id=path.stem,
        reference_points=refs,
        duplicates=dups,
        backwards=back,
        ignored=ignored,
        platform="android",
        notes=notes,
    )


def _read_oxford(path: Path, text: str) -> PhoneRecording:
    spath = str(path)
    rows: list[Row] = [(no, line.split(",")) for no, line in enumerate(text.splitlines(), 1) if line.strip()]
    expected = "'timestamp_ns,acc_x,acc_y,acc_z,app_steps,truth_steps[,hw_steps]' (Oxford step-counter CSV)"
    _require_fields(spath, rows, 6, expected, ",")
    t = _column(spath, rows, 0, "i", "timestamp (ns since boot)")
    xyz = np.column_stack(
        [_column(spath, rows, k, "f", f"acc {c}") for k, c in zip((1, 2, 3), "xyz", strict=True)]
    )
    app = _column(spath, rows, 4, "f", "the app's step count")
    truth = _column(spath, rows, 5, "f", "the ground-truth step count")
    # An all-zero gravity-included sample is impossible: the sensor's start-up placeholder.
    valid = np.any(xyz != 0.0, axis=1)
    invalid = int(len(t) - np.count_nonzero(valid))
    chunk, dups, back = _sorted_chunk("totalacceleration", t[valid], xyz[valid])
    return PhoneRecording(
        path=spath,
        kind="oxford",
        chunks={"totalacceleration": chunk},
        session_id=path.stem,
        truth_steps=int(truth[-1] - truth[0]),
        app_steps=int(app[-1] - app[0]),
        duplicates=dups,
        backwards=back,
        invalid=invalid,
        platform="android",
    )


# --------------------------------------------------------------------------------------------
# iOS Sensor Logger without "Standardise Units & Frames"
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class IosFrameCheck:
    """Whether acceleration looks like iOS Sensor Logger with "Standardise Units & Frames" off.

    in_g: a gravity-included stream has magnitude ~1 (g) instead of ~9.81 m/s² (iOS raw
    accelerometer), so all acceleration is iOS-signed and the g streams must be scaled.
    opposed: gravity points against the gravity-included total acceleration (one of them negated).
    Truthy when either holds. Calibrated iOS data alone (accelerometer + gravity, both negated and
    in m/s²) cannot be told from Android data by these checks.
    """

    in_g: bool
    opposed: bool
    reason: str

    def __bool__(self) -> bool:
        return self.in_g or self.opposed


def _median_norm(c: ImuChunk | None) -> float:
    if c is None or not len(c):
        return float("nan")
    n = np.linalg.norm(c.xyz, axis=1)
    n = n[np.isfinite(n)]
    return float(np.median(n)) if len(n) else float("nan")


def _mean_dir(c: ImuChunk) -> NDArray[np.float64]:
    v = c.xyz[np.all(np.isfinite(c.xyz), axis=1)]
    m = v.mean(axis=0) if len(v) else np.zeros(3)
    n = np.linalg.norm(m)
    return m / n if n > 0 else m


def detect_ios_unstandardised(chunks: dict[str, ImuChunk]) -> IosFrameCheck:
    """Check for iOS Sensor Logger data recorded with "Standardise Units & Frames" off.

    chunks: sensor -> samples (as :func:`read_phone` gives them). Looks at the gravity-included
    magnitude (about 1 means the unit is g) and at whether the mean gravity vector points against
    the mean total acceleration (they agree in Android's convention)."""
    tot = chunks.get("totalacceleration")
    grav = chunks.get("gravity")
    in_g = False
    reasons = []
    for name, c in (("totalacceleration", tot), ("gravity", grav)):
        m = _median_norm(c)
        if G_UNIT_BAND[0] <= m <= G_UNIT_BAND[1]:
            in_g = True
            reasons.append(f"{name} magnitude {m:.2f} (g, not m/s²)")
    opposed = False
    if tot is not None and grav is not None and len(tot) and len(grav):
        d = float(_mean_dir(tot) @ _mean_dir(grav))
        if d < 0:
            opposed = True
            reasons.append(f"gravity points against total acceleration (cos {d:.2f})")
    return IosFrameCheck(in_g=in_g, opposed=opposed, reason="; ".join(reasons) or "looks standardised")


def standardise(chunks: dict[str, ImuChunk], check: IosFrameCheck | None = None) -> dict[str, ImuChunk]:
    """Bring iOS-unstandardised acceleration to Android's convention (m/s², Android axis signs).

    check: from :func:`detect_ios_unstandardised` (computed when None). If the total acceleration
    is in g, the data is iOS raw: every acceleration stream is negated and g streams scaled by
    :data:`STANDARD_GRAVITY`. If only gravity opposes an m/s² total acceleration (which only
    Android gives), the iOS-derived streams (gravity, accelerometer) are negated. Gyroscope and
    magnetometer are unchanged. Returns a new dict; untouched chunks are shared."""
    check = detect_ios_unstandardised(chunks) if check is None else check
    out = dict(chunks)
    if not check:
        return out
    if check.in_g:
        flip = ("totalacceleration", "accelerometer", "gravity")
    else:
        flip = ("accelerometer", "gravity")
    for name in flip:
        c = out.get(name)
        if c is None:
            continue
        # Only gravity-included streams can be judged by magnitude (linear acceleration is ~0 at
        # rest in any unit); calibrated iOS acceleration is m/s² anyway.
        judged = name in ("totalacceleration", "gravity")
        in_g = judged and G_UNIT_BAND[0] <= _median_norm(c) <= G_UNIT_BAND[1]
        scale = STANDARD_GRAVITY if in_g else 1.0
        out[name] = ImuChunk(name, c.t_ns, -scale * c.xyz)
    return out


# --------------------------------------------------------------------------------------------
# Phone writers
# --------------------------------------------------------------------------------------------


def _batches(
    chunks: dict[str, ImuChunk], batch_s: float
) -> Iterator[tuple[list[str], list[int], list[int], list[list[float]]]]:
    """Readings of all sensors merged in time order (ties by sensor order), cut every ``batch_s``
    seconds of data: yields (JSON-quoted sensor names, times, sensor index, xyz) per batch."""
    parts = [(c.sensor, c) for c in chunks.values() if len(c)]
    if not parts:
        return
    names = [json.dumps(s) for s, _ in parts]
    t = np.concatenate([c.t_ns for _, c in parts])
    which = np.concatenate([np.full(len(c), k) for k, (_, c) in enumerate(parts)])
    xyz = np.concatenate([c.xyz for _, c in parts])
    order = np.lexsort((which, t))
    t, which, xyz = t[order], which[order], xyz[order]
    batch_ns = max(1, int(round(batch_s * NS_PER_S)))
    batch = (t - t[0]) // batch_ns
    cuts = np.flatnonzero(np.diff(batch)) + 1
    starts = np.concatenate([[0], cuts]).tolist()
    ends = np.concatenate([cuts, [len(t)]]).tolist()
    for a, b in zip(starts, ends, strict=True):
        yield names, t[a:b].tolist(), which[a:b].tolist(), xyz[a:b].tolist()


def push_messages(
    chunks: dict[str, ImuChunk],
    device_id: str,
    session_id: str,
    batch_s: float = DEFAULT_BATCH_S,
    first_message_id: int = 0,
) -> Iterator[dict[str, Any]]:
    """Sensor Logger push messages for the samples, one per ``batch_s`` seconds of data.

    Readings of all sensors are merged in time order (ties by sensor order in ``chunks``); messageId
    counts up from ``first_message_id`` like the app's. NaN values stay NaN (Python's JSON)."""
    for k, (names, tl, wl, xl) in enumerate(_batches(chunks, batch_s)):
        plain = [json.loads(nm) for nm in names]
        payload = [
            {"name": plain[w], "time": t, "values": {"x": x, "y": y, "z": z}}
            for t, w, (x, y, z) in zip(tl, wl, xl, strict=True)
        ]
        yield {
            "messageId": first_message_id + k,
            "sessionId": session_id,
            "deviceId": device_id,
            "payload": payload,
        }


def write_phone_jsonl(
    path: str | Path,
    chunks: dict[str, ImuChunk],
    device_id: str,
    session_id: str,
    batch_s: float = DEFAULT_BATCH_S,
) -> int:
    """Write the samples as Sensor Logger push JSON Lines, one :func:`push_messages` message per
    line (compact JSON). Returns the number of messages written."""
    n = 0
    head = json.dumps
    with open(path, "w", encoding="utf-8", newline="\n") as f:
        for batch in _batches(chunks, batch_s):
            names, tl, wl, xl = batch
            # Text built directly (the same JSON json.dumps gives, several times faster).
            parts = [
                f'{{"name":{names[w]},"time":{t},"values":{{"x":{_jnum(x)},"y":{_jnum(y)},"z":{_jnum(z)}}}}}'
                for t, w, (x, y, z) in zip(tl, wl, xl, strict=True)
            ]
            f.write(
                f'{{"messageId":{n},"sessionId":{head(session_id)},"deviceId":{head(device_id)},"payload":[{",".join(parts)}]}}\n'
            )
            n += 1
    return n


def _jnum(v: float) -> str:
    """A float as Python's json module writes it (NaN, Infinity, -Infinity for non-finite)."""
    if v != v:
        return "NaN"
    if v in (math.inf, -math.inf):
        return "Infinity" if v > 0 else "-Infinity"
    return repr(v)


# --------------------------------------------------------------------------------------------
# UWB
# --------------------------------------------------------------------------------------------


def read_uwb(path: str | Path) -> UwbData:
    """Read a UWB CSV: fixes ``time_ns,tag,x,y[,z][,quality]`` or ranges ``time_ns,tag,anchor,range_m``
    (told apart by the header). Lines starting with '#' are comments."""
    p = Path(path)
    spath = str(p)
    text = _read_text(p)
    header: list[str] | None = None
    header_no = 0
    rows: list[Row] = []
    for no, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        fields = s.split(",")
        if header is None:
            header, header_no = [h.strip().lower() for h in fields], no
            continue
        rows.append((no, fields))
    expected = "expected a header 'time_ns,tag,x,y[,z][,quality]' (UWB fixes) or 'time_ns,tag,anchor,range_m' (UWB ranges)"
    if header is None:
        raise FormatError(spath, None, f"{expected}; found an empty file")
    cols = {c: i for i, c in enumerate(header)}
    if {"time_ns", "tag", "anchor", "range_m"} <= set(cols):
        kind = "ranges"
        need = max(cols["time_ns"], cols["tag"], cols["anchor"], cols["range_m"]) + 1
    elif {"time_ns", "tag", "x", "y"} <= set(cols):
        kind = "fixes"
        need = max(cols["time_ns"], cols["tag"], cols["x"], cols["y"]) + 1
    else:
        raise FormatError(spath, header_no, f"{expected}; found {_quote(','.join(header))}")
    _require_fields(spath, rows, need, f"{len(header)} values like the header {','.join(header)}", ",")
    t = _column(spath, rows, cols["time_ns"], "i", "time_ns")
    tags = np.array([f[cols["tag"]].strip() for _, f in rows], dtype=object)
    for (no, _), tg in zip(rows, tags, strict=True):
        if not tg:
            raise FormatError(spath, no, "expected a tag id in column 'tag'; found an empty field")
    out = UwbData(path=spath, kind=kind)
    uniq = list(dict.fromkeys(tags.tolist()))
    if kind == "ranges":
        anchors = np.array([f[cols["anchor"]].strip() for _, f in rows], dtype=object)
        r = _column(spath, rows, cols["range_m"], "f", "range_m")
        for tg in uniq:
            sel = np.flatnonzero(tags == tg)
            sel = sel[np.argsort(t[sel], kind="stable")]
            out.ranges[tg] = UwbRanges(t[sel], tuple(anchors[sel].tolist()), r[sel])
    else:
        x = _column(spath, rows, cols["x"], "f", "x")
        y = _column(spath, rows, cols["y"], "f", "y")
        z = _column(spath, rows, cols["z"], "F", "z") if "z" in cols else np.full(len(rows), np.nan)
        q = (
            _column(spath, rows, cols["quality"], "F", "quality")
            if "quality" in cols
            else np.full(len(rows), np.nan)
        )
        for tg in uniq:
            sel = np.flatnonzero(tags == tg)
            sel = sel[np.argsort(t[sel], kind="stable")]
            out.fixes[tg] = UwbFixes(t[sel], x[sel], y[sel], z[sel], q[sel])
    return out


def write_uwb_fixes_csv(path: str | Path | IO[str], fixes: dict[str, UwbFixes]) -> int:
    """Write ``time_ns,tag,x,y,z,quality`` rows of all tags, merged in time order. Returns rows."""
    rows: list[tuple[int, int, str]] = []
    for k, (tag, fx) in enumerate(fixes.items()):
        for i in range(len(fx)):
            line = ",".join(
                (str(int(fx.t_ns[i])), tag, _fmt(fx.x[i]), _fmt(fx.y[i]), _fmt(fx.z[i]), _fmt(fx.quality[i]))
            )
            rows.append((int(fx.t_ns[i]), k, line))
    return _write_lines(path, FIXES_HEADER, rows)


def write_uwb_ranges_csv(path: str | Path | IO[str], ranges: dict[str, UwbRanges]) -> int:
    """Write ``time_ns,tag,anchor,range_m`` rows of all tags, merged in time order. Returns rows."""
    rows: list[tuple[int, int, str]] = []
    for k, (tag, rg) in enumerate(ranges.items()):
        for i in range(len(rg)):
            rows.append((int(rg.t_ns[i]), k, f"{int(rg.t_ns[i])},{tag},{rg.anchor[i]},{_fmt(rg.range_m[i])}"))
    return _write_lines(path, RANGES_HEADER, rows)


def _write_lines(path: str | Path | IO[str], header: Sequence[str], rows: list[tuple[int, int, str]]) -> int:
    rows.sort(key=lambda r: (r[0], r[1]))
    f, close = _open_out(path)
    try:
        f.write(",".join(header) + "\n")
        for _, _, line in rows:
            f.write(line + "\n")
    finally:
        if close:
            f.close()
    return len(rows)


# --------------------------------------------------------------------------------------------
# Site and inter-anchor ranges
# --------------------------------------------------------------------------------------------


def read_site(path: str | Path) -> Site:
    """Read DESIGN.md's site JSON (see :meth:`tracker.types.Site.from_dict`)."""
    p = Path(path)
    text = _read_text(p)
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise FormatError(p, e.lineno, f"expected a site as JSON ({e.msg}, column {e.colno})") from None
    try:
        return Site.from_dict(d)
    except ValueError as e:
        raise FormatError(p, _site_error_line(text, str(e)), str(e)) from None


def _site_error_line(text: str, message: str) -> int | None:
    """Best-effort line of the field a Site.from_dict message names (e.g. 'site.anchors[2]: ...')."""
    m = re.match(r"site\.(\w+)(?:\[(\d+)\])?", message)
    if not m:
        return None
    key, idx = m.group(1), m.group(2)
    lines = text.splitlines()
    key_line = next((i for i, s in enumerate(lines) if f'"{key}"' in s), None)
    if key_line is None:
        return None
    if idx is None:
        return key_line + 1
    # count the idx-th object opening brace after the key
    depth_objects = -1
    for i in range(key_line, len(lines)):
        start = lines[i].index(f'"{key}"') if i == key_line else 0
        for ch in lines[i][start:]:
            if ch == "{":
                depth_objects += 1
                if depth_objects == int(idx):
                    return i + 1
    return key_line + 1


def write_site(path: str | Path, site: Site) -> None:
    """Write the site as DESIGN.md's JSON (indented)."""
    with open(path, "w", encoding="utf-8") as f:
        json.dump(site.to_dict(), f, indent=2)
        f.write("\n")


def read_anchor_ranges(path: str | Path) -> list[tuple[str, str, float]]:
    """Read inter-anchor ranges ``a,b,range_m`` (header optional, repeats allowed)."""
    p = Path(path)
    spath = str(p)
    text = _read_text(p)
    out: list[tuple[str, str, float]] = []
    first = True
    for no, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        f = [v.strip() for v in s.split(",")]
        if first:
            first = False
            if len(f) >= 3 and f[2].lower() in ("range_m", "range"):
                continue
        if len(f) < 3 or not f[0] or not f[1]:
            raise FormatError(
                spath, no, f"expected 'a,b,range_m' (two anchor ids and metres); found {_quote(s)}"
            )
        try:
            r = float(f[2])
        except ValueError:
            raise FormatError(
                spath, no, f"expected range_m (column 3) to be a number; found {f[2]!r}"
            ) from None
        out.append((f[0], f[1], r))
    if not out:
        raise FormatError(spath, None, "expected 'a,b,range_m' rows of inter-anchor ranges; found none")
    return out


def write_anchor_ranges_csv(path: str | Path | IO[str], ranges: Iterable[tuple[str, str, float]]) -> int:
    """Write ``a,b,range_m`` with a header. Returns the number of rows."""
    f, close = _open_out(path)
    n = 0
    try:
        f.write(",".join(ANCHOR_RANGES_HEADER) + "\n")
        for a, b, r in ranges:
            f.write(f"{a},{b},{_fmt(r)}\n")
            n += 1
    finally:
        if close:
            f.close()
    return n


# --------------------------------------------------------------------------------------------
# Track and events
# --------------------------------------------------------------------------------------------


def write_track_csv(path_or_file: str | Path | IO[str], poses: Iterable[Pose]) -> int:
    """Write DESIGN.md's track CSV ``time_ns,x,y,heading_rad,source,activity,step_length_m``, one
    row per pose in the order given. Returns the number of rows."""
    f, close = _open_out(path_or_file)
    n = 0
    try:
        f.write(",".join(TRACK_HEADER) + "\n")
        for p in poses:
            f.write(
                f"{int(p.t_ns)},{_fmt(p.x)},{_fmt(p.y)},{_fmt(p.heading)},{p.source},{p.activity},{_fmt(p.step_length)}\n"
            )
            n += 1
    finally:
        if close:
            f.close()
    return n


def read_track(path: str | Path) -> list[Pose]:
    """Read a track CSV back as poses (covariance and β unknown: NaN)."""
    p = Path(path)
    spath = str(p)
    rows, header_no = _headed_rows(spath, _read_text(p), TRACK_HEADER)
    t = _column(spath, rows, 0, "i", "time_ns")
    x = _column(spath, rows, 1, "F", "x")
    y = _column(spath, rows, 2, "F", "y")
    h = _column(spath, rows, 3, "F", "heading_rad")
    sl = _column(spath, rows, 6, "F", "step_length_m")
    return [
        Pose(
            t_ns=int(t[i]),
            x=float(x[i]),
            y=float(y[i]),
            heading=float(h[i]),
            source=rows[i][1][4].strip(),
            activity=rows[i][1][5].strip(),
            step_length=float(sl[i]),
        )
        for i in range(len(rows))
    ]


def _headed_rows(spath: str, text: str, header: Sequence[str]) -> tuple[list[Row], int]:
    rows: list[Row] = []
    header_no = 0
    for no, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        if not header_no:
            got = [h.strip().lower() for h in line.split(",")]
            if got[: len(header)] != list(header):
                raise FormatError(spath, no, f"expected the header {','.join(header)}; found {_quote(line)}")
            header_no = no
            continue
        rows.append((no, next(csv.reader([line]))))
    if not header_no:
        raise FormatError(spath, None, f"expected the header {','.join(header)}; found an empty file")
    _require_fields(spath, rows, len(header), f"{len(header)} values: {','.join(header)}", ",")
    return rows, header_no


def write_events_csv(path_or_file: str | Path | IO[str], events: Iterable[TrackerEvent]) -> int:
    """Write ``time_ns,event,value`` rows (numbers in shortest round-trip form). Returns rows."""
    f, close = _open_out(path_or_file)
    n = 0
    try:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(EVENTS_HEADER)
        for e in events:
            v = e.value
            text = _fmt(v) if isinstance(v, float | int) and not isinstance(v, bool) else str(v)
            w.writerow((int(e.t_ns), e.event, text))
            n += 1
    finally:
        if close:
            f.close()
    return n


def read_events(path: str | Path) -> list[TrackerEvent]:
    """Read an events CSV; values that parse as numbers become floats, others stay strings."""
    p = Path(path)
    spath = str(p)
    rows, _ = _headed_rows(spath, _read_text(p), EVENTS_HEADER)
    t = _column(spath, rows, 0, "i", "time_ns")
    out: list[TrackerEvent] = []
    for i, (_, f) in enumerate(rows):
        v: str | float = f[2]
        try:
            v = float(f[2]) if f[2].strip() else float("nan")
        except ValueError:
            pass
        out.append(TrackerEvent(int(t[i]), f[1], v))
    return out
