"""The report's sections, one function each: summary, accuracy, activity, learning, data quality.

Each takes one variant's data (and the session's inputs) and returns a JSON-ready dict; keys starting
with ``_`` hold raw arrays for the figures and are dropped from the JSON."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from server.reports.common import (
    NS,
    _event_series,
    _float,
    _magcal_fit,
    _path_length,
    _secs,
    _stats,
    activity_intervals,
    stable_since,
)
from server.reports.model import SOURCES, TRACKS, ReportInput, Track, VariantData
from server.reports.settings import ReportSettings
from tracker import accuracy as scoring
from tracker.accuracy import path_errors
from tracker.types import MOTION, STILL, UNKNOWN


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
    """Errors of the three tracks, and the smoothed one where it was made, against the reference
    (Tables III–IV, Fig. 5, ISO/IEC 18305)."""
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
    for source in TRACKS:
        tr = v.track(source)
        if not len(tr):
            if source in SOURCES:  # the smoothed track is there only where a re-processing made it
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
            timed = scoring.error_vs_time(tr.t_ns, tr.xy, ref.t_ns, ref.xy)
            out["timed"][source] = _stats(timed)
            out["series"][source]["timed_error_m"] = np.asarray(timed, dtype=float)
        if ref.kind == "points":
            at = np.asarray(scoring.errors_at_points(tr.t_ns, tr.xy, ref.t_ns, ref.xy, max_dt), dtype=float)
            out["timed"][source] = _stats(at)
            out["series"][source] = {"t_s": _secs(ref.t_ns, t0), "point_error_m": at}
        if len(stop_t):
            e = np.array(
                [
                    scoring.errors_at_points(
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
        e = float(np.asarray(scoring.distance_to_polyline(last_xy, ref.xy))[0])
        return {"error_m": e, "against": "distance of the last estimate to the reference path"}
    if ref.kind == "track":
        e = float(np.asarray(scoring.error_vs_time(tr.t_ns[-1:], last_xy, ref.t_ns, ref.xy))[0])
        return {"error_m": e, "against": "true position at the time of the last estimate"}
    e = float(np.asarray(scoring.errors_at_points(tr.t_ns, tr.xy, ref.t_ns[-1:], ref.xy[-1:], max_dt))[0])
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
    detected = scoring.labels_at(t, det_t, det_l)
    truth = scoring.labels_at(t, data.labels.t_ns, data.labels.labels)
    conf = scoring.activity_confusion(detected, truth, positive=MOTION, ignore=(UNKNOWN,))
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
    """β, step length, samples per step l, biases, the UWB fix noise and its correlation time,
    magnetometer calibration; when each became stable."""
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
    tn, sig = _event_series(v.events, "fix_noise")
    series("fix_sigma", tn, sig, stable_since(tn, sig, rs.fix_sigma_rel_tol, 0.0), "m")
    tc, tau = _event_series(v.events, "fix_corr")
    series("fix_corr", tc, tau, None, "s")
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
    # The server's own breaks in the live track: a restart's rebuild from the newest data (value:
    # the seconds replayed), a re-track after late data (value: which).
    out["server"] = [
        {"t_s": (int(e.t_ns) - t0) / NS, "event": e.event, "value": e.value}
        for e in v.events
        if e.event in ("rebuild", "retrack")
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
