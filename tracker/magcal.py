"""Adaptive magnetometer calibration and magnetic heading (Eq. 6–7, Section III.D).

The paper models a reading as h_E = C h_m + g (Eq. 6): C holds scale factors, non-orthogonality and
soft iron, g the bias and hard iron. Restricted to the horizontal plane, undisturbed readings taken at
different headings lie on an ellipse; fitting it (Fitzgibbon, Pilu & Fisher 1999, ref. [17], here in
the numerically stable form of Halíř & Flusser 1998) gives the calibration. Eq. 7 then turns a
calibrated reading into an angle.

In 2-D we write the calibration as ``h_cal = C @ (h_raw − center)`` (so ``g = −C @ center`` in Eq. 6's
form), with C symmetric positive definite, chosen so that calibrated readings lie on a circle of radius
``radius`` µT, the geometric mean of the semi-axes (our estimate of the horizontal Earth field). The
symmetric C undoes any soft-iron stretch along any direction; a rotation hidden in the true C cannot be
seen from the ellipse and shows as a constant heading offset, which the tracker learns from UWB with
the magnetic-to-global shift (Section IV) anyway.

Sign convention (Eq. 7): ``heading(h_cal) = atan2(h_y, h_x)`` is the angle of the field in the phone's
horizontal frame. When that frame (x, y, up) is right-handed, the phone's yaw measured counter-clockwise
from the field direction is ``−atan2(h_y, h_x)``: turning the phone left (CCW) turns the field right
(CW) in the phone frame. :meth:`OnlineMagCal.apply` returns that yaw.

Pure: numpy only, no I/O, no clock, no global random state. :class:`OnlineMagCal`'s decisions depend
only on the sequence of readings, never on how it was cut into chunks.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

#: Fewest points that determine a conic (5 degrees of freedom); the fit needs at least this many.
MIN_POINTS = 5
#: Reject a conic whose normalised discriminant (4AC − B²)/(A² + B² + C²), on the centred and scaled
#: data, is below this: numerically a parabola or a line pair (axis ratio beyond ~10⁴), not an ellipse.
_MIN_ELLIPTICITY = 1e-8
#: Reject a fit whose conditioning is this bad (smallest/largest singular value of the reduced scatter).
_RCOND = 1e-12


@dataclass(frozen=True, eq=False)
class EllipseFit:
    """A fitted ellipse and the 2-D calibration of Eq. 6 it implies.

    coeffs: (6,) conic [A, B, C, D, E, F] of A x² + B xy + C y² + D x + E y + F = 0 (raw µT units,
        unit Euclidean norm, sign such that the quadratic part is positive definite).
    center: (2,) µT, raw frame: the hard-iron offset.
    a, b: semi-axes in µT, a ≥ b.
    angle: radians, direction of the major axis from the raw +x axis, in (−π/2, π/2].
    matrix: (2, 2) symmetric positive definite: ``h_cal = matrix @ (h_raw − center)``.
    radius: µT, sqrt(a·b): the norm of every calibrated reading on the ellipse (horizontal Earth field).
    """

    coeffs: NDArray[np.float64]
    center: NDArray[np.float64]
    a: float
    b: float
    angle: float
    matrix: NDArray[np.float64]
    radius: float

    @property
    def offset(self) -> NDArray[np.float64]:
        """(2,) µT: g of Eq. 6, ``h_cal = matrix @ h_raw + offset``."""
        return -self.matrix @ self.center

    @property
    def axis_ratio(self) -> float:
        """a / b ≥ 1 (1 for a circle: no soft iron)."""
        return self.a / self.b


def fit_ellipse(xy: NDArray[np.float64]) -> EllipseFit | None:
    """Eq. 6, Section III.D: direct least-squares ellipse fit (Fitzgibbon 1999, Halíř–Flusser form).

    Minimises the algebraic distance ‖D a‖² subject to the ellipse constraint 4AC − B² = 1, solved
    through the reduced 3×3 eigenproblem of Halíř & Flusser on data first centred on its mean and
    scaled to unit RMS radius (conditioning), then mapped back to raw units.

    xy: (N, 2) µT, horizontal magnetometer readings in the phone's horizontal frame; N ≥ 5.
    Returns None when the points do not determine an ellipse (too few, collinear, non-finite, or the
    best conic is not an ellipse).
    """
    p = np.asarray(xy, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < MIN_POINTS or not np.all(np.isfinite(p)):
        return None
    mean = p.mean(axis=0)
    scale = float(np.sqrt(np.mean(np.sum((p - mean) ** 2, axis=1))))
    if not np.isfinite(scale) or scale <= 0.0:
        return None
    u = (p - mean) / scale
    x, y = u[:, 0], u[:, 1]
    d = np.empty((len(u), 6))
    d[:, 0], d[:, 1], d[:, 2] = x * x, x * y, y * y  # quadratic part of the design matrix (D1)
    d[:, 3], d[:, 4], d[:, 5] = x, y, 1.0  # linear part (D2)
    scatter = d.T @ d
    s1, s2, s3 = scatter[:3, :3], scatter[:3, 3:], scatter[3:, 3:]  # D1ᵀD1, D1ᵀD2, D2ᵀD2
    sv = np.linalg.svd(s3, compute_uv=False)
    if sv[-1] <= _RCOND * sv[0]:
        return None
    t = -np.linalg.solve(s3, s2.T)  # a2 = T a1
    m = s1 + s2 @ t  # reduced scatter matrix
    # C1⁻¹ M with C1 = [[0, 0, 2], [0, −1, 0], [2, 0, 0]] (the constraint 4AC − B²)
    m = np.array([m[2] / 2.0, -m[1], m[0] / 2.0])
    try:
        evals, evecs = np.linalg.eig(m)
    except np.linalg.LinAlgError:
        return None
    evecs = np.real(evecs)
    cond = 4.0 * evecs[0] * evecs[2] - evecs[1] ** 2  # 4AC − B² > 0 picks the ellipse
    ok = np.flatnonzero((cond > 0) & np.isfinite(cond) & (np.abs(np.imag(evals)) < 1e-9))
    if len(ok) == 0:
        return None
    # Exactly one eigenvector satisfies the constraint in theory; with noise-free data two can
    # (eigenvalue 0); take the one with the smallest non-negative eigenvalue (smallest algebraic error).
    a1 = evecs[:, ok[np.argmin(np.abs(np.real(evals[ok])))]]
    if (4.0 * a1[0] * a1[2] - a1[1] ** 2) / float(np.sum(a1**2)) < _MIN_ELLIPTICITY:
        return None
    a2 = t @ a1
    q_u = _conic_matrix(np.concatenate([a1, a2]))
    # back to raw units: u = (p − mean)/scale, [u; 1] = T [p; 1]
    tm = np.array([[1 / scale, 0, -mean[0] / scale], [0, 1 / scale, -mean[1] / scale], [0, 0, 1]])
    q = tm.T @ q_u @ tm
    return _from_conic_matrix(q)


def _conic_matrix(c: NDArray[np.float64]) -> NDArray[np.float64]:
    a, b, cc, d, e, f = c
    return np.array([[a, b / 2, d / 2], [b / 2, cc, e / 2], [d / 2, e / 2, f]])


def _from_conic_matrix(q: NDArray[np.float64]) -> EllipseFit | None:
    """Geometry and calibration of the conic [x y 1] Q [x y 1]ᵀ = 0, or None if not a real ellipse."""
    q = q / np.linalg.norm(q)
    a2 = q[:2, :2]
    if np.linalg.det(a2) <= 0:
        return None
    if a2[0, 0] < 0:  # make the quadratic part positive definite
        q = -q
        a2 = -a2
    try:
        center = -np.linalg.solve(a2, q[:2, 2])
    except np.linalg.LinAlgError:
        return None
    f0 = q[2, 2] + q[:2, 2] @ center  # conic value at the centre
    if not f0 < 0:
        return None  # imaginary ellipse
    mm = a2 / -f0  # (p − c)ᵀ M (p − c) = 1
    lam, vec = np.linalg.eigh(mm)  # ascending: lam[0] ↔ major axis
    if not np.all(lam > 0) or not np.all(np.isfinite(lam)):
        return None
    axes = 1.0 / np.sqrt(lam)
    major = vec[:, 0]
    angle = float(np.arctan2(major[1], major[0]))
    if angle <= -np.pi / 2:
        angle += np.pi
    elif angle > np.pi / 2:
        angle -= np.pi
    radius = float(np.sqrt(axes[0] * axes[1]))
    sqrt_m = vec @ np.diag(np.sqrt(lam)) @ vec.T  # symmetric M^½
    coeffs = np.array([q[0, 0], 2 * q[0, 1], q[1, 1], 2 * q[0, 2], 2 * q[1, 2], q[2, 2]])
    return EllipseFit(
        coeffs=coeffs / np.linalg.norm(coeffs),
        center=center,
        a=float(axes[0]),
        b=float(axes[1]),
        angle=angle,
        matrix=radius * sqrt_m,
        radius=radius,
    )


def calibrate(fit: EllipseFit, xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """Eq. 6 in 2-D: h_cal = C (h_raw − center).

    fit: the ellipse of :func:`fit_ellipse`.  xy: (N, 2) µT raw horizontal readings, phone frame.
    Returns (N, 2) µT calibrated readings; undisturbed ones have norm ``fit.radius``.
    """
    p = np.asarray(xy, dtype=float).reshape(-1, 2)
    # Written out rather than ``(p - center) @ C.T``: a matrix product's rounding depends on the
    # number of rows, and the same readings chunked differently would give other headings.
    (c00, c01), (c10, c11) = fit.matrix.tolist()
    dx = p[:, 0] - float(fit.center[0])
    dy = p[:, 1] - float(fit.center[1])
    out = np.empty_like(p)
    out[:, 0] = c00 * dx + c01 * dy
    out[:, 1] = c10 * dx + c11 * dy
    return out


def heading(xy_cal: NDArray[np.float64]) -> NDArray[np.float64]:
    """Eq. 7: φ = atan2(ĥ_y, ĥ_x), the angle of the calibrated field in the phone's horizontal frame.

    xy_cal: (N, 2) µT calibrated readings (:func:`calibrate`). Returns (N,) radians in (−π, π].
    The phone's yaw, CCW from the field direction, is −φ when (x, y, up) is right-handed.
    """
    p = np.asarray(xy_cal, dtype=float).reshape(-1, 2)
    return np.arctan2(p[:, 1], p[:, 0])


def norm_ratio(fit: EllipseFit, xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """Section III.D: |h_cal| / radius for raw readings xy (N, 2) µT; 1 for an undisturbed reading."""
    cal = calibrate(fit, xy)
    return np.sqrt(np.add.reduce(cal * cal, axis=1)) / fit.radius  # np.linalg.norm's rows


def fit_change(new: EllipseFit, old: EllipseFit) -> float:
    """Relative change between two fits: max(|Δcenter| / radius, ‖ΔC‖_F / ‖C‖_F).

    The calibration matrix C carries both the axes and the angle, and unlike the angle it is well
    defined when the ellipse is (nearly) a circle.
    """
    dc = float(np.linalg.norm(new.center - old.center)) / old.radius
    dm = float(np.linalg.norm(new.matrix - old.matrix) / np.linalg.norm(old.matrix))
    return max(dc, dm)


@dataclass(frozen=True)
class MagCalSettings:
    """Settings of :class:`OnlineMagCal` (Section III.D: "used only once the calibration is stable").

    Counts are in readings kept after decimation ("accepted readings") unless said otherwise.
    """

    #: Keep every n-th raw reading (by its index in the stream; 80 Hz → 20 Hz with 4).
    decimation: int = 4
    #: Readings buffered before the first fit.
    min_samples: int = 60
    #: Ring buffer length: the fit uses at most this many recent readings.
    max_readings: int = 1000
    #: Refit after every K accepted readings while not stable (deterministic reading counts:
    #: chunk-independent) ...
    refit_every: int = 20
    #: ... and after every K accepted readings once stable (refinement and the "moving again" check;
    #: a sudden change is caught sooner by the rejection rate below). 200 = 10 s at 20 Hz.
    refit_every_stable: int = 200
    #: Stable when the last M refits each changed by less than ``stable_tolerance`` (see fit_change).
    stable_refits: int = 3
    #: Relative change (centre / radius, matrix Frobenius) counted as "not moving".
    stable_tolerance: float = 0.03
    #: A stable fit is lost when a refit departs from it by more than this.
    lose_tolerance: float = 0.08
    #: Heading spread: angular bins around the fitted centre (calibrated angles) ...
    heading_bins: int = 12
    #: ... of which this many must hold readings (9 of 12 = 270°) ...
    min_bins: int = 9
    #: ... with at least this many readings each (one stray reading does not fill a bin).
    min_per_bin: int = 3
    #: ... or the buffered readings span at least this much gyro-integrated yaw (rad, 270°).
    min_yaw_span_rad: float = 1.5 * np.pi
    #: Readings whose |h_cal| departs from the calibrated norm by more than this fraction are
    #: disturbed (steel racks): not used for heading, not added to the fit once stable, and trimmed
    #: from each refit.
    norm_tolerance: float = 0.15
    #: While stable, when more than ``max_rejected_fraction`` of the last ``reject_window`` readings
    #: are disturbed, the calibration itself has changed (the phone moved near new iron, not past a
    #: rack): drop it and start collecting again. 400 readings = 20 s at the decimated 20 Hz.
    reject_window: int = 400
    max_rejected_fraction: float = 0.75
    #: Plausible horizontal Earth field (µT): fits outside are refused.
    min_radius_ut: float = 5.0
    max_radius_ut: float = 100.0
    #: Largest plausible soft-iron axis ratio a/b.
    max_axis_ratio: float = 3.0
    #: Raw readings reported by :meth:`OnlineMagCal.state` (for the report's Fig. 3).
    state_samples: int = 400


@dataclass
class _Buffer:
    """Ring buffer of accepted readings (xy µT, yaw rad or NaN)."""

    size: int
    xy: NDArray[np.float64] = field(init=False)
    yaw: NDArray[np.float64] = field(init=False)
    count: int = 0  # readings ever written
    start: int = 0  # readings before this (ever-written index) are forgotten (after a reset)

    def __post_init__(self) -> None:
        self.xy = np.zeros((self.size, 2))
        self.yaw = np.full(self.size, np.nan)

    def push(self, xy: NDArray[np.float64], yaw: NDArray[np.float64]) -> None:
        n = len(xy)
        if n == 0:
            return
        if n > self.size:
            xy, yaw = xy[-self.size :], yaw[-self.size :]
            self.count += n - self.size
            n = self.size
        idx = (self.count + np.arange(n)) % self.size
        self.xy[idx] = xy
        self.yaw[idx] = yaw
        self.count += n

    def __len__(self) -> int:
        return min(self.count - self.start, self.size)

    def ordered(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        n = len(self)
        idx = (self.count - n + np.arange(n)) % self.size
        return self.xy[idx], self.yaw[idx]

    def clear(self) -> None:
        self.start = self.count


class OnlineMagCal:
    """Section III.D: online ellipse calibration, used only once stable; Eq. 7 heading from it.

    Feed readings with :meth:`add`; the buffered readings are refitted every ``refit_every`` accepted
    readings (robustly: fit, trim readings off the ellipse by ``norm_tolerance``, refit). The
    calibration becomes stable when the last ``stable_refits`` refits stopped moving and the readings
    cover enough headings; it is lost when a refit moves away from it or when disturbed readings
    persist. ``events`` collects ``(t_ns, 'stable' | 'lost')`` decisions; :meth:`drain_events` takes them.
    """

    def __init__(self, settings: MagCalSettings | None = None) -> None:
        self.settings = settings or MagCalSettings()
        s = self.settings
        if s.decimation < 1 or min(s.refit_every, s.refit_every_stable) < 1 or s.min_samples < MIN_POINTS:
            raise ValueError(
                "MagCalSettings: decimation, refit_every(_stable) >= 1 and min_samples >= 5 required"
            )
        self._buf = _Buffer(s.max_readings)
        self._n_seen = 0  # raw readings seen (decimation index)
        self._n_accepted = 0  # readings added to the buffer
        self._since_refit = 0  # accepted readings since the last refit (refit schedule)
        self._ok_hist = np.zeros(0, dtype=bool)
        self.n_rejected = 0  # readings refused by the norm test while stable
        self._candidate: EllipseFit | None = None  # latest refit
        self._in_use: EllipseFit | None = None  # the stable calibration
        self._agree = 0  # consecutive refits that did not move
        self.events: list[tuple[int, str]] = []
        # The last add's segments: (index of its last kept reading, calibration in use after it),
        # and the kept readings' positions in the input (for add_apply).
        self._marks: list[tuple[int, EllipseFit | None]] = []
        self._kept = np.zeros(0, dtype=np.int64)

    # -- public state ---------------------------------------------------------------------------
    @property
    def stable(self) -> bool:
        """True when the calibration is stable and used for heading."""
        return self._in_use is not None

    @property
    def fit(self) -> EllipseFit | None:
        """The calibration in use when stable, else the latest (tentative) refit, or None."""
        return self._in_use if self._in_use is not None else self._candidate

    def drain_events(self) -> list[tuple[int, str]]:
        """Return and clear the ``(t_ns, 'stable' | 'lost')`` decisions made so far."""
        out, self.events = self.events, []
        return out

    # -- feeding --------------------------------------------------------------------------------
    def add(
        self,
        t_ns: NDArray[np.int64],
        xy: NDArray[np.float64],
        yaw: NDArray[np.float64] | None = None,
    ) -> None:
        """Section III.D: take horizontal magnetometer readings, in time order.

        t_ns: (N,) int64 epoch ns, phone clock (stamps the stable/lost events).
        xy: (N, 2) µT, raw horizontal field in the phone's horizontal frame.
        yaw: (N,) rad, gyro-integrated (unwrapped) yaw at each reading, or None if unknown.
        Non-finite readings are skipped (they still count for decimation).
        """
        s = self.settings
        t = np.asarray(t_ns, dtype=np.int64).reshape(-1)
        p = np.asarray(xy, dtype=float).reshape(-1, 2)
        n = len(p)
        if len(t) != n:
            raise ValueError(f"t_ns has {len(t)} readings but xy has {n}")
        w = np.full(n, np.nan) if yaw is None else np.asarray(yaw, dtype=float).reshape(-1)
        if len(w) != n:
            raise ValueError(f"yaw has {len(w)} readings but xy has {n}")
        idx = self._n_seen + np.arange(n)
        self._n_seen += n
        keep = (idx % s.decimation == 0) & np.isfinite(p).all(axis=1)
        t, p, w = t[keep], p[keep], w[keep]
        self._marks = []
        i = 0
        while i < len(p):
            i = self._consume(t, p, w, i)
            self._marks.append((i - 1, self._in_use))
        self._kept = np.flatnonzero(keep)

    def add_apply(
        self,
        t_ns: NDArray[np.int64],
        xy: NDArray[np.float64],
        yaw: NDArray[np.float64] | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """:meth:`add` the readings, then :meth:`apply` to each the calibration in force once it
        was taken (a decision at a reading holds from that reading on), so that the headings do not
        depend on how the readings were chunked. Returns (phi, valid) as :meth:`apply`."""
        before = self._in_use
        self.add(t_ns, xy, yaw)
        p = np.asarray(xy, dtype=float).reshape(-1, 2)
        phi, valid = np.full(len(p), np.nan), np.zeros(len(p), dtype=bool)
        # Reading j (original position) takes the state after the last segment ending at or before j.
        ends = self._kept[[k for k, _ in self._marks]] if self._marks else np.zeros(0, dtype=np.int64)
        fits = [before] + [f for _, f in self._marks]
        which = np.searchsorted(ends, np.arange(len(p)), side="right")
        for g in np.unique(which).tolist():
            f = fits[g]
            if f is not None:
                sel = which == g
                phi[sel], valid[sel] = self._apply_fit(f, p[sel])
        return phi, valid

    def _consume(self, t: NDArray[np.int64], p: NDArray[np.float64], w: NDArray[np.float64], i: int) -> int:
        """Process candidates from i up to the next decision point (refit or reset); return new i."""
        s = self.settings
        if self._in_use is None:
            need = max(1, s.refit_every - self._since_refit)  # accepted readings until the next refit
            end = i + min(need, len(p) - i)
            self._buf.push(p[i:end], w[i:end])
            self._n_accepted += end - i
            self._since_refit += end - i
            if self._since_refit >= s.refit_every:
                self._refit(int(t[end - 1]))
            return end
        need = max(1, s.refit_every_stable - self._since_refit)
        # look ahead no further than a decision can lie: the result does not depend on this window
        rest = p[i : i + need + s.reject_window]
        ok = np.abs(norm_ratio(self._in_use, rest) - 1.0) <= s.norm_tolerance
        # position (within rest) of the accepted reading that triggers the next refit
        acc_pos = np.flatnonzero(ok)
        refit_at = acc_pos[need - 1] if len(acc_pos) >= need else None
        # disturbed readings among the last ``reject_window`` tested ones (history carried across chunks)
        w_len = s.reject_window
        hist = np.concatenate([self._ok_hist, ok])
        cum = np.concatenate([[0], np.cumsum(~hist)])
        end = len(self._ok_hist) + np.arange(1, len(rest) + 1)  # window ends, exclusive, in hist
        bad = cum[end] - cum[np.maximum(end - w_len, 0)]
        limit = int(np.ceil(s.max_rejected_fraction * w_len))
        over = np.flatnonzero((end >= w_len) & (bad >= limit))
        reset_at = over[0] if len(over) else None
        stops = [x for x in (refit_at, reset_at) if x is not None]
        stop = int(min(stops)) if stops else len(rest) - 1
        seg_ok = ok[: stop + 1]
        self._buf.push(rest[: stop + 1][seg_ok], w[i : i + stop + 1][seg_ok])
        n_ok = int(seg_ok.sum())
        self._n_accepted += n_ok
        self._since_refit += n_ok
        self.n_rejected += stop + 1 - n_ok
        self._ok_hist = hist[: len(self._ok_hist) + stop + 1][-w_len:]
        if reset_at is not None and stop == reset_at:
            self._lose(int(t[i + stop]), clear=True)
        elif refit_at is not None and stop == refit_at:
            self._refit(int(t[i + stop]))
        return i + stop + 1

    # -- decisions ------------------------------------------------------------------------------
    def _robust_fit(self, xy: NDArray[np.float64]) -> EllipseFit | None:
        s = self.settings
        f = fit_ellipse(xy)
        if f is None:
            return None
        inl = np.abs(norm_ratio(f, xy) - 1.0) <= s.norm_tolerance
        if inl.sum() >= s.min_samples and not inl.all():
            f = fit_ellipse(xy[inl])
        if f is None or not (s.min_radius_ut <= f.radius <= s.max_radius_ut):
            return None
        if f.axis_ratio > s.max_axis_ratio:
            return None
        return f

    def _spread_ok(self, f: EllipseFit, xy: NDArray[np.float64], yaw: NDArray[np.float64]) -> bool:
        s = self.settings
        ang = heading(calibrate(f, xy))
        bins = np.floor((ang + np.pi) / (2 * np.pi) * s.heading_bins).astype(int) % s.heading_bins
        counts = np.bincount(bins, minlength=s.heading_bins)
        if int(np.sum(counts >= s.min_per_bin)) >= s.min_bins:
            return True
        fin = yaw[np.isfinite(yaw)]
        return len(fin) > 0 and float(fin.max() - fin.min()) >= s.min_yaw_span_rad

    def _refit(self, t_ns: int) -> None:
        s = self.settings
        self._since_refit = 0
        if len(self._buf) < s.min_samples:
            return
        xy, yaw = self._buf.ordered()
        f = self._robust_fit(xy)
        if f is None:
            self._candidate = None
            self._agree = 0
            if self._in_use is not None:
                self._lose(t_ns, clear=False)
            return
        prev = self._candidate
        self._agree = self._agree + 1 if prev is not None and fit_change(f, prev) < s.stable_tolerance else 0
        self._candidate = f
        if self._in_use is not None:
            if fit_change(f, self._in_use) > s.lose_tolerance:
                self._lose(t_ns, clear=False)
            else:
                self._in_use = f  # refine: more data, same calibration
            return
        if self._agree >= s.stable_refits and self._spread_ok(f, xy, yaw):
            self._in_use = f
            self._ok_hist = np.zeros(0, dtype=bool)
            self.events.append((t_ns, "stable"))

    def _lose(self, t_ns: int, clear: bool) -> None:
        self._in_use = None
        self._agree = 0
        self._since_refit = 0
        self._ok_hist = np.zeros(0, dtype=bool)
        if clear:
            self._buf.clear()
            self._candidate = None
        self.events.append((t_ns, "lost"))

    # -- use --------------------------------------------------------------------------------------
    def apply(self, xy: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Eq. 7 with the sign convention of the module: the phone's yaw from raw readings.

        xy: (N, 2) µT raw horizontal readings, phone horizontal frame ((x, y, up) right-handed).
        Returns phi: (N,) rad, yaw of the phone CCW from the magnetic field direction, −atan2(ĥ_y, ĥ_x)
        (NaN while not stable), and valid: (N,) bool, False where not stable, the reading is not finite
        or its calibrated norm departs from the calibrated field by more than ``norm_tolerance``.
        """
        p = np.asarray(xy, dtype=float).reshape(-1, 2)
        if self._in_use is None:
            return np.full(len(p), np.nan), np.zeros(len(p), dtype=bool)
        return self._apply_fit(self._in_use, p)

    def _apply_fit(
        self, f: EllipseFit, p: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        cal = calibrate(f, p)
        phi = -heading(cal)
        ratio = np.sqrt(np.add.reduce(cal * cal, axis=1)) / f.radius  # np.linalg.norm's rows
        valid = np.isfinite(ratio) & (np.abs(ratio - 1.0) <= self.settings.norm_tolerance)
        return phi, valid

    def state(self) -> dict[str, Any]:
        """The calibration for maps and reports (Fig. 3): JSON-ready dict.

        center: [cx, cy] µT or None; matrix: [[..], [..]] or None; radius: µT or None; stable: bool;
        axes: [a, b] µT or None; angle: rad or None; samples: up to ``state_samples`` raw buffered
        readings [[hx, hy], ...] µT (evenly spaced over the buffer); accepted, rejected: counts.
        """
        f = self.fit
        xy, _ = self._buf.ordered()
        k = self.settings.state_samples
        if len(xy) > k:
            xy = xy[np.linspace(0, len(xy) - 1, k).round().astype(int)]
        return {
            "center": None if f is None else [float(v) for v in f.center],
            "matrix": None if f is None else [[float(v) for v in row] for row in f.matrix],
            "radius": None if f is None else float(f.radius),
            "axes": None if f is None else [float(f.a), float(f.b)],
            "angle": None if f is None else float(f.angle),
            "stable": self.stable,
            "samples": [[float(a), float(b)] for a, b in xy],
            "accepted": int(self._n_accepted),
            "rejected": int(self.n_rejected),
        }
