"""``humantrack bench``: the paper's tables on simulated walks, step counts on the Oxford traces, throughput.

    humantrack bench [--quick] [--seeds 0,1,2] [--scenarios paper_line,paper_loop,warehouse_aisles]
                     [--mount MOUNT] [--oxford DIR] [--json FILE]

What it prints (issue 2, "Benchmark"):

1. Table III/IV for PDR-only, UWB-only and fused tracks of every scenario (seeds pooled): n, mean,
   Cov (variance), min, max, p75, p95 — scored two ways: ``path``, the paper's distance of each
   estimate to the reference path regardless of time (the true track as the polyline), and ``time``,
   the live map's distance to where the person truly was at the estimate's timestamp. Then the
   fused/UWB ratio of the mean and whether the targets hold.
2. Table I/II for activity detection (motion positive), the step count, β (learned vs the
   simulator's hidden one), the step-length error over steps matched in time, and the fused heading
   error once the magnetometer calibration is stable.
3. The step count on each Oxford step-counter file next to the Oxford app's count and the truth.
4. Throughput: the tracker core on data already in memory (IMU samples of all sensors per second,
   pinned to one core) and the whole ``humantrack track`` command in a subprocess.

Each figure comes from a small function (:func:`evaluate_recording`, :func:`oxford_file`,
:func:`core_throughput`, :func:`command_throughput`) that tests can call; :func:`run_bench` collects
them into one JSON-ready dict and :func:`render` prints it.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from loggers import sim
from tracker import metrics
from tracker.types import MOTION, ImuChunk, TrackerOutput, UwbFixes, UwbRanges

# --------------------------------------------------------------------------------------------
# Settings of the benchmark (every figure below is one of these, named)
# --------------------------------------------------------------------------------------------

REPO_ROOT = Path(__file__).resolve().parents[1]
#: The Oxford traces: ../shared/data/oxford-step-counter relative to the repository root.
DEFAULT_OXFORD_DIR = REPO_ROOT.parent / "shared" / "data" / "oxford-step-counter"
DEFAULT_SEEDS: tuple[int, ...] = (0, 1, 2)
QUICK_SEEDS: tuple[int, ...] = (0,)
DEFAULT_SCENARIOS: tuple[str, ...] = tuple(sim.SCENARIOS)
#: Scenarios shaped like the paper's experiments (the 0.75 × UWB target applies to them).
PAPER_LIKE: tuple[str, ...] = ("paper_line", "paper_loop")
#: The scenario with rack NLOS and magnetic disturbance (the p95 target applies to it).
AISLES = "warehouse_aisles"
SOURCES: tuple[str, ...] = ("pdr", "uwb", "fused")
#: Scoring: 'path' = the paper's (distance to the reference path), 'time' = the live map's.
SCORINGS: tuple[str, ...] = ("path", "time")
#: Pose trigger of the per-step pdr and fused poses (the track CSV's rows).
STEP_TRIGGER = "step"
#: Chunks of the accuracy runs: what a live phone pushes (s).
LIVE_CHUNK_S = 0.25
#: Chunks of the throughput runs (s), as the brief and ``humantrack track`` feed them.
THROUGHPUT_CHUNK_S = 1.0
#: Length of the simulated walk for throughput (s); --quick uses the short one.
THROUGHPUT_WALK_S = 600.0
QUICK_THROUGHPUT_WALK_S = 60.0
#: The scenario repeated to make the throughput walk (a loop that ends where it starts).
THROUGHPUT_SCENARIO = "paper_loop"
#: Vertex spacing of the true track used as the reference polyline (m of path).
POLYLINE_SPACING_M = 0.05
#: Estimates scored against the polyline per batch (bounds memory: batch × segments × 2 floats).
POLYLINE_BATCH = 256
#: A detected step matches the true step whose midpoint is nearest, within this (s).
STEP_MATCH_TOL_S = 0.3
NS_PER_S = 1_000_000_000
#: Targets (issue 2).
TARGET_FUSED_OVER_UWB = 0.75
TARGET_ACCURACY = 0.97
TARGET_SPECIFICITY = 0.90
TARGET_STEP_COUNT = 0.02
TARGET_OXFORD = 0.03
TARGET_HEADING_DEG = 5.0
TARGET_CORE_SPS = 1_000_000.0
#: Choosing the core to pin to: idle time per core sampled over this long (s) from /proc/stat
#: (fields: cpuN user nice system idle iowait ...).
CORE_PICK_S = 0.2
PROC_STAT = "/proc/stat"
PROC_STAT_IDLE = 4
PROC_STAT_IOWAIT = 5
#: Console width when stdout is not a terminal (files, pipes, tests), so no table is cut.
PLAIN_WIDTH = 160
#: Decimals printed for errors (m), ratios and percentages.
DIGITS = 3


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


def path_errors(xy: NDArray[np.float64], polyline: NDArray[np.float64]) -> NDArray[np.float64]:
    """The paper's error: distance of each estimate (N, 2) to the polyline (M, 2), in batches. (N,) m."""
    if len(xy) == 0:
        return np.zeros(0)
    parts = [
        metrics.distance_to_polyline(xy[i : i + POLYLINE_BATCH], polyline)
        for i in range(0, len(xy), POLYLINE_BATCH)
    ]
    return np.concatenate(parts)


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
        e_path = path_errors(xy, poly)
        e_time = metrics.error_vs_time(t, xy, truth.t_ns, truth_xy)
        errs["path"][source] = e_path[np.isfinite(e_path)]
        errs["time"][source] = e_time[np.isfinite(e_time)]
    return errs


def activity_labels(rec: sim.Recording, out: TrackerOutput) -> NDArray[np.object_]:
    """The tracker's 'activity' events as labels at the truth's time base ('unknown' before the first)."""
    ev = sorted(((e.t_ns, str(e.value)) for e in out.events if e.event == "activity"), key=lambda x: x[0])
    return metrics.labels_at(rec.truth.t_ns, np.array([t for t, _ in ev], dtype=np.int64), [v for _, v in ev])


def activity_confusion(rec: sim.Recording, out: TrackerOutput) -> metrics.Confusion:
    """Tables I–II: sample-wise confusion of the tracker's activity against the truth (motion positive)."""
    return metrics.activity_confusion(activity_labels(rec, out), rec.truth.activity, positive=MOTION)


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
        "error": metrics.step_count_error(n_det, n_true),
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
    lab = metrics.labels_at(t_ns, np.array([t for t, _ in ev], dtype=np.int64), [v for _, v in ev])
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
        err = np.degrees(np.abs(metrics.heading_error(h[use], np.asarray(th))))
        res["mean_abs_deg"] = float(np.mean(err))
        res["p95_abs_deg"] = float(np.percentile(err, metrics.P95))
    return res


@dataclass
class RecordingEval:
    """Everything measured on one simulated recording.

    errors: {'path'|'time': {source: (N,) m}} for pooling.  confusion: Tables I–II counts.
    figures: JSON-ready summary (stats per scoring and source, activity, steps, β, heading)."""

    scenario: str
    seed: int
    errors: dict[str, dict[str, NDArray[np.float64]]]
    confusion: metrics.Confusion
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
            sc: {src: metrics.error_stats(errors[sc][src]).as_dict() for src in SOURCES} for sc in SCORINGS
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
    return checks


def summarize_scenario(evals: Sequence[RecordingEval]) -> dict[str, Any]:
    """Pool one scenario's seeds: error stats over all estimates, summed confusion, totals, targets.

    Also per-seed target outcomes (how many seeds each target holds in)."""
    name = evals[0].scenario
    pooled = {
        sc: {
            src: metrics.error_stats(np.concatenate([ev.errors[sc][src] for ev in evals])).as_dict()
            for src in SOURCES
        }
        for sc in SCORINGS
    }
    conf = metrics.Confusion(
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
            "error": metrics.step_count_error(det, true),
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
    from loggers.formats import read_phone
    from loggers.offline import track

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
        "app_error": metrics.step_count_error(app, truth),
        "detected": len(out.steps),
        "error": metrics.step_count_error(len(out.steps), truth),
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
        "mean_abs_error": metrics.mean_abs_step_count_error(
            [r["detected"] for r in rows], [r["truth"] for r in rows]
        ),
        "app_mean_abs_error": metrics.mean_abs_step_count_error(
            [r["app"] for r in rows], [r["truth"] for r in rows]
        ),
    }


# --------------------------------------------------------------------------------------------
# Throughput
# --------------------------------------------------------------------------------------------


def long_walk(duration_s: float, seed: int = 0, mount: str | None = None) -> sim.Recording:
    """A simulated walk of at least ``duration_s``: the paper loop (which ends where it starts) repeated."""
    base = make_scenario(THROUGHPUT_SCENARIO, seed, mount)
    one = sim.simulate(base, seed).duration_s
    reps = max(1, math.ceil(duration_s / one))
    return sim.simulate(replace(base, name=f"{base.name}_x{reps}", plan=base.plan * reps, reference=()), seed)


def imu_sample_count(rec: sim.Recording) -> tuple[int, list[str]]:
    """All IMU samples of all sensors in a recording, and the sensors counted."""
    return sum(len(c) for c in rec.imu.values()), sorted(rec.imu)


def _idle_ticks() -> dict[int, int]:
    """Idle + iowait ticks per core from /proc/stat (empty where it does not exist)."""
    out: dict[int, int] = {}
    try:
        lines = Path(PROC_STAT).read_text(encoding="ascii").splitlines()
    except OSError:
        return out
    for line in lines:
        f = line.split()
        if f and f[0].startswith("cpu") and f[0][3:].isdigit() and len(f) > PROC_STAT_IOWAIT:
            out[int(f[0][3:])] = int(f[PROC_STAT_IDLE]) + int(f[PROC_STAT_IOWAIT])
    return out


def _one_core() -> int | None:
    """The allowed core that was idlest over the last ``CORE_PICK_S`` (the machine is shared), or
    None where CPU affinity is unsupported."""
    if not hasattr(os, "sched_getaffinity"):
        return None
    allowed = sorted(os.sched_getaffinity(0))
    a = _idle_ticks()
    time.sleep(CORE_PICK_S)
    b = _idle_ticks()
    idle = {c: b[c] - a[c] for c in allowed if c in a and c in b}
    return max(idle, key=lambda c: (idle[c], -c)) if idle else allowed[0]


def _pinned(core: int | None) -> Callable[[], None]:
    """A function pinning the calling process to ``core`` (no-op when None)."""

    def pin() -> None:
        if core is not None:
            os.sched_setaffinity(0, {core})

    return pin


def core_throughput(
    rec: sim.Recording, with_uwb: bool, chunk_s: float = THROUGHPUT_CHUNK_S
) -> dict[str, Any]:
    """Tracker core speed on data already in memory: IMU samples (all sensors) per second.

    The stream (``chunk_s`` chunks, UWB fixes interleaved when ``with_uwb``) is materialised first; the
    process is pinned to one core while the tracker runs, then restored. Reports wall and CPU time."""
    from tracker.person import PersonTracker

    items: list[ImuChunk | UwbFixes | UwbRanges] = list(rec.stream(chunk_s, fixes=with_uwb, ranges=False))
    n, sensors = imu_sample_count(rec)
    core = _one_core()
    before = os.sched_getaffinity(0) if core is not None else None
    try:
        _pinned(core)()
        tr = PersonTracker(site=rec.site)
        c0, t0 = time.process_time(), time.perf_counter()
        steps = 0
        for item in items:
            if isinstance(item, ImuChunk):
                tr.feed_imu(item)
            elif isinstance(item, UwbFixes):
                tr.feed_uwb_fixes(item)
            else:
                tr.feed_uwb_ranges(item)
            steps += len(tr.drain().steps)
        tr.finish()
        steps += len(tr.drain().steps)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        if before is not None:
            os.sched_setaffinity(0, before)
    return {
        "what": "core, UWB fixes" if with_uwb else "core, IMU only",
        "duration_s": rec.duration_s,
        "samples": n,
        "sensors": sensors,
        "uwb_fixes": len(rec.fixes) if with_uwb else 0,
        "steps": steps,
        "wall_s": wall,
        "cpu_s": cpu,
        "samples_per_s_wall": n / wall if wall > 0 else math.nan,
        "samples_per_s_cpu": n / cpu if cpu > 0 else math.nan,
        "one_core": core is not None,
    }


def _children_cpu_s() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def command_throughput(rec: sim.Recording) -> dict[str, Any]:
    """The whole ``humantrack track`` command end to end: the recording written with
    :func:`loggers.sim.write_recording`, then ``python -m server.cli track --phone --uwb --site -o``
    timed in a subprocess pinned to one core (reading, tracking and writing included)."""
    n, sensors = imu_sample_count(rec)
    core = _one_core()
    with tempfile.TemporaryDirectory(prefix="humantrack-bench-") as tmp:
        paths = sim.write_recording(rec, tmp)
        out_csv = Path(tmp) / "track.csv"
        cmd = [sys.executable, "-m", "server.cli", "track", "--phone", str(paths["phone"])]
        cmd += ["--uwb", str(paths["fixes"]), "--site", str(paths["site"]), "-o", str(out_csv)]
        c0, t0 = _children_cpu_s(), time.perf_counter()
        proc = subprocess.run(
            cmd, cwd=REPO_ROOT, capture_output=True, text=True, check=False, preexec_fn=_pinned(core)
        )
        wall, cpu = time.perf_counter() - t0, _children_cpu_s() - c0
        rows = sum(1 for _ in open(out_csv, encoding="utf-8")) - 1 if out_csv.exists() else 0
    res: dict[str, Any] = {
        "what": "humantrack track (subprocess)",
        "command": "python -m server.cli track --phone phone.jsonl --uwb uwb_fixes.csv --site site.json -o track.csv",
        "duration_s": rec.duration_s,
        "samples": n,
        "sensors": sensors,
        "uwb_fixes": len(rec.fixes),
        "returncode": proc.returncode,
        "rows": rows,
        "wall_s": wall,
        "cpu_s": cpu,
        "samples_per_s_wall": n / wall if wall > 0 else math.nan,
        "samples_per_s_cpu": n / cpu if cpu > 0 else math.nan,
        "one_core": core is not None,
    }
    if proc.returncode != 0:
        res["stderr"] = proc.stderr.strip()[-2000:]
    return res


def throughput_figures(walk_s: float, mount: str | None = None) -> dict[str, Any]:
    """Core speed with and without UWB fixes and the ``track`` command on one simulated walk."""
    rec = long_walk(walk_s, seed=0, mount=mount)
    return {
        "walk": {
            "scenario": rec.scenario.name,
            "duration_s": rec.duration_s,
            "mount": rec.scenario.phone.mount,
        },
        "runs": [
            core_throughput(rec, with_uwb=False),
            core_throughput(rec, with_uwb=True),
            command_throughput(rec),
        ],
    }


# --------------------------------------------------------------------------------------------
# The whole bench
# --------------------------------------------------------------------------------------------


def run_bench(
    scenarios: Sequence[str] = DEFAULT_SCENARIOS,
    seeds: Sequence[int] = DEFAULT_SEEDS,
    mount: str | None = None,
    oxford_dir: Path | None = DEFAULT_OXFORD_DIR,
    throughput_walk_s: float | None = THROUGHPUT_WALK_S,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """All figures as one JSON-ready dict: {'meta', 'scenarios', 'oxford', 'throughput'}.

    oxford_dir None skips the Oxford files; throughput_walk_s None skips throughput."""
    say = progress or (lambda _msg: None)
    t_start = time.perf_counter()
    results: dict[str, Any] = {
        "meta": {"seeds": list(seeds), "scenarios": list(scenarios), "mount": mount},
        "scenarios": {},
    }
    for name in scenarios:
        evals = []
        for seed in seeds:
            say(f"scenario {name} seed {seed}")
            evals.append(evaluate_scenario(name, seed, mount))
        results["scenarios"][name] = summarize_scenario(evals)
    if oxford_dir is not None:
        say(f"Oxford files in {oxford_dir}")
        results["oxford"] = oxford_figures(oxford_dir)
    if throughput_walk_s is not None:
        say(f"throughput on a {throughput_walk_s:.0f} s walk")
        results["throughput"] = throughput_figures(throughput_walk_s, mount)
    results["meta"]["bench_wall_s"] = time.perf_counter() - t_start
    return results


def jsonable(obj: Any) -> Any:
    """``obj`` with numpy scalars as Python numbers and non-finite floats as None (strict JSON)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


# --------------------------------------------------------------------------------------------
# Printing
# --------------------------------------------------------------------------------------------


def fmt(v: Any, digits: int = DIGITS) -> str:
    """A number for a table cell; '—' for NaN/None."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "NO"
    if isinstance(v, int):
        return str(v)
    return f"{v:.{digits}f}"


def pct(v: Any) -> str:
    """A fraction as an unsigned percentage cell ('—' for NaN)."""
    if v is None or not math.isfinite(v):
        return "—"
    return f"{100.0 * v:.1f}%"


def spct(v: Any) -> str:
    """A signed fraction as a percentage cell ('—' for NaN)."""
    if v is None or not math.isfinite(v):
        return "—"
    return f"{100.0 * v:+.1f}%"


def _table(title: str, columns: Iterable[str]) -> Any:
    from rich import box
    from rich.table import Table

    t = Table(title=title, box=box.SIMPLE_HEAD, title_justify="left", pad_edge=False)
    for i, c in enumerate(columns):
        t.add_column(c, justify="left" if i < 1 else "right", no_wrap=True)
    return t


def position_table(results: dict[str, Any]) -> Any:
    """Table III/IV: one row per scenario, scoring and source (seeds pooled)."""
    t = _table(
        "Table III/IV: position error (m), seeds pooled; path = the paper's (to the true path, any time), "
        "time = live map's (to the truth at the estimate's time)",
        ["scenario scoring source", "n", "mean", "cov", "min", "max", "p75", "p95"],
    )
    for name, sc in results["scenarios"].items():
        for scoring in SCORINGS:
            for src in SOURCES:
                s = sc["position"][scoring][src]
                t.add_row(
                    f"{name} {scoring} {src}",
                    fmt(s["n"]),
                    *(fmt(s[k]) for k in ("mean", "cov", "min", "max", "p75", "p95")),
                )
        t.add_section()
    return t


def targets_table(results: dict[str, Any]) -> Any:
    """Fused/UWB mean ratio and the position targets (live-map errors), pooled and per seed."""
    t = _table(
        "Position targets (time scoring): fused/uwb mean ratio, pooled value vs limit, seeds holding",
        ["scenario target", "value", "limit", "holds", "seeds"],
    )
    for name, sc in results["scenarios"].items():
        r = sc["fused_over_uwb_mean"]
        t.add_row(f"{name} fused/uwb mean (time)", fmt(r["time"]), "", "", "")
        t.add_row(f"{name} fused/uwb mean (path)", fmt(r["path"]), "", "", "")
        for key, chk in sc["targets"].items():
            t.add_row(
                f"{name} {key}",
                fmt(chk["value"]),
                fmt(chk["limit"]),
                fmt(chk["holds"]),
                f"{chk['seeds_holding']}/{chk['seeds']}",
            )
        t.add_section()
    return t


def activity_table(results: dict[str, Any]) -> Any:
    """Table I/II: activity detection (motion positive), samples at the truth's 100 Hz, seeds pooled."""
    t = _table(
        f"Table I/II: activity detection (motion positive, truth time base, seeds pooled); targets: "
        f"accuracy >= {TARGET_ACCURACY:.0%}, specificity >= {TARGET_SPECIFICITY:.0%}",
        [
            "scenario",
            "TP",
            "FP",
            "TN",
            "FN",
            "accuracy",
            "sensitivity",
            "specificity",
            "PPV",
            "NPV",
            "targets",
        ],
    )
    for name, sc in results["scenarios"].items():
        a = sc["activity"]
        holds = a["accuracy"] >= TARGET_ACCURACY and a["specificity"] >= TARGET_SPECIFICITY
        t.add_row(
            name,
            *(fmt(a[k]) for k in ("tp", "fp", "tn", "fn")),
            *(pct(a[k]) for k in ("accuracy", "sensitivity", "specificity", "ppv", "npv")),
            fmt(bool(holds)),
        )
    return t


def steps_table(results: dict[str, Any]) -> Any:
    """Per seed: step count, β (learned vs hidden) and the step-length error."""
    t = _table(
        f"Steps and β per seed (target: step count within {TARGET_STEP_COUNT:.0%}); L err = mean "
        "|L_det − L_true| over steps matched in time; ΣL = Σ L_det / Σ L_true",
        [
            "scenario seed",
            "truth",
            "detected",
            "count err",
            "β hidden",
            "β learned",
            "β n",
            "matched",
            "L err (m)",
            "ΣL",
        ],
    )
    for name, sc in results["scenarios"].items():
        for ps in sc["per_seed"]:
            st, b = ps["steps"], ps["beta"]
            t.add_row(
                f"{name} {ps['seed']}",
                fmt(st["truth"]),
                fmt(st["detected"]),
                spct(st["error"]),
                fmt(b["hidden"]),
                fmt(b["learned"]),
                fmt(b["samples"]),
                fmt(st["matched"]),
                fmt(st["length_mae_m"]),
                fmt(st["length_ratio"]),
            )
        s = sc["steps"]
        t.add_row(f"{name} all", fmt(s["truth"]), fmt(s["detected"]), spct(s["error"]), *[""] * 6)
        t.add_section()
    return t


def heading_table(results: dict[str, Any]) -> Any:
    """Per seed: fused heading error at step poses while the magnetometer calibration is stable."""
    t = _table(
        f"Fused heading error at steps while the magnetometer calibration is stable (target <= "
        f"{TARGET_HEADING_DEG:.0f}°)",
        ["scenario seed", "stable at (s)", "steps", "mean |err| (°)", "p95 |err| (°)"],
    )
    for name, sc in results["scenarios"].items():
        for ps in sc["per_seed"]:
            h = ps["heading"]
            t.add_row(
                f"{name} {ps['seed']}",
                fmt(h["stable_at_s"], 1) if math.isfinite(h["stable_at_s"]) else "never",
                fmt(h["n"]),
                fmt(h["mean_abs_deg"], 1),
                fmt(h["p95_abs_deg"], 1),
            )
    return t


def oxford_table(ox: dict[str, Any]) -> Any:
    """Step counts on the Oxford files: ours, the Oxford app's, the truth."""
    t = _table(
        f"Oxford step counter ({ox['folder']}); target: mean |error| <= {TARGET_OXFORD:.0%}",
        ["file", "duration (s)", "truth", "app", "app err", "detected", "err"],
    )
    for r in ox["files"]:
        t.add_row(
            r["file"],
            fmt(r["duration_s"], 1),
            fmt(r["truth"]),
            fmt(r["app"]),
            spct(r["app_error"]),
            fmt(r["detected"]),
            spct(r["error"]),
        )
    t.add_section()
    t.add_row("mean |error|", "", "", "", pct(ox["app_mean_abs_error"]), "", pct(ox["mean_abs_error"]))
    return t


def throughput_table(th: dict[str, Any]) -> Any:
    """Samples per second of the core and of the command."""
    w = th["walk"]
    sensors = ", ".join(th["runs"][0]["sensors"])
    t = _table(
        f"Throughput on a {w['duration_s']:.0f} s simulated walk ({w['scenario']}, mount {w['mount']}), "
        f"IMU samples of all sensors ({sensors}), one core; target core >= {TARGET_CORE_SPS:,.0f} samples/s",
        ["run", "samples", "UWB fixes", "wall (s)", "CPU (s)", "samples/s (wall)", "samples/s (CPU)"],
    )
    for r in th["runs"]:
        t.add_row(
            r["what"] + ("" if r.get("returncode", 0) == 0 else f" FAILED rc={r['returncode']}"),
            fmt(r["samples"]),
            fmt(r["uwb_fixes"]),
            fmt(r["wall_s"], 2),
            fmt(r["cpu_s"], 2),
            f"{r['samples_per_s_wall']:,.0f}",
            f"{r['samples_per_s_cpu']:,.0f}",
        )
    return t


def render(results: dict[str, Any], console: Any) -> None:
    """Print every table of ``results`` (from :func:`run_bench`) on a rich console."""
    if results["scenarios"]:
        console.print(position_table(results))
        console.print(targets_table(results))
        console.print(activity_table(results))
        console.print(steps_table(results))
        console.print(heading_table(results))
    ox = results.get("oxford")
    if ox is not None:
        if "missing" in ox:
            console.print(
                f"Oxford step counter: skipped ({ox['missing']}; give the folder with --oxford DIR)"
            )
        else:
            console.print(oxford_table(ox))
    th = results.get("throughput")
    if th is not None:
        console.print(throughput_table(th))
        for r in th["runs"]:
            if r.get("returncode", 0) != 0:
                console.print(f"track command failed: {r.get('stderr', '')}")
    console.print(f"bench took {results['meta']['bench_wall_s']:.1f} s")


# --------------------------------------------------------------------------------------------
# Command
# --------------------------------------------------------------------------------------------


def _int_list(text: str) -> list[int]:
    try:
        out = [int(s) for s in text.split(",") if s.strip()]
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from e
    if not out:
        raise argparse.ArgumentTypeError("expected at least one seed")
    return out


def _scenario_list(text: str) -> list[str]:
    out = [s.strip() for s in text.split(",") if s.strip()]
    bad = [s for s in out if s not in sim.SCENARIOS]
    if bad or not out:
        raise argparse.ArgumentTypeError(
            f"unknown scenario(s) {', '.join(bad) or text!r}; expected some of {', '.join(sim.SCENARIOS)}"
        )
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``humantrack bench``."""
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"one seed and a throughput walk of at least {QUICK_THROUGHPUT_WALK_S:.0f} s (default: seeds "
        f"{','.join(map(str, DEFAULT_SEEDS))}, {THROUGHPUT_WALK_S:.0f} s)",
    )
    parser.add_argument("--seeds", type=_int_list, help="comma-separated seeds (default 0,1,2; --quick: 0)")
    parser.add_argument(
        "--scenarios",
        type=_scenario_list,
        default=list(DEFAULT_SCENARIOS),
        help=f"comma-separated scenarios (default {','.join(DEFAULT_SCENARIOS)})",
    )
    parser.add_argument(
        "--mount",
        choices=sorted(sim.MOUNTS),
        help="phone mount for every scenario (default: the scenario's own)",
    )
    parser.add_argument(
        "--oxford",
        type=Path,
        default=DEFAULT_OXFORD_DIR,
        metavar="DIR",
        help=f"Oxford step-counter folder (default {DEFAULT_OXFORD_DIR})",
    )
    parser.add_argument("--no-oxford", action="store_true", help="skip the Oxford files")
    parser.add_argument("--no-throughput", action="store_true", help="skip the throughput runs")
    parser.add_argument("--json", type=Path, metavar="FILE", help="also write all figures as JSON")
    parser.add_argument(
        "--realphones",
        metavar="GITDIR",
        help="IPIN 2023 Track 3 logfiles (git directory or folder; default $HUMANTRACK_REALPHONES)",
    )


def command_line(args: argparse.Namespace, seeds: Sequence[int]) -> str:
    """The bench command that reproduces ``args`` (for the JSON and the README)."""
    parts = ["humantrack bench"]
    if args.quick:
        parts.append("--quick")
    parts += ["--seeds", ",".join(map(str, seeds)), "--scenarios", ",".join(args.scenarios)]
    if args.mount:
        parts += ["--mount", args.mount]
    if args.no_oxford:
        parts.append("--no-oxford")
    elif args.oxford != DEFAULT_OXFORD_DIR:
        parts += ["--oxford", str(args.oxford)]
    if args.no_throughput:
        parts.append("--no-throughput")
    return " ".join(parts)


def run(args: argparse.Namespace) -> int:
    """``humantrack bench``: run, print the tables, optionally write JSON."""
    from rich.console import Console

    console = Console(file=sys.stdout, highlight=False)
    if not console.is_terminal:
        console = Console(file=sys.stdout, highlight=False, width=PLAIN_WIDTH)
    seeds = args.seeds or list(QUICK_SEEDS if args.quick else DEFAULT_SEEDS)
    walk_s = QUICK_THROUGHPUT_WALK_S if args.quick else THROUGHPUT_WALK_S
    results = run_bench(
        scenarios=args.scenarios,
        seeds=seeds,
        mount=args.mount,
        oxford_dir=None if args.no_oxford else args.oxford,
        throughput_walk_s=None if args.no_throughput else walk_s,
        progress=lambda msg: print(f"bench: {msg}", file=sys.stderr, flush=True),
    )
    results["meta"]["command"] = command_line(args, seeds)
    render(results, console)
    from loggers import realphones_bench

    results["realphones"] = realphones_bench.run_and_print(args.realphones, console)
    if args.json:
        try:
            args.json.write_text(
                json.dumps(jsonable(results), indent=2, allow_nan=False) + "\n", encoding="utf-8"
            )
        except OSError as e:
            print(f"humantrack bench: cannot write {e.filename}: {e.strerror}", file=sys.stderr)
            return 2
    return 0
