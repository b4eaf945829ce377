"""A clock offset between the phone and the UWB master, found in the data (issue 9, item 3).

The server maps each source's clock onto its own from receive times, but gives the trackers the
difference only when it is gross (``clock_prior_min_s``, 30 s): below that the estimate depends on
how the data happened to be delivered. A master whose clock is seconds off the phone's (no time
sync, a drifting clock, a recording joined from two devices) then puts every fix seconds away from
where the walker was at that time, and the fusion is worse than the fixes alone. Offline there is
no receive time at all. This module finds such an offset from the walk itself.

Over a window of fixes z_k at their phone times t_k (the current offset applied) and the walker's
gyroscope path p(t) (the steps the front end found, at the prior β, along the gyroscope's heading Θ:
nothing learned from the fixes, and nothing that depends on the filter), the model, in complex numbers (x + iy), is

    z_k = a + b·p(t_k − τ) + d·(t_k − t̄) + n_k,

a: where the path starts, b = scale·e^{iφ}: the path's unknown heading and step-length scale, d: a
slow drift (the gyroscope's bias, β changing), τ: the offset still left (s, > 0: the fix is late).
For every τ of a grid over ±``clock_search_s`` the least squares in (a, b, d) is in closed form
(3×3 normal equations); J(τ) is the mean squared residual over the fixes whose p(t_k − τ) is
known for every τ searched. Fixes farther than 3 robust σ from the best fit are left out and J is
computed again (NLOS).

A clock offset is a different thing from a fix's lag (latency, smoothing, the body's shadow: a few
tenths of a second, learned as a body-frame offset by :mod:`tracker.fix_offset`). It is taken only
when the walk shows it beyond doubt:

- |τ̂| ≥ ``clock_search_min_s`` (smaller ones are the fix offset's business);
- J(τ̂) ≤ ``clock_search_max_ratio`` · J(0): the shifted path explains the fixes several times
  better than the current mapping. A straight walk at constant speed, or standing, fits every τ
  alike and says nothing; a walk whose offset is right has its minimum at 0;
- decisive windows agree within ``clock_search_agree_s`` over ``clock_search_confirm_s``, or over
  a whole window (the first and the last share no fix) for an offset below
  ``clock_search_small_s``, which the walker's own timing can fake (windows that say nothing
  between them do not count; one with its minimum at the current offset starts again).

Pure given its inputs: the same path and fixes in the same order give the same offset, whatever
the chunking or delivery speed. ``search_offset`` is the plain function of one window;
``ClockSearch`` the state that collects the path and the fixes.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tracker.settings import TrackerSettings

#: Windows kept for diagnostics (an hour of walking at the longest hop).
WINDOWS_KEPT = 100
#: Robust σ of a normal variable from its median absolute deviation; |n| of a 2-D normal is
#: Rayleigh, whose median is σ·√(2 ln 2).
_RAYLEIGH_MEDIAN = math.sqrt(2.0 * math.log(2.0))


@dataclass(frozen=True)
class OffsetWindow:
    """One window's outcome: the best τ (s), J there, at τ = 0 and its median over the grid (m²),
    fixes used."""

    tau_s: float
    j_best: float
    j_zero: float
    j_median: float
    n: int
    #: The best J farther than ``clock_search_unique_s`` from τ̂ (m²): a walk that repeats itself
    #: (laps of one loop, there and back) fits a shift by its period too.
    j_other: float = math.inf

    def informative(self, s: TrackerSettings) -> bool:
        """The window's J has a clear minimum: its path turned or changed speed (a straight walk at
        constant speed, or standing, fits every τ alike)."""
        return self.j_best <= s.clock_search_sharpness * self.j_median

    def likelihood_ratio(self, j: float) -> float:
        """n·(j − J(τ̂)) / σ̂², σ̂² = J(τ̂)/2 per axis: how much better τ̂ explains the fixes than
        a τ whose J is j, in units of the fixes' own noise (χ²-like)."""
        return self.n * (j - self.j_best) / max(0.5 * self.j_best, 1e-12)

    def decisive(self, s: TrackerSettings) -> bool:
        """This window alone shows an offset to correct (see the module docstring)."""
        return (
            self.informative(s)
            and abs(self.tau_s) >= s.clock_search_min_s
            and self.j_best <= s.clock_search_max_ratio * self.j_zero
            and self.likelihood_ratio(self.j_zero) >= s.clock_search_min_lr
            and self.likelihood_ratio(self.j_other) >= s.clock_search_min_lr
        )


def _costs(
    tf: NDArray[np.float64],
    z: NDArray[np.complex128],
    pt: NDArray[np.float64],
    pz: NDArray[np.complex128],
    grid: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.complex128]]:
    """J(τ) for every τ of ``grid`` over the same fixes, and the residuals (G, N)."""
    ts = tf[None, :] - grid[:, None]  # (G, N): the path's time of each fix at each τ
    P = np.interp(ts, pt, pz.real) + 1j * np.interp(ts, pt, pz.imag)
    T = (tf - tf.mean()) / max(float(tf[-1] - tf[0]), 1e-3)
    n = len(tf)
    # Normal equations of z ≈ a + b·P + d·T per τ (Hermitian 3×3; T real, the same for every τ).
    sp, spp = P.sum(axis=1), np.sum(np.abs(P) ** 2, axis=1)
    Pc = np.conj(P)
    # Products as sums, not BLAS matrix-vector calls: those start threads for (100, 60) complex
    # arrays and cost ten times more on a busy machine.
    spt = np.sum(Pc * T[None, :], axis=1)
    G = np.empty((len(grid), 3, 3), dtype=np.complex128)
    G[:, 0, 0], G[:, 0, 1], G[:, 0, 2] = n, sp, T.sum()
    G[:, 1, 0], G[:, 1, 1], G[:, 1, 2] = np.conj(sp), spp, spt
    G[:, 2, 0], G[:, 2, 1], G[:, 2, 2] = T.sum(), np.conj(spt), np.sum(T * T)
    r = np.stack(
        [np.full(len(grid), z.sum()), np.sum(Pc * z[None, :], axis=1), np.full(len(grid), np.sum(T * z))],
        axis=1,
    )
    G += 1e-9 * np.eye(3)[None]  # a path standing still: b undetermined, not singular
    coef = np.linalg.solve(G, r[..., None])[..., 0]
    res = z[None, :] - (coef[:, 0:1] + coef[:, 1:2] * P + coef[:, 2:3] * T[None, :])
    return np.sum(np.abs(res) ** 2, axis=1) / n, res


def search_offset(
    t_fix: NDArray[np.int64],
    z: NDArray[np.float64],
    path_t: NDArray[np.int64],
    path_xy: NDArray[np.float64],
    s: TrackerSettings,
) -> OffsetWindow | None:
    """The offset τ̂ left in one window of fixes (see the module docstring), or None when the
    window cannot say (too few fixes, a path too short).

    Every τ is judged on the same fixes (a mean over other fixes is not comparable), so the τ
    searched are those for which the path is known at every fix's time: up to
    ``clock_search_s`` each way, less where the path begins or ends near the window.

    t_fix: (N,) ns phone clock, the fixes' times (the current offset applied); z: (N, 2) m GF;
    path_t: (M,) ns increasing, path_xy: (M, 2) m, the gyroscope path at those times.
    """
    if len(t_fix) < s.clock_search_min_fixes or len(path_t) < 2:
        return None
    base = int(path_t[0])
    tf = (t_fix - base).astype(np.float64) / 1e9
    pt = (path_t - base).astype(np.float64) / 1e9
    zc = z[:, 0] + 1j * z[:, 1]
    pz = path_xy[:, 0] + 1j * path_xy[:, 1]
    h, hf = s.clock_search_grid_s, s.clock_search_fine_grid_s
    late = min(s.clock_search_s, float(tf[0] - pt[0]))  # τ > 0: the fix is where the path was
    early = min(s.clock_search_s, float(pt[-1] - tf[-1]))
    if min(late, early) < 0 or max(late, early) < s.clock_search_min_s:
        return None  # no offset worth correcting can be seen
    k0, k1 = int(early / h), int(late / h)
    grid = np.arange(-k0, k1 + 1) * h
    k = k0  # τ = 0
    J, res = _costs(tf, zc, pt, pz, grid)
    i = int(np.argmin(J))
    d = np.abs(res[i])
    sig = float(np.median(d)) / _RAYLEIGH_MEDIAN
    use = d <= s.clock_search_outlier_sigmas * max(sig, 1e-3)
    if use.sum() < s.clock_search_min_fixes:
        return None
    tf, zc = tf[use], zc[use]
    J, _ = _costs(tf, zc, pt, pz, grid)
    i = int(np.argmin(J))
    # The minimum on a finer grid around the coarse one, refined by a parabola.
    m = int(round(h / hf))
    fine = grid[i] + np.arange(-m, m + 1) * hf
    fine = fine[(fine >= -early) & (fine <= late)]
    Jf, _ = _costs(tf, zc, pt, pz, fine)
    j = int(np.argmin(Jf))
    tau, jbest = float(fine[j]), float(Jf[j])
    if 0 < j < len(fine) - 1:
        den = Jf[j - 1] - 2.0 * Jf[j] + Jf[j + 1]
        if den > 0:
            tau += 0.5 * hf * (Jf[j - 1] - Jf[j + 1]) / den
    far = np.abs(grid - tau) > s.clock_search_unique_s
    other = float(np.min(J[far])) if far.any() else math.inf
    return OffsetWindow(tau, jbest, float(J[k]), float(np.median(J)), len(tf), other)


class ClockSearch:
    """The running search of one person (see the module docstring).

    Feed the steps as the front end finds them (``add_step``: their times, length at the prior β
    and gyroscope heading Θ; independent of the filter, so a filter running on UWB alone while the
    phone's data looks late still has the path), the fixes as the filter takes them (``add_fix``:
    their phone times with the current offset), and the filter's time (``tick``: windows are
    evaluated when the filter passes their end + ``clock_search_after_s``). ``found`` is a
    decided correction (s) the caller applies (and then calls ``applied``), or None.
    """

    def __init__(self, s: TrackerSettings) -> None:
        self.s = s
        self.found: float | None = None
        self.windows: deque[OffsetWindow] = deque(maxlen=WINDOWS_KEPT)  # the last evaluated (diagnostics)
        # The steps as the front end finds them: (known at ns, start ns, end ns, dx m, dy m).
        self._steps: deque[tuple[int, int, int, float, float]] = deque()
        self._fixes: deque[tuple[int, float, float]] = deque()
        self._next_end: int | None = None
        # The decisive windows in a row that agree (window end ns, window), oldest first.
        self._run: list[tuple[int, OffsetWindow]] = []
        self._calm = 0  # informative windows in a row with nothing to correct
        self._on = bool(s.clock_search_s)
        self._after_ns = int(s.clock_search_after_s * 1e9)
        self._known_ns = int(s.clock_search_step_known_s * 1e9)

    def add_step(self, known_t: int, t_start: int, t_end: int, length: float, theta: float) -> None:
        """A step the front end found (at phone time known_t ns: when the filter applies it, its
        end or when a late one was found): from t_start to t_end ns, length m, along the gyroscope heading Θ (rad) mid-step."""
        if not self._on:
            return
        self._steps.append((known_t, t_start, t_end, length * math.cos(theta), length * math.sin(theta)))

    def tick(self, t: int) -> None:
        """The filter has reached phone time t ns: evaluate the windows due by then."""
        while self._next_end is not None and t >= self._next_end + self._after_ns:
            self._evaluate(self._next_end)

    def _path(self, upto: int) -> tuple[NDArray[np.int64], NDArray[np.float64]] | None:
        """The gyroscope path from the steps known by ``upto`` (ns), flat between steps and
        after the last one up to ``upto``; None without steps. Only steps known well before the
        filter's time are used, so that live and offline see the same ones."""
        pt: list[int] = []
        pxy: list[tuple[float, float]] = []
        cx = cy = 0.0
        for known, t0, t1, dx, dy in self._steps:
            if known > upto:
                break
            if pt and t0 <= pt[-1]:
                t0 = pt[-1]
            else:
                pt.append(t0)
                pxy.append((cx, cy))
            cx, cy = cx + dx, cy + dy
            pt.append(max(t1, t0 + 1))
            pxy.append((cx, cy))
        if not pt:
            return None
        if upto > pt[-1]:
            pt.append(upto)
            pxy.append((cx, cy))
        return np.array(pt, dtype=np.int64), np.array(pxy, dtype=np.float64)

    def add_fix(self, t: int, x: float, y: float) -> None:
        """A fix at phone time t ns (the current offset applied), position (x, y) m GF."""
        if not self._on:
            return
        if self._fixes and t < self._fixes[-1][0]:
            return
        self._fixes.append((t, x, y))
        if self._next_end is None:
            self._next_end = t + int(self.s.clock_search_window_s * 1e9)

    def applied(self) -> None:
        """The caller moved its offset by ``found``: the fixes collected under the old one go."""
        self.found = None
        self._fixes.clear()
        self._next_end = None
        self._run.clear()

    def _decisive(self, end: int, est: OffsetWindow) -> None:
        """A decisive window: it joins the run if it agrees with the run's first, else starts a
        new run; the run decides once it spans ``clock_search_confirm_s`` (windows that overlap
        share their fixes: one window's evidence twice is not a confirmation)."""
        s = self.s
        if self._run and abs(est.tau_s - self._run[0][1].tau_s) > s.clock_search_agree_s:
            self._run.clear()
        self._run.append((end, est))
        small = abs(self._run[0][1].tau_s) < s.clock_search_small_s
        span = s.clock_search_window_s if small else s.clock_search_confirm_s
        if end - self._run[0][0] >= int(span * 1e9):
            self.found = float(np.mean([w.tau_s for _, w in self._run]))

    def _evaluate(self, end: int) -> None:
        s = self.s
        w0 = end - int(s.clock_search_window_s * 1e9)
        f = [fx for fx in self._fixes if w0 <= fx[0] < end]
        if len(f) >= s.clock_search_min_fixes:
            if len(f) > s.clock_search_max_fixes:
                f = [f[i] for i in np.linspace(0, len(f) - 1, s.clock_search_max_fixes).round().astype(int)]
            t_fix = np.array([fx[0] for fx in f], dtype=np.int64)
            z = np.array([fx[1:] for fx in f], dtype=np.float64)
            path = self._path(end + self._after_ns - self._known_ns)
            est = None if path is None else search_offset(t_fix, z, path[0], path[1], s)
            if est is not None:
                self.windows.append(est)
                if est.decisive(s):
                    self._calm = 0
                    self._decisive(end, est)
                elif est.informative(s):
                    self._run.clear()  # a clear minimum where the offset is: nothing to correct
                    self._calm += 1
        # Windows that keep finding the offset right are looked at less and less often (a clock
        # that jumps later is still found, a little later): hop × 2 after every few.
        hop = s.clock_search_hop_s * 2 ** min(
            self._calm // s.clock_search_calm_windows, s.clock_search_calm_doublings
        )
        self._next_end = end + int(hop * 1e9)
        keep_from = self._next_end - int(s.clock_search_window_s * 1e9)
        while self._fixes and self._fixes[0][0] < keep_from:
            self._fixes.popleft()
        path_from = keep_from - int((s.clock_search_s + 1.0) * 1e9)
        while self._steps and self._steps[0][2] < path_from:
            self._steps.popleft()
