"""UWB position fixes in the EKF, Section IV, Eq. 12, and what the fixes teach the filter.

Pure functions; :class:`tracker.person.PersonTracker` keeps the state (a :class:`GuardRun`, the
learned noise, the process-noise scale) and calls them:

- ``position_update``: Eq. 12 with z = the fix and h(x) = the blinker's position (lever arm);
- ``quality_factor``: the fix's standard deviation from the master's quality figure;
- ``learn_fix_noise`` / ``noise_sigma`` / ``covariance_matching_sigma``: the fix noise σ, learned;
- ``adapt_q_scale``: the PDR process-noise scale that keeps the fixes' NIS χ²(2);
- ``guard_action`` / ``guard_reweight`` / ``guard_reinit``: never worse than the fixes;
- ``lockout_reinit``: gating must not lock the filter out;
- ``clock_offset_step``: the clock offset from the innovation along the walk.

Frames: GF (m, m, rad); times: phone clock (ns).
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from tracker import ekf
from tracker.settings import TrackerSettings
from tracker.uwb import fix_model
from tracker.windows import SortedWindow

#: H of a fix while the heading is unknown: the body centre, no lever arm.
_H_POSITION = np.array([[1.0, 0, 0], [0, 1.0, 0]])


def position_update(
    x: NDArray[np.float64],
    P: NDArray[np.float64],
    z: NDArray[np.float64] | tuple[float, float],
    sigma: float,
    heading_known: bool,
    s: TrackerSettings,
) -> tuple[ekf.Update, NDArray[np.float64], NDArray[np.float64]]:
    """Eq. 12, Section IV: x ← x + K (z − h(x)), gated at ``gate_chi2_2d``, R = σ² I.

    x: (3,) [m, m, rad] GF; P: (3, 3); z: (2,) the fix (m, GF); sigma: its standard deviation per
    axis (m); heading_known: h(x) is the blinker ``lever_arm_m`` behind the centre (else the centre).
    Returns (the update, the innovation ν = z − h(x) (2,) m, H (2, 3)).
    """
    x0, x1, th = x.tolist()
    z0, z1 = z
    if heading_known:
        # h(x) = [x − L cos θ, y − L sin θ], H = [[1, 0, L sin θ], [0, 1, −L cos θ]] (uwb.fix_model)
        L = s.lever_arm_m
        c, sn = math.cos(th), math.sin(th)
        h0, h1 = [1.0, 0.0, L * sn], [0.0, 1.0, -L * c]
        n0, n1 = z0 - (x0 - L * c), z1 - (x1 - L * sn)  # ν = z − h(x)
    else:
        h0, h1 = [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]
        n0, n1 = z0 - x0, z1 - x1
    r = sigma * sigma  # R = σ² I
    u = ekf.update_2d(x, P, n0, n1, h0, h1, r, 0.0, r, s.gate_chi2_2d)
    return u, np.array([n0, n1]), np.array(h0 + h1).reshape(2, 3)


def _clip(v: float, lo: float, hi: float) -> float:
    """min(max(v, lo), hi) on a float, NaN kept (as np.clip), without numpy's per-call cost."""
    return float(min(max(v, lo), hi))


def quality_factor(q: float, s: TrackerSettings) -> float:
    """Scale of the fix noise from the master's quality figure: √(q_full / q), in [1, max].

    q: the master's quality (0..``uwb_quality_full``, NaN or ≤ 0 unknown). Returns a factor ≥ 1.
    """
    if not math.isfinite(q) or q <= 0:
        return 1.0
    return _clip(math.sqrt(s.uwb_quality_full / q), 1.0, s.uwb_quality_factor_max)


def fix_difference2(x: float, y: float, prev: tuple[int, float, float], disp: list[float]) -> float:
    """|d|², d = (z_k − z_{k−1}) − Δp_PDR: what the PDR cannot explain between two fixes.

    x, y: this fix (m, GF); prev: (t ns, x, y) the previous fix; disp: (2,) the PDR displacement
    since then (m, GF). Returns m².
    """
    return (x - prev[1] - disp[0]) ** 2 + (y - prev[2] - disp[1]) ** 2


def noise_sigma(median_d2: float, s: TrackerSettings, var_per_axis: float = 2.0) -> float:
    """σ (m) from the median of |d|² (m²), the fix noise from what the PDR cannot explain (Section
    IV's R). d is a combination of fixes with variance ``var_per_axis``·σ² per axis; |d|²/(var·σ²)
    is χ²(2) with median 2 ln 2, so σ² = median / (2·var·ln 2), bounded by ``uwb_sigma_min`` and
    ``uwb_sigma_max``. A median: NLOS outliers do not inflate it.

    var_per_axis 2: d = (z_k − z_{k−1}) − Δp_PDR over the same interval (:func:`fix_difference2`).
    The PDR's displacement between two close fixes is good to centimetres (its heading and scale
    errors grow with distance, and a fix interval is a step or less), so d is the difference of two
    fix errors. Unlike covariance matching of the innovations, the filter's own error (a drifted
    heading, a wrong β) never enters: the learned noise cannot absorb PDR errors, and the fixes keep
    their pull. var_per_axis 6: a second difference of fixes (before the heading is known)."""
    return _clip(
        math.sqrt(median_d2 / (2.0 * var_per_axis * math.log(2.0))), s.uwb_sigma_min, s.uwb_sigma_max
    )


def covariance_matching_sigma(
    res: NDArray[np.float64], HPH: NDArray[np.float64], sigma: float, uwb_sigma: float, s: TrackerSettings
) -> float:
    """Covariance matching, E[ννᵀ] = H P Hᵀ + R: σ² ← (1−η) σ² + η (|ν|²/2 − tr(HPHᵀ)/2).

    res: (2,) innovation (m); HPH: (2, 2) H P Hᵀ (m²); sigma: this fix's σ (m); uwb_sigma: the
    learned σ (m). Each innovation is clipped at ``uwb_sigma_clip_sigmas`` of its own spread
    (Huber-like), so that the gate cannot talk the estimate down. Returns the new σ (m), bounded.
    """
    s_tot = math.sqrt(max(float(np.trace(HPH)) / 2.0 + sigma**2, 1e-6))
    nu = float(np.hypot(res[0], res[1]))
    nu = min(nu, s.uwb_sigma_clip_sigmas * math.sqrt(2.0) * s_tot)
    r2 = nu**2 / 2.0 - float(np.trace(HPH)) / 2.0
    lr = s.uwb_sigma_learn_rate
    sig2 = (1 - lr) * uwb_sigma**2 + lr * max(r2, s.uwb_sigma_min**2)
    return float(np.clip(math.sqrt(sig2), s.uwb_sigma_min, s.uwb_sigma_max))


def adapt_q_scale(q_scale: float, dt: float, d2: float, s: TrackerSettings) -> float:
    """ln s ← ln s + η Δt (1[d² > 2 ln 2] − ½), s in [1, ``q_scale_max``]: the scale of Eq. 8's Q.

    A robust consistency controller. With the fix noise R learned apart
    (:func:`noise_sigma`), an NIS νᵀS⁻¹ν that is too large says that P, the PDR's
    covariance, is too small: a hand-held phone sways, its heading meets magnetic disturbance and
    the hand's turns, steps are missed or split. A consistent 2-D innovation exceeds the median of
    χ²(2), 2 ln 2, half of the time; the scale of the heading, step-length and walking position
    noise follows that quantile (stochastic approximation: outliers count only as "above"); 1 is
    the sensor-level noise of the settings.
    q_scale: current scale (1); dt: time since the last fix (s, capped at ``q_adapt_max_dt_s``);
    d2: the fix's NIS νᵀS⁻¹ν. Returns the new scale.
    """
    dt = min(dt, s.q_adapt_max_dt_s)
    above = 1.0 if d2 > 2.0 * math.log(2.0) else 0.0
    ls = math.log(q_scale) + s.q_adapt_rate * dt * (above - 0.5)
    return _clip(math.exp(ls), 1.0, s.q_scale_max)


def clock_offset_step(
    offset_ns: float,
    res: NDArray[np.float64],
    heading: float,
    speed: float,
    s: TrackerSettings,
    prior_ns: float = 0.0,
) -> float:
    """The fix is where the person was e seconds earlier: ν ≈ −v e, e = −ν·v / |v|².

    offset_ns: UWB master minus phone clock (ns); res: (2,) innovation (m, GF); heading: θ (rad);
    speed: walking speed (m/s); prior_ns: the offset the tracker was given. Returns the new offset
    (ns), moved by ``clock_learn_rate``·e and kept within ±``clock_offset_max_s`` of the prior (not
    of zero: a gross prior, a clock not synchronised at all, would be thrown away).
    """
    v0, v1 = speed * math.cos(heading), speed * math.sin(heading)
    r0, r1 = res.tolist()
    e = -(r0 * v0 + r1 * v1) / (v0 * v0 + v1 * v1)
    lim = s.clock_offset_max_s * 1e9
    return _clip(offset_ns + s.clock_learn_rate * e * 1e9, prior_ns - lim, prior_ns + lim)


def run_spread(t_ns: NDArray[np.float64], res: NDArray[np.float64]) -> float:
    """RMS distance of a run's innovations (N, 2) from a straight line in time (m).

    A filter that has gone wrong sees innovations that agree but drift: a heading error δ at walking
    speed v moves the innovation by about v·δ per second, so a mean alone would call a run of good
    fixes scattered and the filter would stay lost for as long as the walker keeps walking. The
    residual of a per-axis linear fit in time (t_ns (N,) ns) separates that drift from NLOS
    scatter. The residual's sum of squares is divided by N − 2 (two parameters per axis fitted), so
    that few fixes do not look consistent merely because a line fits them; with fewer than four
    fixes it is the spread about the mean."""
    if len(res) < 4:
        return float(np.sqrt(np.mean(np.sum((res - res.mean(axis=0)) ** 2, axis=1))))
    tc = (t_ns - t_ns.mean()) / 1e9
    den = float(tc @ tc)
    centred = res - res.mean(axis=0)
    slope = (tc @ centred) / den if den > 0 else np.zeros(2)
    return float(np.sqrt(np.sum((centred - np.outer(tc, slope)) ** 2) / (len(res) - 2)))


def lockout_due(
    run: list[tuple[int, NDArray[np.float64], tuple[float, float]]],
    s: TrackerSettings,
    at_least_s: float = 0.0,
) -> bool:
    """Gating must not lock the filter out: True when the refused fixes in a row (phone t ns,
    ν (2,) m, z (2,) m) are at least ``lockout_min_fixes`` over ``lockout_s`` (and ``at_least_s``:
    the guard's wait after a jump) and consistent (spread within ``lockout_max_spread_m``).
    Inconsistent rejections (scattered NLOS) keep only the recent half of the run. Mutates ``run``."""
    need = max(s.lockout_s, at_least_s)
    if len(run) < s.lockout_min_fixes or run[-1][0] - run[0][0] < need * 1e9:
        return False
    if (
        run_spread(np.array([t for t, _, _ in run], dtype=float), np.array([r for _, r, _ in run]))
        > s.lockout_max_spread_m
    ):
        del run[: len(run) // 2]
        return False
    return True


def lockout_reinit(
    z: NDArray[np.float64] | tuple[float, float],
    x: NDArray[np.float64],
    P: NDArray[np.float64],
    heading_known: bool,
    uwb_sigma: float,
    s: TrackerSettings,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Re-initialise the position at the last refused fix z (2,) m: the body centre is
    ``lever_arm_m`` ahead of the blinker; variances at least ``reinit_sigma_min_m``² and
    ``reinit_heading_sigma_min``². x: (3,); P: (3, 3). Returns (x, P)."""
    xx, yy = float(z[0]), float(z[1])
    if heading_known:
        xx += s.lever_arm_m * math.cos(x[2])
        yy += s.lever_arm_m * math.sin(x[2])
    xn = np.array([xx, yy, x[2]])
    s2 = max(uwb_sigma, s.reinit_sigma_min_m) ** 2
    return xn, np.diag([s2, s2, max(P[2, 2], s.reinit_heading_sigma_min**2)])


@dataclass
class GuardRun:
    """The guard's state: fixes in a row outside their own noise (phone t ns, ν (2,) m), and
    whether the filter has been re-weighted for this run."""

    fixes: list[tuple[int, NDArray[np.float64]]] = field(default_factory=list)
    reweighted: bool = False
    #: The last fix inside its noise (phone t ns, ν (2,) m), and whether the run began with a jump
    #: from it (the fixes moved at once: NLOS, not the PDR drifting away).
    last_inside: tuple[int, NDArray[np.float64]] | None = None
    jumped: bool = False
    #: The jump (ν, m) of a burst the filter was moved into at last: the fixes jumping back by
    #: it are the burst's end, not another burst.
    back: NDArray[np.float64] | None = None
    #: The jump that began the last run (phone t ns, Δν (2,) m), and how far the accepted fixes
    #: have moved the filter since (m, GF): a burst the gate let through drags the track into it.
    last_jump: tuple[int, NDArray[np.float64]] | None = None
    drag: NDArray[np.float64] = field(default_factory=lambda: np.zeros(2))
    #: The run began with the fixes jumping back by that jump: the burst's end.
    ending: bool = False

    def followed(self, mean: NDArray[np.float64]) -> None:
        """The filter was moved to the run's fixes (mean ν (2,) m): the run ends, and a burst's
        jump is remembered to know its end."""
        self.back = mean.copy() if self.jumped and self.fixes else None
        self.fixes.clear()
        self.last_inside = None  # the filter moves: what its innovations were says nothing now
        self.last_jump = None  # ... and ``back`` knows the burst's end

    def moved(self, before: NDArray[np.float64], after: NDArray[np.float64]) -> None:
        """An accepted fix moved the filter from state ``before`` to ``after`` (3,): counted
        while a jump is remembered."""
        if self.last_jump is not None:
            self.drag = self.drag + (after[:2] - before[:2])

    def needs_s(self, s: TrackerSettings) -> float:
        """How long (s) the run must last before the guard acts (and the gate's lock-out, at
        least): ``guard_jump_s`` after a jump, ``guard_burst_end_s`` at a burst's end,
        ``guard_s`` otherwise."""
        if not self.fixes:
            return s.guard_s
        if self.ending:
            return s.guard_burst_end_s
        return s.guard_jump_s if self.jumped else s.guard_s

    def _ends_burst(self, t: int, d: NDArray[np.float64], sigma: float, s: TrackerSettings) -> bool:
        """A jump d (Δν (2,) m) at phone time t ns undoes the last one, after the accepted fixes
        had dragged the track into it (``guard_burst_end_drag``)."""
        lj = self.last_jump
        if lj is None or t - lj[0] > s.guard_burst_memory_s * 1e9:
            return False
        j = lj[1]
        if float(self.drag @ j) < s.guard_burst_end_drag * float(j @ j):
            return False
        return _cancels(d, j, sigma, s)


def _cancels(a: NDArray[np.float64], b: NDArray[np.float64], sigma: float, s: TrackerSettings) -> bool:
    """a (2,) m undoes b (2,) m to within two fixes' noise: |a + b|²/2σ² ≤ ``guard_chi2``."""
    e = a + b
    return float(e @ e) / (2.0 * sigma**2) <= s.guard_chi2


def guard_action(run: GuardRun, t: int, res: NDArray[np.float64], sigma: float, s: TrackerSettings) -> str:
    """Extend or end the guard's run with one fix, and say what to do.

    A fix whose innovation lies outside its own noise ellipse (|ν|²/σ² > ``guard_chi2``) extends
    the run; one inside ends it. A run of ``guard_min_fixes`` over ``guard_s`` whose innovations
    agree (spread within max(``lockout_max_spread_m``, ``guard_spread_sigmas``·σ)) means the PDR has
    gone wrong. A run that began with a jump (its first ν differs from the last fix inside, within
    ``guard_jump_gap_s``, by more than two fixes' noise allow, |Δν|²/2σ² > ``guard_chi2``, and by
    ``guard_jump_min_m`` at least) must
    last ``guard_jump_s``: a PDR drifts away from the fixes, fixes that move at once are an NLOS
    burst (a rack, a body), which a re-weighting would follow. Unless its jump undoes the last
    run's, after the accepted fixes had dragged the track into that one (a burst the gate let
    through, ``guard_burst_end_drag``): then it is the burst's end, and the guard acts after
    ``guard_burst_end_s``. t: phone time (ns); res: (2,) ν
    (m); sigma: fix σ (m).
    Returns 'none', 'reweight' (first time) or 'reinit' (the run went on). Mutates ``run``.
    """
    if s.guard_min_fixes <= 0:
        return "none"
    if float(res @ res) / sigma**2 <= s.guard_chi2:
        run.fixes.clear()
        run.reweighted = False
        run.last_inside = (t, res.copy())
        return "none"
    if not run.fixes:
        # The run's first fix: did the fixes jump away from a track they agreed with?
        li = run.last_inside
        jump = None  # Δν (2,) m from the last fix inside, when it is a jump
        if li is not None and t - li[0] <= s.guard_jump_gap_s * 1e9:
            d = res - li[1]
            if float(d @ d) > max(2.0 * sigma**2 * s.guard_chi2, s.guard_jump_min_m**2):
                jump = d
        run.jumped = jump is not None
        run.ending = False
        if jump is not None:
            if run._ends_burst(t, jump, sigma, s):
                # The fixes jump back by the jump of a burst the gate let through: its end.
                run.jumped, run.ending, run.last_jump = False, True, None
            else:
                run.last_jump, run.drag = (t, jump), np.zeros(2)
        b, run.back = run.back, None  # a burst's jump answers the next run only
        if run.jumped and b is not None and _cancels(res, b, sigma, s):
            run.jumped = False  # back to where the fixes were before the burst the filter followed
    run.fixes.append((t, res.copy()))
    f = run.fixes
    if len(f) < s.guard_min_fixes or f[-1][0] - f[0][0] < run.needs_s(s) * 1e9:
        return "none"
    r = np.array([v for _, v in f])
    if run_spread(np.array([t for t, _ in f], dtype=float), r) > max(
        s.lockout_max_spread_m, s.guard_spread_sigmas * sigma
    ):
        del f[: len(f) // 2]  # scattered (NLOS): not a consistent offset
        return "none"
    return "reinit" if run.reweighted else "reweight"


def guard_mean(run: GuardRun) -> NDArray[np.float64]:
    """Mean innovation of the guard's run (2,) m."""
    return np.array([v for _, v in run.fixes]).mean(axis=0)


def guard_reweight(
    x: NDArray[np.float64],
    P: NDArray[np.float64],
    mean: NDArray[np.float64],
    res: NDArray[np.float64],
    sigma: float,
    heading_known: bool,
    s: TrackerSettings,
) -> ekf.Update:
    """Re-weight: P_xx, P_yy += |ν̄|², P_θθ ≥ ``guard_heading_sigma``², then Eq. 12 again with the
    same innovation ν (same linearisation point) and no gate.

    x: (3,); P: (3, 3); mean: (2,) ν̄ of the run (m); res: (2,) this fix's ν (m); sigma: its σ (m).
    """
    P = P.copy()
    m2 = float(mean @ mean)
    P[0, 0] += m2
    P[1, 1] += m2
    P[2, 2] = max(P[2, 2], s.guard_heading_sigma**2)
    H = fix_model(x, s.lever_arm_m)[1] if heading_known else np.eye(2, 3)
    return ekf.update(x, P, res, H, np.eye(2) * sigma**2, None)


def guard_reinit(
    x: NDArray[np.float64],
    P: NDArray[np.float64],
    mean: NDArray[np.float64],
    sigma: float,
    s: TrackerSettings,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Re-initialise at x + ν̄ (the run's mean fix); variances ≥ ``reinit_sigma_min_m``² and
    ``guard_heading_sigma``². x: (3,); P: (3, 3); mean: (2,) m; sigma: fix σ (m)."""
    xx, yy = (x[:2] + mean).tolist()
    s2 = max(sigma, s.reinit_sigma_min_m) ** 2
    return np.array([xx, yy, x[2]]), np.diag([s2, s2, max(P[2, 2], s.guard_heading_sigma**2)])


@dataclass
class FixNoise:
    """The fix-noise learner's state: the previous fix (phone t ns, x m, y m), the fused PDR
    displacement since it (2,) m GF, and the last |d|² (m², at most ``uwb_sigma_window``, in a
    sorted window for the median)."""

    diff2: SortedWindow
    prev: tuple[int, float, float] | None = None
    disp: list[float] = field(default_factory=lambda: [0.0, 0.0])
    #: Before the heading is known: the fix before ``prev``, and the last |second difference|² (m²).
    prev2: tuple[int, float, float] | None = None
    second2: deque[float] = field(default_factory=deque)
    #: With a known heading: the recent fixes (t ns, x m, y m, and the PDR displacement summed up
    #: to them, m GF), the partners of later fixes ``uwb_sigma_pair_s`` on; the running sum.
    recent: deque[tuple[int, float, float, float, float]] = field(default_factory=deque)
    cum: tuple[float, float] = (0.0, 0.0)
    #: The errors' correlation in time, from the same differences at two lags (FixCorrelation).
    corr: FixCorrelation | None = None

    @classmethod
    def new(cls, s: TrackerSettings) -> FixNoise:
        return cls(
            SortedWindow(s.uwb_sigma_window),
            second2=deque(maxlen=s.uwb_sigma_window),
            corr=FixCorrelation.new(s) if s.uwb_corr_learn else None,
        )

    def known(self, s: TrackerSettings) -> bool:
        """The fix noise has been learned (not the initial guess) or is learned otherwise."""
        return s.uwb_sigma_source != "pdr_diff" or len(self.diff2) >= s.uwb_sigma_min_pairs


def variogram_ratio(tau: float, h_short: float, h_long: float) -> float:
    """D(h_short)/D(h_long) of errors with an exponential correlation exp(−|Δ|/τ) (τ, lags in s):
    a difference of two such errors Δ apart has 2σ²(1 − e^{−Δ/τ}) per axis. 1 for white noise
    (τ = 0), h_short/h_long as τ grows without bound."""
    if tau <= 0:
        return 1.0
    return (1.0 - math.exp(-h_short / tau)) / (1.0 - math.exp(-h_long / tau))


#: Bisection steps of :func:`correlation_time`: τ to ``tau_max``·2⁻²⁴ (0.1 µs at 2 s).
CORRELATION_TIME_STEPS = 24


def correlation_time(q: float, h_short: float, h_long: float, tau_max: float) -> float:
    """τ (s) whose :func:`variogram_ratio` is q, by bisection (it falls as τ grows): 0 for q ≥ 1,
    ``tau_max`` where even that does not bring the ratio down to q."""
    if not q < 1.0 or not 0.0 < h_short < h_long:
        return 0.0
    if q <= variogram_ratio(tau_max, h_short, h_long):
        return tau_max
    lo, hi = 0.0, tau_max
    for _ in range(CORRELATION_TIME_STEPS):
        mid = 0.5 * (lo + hi)
        if variogram_ratio(mid, h_short, h_long) > q:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@dataclass
class FixCorrelation:
    """The fix errors' correlation in time, learned from what the PDR cannot explain at two lags.

    For each fix with a known heading, d = (z_k − z_j) − Δp_PDR, with j the fix just before (the
    short lag: a fix interval, under half of ``uwb_sigma_pair_s``) and with j the partner of
    :func:`learn_fix_noise` (the long lag, ``uwb_sigma_pair_s`` or more). Errors with an exponential
    correlation over τ have E|d|² = 4σ²(1 − e^{−Δ/τ}) at lag Δ (:func:`variogram_ratio`): white
    noise gives the same at both lags, correlated noise less at the short one. The PDR's
    displacement over half a second is good to centimetres, so its own error hardly enters either.

    Each lag keeps its last ``uwb_corr_window`` |d|² and lags. Every ``uwb_corr_refit_pairs`` long
    pairs, from ``uwb_corr_min_pairs`` of each on, the ratio q of their means over the smallest
    ``uwb_corr_trim`` (NLOS outliers left out, the same share of both) gives τ
    (:func:`correlation_time`, at most ``uwb_corr_tau_max_s``); q ≥ ``uwb_corr_white_ratio`` is
    white noise (τ = 0): the ratio's own noise, and the PDR's displacement over the long lag, are
    a few hundredths of it. A source below 4 Hz has no short lag and stays white.
    """

    short: SortedWindow
    long: SortedWindow
    short_lag: deque[float]
    long_lag: deque[float]
    tau: float = 0.0  # s: the correlation time (0: white)
    h_long: float = 0.0  # s: the long pairs' mean lag at the last fit
    since_fit: int = 0
    known: bool = False  # τ was fitted at least once (white or not)

    @classmethod
    def new(cls, s: TrackerSettings) -> FixCorrelation:
        n = s.uwb_corr_window
        return cls(SortedWindow(n), SortedWindow(n), deque(maxlen=n), deque(maxlen=n))

    def add_short(self, d2: float, lag_ns: int) -> None:
        """|d|² (m²) of two consecutive fixes lag_ns apart."""
        self.short.add(d2)
        self.short_lag.append(lag_ns / 1e9)

    def add_long(self, d2: float, lag_ns: int, s: TrackerSettings) -> None:
        """|d|² (m²) of a long pair lag_ns apart; refits τ when due."""
        self.long.add(d2)
        self.long_lag.append(lag_ns / 1e9)
        self.since_fit += 1
        if self.since_fit >= s.uwb_corr_refit_pairs:
            self.since_fit = 0
            self.fit(s)

    def ratio(self, s: TrackerSettings) -> float | None:
        """q = D(short)/D(long) from the trimmed means; None before ``uwb_corr_min_pairs`` of each."""
        if len(self.short) < s.uwb_corr_min_pairs or len(self.long) < s.uwb_corr_min_pairs:
            return None
        d_long = self.long.trimmed_mean(s.uwb_corr_trim)
        return self.short.trimmed_mean(s.uwb_corr_trim) / d_long if d_long > 0 else None

    def fit(self, s: TrackerSettings) -> None:
        """τ from the windows (see the class docstring)."""
        q = self.ratio(s)
        if q is not None:
            self.known = True
        if q is None or q >= s.uwb_corr_white_ratio:
            self.tau = 0.0
            return
        h_s = sum(self.short_lag) / len(self.short_lag)
        self.h_long = sum(self.long_lag) / len(self.long_lag)
        self.tau = correlation_time(q, h_s, self.h_long, s.uwb_corr_tau_max_s)

    def sill(self, s: TrackerSettings) -> float:
        """The factor on the σ of the long pairs (:func:`noise_sigma`, which takes the noise for
        white) that gives the noise's own level: pairs h apart see 1 − e^{−h/τ} of its variance, so
        σ = σ_pairs/√(1 − e^{−h/τ}), at most ``uwb_corr_sill_max``; exactly 1 while it is white."""
        if not self.tau:
            return 1.0
        return min(1.0 / math.sqrt(1.0 - math.exp(-self.h_long / self.tau)), s.uwb_corr_sill_max)


def learn_fix_noise(
    state: FixNoise, t: int, x: float, y: float, heading_known: bool, s: TrackerSettings
) -> float | None:
    """One fix into the learner (``uwb_sigma_source`` 'pdr_diff'): with a known heading, |d|² of
    :func:`fix_difference2` between this fix and the latest one at least ``uwb_sigma_pair_s``
    before it (at most ``uwb_sigma_max_gap_s``), and once there are ``uwb_sigma_min_pairs``, σ from
    :func:`noise_sigma` of the window's median (m; None: not yet). t: phone time (ns); x, y: the
    fix (m, GF). Mutates ``state``.

    Why not the fix just before: fix errors are correlated in time (a master's smoothing, the
    multipath of a place, the body's shadow), and the difference of two errors ρ-correlated has
    2σ²(1 − ρ) per axis, not 2σ². 10 Hz fixes whose errors are correlated over 0.5 s have ρ ≈ 0.8
    from one to the next: their difference says σ is under half of what it is, and the filter
    follows the fixes instead of averaging them (simulated belt walk with such 0.3 m noise:
    fused/UWB-only 0.86 with consecutive pairs, 0.69 with pairs 0.5 s apart, 0.70 with the true σ).
    Over ``uwb_sigma_pair_s`` such errors have largely decorrelated, and the PDR's displacement is
    still good to centimetres; for white noise both give the same σ. What they have not (errors
    correlated over a second or more: a master's heavier smoothing, a walk through one place's
    multipath) the same differences at a fix's own interval tell (:class:`FixCorrelation`): σ is
    then the noise's level, σ of the pairs times :meth:`FixCorrelation.sill` (within
    ``uwb_sigma_min``–``uwb_sigma_max``), and the fixes are not taken for better than they are
    (scripts/second_sim.py, belt walks with 0.25 m noise correlated over 0.5, 1 and 2 s:
    fused/fixes 0.57 → 0.53, 0.70 → 0.64, 0.79 → 0.74; white noise: the same to the bit; with
    the sill at most ``uwb_corr_sill_max`` 1.5 since, where the two lags stop telling τ apart,
    0.53, 0.65, 0.76, and hand-held walks' worst cases better, README "Correlated fix noise")."""
    prev, disp, prev2 = state.prev, state.disp, state.prev2
    state.prev, state.prev2 = (t, x, y), prev
    state.disp = [0.0, 0.0]
    if s.uwb_sigma_source != "pdr_diff" or prev is None:
        return None
    if not heading_known:
        state.recent.clear()
        return _learn_from_second_differences(state, t, x, y, prev, prev2, s)
    cx, cy = state.cum[0] + disp[0], state.cum[1] + disp[1]
    state.cum = (cx, cy)
    recent = state.recent
    corr = state.corr
    if corr is not None and recent:
        tp, xp, yp, cxp, cyp = recent[-1]  # the fix just before: the short lag
        if 0 < t - tp < s.uwb_sigma_pair_s * 1e9 / 2:
            corr.add_short(fix_difference2(x, y, (tp, xp, yp), [cx - cxp, cy - cyp]), t - tp)
    recent.append((t, x, y, cx, cy))
    latest = t - int(s.uwb_sigma_pair_s * 1e9)  # the partner's latest time
    while len(recent) > 2 and recent[1][0] <= latest:
        recent.popleft()
    tj, xj, yj, cxj, cyj = recent[0]
    if tj > latest or t - tj > s.uwb_sigma_max_gap_s * 1e9:
        return None
    d2 = fix_difference2(x, y, (tj, xj, yj), [cx - cxj, cy - cyj])
    state.diff2.add(d2)
    if corr is not None:
        corr.add_long(d2, t - tj, s)
    if len(state.diff2) < s.uwb_sigma_min_pairs:
        return None
    sigma = noise_sigma(state.diff2.median(), s)
    sill = corr.sill(s) if corr is not None else 1.0
    return sigma if sill == 1.0 else _clip(sigma * sill, s.uwb_sigma_min, s.uwb_sigma_max)


def _learn_from_second_differences(
    state: FixNoise,
    t: int,
    x: float,
    y: float,
    prev: tuple[int, float, float],
    prev2: tuple[int, float, float] | None,
    s: TrackerSettings,
) -> float | None:
    """The fix noise before the heading is known, when the PDR's displacement has no direction:
    from second differences of evenly spaced fixes, dd = z_k − 2 z_{k−1} + z_{k−2}. A walker's
    velocity changes little over two short fix intervals (``uwb_second_diff_max_gap_s``: the
    gait's 1–2 m/s² move a point by a·Δt², centimetres at 4 Hz and above, decimetres at 1 Hz), so
    dd is the fixes' noise, 6σ² per axis:
    σ² = median(|dd|²) / (12 ln 2). Until the heading is known and the PDR-based learner has
    ``uwb_sigma_min_pairs`` pairs, this keeps a pessimistic prior from making a walk's start
    sluggish (σ (m) once there are ``uwb_sigma_min_pairs``, else None). Mutates ``state``."""
    if prev2 is None or state.diff2:
        return None
    d1, d2 = prev[0] - prev2[0], t - prev[0]
    if max(d1, d2) > s.uwb_second_diff_max_gap_s * 1e9 or abs(d1 - d2) > s.uwb_second_diff_spacing * max(
        d1, d2
    ):
        return None
    ddx, ddy = x - 2.0 * prev[1] + prev2[1], y - 2.0 * prev[2] + prev2[2]
    state.second2.append(ddx * ddx + ddy * ddy)
    if len(state.second2) < s.uwb_sigma_min_pairs:
        return None
    return noise_sigma(statistics.median(state.second2), s, var_per_axis=6.0)


def guard(
    run: GuardRun,
    t: int,
    x: NDArray[np.float64],
    P: NDArray[np.float64],
    res: NDArray[np.float64],
    sigma: float,
    heading_known: bool,
    s: TrackerSettings,
) -> tuple[str, NDArray[np.float64], NDArray[np.float64]]:
    """Never worse than the fixes: one fix through the guard (:func:`guard_action`), and the
    re-weighting (:func:`guard_reweight`) or re-initialisation (:func:`guard_reinit`) it calls for.

    t: phone time (ns); x: (3,); P: (3, 3); res: (2,) the fix's ν (m); sigma: its σ (m).
    Returns (the action: 'none', 'reweight' or 'reinit', x, P). Mutates ``run``.
    """
    action = guard_action(run, t, res, sigma, s)
    if action == "none":
        return action, x, P
    mean = guard_mean(run)
    run.followed(mean)
    run.reweighted = action == "reweight"
    if action == "reweight":
        u = guard_reweight(x, P, mean, res, sigma, heading_known, s)
        return action, u.x, u.P
    x, P = guard_reinit(x, P, mean, sigma, s)
    return action, x, P
