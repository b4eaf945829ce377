"""UWB: ranges from the anchors to the blinker (noise, body shadowing, rack NLOS, dropouts, outliers,
outages, master clock) and the simulated master's least-squares fixes; inter-anchor ranges.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from loggers.sim.body import _Body, _gaps
from loggers.sim.helpers import _rng
from loggers.sim.params import (
    MASTER_BOUNDS_MARGIN_M,
    MASTER_ITERATIONS,
    MASTER_MIN_DET,
    MASTER_MIN_SPREAD_M,
    NLOS_MIN_PENETRATION_M,
    NLOS_PER_EXTRA_RACK,
    OUTLIER_POSITIVE_SHARE,
    QUALITY_FULL_ANCHORS,
    QUALITY_RMS_ZERO_M,
    Scenario,
)
from loggers.sim.recording import AnchorRanges
from tracker.types import (
    Rack,
)

# --------------------------------------------------------------------------------------------
# UWB
# --------------------------------------------------------------------------------------------


def _segment_rack_hits(
    p: NDArray[np.float64], q: NDArray[np.float64], racks: Sequence[Rack]
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """For segments p→q (..., 3): number of racks crossed and total penetration (m) (slab test)."""
    count = np.zeros(np.broadcast_shapes(p.shape, q.shape)[:-1], dtype=np.int64)
    pen = np.zeros(count.shape)
    d = q - p
    length = np.linalg.norm(d, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        for r in racks:
            lo = np.array([r.xmin, r.ymin, 0.0])
            hi = np.array([r.xmax, r.ymax, r.height])
            t1 = (lo - p) * inv
            t2 = (hi - p) * inv
            # a zero direction component: inside the slab -> (−inf, inf), outside -> empty
            inside = (p >= lo) & (p <= hi)
            t1 = np.where(d == 0, np.where(inside, -np.inf, np.inf), t1)
            t2 = np.where(d == 0, np.where(inside, np.inf, -np.inf), t2)
            tmin = np.max(np.minimum(t1, t2), axis=-1)
            tmax = np.min(np.maximum(t1, t2), axis=-1)
            a = np.maximum(tmin, 0.0)
            b = np.minimum(tmax, 1.0)
            through = np.clip(b - a, 0.0, None) * length
            hit = through > NLOS_MIN_PENETRATION_M
            count += hit
            pen += np.where(hit, through, 0.0)
    return count, pen


def _gamma(
    rng: np.random.Generator, mean: NDArray[np.float64] | float, sd: float, shape: tuple[int, ...]
) -> NDArray[np.float64]:
    """Positive draws with the given mean and standard deviation."""
    mean = np.broadcast_to(np.asarray(mean, dtype=float), shape)
    k = (mean / sd) ** 2
    return rng.gamma(k, sd * sd / mean)


@dataclass
class _UwbSim:
    t_phone: NDArray[np.float64]  # (E,) epoch times, s from start, phone clock
    ranges: NDArray[np.float64]  # (E, A) NaN where missing
    true: NDArray[np.float64]
    bias: NDArray[np.float64]
    shadowed: NDArray[np.bool_]
    nlos: NDArray[np.bool_]
    outlier: NDArray[np.bool_]


def _simulate_uwb(sc: Scenario, body: _Body, seed: int) -> _UwbSim:
    u = sc.uwb
    site = sc.site
    rng = _rng(seed, "uwb")
    duration = float(body.t[-1])
    period = 1.0 / u.rate_hz
    n = int(duration * u.rate_hz)
    jitter = np.clip(rng.normal(0.0, u.jitter_ms * 1e-3, n), -0.45 * period, 0.45 * period)
    te = np.sort(float(rng.uniform(0.0, period)) + period * np.arange(n) + jitter)
    te = te[(te >= 0) & (te <= duration)]
    outages = _gaps(rng, duration, u.outage_prob_per_s, u.outage_s)
    keep = np.ones(len(te), dtype=bool)
    for a, b in outages:
        keep &= ~((te >= a) & (te < b))
    te = te[keep]
    cx = np.interp(te, body.t, body.cx)
    cy = np.interp(te, body.t, body.cy)
    yaw = np.interp(te, body.t, body.yaw)
    tag = np.stack(
        [
            cx - u.lever_arm_m * np.cos(yaw),
            cy - u.lever_arm_m * np.sin(yaw),
            np.full_like(cx, site.tag_height_m),
        ],
        axis=1,
    )
    anc = np.array([[a.x, a.y, a.z] for a in site.anchors])
    e, na = len(te), len(anc)
    diff = anc[None, :, :] - tag[:, None, :]
    true = np.linalg.norm(diff, axis=2)
    horiz = np.maximum(np.linalg.norm(diff[:, :, :2], axis=2), 1e-9)
    cos_a = (diff[:, :, 0] * np.cos(yaw)[:, None] + diff[:, :, 1] * np.sin(yaw)[:, None]) / horiz
    shadowed = cos_a > 0.0
    w_sh = np.sqrt(np.clip(cos_a, 0.0, 1.0))
    bias = w_sh * _gamma(rng, u.shadow_bias_m, u.shadow_sigma_m, (e, na))
    count, _ = _segment_rack_hits(tag[:, None, :], anc[None, :, :], site.racks)
    nlos = count > 0
    nlos_mean = u.nlos_bias_mean * (1.0 + NLOS_PER_EXTRA_RACK * np.maximum(count - 1, 0))
    nlos_b = np.clip(_gamma(rng, nlos_mean, u.nlos_sigma_m, (e, na)), *u.nlos_bias_m)
    bias = bias + np.where(nlos, nlos_b, 0.0)
    outlier = rng.random((e, na)) < u.outlier_prob
    sign = np.where(rng.random((e, na)) < OUTLIER_POSITIVE_SHARE, 1.0, -1.0)
    bias = bias + np.where(outlier, sign * rng.uniform(*u.outlier_m, (e, na)), 0.0)
    noise = rng.normal(0.0, u.range_sigma, (e, na))
    drop = rng.random((e, na)) < (
        u.dropout_prob
        + np.where(shadowed, u.shadow_dropout_prob, 0.0)
        + np.where(nlos, u.nlos_dropout_prob, 0.0)
    )
    drop |= true > u.max_range_m
    meas = np.maximum(true + noise + bias, 0.0)
    meas[drop] = np.nan
    return _UwbSim(te, meas, true, bias, shadowed, nlos, outlier)


def master_solve(
    ranges: NDArray[np.float64], anchors: NDArray[np.float64], tag_height: float, min_anchors: int = 3
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """A cheap UWB master: per epoch, plain least squares for (x, y) with known anchor and tag
    heights, from a linearised start and Gauss-Newton.

    ranges: (E, A) metres, NaN where missing.  anchors: (A, 3) GF.
    Returns xy (E, 2), quality (E,) DWM1001-like 0–100, ok (E,) solved (>= min_anchors, not all
    on one line, good geometry, inside the site).
    """
    e = len(ranges)
    m = np.isfinite(ranges)
    nvis = m.sum(axis=1)
    wgt = m.astype(float)
    rho2 = np.where(m, ranges**2 - (tag_height - anchors[None, :, 2]) ** 2, 0.0)
    ax, ay = anchors[None, :, 0], anchors[None, :, 1]
    # linear start: x² + y² − 2 xᵢ x − 2 yᵢ y + (xᵢ² + yᵢ²) = ρᵢ², unknowns (x, y, x²+y²)
    a = np.stack(
        [
            np.broadcast_to(-2 * ax, (e, len(anchors))),
            np.broadcast_to(-2 * ay, (e, len(anchors))),
            np.ones((e, len(anchors))),
        ],
        axis=2,
    )
    bvec = rho2 - ax**2 - ay**2
    ata = np.einsum("ea,eai,eaj->eij", wgt, a, a) + 1e-9 * np.eye(3)
    atb = np.einsum("ea,eai,ea->ei", wgt, a, bvec)
    ok = nvis >= min_anchors
    xy = np.zeros((e, 2))
    cen = np.array([ax.mean(), ay.mean()])
    if ok.any():
        with np.errstate(all="ignore"):
            sol = np.linalg.solve(ata[ok], atb[ok][:, :, None])[:, :, 0]
        xy[ok] = sol[:, :2]
    xy[~ok] = cen
    bad = ~np.all(np.isfinite(xy), axis=1)
    xy[bad] = cen
    dz2 = (tag_height - anchors[None, :, 2]) ** 2
    det = np.zeros(e)
    for _ in range(MASTER_ITERATIONS):
        dx = xy[:, 0:1] - ax
        dy = xy[:, 1:2] - ay
        pred = np.sqrt(dx**2 + dy**2 + dz2)
        res = np.where(m, pred - np.nan_to_num(ranges), 0.0)
        jx, jy = dx / pred, dy / pred
        h11 = np.sum(wgt * jx * jx, 1)
        h12 = np.sum(wgt * jx * jy, 1)
        h22 = np.sum(wgt * jy * jy, 1)
        g1 = np.sum(wgt * jx * res, 1)
        g2 = np.sum(wgt * jy * res, 1)
        det = h11 * h22 - h12 * h12
        sd = np.where(np.abs(det) > 1e-12, det, 1.0)
        step = np.stack([(h22 * g1 - h12 * g2) / sd, (h11 * g2 - h12 * g1) / sd], axis=1)
        step[np.abs(det) <= 1e-12] = 0.0
        xy = xy - step
    dx = xy[:, 0:1] - ax
    dy = xy[:, 1:2] - ay
    pred = np.sqrt(dx**2 + dy**2 + dz2)
    res = np.where(m, pred - np.nan_to_num(ranges), 0.0)
    rms = np.sqrt(np.sum(res**2, 1) / np.maximum(nvis, 1))
    xmin, xmax = anchors[:, 0].min() - MASTER_BOUNDS_MARGIN_M, anchors[:, 0].max() + MASTER_BOUNDS_MARGIN_M
    ymin, ymax = anchors[:, 1].min() - MASTER_BOUNDS_MARGIN_M, anchors[:, 1].max() + MASTER_BOUNDS_MARGIN_M
    ok &= det > MASTER_MIN_DET * np.maximum(nvis, 1) ** 2
    # visible anchors on one line leave a mirror ambiguity: such an epoch cannot be solved
    nv = np.maximum(nvis, 1)
    mx = np.sum(wgt * ax, 1) / nv
    my = np.sum(wgt * ay, 1) / nv
    sxx = np.sum(wgt * (ax - mx[:, None]) ** 2, 1) / nv
    syy = np.sum(wgt * (ay - my[:, None]) ** 2, 1) / nv
    sxy = np.sum(wgt * (ax - mx[:, None]) * (ay - my[:, None]), 1) / nv
    min_spread = np.sqrt(np.maximum(0.5 * (sxx + syy) - np.sqrt(0.25 * (sxx - syy) ** 2 + sxy**2), 0.0))
    ok &= min_spread > MASTER_MIN_SPREAD_M
    ok &= np.all(np.isfinite(xy), axis=1)
    ok &= (xy[:, 0] > xmin) & (xy[:, 0] < xmax) & (xy[:, 1] > ymin) & (xy[:, 1] < ymax)
    quality = (
        100.0
        * np.clip(1.0 - rms / QUALITY_RMS_ZERO_M, 0.0, 1.0)
        * np.clip((nvis - 2) / (QUALITY_FULL_ANCHORS - 2), 0.0, 1.0)
    )
    return xy, np.round(quality), ok


def _anchor_ranges(sc: Scenario, seed: int) -> AnchorRanges:
    """Every anchor pair measured ``anchor_range_repeats`` times: LOS noise, NLOS bias through racks."""
    u = sc.uwb
    rng = _rng(seed, "anchor_ranges")
    anc = sc.site.anchors
    xyz = np.array([[a.x, a.y, a.z] for a in anc])
    ii, jj = np.triu_indices(len(anc), k=1)
    true = np.linalg.norm(xyz[jj] - xyz[ii], axis=1)
    blocked, _ = _segment_rack_hits(xyz[ii], xyz[jj], sc.site.racks)
    k = u.anchor_range_repeats
    shape = (len(ii), k)
    bias = np.clip(_gamma(rng, u.nlos_bias_mean, u.nlos_sigma_m, shape), *u.nlos_bias_m)
    r = true[:, None] + rng.normal(0.0, u.range_sigma, shape) + np.where(blocked[:, None] > 0, bias, 0.0)
    a_ids = tuple(anc[i].id for i in ii for _ in range(k))
    b_ids = tuple(anc[j].id for j in jj for _ in range(k))
    return AnchorRanges(a_ids, b_ids, r.reshape(-1))
