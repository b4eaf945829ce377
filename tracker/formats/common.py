"""What the format modules share: :class:`FormatError`, the values the phone readers return
(:class:`PhoneRecording`), and small parsing helpers that name the offending line.

Errors in a user's file raise :class:`FormatError` ("PATH:LINE: what was expected, what was found").
Floats are written in Python's shortest round-trip form, NaN as an empty field (:func:`fmt_number`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, TypeVar, overload

import numpy as np

from tracker.types import SENSORS, ImuChunk
from tracker.units import NS_PER_S

T = TypeVar("T")

#: Characters of an offending line quoted in an error message.
QUOTE_CHARS = 80
#: The phone formats :func:`tracker.formats.phone.read_phone` reads (:attr:`PhoneRecording.kind`).
PHONE_KINDS = ("sensorlogger-jsonl", "sensorlogger-csv", "getsensordata", "ilc", "oxford")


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


def quote(text: str) -> str:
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


# --------------------------------------------------------------------------------------------
# Small parsing helpers
# --------------------------------------------------------------------------------------------


Row = tuple[int, list[str]]  # (1-based line number, fields)


def column(path: str, rows: Sequence[Row], idx: int, kind: str, what: str) -> np.ndarray:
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


#: A long recording with a few broken lines (an app killed mid-write, a card's bad sector) is read
#: without them, with a note naming the first: at most this share of a stream's lines. More, and
#: the file is refused at the first one.
MAX_MALFORMED_SHARE = 0.01


def row_ok(fields: list[str], n: int, numeric: Sequence[int]) -> bool:
    """A line has at least n fields, and the fields ``numeric`` are finite numbers."""
    if len(fields) < n:
        return False
    try:
        return all(math.isfinite(float(fields[i])) for i in numeric)
    except ValueError:
        return False


def without_broken_rows(
    read: Callable[[list[Row]], T],
    rows: list[Row],
    n: int,
    numeric: Sequence[int],
    what: str,
    notes: list[str],
) -> T:
    """``read(rows)``; if it raises a FormatError, ``read`` of the rows that :func:`row_ok` keeps,
    with a note in ``notes`` (how many of what, the first one's line and message), when they are
    at most ``MAX_MALFORMED_SHARE`` of the rows; else the error, as before."""
    try:
        return read(rows)
    except FormatError as e:
        good = [r for r in rows if row_ok(r[1], n, numeric)]
        n_bad = len(rows) - len(good)
        if n_bad == 0 or n_bad > MAX_MALFORMED_SHARE * len(rows):
            raise
        notes.append(skipped_note(what, n_bad, len(rows), e))
        return read(good)


@dataclass
class UncodedLines:
    """The lines of a line-coded phone file (GetSensorData, an Indoor Location Competition trace)
    that carry no code: counted, the first one's error kept (the file may be something else
    altogether: no error is built for the others). :meth:`settle`: at most
    ``MAX_MALFORMED_SHARE`` of the file's lines are skipped with a note; more refuse the file at
    the first."""

    expected: str  # what a line should be, for the error ("a 'CODE;...' line or a '%' comment")
    count: int = 0
    first: FormatError | None = None

    def add(self, path: str, line: int, text: str) -> None:
        self.count += 1
        if self.first is None:
            self.first = FormatError(path, line, f"expected {self.expected}; found {quote(text)}")

    def settle(self, n_lines: int, what: str, notes: list[str]) -> None:
        """Raise the first one's error when there are too many, else add the note (if any)."""
        if self.first is None:
            return
        if self.count > MAX_MALFORMED_SHARE * n_lines:
            raise self.first
        notes.append(skipped_note(what, self.count, n_lines, self.first))


def skipped_note(what: str, n_bad: int, n: int, first: FormatError) -> str:
    """The note of :func:`without_broken_rows`."""
    return f"{n_bad} of {n} {what} malformed and skipped, the first at line {first.line}: {first.message}"


def require_fields(path: str, rows: Iterable[Row], n: int, expected: str, sep: str) -> None:
    for line, f in rows:
        if len(f) < n:
            raise FormatError(path, line, f"expected {expected}, found {quote(sep.join(f))}")


def sorted_chunk(sensor: str, t: np.ndarray, xyz: np.ndarray) -> tuple[ImuChunk, int, int]:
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


def read_text(path: Path) -> str:
    try:
        with open(path, encoding="utf-8", errors="replace", newline="") as f:
            return f.read()
    except FileNotFoundError:
        raise FormatError(path, None, "no such file") from None
    except IsADirectoryError:
        raise FormatError(path, None, "expected a file, found a folder") from None
    except OSError as e:
        raise FormatError(path, None, f"cannot read the file ({e.strerror})") from None


def open_out(path_or_file: str | Path | IO[str]) -> tuple[IO[str], bool]:
    if hasattr(path_or_file, "write"):
        return path_or_file, False  # type: ignore[return-value]
    return open(path_or_file, "w", encoding="utf-8", newline=""), True  # type: ignore[arg-type]


def fmt_number(v: float) -> str:
    """Shortest round-trip text of a float; NaN as an empty field."""
    v = float(v)
    return "" if math.isnan(v) else repr(v)


def collect_streams(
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
        chunk, d, b = sorted_chunk(sensor, np.asarray(t, np.int64), xyz)
        chunks[sensor] = chunk
        dups += d
        back += b
    return chunks, dups, back, tuple(uncal)
