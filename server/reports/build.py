"""Build a session report (the paper's Section V for one session) from plain values.

``build_report(data: ReportInput) -> Report``: pure and deterministic (no store, no clock, no network).
``Report.json`` holds every number; ``Report.html`` is one self-contained page (figures inline as
base64 PNG, CSS inline, no external URL) rendered from the same numbers.

The error numbers come from :mod:`tracker.metrics` and are not recomputed here; this module decides
*what* is compared with what (which source, which reference, which instants) and lays it out.

Two ways of scoring a track (issue 2): the paper's *path error* (distance from each estimate to the
reference path, regardless of time; Tables III–IV) and the *timed error* (distance to where the person
truly was at the estimate's time), which needs a timed reference track.
"""

from __future__ import annotations

import base64
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import jinja2
import numpy as np
from numpy.typing import NDArray

from server.reports import figures
from server.reports.figures import FigureSettings
from server.reports.model import SOURCES, ReportInput, Track, VariantData
from tracker import metrics
from tracker.types import MOTION, STILL, UNKNOWN, TrackerEvent

NS = 1_000_000_000
TEMPLATES = Path(__file__).parent / "templates"
#: Version of the JSON layout; bump when a key changes meaning.
REPORT_VERSION = 1


@dataclass(frozen=True)
class ReportSettings:
    """Every threshold the report uses, named.

    stop_speed_mps / stop_min_s: the reference track is "stopped" where its speed stays below
        stop_speed_mps for at least stop_min_s (ISO/IEC 18305 evaluates the error at such stops).
    activity_eval_s: the confusion matrix compares true and detected activity every activity_eval_s.
    uwb_gap_s: an interval between UWB fixes longer than this is a gap.
    imu_gap_factor: an interval between phone samples longer than imu_gap_factor × the median is a gap.
    nlos_bias_m: an anchor whose median range residual exceeds this is suspected non-line-of-sight.
    point_max_dt_s: at a timed reference point (a stop, the end), the estimate nearest in time counts
        only if it lies within this many seconds.
    polyline_budget: estimates × path segments per call of the path-distance metric (bounds memory).
    path_tolerance_m: the reference path is simplified (Douglas–Peucker) to this before path errors
        are computed; every path error is within this of the exact one.
    residual_max_dt_s: a range is compared with the track only if an estimate lies within this time.
    beta_rel_tol, l_rel_tol: β / l count as stable once they stay within this fraction of their final value.
    gyro_bias_abs_tol (rad/s), acc_bias_abs_tol (m/s²): the same for the biases, as absolute bands.
    """

    stop_speed_mps: float = 0.1
    stop_min_s: float = 2.0
    activity_eval_s: float = 0.5
    uwb_gap_s: float = 1.0
    imu_gap_factor: float = 5.0
    point_max_dt_s: float = 1.0
    polyline_budget: int = 4_000_000
    path_tolerance_m: float = 1e-4
    nlos_bias_m: float = 0.3
    residual_max_dt_s: float = 0.5
    beta_rel_tol: float = 0.05
    l_rel_tol: float = 0.10
    gyro_bias_abs_tol: float = 0.002
    acc_bias_abs_tol: float = 0.02
    figures: FigureSettings = field(default_factory=FigureSettings)


@dataclass(frozen=True)
class Report:
    """A built report: ``html`` (one self-contained page) and ``json`` (the same numbers, JSON-ready)."""

    html: str
    json: dict[str, Any]

    def json_text(self, indent: int | None = 2) -> str:
        """The JSON as text (NaN and infinities already replaced by null)."""
        return json.dumps(self.json, indent=indent, allow_nan=False)


# --------------------------------------------------------------------------------------------- helpers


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
    """tracker.metrics.error_stats as a plain dict."""
    return metrics.error_stats(np.asarray(errors, dtype=float)).as_dict()


def simplify_path(v: NDArray[np.float64], tol_m: float) -> NDArray[np.float64]:
    """Douglas–Peucker: the fewest vertices of ``v`` (M, 2) such that every dropped vertex lies within
    ``tol_m`` of the kept segment that replaces it.

    Distances are to the segment (clamped), not its line, so a path that turns back on itself keeps
    its turning point. As the distance to a segment is convex, the whole original path then lies within
    ``tol_m`` of the simplified one, and any point's distance to the path changes by at most ``tol_m``.
    """
    v = np.asarray(v, dtype=float).reshape(-1, 2)
    if len(v) < 3:
        return v
    keep = np.zeros(len(v), dtype=bool)
    keep[0] = keep[-1] = True
    stack = [(0, len(v) - 1)]
    while stack:
        i, j = stack.pop()
        if j <= i + 1:
            continue
        a, ab = v[i], v[j] - v[i]
        pts = v[i + 1 : j] - a
        len2 = float(ab @ ab)
        s = np.clip(pts @ ab / len2, 0.0, 1.0) if len2 > 0 else np.zeros(len(pts))
        d = np.hypot(*(pts - s[:, None] * ab).T)
        k = int(np.argmax(d))
        if d[k] > tol_m:
            keep[i + 1 + k] = True
            stack += [(i, i + 1 + k), (i + 1 + k, j)]
    return v[keep]


def path_errors(
    xy: NDArray[np.float64], path: NDArray[np.float64], tol_m: float, budget: int
) -> NDArray[np.float64]:
    """tracker.metrics.distance_to_polyline against the path simplified to ``tol_m`` (a 100 Hz
    reference track has a vertex every centimetre), in chunks of estimates so that memory stays
    bounded (budget: estimates × segments per call). Each distance is within ``tol_m`` of the exact one.
    """
    v = simplify_path(path, tol_m)
    p = np.asarray(xy, dtype=float).reshape(-1, 2)
    step = max(1, budget // max(1, len(v)))
    parts = [metrics.distance_to_polyline(p[i : i + step], v) for i in range(0, len(p), step)]
    return np.concatenate(parts) if parts else np.zeros(0)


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


# --------------------------------------------------------------------------------------------- sections


def summary(v: VariantData, start: int | None, end: int | None, data: ReportInput) -> dict[str, Any]:
    """Distance, steps, time standing and moving, data received and rejected."""
    fused = v.track("fused")
    lengths = np.array([s.length_m for s in v.steps], dtype=float)
    out: dict[str, Any] = {
        "steps": len(v.steps),
        "distance_steps_m": float(np.nansum(lengths)) if len(lengths) else 0.0,
        "distance_fused_m": _path_length(fused.xy),
        "poses": {s: len(v.track(s)) for s in SOURCES},
        "counters": dict(v.counters),
        "settings": dict(v.settings),
        "note": v.note,
    }
    time_by = {STILL: 0.0, MOTION: 0.0, UNKNOWN: 0.0}
    if start is not None and end is not None:
        for t0, t1, label in activity_intervals(v.events, start, end):
            time_by[label if label in time_by else UNKNOWN] += (t1 - t0) / NS
    out["time_still_s"] = time_by[STILL]
    out["time_motion_s"] = time_by[MOTION]
    out["time_unknown_s"] = time_by[UNKNOWN]
    c = v.counters
    out["received"] = {
        # every sample of every phone sensor as stored (the tracker's imu_samples counts one stream)
        "imu_samples": sum(len(t) for t in data.quality.imu_times.values())
        if data.quality.imu_times
        else int(c.get("imu_samples", 0)),
        "uwb_fixes": int(
            c.get("uwb_fixes", 0 if data.quality.uwb_fix_times is None else len(data.quality.uwb_fix_times))
        ),
        "uwb_ranges": int(
            c.get("uwb_ranges", 0 if data.quality.ranges is None else len(data.quality.ranges))
        ),
    }
    out["rejected"] = {
        "imu_dropped_nonfinite": int(c.get("imu_dropped_nonfinite", 0)),
        "uwb_gated": int(c.get("uwb_gated", sum(1 for e in v.events if e.event == "uwb_gated"))),
        "mag_rejected": int(c.get("mag_rejected", 0)),
    }
    return out


def _stops(
    data: ReportInput, rs: ReportSettings
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.int64], str]:
    """Where the person stood still: (t_ns (K,), true xy (K, 2), window_ns (K,), how found).

    A timed track: the middle of each stretch slower than stop_speed_mps lasting stop_min_s or more;
    the window is half the stop plus point_max_dt_s, since any estimate made during the stop estimates
    the same place (a tracker that emits poses at steps only has its last one at the stop's start).
    Timed points: every point (marks the person stood on), window point_max_dt_s.
    """
    ref = data.reference
    pad = int(rs.point_max_dt_s * NS)
    none = (np.zeros(0, dtype=np.int64), np.zeros((0, 2)), np.zeros(0, dtype=np.int64), "none")
    if ref is None or ref.t_ns is None:
        return none
    if ref.kind == "points":
        return ref.t_ns, ref.xy, np.full(len(ref.t_ns), pad, dtype=np.int64), "reference points"
    t, xy = ref.t_ns, ref.xy
    if len(t) < 2:
        return none
    speed = np.hypot(*np.diff(xy, axis=0).T) / (np.diff(t) / NS)
    slow = np.concatenate([speed < rs.stop_speed_mps, [False]])
    out_t: list[int] = []
    out_xy: list[NDArray[np.float64]] = []
    out_w: list[int] = []
    i = 0
    while i < len(slow):
        if not slow[i]:
            i += 1
            continue
        j = i
        while j < len(slow) and slow[j]:
            j += 1
        # samples i..j are stationary (the sample j ends the last slow interval)
        j_end = min(j, len(t) - 1)
        if (t[j_end] - t[i]) / NS >= rs.stop_min_s:
            mid = (i + j_end) // 2
            out_t.append(int(t[mid]))
            out_xy.append(xy[mid])
            out_w.append(int(max(t[mid] - t[i], t[j_end] - t[mid])) + pad)
        i = j + 1
    return (
        np.array(out_t, dtype=np.int64),
        np.array(out_xy, dtype=float).reshape(-1, 2),
        np.array(out_w, dtype=np.int64),
        f"reference track slower than {rs.stop_speed_mps} m/s for {rs.stop_min_s} s or more; "
        f"the estimate nearest the middle of the stop, made during it (± {rs.point_max_dt_s} s)",
    )


def accuracy(v: VariantData, data: ReportInput, rs: ReportSettings, t0: int) -> dict[str, Any]:
    """Errors of the three tracks against the reference (Tables III–IV, Fig. 5, ISO/IEC 18305)."""
    ref = data.reference
    if ref is None:
        return {"available": False, "missing": "no reference set for this session: no error figures"}
    out: dict[str, Any] = {
        "available": True,
        "reference": {"kind": ref.kind, "label": ref.label, "points": len(ref.xy)},
        "path": {},
        "timed": {},
        "series": {},
        "missing_sources": [],
    }
    max_dt = int(rs.point_max_dt_s * NS)
    stop_t, stop_xy, stop_w, stops_how = _stops(data, rs)
    out["stops_found_by"] = stops_how
    out["at_stops"] = {}
    out["at_end"] = {}
    for source in SOURCES:
        tr = v.track(source)
        if not len(tr):
            out["missing_sources"].append(source)
            continue
        if ref.kind in ("polyline", "track"):
            path_err = path_errors(tr.xy, ref.xy, rs.path_tolerance_m, rs.polyline_budget)
            out["path"][source] = _stats(path_err)
            out["series"][source] = {
                "t_s": _secs(tr.t_ns, t0),
                "path_error_m": np.asarray(path_err, dtype=float),
            }
        if ref.kind == "track":
            timed = metrics.error_vs_time(tr.t_ns, tr.xy, ref.t_ns, ref.xy)
            out["timed"][source] = _stats(timed)
            out["series"][source]["timed_error_m"] = np.asarray(timed, dtype=float)
        if ref.kind == "points":
            at = np.asarray(metrics.errors_at_points(tr.t_ns, tr.xy, ref.t_ns, ref.xy, max_dt), dtype=float)
            out["timed"][source] = _stats(at)
            out["series"][source] = {"t_s": _secs(ref.t_ns, t0), "point_error_m": at}
        if len(stop_t):
            e = np.array(
                [
                    metrics.errors_at_points(
                        tr.t_ns, tr.xy, stop_t[k : k + 1], stop_xy[k : k + 1], int(stop_w[k])
                    )[0]
                    for k in range(len(stop_t))
                ],
                dtype=float,
            )
            found = e[np.isfinite(e)]
            out["at_stops"][source] = {
                "t_s": _secs(stop_t, t0),
                "error_m": e,
                "mean_m": float(found.mean()) if len(found) else None,
                "with_estimate": len(found),
            }
        out["at_end"][source] = _end_error(tr, ref, max_dt)
    return out


def _end_error(tr: Track, ref: Any, max_dt: int) -> dict[str, Any]:
    """Error of the track's last estimate: against the reference at that time (timed references) or
    against the path (a polyline)."""
    last_xy = tr.xy[-1:]
    if ref.kind == "polyline":
        e = float(np.asarray(metrics.distance_to_polyline(last_xy, ref.xy))[0])
        return {"error_m": e, "against": "distance of the last estimate to the reference path"}
    if ref.kind == "track":
        e = float(np.asarray(metrics.error_vs_time(tr.t_ns[-1:], last_xy, ref.t_ns, ref.xy))[0])
        return {"error_m": e, "against": "true position at the time of the last estimate"}
    e = float(np.asarray(metrics.errors_at_points(tr.t_ns, tr.xy, ref.t_ns[-1:], ref.xy[-1:], max_dt))[0])
    return {"error_m": e, "against": "the last reference point, at its time"}


def activity(v: VariantData, data: ReportInput, rs: ReportSettings, start: int, end: int) -> dict[str, Any]:
    """Timeline of standing and moving; with labels, the confusion matrix (Tables I–II), motion positive."""
    intervals = activity_intervals(v.events, start, end)
    out: dict[str, Any] = {
        "intervals": [(_secs([a], start)[0], _secs([b], start)[0], lab) for a, b, lab in intervals]
    }
    out["label_intervals"] = []
    if data.labels is None:
        out["confusion"] = None
        out["missing"] = "no activity labels for this session: no confusion matrix"
        return out
    step = int(rs.activity_eval_s * NS)
    t = np.arange(start, end, step, dtype=np.int64)
    det_t = np.array([a for a, _, _ in intervals], dtype=np.int64)
    det_l = tuple(lab for _, _, lab in intervals)
    detected = metrics.labels_at(t, det_t, det_l)
    truth = metrics.labels_at(t, data.labels.t_ns, data.labels.labels)
    conf = metrics.activity_confusion(detected, truth, positive=MOTION, ignore=(UNKNOWN,))
    out["confusion"] = conf.as_dict()
    out["evaluated_every_s"] = rs.activity_eval_s
    out["instants_evaluated"] = conf.n
    out["instants_skipped_unknown"] = len(t) - conf.n
    lab_t = list(data.labels.t_ns) + [end]
    out["label_intervals"] = [
        (_secs([max(a, start)], start)[0], _secs([min(b, end)], start)[0], lab)
        for a, b, lab in zip(lab_t[:-1], lab_t[1:], data.labels.labels, strict=True)
        if b > start and a < end
    ]
    return out


def learning(v: VariantData, rs: ReportSettings, t0: int) -> dict[str, Any]:
    """β, step length, samples per step l, biases, magnetometer calibration; when each became stable."""
    out: dict[str, Any] = {}
    tb, beta = _event_series(v.events, "beta")
    tl, ell = _event_series(v.events, "samples_per_step")
    tg, gyro = _event_series(v.events, "gyro_bias")
    ta, acc = _event_series(v.events, "acc_bias")
    steps_t = np.array([s.t_end_ns for s in v.steps], dtype=np.int64)
    lengths = np.array([s.length_m for s in v.steps], dtype=float)
    samples = np.array([s.samples for s in v.steps], dtype=float)

    def series(
        name: str, t: NDArray[np.int64], val: NDArray[np.float64], stable: int | None, unit: str
    ) -> None:
        out[name] = {
            "t_s": _secs(t, t0),
            "value": val,
            "unit": unit,
            "final": float(val[-1]) if len(val) else None,
            "updates": len(val),
            "stable_since_s": None if stable is None else float((stable - t0) / NS),
        }

    series("beta", tb, beta, stable_since(tb, beta, rs.beta_rel_tol, 0.0), "")
    series("samples_per_step", tl, ell, stable_since(tl, ell, rs.l_rel_tol, 0.0), "samples")
    series("gyro_bias", tg, gyro, stable_since(tg, gyro, 0.0, rs.gyro_bias_abs_tol), "rad/s")
    series("acc_bias", ta, acc, stable_since(ta, acc, 0.0, rs.acc_bias_abs_tol), "m/s²")
    series("step_length", steps_t, lengths, None, "m")
    out["step_length"]["mean"] = float(np.nanmean(lengths)) if len(lengths) else None
    out["step_samples"] = {"t_s": _secs(steps_t, t0), "value": samples}
    mag_events = [(int(e.t_ns), str(e.value)) for e in v.events if e.event == "magcal"]
    stable_t = None
    for t, val in mag_events:
        if val == "stable" and stable_t is None:
            stable_t = t
        elif val == "lost":
            stable_t = None
    shift_t, shift = _event_series(v.events, "mag_shift")
    mc: dict[str, Any] = {
        "events": [((t - t0) / NS, val) for t, val in mag_events],
        "stable_since_s": None if stable_t is None else (stable_t - t0) / NS,
        "shift_rad": float(shift[-1]) if len(shift) else None,
        "state": None,
    }
    st = v.magcal_state
    if st is not None:
        fit = _magcal_fit(st)
        mc["state"] = {
            "fitted": fit is not None,
            "center_uT": None if fit is None else fit[0],
            "matrix": None if fit is None else fit[1],
            "radius_uT": _float(st.get("radius")),
            "stable": bool(st.get("stable", False)),
            "samples": len(st.get("samples") or []),
        }
    out["magcal"] = mc
    hd = [(int(e.t_ns), _float(e.value)) for e in v.events if e.event == "heading_init"]
    out["heading_init_s"] = (hd[0][0] - t0) / NS if hd else None
    return out


def _intervals_stats(t_ns: NDArray[np.int64], gap_s: float) -> dict[str, Any]:
    """Rate and gaps of one stream of sample times."""
    n = len(t_ns)
    if n < 2:
        return {"count": n, "rate_hz": None, "median_interval_s": None, "gaps": 0, "longest_gap_s": None}
    dt = np.diff(t_ns) / NS
    span = (t_ns[-1] - t_ns[0]) / NS
    gaps = dt[dt > gap_s]
    med = float(np.median(dt))
    return {
        "count": n,
        "span_s": span,
        "rate_hz": (n - 1) / span if span > 0 else None,
        "median_interval_s": med,
        "median_rate_hz": 1.0 / med if med > 0 else None,
        "jitter_s": float(np.std(dt)),
        "gap_threshold_s": gap_s,
        "gaps": len(gaps),
        "gap_time_s": float(gaps.sum()),
        "longest_gap_s": float(dt.max()),
    }


def data_quality(data: ReportInput, v: VariantData, rs: ReportSettings, t0: int) -> dict[str, Any]:
    """UWB update rate and gaps, anchors seen, NLOS suspicion; phone sample rate and gaps."""
    q = data.quality
    out: dict[str, Any] = {"phone": {}, "uwb": None, "anchors": None, "nlos": None, "missing": []}
    for sensor, t in sorted(q.imu_times.items()):
        if len(t) < 2:
            out["phone"][sensor] = _intervals_stats(t, math.inf)
            continue
        med = float(np.median(np.diff(t))) / NS
        out["phone"][sensor] = _intervals_stats(t, rs.imu_gap_factor * med)
    if not q.imu_times:
        out["missing"].append("no phone samples in this session")
    out["logger_gaps"] = [
        {"t_s": (t - t0) / NS, "seconds": sec, "reason": reason} for t, sec, reason in q.logger_gaps
    ]
    if q.uwb_fix_times is None or not len(q.uwb_fix_times):
        out["missing"].append("no UWB fixes in this session: UWB rate, gaps and UWB-only track unavailable")
    else:
        out["uwb"] = _intervals_stats(q.uwb_fix_times, rs.uwb_gap_s)
    gated_t, gated_d2 = _event_series(v.events, "uwb_gated")
    fixes = int(v.counters.get("uwb_fixes", 0 if q.uwb_fix_times is None else len(q.uwb_fix_times)))
    nlos: dict[str, Any] = {
        "gated_fixes": int(v.counters.get("uwb_gated", len(gated_t))),
        "gated_fraction": (int(v.counters.get("uwb_gated", len(gated_t))) / fixes) if fixes else None,
        "gated_t_s": _secs(gated_t, t0),
        "gated_d2": gated_d2,
        "residuals": None,
    }
    if q.ranges is None or not len(q.ranges):
        out["missing"].append(
            "no raw UWB ranges (the master sent fixes only): anchors seen and range residuals unavailable"
        )
    else:
        ids, counts = np.unique(np.asarray(q.ranges.anchor), return_counts=True)
        known = {a.id for a in data.site.anchors} if data.site is not None else set()
        out["anchors"] = {
            "seen": {str(i): int(c) for i, c in zip(ids, counts, strict=True)},
            "never_seen": sorted(known - {str(i) for i in ids}),
            "unknown_ids": sorted({str(i) for i in ids} - known) if known else [],
        }
        nlos["residuals"] = _range_residuals(data, v, rs)
    out["nlos"] = nlos
    return out


def _range_residuals(data: ReportInput, v: VariantData, rs: ReportSettings) -> dict[str, Any] | None:
    """Measured range − range expected from a position estimate, per anchor (NLOS adds a positive bias).

    Positions: the reference track if there is one, else the fused track. Ranges carry the UWB master
    clock, tracks the phone clock: the offset is the median difference between the variant's UWB poses
    (mapped into the phone clock by the tracker) and the raw fix times, when both exist.
    """
    q = data.quality
    r = q.ranges
    if r is None or data.site is None:
        return None
    if data.reference is not None and data.reference.kind == "track":
        pos_t, pos_xy, against = data.reference.t_ns, data.reference.xy, "reference track"
    else:
        fused = v.track("fused")
        pos_t, pos_xy, against = fused.t_ns, fused.xy, "fused track"
    if len(pos_t) < 2:
        return None
    uwb = v.track("uwb")
    offset = 0
    if q.uwb_fix_times is not None and len(uwb) and len(uwb) == len(q.uwb_fix_times):
        offset = int(np.median(uwb.t_ns - q.uwb_fix_times))
    t = r.t_ns + offset
    idx = np.clip(np.searchsorted(pos_t, t), 1, len(pos_t) - 1)
    near = np.minimum(np.abs(pos_t[idx] - t), np.abs(pos_t[idx - 1] - t)) <= rs.residual_max_dt_s * NS
    px = np.interp(t, pos_t, pos_xy[:, 0])
    py = np.interp(t, pos_t, pos_xy[:, 1])
    anchors = data.site.anchor_xyz()
    per: dict[str, NDArray[np.float64]] = {}
    for aid in sorted(set(r.anchor)):
        if aid not in anchors:
            continue
        m = np.array([a == aid for a in r.anchor]) & near
        a = anchors[aid]
        expected = np.sqrt((px[m] - a[0]) ** 2 + (py[m] - a[1]) ** 2 + (data.site.tag_height_m - a[2]) ** 2)
        per[aid] = r.range_m[m] - expected
    return {
        "against": against,
        "per_anchor": {
            aid: {
                "n": len(res),
                "median_m": float(np.median(res)) if len(res) else None,
                "p95_abs_m": float(np.percentile(np.abs(res), 95)) if len(res) else None,
                "suspect_nlos": bool(len(res) and np.median(res) > rs.nlos_bias_m),
            }
            for aid, res in per.items()
        },
        "_values": per,
    }


# --------------------------------------------------------------------------------------------- figures


def _figures(
    data: ReportInput, sections: dict[str, Any], rs: ReportSettings, start: int, end: int
) -> dict[str, str]:
    fs = rs.figures
    v = data.variants[0]
    ref = data.reference
    figs: dict[str, str] = {}
    tracks = {s: v.track(s).xy for s in SOURCES}
    start_xy = None
    for s in ("fused", "uwb", "pdr"):
        if len(v.track(s)):
            start_xy = (float(v.track(s).x[0]), float(v.track(s).y[0]))
            break
    figs["trajectory"] = _b64(
        figures.trajectory(
            data.site,
            tracks,
            None if ref is None else ref.xy,
            ref is not None and ref.kind != "points",
            start_xy,
            fs,
        )
    )
    acc = sections["variants"][0]["accuracy"]
    if acc.get("available") and acc["series"]:
        key = (
            "timed_error_m"
            if ref is not None and ref.kind == "track"
            else ("point_error_m" if ref is not None and ref.kind == "points" else "path_error_m")
        )
        series = {s: (d["t_s"], d[key]) for s, d in acc["series"].items() if key in d}
        figs["error_vs_time"] = _b64(figures.error_vs_time(series, fs))
        figs["error_cdf"] = _b64(figures.error_cdf({s: e for s, (_, e) in series.items()}, fs))
    act = sections["variants"][0]["activity"]
    rows = [("detected", act["intervals"])]
    if act.get("label_intervals"):
        rows.insert(0, ("true", act["label_intervals"]))
    figs["activity"] = _b64(figures.activity_timeline(rows, (end - start) / NS, fs))
    lr = sections["variants"][0]["learning"]
    panels = []
    for key, title, ylabel in (
        ("beta", "β (Eq. 5)", "β"),
        ("step_length", "step length (Eq. 4)", "m"),
        ("samples_per_step", "samples per step l", "samples"),
        ("gyro_bias", "gyroscope bias (Eq. 3)", "rad/s"),
        ("acc_bias", "accelerometer bias", "m/s²"),
    ):
        d = lr[key]
        if d["updates"]:
            panels.append((title, ylabel, [(key, d["t_s"], d["value"])], d["stable_since_s"]))
    if panels:
        figs["learning"] = _b64(figures.learning(panels, fs))
    st = v.magcal_state
    if st is not None and st.get("samples"):
        raw = np.asarray(st["samples"], dtype=float).reshape(-1, 2)
        fit = _magcal_fit(st)
        if fit is None:  # readings collected, no ellipse fitted yet: show the readings alone
            figs["magcal"] = _b64(figures.magcal_ellipse(raw, None, None, None, fs))
        else:
            center, matrix, radius = fit
            corrected = (raw - center) @ matrix.T  # h_cal = C (h_raw − center)
            ang = np.linspace(0, 2 * np.pi, 200)
            circle = radius * np.column_stack([np.cos(ang), np.sin(ang)])
            ellipse = center + circle @ np.linalg.inv(matrix).T  # h_raw = center + C⁻¹ h_cal
            figs["magcal"] = _b64(figures.magcal_ellipse(raw, corrected, ellipse, circle, fs))
    dq = sections["data_quality"]
    intervals = {s: np.diff(t) / NS for s, t in data.quality.imu_times.items() if len(t) > 1}
    if data.quality.uwb_fix_times is not None and len(data.quality.uwb_fix_times) > 1:
        intervals["uwb fixes"] = np.diff(data.quality.uwb_fix_times) / NS
    if intervals:
        figs["intervals"] = _b64(figures.intervals_histogram(intervals, fs))
    res = (dq.get("nlos") or {}).get("residuals")
    if res and res["_values"]:
        figs["residuals"] = _b64(figures.range_residuals(res["_values"], fs))
    if len(data.variants) > 1:
        vt = {f"{w.name}": w.track("fused").xy for w in data.variants}
        figs["variants"] = _b64(_variants_figure(data, vt, fs))
        cdf = {}
        for w, sec in zip(data.variants, sections["variants"], strict=True):
            a = sec["accuracy"]
            if a.get("available") and "fused" in a["series"]:
                d = a["series"]["fused"]
                key = next((k for k in ("timed_error_m", "path_error_m", "point_error_m") if k in d), None)
                if key:
                    cdf[w.name] = d[key]
        if cdf:
            figs["variants_cdf"] = _b64(
                figures.error_cdf(cdf, fs, colours={n: f"C{i}" for i, n in enumerate(cdf)})
            )
    return figs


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


def _variants_figure(
    data: ReportInput, tracks: Mapping[str, NDArray[np.float64]], fs: FigureSettings
) -> bytes:
    """Fused tracks of every variant on the site plan."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=fs.square, layout="constrained")
    if data.site is not None:
        ax.plot(
            [a.x for a in data.site.anchors],
            [a.y for a in data.site.anchors],
            "D",
            color="black",
            markerfacecolor="gold",
            label="anchor",
        )
    if data.reference is not None and data.reference.kind != "points":
        ax.plot(
            data.reference.xy[:, 0], data.reference.xy[:, 1], "-", color="black", lw=1.5, label="reference"
        )
    for i, (name, xy) in enumerate(tracks.items()):
        if len(xy):
            ax.plot(xy[:, 0], xy[:, 1], "-", color=f"C{i}", lw=1.2, label=f"fused: {name}")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return figures._png(fig, fs)


# --------------------------------------------------------------------------------------------- build


def _iso(t_ns: int | None) -> str | None:
    if t_ns is None:
        return None
    return datetime.fromtimestamp(t_ns / NS, tz=UTC).isoformat(timespec="seconds")


def _strip_private(d: Any) -> Any:
    """Drop keys starting with '_' (raw arrays kept only for figures)."""
    if isinstance(d, Mapping):
        return {k: _strip_private(x) for k, x in d.items() if not str(k).startswith("_")}
    if isinstance(d, list):
        return [_strip_private(x) for x in d]
    return d


def _compute(data: ReportInput, rs: ReportSettings) -> tuple[dict[str, Any], dict[str, Any], int, int]:
    """(JSON document, raw sections for the figures, start ns, end ns)."""
    if not data.variants:
        raise ValueError("a report needs at least one variant (the session's tracker output)")
    start_or_none, end_or_none = _span(data)
    missing: list[str] = []
    if start_or_none is None or end_or_none is None:
        start = end = 0
        missing.append("no data at all in this session")
    else:
        start, end = start_or_none, end_or_none
    t0 = start
    variants = []
    for v in data.variants:
        sec = {
            "name": v.name,
            "summary": summary(v, start, end, data),
            "accuracy": accuracy(v, data, rs, t0),
            "activity": activity(v, data, rs, start, max(end, start + 1)),
            "learning": learning(v, rs, t0),
        }
        variants.append(sec)
    sections: dict[str, Any] = {
        "variants": variants,
        "data_quality": data_quality(data, data.variants[0], rs, t0),
    }
    main = variants[0]
    if data.reference is None:
        missing.append(main["accuracy"]["missing"])
    if data.labels is None:
        missing.append(main["activity"]["missing"])
    missing += sections["data_quality"]["missing"]
    for s in main["accuracy"].get("missing_sources", []):
        missing.append(f"no {s} track in this session: its errors are not shown")
    if data.reference is None:
        missing += [f"no {s} track in this session" for s in SOURCES if not len(data.variants[0].track(s))]
    if data.site is None:
        missing.append("no site (anchors, racks) known: the plan shows the tracks only")
    if data.variants[0].magcal_state is None:
        missing.append("the magnetometer was never calibrated (no calibration ellipse)")
    if not data.variants[0].steps:
        missing.append("no steps detected")
    m = data.meta
    doc: dict[str, Any] = {
        "report_version": REPORT_VERSION,
        "session": {
            "id": m.session_id,
            "person": m.person,
            "device": m.device,
            "tag": m.tag,
            "start_ns": start,
            "start_utc": _iso(start),
            "duration_s": (end - start) / NS,
        },
        "site": None
        if data.site is None
        else {
            "name": data.site.name,
            "anchors": len(data.site.anchors),
            "racks": len(data.site.racks),
        },
        "missing": missing,
        "variants": _strip_private(variants),
        "data_quality": _strip_private(sections["data_quality"]),
        "settings": asdict(rs),
    }
    return _clean(doc), sections, start, end


def report_json(data: ReportInput, settings: ReportSettings | None = None) -> dict[str, Any]:
    """Only the numbers (what ``build_report(data).json`` holds), without drawing any figure."""
    return _compute(data, settings or ReportSettings())[0]


def build_report(data: ReportInput, settings: ReportSettings | None = None) -> Report:
    """The report of one session: every number in ``.json``, the page in ``.html``.

    A session without UWB, without a reference, without labels or without any track still gets a
    report; ``json["missing"]`` and the page say what could not be computed and why.
    """
    rs = settings or ReportSettings()
    doc, sections, start, end = _compute(data, rs)
    figs = _figures(data, sections, rs, start, end) if start != end else {}
    html = _render(doc, figs)
    return Report(html=html, json=doc)


def _fmt(v: Any, digits: int = 2) -> str:
    """A number for the page: fixed digits, '—' for missing."""
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return f"{v:,}"
    if isinstance(v, float):
        out = f"{v:.{digits}f}"
        return out[1:] if out.startswith("-") and float(out) == 0 else out  # no "-0.00"
    return str(v)


def _pct(v: Any) -> str:
    return "—" if v is None else f"{100 * float(v):.1f} %"


_ENV = jinja2.Environment(
    loader=jinja2.FileSystemLoader(TEMPLATES),
    autoescape=jinja2.select_autoescape(["html", "j2"]),
    undefined=jinja2.StrictUndefined,
    trim_blocks=True,
    lstrip_blocks=True,
)
_ENV.filters["num"] = _fmt
_ENV.filters["pct"] = _pct


#: Every figure the page may show (absent ones are None).
FIGURE_KEYS = (
    "trajectory",
    "error_vs_time",
    "error_cdf",
    "activity",
    "learning",
    "magcal",
    "intervals",
    "residuals",
    "variants",
    "variants_cdf",
)


def _render(doc: dict[str, Any], figs: Mapping[str, str]) -> str:
    return _ENV.get_template("report.html.j2").render(
        r=doc,
        fig={k: figs.get(k) for k in FIGURE_KEYS},
        sources=SOURCES,
        source_label={k: v[1] for k, v in figures.SOURCE_STYLE.items()},
    )
