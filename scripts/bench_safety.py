"""Benchmark of the safety evaluator: N persons, F fences and R robots updated at a fixed rate.

Prints the CPU time per tick (p50, p99, max), the CPU share of one core at real time (CPU seconds
per second of floor time), and the events raised. Single-threaded: BLAS threads are pinned to 1.

    PYTHONPATH=$PWD /work/venv/bin/python scripts/bench_safety.py [--persons 300 --fences 50 --robots 20 --hz 10 --seconds 60]

With ``--timing`` it prints instead the event timing errors against ground truth (the tests' walks,
seeds 0-4) and the flapping count along a fence edge with and without hysteresis.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from tracker.safety import Fence, PersonPose, RobotState, SafetyEvaluator, SafetySettings, parse_fence  # noqa: E402
from tracker.units import NS_PER_S  # noqa: E402

#: Floor size (m): a large warehouse, so that 300 people are not all in each other's way.
FLOOR = (120.0, 80.0)
T0 = 1_700_000_000 * NS_PER_S


def make_fences(n: int, rng: np.random.Generator) -> list[Fence]:
    """n fences: 2/3 polygons (4–8 vertices, 2–10 m), 1/3 circles; kinds danger/restricted/work."""
    out = []
    kinds = ("danger", "restricted", "work")
    for j in range(n):
        cx, cy = rng.uniform(5, FLOOR[0] - 5), rng.uniform(5, FLOOR[1] - 5)
        kind = kinds[j % 3]
        if j % 3 == 2:
            out.append(
                parse_fence(
                    f"c{j}",
                    {
                        "region": {"type": "Point", "coordinates": [cx, cy]},
                        "radius": float(rng.uniform(1, 4)),
                        "kind": kind,
                    },
                )
            )
            continue
        k = int(rng.integers(4, 9))
        ang = (np.arange(k) + rng.uniform(-0.3, 0.3, k)) * 2 * np.pi / k  # star-shaped: a simple polygon
        r = rng.uniform(1, 5, k)
        ring = [[float(cx + r[i] * np.cos(ang[i])), float(cy + r[i] * np.sin(ang[i]))] for i in range(k)]
        out.append(parse_fence(f"p{j}", {"region": {"type": "Polygon", "coordinates": [ring]}, "kind": kind}))
    return out


def timing(seeds: range) -> None:
    """Event timing against truth and flapping counts (the walks of tests/test_fences.py)."""
    from tests.safety_walks import line_walk, run, truth_fence_crossings, truth_proximity, warehouse_walk
    from tests.test_fences import NO_HYSTERESIS, square, warehouse_fences
    from tests.test_proximity import PARKED
    from tracker.safety import CollisionEvent, FenceEvent, FenceGeometry

    stamp: dict[str, list[float]] = {}
    decide: dict[str, list[float]] = {}
    extra = 0
    for seed in seeds:
        walk = warehouse_walk(seed)
        fences = warehouse_fences()
        ev = SafetyEvaluator(fences=fences)
        events = run(ev, walk, robots=[PARKED])
        truth = [(f, typ, t) for f, typ, t in truth_fence_crossings(walk, FenceGeometry(fences))]
        truth += [
            ("agv1", typ, t)
            for typ, t in truth_proximity(walk, PARKED.x, PARKED.y, ev.settings.proximity_m + 0.5)
        ]
        got = [e for e in events if not (isinstance(e, CollisionEvent) and e.collision_type == "colliding")]
        extra += len(got) - len(truth)
        for key, typ, t in truth:
            best = None
            for e in got:
                if isinstance(e, FenceEvent) and e.fence_id == key and e.event_type == typ:
                    s_ = e.entry_time_ns if typ == "region_entry" else e.exit_time_ns
                elif isinstance(e, CollisionEvent) and e.b_id == key and e.collision_type == typ:
                    s_ = e.start_time_ns if typ == "collision_start" else e.end_time_ns
                else:
                    continue
                if best is None or abs(s_ - t) < abs(best[0] - t):
                    best = (s_, e.time_ns)
            if best is None:
                print(f"MISSING {key} {typ} at {(t - walk.t_ns[0]) / NS_PER_S:.2f} s (seed {seed})")
                continue
            stamp.setdefault(typ, []).append((best[0] - t) / NS_PER_S)
            decide.setdefault(typ, []).append((best[1] - t) / NS_PER_S)
    print(f"warehouse walk, seeds {seeds.start}-{seeds.stop - 1}: events beyond the truth's: {extra}")
    print("event            n  stamp error mean / max |.| (s)   reported after truth mean / max (s)")
    for typ in ("region_entry", "region_exit", "collision_start", "collision_end"):
        a, b = np.array(stamp.get(typ, [np.nan])), np.array(decide.get(typ, [np.nan]))
        print(
            f"{typ:16s} {a.size:2d}  {a.mean():+.2f} / {np.abs(a).max():.2f}                  {b.mean():+.2f} / {b.max():+.2f}"
        )
    for kind in ("work", "danger"):
        for name, st in (("default hysteresis", SafetySettings()), ("no hysteresis", NO_HYSTERESIS)):
            n = [
                len(run(SafetyEvaluator(st, [square(kind=kind)]), line_walk(-3, 5.0, 23, 5.0, seed=s))) - 2
                for s in range(10)
            ]
            print(
                f"edge walk ({kind}), {name}: {np.mean(n):.1f} extra events per walk (10 seeds, max {max(n)})"
            )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--persons", type=int, default=300)
    ap.add_argument("--fences", type=int, default=50)
    ap.add_argument("--robots", type=int, default=20)
    ap.add_argument("--hz", type=float, default=10.0)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--person-proximity", type=float, default=None, help="switch person–person alerts on (m)")
    ap.add_argument(
        "--timing", action="store_true", help="print timing against truth and flapping counts instead"
    )
    a = ap.parse_args()
    if a.timing:
        timing(range(5))
        return
    rng = np.random.default_rng(0)
    ev = SafetyEvaluator(SafetySettings(person_proximity_m=a.person_proximity), make_fences(a.fences, rng))
    px, py = rng.uniform(0, FLOOR[0], a.persons), rng.uniform(0, FLOOR[1], a.persons)
    ph = rng.uniform(0, 2 * np.pi, a.persons)
    rx, ry = rng.uniform(0, FLOOR[0], a.robots), rng.uniform(0, FLOOR[1], a.robots)
    rh = rng.uniform(0, 2 * np.pi, a.robots)
    pids = [f"w{i}" for i in range(a.persons)]
    rids = [f"agv{i}" for i in range(a.robots)]
    dt = 1.0 / a.hz
    ticks = int(a.seconds * a.hz)
    cpu = np.empty(ticks)
    n_events = 0
    for k in range(ticks):
        t = T0 + int(round(k * dt * NS_PER_S))
        # people wander at 1.2 m/s, robots drive at 1.5 m/s; both turn a little and bounce off the walls
        ph += rng.normal(0, 0.3, a.persons)
        px = np.clip(px + 1.2 * dt * np.cos(ph), 0, FLOOR[0])
        py = np.clip(py + 1.2 * dt * np.sin(ph), 0, FLOOR[1])
        rh += rng.normal(0, 0.1, a.robots)
        rx = np.clip(rx + 1.5 * dt * np.cos(rh), 0, FLOOR[0])
        ry = np.clip(ry + 1.5 * dt * np.sin(rh), 0, FLOOR[1])
        sig = rng.uniform(0.1, 0.4, a.persons)
        persons = [
            PersonPose(pids[i], t, float(px[i]), float(py[i]), float(sig[i])) for i in range(a.persons)
        ]
        robots = [
            RobotState(rids[j], t, float(rx[j]), float(ry[j]), float(rh[j]), 0.6) for j in range(a.robots)
        ]
        c0 = time.process_time()
        n_events += len(ev.update(t, persons, robots))
        cpu[k] = time.process_time() - c0
    share = cpu.sum() / (ticks * dt)
    print(
        f"persons {a.persons}, fences {a.fences}, robots {a.robots}, {a.hz:g} Hz, {a.seconds:g} s of floor time"
    )
    print(
        f"CPU per tick: p50 {np.percentile(cpu, 50) * 1e3:.2f} ms, p99 {np.percentile(cpu, 99) * 1e3:.2f} ms, max {cpu.max() * 1e3:.2f} ms"
    )
    print(f"CPU share of one core at real time: {share * 100:.1f} %")
    print(f"events: {n_events} ({n_events / a.seconds:.1f}/s)")


if __name__ == "__main__":
    main()
