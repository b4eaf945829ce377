"""Where the fixes sit on the walker's body while walking, learned from the data (issue 9, item 3).

A UWB fix is not the body centre's position. The blinker is worn off-centre (a lever arm),
the body shadows the anchors ahead of the walker and lengthens their ranges (the fix falls back),
and the master's latency and smoothing report where the tag was a moment ago (at walking speed v,
a lag τ is an offset of −v·τ along the walk). All three are, while walking, an offset of the fix
in the walker's own frame: b = (b_along, b_cross) (m; b_along < 0: the fix trails the walker).
A fixed lever arm is a guess at b; this module learns it.

b shows only where the walker turns: on a straight walk it is a constant that moves every fix the
same way. So it is learned from the fix-to-fix displacement that the PDR cannot explain, over pairs
of fixes about ``fix_offset_pair_s`` apart (k: the pair's later fix, j: its earlier one):

    e = (z_k − z_j) − (P_k − P_j) = (R(θ_k) − R(θ_j))·b + (s + ω·J)·(P_k − P_j) + n_k − n_j,

P the fused filter's path (its step displacements with the fused heading, integrated), θ its
heading (θ_k: θ_j plus the gyroscope's turn from j to k, ``fix_offset_gyro_turn``),
R(θ)·b = b_along·(cos θ, sin θ) + b_cross·(−sin θ, cos θ), J the 90° rotation, and s, ω the PDR's
scale and heading errors (a β a little off, a heading a little off). Differences remove
where the path started and the PDR's slow random walk, which would otherwise pass for an offset;
what is left is white: the two fixes' noise and a second of PDR. Why the gyroscope's turn and not
the fused heading's: the fused heading is corrected by the same fixes. At a turn, fixes that trail
the walker pull the position back, and the position-heading covariance turns the heading with it:
the fused heading's turn lags with the fixes, R(θ_k) − R(θ_j) shrinks, and the offset hides in the
heading (the bench's hand-held walk with fixes 0.6 s late: b_along −0.27 to −0.61 m learned, −0.46
to −0.69 from the gyroscope's turn; fused/UWB-only 0.83 → 0.69). Each pair adds its normal
equations to a least squares in (b, s, ω) whose information fades with a half-life of
``fix_offset_half_life_s``; pairs farther than ``fix_offset_outlier_sigmas`` robust σ from the
current fit are left out (NLOS). The noise σ_e is the running robust spread of the pairs'
residuals, so the covariance of b̂ is σ_e²·(information)⁻¹.

The least squares carries a prior on b: the lever arm, (−``lever_arm_m``, 0), within
``fix_offset_prior_sigma_m``; so b̂ (its posterior mean) leaves the prior only as fast as the turns
of the walk show it, with no switch to flip. It is clipped to the physical range: behind the body
centre by up to ``fix_offset_max_m``, ahead by at most ``fix_offset_max_ahead_m``. The cross-track
component is applied only with ``fix_offset_cross``. b̂ is applied while the walker walks (a lag is
nothing standing still; with ``fix_offset_standing`` standing too) by moving each fix by
R(θ)·(b_prior − b̂) before Eq. 12.

Written in complex numbers, the model is e = g₁·β + g₂·γ with β = b_along + i·b_cross,
γ = s + i·ω, g₁ = e^{iθ_k} − e^{iθ_j} and g₂ = ΔP as complex numbers: the four real unknowns are
two complex ones, and the least squares is a 2×2 Hermitian system in scalars.

Pure given its inputs: the same fixes and path in the same order give the same offset, whatever the
chunking or delivery speed.
"""

from __future__ import annotations

import math
from collections import deque

from tracker.settings import TrackerSettings
from tracker.types import TrackerEvent
from tracker.windows import SortedWindow


def pair_regressors(th_j: float, th_k: float, dP: tuple[float, float]) -> tuple[complex, complex]:
    """The regressors of one pair, as complex numbers: g₁ = e^{iθ_k} − e^{iθ_j} (of β = b_along +
    i·b_cross) and g₂ = ΔP (of γ = s + i·ω). th_j, th_k: the fused heading at the earlier and later
    fix (rad); dP: the PDR's displacement between them (m, GF)."""
    return complex(math.cos(th_k) - math.cos(th_j), math.sin(th_k) - math.sin(th_j)), complex(*dP)


class FixOffset:
    """The running body-frame offset of one person's fixes (see the module docstring).

    Call ``add_fix`` with every fix taken while walking with a known heading, the fused heading and
    the fused path's cumulative displacement at its time; read ``along_m``/``cross_m`` and
    ``correction``. New values are reported as ``fix_offset`` events ("along,cross" m) in
    ``events``, which the caller drains.
    """

    def __init__(self, s: TrackerSettings) -> None:
        self.s = s
        self.prior = (-s.lever_arm_m, 0.0)
        self.along_m, self.cross_m = self.prior
        self.events: list[TrackerEvent] = []
        self._recent: deque[tuple[int, float, float, float, float, float, float | None]] = deque()
        self._last_pair_t: int | None = None
        self._last_t: int | None = None
        # The normal equations, Hermitian: [[m11, m12], [conj(m12), m22]] (β, γ) = (r1, r2).
        self._m11 = self._m22 = 0.0
        self._m12 = self._r1 = self._r2 = 0j
        self._beta0 = complex(*self.prior)
        self._beta, self._gamma = self._beta0, 0j
        self._abs_res = SortedWindow(s.fix_offset_noise_pairs)  # the pairs' |ν|, for their median
        self._sig: float | None = None
        self._reported = self.prior
        self._decay_t: int | None = None

    def correction(self, theta: float) -> tuple[float, float]:
        """What to add to a fix taken while walking with heading θ (rad): R(θ)·(b_prior − b̂) (m, GF)."""
        da, dc = self.prior[0] - self.along_m, self.prior[1] - self.cross_m
        c, s = math.cos(theta), math.sin(theta)
        return da * c - dc * s, da * s + dc * c

    def break_run(self) -> None:
        """The heading was lost: no pair spans this."""
        self._recent.clear()

    def add_fix(
        self,
        t: int,
        x: float,
        y: float,
        theta: float,
        px: float,
        py: float,
        gyro: float | None = None,
        decorrelation_s: float | None = None,
    ) -> None:
        """A fix taken while walking at phone time t ns, (x, y) m GF as received; θ the fused heading
        (rad) and (px, py) the fused path's cumulative displacement (m) at t; gyro: the gyroscope's
        heading Θ at t (rad, any origin; None: not known), for the pair's turn
        (``fix_offset_gyro_turn``); decorrelation_s: the fix errors' decorrelation time (s; 0:
        white; None: not known, weigh by the pair's span), for the pairs' weights."""
        s = self.s
        if not s.fix_offset_learn:
            return
        if self._last_t is not None and t < self._last_t:
            return
        self._last_t = t
        self._recent.append((t, x, y, theta, px, py, gyro))
        pair_ns = int(s.fix_offset_pair_s * 1e9)
        while len(self._recent) > 1 and self._recent[1][0] <= t - pair_ns:
            self._recent.popleft()
        j = self._recent[0]
        if j[0] > t - pair_ns or t - j[0] > 2 * pair_ns:
            return
        w = self._pair_weight(t, pair_ns, decorrelation_s if s.fix_offset_weigh_by_noise else None)
        if s.fix_offset_gyro_turn and gyro is not None and j[6] is not None:
            theta = j[3] + (gyro - j[6])  # the turn between the two fixes, as the gyroscope saw it
        self._add_pair(t, j, (t, x, y, theta, px, py, gyro), w)

    def _pair_weight(self, t: int, pair_ns: int, decorrelation_s: float | None) -> float:
        """What one pair weighs (1: an independent one). Every fix pairs with the one a pair's span
        before it, so at fix rates above 1/``fix_offset_pair_s`` the pairs overlap in time. Their
        noise is the two fixes' (the PDR's over a second is centimetres), and pairs that share no
        fix are independent when the fix errors are white: each weighs its fix interval over the
        errors' decorrelation time (2τ for errors correlated over τ, ``decorrelation_s``; 0 for
        white ones), at most 1. None (not known yet, or ``fix_offset_weigh_by_noise`` off): over
        the span itself, one pair's worth per span, as before the twenty-first session."""
        last = self._last_pair_t
        self._last_pair_t = t
        if last is None:
            return 1.0
        dt_ns = t - last
        span_ns = pair_ns if decorrelation_s is None else decorrelation_s * 1e9
        return 1.0 if dt_ns >= span_ns else dt_ns / span_ns

    def _priors(self, sig: float) -> tuple[float, float]:
        """Priors in units of the pairs' information: β within ``fix_offset_prior_sigma_m`` of the
        lever arm, γ within ``fix_offset_scale_prior`` of 0; they keep the least squares solvable
        before the walk has turned (their pull fades as the turns add up)."""
        return (sig / self.s.fix_offset_prior_sigma_m) ** 2, (sig / self.s.fix_offset_scale_prior) ** 2

    def _system(self, sig: float) -> tuple[float, float, complex, float]:
        """The normal matrix with the priors, [[a, b], [conj(b), d]], and its determinant."""
        l1, l2 = self._priors(sig)
        a, d, b = self._m11 + l1, self._m22 + l2, self._m12
        return a, d, b, a * d - abs(b) ** 2

    def _add_pair(self, t: int, j: tuple, k: tuple, w: float) -> None:
        s = self.s
        dP = (k[4] - j[4], k[5] - j[5])
        e = complex(k[1] - j[1] - dP[0], k[2] - j[2] - dP[1])
        g1, g2 = pair_regressors(j[3], k[3], dP)
        res = e - g1 * self._beta - g2 * self._gamma
        sig = self._sig
        if sig is not None:
            # The gate allows for what the fit does not know yet (a turn before b is learned):
            # |ν|² against σ²·(1 + h M⁻¹ hᴴ), h = (g₁, g₂).
            a, d, b, det = self._system(sig)
            q = (abs(g1) ** 2 * d + abs(g2) ** 2 * a - 2.0 * (g1 * b * g2.conjugate()).real) / det
            if abs(res) ** 2 / (sig**2 * (1.0 + q)) > s.fix_offset_outlier_sigmas**2:
                return
        self._abs_res.add(abs(res))
        if len(self._abs_res) >= s.fix_offset_min_pairs:
            # Robust σ per axis of the pairs' residuals: |ν| is Rayleigh(σ), median σ·√(ln 4).
            self._sig = self._abs_res.median() / math.sqrt(math.log(4.0))
        dt = (t - self._decay_t) / 1e9 if self._decay_t is not None else 0.0
        self._decay_t = t
        fade = 0.5 ** (dt / s.fix_offset_half_life_s)
        self._m11 = fade * self._m11 + w * abs(g1) ** 2
        self._m22 = fade * self._m22 + w * abs(g2) ** 2
        self._m12 = fade * self._m12 + w * g1.conjugate() * g2
        self._r1 = fade * self._r1 + w * g1.conjugate() * e
        self._r2 = fade * self._r2 + w * g2.conjugate() * e
        self._update(t)

    def _update(self, t: int) -> None:
        s = self.s
        sig = self._sig
        if sig is None:
            return
        a, d, b, det = self._system(sig)
        r1, r2 = self._r1 + self._priors(sig)[0] * self._beta0, self._r2
        self._beta = (d * r1 - b * r2) / det
        self._gamma = (a * r2 - b.conjugate() * r1) / det
        new = (
            min(max(self._beta.real, -s.fix_offset_max_m), s.fix_offset_max_ahead_m),
            min(max(self._beta.imag, -s.fix_offset_max_m), s.fix_offset_max_m)
            if s.fix_offset_cross
            else self.prior[1],
        )
        self.along_m, self.cross_m = new
        if max(abs(new[0] - self._reported[0]), abs(new[1] - self._reported[1])) >= s.fix_offset_report_m:
            self._reported = new
            self.events.append(TrackerEvent(t, "fix_offset", f"{new[0]:.3f},{new[1]:.3f}"))
