"""Printing ``humantrack bench``'s results as rich tables (one per figure family)."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

from server.cli.bench_settings import (
    DIGITS,
    SCORINGS,
    SOURCES,
    TARGET_ACCURACY,
    TARGET_CORE_SPS,
    TARGET_HEADING_DEG,
    TARGET_OXFORD,
    TARGET_SPECIFICITY,
    TARGET_STEP_COUNT,
)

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


def oxford_dataset_table(ox: dict[str, Any]) -> Any:
    """Step counts on every trace of the whole Oxford dataset (:mod:`server.cli.bench_oxford`)."""
    t = _table(
        f"Oxford step-counter dataset, every trace ({ox['source']}; Oxford Step Counter project, CC BY 4.0)",
        ["trace", "walker", "phone", "placement", "truth", "detected", "err"],
    )
    for r in ox["traces"]:
        t.add_row(
            r["trace"],
            r["walker"],
            r["phone"],
            r["placement"],
            fmt(r["truth"]),
            fmt(r["detected"]),
            spct(r["error"]),
        )
    t.caption = (
        f"{len(ox['traces'])} traces: mean |error| {pct(ox['mean_abs_error'])}, median "
        f"{pct(ox['median_abs_error'])}, within 5 %: {ox['within_5pct']}, worst {ox['worst']['trace']} "
        f"{spct(ox['worst']['error'])}"
    )
    return t


def throughput_table(th: dict[str, Any]) -> Any:
    """Samples per second of the core, of the command and of the textbook EKF, and their ratio."""
    w = th["walk"]
    sensors = ", ".join(th["runs"][0]["sensors"])
    shift = w.get("shift_s", w["duration_s"])
    t = _table(
        f"Throughput on a {w['duration_s']:.0f} s simulated walk ({w['scenario']}, mount {w['mount']}), "
        f"the commands on a {shift:.0f} s shift; IMU samples of all sensors ({sensors}), one core; "
        f"target core >= {TARGET_CORE_SPS:,.0f} samples/s",
        [
            "run",
            "samples",
            "UWB fixes",
            "walk (s)",
            "wall (s)",
            "CPU (s)",
            "samples/s (wall)",
            "samples/s (CPU)",
        ],
    )
    for r in th["runs"]:
        t.add_row(
            r["what"] + ("" if r.get("returncode", 0) == 0 else f" FAILED rc={r['returncode']}"),
            fmt(r["samples"]),
            fmt(r["uwb_fixes"]),
            fmt(r["duration_s"], 0),
            fmt(r["wall_s"], 2),
            fmt(r["cpu_s"], 2),
            f"{r['samples_per_s_wall']:,.0f}",
            f"{r['samples_per_s_cpu']:,.0f}",
        )
    ratio = command_ratio(th)
    if ratio is not None:
        t.add_section()
        t.add_row("track / textbook EKF", "", "", "", fmt(ratio[0], 2), fmt(ratio[1], 2), "", "")
    return t


def command_ratio(th: dict[str, Any]) -> tuple[float, float] | None:
    """``humantrack track`` time over the textbook EKF's on the same shift: (wall, CPU), or None."""
    by = {r["what"]: r for r in th["runs"]}
    a, b = by.get("humantrack track (subprocess)"), by.get("textbook EKF (subprocess)")
    if a is None or b is None or not b["wall_s"] > 0 or not b["cpu_s"] > 0:
        return None
    return a["wall_s"] / b["wall_s"], a["cpu_s"] / b["cpu_s"]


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
    oxd = results.get("oxford_dataset")
    if oxd is not None:
        if "missing" in oxd:
            console.print(f"Oxford step-counter dataset: skipped ({oxd['missing']})")
        else:
            console.print(oxford_dataset_table(oxd))
    th = results.get("throughput")
    if th is not None:
        console.print(throughput_table(th))
        for r in th["runs"]:
            if r.get("returncode", 0) != 0:
                console.print(f"track command failed: {r.get('stderr', '')}")
    console.print(f"bench took {results['meta']['bench_wall_s']:.1f} s")
