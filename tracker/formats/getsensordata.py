"""GetSensorData / IPIN competition logfile: ``;``-separated ``ACCE;AppTs;SensorTs;x;y;z;acc``,
``GYRO;...``, ``MAGN;...``, ``POSI;t;counter;lat;lon;floor;building`` reference points, ``%``
comments (the header's "Date of creation" gives the epoch of AppTs = 0).
"""

from __future__ import annotations

import math
import re
from datetime import UTC, datetime, timedelta, timezone
from pathlib import Path

import numpy as np

from tracker.formats.common import (
    FormatError,
    PhoneRecording,
    ReferencePoint,
    Row,
    UncodedLines,
    collect_streams,
    column,
    require_fields,
    without_broken_rows,
)
from tracker.units import NS_PER_S

#: GetSensorData: if AppTs − SensorTs spreads more than this (s), SensorTs is not usable.
GSD_MAX_CLOCK_SPREAD_S = 1.0
#: GetSensorData line codes -> our sensor names.
GSD_CODES: dict[str, str] = {"ACCE": "totalacceleration", "GYRO": "gyroscope", "MAGN": "magnetometer"}
#: Time-zone abbreviations a Java ``Date.toString()`` may print, hours from UTC.
TZ_ABBREVIATIONS: dict[str, float] = {
    "UTC": 0, "GMT": 0, "Z": 0, "WET": 0, "WEST": 1, "BST": 1, "IST": 1, "CET": 1, "CEST": 2,
    "MET": 1, "MEST": 2, "EET": 2, "EEST": 3, "MSK": 3, "EST": -5, "EDT": -4, "PST": -8, "PDT": -7,
    "MST": -7, "MDT": -6, "JST": 9, "KST": 9, "AEST": 10, "AEDT": 11, "HKT": 8, "SGT": 8,
}  # fmt: skip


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


def _sensor_columns(spath: str, code: str, rows: list[Row]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """AppTimestamp (s), SensorTimestamp (s) and (n, 3) values of one sensor's lines; a
    FormatError at the first line with too few fields or a value that is not a number."""
    require_fields(spath, rows, 6, f"'{code};AppTimestamp;SensorTimestamp;x;y;z[;accuracy]'", ";")
    app = column(spath, rows, 1, "f", "AppTimestamp (s)")
    sens = column(spath, rows, 2, "f", "SensorTimestamp (s)")
    xyz = np.column_stack(
        [column(spath, rows, k, "f", f"{c} value") for k, c in zip((3, 4, 5), "xyz", strict=True)]
    )
    return app, sens, xyz


def read_getsensordata(path: Path, text: str) -> PhoneRecording:
    spath = str(path)
    header: list[str] = []
    by_code: dict[str, list[Row]] = {c: [] for c in GSD_CODES}
    posi: list[Row] = []
    ignored: dict[str, int] = {}
    uncoded = UncodedLines("a 'CODE;...' line (ACCE, GYRO, MAGN, POSI, ...) or a '%' comment")
    n_lines = 0
    for no, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("%"):
            header.append(s)
            continue
        n_lines += 1
        fields = s.split(";")
        code = fields[0].strip().upper()
        if not re.fullmatch(r"[A-Z0-9]{4}", code):
            uncoded.add(spath, no, s)
            continue
        if code in by_code:
            by_code[code].append((no, fields))
        elif code == "POSI":
            posi.append((no, fields))
        else:
            ignored[code] = ignored.get(code, 0) + 1
    base_ns, note = _gsd_base_epoch_ns(header)
    notes = [note] if note else []
    uncoded.settle(n_lines, "lines without a code", notes)
    streams: dict[str, tuple[np.ndarray, np.ndarray, bool]] = {}
    for code, rows in by_code.items():
        if not rows:
            continue
        app, sens, xyz = without_broken_rows(
            lambda rs, code=code: _sensor_columns(spath, code, rs),
            rows,
            6,
            range(1, 6),
            f"{code} lines",
            notes,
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
        require_fields(spath, posi, 5, "'POSI;Timestamp;Counter;Latitude;Longitude[;floor;building]'", ";")
        pt = column(spath, posi, 1, "f", "Timestamp (s)")
        pc = column(spath, posi, 2, "F", "Counter")
        plat = column(spath, posi, 3, "f", "Latitude")
        plon = column(spath, posi, 4, "f", "Longitude")
        pfl = column(spath, posi, 5, "F", "floor ID")
        pbu = column(spath, posi, 6, "F", "building ID")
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
    chunks, dups, back, uncal = collect_streams(streams)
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
