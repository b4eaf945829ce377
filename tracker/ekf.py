"""The tracking filter, Section IV, Eq. 8–12: an EKF on the state x = [x, y, θ] (GF, m, m, rad).

Pure functions: ``predict`` (Eq. 8, once per step, or in pieces of a step), ``diffuse`` (random
walk between steps), ``update`` (Eq. 10 and 12 for any linearised measurement), ``gate``. The
stateful :class:`tracker.person.PersonTracker` is a thin shell that calls them.

Differences from the paper, each for a reason the paper leaves open:
- the heading used for a step's displacement is the mid-step heading θ + Δθ/2 (the paper uses the
  heading at the step's start; both agree for straight walking, the mid-step one has no lag in turns);
- Δθ is the integral of the bias-corrected vertical angular rate over the interval (Eq. 8's
  (ω̄ − b_ω)·Δt), integrated over every sample, not only inside steps;
- the covariance is updated in Joseph form, which stays symmetric positive definite in floating
  point where the paper's (I − K C) P does not;
- every correction is gated by its Mahalanobis distance (chi-square) so NLOS outliers are refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

I3 = np.eye(3)


def wrap(a: float | NDArray[np.float64]) -> float | NDArray[np.float64]:
    """Angle(s) wrapped to [−π, π)."""
    return (
        (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi
        if isinstance(a, np.ndarray)
        else ((a + math.pi) % (2 * math.pi) - math.pi)
    )


def predict(
    x: NDArray[np.float64],
    P: NDArray[np.float64],
    ds: float,
    dtheta: float,
    sigma_ds: float,
    sigma_dtheta: float,
    q_pos: float = 0.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Eq. 8: x_{i|i−1} = A x_{i−1} + [Δs cos θ_m, Δs sin θ_m, Δθ]ᵀ, P = J P Jᵀ + Q.

    x: (3,) [m, m, rad]; P: (3, 3); ds: step length Δs (m); dtheta: heading change (ω̄ − b_ω)·Δt (rad);
    sigma_ds, sigma_dtheta: their standard deviations (m, rad), which make Q = G diag(σ²) Gᵀ.
    θ_m = θ + Δθ/2 is the mid-interval heading. q_pos: a position random walk (m²) added after
    Eq. 8, the same numbers as :func:`diffuse` (P, q_pos, 0) of the result. Returns (x, P).
    """
    x0, x1, x2 = x.tolist()
    th = x2 + 0.5 * dtheta
    c, s = math.cos(th), math.sin(th)
    xn = np.array([x0 + ds * c, x1 + ds * s, (x2 + dtheta + math.pi) % (2 * math.pi) - math.pi])  # wrap
    # J_x^f = ∂f/∂x = [[1, 0, −Δs sin θ_m], [0, 1, Δs cos θ_m], [0, 0, 1]]
    # G = ∂f/∂(Δs, Δθ) = [[c, −Δs s/2], [s, Δs c/2], [0, 1]]; Q = G diag(σ_Δs², σ_Δθ²) Gᵀ.
    # Written out for the 3x3 case (the filter runs per step and per UWB fix: numpy's small-matrix
    # overhead would dominate).
    a, b = -ds * s, ds * c
    (p00, p01, p02), (_, p11, p12), (_, _, p22) = P.tolist()
    # J P Jᵀ
    q00 = p00 + 2 * a * p02 + a * a * p22
    q01 = p01 + a * p12 + b * p02 + a * b * p22
    q02 = p02 + a * p22
    q11 = p11 + 2 * b * p12 + b * b * p22
    q12 = p12 + b * p22
    q22 = p22
    vs, vt = sigma_ds**2, sigma_dtheta**2
    g01, g11 = -0.5 * ds * s, 0.5 * ds * c
    q00 += c * c * vs + g01 * g01 * vt
    q01 += c * s * vs + g01 * g11 * vt
    q02 += g01 * vt
    q11 += s * s * vs + g11 * g11 * vt
    q12 += g11 * vt
    q22 += vt
    if q_pos:
        q00 += q_pos  # + diag(q_pos, q_pos, 0), as diffuse
        q11 += q_pos
    Pn = np.array([q00, q01, q02, q01, q11, q12, q02, q12, q22]).reshape(3, 3)
    return xn, Pn


def diffuse(P: NDArray[np.float64], q_pos: float, q_theta: float) -> NDArray[np.float64]:
    """Random-walk process noise: P + diag(q_pos, q_pos, q_theta) (variances, m² and rad²)."""
    Pn = P.copy()
    Pn[0, 0] += q_pos
    Pn[1, 1] += q_pos
    Pn[2, 2] += q_theta
    return Pn


@dataclass(frozen=True)
class Update:
    """The outcome of one correction: new state and covariance, Mahalanobis d², accepted or gated."""

    x: NDArray[np.float64]
    P: NDArray[np.float64]
    d2: float
    accepted: bool


def mahalanobis2(
    residual: NDArray[np.float64], H: NDArray[np.float64], P: NDArray[np.float64], R: NDArray[np.float64]
) -> float:
    """d² = νᵀ S⁻¹ ν with S = H P Hᵀ + R."""
    S = H @ P @ H.T + R
    return float(residual @ np.linalg.solve(S, residual))


def update(
    x: NDArray[np.float64],
    P: NDArray[np.float64],
    residual: NDArray[np.float64],
    H: NDArray[np.float64],
    R: NDArray[np.float64],
    gate: float | None = None,
) -> Update:
    """Eq. 10 / Eq. 12: Kalman correction with a linearised measurement, gated, in Joseph form.

    x: (3,); P: (3, 3); residual: (m,) ν = z − h(x) with angles already wrapped; H: (m, 3) ∂h/∂x;
    R: (m, m) measurement covariance; gate: chi-square bound on d² (None: always accept).
    Eq. 10 is H = C = [0 0 1] with the magnetometer heading; Eq. 12 is H = I (or the lever-arm
    Jacobian) with the UWB position and heading. One- and two-dimensional measurements (every
    measurement of the tracker) are written out in scalars (:func:`update_1d`, :func:`update_2d`): numpy's
    small-matrix overhead would dominate; larger ones use numpy.
    """
    residual = np.atleast_1d(np.asarray(residual, dtype=float))
    H = np.atleast_2d(np.asarray(H, dtype=float))
    R = np.atleast_2d(np.asarray(R, dtype=float))
    if len(residual) == 1:
        return update_1d(x, P, float(residual[0]), H[0].tolist(), float(R[0, 0]), gate)
    if len(residual) == 2:
        (n0, n1), (h0, h1), (r0, r1) = residual.tolist(), H.tolist(), R.tolist()
        return update_2d(x, P, n0, n1, h0, h1, r0[0], r0[1], r1[1], gate)
    # S = H P Hᵀ + R
    S = H @ P @ H.T + R
    d2 = float(residual @ np.linalg.solve(S, residual))
    if gate is not None and not d2 <= gate:
        return Update(x, P, d2, False)
    # K = P Hᵀ S⁻¹
    K = np.linalg.solve(S, H @ P).T
    xn = x + K @ residual
    xn[2] = wrap(float(xn[2]))
    # Joseph form P = (I−KH) P (I−KH)ᵀ + K R Kᵀ: stays symmetric positive definite in floating point.
    IKH = I3 - K @ H
    Pn = IKH @ P @ IKH.T + K @ R @ K.T
    return Update(xn, 0.5 * (Pn + Pn.T), d2, True)


def update_2d(
    x: NDArray[np.float64],
    P: NDArray[np.float64],
    n0: float,
    n1: float,
    h0: list[float],
    h1: list[float],
    r00: float,
    r01: float,
    r11: float,
    gate: float | None,
) -> Update:
    """:func:`update` for a two-dimensional measurement (a UWB fix, Eq. 12), in scalars.

    x: (3,); P: (3, 3) symmetric; n0, n1: ν (m); h0, h1: the two rows of H (3 each);
    r00, r01, r11: R (symmetric, m²); gate: chi-square bound on d² (None: always accept).
    The same equations as :func:`update`, S⁻¹ in closed form (a 2x2 inverse).
    """
    (p00, p01, p02), (_, p11, p12), (_, _, p22) = P.tolist()
    a0, a1, a2 = h0
    b0, b1, b2 = h1
    # P Hᵀ, column per measurement row (P symmetric)
    u0 = p00 * a0 + p01 * a1 + p02 * a2
    u1 = p01 * a0 + p11 * a1 + p12 * a2
    u2 = p02 * a0 + p12 * a1 + p22 * a2
    v0 = p00 * b0 + p01 * b1 + p02 * b2
    v1 = p01 * b0 + p11 * b1 + p12 * b2
    v2 = p02 * b0 + p12 * b1 + p22 * b2
    # S = H P Hᵀ + R
    s00 = a0 * u0 + a1 * u1 + a2 * u2 + r00
    s01 = a0 * v0 + a1 * v1 + a2 * v2 + r01
    s11 = b0 * v0 + b1 * v1 + b2 * v2 + r11
    det = s00 * s11 - s01 * s01
    # S⁻¹ = [[s11, −s01], [−s01, s00]] / det
    i00, i01, i11 = s11 / det, -s01 / det, s00 / det
    w0 = i00 * n0 + i01 * n1  # S⁻¹ ν
    w1 = i01 * n0 + i11 * n1
    d2 = n0 * w0 + n1 * w1  # d² = νᵀ S⁻¹ ν
    if gate is not None and not d2 <= gate:
        return Update(x, P, d2, False)
    # K = P Hᵀ S⁻¹ (3x2)
    k00, k01 = u0 * i00 + v0 * i01, u0 * i01 + v0 * i11
    k10, k11 = u1 * i00 + v1 * i01, u1 * i01 + v1 * i11
    k20, k21 = u2 * i00 + v2 * i01, u2 * i01 + v2 * i11
    x0, x1, x2 = x.tolist()
    xn = np.array([x0 + k00 * n0 + k01 * n1, x1 + k10 * n0 + k11 * n1, wrap(x2 + k20 * n0 + k21 * n1)])
    # Joseph form P = (I−KH) P (I−KH)ᵀ + K R Kᵀ: stays symmetric positive definite in floating point.
    m00, m01, m02 = 1.0 - k00 * a0 - k01 * b0, -k00 * a1 - k01 * b1, -k00 * a2 - k01 * b2
    m10, m11, m12 = -k10 * a0 - k11 * b0, 1.0 - k10 * a1 - k11 * b1, -k10 * a2 - k11 * b2
    m20, m21, m22 = -k20 * a0 - k21 * b0, -k20 * a1 - k21 * b1, 1.0 - k20 * a2 - k21 * b2
    # (I−KH) P, rows
    c00, c01, c02 = (
        m00 * p00 + m01 * p01 + m02 * p02,
        m00 * p01 + m01 * p11 + m02 * p12,
        m00 * p02 + m01 * p12 + m02 * p22,
    )
    c10, c11, c12 = (
        m10 * p00 + m11 * p01 + m12 * p02,
        m10 * p01 + m11 * p11 + m12 * p12,
        m10 * p02 + m11 * p12 + m12 * p22,
    )
    c20, c21, c22 = (
        m20 * p00 + m21 * p01 + m22 * p02,
        m20 * p01 + m21 * p11 + m22 * p12,
        m20 * p02 + m21 * p12 + m22 * p22,
    )
    # K R, rows
    e00, e01 = k00 * r00 + k01 * r01, k00 * r01 + k01 * r11
    e10, e11 = k10 * r00 + k11 * r01, k10 * r01 + k11 * r11
    e20, e21 = k20 * r00 + k21 * r01, k20 * r01 + k21 * r11
    q00 = c00 * m00 + c01 * m01 + c02 * m02 + e00 * k00 + e01 * k01
    q11 = c10 * m10 + c11 * m11 + c12 * m12 + e10 * k10 + e11 * k11
    q22 = c20 * m20 + c21 * m21 + c22 * m22 + e20 * k20 + e21 * k21
    # off-diagonal: the mean of (i, j) and (j, i), as 0.5 (Pn + Pnᵀ)
    q01 = 0.5 * (
        c00 * m10
        + c01 * m11
        + c02 * m12
        + e00 * k10
        + e01 * k11
        + c10 * m00
        + c11 * m01
        + c12 * m02
        + e10 * k00
        + e11 * k01
    )
    q02 = 0.5 * (
        c00 * m20
        + c01 * m21
        + c02 * m22
        + e00 * k20
        + e01 * k21
        + c20 * m00
        + c21 * m01
        + c22 * m02
        + e20 * k00
        + e21 * k01
    )
    q12 = 0.5 * (
        c10 * m20
        + c11 * m21
        + c12 * m22
        + e10 * k20
        + e11 * k21
        + c20 * m10
        + c21 * m11
        + c22 * m12
        + e20 * k10
        + e21 * k11
    )
    Pn = np.array([q00, q01, q02, q01, q11, q12, q02, q12, q22]).reshape(3, 3)
    return Update(xn, Pn, d2, True)


def update_1d(
    x: NDArray[np.float64],
    P: NDArray[np.float64],
    nu: float,
    h: list[float],
    r: float,
    gate: float | None,
) -> Update:
    """:func:`update` for one scalar measurement (heading, Eq. 10, or one UWB range), in the same
    Joseph form, written out in scalars.

    x: (3,); P: (3, 3) symmetric; nu: ν (wrapped if an angle); h: the row of H (3 floats);
    r: R (variance); gate: chi-square bound on d² (None: always accept).
    """
    (p00, p01, p02), (_, p11, p12), (_, _, p22) = P.tolist()
    a0, a1, a2 = h
    u0 = p00 * a0 + p01 * a1 + p02 * a2  # P Hᵀ
    u1 = p01 * a0 + p11 * a1 + p12 * a2
    u2 = p02 * a0 + p12 * a1 + p22 * a2
    s = a0 * u0 + a1 * u1 + a2 * u2 + r  # S = H P Hᵀ + r
    d2 = nu * nu / s
    if gate is not None and not d2 <= gate:
        return Update(x, P, d2, False)
    k0, k1, k2 = u0 / s, u1 / s, u2 / s  # K = P Hᵀ S⁻¹
    x0, x1, x2 = x.tolist()
    xn = np.array([x0 + k0 * nu, x1 + k1 * nu, wrap(x2 + k2 * nu)])
    # Joseph form with I − K H = I − k hᵀ: P' = P − k uᵀ − u kᵀ + k (hᵀ P h) kᵀ + r k kᵀ (u = P h)
    q00 = p00 - 2.0 * k0 * u0 + s * k0 * k0
    q01 = p01 - k0 * u1 - u0 * k1 + s * k0 * k1
    q02 = p02 - k0 * u2 - u0 * k2 + s * k0 * k2
    q11 = p11 - 2.0 * k1 * u1 + s * k1 * k1
    q12 = p12 - k1 * u2 - u1 * k2 + s * k1 * k2
    q22 = p22 - 2.0 * k2 * u2 + s * k2 * k2
    Pn = np.array([q00, q01, q02, q01, q11, q12, q02, q12, q22]).reshape(3, 3)
    return Update(xn, Pn, d2, True)
