"""UWB CSV files: fixes ``time_ns,tag,x,y[,z][,quality]`` and ranges ``time_ns,tag,anchor,range_m``,
read into :class:`UwbData` (per tag) and written from :class:`tracker.types.UwbFixes` / ``UwbRanges``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import numpy as np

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
from tracker.types import UwbFixes, UwbRanges

#: Columns of the UWB fixes CSV as written (z and quality may be empty).
FIXES_HEADER = ("time_ns", "tag", "x", "y", "z", "quality")
#: Columns of the UWB ranges CSV.
RANGES_HEADER = ("time_ns", "tag", "anchor", "range_m")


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


def read_uwb(path: str | Path) -> UwbData:
    """Read a UWB CSV: fixes ``time_ns,tag,x,y[,z][,quality]`` or ranges ``time_ns,tag,anchor,range_m``
    (told apart by the header). Lines starting with '#' are comments."""
    p = Path(path)
    spath = str(p)
    text = read_text(p)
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
        raise FormatError(spath, header_no, f"{expected}; found {quote(','.join(header))}")
    require_fields(spath, rows, need, f"{len(header)} values like the header {','.join(header)}", ",")
    t = column(spath, rows, cols["time_ns"], "i", "time_ns")
    tags = np.array([f[cols["tag"]].strip() for _, f in rows], dtype=object)
    for (no, _), tg in zip(rows, tags, strict=True):
        if not tg:
            raise FormatError(spath, no, "expected a tag id in column 'tag'; found an empty field")
    out = UwbData(path=spath, kind=kind)
    uniq = list(dict.fromkeys(tags.tolist()))
    if kind == "ranges":
        anchors = np.array([f[cols["anchor"]].strip() for _, f in rows], dtype=object)
        r = column(spath, rows, cols["range_m"], "f", "range_m")
        for tg in uniq:
            sel = np.flatnonzero(tags == tg)
            sel = sel[np.argsort(t[sel], kind="stable")]
            out.ranges[tg] = UwbRanges(t[sel], tuple(anchors[sel].tolist()), r[sel])
    else:
        x = column(spath, rows, cols["x"], "f", "x")
        y = column(spath, rows, cols["y"], "f", "y")
        z = column(spath, rows, cols["z"], "F", "z") if "z" in cols else np.full(len(rows), np.nan)
        q = (
            column(spath, rows, cols["quality"], "F", "quality")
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
                (
                    str(int(fx.t_ns[i])),
                    tag,
                    fmt_number(fx.x[i]),
                    fmt_number(fx.y[i]),
                    fmt_number(fx.z[i]),
                    fmt_number(fx.quality[i]),
                )
            )
            rows.append((int(fx.t_ns[i]), k, line))
    return _write_lines(path, FIXES_HEADER, rows)


def write_uwb_ranges_csv(path: str | Path | IO[str], ranges: dict[str, UwbRanges]) -> int:
    """Write ``time_ns,tag,anchor,range_m`` rows of all tags, merged in time order. Returns rows."""
    rows: list[tuple[int, int, str]] = []
    for k, (tag, rg) in enumerate(ranges.items()):
        for i in range(len(rg)):
            rows.append(
                (int(rg.t_ns[i]), k, f"{int(rg.t_ns[i])},{tag},{rg.anchor[i]},{fmt_number(rg.range_m[i])}")
            )
    return _write_lines(path, RANGES_HEADER, rows)


def _write_lines(path: str | Path | IO[str], header: Sequence[str], rows: list[tuple[int, int, str]]) -> int:
    rows.sort(key=lambda r: (r[0], r[1]))
    f, close = open_out(path)
    try:
        f.write(",".join(header) + "\n")
        for _, _, line in rows:
            f.write(line + "\n")
    finally:
        if close:
            f.close()
    return len(rows)
