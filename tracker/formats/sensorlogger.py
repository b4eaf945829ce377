"""Sensor Logger (Kelvin Choi's app): its HTTP Push messages as JSON Lines and its "Zipped CSV" export.

- HTTP Push as JSON Lines: each line one push message
  ``{messageId, sessionId, deviceId, payload: [{name, time, values: {x, y, z}}, ...]}``, ``time`` in
  epoch ns (a number or a string). The app's "Tap to Test Pushing" message (first reading named
  ``test``) is ignored; so are readings of other sensors (location, battery, ...).
- "Zipped CSV" export, as a folder or a .zip: ``Accelerometer.csv``, ``Gravity.csv``,
  ``Gyroscope.csv``, ``Magnetometer.csv``, ``TotalAcceleration.csv`` (and the ``...Uncalibrated``
  files), columns ``time,seconds_elapsed,z,y,x`` read by header name.
- iOS without "Standardise Units & Frames" (acceleration in g, opposite sign): detected and converted.
- Writers: :func:`push_messages` and :func:`write_phone_jsonl` make push messages from samples.

Sensor Logger's ``accelerometeruncalibrated`` is the raw accelerometer, gravity included, so it
becomes ``totalacceleration`` when no calibrated ``totalacceleration`` exists;
``gyroscopeuncalibrated`` and ``magnetometeruncalibrated`` are used only when their calibrated forms
are missing.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import orjson
from numpy.typing import NDArray

from tracker.formats.common import (
    FormatError,
    PhoneRecording,
    PushMessages,
    Row,
    collect_streams,
    column,
    quote,
    read_text,
    require_fields,
    without_broken_rows,
)
from tracker.types import ImuChunk
from tracker.units import NS_PER_S

#: Seconds of data in one push message (Sensor Logger's default batch period is 0.25 s).
DEFAULT_BATCH_S = 0.25
#: Standard gravity, m/s² (Sensor Logger assumes it when converting g to m/s²).
STANDARD_GRAVITY = 9.80665
#: A median acceleration magnitude inside this band (in the file's unit) means the unit is g.
G_UNIT_BAND = (0.5, 1.5)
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


# --------------------------------------------------------------------------------------------
# Push messages as JSON Lines, and the Zipped CSV export
# --------------------------------------------------------------------------------------------


_MISSING: Any = object()
_JSONL_EXPECTED = "expected a Sensor Logger push message {messageId, sessionId, deviceId, payload: [...]}"


def _loads(s: str) -> Any:
    """One JSON line: orjson (several times faster than json), json where orjson refuses what json
    reads (NaN and Infinity literals, which Python's json writes)."""
    try:
        return orjson.loads(s)
    except orjson.JSONDecodeError:
        return json.loads(s)


def read_sensorlogger_jsonl(path: Path, text: str) -> PhoneRecording:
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
    notes: list[str] = []
    loads = _loads
    # A recording stopped mid-write ends in part of a line, with no newline after it.
    cut_tail = not text.endswith(("\n", "\r"))
    for no, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s:
            continue
        try:
            msg = loads(s)
            payload = msg["payload"]
            if not isinstance(payload, list):
                raise TypeError
        except json.JSONDecodeError:
            if cut_tail and lines and text.rstrip().endswith(s):
                notes.append(
                    f"the last line ({no}) is cut short, as a recording stopped mid-write leaves it: skipped"
                )
                continue
            _check_message(spath, no, s)
            raise  # pragma: no cover - _check_message always raises here
        except (KeyError, TypeError):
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
    chunks, dups, back, uncal = collect_streams(streams)
    return PhoneRecording(
        path=spath,
        kind="sensorlogger-jsonl",
        chunks=chunks,
        device_id=device_id,
        session_id=session_id,
        notes=notes,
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
        raise FormatError(spath, no, f"{_JSONL_EXPECTED}; found {quote(s)}")
    payload = msg["payload"]
    if payload and isinstance(payload[0], dict) and payload[0].get("name") == TEST_READING_NAME:
        return
    for i, r in enumerate(payload):
        name = r.get("name") if isinstance(r, dict) else None
        if not isinstance(name, str):
            raise FormatError(
                spath,
                no,
                f"expected payload[{i}] to be a reading {{name, time, values}}; found {quote(json.dumps(r))}",
            )
        if name.lower() not in SENSOR_LOGGER_NAMES:
            continue
        v = r.get("values")
        if "time" not in r or not isinstance(v, dict) or not all(c in v for c in "xyz"):
            raise FormatError(
                spath,
                no,
                f"expected payload[{i}] ({name}) to have time (epoch ns) and values {{x, y, z}}; found {quote(json.dumps(r))}",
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


def read_sensorlogger_export(path: Path) -> PhoneRecording:
    """Sensor Logger "Zipped CSV" export, unpacked (a folder) or not (a .zip)."""
    spath = str(path)
    files: dict[str, tuple[str, str]] = {}  # stem -> (display path, text)
    meta_text: tuple[str, str] | None = None
    if path.is_dir():
        entries = sorted(p for p in path.rglob("*.csv") if p.is_file())
        for p in entries:
            stem = p.stem.lower()
            if stem in _EXPORT_FILES and stem not in files:
                files[stem] = (str(p), read_text(p))
            elif stem == "metadata" and meta_text is None:
                meta_text = (str(p), read_text(p))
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
    notes: list[str] = []
    for stem, (fpath, text) in files.items():
        t, xyz = _read_export_csv(fpath, text, notes)
        if len(t):
            key = _EXPORT_FILES[stem]
            streams[key] = (t, xyz, key.endswith("~u"))
    chunks, dups, back, uncal = collect_streams(streams)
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
        notes=notes,
    )


def _read_export_csv(fpath: str, text: str, notes: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """One export CSV (header ``time,seconds_elapsed,z,y,x``, read by name) -> (t_ns, xyz); a few
    broken lines are skipped with a note in ``notes`` (:func:`tracker.formats.common.without_broken_rows`)."""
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
            f"expected a header naming time, x, y, z (Sensor Logger's time,seconds_elapsed,z,y,x); found {quote(','.join(header))}",
        )
    idx = {c: header.index(c) for c in ("time", "x", "y", "z")}
    n = max(idx.values()) + 1

    def read(rs: list[Row]) -> tuple[np.ndarray, np.ndarray]:
        require_fields(
            fpath, rs, n, f"{len(header)} comma-separated values like the header {','.join(header)}", ","
        )
        t = column(fpath, rs, idx["time"], "i", "time (epoch ns)")
        xyz = (
            np.column_stack([column(fpath, rs, idx[c], "f", c) for c in ("x", "y", "z")])
            if rs
            else np.zeros((0, 3))
        )
        return t, xyz

    name = Path(fpath).name
    return without_broken_rows(read, rows, n, list(idx.values()), f"lines of {name}", notes)


def _read_metadata(fpath: str, text: str) -> dict[str, str]:
    rows = list(csv.reader(io.StringIO(text)))
    rows = [r for r in rows if any(c.strip() for c in r)]
    if len(rows) < 2:
        return {}
    return {k.strip().lower(): v.strip() for k, v in zip(rows[0], rows[1], strict=False)}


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
