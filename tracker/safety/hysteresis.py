"""The per-pair state machines, as pure functions over numpy arrays (one element per pair).

Fence (omlox Fence semantics), per (person, fence), with ``d`` the signed distance (m, negative
inside) after the uncertainty inflation:

1. outside → inside when ``d <= 0`` (region_entry, entry_time = this position's time);
2. inside, ``d > 0``: the exit run starts (its first time is the exit_time if it becomes an exit);
   an exit is *due* once ``d > exit_tolerance`` or the run has lasted ``tolerance_timeout``;
3. a due exit is reported after ``exit_delay`` more (region_exit, dwell = exit_time − entry_time);
4. a position back inside (``d <= 0``) cancels the run and a due exit.

Proximity, per (person, robot) or (person, person), with ``d`` the inflated distance and ``thr`` the
threshold (m): the same machine with "inside" read as "closer than thr", no exit delay, and a
``colliding`` tick every ``colliding_interval`` while it lasts.

Times are int64 ns; ``-1`` marks "not set". Nothing is changed in place: each step returns new arrays.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

UNSET = -1

I64 = NDArray[np.int64]
F64 = NDArray[np.float64]
B = NDArray[np.bool_]


class FenceState(NamedTuple):
    """Per-pair fence state; every field has the pairs' shape."""

    inside: B
    entry_ns: I64
    out_since_ns: I64  # first time of the current run outside while inside
    due_ns: I64  # time the exit became due


class FenceStep(NamedTuple):
    state: FenceState
    entered: B
    exited: B
    exit_time_ns: I64  # for exited pairs: the first time outside of the run
    entry_time_ns: I64  # for exited pairs: the entry it closes


def fence_state(shape: tuple[int, ...]) -> FenceState:
    """Everyone outside."""
    return FenceState(
        np.zeros(shape, bool),
        np.full(shape, UNSET, np.int64),
        np.full(shape, UNSET, np.int64),
        np.full(shape, UNSET, np.int64),
    )


def fence_step(
    s: FenceState,
    d: F64,
    valid: B,
    t_ns: I64,
    exit_tolerance_m: F64,
    tolerance_timeout_ns: I64,
    exit_delay_ns: I64,
) -> FenceStep:
    """One update of the fence machine (module docstring, steps 1–4).

    d: signed distances (m); valid: pairs with a position (others keep their state); t_ns: the
    position's time (ns), broadcast to d; the three hysteresis arrays broadcast to d as well.
    """
    t = np.broadcast_to(t_ns, d.shape)
    out = d > 0
    ins = valid & ~out
    entered = ins & ~s.inside
    # runs outside while inside
    running = valid & out & s.inside
    out_since = np.where(running & (s.out_since_ns == UNSET), t, s.out_since_ns)
    out_since = np.where(ins, UNSET, out_since)
    due_now = running & ((d > exit_tolerance_m) | (t - out_since >= tolerance_timeout_ns))
    due = np.where(due_now & (s.due_ns == UNSET), t, s.due_ns)
    due = np.where(ins, UNSET, due)
    exited = running & (due != UNSET) & (t - due >= exit_delay_ns)
    inside = (s.inside | entered) & ~exited
    entry = np.where(entered, t, s.entry_ns)
    new = FenceState(
        inside,
        np.where(exited, UNSET, entry),
        np.where(exited, UNSET, out_since),
        np.where(exited, UNSET, due),
    )
    return FenceStep(new, entered, exited, out_since, s.entry_ns)


class ProximityState(NamedTuple):
    """Per-pair proximity state; every field has the pairs' shape."""

    active: B
    start_ns: I64
    above_since_ns: I64  # first time of the current run above the threshold while active
    tick_ns: I64  # last colliding (or start) event time
    min_distance: F64  # smallest centre distance (m) during the alert


class ProximityStep(NamedTuple):
    state: ProximityState
    started: B
    colliding: B
    ended: B
    end_time_ns: I64  # for ended pairs: first time of the run above the threshold
    start_time_ns: I64  # for ended pairs: the start it closes
    min_distance: F64  # for ended pairs: the alert's smallest centre distance (m)


def proximity_state(shape: tuple[int, ...]) -> ProximityState:
    """No alerts."""
    return ProximityState(
        np.zeros(shape, bool),
        np.full(shape, UNSET, np.int64),
        np.full(shape, UNSET, np.int64),
        np.full(shape, UNSET, np.int64),
        np.full(shape, np.inf),
    )


def proximity_step(
    s: ProximityState,
    center_distance: F64,
    d: F64,
    threshold_m: F64,
    valid: B,
    t_ns: I64,
    end_tolerance_m: float,
    end_timeout_ns: int,
    colliding_interval_ns: int,
) -> ProximityStep:
    """One update of the proximity machine (module docstring).

    center_distance: distance of the two centres (m); d: the same after uncertainty inflation (m);
    threshold_m: broadcast to d; valid, t_ns: as in :func:`fence_step`.
    """
    t = np.broadcast_to(t_ns, d.shape)
    above = d >= threshold_m
    close = valid & ~above
    started = close & ~s.active
    running = valid & above & s.active
    above_since = np.where(running & (s.above_since_ns == UNSET), t, s.above_since_ns)
    above_since = np.where(close, UNSET, above_since)
    ended = running & ((d > threshold_m + end_tolerance_m) | (t - above_since >= end_timeout_ns))
    active = (s.active | started) & ~ended
    start = np.where(started, t, s.start_ns)
    min_d = np.where(started, np.inf, s.min_distance)
    min_d = np.where(valid & active | ended, np.minimum(min_d, center_distance), min_d)
    colliding = valid & active & ~started & (t - s.tick_ns >= colliding_interval_ns)
    tick = np.where(started | colliding, t, s.tick_ns)
    new = ProximityState(
        active,
        np.where(ended, UNSET, start),
        np.where(ended, UNSET, above_since),
        np.where(ended, UNSET, tick),
        np.where(ended, np.inf, min_d),
    )
    return ProximityStep(new, started, colliding, ended, above_since, s.start_ns, min_d)
