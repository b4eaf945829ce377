"""β from UWB chords, Section III.C, Eq. 5: β = |UWB chord| / Σ (a_M − a_m)^¼ u(θ) over a window.

Pure functions; :class:`tracker.person.PersonTracker` collects the steps of a window and the UWB
positions at its ends, and :class:`tracker.steps.BetaLearner` pools the windows' samples.
Frames: GF (m); headings θ (rad).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from tracker.settings import TrackerSettings
from tracker.steps import RawStep


def pdr_chord(steps: Sequence[tuple[RawStep, float]]) -> float:
    """Eq. 5 without β: |Σ_k q_k u(θ_k)|, q_k = (a_M − a_m)^¼ of step k, u(θ) = (cos θ, sin θ).

    steps: (step, θ at mid-step (rad, GF)) of the window; a_M, a_m in m/s². Returns m/β (the
    PDR's chord is β times it).
    """
    q = np.array([max(r.a_max - r.a_min, 0.0) ** 0.25 for r, _ in steps])
    th = np.array([m for _, m in steps])
    return float(np.hypot(np.sum(q * np.cos(th)), np.sum(q * np.sin(th))))


def chord_needed(sig_a: float, s: TrackerSettings) -> float:
    """The PDR chord (m) a window needs to measure β: max(``beta_min_chord_m``,
    √2·σ_a / ``beta_max_rel_sigma``), σ_a the noise of the averaged fixes at its start (m)."""
    return max(s.beta_min_chord_m, math.sqrt(2.0) * sig_a / s.beta_max_rel_sigma)


def window_beta(
    pa: tuple[float, float], sig_a: float, pb: NDArray[np.float64], sig_b: float, chord_pdr: float
) -> tuple[float, float] | None:
    """Eq. 5, Section III.C: β_n = |d| / chord_pdr with the debiased UWB chord
    |d|² = |p_b − p_a|² − 2(σ_a² + σ_b²) (E|d + n|² = |d|² + 2(σ_a² + σ_b²) for end noises of σ per
    axis).

    pa: (x, y) UWB position at the window's start (m, GF); sig_a: its σ (m); pb: (2,) at its end;
    sig_b: its σ (m); chord_pdr: :func:`pdr_chord` of the window. Returns (β_n, relative σ of
    the UWB chord), or None when the debiased chord is not positive.
    """
    xa, ya = pa
    chord2 = (pb[0] - xa) ** 2 + (pb[1] - ya) ** 2 - 2.0 * (sig_a**2 + sig_b**2)
    if chord2 <= 0.0:
        return None
    chord = math.sqrt(chord2)
    return chord / chord_pdr, math.sqrt(sig_a**2 + sig_b**2) / chord


#: A UWB position query: phone time (ns) -> ((2,) m GF, σ m, n) or None (:class:`UwbHistory`).
PositionAt = Callable[[int], "tuple[NDArray[np.float64], float, int] | None"]


@dataclass
class BetaWindows:
    """The β windows' state: the steps of the window being collected (step, Θ at mid-step rad),
    and the closed windows waiting for the UWB position at their end
    (t_a ns, t_b ns, PDR chord m/β, x_a m, y_a m) with σ_a (m) by (t_a, t_b)."""

    steps: list[tuple[RawStep, float]] = field(default_factory=list)
    closed: deque[tuple[int, int, float, float, float]] = field(default_factory=deque)
    sigma_a: dict[tuple[int, int], float] = field(default_factory=dict)


def close_window(
    w: BetaWindows, pos_at: PositionAt, noise_known: bool, beta: float, s: TrackerSettings
) -> None:
    """Close a β window once it is long enough for its UWB chord to measure β (Eq. 5).

    The length is judged on the PDR's own chord (β·Σq·u(θ)), never on the UWB chord: choosing
    windows by their noisy UWB chord would keep the ones that noise lengthened and bias β up (at
    1 Hz fixes with 1 m noise by 30 %). A window needs ``beta_window_steps`` steps close to each
    other (``beta_max_step_gap_s``) and a PDR chord of :func:`chord_needed`, so noisy fixes make
    longer windows. pos_at: UWB position query; noise_known: the fix noise has been learned;
    beta: the current β. Mutates ``w``.
    """
    steps = w.steps
    if len(steps) < s.beta_window_steps:
        return
    # A window must be one continuous walk: steps close to each other.
    for i in range(1, len(steps)):
        if steps[i][0].t_start_ns - steps[i - 1][0].t_end_ns > s.beta_max_step_gap_s * 1e9:
            del steps[:i]
            return
    ta, tb = steps[0][0].t_start_ns, steps[-1][0].t_end_ns
    chord_pdr = pdr_chord(steps)
    pa = pos_at(ta)
    if pa is None or not noise_known:
        del steps[0]
        return
    if beta * chord_pdr < chord_needed(pa[1], s):
        if len(steps) > s.beta_max_window_steps:
            del steps[0]
        return
    w.closed.append((ta, tb, chord_pdr, float(pa[0][0]), float(pa[0][1])))
    w.sigma_a[(ta, tb)] = pa[1]
    steps.clear()


def due_samples(
    w: BetaWindows, now: int, pos_at: PositionAt, sigma_default: float, s: TrackerSettings
) -> Iterator[tuple[int, tuple[float, float]]]:
    """The closed windows whose end is ``chord_end_halfwidth_s`` behind now (ns): (t_b ns,
    :func:`window_beta` sample) for each that gives one. sigma_default: σ_a (m) of a window that
    has none. Mutates ``w``."""
    hw = int(s.chord_end_halfwidth_s * 1e9)
    while w.closed and w.closed[0][1] + hw <= now:
        ta, tb, chord_pdr, xa, ya = w.closed.popleft()
        sig_a = w.sigma_a.pop((ta, tb), sigma_default)
        pb = pos_at(tb)
        if pb is None or chord_pdr <= 0:
            continue
        sample = window_beta((xa, ya), sig_a, pb[0], pb[1], chord_pdr)
        if sample is not None:
            yield tb, sample
