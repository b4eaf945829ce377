"""Helpers the report's sections share: JSON cleaning, error statistics, path errors, time spans."""

from __future__ import annotations

import base64
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from server.reports.model import ReportInput
from tracker import accuracy
from tracker.types import UNKNOWN, TrackerEvent
from tracker.units import NS_PER_S as NS

#: Nanoseconds per second.


def _clean(v: Any) -> Any:
    """JSON-ready copy: numpy to Python, NaN/inf to None, tuples to lists."""
    if isinstance(v, Mapping):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_clean(x) for x in v]
    if isinstance(v, np.ndarray):
        return _clean(v.tolist())
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, float | np.floating):
        f = float(v)
        return f if math.isfinite(f) else None
    return v


def _float(v: Any) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _b64(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def _stats(errors: NDArray[np.float64]) -> dict[str, Any]:
    """tracker.accuracy.error_stats as a plain dict."""
    return accuracy.error_stats(np.asarray(errors, dtype=float)).as_dict()


def _span(data: ReportInput) -> tuple[int | None, int | None]:
    """(start, end) epoch ns of the session: the metadata if given, else the data's extent."""
    times: list[int] = []
    for v in data.variants:
        for tr in v.tracks.values():
            if len(tr):
                times += [int(tr.t_ns[0]), int(tr.t_ns[-1])]
        if v.events:
            times += [int(v.events[0].t_ns), int(v.events[-1].t_ns)]
    for t in data.quality.imu_times.values():
        if len(t):
            times += [int(t[0]), int(t[-1])]
    start = data.meta.start_ns if data.meta.start_ns is not None else (min(times) if times else None)
    if data.meta.duration_s is not None and start is not None:
        end = start + int(round(data.meta.duration_s * NS))
    else:
        end = max(times) if times else None
    return start, end


def _secs(t_ns: NDArray[np.int64] | Sequence[int], t0: int) -> NDArray[np.float64]:
    return (np.asarray(t_ns, dtype=np.int64) - t0) / NS


def _path_length(xy: NDArray[np.float64]) -> float:
    return float(np.sum(np.hypot(*np.diff(xy, axis=0).T))) if len(xy) > 1 else 0.0


def activity_intervals(events: Sequence[TrackerEvent], start: int, end: int) -> list[tuple[int, int, str]]:
    """Detected activity as (t0_ns, t1_ns, label) intervals over [start, end] from 'activity' events;
    'unknown' before the first decision."""
    changes = [(int(e.t_ns), str(e.value)) for e in events if e.event == "activity"]
    out: list[tuple[int, int, str]] = []
    t, label = start, UNKNOWN
    for tc, lc in changes:
        tc = min(max(tc, start), end)
        if tc > t:
            out.append((t, tc, label))
        t, label = tc, lc
    if end > t:
        out.append((t, end, label))
    merged: list[tuple[int, int, str]] = []
    for iv in out:
        if merged and merged[-1][2] == iv[2] and merged[-1][1] == iv[0]:
            merged[-1] = (merged[-1][0], iv[1], iv[2])
        else:
            merged.append(iv)
    return merged


def stable_since(
    t_ns: NDArray[np.int64], v: NDArray[np.float64], rel_tol: float, abs_tol: float
) -> int | None:
    """First time from which every later value stays within ``abs_tol + rel_tol·|final|`` of the final value.

    None for fewer than two values (nothing to judge stability from).
    """
    v = np.asarray(v, dtype=float)
    ok = np.isfinite(v)
    t, v = np.asarray(t_ns)[ok], v[ok]
    if len(v) < 2:
        return None
    band = abs_tol + rel_tol * abs(v[-1])
    outside = np.flatnonzero(np.abs(v - v[-1]) > band)
    return int(t[0] if not len(outside) else t[min(outside[-1] + 1, len(t) - 1)])


def _event_series(events: Sequence[TrackerEvent], name: str) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Numeric values of one event kind (values that do not parse as a number are skipped)."""
    pairs = [(int(e.t_ns), _float(e.value)) for e in events if e.event == name]
    pairs = [(t, v) for t, v in pairs if v is not None]
    return np.array([t for t, _ in pairs], dtype=np.int64), np.array([v for _, v in pairs], dtype=float)


def _magcal_fit(st: Mapping[str, Any]) -> tuple[NDArray[np.float64], NDArray[np.float64], float] | None:
    """(center (2,), matrix (2, 2), radius) of a magcal state, or None when no usable fit is in it."""
    try:
        center = np.asarray(st.get("center"), dtype=float).reshape(2)
        matrix = np.asarray(st.get("matrix"), dtype=float).reshape(2, 2)
        radius = float(st.get("radius"))  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    ok = np.all(np.isfinite(center)) and np.all(np.isfinite(matrix)) and np.isfinite(radius) and radius > 0
    if not ok or abs(np.linalg.det(matrix)) < np.finfo(float).eps:
        return None
    return center, matrix, radius
