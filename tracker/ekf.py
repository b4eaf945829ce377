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
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Eq. 8: x_{i|i−1} = A x_{i−1} + [Δs cos θ_m, Δs sin θ_m, Δθ]ᵀ, P = J P Jᵀ + Q.

    x: (3,) [m, m, rad]; P: (3, 3); ds: step length Δs (m); dtheta: heading change (ω̄ − b_ω)·Δt (rad);
    sigma_ds, sigma_dtheta: their standard deviations (m, rad), which make Q = G diag(σ²) Gᵀ.
    θ_m = θ + Δθ/2 is the mid-interval heading. Returns (x, P).
    """
    th = float(x[2]) + 0.5 * dtheta
    c, s = math.cos(th), math.sin(th)
    xn = np.array([x[0] + ds * c, x[1] + ds * s, wrap(float(x[2]) + dtheta)])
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
    Pn = np.array([[q00, q01, q02], [q01, q11, q12], [q02, q12, q22]])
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
    Jacobian) with the UWB position and heading.
    """
    residual = np.atleast_1d(np.asarray(residual, dtype=float))
    H = np.atleast_2d(np.asarray(H, dtype=float))
    R = np.atleast_2d(np.asarray(R, dtype=float))
    if len(residual) == 1:
        return _update_scalar(x, P, float(residual[0]), H[0], float(R[0, 0]), gate)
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


def _update_scalar(
    x: NDArray[np.float64],
    P: NDArray[np.float64],
    nu: float,
    h: NDArray[np.float64],
    r: float,
    gate: float | None,
) -> Update:
    """Eq. 10 for one scalar measurement (heading, or one UWB range), in the same Joseph form."""
    ph = P @ h  # P Hᵀ
    s = float(h @ ph) + r  # S = H P Hᵀ + r
    d2 = nu * nu / s
    if gate is not None and not d2 <= gate:
        return Update(x, P, d2, False)
    k = ph / s  # K = P Hᵀ S⁻¹
    xn = x + k * nu
    xn[2] = wrap(float(xn[2]))
    # Joseph form with I − K H = I − k hᵀ: P' = P − k phᵀ − ph kᵀ + k (hᵀ P h) kᵀ + r k kᵀ
    Pn = P - np.outer(k, ph) - np.outer(ph, k) + s * np.outer(k, k)
    return Update(xn, 0.5 * (Pn + Pn.T), d2, True)
