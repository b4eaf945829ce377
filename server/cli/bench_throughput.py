"""Throughput figures of ``humantrack bench``: the tracker core on data in memory (pinned to one
core) and the whole ``humantrack track`` command in a subprocess.
"""

from __future__ import annotations

import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from loggers import sim
from server.cli.bench_scenarios import make_scenario
from server.cli.bench_settings import (
    CORE_PICK_S,
    PROC_STAT,
    PROC_STAT_IDLE,
    PROC_STAT_IOWAIT,
    REPO_ROOT,
    THROUGHPUT_CHUNK_S,
    THROUGHPUT_SCENARIO,
)
from tracker.types import ImuChunk, UwbFixes, UwbRanges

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
    rec: sim.Recording, with_uwb: bool, chunk_s: float = THROUGHPUT_CHUNK_S, offline: bool = False
) -> dict[str, Any]:
    """Tracker core speed on data already in memory: IMU samples (all sensors) per second.

    The stream (``chunk_s`` chunks, UWB fixes interleaved when ``with_uwb``) is materialised first
    and drained after each item as a live server does, or (``offline``) in the offline order drained
    once per :data:`tracker.feeding.OFFLINE_WINDOW_S` (the same track). The process is pinned to
    one core while the tracker runs, then restored. Reports wall and CPU time."""
    from tracker.feeding import feed_all, feed_windows, offline_order, windows
    from tracker.person import PersonTracker

    items: list[ImuChunk | UwbFixes | UwbRanges] = list(rec.stream(chunk_s, fixes=with_uwb, ranges=False))
    if offline:
        imu = [it for it in items if isinstance(it, ImuChunk)]
        groups = windows(offline_order(imu, rec.fixes if with_uwb else None))
    n, sensors = imu_sample_count(rec)
    core = _one_core()
    before = os.sched_getaffinity(0) if core is not None else None
    try:
        _pinned(core)()
        tr = PersonTracker(site=rec.site)
        c0, t0 = time.process_time(), time.perf_counter()
        out = feed_windows(tr, groups) if offline else feed_all(tr, items)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        if before is not None:
            os.sched_setaffinity(0, before)
    steps = len(out.steps)
    return {
        "what": "core, offline windows" if offline else "core, UWB fixes" if with_uwb else "core, IMU only",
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


#: The commands timed end to end, as (what, module run with ``python -m``); both read the same
#: files and write a track CSV.
COMMANDS: tuple[tuple[str, str], ...] = (
    ("humantrack track (subprocess)", "server.cli.track"),
    ("textbook EKF (subprocess)", "server.cli.bench_textbook"),
)


def command_throughput(rec: sim.Recording) -> list[dict[str, Any]]:
    """The whole ``humantrack track`` command end to end, and the textbook EKF of
    :mod:`server.cli.bench_textbook` on the same files: the recording written with
    :func:`loggers.sim.write_recording`, then ``python -m MODULE --phone --uwb --site -o`` timed in a
    subprocess pinned to one core (start-up, reading, tracking and writing included)."""
    n, sensors = imu_sample_count(rec)
    core = _one_core()
    out: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="humantrack-bench-") as tmp:
        paths = sim.write_recording(rec, tmp)
        for what, module in COMMANDS:
            out_csv = Path(tmp) / f"{module}.csv"
            cmd = [sys.executable, "-m", module, "--phone", str(paths["phone"])]
            cmd += ["--uwb", str(paths["fixes"]), "--site", str(paths["site"]), "-o", str(out_csv)]
            c0, t0 = _children_cpu_s(), time.perf_counter()
            proc = subprocess.run(
                cmd, cwd=REPO_ROOT, capture_output=True, text=True, check=False, preexec_fn=_pinned(core)
            )
            wall, cpu = time.perf_counter() - t0, _children_cpu_s() - c0
            rows = sum(1 for _ in open(out_csv, encoding="utf-8")) - 1 if out_csv.exists() else 0
            res: dict[str, Any] = {
                "what": what,
                "command": f"python -m {module} --phone phone.jsonl --uwb uwb_fixes.csv --site site.json -o track.csv",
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
            out.append(res)
    return out


def throughput_figures(
    walk_s: float, mount: str | None = None, shift_s: float | None = None
) -> dict[str, Any]:
    """Core speed with and without UWB fixes on one simulated walk of ``walk_s``, and the
    ``track`` command beside the textbook EKF on a shift of ``shift_s`` (None: the same walk)."""
    rec = long_walk(walk_s, seed=0, mount=mount)
    shift = rec if shift_s is None else long_walk(shift_s, seed=0, mount=mount)
    runs = [core_throughput(rec, with_uwb=False), core_throughput(rec, with_uwb=True)]
    runs.append(core_throughput(rec, with_uwb=True, offline=True))
    runs += command_throughput(shift)
    return {
        "walk": {
            "scenario": rec.scenario.name,
            "duration_s": rec.duration_s,
            "mount": rec.scenario.phone.mount,
            "shift_s": shift.duration_s,
        },
        "runs": runs,
    }
