"""The initial heading from the shape of the walk: the PDR's path against the fixes (Section IV's
initialisation, where the paper has a straight stretch).

Until the heading is known, the steps still say how far the walker went and the gyro how the
direction turned, up to one unknown rotation ψ: the path q(t) = Σ Δs (cos Θ_m, sin Θ_m) in the
gyro's frame (Θ the gyro integral, Θ_m its value at mid-interval). The fixes z(t) are the same path
in the ground frame, z ≈ c + k R(ψ) q (k: the step length's scale, β not learned yet), so the
rotation is the 2-D Procrustes fit of the centred point sets:

    ψ = atan2(Σ q_c × z_c, Σ q_c · z_c),   k = |(Σ q_c·z_c, Σ q_c×z_c)| / Σ |q_c|²,

and the heading at the last fix is θ = Θ(t) + ψ. Its standard deviation is σ_r / (k √Σ|q_c|²),
σ_r the fit's residual per axis (the fixes' noise and what the PDR got wrong, from the data
itself). Any walk with enough extent measures it, a turning one too, from every fix; the UWB course
(:func:`tracker.heading_update.uwb_course`) needs ``uwb_heading_window_s`` of straight walking
between averaged fixes, which sparse fixes (0.5–1 Hz) and a hand-held phone's yaw wobble seldom
give: on the IPIN dev walk T05 rep 01 with 0.5 Hz fixes the course took 18 s of walking.

A small state record (:class:`PathHeading`); :class:`tracker.person.PersonTracker` adds the path
at each prediction and the accepted fixes, and applies the result once.
"""

from __future__ import annotations

import math
from collections import deque

from tracker.ekf import wrap
from tracker.settings import TrackerSettings


def fit_rotation(
    pairs: list[tuple[float, float, float, float]], sigma_min: float
) -> tuple[float, float, float, float] | None:
    """The Procrustes fit of fixes against the PDR path (module docstring).

    pairs: (z_x, z_y, q_x, q_y) per fix (m: the fix in the ground frame, the path in the gyro's);
    sigma_min: floor of the residual σ (m). Returns (ψ rad, σ_ψ rad, k, path extent m: the RMS of
    |q_c|), or None with fewer than two pairs or no extent. Two pairs fit exactly (no residual):
    σ_ψ is then the floor's, √2·σ_min/(k|q₂ − q₁|), which only a long chord between them (sparse
    fixes) brings under ``heading_path_max_sigma``."""
    n = len(pairs)
    if n < 2:
        return None
    zx = sum(p[0] for p in pairs) / n
    zy = sum(p[1] for p in pairs) / n
    qx = sum(p[2] for p in pairs) / n
    qy = sum(p[3] for p in pairs) / n
    a = b = qq = 0.0
    for px, py, rx, ry in pairs:
        dzx, dzy, dqx, dqy = px - zx, py - zy, rx - qx, ry - qy
        a += dqx * dzx + dqy * dzy
        b += dqx * dzy - dqy * dzx
        qq += dqx * dqx + dqy * dqy
    if qq <= 0.0:
        return None
    psi = math.atan2(b, a)
    k = math.hypot(a, b) / qq
    c, s = math.cos(psi), math.sin(psi)
    res2 = 0.0
    for px, py, rx, ry in pairs:
        dqx, dqy = rx - qx, ry - qy
        ex = px - zx - k * (c * dqx - s * dqy)
        ey = py - zy - k * (s * dqx + c * dqy)
        res2 += ex * ex + ey * ey
    dof = max(2 * n - 4, 1)  # a rotation, a scale and a translation fitted
    sig_r = max(math.sqrt(res2 / dof), sigma_min)
    return psi, sig_r / (max(k, 1e-9) * math.sqrt(qq)), k, math.sqrt(qq / n)


def measures(fit: tuple[float, float, float, float], s: TrackerSettings) -> bool:
    """Whether a :func:`fit_rotation` result measures the heading well enough: a path extent of at
    least ``heading_path_min_extent_m``, σ_ψ of at most ``heading_path_max_sigma`` and k within
    ``heading_path_scale``."""
    _, sig, k, extent = fit
    lo, hi = s.heading_path_scale
    return extent >= s.heading_path_min_extent_m and sig <= s.heading_path_max_sigma and lo <= k <= hi


class _GyroPath:
    """The PDR's path in the gyro's frame, q = Σ Δs (cos Θ_m, sin Θ_m) (m)."""

    def __init__(self) -> None:
        self.q = (0.0, 0.0)

    def add_path(self, ds: float, theta_mid: float) -> None:
        """A step share ``ds`` (m) along the gyro's direction ``theta_mid`` (rad, Θ at mid-interval)."""
        if ds:
            self.q = (self.q[0] + ds * math.cos(theta_mid), self.q[1] + ds * math.sin(theta_mid))


class PathHeading(_GyroPath):
    """The path and the fixes since the heading became unknown (the last ``heading_path_window_s``
    of them, or the last ``heading_path_init_min_fixes`` when the fixes are sparser, up to
    ``heading_path_sparse_window_s`` old), and the fit once it measures the heading well enough."""

    def __init__(self, s: TrackerSettings) -> None:
        super().__init__()
        self.s = s
        self.pairs: deque[tuple[int, float, float, float, float]] = deque()  # (t ns, z_x, z_y, q_x, q_y)

    def reset(self) -> None:
        """Forget the pairs (the IMU did not cover an interval: the path has a hole)."""
        self.pairs.clear()

    def add_fix(self, t: int, x: float, y: float, sigma: float) -> tuple[float, float] | None:
        """An accepted fix at phone time t (ns), GF position (m), the fixes' σ per axis as the
        tracker knows it now (m: the floor of the fit's residual, which a few fixes can
        underestimate; learned, or the prior). Returns (ψ rad, σ_ψ rad) once
        ``heading_path_init_min_fixes`` over a path extent of ``heading_path_min_extent_m`` give σ_ψ of
        at most ``heading_path_max_sigma`` with k within ``heading_path_scale`` of 1, else None."""
        s = self.s
        self.pairs.append((t, x, y, self.q[0], self.q[1]))
        oldest = t - int(s.heading_path_window_s * 1e9)
        sparse_oldest = t - int(s.heading_path_sparse_window_s * 1e9)
        while self.pairs and (
            self.pairs[0][0] < sparse_oldest
            or (self.pairs[0][0] < oldest and len(self.pairs) > s.heading_path_init_min_fixes)
        ):
            self.pairs.popleft()
        if len(self.pairs) < s.heading_path_init_min_fixes:
            return None
        fit = fit_rotation([p[1:] for p in self.pairs], max(sigma, s.uwb_sigma_min))
        if fit is None or not measures(fit, s):
            return None
        return fit[0], fit[1]


class HeadingCheck(_GyroPath):
    """While the heading is known: the same fit (:func:`fit_rotation`) over the fixes of the
    last ``heading_check_path_m`` walked (at most ``heading_check_window_s`` old) against the path
    in the gyro's frame, every ``heading_check_hop_s``, compared with the filter's heading
    (``heading_check*`` settings). A length of walk, not a time: standing adds no extent, and the
    windows clear of a turn of the phone come as soon as the walker has gone that far.

    The fixes and the guard mend a heading a few tens of degrees off; one that is off by more
    than the EKF's linearisation can mend (a phone turned end for end in the hand turns the gyro
    by π while the walker goes on; the principal axis of the gait, :mod:`tracker.mounting`, is
    blind to π) walks the PDR away from every fix, and the guard can only pull the position back.
    The walk's shape says where the walker goes whatever the filter believes: a window across the
    turn of the phone does not fit (its residual, hence its σ, is large) and decides nothing; the
    windows after it do."""

    def __init__(self, s: TrackerSettings) -> None:
        super().__init__()
        self.s = s
        self.walked = 0.0  # the path's length (m)
        # (t ns, length walked m, z_x, z_y, q_x, q_y)
        self.pairs: deque[tuple[int, float, float, float, float, float]] = deque()
        self._last_t: int | None = None
        self.strikes = 0

    def reset(self) -> None:
        """Forget the pairs (the path has a hole, or the heading was set anew)."""
        self.pairs.clear()
        self._last_t = None
        self.strikes = 0

    def add_path(self, ds: float, theta_mid: float) -> None:
        """A step share ``ds`` (m) along the gyro's direction ``theta_mid`` (rad, Θ at mid-interval)."""
        super().add_path(ds, theta_mid)
        self.walked += abs(ds)

    def add_fix(
        self, t: int, x: float, y: float, sigma: float, theta_gyro: float, heading: float, var: float
    ) -> tuple[float, float] | None:
        """A fix at phone time t (ns), GF position (m), the fixes' σ (m), Θ at t (rad), the filter's
        heading (rad) and its variance (rad²). Returns (the heading the walk's shape gives, rad,
        its σ, rad) when the filter's has been wrong in ``heading_check_confirm`` checks in a
        row, else None."""
        s = self.s
        if not self.pairs or t - self.pairs[-1][0] >= s.heading_check_pair_s * 1e9:
            self.pairs.append((t, self.walked, x, y, self.q[0], self.q[1]))
        oldest, shortest = t - int(s.heading_check_window_s * 1e9), self.walked - s.heading_check_path_m
        while self.pairs and (self.pairs[0][0] < oldest or self.pairs[0][1] < shortest):
            self.pairs.popleft()
        if self._last_t is not None and t - self._last_t < s.heading_check_hop_s * 1e9:
            return None
        self._last_t = t
        if len(self.pairs) < s.heading_path_min_fixes:
            return None
        fit = fit_rotation([p[2:] for p in self.pairs], max(sigma, s.uwb_sigma_min))
        if fit is None:
            return None
        if not measures(fit, s):
            self.strikes = 0  # the window says nothing: no run of checks across it
            return None
        psi, sig = fit[0], fit[1]
        z = float(wrap(theta_gyro + psi))
        d = float(wrap(z - heading))
        if abs(d) < s.heading_check_rad or d * d < s.gate_chi2_1d * (sig * sig + var):
            self.strikes = 0
            return None
        self.strikes += 1
        if self.strikes < s.heading_check_confirm:
            return None
        self.reset()
        return z, sig
