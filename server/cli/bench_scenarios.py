"""Accuracy figures of ``humantrack bench``: one simulated recording tracked and scored (Tables
I-IV: position errors both ways, activity, steps, β, heading), summaries per scenario, and the step
count on the Oxford step-counter traces.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from loggers import sim
from server.cli.bench_settings import (
    AISLES,
    HARD_FIXES,
    LIVE_CHUNK_S,
    PAPER_LIKE,
    POLYLINE_BUDGET,
    POLYLINE_SPACING_M,
    SCORINGS,
    SOURCES,
    STEP_MATCH_TOL_S,
    STEP_TRIGGER,
    TARGET_FUSED_OVER_UWB,
)
from tracker import accuracy
from tracker.types import MOTION, TrackerOutput
from tracker.units import NS_PER_S

# --------------------------------------------------------------------------------------------
# Accuracy on one simulated recording
# --------------------------------------------------------------------------------------------


def make_scenario(name: str, seed: int, mount: str | None = None) -> sim.Scenario:
    """The scenario ``name`` for ``seed``; ``mount`` (a name of :data:`loggers.sim.MOUNTS`) or its default."""
    if name not in sim.SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; expected one of {', '.join(sim.SCENARIOS)}")
    factory = sim.SCENARIOS[name]
    return factory(seed) if mount is None else factory(seed, mount=mount)


def run_recording(rec: sim.Recording, chunk_s: float = LIVE_CHUNK_S) -> tuple[Any, TrackerOutput]:
    """Feed a recording to a fresh PersonTracker live (IMU and UWB fixes in delivery order).

    Returns (tracker, everything it emitted)."""
    from tracker.person import PersonTracker

    tr = PersonTracker(site=rec.site)
    out = rec.feed(tr, chunk_s=chunk_s, fixes=True, ranges=False)
    return tr, out


def reference_polyline(truth: sim.Truth, spacing_m: float = POLYLINE_SPACING_M) -> NDArray[np.float64]:
    """The true track as a polyline with a vertex every ``spacing_m`` of path (stills collapse).

    truth: the simulator's 100 Hz body-centre truth. Returns (M, 2) m, GF; first and last kept."""
    xy = np.stack([truth.x, truth.y], axis=1)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    bins = np.floor(s / spacing_m).astype(np.int64)
    keep = np.concatenate([[True], bins[1:] != bins[:-1]])
    keep[-1] = True
    return xy[keep]


def poses_of(
    out: TrackerOutput, source: str
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """Times (N,) ns, positions (N, 2) m and headings (N,) rad of one source's poses.

    pdr and fused: one per detected step (trigger 'step'); uwb: one per fix."""
    ps = [p for p in out.poses if p.source == source and (source == "uwb" or p.trigger == STEP_TRIGGER)]
    t = np.array([p.t_ns for p in ps], dtype=np.int64)
    xy = np.array([[p.x, p.y] for p in ps], dtype=float).reshape(-1, 2)
    h = np.array([p.heading for p in ps], dtype=float)
    return t, xy, h


def position_errors(rec: sim.Recording, out: TrackerOutput) -> dict[str, dict[str, NDArray[np.float64]]]:
    """Errors (m) of every source, scored both ways: {'path'|'time': {'pdr'|'uwb'|'fused': (N,)}}.

    path: distance to the true track regardless of time (Section V, the paper's way).
    time: distance to where the person was at the estimate's time (non-finite dropped)."""
    truth = rec.truth
    truth_xy = np.stack([truth.x, truth.y], axis=1)
    poly = reference_polyline(truth)
    errs: dict[str, dict[str, NDArray[np.float64]]] = {s: {} for s in SCORINGS}
    for source in SOURCES:
        t, xy, _ = poses_of(out, source)
        e_path = accuracy.path_errors(xy, poly, None, POLYLINE_BUDGET)
        e_time = accuracy.error_vs_time(t, xy, truth.t_ns, truth_xy)
        errs["path"][source] = e_path[np.isfinite(e_path)]
        errs["time"][source] = e_time[np.isfinite(e_time)]
    return errs


def activity_labels(rec: sim.Recording, out: TrackerOutput) -> NDArray[np.object_]:
    """The tracker's 'activity' events as labels at the truth's time base ('unknown' before the first)."""
    ev = sorted(((e.t_ns, str(e.value)) for e in out.events if e.event == "activity"), key=lambda x: x[0])
    return accuracy.labels_at(
        rec.truth.t_ns, np.array([t for t, _ in ev], dtype=np.int64), [v for _, v in ev]
    )


def activity_confusion(rec: sim.Recording, out: TrackerOutput) -> accuracy.Confusion:
    """Tables I–II: sample-wise confusion of the tracker's activity against the truth (motion positive)."""
    return accuracy.activity_confusion(activity_labels(rec, out), rec.truth.activity, positive=MOTION)


def match_steps(
    det_mid_ns: NDArray[np.int64], true_mid_ns: NDArray[np.int64], tol_ns: int
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Pair detected and true steps by nearest midpoint within ``tol_ns``, each true step at most once.

    Returns (indices into det, indices into true), in detection order."""
    if len(det_mid_ns) == 0 or len(true_mid_ns) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    j = np.searchsorted(true_mid_ns, det_mid_ns)
    lo = np.clip(j - 1, 0, len(true_mid_ns) - 1)
    hi = np.clip(j, 0, len(true_mid_ns) - 1)
    nearest = np.where(np.abs(true_mid_ns[hi] - det_mid_ns) < np.abs(det_mid_ns - true_mid_ns[lo]), hi, lo)
    ok = np.abs(true_mid_ns[nearest] - det_mid_ns) <= tol_ns
    di, ti, seen = [], [], set()
    for i in np.flatnonzero(ok).tolist():
        k = int(nearest[i])
        if k not in seen:
            seen.add(k)
            di.append(i)
            ti.append(k)
    return np.array(di, dtype=np.int64), np.array(ti, dtype=np.int64)


def step_figures(rec: sim.Recording, out: TrackerOutput) -> dict[str, Any]:
    """Step count (detected vs truth), step-length error over matched steps, ratio of summed lengths.

    length_mae_m: mean |L_detected − L_true| over steps matched in time (:func:`match_steps`).
    length_ratio: Σ L_detected (all detected steps) / Σ L_true (all true steps)."""
    ts = rec.truth.steps
    det = out.steps
    n_true, n_det = len(ts), len(det)
    det_mid = np.array([(s.t_start_ns + s.t_end_ns) // 2 for s in det], dtype=np.int64)
    true_mid = (ts.t_start_ns + ts.t_end_ns) // 2
    di, ti = match_steps(det_mid, true_mid, int(STEP_MATCH_TOL_S * NS_PER_S))
    det_len = np.array([s.length_m for s in det], dtype=float)
    dl = np.abs(det_len[di] - ts.length_m[ti]) if len(di) else np.zeros(0)
    true_sum = float(np.sum(ts.length_m))
    return {
        "truth": n_true,
        "detected": n_det,
        "error": accuracy.step_count_error(n_det, n_true),
        "matched": int(len(di)),
        "length_mae_m": float(np.mean(dl)) if len(dl) else math.nan,
        "length_ratio": float(np.nansum(det_len)) / true_sum if true_sum > 0 else math.nan,
    }


def beta_figures(rec: sim.Recording, tr: Any) -> dict[str, Any]:
    """β: the tracker's final learned value vs the simulator's hidden one (which it need not equal:
    the tracker measures a_max − a_min after its own prefilter)."""
    learned = float(tr.beta)
    samples = int(tr.snapshot().counters.get("beta_samples", 0))
    return {
        "hidden": float(rec.beta),
        "learned": learned,
        "samples": samples,
        "rel_error": (learned - rec.beta) / rec.beta if rec.beta else math.nan,
    }


def magcal_stable_mask(out: TrackerOutput, t_ns: NDArray[np.int64]) -> NDArray[np.bool_]:
    """True at the times where the magnetometer calibration is stable ('magcal' events)."""
    ev = sorted(((e.t_ns, str(e.value)) for e in out.events if e.event == "magcal"), key=lambda x: x[0])
    if not ev:
        return np.zeros(len(t_ns), dtype=bool)
    lab = accuracy.labels_at(t_ns, np.array([t for t, _ in ev], dtype=np.int64), [v for _, v in ev])
    return np.array([v == "stable" for v in lab], dtype=bool)


def heading_figures(rec: sim.Recording, out: TrackerOutput) -> dict[str, Any]:
    """Fused heading vs truth heading at the step poses while the magnetometer calibration is stable.

    Returns stable_at_s (first 'stable', s from the start, NaN if never), n, mean_abs_deg, p95_abs_deg."""
    stable_t = [e.t_ns for e in out.events if e.event == "magcal" and str(e.value) == "stable"]
    t, _, h = poses_of(out, "fused")
    use = magcal_stable_mask(out, t) & np.isfinite(h)
    res: dict[str, Any] = {
        "stable_at_s": (min(stable_t) - rec.t_start_ns) / NS_PER_S if stable_t else math.nan,
        "n": int(np.count_nonzero(use)),
        "mean_abs_deg": math.nan,
        "p95_abs_deg": math.nan,
    }
    if res["n"]:
        _, _, th = rec.truth_at(t[use])
        err = np.degrees(np.abs(accuracy.heading_error(h[use], np.asarray(th))))
        res["mean_abs_deg"] = float(np.mean(err))
        res["p95_abs_deg"] = float(np.percentile(err, accuracy.P95))
    return res


@dataclass
class RecordingEval:
    """Everything measured on one simulated recording.

    errors: {'path'|'time': {source: (N,) m}} for pooling.  confusion: Tables I–II counts.
    figures: JSON-ready summary (stats per scoring and source, activity, steps, β, heading)."""

    scenario: str
    seed: int
    errors: dict[str, dict[str, NDArray[np.float64]]]
    confusion: accuracy.Confusion
    figures: dict[str, Any] = field(default_factory=dict)


def evaluate_recording(rec: sim.Recording, chunk_s: float = LIVE_CHUNK_S) -> RecordingEval:
    """Track one simulated recording live and score it (positions both ways, activity, steps, β, heading)."""
    t0 = time.perf_counter()
    tr, out = run_recording(rec, chunk_s)
    elapsed = time.perf_counter() - t0
    errors = position_errors(rec, out)
    conf = activity_confusion(rec, out)
    figures = {
        "duration_s": rec.duration_s,
        "track_wall_s": elapsed,
        "position": {
            sc: {src: accuracy.error_stats(errors[sc][src]).as_dict() for src in SOURCES} for sc in SCORINGS
        },
        "activity": conf.as_dict(),
        "steps": step_figures(rec, out),
        "beta": beta_figures(rec, tr),
        "heading": heading_figures(rec, out),
    }
    return RecordingEval(rec.scenario.name, rec.seed, errors, conf, figures)


def evaluate_scenario(name: str, seed: int, mount: str | None = None) -> RecordingEval:
    """Simulate ``name`` with ``seed`` (scenario and simulation) and evaluate it."""
    return evaluate_recording(sim.simulate(make_scenario(name, seed, mount), seed))


def target_checks(stats: dict[str, dict[str, dict[str, Any]]], scenario: str) -> dict[str, dict[str, Any]]:
    """The position targets that apply to ``scenario``, on live-map ('time') errors.

    stats: {'time': {source: ErrorStats dict}}. Returns {target: {'value', 'limit', 'holds'}}."""
    t = stats["time"]
    checks: dict[str, dict[str, Any]] = {}
    ratio = t["fused"]["mean"] / t["uwb"]["mean"] if t["uwb"]["mean"] else math.nan
    if scenario in PAPER_LIKE:
        checks["fused_mean <= 0.75 x uwb_mean"] = {
            "value": ratio,
            "limit": TARGET_FUSED_OVER_UWB,
            "holds": bool(ratio <= TARGET_FUSED_OVER_UWB),
        }
    checks["fused_mean < pdr_mean"] = {
        "value": t["fused"]["mean"],
        "limit": t["pdr"]["mean"],
        "holds": bool(t["fused"]["mean"] < t["pdr"]["mean"]),
    }
    if scenario == AISLES:
        checks["fused_p95 < uwb_p95"] = {
            "value": t["fused"]["p95"],
            "limit": t["uwb"]["p95"],
            "holds": bool(t["fused"]["p95"] < t["uwb"]["p95"]),
        }
    if scenario in HARD_FIXES:
        for stat in ("mean", "p95"):
            checks[f"fused_{stat} <= uwb_{stat}"] = {
                "value": t["fused"][stat],
                "limit": t["uwb"][stat],
                "holds": bool(t["fused"][stat] <= t["uwb"][stat]),
            }
    return checks


def summarize_scenario(evals: Sequence[RecordingEval]) -> dict[str, Any]:
    """Pool one scenario's seeds: error stats over all estimates, summed confusion, totals, targets.

    Also per-seed target outcomes (how many seeds each target holds in)."""
    name = evals[0].scenario
    pooled = {
        sc: {
            src: accuracy.error_stats(np.concatenate([ev.errors[sc][src] for ev in evals])).as_dict()
            for src in SOURCES
        }
        for sc in SCORINGS
    }
    conf = accuracy.Confusion(
        tp=sum(ev.confusion.tp for ev in evals),
        fp=sum(ev.confusion.fp for ev in evals),
        tn=sum(ev.confusion.tn for ev in evals),
        fn=sum(ev.confusion.fn for ev in evals),
    )
    det = sum(ev.figures["steps"]["detected"] for ev in evals)
    true = sum(ev.figures["steps"]["truth"] for ev in evals)
    checks = target_checks(pooled, name)
    per_seed = [target_checks(ev.figures["position"], name) for ev in evals]
    for key, chk in checks.items():
        chk["seeds_holding"] = sum(1 for ps in per_seed if ps[key]["holds"])
        chk["seeds"] = len(evals)
    ratios = {
        sc: pooled[sc]["fused"]["mean"] / pooled[sc]["uwb"]["mean"] if pooled[sc]["uwb"]["mean"] else math.nan
        for sc in SCORINGS
    }
    return {
        "scenario": name,
        "seeds": [ev.seed for ev in evals],
        "position": pooled,
        "fused_over_uwb_mean": ratios,
        "targets": checks,
        "activity": conf.as_dict(),
        "steps": {
            "truth": true,
            "detected": det,
            "error": accuracy.step_count_error(det, true),
            "mean_abs_error": float(np.mean([abs(ev.figures["steps"]["error"]) for ev in evals])),
        },
        "per_seed": [{"seed": ev.seed, **ev.figures} for ev in evals],
    }


# --------------------------------------------------------------------------------------------
# Oxford step-counter traces
# --------------------------------------------------------------------------------------------


def oxford_files(folder: Path) -> list[Path]:
    """The Oxford CSV files in ``folder``, sorted by name."""
    return sorted(p for p in folder.glob("*.csv") if p.is_file())


def oxford_file(path: Path) -> dict[str, Any]:
    """Steps the tracker finds in one Oxford trace (fed as ``humantrack track`` feeds it), next to the
    Oxford app's own count (column 5) and the ground truth (column 6)."""
    from server.cli.track import track
    from tracker.formats import read_phone

    rec = read_phone(path)
    out = track(rec.chunks)
    truth = int(rec.truth_steps or 0)
    app = int(rec.app_steps or 0)
    return {
        "file": path.name,
        "duration_s": rec.duration_s,
        "samples": rec.n_samples,
        "truth": truth,
        "app": app,
        "app_error": accuracy.step_count_error(app, truth),
        "detected": len(out.steps),
        "error": accuracy.step_count_error(len(out.steps), truth),
    }


def oxford_figures(folder: Path) -> dict[str, Any]:
    """Every Oxford file in ``folder`` and the mean absolute step-count errors (ours and the app's).

    A missing folder gives {'missing': message} instead of figures."""
    if not folder.is_dir():
        return {"folder": str(folder), "missing": f"no Oxford step-counter folder at {folder}"}
    rows = [oxford_file(p) for p in oxford_files(folder)]
    if not rows:
        return {"folder": str(folder), "missing": f"no .csv files in {folder}"}
    return {
        "folder": str(folder),
        "files": rows,
        "mean_abs_error": accuracy.mean_abs_step_count_error(
            [r["detected"] for r in rows], [r["truth"] for r in rows]
        ),
        "app_mean_abs_error": accuracy.mean_abs_step_count_error(
            [r["app"] for r in rows], [r["truth"] for r in rows]
        ),
    }
