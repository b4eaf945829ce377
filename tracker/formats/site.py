"""The site (``site.json``: anchors and floor plan, :class:`tracker.types.Site`) and inter-anchor
ranges CSV ``a,b,range_m`` (the input of anchor self-calibration).
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable
from pathlib import Path
from typing import IO

from tracker.formats.common import (
    FormatError,
    fmt_number,
    open_out,
    quote,
    read_text,
)
from tracker.types import Site

#: Columns of the inter-anchor ranges CSV.
ANCHOR_RANGES_HEADER = ("a", "b", "range_m")


def read_site(path: str | Path) -> Site:
    """Read DESIGN.md's site JSON (see :meth:`tracker.types.Site.from_dict`)."""
    p = Path(path)
    text = read_text(p)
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
    text = read_text(p)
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
                spath, no, f"expected 'a,b,range_m' (two anchor ids and metres); found {quote(s)}"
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
    f, close = open_out(path)
    n = 0
    try:
        f.write(",".join(ANCHOR_RANGES_HEADER) + "\n")
        for a, b, r in ranges:
            f.write(f"{a},{b},{fmt_number(r)}\n")
            n += 1
    finally:
        if close:
            f.close()
    return n
