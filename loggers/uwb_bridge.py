"""UWB master bridge: DWM1001 / Qorvo UART shell output (or a ranges CSV) to the server's UWB route.

``humantrack uwb-bridge --server URL (--serial /dev/ttyACM0 | --input FILE | --input - | --simulate)``

The DWM1001 shell (``lec``, ``les``, ``lep`` commands, ../shared/DESIGN.md) prints, per ranging
round of a tag::

    lec: DIST,4,AN0,1151,5.00,8.00,2.25,6.58,AN1,0CA8,0.00,8.00,2.25,6.38,...,POS,2.05,4.09,1.25,61
    les: 1151[5.00,8.00,2.25]=6.58 0CA8[0.00,8.00,2.25]=6.38 ... le_us=2540 est[2.05,4.09,1.25,61]
    lep: POS,2.05,4.09,1.25,61

(``ANi,id,x,y,z,range`` per anchor; ``POS,x,y,z,qf`` the master's fix and its quality 0-100).
At high rates the UART drops and merges bytes: such garbled or partial lines are counted and skipped,
never guessed at. Prompts (``dwm>``), echoes and blank lines are ignored. A line may start with a
timestamp (epoch seconds or epoch ns, then a space, comma or semicolon), as serial loggers write it;
otherwise the bridge stamps each line with its own clock when it reads it (``--rate`` spaces the lines
of a file without timestamps).

Where a round has ranges but no position (``lec``/``les`` without ``POS``/``est``, or a ranges CSV
``time_ns,tag,anchor,range_m``), the position is computed by multilateration
(:func:`tracker.uwb.multilaterate`) from the anchor positions in the line or the ``--site`` file.
Fixes and raw ranges are posted to ``POST /api/v1/ingest/uwb`` as
``{"fixes": [{tag, time_ns, x, y, z, quality}], "ranges": [{tag, time_ns, anchor, range_m}]}``
through the same spool, batching and retry as the phone logger (:mod:`loggers.phone_logger`).
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from loggers._cli import parse_speed
from loggers.phone_logger import UWB_ROUTE, Uploader, UploaderSettings
from tracker.types import Site, UwbRanges
from tracker.units import NS_PER_S

#: Fields of one anchor in a ``lec`` line: ANi, id, x, y, z, range.
LEC_FIELDS_PER_ANCHOR = 6
#: Fields of a ``POS`` group: POS, x, y, z, qf.
POS_FIELDS = 5
#: The DWM1001 reports at most this many anchors per round.
MAX_ANCHORS = 16
#: Ranges and coordinates beyond this (m) are not physical for a DWM1001 site: a garbled number.
MAX_PLAUSIBLE_M = 1000.0
#: DWM1001 quality factor range.
QF_MAX = 100.0
#: Fewest anchors for a 2-D fix with a known tag height.
MIN_ANCHORS_FOR_FIX = 3
#: Tag height (m) assumed for multilateration when neither --tag-height nor a site gives one.
DEFAULT_TAG_HEIGHT_M = 1.0
#: A multilaterated fix whose rms range residual reaches this (m) gets quality 0.
QUALITY_ZERO_RMS_M = 1.0
#: Most fixes + ranges in one posted batch (keeps a fast file replay under the server's body limit).
MAX_BATCH_ITEMS = 2000
#: Tag id posted under when --tag is not given.
DEFAULT_TAG = "tag0"
#: --simulate: ranges this close in time are one ranging round (ns).
SIM_ROUND_WINDOW_NS = 20_000_000
#: --simulate: quality printed for a master fix that has none.
SIM_DEFAULT_QF = 50.0
#: A timestamp prefix with at least this many digits is epoch ns, otherwise epoch seconds.
NS_DIGITS = 16

_HEX_ID = r"[0-9A-Fa-f]{1,8}"
_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)"
_TS_PREFIX = re.compile(r"^\s*(\d+(?:\.\d+)?)[\s,;]+(?=DIST|POS|[0-9A-Fa-f]{1,8}\[)")
_LES_ANCHOR = re.compile(rf"^({_HEX_ID})\[({_NUM}),({_NUM}),({_NUM})\]=({_NUM})$")
_LES_EST = re.compile(rf"^est\[({_NUM}),({_NUM}),({_NUM}),(\d+)\]$")
_LES_US = re.compile(r"^le_us=\d+$")


@dataclass(frozen=True)
class AnchorRange:
    """One anchor's range in a round: anchor id, its position (m, as the master knows it), range (m)."""

    anchor: str
    x: float
    y: float
    z: float
    range_m: float


@dataclass(frozen=True)
class ShellRecord:
    """One parsed shell line: the command that printed it, its ranges, the master's position.

    kind: 'lec', 'les' or 'lep'.  t_ns: the line's timestamp prefix (epoch ns) or None.
    ranges: anchor ranges (empty for lep).  pos: (x, y, z, qf) or None when the master gave none.
    """

    kind: str
    ranges: tuple[AnchorRange, ...] = ()
    pos: tuple[float, float, float, float] | None = None
    t_ns: int | None = None


@dataclass
class ParseCounters:
    """What the parser saw: lines read, records parsed, garbled lines skipped, lines ignored."""

    lines: int = 0
    parsed: int = 0
    garbled: int = 0
    ignored: int = 0
    garbled_examples: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, int]:
        return {"lines": self.lines, "parsed": self.parsed, "garbled": self.garbled, "ignored": self.ignored}


class GarbledLine(ValueError):
    """A shell line that looks like data but does not parse as a complete record."""


def _num(s: str, what: str, limit: float = MAX_PLAUSIBLE_M) -> float:
    try:
        v = float(s)
    except ValueError as e:
        raise GarbledLine(f"{what}: {s!r} is not a number") from e
    if not math.isfinite(v) or abs(v) > limit:
        raise GarbledLine(f"{what}: {s!r} is out of range")
    return v


def _anchor_id(s: str) -> str:
    if not re.fullmatch(_HEX_ID, s):
        raise GarbledLine(f"anchor id {s!r} is not hexadecimal")
    return s


def _pos(fields: list[str]) -> tuple[float, float, float, float]:
    if len(fields) != POS_FIELDS or fields[0] != "POS":
        raise GarbledLine(f"POS group has {len(fields)} fields, expected {POS_FIELDS}")
    x, y, z = (_num(f, "POS coordinate") for f in fields[1:4])
    if not fields[4].isdigit():
        raise GarbledLine(f"quality {fields[4]!r} is not an integer")
    qf = float(fields[4])
    if qf > QF_MAX:
        raise GarbledLine(f"quality {qf} is above {QF_MAX}")
    return (x, y, z, qf)


def parse_lec(body: str) -> ShellRecord:
    """Parse a ``lec`` line (``DIST,n,AN0,id,x,y,z,r,...[,POS,x,y,z,qf]``); raises GarbledLine."""
    fields = [f.strip() for f in body.strip().split(",")]
    if len(fields) < 2 or fields[0] != "DIST" or not fields[1].isdigit():
        raise GarbledLine("expected DIST,n,...")
    n = int(fields[1])
    if n > MAX_ANCHORS:
        raise GarbledLine(f"{n} anchors is more than {MAX_ANCHORS}")
    end = 2 + n * LEC_FIELDS_PER_ANCHOR
    if len(fields) < end:
        raise GarbledLine(f"DIST,{n} needs {end} fields, line has {len(fields)}")
    ranges = []
    for i in range(n):
        g = fields[2 + i * LEC_FIELDS_PER_ANCHOR : 2 + (i + 1) * LEC_FIELDS_PER_ANCHOR]
        if g[0] != f"AN{i}":
            raise GarbledLine(f"expected AN{i}, got {g[0]!r}")
        x, y, z = (_num(v, f"AN{i} coordinate") for v in g[2:5])
        r = _num(g[5], f"AN{i} range")
        if r < 0:
            raise GarbledLine(f"AN{i} range {r} is negative")
        ranges.append(AnchorRange(_anchor_id(g[1]), x, y, z, r))
    rest = fields[end:]
    pos = _pos(rest) if rest else None
    return ShellRecord("lec", tuple(ranges), pos)


def parse_les(body: str) -> ShellRecord:
    """Parse a ``les`` line (``id[x,y,z]=r ... le_us=N est[x,y,z,qf]``); raises GarbledLine."""
    ranges = []
    pos = None
    tokens = body.split()
    if not tokens:
        raise GarbledLine("empty les line")
    for tok in tokens:
        if m := _LES_ANCHOR.match(tok):
            if pos is not None:
                raise GarbledLine("anchor after est[...]")
            x, y, z = (_num(v, "anchor coordinate") for v in m.group(2, 3, 4))
            r = _num(m.group(5), "range")
            if r < 0:
                raise GarbledLine(f"range {r} is negative")
            ranges.append(AnchorRange(m.group(1), x, y, z, r))
        elif m := _LES_EST.match(tok):
            qf = float(m.group(4))
            if qf > QF_MAX:
                raise GarbledLine(f"quality {qf} is above {QF_MAX}")
            pos = tuple(_num(v, "est coordinate") for v in m.group(1, 2, 3)) + (qf,)
        elif _LES_US.match(tok):
            continue
        else:
            raise GarbledLine(f"unexpected token {tok!r}")
    if not ranges and pos is None:
        raise GarbledLine("les line without anchors or estimate")
    if len(ranges) > MAX_ANCHORS:
        raise GarbledLine(f"{len(ranges)} anchors is more than {MAX_ANCHORS}")
    return ShellRecord("les", tuple(ranges), pos)  # type: ignore[arg-type]


def _split_timestamp(line: str) -> tuple[int | None, str]:
    m = _TS_PREFIX.match(line)
    if not m:
        return None, line
    ts = m.group(1)
    if "." not in ts and len(ts) >= NS_DIGITS:
        t_ns = int(ts)
    else:
        t_ns = round(float(ts) * NS_PER_S)
    return t_ns, line[m.end() :]


class ShellParser:
    """Turns DWM1001 shell lines into :class:`ShellRecord` s, counting what it skips."""

    def __init__(self, max_examples: int = 5) -> None:
        self.counters = ParseCounters()
        self._max_examples = max_examples

    def feed_line(self, line: str) -> ShellRecord | None:
        """Parse one line; None for ignored (prompt, echo, blank) and garbled lines."""
        self.counters.lines += 1
        text = line.strip().replace("\x00", "")
        if text.startswith("dwm>"):
            text = text[len("dwm>") :].strip()
        if not text or text in ("lec", "les", "lep", "quit", "help") or text.startswith("dwm"):
            self.counters.ignored += 1
            return None
        t_ns, body = _split_timestamp(text)
        try:
            if body.startswith("DIST"):
                rec = parse_lec(body)
            elif body.startswith("POS"):
                rec = ShellRecord("lep", (), _pos([f.strip() for f in body.split(",")]))
            elif re.match(rf"{_HEX_ID}\[", body) or body.startswith("est["):
                rec = parse_les(body)
            else:
                raise GarbledLine("not a lec, les or lep line")
        except GarbledLine as e:
            self.counters.garbled += 1
            if len(self.counters.garbled_examples) < self._max_examples:
                self.counters.garbled_examples.append(f"{line.strip()[:80]!r}: {e}")
            return None
        self.counters.parsed += 1
        return ShellRecord(rec.kind, rec.ranges, rec.pos, t_ns)


def format_lec(ranges: Iterable[AnchorRange], pos: tuple[float, float, float, float] | None) -> str:
    """One ``lec`` line as the DWM1001 prints it (2 decimals, qf an integer)."""
    rs = list(ranges)
    parts = ["DIST", str(len(rs))]
    for i, r in enumerate(rs):
        parts += [f"AN{i}", r.anchor, f"{r.x:.2f}", f"{r.y:.2f}", f"{r.z:.2f}", f"{r.range_m:.2f}"]
    if pos is not None:
        parts += ["POS", f"{pos[0]:.2f}", f"{pos[1]:.2f}", f"{pos[2]:.2f}", str(round(pos[3]))]
    return ",".join(parts)


def format_lep(pos: tuple[float, float, float, float]) -> str:
    """One ``lep`` line: ``POS,x,y,z,qf``."""
    return f"POS,{pos[0]:.2f},{pos[1]:.2f},{pos[2]:.2f},{round(pos[3])}"


# -- multilateration --------------------------------------------------------------------------------


def multilaterate_round(
    ranges: tuple[AnchorRange, ...] | list[AnchorRange], tag_height_m: float | None
) -> tuple[float, float, float, float] | None:
    """Tag position and a quality (x, y, z, quality) from one round of ranges (≥ 3 anchors), or None.

    Uses :func:`tracker.uwb.multilaterate` (robust least squares) with the anchor positions the
    round carries. ``tag_height_m``: the known tag height (None: :data:`DEFAULT_TAG_HEIGHT_M`).
    quality: 0–100 like the DWM1001's qf, from the fit's rms residual (100 at 0 m, 0 at
    :data:`QUALITY_ZERO_RMS_M` and beyond).
    """
    if len(ranges) < MIN_ANCHORS_FOR_FIX:
        return None
    from tracker.uwb import multilaterate

    z = DEFAULT_TAG_HEIGHT_M if tag_height_m is None else float(tag_height_m)
    anchors = np.array([[r.x, r.y, r.z] for r in ranges], dtype=float)
    dists = np.array([r.range_m for r in ranges], dtype=float)
    res = multilaterate(anchors, dists, tag_z=z)
    if res is None or not res.ok or not np.all(np.isfinite(res.xy)):
        return None
    quality = QF_MAX * max(0.0, 1.0 - float(res.rms) / QUALITY_ZERO_RMS_M)
    return (float(res.xy[0]), float(res.xy[1]), z, quality)


# -- batching and posting ---------------------------------------------------------------------------


class UwbPoster:
    """Collects fixes and ranges, posts one ``/api/v1/ingest/uwb`` batch per batch period.

    uploader: the :class:`Uploader` (spool, retry).  bridge_id: names this bridge's messages in the
    spool (with a session id, so a restarted bridge never reuses a key).
    """

    def __init__(
        self,
        uploader: Uploader,
        bridge_id: str = "bridge",
        session_id: str | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.uploader = uploader
        self.bridge_id = bridge_id
        self.session_id = session_id or uuid.uuid4().hex[:12]
        self._fixes: list[dict[str, Any]] = []
        self._ranges: list[dict[str, Any]] = []
        self._clock = clock
        self._last = clock()
        self.fixes_sent = 0
        self.ranges_sent = 0
        self.messages = 0

    def add_fix(
        self, tag: str, t_ns: int, x: float, y: float, z: float | None, quality: float | None
    ) -> None:
        fix: dict[str, Any] = {"tag": tag, "time_ns": int(t_ns), "x": float(x), "y": float(y)}
        if z is not None and math.isfinite(z):
            fix["z"] = float(z)
        if quality is not None and math.isfinite(quality):
            fix["quality"] = float(quality)
        self._fixes.append(fix)

    def add_range(self, tag: str, t_ns: int, anchor: str, range_m: float) -> None:
        self._ranges.append(
            {"tag": tag, "time_ns": int(t_ns), "anchor": str(anchor), "range_m": float(range_m)}
        )

    def tick(self) -> bool:
        """Flush if the batch period has passed or the batch is full; True if a message was queued."""
        full = len(self._fixes) + len(self._ranges) >= MAX_BATCH_ITEMS
        if full or self._clock() - self._last >= self.uploader.settings.batch_period_s:
            return self.flush()
        return False

    def flush(self) -> bool:
        """Queue what is collected as one message (if anything)."""
        self._last = self._clock()
        if not self._fixes and not self._ranges:
            return False
        seq = self.uploader.spool.next_counter(f"uwb/{self.bridge_id}/{self.session_id}")
        # messageId is unique per source across runs (session + sequence): the server de-duplicates on it.
        body: dict[str, Any] = {"source": self.bridge_id, "messageId": f"{self.session_id}/{seq}"}
        if self._fixes:
            body["fixes"] = self._fixes
        if self._ranges:
            body["ranges"] = self._ranges
        self.uploader.submit(UWB_ROUTE, f"uwb/{self.bridge_id}/{self.session_id}/{seq}", body)
        self.fixes_sent += len(self._fixes)
        self.ranges_sent += len(self._ranges)
        self.messages += 1
        self._fixes, self._ranges = [], []
        return True


@dataclass
class BridgeCounters:
    """Fixes from the master, fixes by multilateration, rounds with too few anchors."""

    master_fixes: int = 0
    multilaterated: int = 0
    unsolvable: int = 0
    ranges: int = 0


class Bridge:
    """Parser + multilateration + poster: feed shell lines (or ranges), it posts fixes and ranges.

    tag: the tag id the fixes and ranges are posted under.  tag_height_m: used when multilaterating.
    send_ranges: also post the raw ranges (the tracker can use them one anchor at a time).
    """

    def __init__(
        self, poster: UwbPoster, tag: str, tag_height_m: float | None = None, send_ranges: bool = True
    ) -> None:
        self.poster = poster
        self.tag = tag
        self.tag_height_m = tag_height_m
        self.send_ranges = send_ranges
        self.parser = ShellParser()
        self.counters = BridgeCounters()

    def feed_line(self, line: str, t_ns: int) -> ShellRecord | None:
        """One shell line read at ``t_ns`` (used unless the line carries its own timestamp)."""
        rec = self.parser.feed_line(line)
        if rec is None:
            return None
        t = rec.t_ns if rec.t_ns is not None else t_ns
        self.feed_round(t, rec.ranges, rec.pos)
        return rec

    def feed_round(
        self, t_ns: int, ranges: tuple[AnchorRange, ...], pos: tuple[float, float, float, float] | None
    ) -> None:
        """One ranging round: post the master's fix, or multilaterate one from the ranges."""
        if self.send_ranges:
            for r in ranges:
                self.poster.add_range(self.tag, t_ns, r.anchor, r.range_m)
                self.counters.ranges += 1
        if pos is not None:
            self.poster.add_fix(self.tag, t_ns, pos[0], pos[1], pos[2], pos[3])
            self.counters.master_fixes += 1
        elif ranges:
            xyz = multilaterate_round(ranges, self.tag_height_m)
            if xyz is None:
                self.counters.unsolvable += 1
            else:
                self.poster.add_fix(self.tag, t_ns, *xyz)
                self.counters.multilaterated += 1
        self.poster.tick()


# -- sources ----------------------------------------------------------------------------------------


def ranges_rounds(
    ranges: UwbRanges, site: Site, window_ns: int
) -> Iterator[tuple[int, tuple[AnchorRange, ...]]]:
    """Rounds (time_ns, ranges) of one tag's ranges (as :func:`tracker.formats.read_uwb` gives them).

    Ranges within ``window_ns`` of a round's first range, from distinct anchors, form one round.
    Anchor positions come from ``site``; a range from an anchor the site does not have raises ValueError.
    """
    anchors = site.anchor_xyz()
    t0: int | None = None
    cur: dict[str, AnchorRange] = {}
    for t, anchor, r in zip(ranges.t_ns.tolist(), ranges.anchor, ranges.range_m.tolist(), strict=True):
        if anchor not in anchors:
            raise ValueError(f"anchor {anchor!r} is not in the site file (anchors: {', '.join(anchors)})")
        if t0 is not None and (t - t0 > window_ns or anchor in cur):
            yield t0, tuple(cur.values())
            t0, cur = None, {}
        if t0 is None:
            t0 = t
        a = anchors[anchor]
        cur[anchor] = AnchorRange(anchor, float(a[0]), float(a[1]), float(a[2]), float(r))
    if t0 is not None:
        yield t0, tuple(cur.values())


def csv_rounds(path: Path, site: Site | None, window_ns: int) -> list[tuple[int, str, Any]]:
    """Time-ordered (time_ns, tag, round) of a UWB CSV: ('fix', (x, y, z, q)) rows of a fixes file,
    ('ranges', (AnchorRange, ...)) rounds of a ranges file (which needs the ``site``)."""
    from tracker.formats import read_uwb

    data = read_uwb(path)
    out: list[tuple[int, str, Any]] = []
    for tag, fx in data.fixes.items():
        for t, x, y, z, q in zip(fx.t_ns.tolist(), fx.x, fx.y, fx.z, fx.quality, strict=True):
            out.append((t, tag, ("fix", (float(x), float(y), float(z), float(q)))))
    if data.ranges and site is None:
        raise ValueError(f"{path}: a ranges CSV needs --site SITE.json for the anchor positions")
    for tag, rg in data.ranges.items():
        for t, rs in ranges_rounds(rg, site, window_ns):  # type: ignore[arg-type]
            out.append((t, tag, ("ranges", rs)))
    out.sort(key=lambda r: r[0])
    return out


def _paced(times_ns: Iterable[tuple[int, Any]], speed: float | None) -> Iterator[tuple[int, Any]]:
    """Yield (t_ns, item) at the pace of their times divided by ``speed`` (None: as fast as possible)."""
    wall0 = None
    t0 = None
    for t, item in times_ns:
        if speed is not None:
            if wall0 is None:
                wall0, t0 = time.monotonic(), t
            delay = wall0 + (t - t0) / NS_PER_S / speed - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        yield t, item


def simulated_lines(
    seed: int, duration_s: float, start_ns: int, window_ns: int = SIM_ROUND_WINDOW_NS
) -> tuple[Site, str, list[tuple[int, str]]]:
    """A simulated site, its tag id, and the timed ``lec`` lines its DWM1001 master would print.

    The walk, ranges (noise, body shadowing, rack NLOS, dropouts) and the master's own fixes come
    from :func:`loggers.sim.simulate` of the warehouse-aisles scenario; rounds with a master fix
    print ``POS``, the others only ``DIST`` (the bridge multilaterates those). Times are shifted so
    the first round is at ``start_ns``; at most ``duration_s`` seconds are returned.
    """
    from loggers import sim

    rec = sim.simulate(sim.warehouse_aisles(seed), seed=seed)
    fixes = {
        int(t): (float(x), float(y), float(z) if np.isfinite(z) else rec.site.tag_height_m, float(q))
        for t, x, y, z, q in zip(
            rec.all_fixes.t_ns.tolist(),
            rec.all_fixes.x,
            rec.all_fixes.y,
            rec.all_fixes.z,
            rec.all_fixes.quality,
            strict=True,
        )
    }
    fix_times = np.array(sorted(fixes), dtype=np.int64)
    lines: list[tuple[int, str]] = []
    t_first: int | None = None
    for t, rs in ranges_rounds(rec.all_ranges, rec.site, window_ns):
        t_first = t if t_first is None else t_first
        if (t - t_first) / NS_PER_S > duration_s:
            break
        pos = None
        if len(fix_times):
            k = int(np.searchsorted(fix_times, t))
            near = [int(fix_times[j]) for j in (k - 1, k) if 0 <= j < len(fix_times)]
            best = min(near, key=lambda f: abs(f - t))
            if abs(best - t) <= window_ns:
                q = fixes[best]
                pos = (q[0], q[1], q[2], q[3] if np.isfinite(q[3]) else SIM_DEFAULT_QF)
        lines.append((t - t_first + start_ns, format_lec(rs, pos)))
    return rec.site, rec.tag_id, lines


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``humantrack uwb-bridge``."""
    parser.add_argument("--server", required=True, help="server base URL, e.g. http://127.0.0.1:8000")
    parser.add_argument("--token", default=None, help="ingest token (bearer)")
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--serial", help="serial port of the DWM1001 (e.g. /dev/ttyACM0)")
    src.add_argument("--input", help="a file of shell output or a ranges CSV, or - for stdin")
    src.add_argument("--simulate", action="store_true", help="a simulated master for a simulated site")
    parser.add_argument("--tag", default=DEFAULT_TAG, help=f"tag id to post under (default {DEFAULT_TAG})")
    parser.add_argument("--baud", type=int, default=115200, help="serial baud rate (DWM1001: 115200)")
    parser.add_argument(
        "--shell-command",
        default="lec",
        help="shell command sent to start the stream on --serial (lec, les or lep)",
    )
    parser.add_argument("--site", help="site JSON: anchor positions for a ranges CSV, tag height")
    parser.add_argument("--tag-height", type=float, default=None, help="tag height (m) for multilateration")
    parser.add_argument("--no-ranges", action="store_true", help="post fixes only, not the raw ranges")
    parser.add_argument(
        "--rate", type=float, default=10.0, help="line rate (Hz) for files without timestamps"
    )
    parser.add_argument(
        "--speed", type=parse_speed, default=1.0, help="file pacing: 1 (real time), N, or max"
    )
    parser.add_argument("--duration", type=float, default=60.0, help="--simulate: seconds to simulate")
    parser.add_argument("--seed", type=int, default=1, help="--simulate: random seed")
    parser.add_argument("--spool", default=".humantrack/uwb-spool.sqlite", help="spool file (unsent batches)")
    parser.add_argument(
        "--batch-period",
        type=float,
        default=UploaderSettings.batch_period_s,
        help="seconds per posted batch (default 0.25)",
    )
    parser.add_argument(
        "--drain-timeout",
        type=float,
        default=30.0,
        help="seconds to wait at the end for the server to take what is pending",
    )
    parser.add_argument(
        "--round-window-ms",
        type=float,
        default=50.0,
        help="ranges CSV: rows of one tag this close in time form one round",
    )


def _file_lines(stream: TextIO, rate_hz: float, start_ns: int) -> Iterator[tuple[int, str]]:
    period = round(NS_PER_S / rate_hz)
    for i, line in enumerate(stream):
        yield start_ns + i * period, line


def _serial_lines(port: str, baud: int, command: str, stop: threading.Event) -> Iterator[tuple[int, str]]:
    import serial  # pyserial

    with serial.Serial(port, baud, timeout=1.0) as ser:
        ser.write(b"\r\r")  # wake the shell (the DWM1001 wants two returns)
        time.sleep(1.0)
        ser.reset_input_buffer()
        ser.write(command.encode() + b"\r")
        while not stop.is_set():
            raw = ser.readline()
            if raw:
                yield time.time_ns(), raw.decode("ascii", errors="replace")


def run(args: argparse.Namespace) -> int:
    """``humantrack uwb-bridge``: read, parse, multilaterate, post; print counters at the end."""

    from rich.console import Console

    console = Console(stderr=True, soft_wrap=True)
    site = None
    if args.site:
        from tracker.formats import read_site

        site = read_site(args.site)
    tag_height = args.tag_height if args.tag_height is not None else (site.tag_height_m if site else None)
    settings = UploaderSettings(batch_period_s=args.batch_period)
    uploader = Uploader(args.server, args.token, args.spool, settings).start()
    poster = UwbPoster(uploader, bridge_id=args.tag)
    bridge = Bridge(poster, args.tag, tag_height, send_ranges=not args.no_ranges)
    stop = threading.Event()
    try:
        if args.simulate:
            sim_site, sim_tag, lines = simulated_lines(args.seed, args.duration, time.time_ns())
            if bridge.tag_height_m is None:
                bridge.tag_height_m = sim_site.tag_height_m
            if args.tag == DEFAULT_TAG:
                bridge.tag = sim_tag
            console.print(
                f"uwb-bridge: simulated master for site {sim_site.name!r} "
                f"({len(sim_site.anchors)} anchors), tag {bridge.tag!r}, {len(lines)} rounds"
            )
            for t, line in _paced(lines, args.speed):
                bridge.feed_line(line, t)
        elif args.serial:
            for t, line in _serial_lines(args.serial, args.baud, args.shell_command, stop):
                bridge.feed_line(line, t)
        elif args.input == "-":
            for line in sys.stdin:
                bridge.feed_line(line, time.time_ns())
        else:
            path = Path(args.input)
            with open(path, newline="", errors="replace") as f:
                first = f.readline()
            if first.strip().lower().startswith("time_ns,tag,"):
                try:
                    rounds = csv_rounds(path, site, round(args.round_window_ms * 1e6))
                except ValueError as e:
                    console.print(f"uwb-bridge: {e}", markup=False)
                    return 2
                for t, (tag, (kind, val)) in _paced(((t, (tag, v)) for t, tag, v in rounds), args.speed):
                    bridge.tag = tag
                    if kind == "fix":
                        bridge.feed_round(t, (), val)
                    else:
                        bridge.feed_round(t, val, None)
            else:
                with open(path, errors="replace") as f:
                    timed = _file_lines(f, args.rate, time.time_ns())
                    for t, line in _paced(timed, args.speed):
                        bridge.feed_line(line, t)
    except KeyboardInterrupt:
        stop.set()
    finally:
        poster.flush()
        empty = uploader.close(args.drain_timeout)
    c, b, s = bridge.parser.counters, bridge.counters, uploader.stats
    console.print(
        f"uwb-bridge: lines {c.lines} parsed {c.parsed} garbled {c.garbled} ignored {c.ignored}; "
        f"fixes from master {b.master_fixes}, multilaterated {b.multilaterated}, unsolvable {b.unsolvable}; "
        f"ranges {b.ranges}; messages sent {s.sent} acknowledged {s.acknowledged} retried {s.retried} "
        f"rejected {s.rejected}; pending {uploader.pending()}"
    )
    for ex in c.garbled_examples:
        console.print(f"  garbled: {ex}")
    if not empty:
        console.print(
            f"uwb-bridge: {uploader.pending()} batches still pending in {args.spool}; "
            "run again to resend them. Last error: " + s.last_error
        )
    return 0 if empty else 1
