"""``humantrack bench``: the paper's tables on simulated walks, step counts on the Oxford traces, throughput.

    humantrack bench [--quick] [--seeds 0,1,2] [--scenarios paper_line,paper_loop,warehouse_aisles]
                     [--mount MOUNT] [--oxford DIR] [--oxford-repo GITDIR] [--json FILE]
                     [--realphones GITDIR]

What it prints (issue 2, "Benchmark"):

1. Table III/IV for PDR-only, UWB-only and fused tracks of every scenario (seeds pooled): n, mean,
   Cov (variance), min, max, p75, p95 — scored two ways: ``path``, the paper's distance of each
   estimate to the reference path regardless of time (the true track as the polyline), and ``time``,
   the live map's distance to where the person truly was at the estimate's timestamp. Then the
   fused/UWB ratio of the mean and whether the targets hold.
2. Table I/II for activity detection (motion positive), the step count, β (learned vs the
   simulator's hidden one), the step-length error over steps matched in time, and the fused heading
   error once the magnetometer calibration is stable.
3. The step count on each Oxford step-counter file next to the Oxford app's count and the truth,
   and, given the dataset's fetched repository, on each of its 60 traces
   (:mod:`server.cli.bench_oxford`).
4. Throughput: the tracker core on data already in memory (IMU samples of all sensors per second,
   pinned to one core) and the whole ``humantrack track`` command in a subprocess.

Each figure comes from a small function that tests can call (:mod:`server.cli.bench_scenarios`:
``evaluate_recording``, ``oxford_file``; :mod:`server.cli.bench_throughput`: ``core_throughput``,
``command_throughput``), scored with the named settings of :mod:`server.cli.bench_settings`;
:func:`run_bench` collects them into one JSON-ready dict and :mod:`server.cli.bench_report` prints it.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from loggers import sim
from server.cli.bench_oxford import default_source, oxford_dataset_figures
from server.cli.bench_report import render
from server.cli.bench_scenarios import evaluate_scenario, oxford_figures, summarize_scenario
from server.cli.bench_settings import (
    DEFAULT_OXFORD_DIR,
    DEFAULT_SCENARIOS,
    DEFAULT_SEEDS,
    PLAIN_WIDTH,
    QUICK_SEEDS,
    QUICK_THROUGHPUT_WALK_S,
    SHIFT_WALK_S,
    THROUGHPUT_WALK_S,
)
from server.cli.bench_throughput import throughput_figures

# --------------------------------------------------------------------------------------------
# The whole bench
# --------------------------------------------------------------------------------------------


def run_bench(
    scenarios: Sequence[str] = DEFAULT_SCENARIOS,
    seeds: Sequence[int] = DEFAULT_SEEDS,
    mount: str | None = None,
    oxford_dir: Path | None = DEFAULT_OXFORD_DIR,
    oxford_repo: str | None = None,
    throughput_walk_s: float | None = THROUGHPUT_WALK_S,
    progress: Callable[[str], None] | None = None,
    shift_s: float | None = SHIFT_WALK_S,
) -> dict[str, Any]:
    """All figures as one JSON-ready dict: {'meta', 'scenarios', 'oxford', 'throughput'}.

    oxford_dir None skips the Oxford files; oxford_repo: the whole Oxford dataset's repository
    (:mod:`server.cli.bench_oxford`; None: skipped, and said so); throughput_walk_s None skips throughput; shift_s: the
    shift the commands are timed on (None: the throughput walk)."""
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
        say("the whole Oxford dataset" + (f" in {oxford_repo}" if oxford_repo else ": none given"))
        results["oxford_dataset"] = oxford_dataset_figures(oxford_repo)
    if throughput_walk_s is not None:
        say(f"throughput on a {throughput_walk_s:.0f} s walk")
        results["throughput"] = throughput_figures(throughput_walk_s, mount, shift_s)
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
    parser.add_argument(
        "--oxford-repo",
        metavar="GITDIR",
        help="the whole Oxford step-counter dataset: the fetched github:Oxford-step-counter/DataSet "
        "(git directory or checkout; default $HUMANTRACK_OXFORD_REPO; skipped when neither)",
    )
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
    else:
        if args.oxford != DEFAULT_OXFORD_DIR:
            parts += ["--oxford", str(args.oxford)]
        if args.oxford_repo:
            parts += ["--oxford-repo", str(args.oxford_repo)]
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
        oxford_repo=default_source(args.oxford_repo),
        throughput_walk_s=None if args.no_throughput else walk_s,
        shift_s=None if args.quick else SHIFT_WALK_S,
        progress=lambda msg: print(f"bench: {msg}", file=sys.stderr, flush=True),
    )
    results["meta"]["command"] = command_line(args, seeds)
    render(results, console)
    from server.cli import bench_realphones

    results["realphones"] = bench_realphones.run_and_print(args.realphones, console)
    if not args.no_throughput:  # the Sensor Logger push parser's cost per message (issue 10)
        from tracker.formats.sensorlogger_push import bench as bench_push_parse

        results["push_parse_us_per_message"] = bench_push_parse(emit=console.print)
    if args.json:
        try:
            args.json.write_text(
                json.dumps(jsonable(results), indent=2, allow_nan=False) + "\n", encoding="utf-8"
            )
        except OSError as e:
            print(f"humantrack bench: cannot write {e.filename}: {e.strerror}", file=sys.stderr)
            return 2
    return 0
