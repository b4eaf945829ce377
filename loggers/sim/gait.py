"""The walker's gait: the per-step vertical acceleration waveform, and the plan compiled into paths and
phases (walking bouts with their steps, stills, turns in place).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicHermiteSpline
from scipy.optimize import brentq

from loggers.sim.helpers import _wrap
from loggers.sim.params import (
    HEADING_TOL_RAD,
    MAX_ARC_FRACTION,
    MIN_LEG_M,
    MIN_STEPS,
    MIN_TURN_S,
    MISMATCH_CLIP_SIGMA,
    Scenario,
    Stop,
    Turn,
    Walk,
    WalkerParams,
)

# --------------------------------------------------------------------------------------------
# Gait waveform
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Wave:
    theta0: float  # phase of the upward zero crossing
    scale: float  # 1 / raw peak-to-valley
    w_max: float  # normalised peak
    w_min: float  # normalised valley
    phi_peak: float  # step phase (0..1) of the peak
    h2: float
    h3: float
    p3: float

    def raw(self, theta: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.sin(theta) - self.h2 * np.cos(2 * theta) + self.h3 * np.sin(3 * theta + self.p3)

    def __call__(self, phi: NDArray[np.float64]) -> NDArray[np.float64]:
        """Normalised vertical acceleration (peak-to-valley 1, zero at phase 0 and 1)."""
        return self.scale * self.raw(self.theta0 + 2 * np.pi * phi)


@lru_cache(maxsize=16)
def _wave(h2: float, h3: float, p3: float) -> _Wave:
    """One step of vertical pelvis acceleration: a peak then a valley, two zero crossings per period."""
    w = _Wave(0.0, 1.0, 0.0, 0.0, 0.0, h2, h3, p3)
    th = np.linspace(0.0, 2 * np.pi, 4097)
    v = w.raw(th)
    up = np.flatnonzero((v[:-1] < 0) & (v[1:] >= 0))
    down = np.flatnonzero((v[:-1] >= 0) & (v[1:] < 0))
    if len(up) != 1 or len(down) != 1:
        raise ValueError("gait waveform harmonics too strong: more than two zero crossings per step")
    i = int(up[0])
    theta0 = float(brentq(lambda x: float(w.raw(np.array(x))), th[i], th[i + 1]))
    fine = w.raw(theta0 + np.linspace(0.0, 2 * np.pi, 16385))
    pv = float(fine.max() - fine.min())
    return _Wave(
        theta0,
        1.0 / pv,
        float(fine.max()) / pv,
        float(fine.min()) / pv,
        float(np.argmax(fine)) / 16384.0,
        h2,
        h3,
        p3,
    )


# --------------------------------------------------------------------------------------------
# Paths and phases
# --------------------------------------------------------------------------------------------


#: Samples of the table of one smooth turn of the path.
TURN_TABLE_POINTS = 257


def _turn_table(h0: float, turn: float, length: float) -> tuple[NDArray[np.float64], ...]:
    """A smooth walking turn: curvature κ(u) = (turn/L)(1 − cos 2πu/L), so the yaw rate rises from
    and falls back to zero (no step in the gyroscope). Returns (u, dx, dy, h) tables from the start."""
    u = np.linspace(0.0, length, TURN_TABLE_POINTS)
    h = h0 + turn * (u / length - np.sin(2 * np.pi * u / length) / (2 * np.pi))
    c, s = np.cos(h), np.sin(h)
    du = np.diff(u)
    dx = np.concatenate([[0.0], np.cumsum(0.5 * (c[1:] + c[:-1]) * du)])
    dy = np.concatenate([[0.0], np.cumsum(0.5 * (s[1:] + s[:-1]) * du)])
    # trapezoid over TURN_TABLE_POINTS samples: ~1e-10 m error over a 5 m turn
    return u, dx, dy, h


class _Path:
    """A walking path of straight lines and smooth turns, parametrised by arc length."""

    def __init__(self, x: float, y: float, h: float) -> None:
        self.parts: list[
            tuple[float, float, float, float, float, tuple[NDArray[np.float64], ...] | None]
        ] = []
        self.end = (x, y, h)
        self.total = 0.0

    def add_line(self, length: float) -> None:
        x, y, h = self.end
        self.parts.append((self.total, length, x, y, h, None))
        self.total += length
        self.end = (x + length * math.cos(h), y + length * math.sin(h), h)

    def add_turn(self, turn: float, length: float) -> None:
        x, y, h = self.end
        tab = _turn_table(h, turn, length)
        self.parts.append((self.total, length, x, y, h, tab))
        self.total += length
        self.end = (x + float(tab[1][-1]), y + float(tab[2][-1]), h + turn)

    def eval(self, s: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
        s0 = np.array([p[0] for p in self.parts])
        i = np.clip(np.searchsorted(s0, s, side="right") - 1, 0, len(s0) - 1)
        x, y, h = np.empty_like(s), np.empty_like(s), np.empty_like(s)
        for k, (a, length, px, py, ph, tab) in enumerate(self.parts):
            m = i == k
            if not m.any():
                continue
            u = np.clip(s[m] - a, 0.0, length)
            if tab is None:
                x[m], y[m], h[m] = px + u * math.cos(ph), py + u * math.sin(ph), ph
            else:
                x[m] = px + np.interp(u, tab[0], tab[1])
                y[m] = py + np.interp(u, tab[0], tab[2])
                h[m] = np.interp(u, tab[0], tab[3])
        return x, y, h


def _build_path(
    start: tuple[float, float], heading: float, legs: Sequence[Walk], radius: float
) -> tuple[_Path, list[tuple[float, float]]]:
    """Lines between the targets; at each intermediate target a smooth turn (tightest radius
    ``radius``, length 2·radius·angle) until the walker faces the next target, so every target is
    passed exactly."""
    path = _Path(start[0], start[1], heading)
    ranges: list[tuple[float, float]] = []
    for j, leg in enumerate(legs):
        s_begin = path.total
        px, py, h = path.end
        qx, qy = leg.x, leg.y
        if j > 0:
            dist = math.hypot(qx - px, qy - py)
            r = min(radius, MAX_ARC_FRACTION * dist / 2.0)
            turn = float(_wrap(math.atan2(qy - py, qx - px) - h))
            if abs(turn) > HEADING_TOL_RAD and r > 0:
                for _ in range(50):
                    length = 2.0 * r * abs(turn)
                    tab = _turn_table(h, turn, length)
                    ex, ey = px + float(tab[1][-1]), py + float(tab[2][-1])
                    # turn further until the end heading h + turn points at the target
                    new = turn + float(_wrap(math.atan2(qy - ey, qx - ex) - (h + turn)))
                    if abs(new - turn) < 1e-12:
                        break
                    turn = new
                path.add_turn(turn, 2.0 * r * abs(turn))
        px, py, _ = path.end
        path.end = (px, py, math.atan2(qy - py, qx - px))
        path.add_line(math.hypot(qx - px, qy - py))
        path.end = (qx, qy, path.end[2])
        ranges.append((s_begin, path.total))
    return path, ranges


@dataclass
class _Phase:
    """One stretch of the plan: 'still', 'turn' or 'walk', from t0 to t1 (s from the start)."""

    kind: str
    t0: float
    t1: float
    x: float = 0.0
    y: float = 0.0
    heading: float = 0.0
    delta: float = 0.0
    walk: _WalkBout | None = None


@dataclass
class _WalkBout:
    path: _Path
    t_knots: NDArray[np.float64]  # (n+1,) step boundaries, s
    s_knots: NDArray[np.float64]  # (n+1,) arc length at the boundaries
    lengths: NDArray[np.float64]
    durations: NDArray[np.float64]
    d: NDArray[np.float64]  # peak-to-valley per step
    mismatch: NDArray[np.float64]
    spline: CubicHermiteSpline


def _make_bout(
    t0: float,
    start: tuple[float, float],
    heading: float,
    legs: Sequence[Walk],
    walker: WalkerParams,
    rng: np.random.Generator,
) -> _WalkBout:
    """Steps of one walking bout: lengths from speed (with wobble and ramps), scaled to the path."""
    path, leg_ranges = _build_path(start, heading, legs, walker.turn_radius_m)
    total = path.total
    bounds = np.array([b for _, b in leg_ranges])

    def speed_at(s: float) -> float:
        j = min(int(np.searchsorted(bounds, s, side="right")), len(legs) - 1)
        a, b = leg_ranges[j]
        leg = legs[j]
        v1 = leg.speed if leg.speed_end is None else leg.speed_end
        u = 0.0 if b <= a else min(max((s - a) / (b - a), 0.0), 1.0)
        return leg.speed + (v1 - leg.speed) * u

    ramp = walker.ramp_factors
    raw_len: list[float] = []
    raw_dur: list[float] = []
    pos, wob = 0.0, 0.0
    nominal = walker.step_length(max(leg.speed for leg in legs))
    while pos < total + 2 * nominal or len(raw_len) < MIN_STEPS + 2 * len(ramp):
        wob = walker.speed_wobble_corr * wob + math.sqrt(1 - walker.speed_wobble_corr**2) * float(
            rng.normal(0.0, walker.speed_wobble)
        )
        v = speed_at(min(pos, total)) * math.exp(wob)
        length = walker.step_length(v)
        i = len(raw_len)
        factor = ramp[i] if i < len(ramp) else 1.0
        raw_len.append(length * factor)
        raw_dur.append(length / v)
        pos += length * factor
    lens = np.asarray(raw_len)
    durs = np.asarray(raw_dur)
    # choose the step count whose end-ramped sum is closest to the path length
    best_n, best_err = MIN_STEPS, math.inf
    for n in range(MIN_STEPS, len(lens) + 1):
        e = _end_ramp(n, ramp)
        err = abs(float(np.sum(lens[:n] * e)) - total)
        if err < best_err:
            best_n, best_err = n, err
    n = best_n
    lengths = lens[:n] * _end_ramp(n, ramp)
    lengths *= total / float(np.sum(lengths))
    durations = durs[:n]
    mismatch = np.clip(
        rng.normal(0.0, walker.step_mismatch, n),
        -MISMATCH_CLIP_SIGMA * walker.step_mismatch,
        MISMATCH_CLIP_SIGMA * walker.step_mismatch,
    )
    d = (lengths / (walker.beta * (1.0 + mismatch))) ** 4  # Eq. 4 inverted: D = (L / (β(1+m)))⁴
    t_knots = t0 + np.concatenate([[0.0], np.cumsum(durations)])
    s_knots = np.concatenate([[0.0], np.cumsum(lengths)])
    s_knots[-1] = total
    vbar = lengths / durations
    deriv = np.zeros(n + 1)
    deriv[1:-1] = 0.5 * (vbar[:-1] + vbar[1:])
    deriv[1:-1] = np.minimum(deriv[1:-1], 3.0 * np.minimum(vbar[:-1], vbar[1:]))  # keep it monotone
    spline = CubicHermiteSpline(t_knots, s_knots, deriv)
    return _WalkBout(path, t_knots, s_knots, lengths, durations, d, mismatch, spline)


def _end_ramp(n: int, ramp: tuple[float, ...]) -> NDArray[np.float64]:
    e = np.ones(n)
    for j, f in enumerate(ramp[: max(0, n - len(ramp))]):
        e[n - 1 - j] = f
    return e


def _compile(sc: Scenario, rng: np.random.Generator) -> list[_Phase]:
    """The plan as phases in time: stills, turns in place, walking bouts (turns inserted before a
    bout that does not start facing its first target)."""
    w = sc.walker
    phases: list[_Phase] = []
    t = 0.0
    x, y = sc.start_xy
    h = math.radians(sc.start_heading_deg)
    plan = list(sc.plan)
    i = 0
    rate_default = math.radians(w.turn_rate_deg_s)

    def add_turn(delta: float, rate: float) -> None:
        nonlocal t, h
        dur = max(abs(delta) / rate, MIN_TURN_S)
        phases.append(_Phase("turn", t, t + dur, x, y, h, delta))
        t += dur
        h = h + delta

    while i < len(plan):
        leg = plan[i]
        if isinstance(leg, Stop):
            phases.append(_Phase("still", t, t + leg.seconds, x, y, h))
            t += leg.seconds
            i += 1
        elif isinstance(leg, Turn):
            rate = rate_default if leg.rate_deg_s is None else math.radians(leg.rate_deg_s)
            add_turn(math.radians(leg.angle_deg), rate)
            i += 1
        else:
            legs: list[Walk] = []
            px, py = x, y
            while i < len(plan) and isinstance(plan[i], Walk):
                wl = plan[i]
                assert isinstance(wl, Walk)
                if math.hypot(wl.x - px, wl.y - py) >= MIN_LEG_M:
                    legs.append(wl)
                    px, py = wl.x, wl.y
                i += 1
            if not legs:
                continue
            delta = float(_wrap(math.atan2(legs[0].y - y, legs[0].x - x) - h))
            if abs(delta) > HEADING_TOL_RAD:
                add_turn(delta, rate_default)
            h = math.atan2(legs[0].y - y, legs[0].x - x)
            bout = _make_bout(t, (x, y), h, legs, w, rng)
            t1 = float(bout.t_knots[-1])
            phases.append(_Phase("walk", t, t1, x, y, h, walk=bout))
            t = t1
            x, y = legs[-1].x, legs[-1].y
            h = bout.path.end[2]
    if not phases:
        raise ValueError("scenario plan is empty")
    return phases
