"""β from UWB chords, Section III.C, Eq. 5: β = |UWB chord| / Σ (a_M − a_m)^¼ u(θ) over a window.

Pure functions; :class:`tracker.person.PersonTracker` collects the steps of a window and the UWB
positions at its ends, and :class:`tracker.steps.BetaLearner` pools the windows' samples.
Frames: GF (m); headings θ (rad).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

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
