"""A second, independent walk simulator: a check of the tracker on data ``loggers.sim`` did not make.

    python scripts/second_sim.py [--seeds 0,1] [--out DIR] [--only TEXT] [--setting NAME=VALUE ...]

The tracker is tuned on real walks and checked on the bench's own simulator; a second simulator,
written apart from it with other choices at every step, shows what holds on walks neither was
tuned on. Everything here is its own: a walker who steers toward waypoints of a warehouse loop at
a speed that wanders and pauses, a gait whose step length grows with speed, body accelerations of
sinusoids at the step and stride frequencies, a pelvis that yaws and rolls at the stride, a phone
on the belt (upright, screen out), held in front (screen up, tilted) or in a trouser pocket
(upside down, on its edge), sensor biases and noise, a hard-iron offset and a rack that disturbs
the field, per-sensor time jitter, Sensor Logger push JSON Lines, and UWB fixes with a clock 40 ms
ahead, white or first-order Gauss-Markov noise, NLOS outliers and an optional lag.

Each walk is tracked by ``humantrack track``'s code (:func:`server.cli.track.track`, offline) and
scored as the live map is ("time": the fused pose against where the walker was at its time), beside
the fixes alone (each against where the walker was at the fix's true time; in an outage there are
none to score, while the fused track goes on with the PDR). ``--setting`` runs a
second column with TrackerSettings fields changed (``uwb_corr_learn=false``), to compare.
Prints a row per walk and the mean ratio per variant.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tracker.feeding import feed_offline  # noqa: E402
from tracker.formats import read_phone, read_site, read_uwb  # noqa: E402
from tracker.person import PersonTracker  # noqa: E402
from tracker.settings import TrackerSettings  # noqa: E402

G = 9.81
T0_NS = 1_750_000_000_000_000_000
FS_HZ = 100.0
#: the UWB master's clock minus the phone's (ns): the fixes' times are the master's
CLOCK_OFFSET_NS = 40_000_000
#: the loop's waypoints (m): a long aisle, a cross aisle, a dog-leg and a diagonal back
LOOP = ((2, 2), (28, 2), (28, 9), (15, 9), (15, 16), (3, 16), (2, 9))
SITE = {
    "anchors": [
        {"id": f"A{i}", "x": x, "y": y, "z": 3.0}
        for i, (x, y) in enumerate(((0, 0), (30, 0), (30, 18), (0, 18)))
    ]
}


@dataclass(frozen=True)
class Variant:
    """One kind of walk: the phone's carry and the fixes' rate, noise (m per axis), correlation
    time (s, 0 white), lag (s), outlier share and an outage (no fixes for outage_s from a
    third of the walk on); the phone's rate (FS_HZ / phone_every) and whether it sends the
    accelerometer split into gravity and the rest (Android's calibrated sensors)."""

    name: str
    mount: str = "belt"
    rate_hz: float = 10.0
    sigma_m: float = 0.25
    corr_s: float = 0.0
    lag_s: float = 0.0
    outliers: float = 0.03
    outage_s: float = 0.0
    phone_every: int = 1
    split: bool = False


VARIANTS = (
    Variant("belt, white"),
    Variant("front, white", mount="front"),
    Variant("pocket, white", mount="pocket"),
    Variant("belt, lag 0.15 s", lag_s=0.15),
    Variant("front, σ 0.1 m", mount="front", sigma_m=0.1),
    Variant("belt, 5 Hz σ 0.2 m", rate_hz=5.0, sigma_m=0.2),
    Variant("belt, 1 Hz σ 1 m", rate_hz=1.0, sigma_m=1.0),
    Variant("belt, correlated 0.5 s", corr_s=0.5),
    Variant("belt, correlated 1 s", corr_s=1.0),
    Variant("belt, correlated 2 s", corr_s=2.0),
    Variant("front, correlated 1 s, lag 0.1 s", mount="front", corr_s=1.0, lag_s=0.1),
    Variant("pocket, correlated 1 s", mount="pocket", corr_s=1.0),
    Variant("belt, phone at 50 Hz", phone_every=2),
    Variant("front, phone at 50 Hz, split", mount="front", phone_every=2, split=True),
    Variant("pocket, accelerometer split", mount="pocket", split=True),
    Variant("belt, a 30 s outage", outage_s=30.0),
    Variant("front, a 60 s outage", mount="front", outage_s=60.0),
)


def _rot(axis: int, a: float) -> NDArray[np.float64]:
    c, s = math.cos(a), math.sin(a)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


#: phone frame → body frame (forward, left, up) for each carry
MOUNTS = {
    "belt": _rot(0, math.radians(8)) @ np.array([[0, 0, -1], [-1, 0, 0], [0, 1, 0.0]]),
    "front": _rot(0, math.radians(-35)) @ np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]]),
    "pocket": _rot(1, math.radians(15)) @ np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0.0]]),
}


def walk(rng: np.random.Generator, laps: int = 3) -> tuple[NDArray[np.float64], ...]:
    """Times (s), positions (m), heading (rad, unwrapped) and speed (m/s) at FS_HZ: standing 8 s,
    ``laps`` loops of LOOP (waypoints jittered 0.3 m) with three pauses, standing at the end."""
    wps = [(x + rng.normal(0, 0.3), y + rng.normal(0, 0.3)) for _ in range(laps) for x, y in LOOP] + [LOOP[0]]
    dt = 1.0 / FS_HZ
    x, y = wps[0]
    psi = math.atan2(wps[1][1] - y, wps[1][0] - x)
    v, t = 0.0, 0.0
    rows: list[tuple[float, float, float, float, float]] = []

    def stand(seconds: float) -> None:
        nonlocal x, y, v, t
        for _ in range(int(seconds * FS_HZ)):
            v = max(0.0, v - 2.0 * dt)
            x, y = x + v * math.cos(psi) * dt, y + v * math.sin(psi) * dt
            rows.append((t, x, y, psi, v))
            t += dt

    stand(8.0)
    base_v = rng.uniform(1.1, 1.45)
    pauses = set(rng.choice(np.arange(2, len(wps) - 1), size=3, replace=False).tolist())
    k = 1
    while k < len(wps):
        tx, ty = wps[k]
        if math.hypot(tx - x, ty - y) < 0.4:
            if k in pauses:
                stand(rng.uniform(3.0, 8.0))
            k += 1
            continue
        err = (math.atan2(ty - y, tx - x) - psi + math.pi) % (2 * math.pi) - math.pi
        psi += max(-1.6, min(1.6, 3.0 * err)) * dt
        want = base_v * (1 + 0.08 * math.sin(2 * math.pi * t / 23.0)) * (0.75 if abs(err) > 0.6 else 1.0)
        v += max(-1.5 * dt, min(1.5 * dt, want - v))
        x, y = x + v * math.cos(psi) * dt, y + v * math.sin(psi) * dt
        rows.append((t, x, y, psi, v))
        t += dt
    stand(6.0)
    a = np.array(rows)
    return a[:, 0], a[:, 1], a[:, 2], np.unwrap(a[:, 3]), a[:, 4]


def write_walk(out: Path, var: Variant, seed: int) -> None:
    """phone.jsonl, uwb.csv, site.json and truth.csv of one walk into ``out``."""
    rng = np.random.default_rng(seed)
    t, x, y, psi, v = walk(rng)
    n, dt = len(t), 1.0 / FS_HZ
    step_len = np.where(v > 0.05, 0.35 + 0.3 * v, 0.0)
    phase = np.cumsum(np.where(v > 0.05, v / np.maximum(step_len, 1e-3), 0.0)) * dt  # steps
    amp = np.clip(v / 1.3, 0, 1.3)
    a_up = 2.8 * amp**2 * np.sin(2 * math.pi * phase)
    a_fwd = 1.3 * amp * np.sin(2 * math.pi * phase + 1.2) + np.gradient(v, dt)
    a_lat = 0.7 * amp * np.sin(math.pi * phase)
    yaw = psi + math.radians(6.0) * amp * np.sin(math.pi * phase + 0.4)
    roll = math.radians(3.0) * amp * np.sin(math.pi * phase)
    c, s, psid = np.cos(psi), np.sin(psi), np.gradient(psi, dt)
    force = np.stack(
        [a_fwd * c - a_lat * s - v * psid * s, a_fwd * s + a_lat * c + v * psid * c, a_up + G], axis=1
    )
    M = MOUNTS[var.mount]
    field = np.array([0.0, 22.0, -42.0])
    hard = rng.normal(0, 15, 3)
    yaw_dot, roll_dot = np.gradient(yaw, dt), np.gradient(roll, dt)
    acc, gyr, mag, grav = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    for i in range(n):
        body = _rot(2, yaw[i]) @ _rot(0, roll[i])  # body → world
        phone = body @ M  # phone → world
        acc[i] = phone.T @ force[i]
        grav[i] = phone.T @ np.array([0.0, 0.0, G])
        gyr[i] = M.T @ (np.array([roll_dot[i], 0.0, 0.0]) + body.T @ np.array([0.0, 0.0, yaw_dot[i]]))
        rack = np.array([12.0, -8.0, 5.0]) if 10 < x[i] < 14 and y[i] < 4 else 0.0
        mag[i] = phone.T @ (field + rack) + hard
    acc += rng.normal(0, 0.06, 3) + rng.normal(0, 0.08, (n, 3))
    gyr += rng.normal(0, 0.008, 3) + rng.normal(0, 0.01, (n, 3))
    mag += rng.normal(0, 0.6, (n, 3))
    tn = T0_NS + np.round(t * 1e9).astype(np.int64)
    stamps = [np.sort(tn + rng.integers(-300_000, 300_000, n)) for _ in range(3)]
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "phone.jsonl", "w", encoding="utf-8") as fh:
        per = int(FS_HZ)
        e = var.phone_every
        if var.split:  # Android's calibrated accelerometer (gravity removed) and its gravity sensor
            accel = [("accelerometer", stamps[0], acc - grav, e), ("gravity", stamps[0], grav, e)]
        else:
            accel = [("totalacceleration", stamps[0], acc, e)]
        sensors = [*accel, ("gyroscope", stamps[1], gyr, e), ("magnetometer", stamps[2], mag, 2 * e)]
        for m, i0 in enumerate(range(0, n, per), 1):
            payload = [
                {"name": name, "time": int(ts[i]), "values": {"x": vv[i, 0], "y": vv[i, 1], "z": vv[i, 2]}}
                for name, ts, vv, every in sensors
                for i in range(i0, min(n, i0 + per))
                if i % every == 0
            ]
            fh.write(
                json.dumps(
                    {"messageId": m, "sessionId": "second-sim", "deviceId": "phone", "payload": payload}
                )
            )
            fh.write("\n")
    tf = np.arange(t[0] + 0.3, t[-1] - 0.3, 1.0 / var.rate_hz)
    tf = tf + rng.normal(0, 0.004, len(tf))
    k = len(tf)
    w = rng.normal(0, var.sigma_m, (k, 2))
    if var.corr_s > 0:
        r = math.exp(-1.0 / (var.rate_hz * var.corr_s))
        e = np.empty_like(w)
        e[0] = w[0]
        for j in range(1, k):
            e[j] = r * e[j - 1] + math.sqrt(1 - r * r) * w[j]
    else:
        e = w
    fx, fy = np.interp(tf - var.lag_s, t, x) + e[:, 0], np.interp(tf - var.lag_s, t, y) + e[:, 1]
    bad = rng.random(k) < var.outliers
    ang, dist = rng.uniform(0, 2 * math.pi, bad.sum()), rng.uniform(1.0, 3.0, bad.sum())
    fx[bad] += dist * np.cos(ang)
    fy[bad] += dist * np.sin(ang)
    if var.outage_s:
        gone = (tf >= t[-1] / 3) & (tf < t[-1] / 3 + var.outage_s)
        tf, fx, fy, k = tf[~gone], fx[~gone], fy[~gone], int((~gone).sum())
    t_master = T0_NS + np.round(tf * 1e9).astype(np.int64) + CLOCK_OFFSET_NS
    with open(out / "uwb.csv", "w", encoding="utf-8") as fh:
        fh.write("time_ns,tag,x,y\n")
        fh.writelines(f"{t_master[j]},T1,{fx[j]:.3f},{fy[j]:.3f}\n" for j in range(k))
    (out / "site.json").write_text(json.dumps(SITE), encoding="utf-8")
    np.save(out / "truth.npy", np.stack([tn.astype(np.float64), x, y], axis=1))


def score(d: Path, settings: TrackerSettings) -> tuple[float, float]:
    """(fused, fixes alone) mean error (m) of a walk tracked offline with ``settings``."""
    rec, uwb, site = read_phone(d / "phone.jsonl"), read_uwb(d / "uwb.csv"), read_site(d / "site.json")
    fixes = next(iter(uwb.fixes.values()))
    out = feed_offline(PersonTracker(settings, site), rec.chunks.values(), fixes, None, 0)
    truth = np.load(d / "truth.npy")
    f = np.array([(p.t_ns, p.x, p.y) for p in out.poses if p.source == "fused"], dtype=float)
    fused = np.hypot(
        f[:, 1] - np.interp(f[:, 0], truth[:, 0], truth[:, 1]),
        f[:, 2] - np.interp(f[:, 0], truth[:, 0], truth[:, 2]),
    )
    tu = fixes.t_ns.astype(float) - CLOCK_OFFSET_NS
    alone = np.hypot(
        fixes.x - np.interp(tu, truth[:, 0], truth[:, 1]), fixes.y - np.interp(tu, truth[:, 0], truth[:, 2])
    )
    return float(fused.mean()), float(alone.mean())


def _setting(text: str) -> tuple[str, object]:
    name, _, value = text.partition("=")
    return name, json.loads(value)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", default="0,1", help="comma-separated seeds (default 0,1)")
    p.add_argument("--out", help="keep the walks in this folder (default: a temporary one)")
    p.add_argument("--only", default="", help="only the walks whose name holds this text")
    p.add_argument(
        "--setting",
        action="append",
        type=_setting,
        default=[],
        metavar="NAME=VALUE",
        help="a TrackerSettings field for a second column, VALUE as JSON (repeatable)",
    )
    args = p.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    base = TrackerSettings()
    other = replace(base, **dict(args.setting)) if args.setting else None
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.out or tmp)
        head = f"{'walk':42s} {'fixes':>6s} {'fused':>6s} {'ratio':>6s}"
        print(
            head
            + (
                f" {'fused*':>7s} {'ratio*':>7s}   * with " + " ".join(f"{k}={v}" for k, v in args.setting)
                if other
                else ""
            )
        )
        for var in (v for v in VARIANTS if args.only in v.name):
            ratios, others = [], []
            for seed in seeds:
                d = root / f"{var.name.replace(' ', '_').replace(',', '')}_{seed}"
                write_walk(d, var, seed)
                fused, alone = score(d, base)
                ratios.append(fused / alone)
                line = f"{var.name + f' (seed {seed})':42s} {alone:6.3f} {fused:6.3f} {fused / alone:6.2f}"
                if other is not None:
                    fused2, _ = score(d, other)
                    others.append(fused2 / alone)
                    line += f" {fused2:7.3f} {fused2 / alone:7.2f}"
                print(line, flush=True)
            tail = f"  mean {np.mean(ratios):.2f}" + (f"   * {np.mean(others):.2f}" if others else "")
            print(f"{'':42s}{tail}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
