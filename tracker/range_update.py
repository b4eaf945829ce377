"""Raw UWB anchor ranges in the EKF, Section IV, Eq. 12 with h(x) = |anchor − blinker|.

Pure functions; :class:`tracker.person.PersonTracker` keeps the learned range noise and body-shadow
bias (:class:`RangeNoise`) and calls them once per anchor of a range epoch. Frames: GF (m, m, rad).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tracker import ekf
from tracker.settings import TrackerSettings
from tracker.uwb import is_body_shadowed, multilaterate, range_model


@dataclass
class RangeNoise:
    """What the ranges have taught so far: their σ (m, from ``range_sigma_init``) and the bias (m)
    a body between anchor and blinker adds to a range."""

    sigma: float
    shadow_bias: float = 0.0


@dataclass(frozen=True)
class RangeUpdate:
    """One range's correction and what it taught: new range σ (m) and body-shadow bias (m)."""

    update: ekf.Update
    range_sigma: float
    shadow_bias: float


def range_update(
    x: NDArray[np.float64],
    P: NDArray[np.float64],
    anchor: NDArray[np.float64],
    r: float,
    tag_z: float,
    heading_known: bool,
    range_sigma: float,
    shadow_bias: float,
    s: TrackerSettings,
) -> RangeUpdate:
    """Eq. 12, Section IV, for one range: ν = r − b − |a − p_blinker|, H = ∂h/∂x (1, 3),
    R = σ_r² (× ``shadow_variance_factor`` when the body is between the phone and the anchor),
    gated at ``gate_chi2_1d``.

    x: (3,) [m, m, rad] GF; P: (3, 3); anchor: (3,) anchor position (m, GF); r: measured range (m);
    tag_z: blinker height (m); heading_known: else no lever arm and no heading in H;
    range_sigma: learned σ_r (m); shadow_bias: learned body-shadow bias b (m).
    An accepted range updates b (shadowed: b ← clip(b + η ν, 0, max)) or σ_r (covariance
    matching: σ_r² ← (1−η) σ_r² + η (ν² − HPHᵀ)), each with η = ``uwb_sigma_learn_rate``.
    """
    pred, J = range_model(x[:2], float(x[2]), anchor, tag_z, s.lever_arm_m if heading_known else 0.0)
    if not heading_known:
        J = J.copy()
        J[2] = 0.0
    var = range_sigma**2
    bias = 0.0
    shadowed = heading_known and bool(is_body_shadowed(x[:2], float(x[2]), anchor[:2]))
    if shadowed:
        var *= s.shadow_variance_factor
        bias = shadow_bias
    res = np.array([r - bias - pred])  # ν = r − b − h(x)
    u = ekf.update(x, P, res, J[None, :], np.array([[var]]), s.gate_chi2_1d)
    if not u.accepted:
        return RangeUpdate(u, range_sigma, shadow_bias)
    lr = s.uwb_sigma_learn_rate
    prior = float(J @ P @ J)  # H P Hᵀ
    if shadowed:
        shadow_bias = float(np.clip(shadow_bias + lr * float(res[0]), 0.0, s.shadow_bias_max))
    else:
        r2 = float(res[0] ** 2) - prior
        range_sigma = float(
            np.clip(
                math.sqrt((1 - lr) * range_sigma**2 + lr * max(r2, s.uwb_sigma_min**2)),
                s.uwb_sigma_min,
                s.range_sigma_max,
            )
        )
    return RangeUpdate(u, range_sigma, shadow_bias)


def range_init(
    anchors: NDArray[np.float64],
    ranges: NDArray[np.float64],
    tag_z: float,
    range_sigma: float,
    s: TrackerSettings,
) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """The filter's first position from one epoch of ranges (multilateration, Section IV).

    anchors: (N, 3) m GF; ranges: (N,) m; tag_z: blinker height (m); range_sigma: σ_r (m).
    Position variance (``range_init_sigmas``·max(σ_r, ``range_init_sigma_min_m``))², heading
    unknown (π²). Returns (x, P) or None when the multilateration fails.
    """
    res = multilaterate(anchors, ranges, tag_z)
    if res is None or not res.ok:
        return None
    s2 = max(range_sigma, s.range_init_sigma_min_m) ** 2 * s.range_init_sigmas**2
    return np.array([res.xy[0], res.xy[1], 0.0]), np.diag([s2, s2, np.pi**2])


def epoch_update(
    x: NDArray[np.float64],
    P: NDArray[np.float64],
    anchors: NDArray[np.float64],
    ranges: NDArray[np.float64],
    tag_z: float,
    heading_known: bool,
    range_sigma: float,
    shadow_bias: float,
    s: TrackerSettings,
) -> tuple[NDArray[np.float64], NDArray[np.float64], float, float, int]:
    """One epoch of ranges, one scalar :func:`range_update` per anchor in turn (Eq. 12).

    anchors: (N, 3) m GF; ranges: (N,) m; the rest as in :func:`range_update`.
    Returns (x, P, range σ, shadow bias, the number of ranges gated).
    """
    gated = 0
    for anc, r in zip(anchors, ranges, strict=True):
        ru = range_update(x, P, anc, r, tag_z, heading_known, range_sigma, shadow_bias, s)
        if not ru.update.accepted:
            gated += 1
            continue
        range_sigma, shadow_bias = ru.range_sigma, ru.shadow_bias
        x, P = ru.update.x, ru.update.P
    return x, P, range_sigma, shadow_bias, gated


def pop_epoch(queue: deque[tuple[int, str, float]], window_ns: int) -> list[tuple[int, str, float]]:
    """Take one epoch from the range queue (t ns master clock, anchor, m): the ranges within
    window_ns (``range_epoch_s``) of the first one."""
    t0 = queue[0][0]
    epoch = []
    while queue and queue[0][0] - t0 <= window_ns:
        epoch.append(queue.popleft())
    return epoch
