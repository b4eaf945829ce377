""":func:`read_phone`: a phone recording in any supported format, detected from its content.

- Sensor Logger HTTP Push as JSON Lines, or its "Zipped CSV" export (:mod:`tracker.formats.sensorlogger`);
- a GetSensorData / IPIN competition logfile (:mod:`tracker.formats.getsensordata`);
- an Indoor Location Competition 2.0 trace (:mod:`tracker.formats.ilc`);
- an Oxford step-counter CSV (:mod:`tracker.formats.oxford`).

Sensor names follow :data:`tracker.types.SENSORS`.
"""

from __future__ import annotations

import re
import zipfile
from pathlib import Path

from tracker.formats.common import (
    FormatError,
    PhoneRecording,
    quote,
    read_text,
)
from tracker.formats.getsensordata import read_getsensordata
from tracker.formats.ilc import looks_like_ilc, read_ilc
from tracker.formats.oxford import read_oxford
from tracker.formats.sensorlogger import read_sensorlogger_export, read_sensorlogger_jsonl

_PHONE_EXPECTED = (
    "expected a phone recording: Sensor Logger push JSON Lines, a Sensor Logger zipped-CSV "
    "export (folder or .zip), a GetSensorData/IPIN logfile, an Indoor Location Competition trace or an "
    "Oxford step-counter CSV"
)


def read_phone(path: str | Path) -> PhoneRecording:
    """Read a phone recording in any supported format (detected from its content).

    Raises FormatError for a missing, unreadable or malformed file."""
    p = Path(path)
    if p.is_dir():
        return read_sensorlogger_export(p)
    if not p.exists():
        raise FormatError(p, None, "no such file or folder")
    if zipfile.is_zipfile(p):
        return read_sensorlogger_export(p)
    text = read_text(p)
    first_no, first = 0, ""
    for no, line in enumerate(text.splitlines(), 1):
        if line.strip():
            first_no, first = no, line.strip()
            break
    if not first:
        raise FormatError(p, None, f"{_PHONE_EXPECTED}; found an empty file")
    if first.startswith("{"):
        return read_sensorlogger_jsonl(p, text)
    if looks_like_ilc(first):
        return read_ilc(p, text)
    if first.startswith("%") or re.match(r"^[A-Z0-9]{4};", first):
        return read_getsensordata(p, text)
    fields = first.split(",")
    if len(fields) >= 6 and re.fullmatch(r"-?\d+", fields[0].strip()):
        return read_oxford(p, text)
    if "seconds_elapsed" in first or first.lower().startswith("time,"):
        raise FormatError(
            p, first_no, "this looks like one CSV of a Sensor Logger export: pass the export's folder or .zip"
        )
    raise FormatError(p, first_no, f"{_PHONE_EXPECTED}; found {quote(first)}")
