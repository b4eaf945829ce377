"""Walks with ground truth for the safety tests: the simulator's warehouse walk and hand-made edge
walks, noisy positions as a tracker would give them, and truth events from the true path."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from loggers.sim import simulate, warehouse_aisles
from tracker.safety import FenceGeometry, PersonPose, RobotState, SafetyEvaluator, SafetyEvent
from tracker.units import NS_PER_S

#: Position rate of the evaluated track (Hz): the tracker's fused poses come at steps and UWB fixes.
RATE_HZ = 10.0
#: 1σ of the noisy position per axis (m) and its correlation time (s): the fused track's error wanders
#: slowly (the EKF smooths UWB noise), it does not jump independently at every sample.
NOISE_SIGMA_M = 0.2
NOISE_TAU_S = 1.0


@dataclass(frozen=True)
class Walk:
    """A true path (t_ns, x, y at TRUTH rate or finer) and the noisy 10 Hz positions of it."""

    t_ns: NDArray[np.int64]
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    est_t_ns: NDArray[np.int64]
    est_x: NDArray[np.float64]
    est_y: NDArray[np.float64]


def ar1_noise(
    n: int, dt: float, rng: np.random.Generator, sigma: float = NOISE_SIGMA_M, tau: float = NOISE_TAU_S
) -> NDArray[np.float64]:
    """(n,) stationary AR(1) noise with standard deviation sigma (m) and correlation time tau (s)."""
    a = np.exp(-dt / tau)
    e = rng.normal(0.0, sigma * np.sqrt(1 - a * a), n)
    out = np.empty(n)
    out[0] = rng.normal(0.0, sigma)
    for k in range(1, n):
        out[k] = a * out[k - 1] + e[k]
    return out


def noisy(
    t_ns: NDArray[np.int64],
    x: NDArray[np.float64],
    y: NDArray[np.float64],
    seed: int,
    sigma: float = NOISE_SIGMA_M,
) -> Walk:
    """Sample a true path at RATE_HZ and add AR(1) noise (seeded)."""
    rng = np.random.default_rng(seed)
    step = int(NS_PER_S / RATE_HZ)
    et = np.arange(t_ns[0], t_ns[-1] + 1, step, dtype=np.int64)
    ex = np.interp(et, t_ns, x) + ar1_noise(et.size, 1 / RATE_HZ, rng, sigma)
    ey = np.interp(et, t_ns, y) + ar1_noise(et.size, 1 / RATE_HZ, rng, sigma)
    return Walk(t_ns, x, y, et, ex, ey)


def warehouse_walk(seed: int = 0) -> Walk:
    """The simulator's warehouse_aisles walk (150 s through three aisles), truth at 100 Hz."""
    rec = simulate(warehouse_aisles(seed), seed=seed)
    tr = rec.truth
    return noisy(tr.t_ns, tr.x, tr.y, seed + 100)


def line_walk(
    x0: float,
    y0: float,
    x1: float,
    y1: float,
    speed: float = 1.2,
    seed: int = 0,
    t0_ns: int = 1_700_000_000 * NS_PER_S,
) -> Walk:
    """A straight walk from (x0, y0) to (x1, y1) (m) at ``speed`` (m/s), truth at 100 Hz."""
    dur = float(np.hypot(x1 - x0, y1 - y0) / speed)
    tt = np.arange(0.0, dur + 1e-9, 0.01)
    u = tt / dur
    return noisy(
        t0_ns + np.round(tt * NS_PER_S).astype(np.int64), x0 + u * (x1 - x0), y0 + u * (y1 - y0), seed
    )


def run(
    ev: SafetyEvaluator,
    walk: Walk,
    person: str = "p1",
    sigma: float = NOISE_SIGMA_M,
    robots: Sequence[RobotState] = (),
) -> list[SafetyEvent]:
    """Feed the noisy positions one tick at a time (robots re-sent every tick, as a fleet would)."""
    out: list[SafetyEvent] = []
    for t, x, y in zip(walk.est_t_ns, walk.est_x, walk.est_y, strict=True):
        rs = [RobotState(r.id, int(t), r.x, r.y, r.heading_rad, r.radius_m) for r in robots]
        out += ev.update(int(t), [PersonPose(person, int(t), float(x), float(y), sigma)], rs)
    return out


def truth_fence_crossings(walk: Walk, geo: FenceGeometry) -> list[tuple[str, str, int]]:
    """(fence_id, 'region_entry'|'region_exit', t_ns) of the true path, no hysteresis, no uncertainty."""
    inside = geo.signed_distance(walk.x, walk.y) <= 0
    out: list[tuple[str, str, int]] = []
    for j, f in enumerate(geo.fences):
        col = inside[:, j]
        if col[0]:
            out.append((f.id, "region_entry", int(walk.t_ns[0])))
        for k in np.nonzero(col[1:] != col[:-1])[0] + 1:
            out.append((f.id, "region_entry" if col[k] else "region_exit", int(walk.t_ns[k])))
    return out


def truth_proximity(walk: Walk, rx: float, ry: float, threshold_m: float) -> list[tuple[str, int]]:
    """('collision_start'|'collision_end', t_ns) of the true path against a parked robot."""
    close = np.hypot(walk.x - rx, walk.y - ry) < threshold_m
    out: list[tuple[str, int]] = []
    if close[0]:
        out.append(("collision_start", int(walk.t_ns[0])))
    for k in np.nonzero(close[1:] != close[:-1])[0] + 1:
        out.append(("collision_start" if close[k] else "collision_end", int(walk.t_ns[k])))
    return out
