"""The track CSV ``time_ns,x,y,heading_rad,source,activity,step_length_m`` and the events CSV
``time_ns,event,value``: the one writer and reader of each (the offline ``track`` command and the
server's ``/api/v1/sessions/{id}/track.csv`` both write with :func:`write_track_csv`).
"""

from __future__ import annotations

import csv
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import IO

from tracker.formats.common import (
    FormatError,
    Row,
    column,
    fmt_number,
    open_out,
    quote,
    read_text,
    require_fields,
)
from tracker.types import Pose, TrackerEvent

#: Columns of the track CSV (DESIGN.md), in order.
TRACK_HEADER = ("time_ns", "x", "y", "heading_rad", "source", "activity", "step_length_m")
#: Columns of the events CSV, in order.
EVENTS_HEADER = ("time_ns", "event", "value")


def write_track_csv(path_or_file: str | Path | IO[str], poses: Iterable[Pose]) -> int:
    """Write DESIGN.md's track CSV ``time_ns,x,y,heading_rad,source,activity,step_length_m``, one
    row per pose in the order given. Returns the number of rows."""
    f, close = open_out(path_or_file)
    n = 0
    try:
        f.write(",".join(TRACK_HEADER) + "\n")
        for p in poses:
            f.write(
                f"{int(p.t_ns)},{fmt_number(p.x)},{fmt_number(p.y)},{fmt_number(p.heading)},{p.source},{p.activity},{fmt_number(p.step_length)}\n"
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
    rows, header_no = _headed_rows(spath, read_text(p), TRACK_HEADER)
    t = column(spath, rows, 0, "i", "time_ns")
    x = column(spath, rows, 1, "F", "x")
    y = column(spath, rows, 2, "F", "y")
    h = column(spath, rows, 3, "F", "heading_rad")
    sl = column(spath, rows, 6, "F", "step_length_m")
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
                raise FormatError(spath, no, f"expected the header {','.join(header)}; found {quote(line)}")
            header_no = no
            continue
        rows.append((no, next(csv.reader([line]))))
    if not header_no:
        raise FormatError(spath, None, f"expected the header {','.join(header)}; found an empty file")
    require_fields(spath, rows, len(header), f"{len(header)} values: {','.join(header)}", ",")
    return rows, header_no


def write_events_csv(path_or_file: str | Path | IO[str], events: Iterable[TrackerEvent]) -> int:
    """Write ``time_ns,event,value`` rows (numbers in shortest round-trip form). Returns rows."""
    f, close = open_out(path_or_file)
    n = 0
    try:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(EVENTS_HEADER)
        for e in events:
            v = e.value
            text = fmt_number(v) if isinstance(v, float | int) and not isinstance(v, bool) else str(v)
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
    rows, _ = _headed_rows(spath, read_text(p), EVENTS_HEADER)
    t = column(spath, rows, 0, "i", "time_ns")
    out: list[TrackerEvent] = []
    for i, (_, f) in enumerate(rows):
        v: str | float = f[2]
        try:
            v = float(f[2]) if f[2].strip() else float("nan")
        except ValueError:
            pass
        out.append(TrackerEvent(int(t[i]), f[1], v))
    return out
