"""Indoor Location Competition 2.0 trace (Microsoft Research's path files): tab-separated
``TIME\\tTYPE_...\\tvalues...`` lines, ``#`` header lines (``startTime``, the site, the phone's
``Brand``/``Model``), TIME in Unix ms from Android's ``SensorEvent.timestamp``.

Read: ``TYPE_ACCELEROMETER`` (with gravity: ``totalacceleration``), ``TYPE_GYROSCOPE``,
``TYPE_MAGNETIC_FIELD`` (µT) and their ``..._UNCALIBRATED`` forms (the first three values; used only
where the calibrated stream is missing). ``TYPE_WAYPOINT`` lines are the surveyor's positions on the
floor plan (metres, not latitude and longitude): counted in a note, not used. Wi-Fi, beacon and
the rotation vector are ignored, with counts.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from tracker.formats.common import (
    FormatError,
    PhoneRecording,
    Row,
    UncodedLines,
    collect_streams,
    column,
    require_fields,
    without_broken_rows,
)

#: Trace types -> our stream names ("~u": the uncalibrated form, :func:`collect_streams`).
ILC_TYPES: dict[str, str] = {
    "TYPE_ACCELEROMETER": "totalacceleration",
    "TYPE_GYROSCOPE": "gyroscope",
    "TYPE_MAGNETIC_FIELD": "magnetometer",
    "TYPE_ACCELEROMETER_UNCALIBRATED": "totalacceleration~u",
    "TYPE_GYROSCOPE_UNCALIBRATED": "gyroscope~u",
    "TYPE_MAGNETIC_FIELD_UNCALIBRATED": "magnetometer~u",
}
NS_PER_MS = 1_000_000


def looks_like_ilc(first_line: str) -> bool:
    """Whether the first non-empty line starts an Indoor Location Competition trace."""
    return bool(
        re.match(r"^#\t(startTime|SiteID)\b", first_line) or re.match(r"^\d+\tTYPE_[A-Z_]+\t", first_line)
    )


def _columns(spath: str, name: str, rows: list[Row]) -> tuple[np.ndarray, np.ndarray]:
    require_fields(spath, rows, 5, f"'TIME<tab>{name}<tab>x<tab>y<tab>z[...]'", "\t")
    t = column(spath, rows, 0, "i", "TIME (ms)")
    xyz = np.column_stack(
        [column(spath, rows, k, "f", f"{c} value") for k, c in zip((2, 3, 4), "xyz", strict=True)]
    )
    return t * NS_PER_MS, xyz


def read_ilc(path: Path, text: str) -> PhoneRecording:
    spath = str(path)
    by_type: dict[str, list[Row]] = {t: [] for t in ILC_TYPES}
    ignored: dict[str, int] = {}
    header: dict[str, str] = {}
    waypoints = 0
    n_lines = 0
    uncoded = UncodedLines("a 'TIME<tab>TYPE_...<tab>values' line or a '#' header")
    for no, line in enumerate(text.splitlines(), 1):
        s = line.rstrip("\r\n")
        if not s.strip():
            continue
        if s.startswith("#"):
            for item in s[1:].split("\t"):
                k, sep, v = item.partition(":")
                if sep:
                    header[k.strip()] = v.strip()
            continue
        n_lines += 1
        fields = s.split("\t")
        kind = fields[1].strip() if len(fields) > 1 else ""
        if not re.fullmatch(r"TYPE_[A-Z0-9_]+", kind):
            uncoded.add(spath, no, s)
            continue
        if kind in by_type:
            by_type[kind].append((no, fields))
        elif kind == "TYPE_WAYPOINT":
            waypoints += 1
        else:
            ignored[kind] = ignored.get(kind, 0) + 1
    notes: list[str] = []
    uncoded.settle(n_lines, "lines without a TYPE_", notes)
    streams: dict[str, tuple[np.ndarray, np.ndarray, bool]] = {}
    for kind, rows in by_type.items():
        if not rows:
            continue
        t, xyz = without_broken_rows(
            lambda rs, kind=kind: _columns(spath, kind, rs), rows, 5, (0, 2, 3, 4), f"{kind} lines", notes
        )
        streams[ILC_TYPES[kind]] = (t, xyz, kind.endswith("_UNCALIBRATED"))
    if not streams:
        raise FormatError(
            spath,
            None,
            "expected TYPE_ACCELEROMETER, TYPE_GYROSCOPE or TYPE_MAGNETIC_FIELD lines; found none",
        )
    if waypoints:
        notes.append(
            f"{waypoints} TYPE_WAYPOINT lines (the surveyor's positions on the floor plan, m) not used"
        )
    chunks, dups, back, uncal = collect_streams(streams)
    device = " ".join(v for v in (header.get("Brand", ""), header.get("Model", "")) if v)
    return PhoneRecording(
        path=spath,
        kind="ilc",
        chunks=chunks,
        device_id=device,
        session_id=path.stem,
        duplicates=dups,
        backwards=back,
        ignored=ignored,
        uncalibrated=uncal,
        platform="android",
        notes=notes,
    )
