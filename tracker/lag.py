"""The fixes' lag behind the walker, learned from the data (issue 9, item 3).

A UWB fix says where the tag was a little earlier than its time stamp: the master's latency, its
own smoothing, and the body shadowing the tag while walking all make it trail the walker. The
receive-time clock estimate cannot tell this (it changes with how the data happened to be
delivered); the walk itself can. Over a window of fixes z_k at their times t_k (phone clock), and
the PDR path P(t) (the step displacements integrated with the fused heading), the model is

    z_k = c + d·(t_k − t̄) + P(t_k − τ) + n_k,      n_k ~ N(0, σ² I₂),

c, d: a position offset and a slow drift per axis (the PDR's heading and scale errors over the
window), τ: the lag (s, > 0: the fix is late). τ is found by least squares on a grid over the
physical range [``fix_lag_min_s``, ``fix_lag_max_s``], c and d fitted in closed form at each τ:

    τ̂_w = argmin_τ J(τ),  J(τ) = Σ_k |z_k − ĉ − d̂·(t_k − t̄) − P(t_k − τ)|²,

refined by a parabola through the grid minimum; its uncertainty σ_τ² = 2 σ̂² / J''(τ̂), σ̂² =
J(τ̂) / (2N − 5). A lag shows only where the velocity changes (a turn, a start, a stop): on a
straight stretch at constant speed it is a constant offset, and standing still it is nothing, so a
window counts only when σ_τ ≤ ``fix_lag_max_sigma_s``. Fixes farther than 3 robust σ (MAD) from
the first fit are dropped before the second (NLOS). The lag is the median of the last
``fix_lag_keep_windows`` windows that counted, once there are ``fix_lag_min_windows`` of them and
only where the windows agree (robust spread ≤ ``fix_lag_max_spread_s``) and their median differs
from the prior by more than ``fix_lag_significance`` standard errors of the
median (from the windows' MAD), clipped to the physical range; the prior until then.

Pure given its inputs: the same fixes and path in the same order give the same lag, whatever the
chunking or delivery speed. ``estimate_lag`` is the plain function of one window; ``FixLag`` the
state that collects the path and the fixes and keeps the running estimate.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tracker.settings import TrackerSettings
from tracker.types import TrackerEvent

#: Robust σ of a normal variable from its median absolute deviation.
_MAD_TO_SIGMA = 1.4826


@dataclass(frozen=True)
class LagWindow:
    """One window's estimate: lag τ (s), its standard deviation (s), fixes used."""

    tau_s: float
    sigma_s: float
    n: int
    #: J(τ) / σ̂² on the grid (for pooling windows: a sum of χ² curves).
    curve: tuple[float, ...] = ()


def _fit_cost(r: NDArray[np.float64], A: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
    """Least squares of r (N, 2) on A (N, k), both axes at once: (cost Σ|res|², residuals (N, 2))."""
    coef, *_ = np.linalg.lstsq(A, r, rcond=None)
    res = r - A @ coef
    return float(np.sum(res**2)), res


def estimate_lag(
    t_fix: NDArray[np.int64],
    z: NDArray[np.float64],
    path_t: NDArray[np.int64],
    path_xy: NDArray[np.float64],
    s: TrackerSettings,
) -> LagWindow | None:
    """τ̂ of one window (see the module docstring), or None when the window cannot say.

    t_fix: (N,) ns phone clock, the fixes' times (clock prior applied, lag not); z: (N, 2) m GF,
    the fixes; path_t: (M,) ns increasing, path_xy: (M, 2) m, the PDR path P at those times
    (linear in between: a step's displacement is applied in proportion to time).
    """
    grid = np.arange(s.fix_lag_min_s, s.fix_lag_max_s + 0.5 * s.fix_lag_grid_s, s.fix_lag_grid_s)
    lo = path_t[0] + int(s.fix_lag_max_s * 1e9)
    hi = path_t[-1] + int(s.fix_lag_min_s * 1e9)
    keep = (t_fix >= lo) & (t_fix <= hi)  # P(t − τ) known for every τ of the grid
    t_fix, z = t_fix[keep], z[keep]
    if len(t_fix) < s.fix_lag_min_fixes:
        return None
    base = path_t[0]
    tf = (t_fix - base).astype(np.float64) / 1e9
    pt = (path_t - base).astype(np.float64) / 1e9
    tm = float(tf.mean())
    span = max(float(tf[-1] - tf[0]), 1e-3)
    A = np.stack([np.ones_like(tf), (tf - tm) / span], axis=1)

    def costs(mask: NDArray[np.bool_]) -> tuple[NDArray[np.float64], list[NDArray[np.float64]]]:
        J, R = [], []
        for tau in grid:
            p = np.stack([np.interp(tf - tau, pt, path_xy[:, c]) for c in range(2)], axis=1)
            j, res = _fit_cost((z - p)[mask], A[mask])
            J.append(j)
            R.append(res)
        return np.array(J), R

    mask = np.ones(len(tf), dtype=bool)
    J, R = costs(mask)
    i = int(np.argmin(J))
    d = np.hypot(R[i][:, 0], R[i][:, 1])
    sig = _MAD_TO_SIGMA * float(np.median(d)) / math.sqrt(math.log(4.0))  # |n| is Rayleigh(σ)
    mask = d <= s.fix_lag_outlier_sigmas * max(sig, 1e-3)
    n = int(mask.sum())
    if n < s.fix_lag_min_fixes:
        return None
    J, _ = costs(mask)
    i = int(np.argmin(J))
    if i == 0 or i == len(grid) - 1:
        return None  # at the edge of the physical range: not a minimum the window can confirm
    h = s.fix_lag_grid_s
    j0, j1, j2 = J[i - 1], J[i], J[i + 1]
    curv = (j0 - 2.0 * j1 + j2) / h**2  # J''
    if curv <= 0:
        return None
    tau = float(grid[i] + 0.5 * h * (j0 - j2) / (j0 - 2.0 * j1 + j2))
    jmin = j1 - curv * (tau - grid[i]) ** 2 / 2.0
    sig2 = max(jmin, 0.0) / max(2 * n - 5, 1)  # σ̂² per axis
    return LagWindow(tau, math.sqrt(2.0 * sig2 / curv), n, tuple((J / max(sig2, 1e-12)).tolist()))


def combine_lags(windows: list[LagWindow], s: TrackerSettings) -> float | None:
    """The median of the windows' lags, or the prior when it does not differ from the prior
    significantly; None before ``fix_lag_min_windows`` windows.

    A window's own σ_τ is optimistic (the PDR's errors are not white), so the windows are judged
    by their spread: the median moves off the prior only when the windows agree (1.4826 MAD ≤
    ``fix_lag_max_spread_s``) and |median − prior| > ``fix_lag_significance`` · 1.4826 MAD / √n.
    Clipped to the physical range."""
    if len(windows) < s.fix_lag_min_windows:
        return None
    if s.fix_lag_combine == "pooled" and all(w.curve for w in windows):
        return _pooled(windows, s)
    tau = np.array([w.tau_s for w in windows])
    med = float(np.median(tau))
    spread = _MAD_TO_SIGMA * float(np.median(np.abs(tau - med)))
    if spread > s.fix_lag_max_spread_s:
        return s.fix_lag_prior_s  # windows disagree: no constant lag to learn
    se = spread / math.sqrt(len(tau))
    if abs(med - s.fix_lag_prior_s) <= s.fix_lag_significance * se:
        return s.fix_lag_prior_s
    return float(np.clip(med, s.fix_lag_min_s, s.fix_lag_max_s))


def _pooled(windows: list[LagWindow], s: TrackerSettings) -> float:
    """The lag minimising the sum of the windows' normalised costs Σ_w J_w(τ)/σ̂_w² (one least
    squares over all windows); the prior when its minimum lies at the range's edge."""
    grid = np.arange(s.fix_lag_min_s, s.fix_lag_max_s + 0.5 * s.fix_lag_grid_s, s.fix_lag_grid_s)
    J = np.sum([np.asarray(w.curve) - min(w.curve) for w in windows], axis=0)
    i = int(np.argmin(J))
    if i == 0 or i == len(grid) - 1:
        return s.fix_lag_prior_s
    den = J[i - 1] - 2.0 * J[i] + J[i + 1]
    tau = float(grid[i] + 0.5 * s.fix_lag_grid_s * (J[i - 1] - J[i + 1]) / den) if den > 0 else float(grid[i])
    return float(np.clip(tau, s.fix_lag_min_s, s.fix_lag_max_s))


class FixLag:
    """The running lag estimate of one person's fixes (see the module docstring).

    Feed the fused filter's path (``add_path``: each prediction's displacement) and the fixes
    (``add_fix``: their times before the lag is applied); read ``lag_ns``. New values are also
    reported as ``fix_lag`` events (s) in ``events``, which the caller drains.
    """

    def __init__(self, s: TrackerSettings) -> None:
        self.s = s
        self.lag_s = s.fix_lag_prior_s
        self.windows: deque[LagWindow] = deque(maxlen=s.fix_lag_keep_windows)
        self.events: list[TrackerEvent] = []
        self._pt: deque[int] = deque()
        self._pxy: deque[tuple[float, float]] = deque()
        self._cum = (0.0, 0.0)
        self._fixes: deque[tuple[int, float, float]] = deque()
        self._next_end: int | None = None
        self._reported = s.fix_lag_prior_s

    @property
    def lag_ns(self) -> int:
        return (
            int(round(self.lag_s * 1e9)) if self.s.fix_lag_learn else int(round(self.s.fix_lag_prior_s * 1e9))
        )

    def add_path(self, t: int, dx: float, dy: float, heading_known: bool) -> None:
        """The fused filter moved by (dx, dy) m up to phone time t ns. Without a heading the path
        has no direction: what was collected is dropped."""
        if not self.s.fix_lag_learn:
            return
        if not heading_known:
            self._pt.clear()
            self._pxy.clear()
            self._fixes.clear()
            self._next_end = None
            return
        if self._pt and t <= self._pt[-1]:
            return
        self._cum = (self._cum[0] + dx, self._cum[1] + dy)
        self._pt.append(t)
        self._pxy.append(self._cum)
        self._maybe_evaluate(t)

    def add_fix(self, t: int, x: float, y: float) -> None:
        """A fix at phone time t ns (clock prior applied, lag not), position (x, y) m GF."""
        if not self.s.fix_lag_learn or not self._pt:
            return
        if self._fixes and t < self._fixes[-1][0]:
            return
        self._fixes.append((t, x, y))
        if self._next_end is None:
            self._next_end = t + int(self.s.fix_lag_window_s * 1e9)

    def _maybe_evaluate(self, now: int) -> None:
        s = self.s
        while self._next_end is not None and now >= self._next_end + int(-s.fix_lag_min_s * 1e9):
            self._evaluate(now, self._next_end)

    def _evaluate(self, now: int, end: int) -> None:
        s = self.s
        w0 = end - int(s.fix_lag_window_s * 1e9)
        f = [fx for fx in self._fixes if w0 <= fx[0] < end]
        if f:
            a = np.array(f)
            t_fix = np.array([fx[0] for fx in f], dtype=np.int64)
            est = estimate_lag(t_fix, a[:, 1:3], np.fromiter(self._pt, np.int64), np.array(self._pxy), s)
            if est is not None and est.sigma_s <= s.fix_lag_max_sigma_s:
                self.windows.append(est)
                new = combine_lags(list(self.windows), s)
                if new is not None:
                    self.lag_s = new
                    if abs(new - self._reported) >= s.fix_lag_report_s:
                        self._reported = new
                        self.events.append(TrackerEvent(now, "fix_lag", round(new, 3)))
        self._next_end = end + int(s.fix_lag_hop_s * 1e9)
        keep_from = self._next_end - int(s.fix_lag_window_s * 1e9)
        while self._fixes and self._fixes[0][0] < keep_from:
            self._fixes.popleft()
        path_from = keep_from - int((s.fix_lag_max_s + 1.0) * 1e9)
        while len(self._pt) > 2 and self._pt[1] < path_from:
            self._pt.popleft()
            self._pxy.popleft()
