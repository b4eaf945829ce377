"""``humantrack simulate``: write a simulated recording (phone JSONL, UWB CSV, site, truth).

    humantrack simulate --scenario paper_line --seed 3 --mount belt_upright -o runs/line3

writes phone.jsonl, uwb_fixes.csv, uwb_ranges.csv, site.json, anchor_ranges.csv, truth.csv,
truth_steps.csv and meta.json into the folder (see :func:`loggers.sim.write_recording`).
"""

from __future__ import annotations

import argparse
import sys
import time

from loggers.sim import MOUNTS, SCENARIOS, simulate, write_recording


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``humantrack simulate``."""
    parser.add_argument(
        "--scenario", choices=sorted(SCENARIOS), default="paper_line", help="what the walker does"
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="picks the person, phone and day, and the noise (default 0)"
    )
    parser.add_argument("--mount", choices=sorted(MOUNTS), default=None, help="how the phone is worn")
    parser.add_argument(
        "--gravity",
        choices=("total", "split"),
        default="total",
        help="'total': one totalacceleration stream; 'split': accelerometer + gravity (Sensor Logger)",
    )
    parser.add_argument(
        "--uwb-rate", type=float, default=None, metavar="HZ", help="UWB epoch rate (default 10)"
    )
    parser.add_argument("--no-magnetometer", action="store_true", help="a phone without a magnetometer")
    parser.add_argument("-o", "--output", required=True, metavar="FOLDER", help="folder to write")


def run(args: argparse.Namespace) -> int:
    """Simulate and write the recording; print a one-paragraph summary."""
    factory = SCENARIOS[args.scenario]
    sc = factory(args.seed) if args.mount is None else factory(args.seed, mount=args.mount)
    sc = sc.with_phone(gravity_mode=args.gravity, has_magnetometer=not args.no_magnetometer)
    if args.uwb_rate is not None:
        if not args.uwb_rate > 0:
            print("humantrack simulate: --uwb-rate must be positive", file=sys.stderr)
            return 2
        sc = sc.with_uwb(rate_hz=args.uwb_rate)
    t = time.perf_counter()
    rec = simulate(sc, args.seed)
    paths = write_recording(rec, args.output)
    dt = time.perf_counter() - t
    n_imu = sum(len(c) for c in rec.imu.values())
    print(
        f"{sc.name} seed {args.seed} ({sc.phone.mount}, {sc.phone.gravity_mode}): {rec.duration_s:.1f} s, "
        f"{rec.truth.step_count} steps over {rec.truth.distance_m:.1f} m, {n_imu} phone samples, "
        f"{len(rec.fixes)} UWB fixes, {len(rec.ranges)} ranges; hidden beta {rec.beta:.3f}, "
        f"clock offset {rec.clock_offset_ns / 1e6:+.1f} ms; wrote {len(paths)} files to {args.output} "
        f"in {dt:.2f} s"
    )
    return 0
