"""Settings of ``humantrack bench``: every figure it prints is scored with one of these, named."""

from __future__ import annotations

from pathlib import Path

from loggers import sim

REPO_ROOT = Path(__file__).resolve().parents[2]
#: The Oxford traces: ../shared/data/oxford-step-counter relative to the repository root.
DEFAULT_OXFORD_DIR = REPO_ROOT.parent / "shared" / "data" / "oxford-step-counter"
DEFAULT_SEEDS: tuple[int, ...] = (0, 1, 2)
QUICK_SEEDS: tuple[int, ...] = (0,)
DEFAULT_SCENARIOS: tuple[str, ...] = tuple(sim.SCENARIOS)
#: Scenarios shaped like the paper's experiments (the 0.75 × UWB target applies to them).
PAPER_LIKE: tuple[str, ...] = ("paper_line", "paper_loop")
#: The scenario with rack NLOS and magnetic disturbance (the p95 target applies to it).
AISLES = "warehouse_aisles"
#: Scenarios with a hand-held phone or degraded fixes (issue 9): the fused track must not be worse
#: than the fixes alone, in the mean nor at p95.
HARD_FIXES: tuple[str, ...] = ("handheld_loop", "handheld_sparse", "lagging_fixes", "correlated_fixes")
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
#: Length of the shift on which ``humantrack track`` and the textbook EKF are timed end to end (s):
#: issue 10's 20-minute shift (--quick: the throughput walk).
SHIFT_WALK_S = 1200.0
#: The scenario repeated to make the throughput walk (a loop that ends where it starts).
THROUGHPUT_SCENARIO = "paper_loop"
#: Vertex spacing of the true track used as the reference polyline (m of path).
POLYLINE_SPACING_M = 0.05
#: Estimates × polyline segments scored per call of the path error (bounds memory: ~16 MB per
#: (estimates, segments, 2) array of floats).
POLYLINE_BUDGET = 1_000_000
#: A detected step matches the true step whose midpoint is nearest, within this (s).
STEP_MATCH_TOL_S = 0.3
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
