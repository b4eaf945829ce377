"""Body and phone: body motion on the simulation grid (position, attitude, sway), the phone's motion
from its mount, and the phone's sensor streams (specific force, angular rate, magnetic field with
iron and rack dipoles; sample times, gaps, biases and noise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.signal import butter, lfilter

from loggers.sim.gait import _Phase, _wave
from loggers.sim.helpers import _random_sines, _rng, _rx, _ry, _rz, _second_derivative, _smoothstep
from loggers.sim.params import (
    ARM_FILTER_ORDER,
    GRAVITY,
    GRAVITY_FUSION_TAU_S,
    GRID_HZ,
    GRIP_CLIP_SIGMA,
    HAND_WANDER_BAND_HZ,
    MIN_DIPOLE_DISTANCE_M,
    RACK_DIPOLE_HEIGHT_M,
    RACK_DIPOLE_SPREAD,
    RACK_FIELD_HZ,
    SHAKE_BAND_HZ,
    SHAKE_STILL_SHARE,
    SWAY_BAND_HZ,
    WOBBLE_BAND_HZ,
    HandHold,
    Mount,
    PhoneParams,
    Scenario,
)
from tracker.types import (
    SENSORS,
    ImuChunk,
)
from tracker.units import NS_PER_S

# --------------------------------------------------------------------------------------------
# Body motion on the grid
# --------------------------------------------------------------------------------------------


@dataclass
class _Body:
    t: NDArray[np.float64]
    cx: NDArray[np.float64]
    cy: NDArray[np.float64]
    heading: NDArray[np.float64]  # base yaw (walking direction), unwrapped
    yaw: NDArray[np.float64]
    pitch: NDArray[np.float64]
    roll: NDArray[np.float64]
    az: NDArray[np.float64]  # vertical acceleration of the body centre
    stride: NDArray[np.float64]  # cumulative step phase (steps) within bouts
    env: NDArray[np.float64]  # gait envelope 0..1
    moving: NDArray[np.bool_]
    lat: NDArray[np.float64]  # lateral sway of the body centre along the left normal (m)
    surge: NDArray[np.float64]  # forward surge of the body centre along the path (m)


def _body_motion(sc: Scenario, phases: list[_Phase], rng: np.random.Generator) -> _Body:
    w = sc.walker
    wave = _wave(w.harmonic2, w.harmonic3, w.harmonic3_phase)
    t_end = phases[-1].t1
    n = int(math.ceil(t_end * GRID_HZ)) + 1
    t = np.arange(n) / GRID_HZ
    cx, cy, hd = np.zeros(n), np.zeros(n), np.zeros(n)
    az, stride, env, lat = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    surge_all = np.zeros(n)
    moving = np.zeros(n, dtype=bool)
    edges = np.array([p.t0 for p in phases[1:]])
    which = np.searchsorted(edges, t, side="right")
    for k, ph in enumerate(phases):
        m = which == k
        tm = t[m]
        if ph.kind == "still":
            cx[m], cy[m], hd[m] = ph.x, ph.y, ph.heading
        elif ph.kind == "turn":
            tau = np.clip((tm - ph.t0) / (ph.t1 - ph.t0), 0.0, 1.0)
            cx[m], cy[m] = ph.x, ph.y
            hd[m] = ph.heading + ph.delta * (
                tau - np.sin(2 * np.pi * tau) / (2 * np.pi)
            )  # raised-cosine rate
        else:
            b = ph.walk
            assert b is not None
            nst = len(b.lengths)
            i = np.clip(np.searchsorted(b.t_knots, tm, side="right") - 1, 0, nst - 1)
            phi = np.clip((tm - b.t_knots[i]) / b.durations[i], 0.0, 1.0)
            e = _smoothstep((tm - b.t_knots[0]) / b.durations[0]) * _smoothstep(
                (b.t_knots[-1] - tm) / b.durations[-1]
            )
            surge = w.forward_surge * b.lengths[i] / (2 * np.pi) * (1 - np.cos(2 * np.pi * phi)) * e
            s = np.clip(b.spline(tm) + surge, 0.0, b.path.total)
            surge_all[m] = surge
            px, py, ph_h = b.path.eval(s)
            cx[m], cy[m], hd[m] = px, py, ph_h
            # vertical: the step's smooth waveform plus a heel-strike transient after the peak
            dt_peak = tm - (b.t_knots[i] + wave.phi_peak * b.durations[i])
            impact = np.where(
                dt_peak >= 0,
                w.impact_ratio
                * np.exp(-dt_peak / w.impact_tau_s)
                * np.sin(2 * np.pi * w.impact_hz * dt_peak),
                0.0,
            )
            az[m] = b.d[i] * (wave(phi) + impact)
            stride[m] = i + phi
            env[m] = e
            lat[m] = w.lateral_sway_m * e * np.sin(np.pi * (i + phi))
            moving[m] = (tm >= b.t_knots[0]) & (tm <= b.t_knots[-1])
    hd = np.unwrap(hd)
    # lateral sway along the left normal, standing sway everywhere
    cx = cx - np.sin(hd) * lat + _random_sines(rng, t, w.still_sway_m, SWAY_BAND_HZ)
    cy = cy + np.cos(hd) * lat + _random_sines(rng, t, w.still_sway_m, SWAY_BAND_HZ)
    sway = math.radians(w.still_sway_deg)
    yaw = (
        hd
        + math.radians(w.sway_yaw_deg) * env * np.cos(np.pi * stride)
        + _random_sines(rng, t, sway, SWAY_BAND_HZ)
    )
    roll = math.radians(w.sway_roll_deg) * env * np.sin(np.pi * stride) + _random_sines(
        rng, t, sway, SWAY_BAND_HZ
    )
    pitch = math.radians(w.sway_pitch_deg) * env * np.sin(2 * np.pi * stride) + _random_sines(
        rng, t, sway, SWAY_BAND_HZ
    )
    return _Body(t, cx, cy, hd, yaw, pitch, roll, az, stride, env, moving, lat, surge_all)


@dataclass
class _PhoneMotion:
    r_wp: NDArray[np.float64]  # (N, 3, 3) phone axes in the world
    pos: NDArray[np.float64]  # (N, 3) phone position, GF
    f_p: NDArray[np.float64]  # (N, 3) specific force, phone frame
    w_p: NDArray[np.float64]  # (N, 3) angular rate, phone frame
    lin_p: NDArray[np.float64]  # (N, 3) linear acceleration, phone frame
    grips: dict[str, NDArray[np.float64]] | None = None  # a hand-held phone's grips (hidden truth)


def _angular_rate(r_wp: NDArray[np.float64], dt: float) -> NDArray[np.float64]:
    """(N, 3) angular rate (rad/s, phone frame) of attitudes r_wp (N, 3, 3): Ω = Rᵀ Ṙ (skew),
    central difference."""
    dr = np.empty_like(r_wp)
    dr[1:-1] = (r_wp[2:] - r_wp[:-2]) / (2 * dt)
    dr[0], dr[-1] = dr[1], dr[-2]
    om = np.swapaxes(r_wp, 1, 2) @ dr
    return 0.5 * np.stack(
        [om[:, 2, 1] - om[:, 1, 2], om[:, 0, 2] - om[:, 2, 0], om[:, 1, 0] - om[:, 0, 1]], axis=1
    )


def _grip_track(
    hold: HandHold, t: NDArray[np.float64], rng: np.random.Generator
) -> tuple[NDArray[np.float64], NDArray[np.float64], dict[str, NDArray[np.float64]]]:
    """A hand-held phone's yaw offset from the walking direction and pitch above the horizontal
    (rad, on the grid t, s), re-grips blended by smoothstep, plus the grips drawn
    (``t_s``: re-grip start times, s; ``offset_rad``, ``pitch_rad``: the first grip then one per re-grip)."""
    duration = float(t[-1])
    k = int(rng.poisson(hold.regrip_per_min / 60.0 * duration))
    t_grip = np.sort(rng.uniform(0.0, duration, k))
    sd = math.radians(hold.offset_sigma_deg)
    offs = (
        math.radians(hold.offset_deg)
        + np.clip(rng.normal(0.0, 1.0, k + 1), -GRIP_CLIP_SIGMA, GRIP_CLIP_SIGMA) * sd
    )
    pitches = np.radians(rng.uniform(hold.pitch_deg[0], hold.pitch_deg[1], k + 1))
    offset = np.full(len(t), offs[0])
    pitch = np.full(len(t), pitches[0])
    for j, tg in enumerate(t_grip):
        u = _smoothstep((t - tg) / hold.regrip_s)
        offset += u * (offs[j + 1] - offs[j])
        pitch += u * (pitches[j + 1] - pitches[j])
    wander = math.radians(hold.wander_deg)
    offset += _random_sines(rng, t, wander, HAND_WANDER_BAND_HZ)
    pitch += _random_sines(rng, t, wander, HAND_WANDER_BAND_HZ)
    return offset, pitch, {"t_s": t_grip, "offset_rad": offs, "pitch_rad": pitches}


def _held_phone_motion(
    sc: Scenario, body: _Body, mount: Mount, hold: HandHold, rng: np.random.Generator
) -> _PhoneMotion:
    """A phone held in front of the chest (:class:`~loggers.sim.params.HandHold`): its attitude
    follows the walking direction, the grip, the hand's sway and shake, not the pelvis; its
    position follows the body centre through the arm's low-pass."""
    t = body.t
    dt = 1.0 / GRID_HZ
    offset, pitch, grips = _grip_track(hold, t, rng)
    ws = np.pi * body.stride  # stride phase
    stride_a = np.radians(hold.sway_stride_deg)
    step_a = np.radians(hold.sway_step_deg)
    phase = np.radians(hold.sway_stride_phase_deg)
    step = body.env * np.sin(2 * ws)
    sway_yaw, sway_pitch, sway_roll = (
        stride_a[k] * body.env * np.cos(ws + phase[k]) + step_a[k] * step for k in range(3)
    )
    a = math.radians(hold.shake_deg)
    shaking = np.maximum(body.env, SHAKE_STILL_SHARE)  # heel strikes shake the hand; tremor stays
    r_shake = (
        _rz(shaking * _random_sines(rng, t, a, SHAKE_BAND_HZ))
        @ _ry(shaking * _random_sines(rng, t, a, SHAKE_BAND_HZ))
        @ _rx(shaking * _random_sines(rng, t, a, SHAKE_BAND_HZ))
    )
    # R = Rz(ψ + offset + sway) Rx(sway) Ry(−pitch + sway) R_mount R_shake
    r_wp = (
        _rz(body.heading + offset + sway_yaw)
        @ _rx(sway_roll)
        @ _ry(-pitch + sway_pitch)
        @ sc.phone.mount_rotation()
        @ r_shake
    )
    # the arm: the pelvis's oscillations through a low-pass, scaled (x = gain · LP(x) − x relative)
    b, a_f = butter(ARM_FILTER_ORDER, hold.arm_cutoff_hz, fs=GRID_HZ)
    d_lat = hold.lateral_gain * lfilter(b, a_f, body.lat) - body.lat
    d_fwd = hold.forward_gain * lfilter(b, a_f, body.surge) - body.surge
    ch, sh = np.cos(body.heading), np.sin(body.heading)
    off = np.asarray(mount.offset_m)
    lever_w = np.stack(
        [
            ch * (off[0] + d_fwd) - sh * (off[1] + d_lat),
            sh * (off[0] + d_fwd) + ch * (off[1] + d_lat),
            np.full_like(t, off[2]),
        ],
        axis=1,
    )
    centre = np.stack([body.cx, body.cy, np.full_like(t, sc.site.tag_height_m)], axis=1)
    pos = centre + lever_w
    acc_w = _second_derivative(lever_w, dt)
    acc_w[:, 0] += _second_derivative(body.cx, dt)
    acc_w[:, 1] += _second_derivative(body.cy, dt)
    # the vertical motion and the shake enter as accelerations only (as the body centre's vertical
    # for every mount): their displacements, millimetres to centimetres, do not move the phone's
    # position, which only the rack field sees
    acc_w[:, 2] += hold.vertical_gain * lfilter(b, a_f, body.az)
    acc_w[:, 2] += hold.stride_acc_vertical * body.env * np.sin(ws)
    r_pw = np.swapaxes(r_wp, 1, 2)
    lin_p = np.einsum("nij,nj->ni", r_pw, acc_w)
    shake = [shaking * _random_sines(rng, t, hold.shake_acc, SHAKE_BAND_HZ) for _ in range(3)]
    lin_p += np.stack(shake, axis=1)
    f_p = lin_p + r_pw[:, :, 2] * GRAVITY
    return _PhoneMotion(np.ascontiguousarray(r_wp), pos, f_p, _angular_rate(r_wp, dt), lin_p, grips)


def _phone_motion(sc: Scenario, body: _Body, rng: np.random.Generator) -> _PhoneMotion:
    mount = sc.phone.mount_spec()
    if mount.hold is not None:
        return _held_phone_motion(sc, body, mount, mount.hold, rng)
    r_bp = sc.phone.mount_rotation()
    t = body.t
    dt = 1.0 / GRID_HZ
    r_wb = _rz(body.yaw) @ _ry(body.pitch) @ _rx(body.roll)
    swing = math.radians(mount.swing_deg) * body.env * np.sin(np.pi * body.stride)
    r_swing = _ry(swing)
    r_rel = r_swing if mount.swing_deg > 0 else None
    if mount.wobble_deg > 0:
        a = math.radians(mount.wobble_deg)
        r_wob = (
            _rz(_random_sines(rng, t, a, WOBBLE_BAND_HZ))
            @ _ry(_random_sines(rng, t, a, WOBBLE_BAND_HZ))
            @ _rx(_random_sines(rng, t, a, WOBBLE_BAND_HZ))
        )
        r_rel = r_wob if r_rel is None else r_rel @ r_wob
    r_body = r_wb if r_rel is None else r_wb @ r_rel
    r_wp = r_body @ r_bp
    lever_b = np.asarray(mount.pivot_m) + np.einsum("nij,j->ni", r_swing, np.asarray(mount.offset_m))
    lever_w = np.einsum("nij,nj->ni", r_wb, lever_b)
    centre = np.stack([body.cx, body.cy, np.full_like(t, sc.site.tag_height_m)], axis=1)
    pos = centre + lever_w
    acc_w = _second_derivative(lever_w, dt)
    acc_w[:, 0] += _second_derivative(body.cx, dt)
    acc_w[:, 1] += _second_derivative(body.cy, dt)
    acc_w[:, 2] += body.az
    r_pw = np.swapaxes(r_wp, 1, 2)
    lin_p = np.einsum("nij,nj->ni", r_pw, acc_w)
    f_p = lin_p + r_pw[:, :, 2] * GRAVITY  # specific force: a − g, g = (0, 0, −9.81)
    return _PhoneMotion(np.ascontiguousarray(r_wp), pos, f_p, _angular_rate(r_wp, dt), lin_p)


# --------------------------------------------------------------------------------------------
# Phone sensors
# --------------------------------------------------------------------------------------------


def _gaps(
    rng: np.random.Generator, duration: float, rate: float, span: tuple[float, float]
) -> NDArray[np.float64]:
    """(K, 2) random [start, end) intervals (s)."""
    k = int(rng.poisson(rate * duration))
    starts = np.sort(rng.uniform(0.0, duration, k))
    lens = rng.uniform(span[0], span[1], k)
    return np.stack([starts, starts + lens], axis=1) if k else np.zeros((0, 2))


def _sample_times(
    rng: np.random.Generator, duration: float, rate_hz: float, p: PhoneParams, gaps: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Sample times (s from the start) of one stream: true rate off nominal, jitter, gaps removed."""
    rate = rate_hz * (1.0 + float(rng.normal(0.0, p.rate_error)))
    period = 1.0 / rate
    n = int(duration * rate)
    jitter = np.clip(rng.normal(0.0, p.jitter_ms * 1e-3, n), -0.45 * period, 0.45 * period)
    t = np.sort(float(rng.uniform(0.0, period)) + period * np.arange(n) + jitter)
    t = t[(t >= 0.0) & (t <= duration)]
    keep = np.ones(len(t), dtype=bool)
    for a, b in gaps:
        keep &= ~((t >= a) & (t < b))
    return t[keep]


def _interp_cols(
    tq: NDArray[np.float64], t: NDArray[np.float64], v: NDArray[np.float64]
) -> NDArray[np.float64]:
    return np.stack([np.interp(tq, t, v[:, j]) for j in range(v.shape[1])], axis=1)


def _rack_dipoles(sc: Scenario, rng: np.random.Generator) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Dipole positions (M, 3) and moments (M, 3) (µT at 1 m on axis) along every rack."""
    pos, mom = [], []
    for r in sc.site.racks:
        length = max(r.xmax - r.xmin, r.ymax - r.ymin)
        k = max(1, int(round(length / sc.rack_dipole_spacing_m)))
        u = (np.arange(k) + 0.5) / k
        if r.xmax - r.xmin >= r.ymax - r.ymin:
            px, py = r.xmin + u * (r.xmax - r.xmin), np.full(k, 0.5 * (r.ymin + r.ymax))
        else:
            px, py = np.full(k, 0.5 * (r.xmin + r.xmax)), r.ymin + u * (r.ymax - r.ymin)
        pos.append(np.stack([px, py, np.full(k, RACK_DIPOLE_HEIGHT_M)], axis=1))
        d = rng.normal(size=(k, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        mom.append(d * (sc.rack_mag_uT * rng.lognormal(0.0, RACK_DIPOLE_SPREAD, k))[:, None])
    if not pos:
        return np.zeros((0, 3)), np.zeros((0, 3))
    return np.concatenate(pos), np.concatenate(mom)


def _rack_field(
    p: NDArray[np.float64], dip_pos: NDArray[np.float64], dip_m: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Field (N, 3) µT of the rack dipoles at points p (N, 3): B = (3(m·r̂)r̂ − m) / (2 r³)."""
    if len(dip_pos) == 0:
        return np.zeros_like(p)
    r = p[:, None, :] - dip_pos[None, :, :]
    d = np.maximum(np.linalg.norm(r, axis=2), MIN_DIPOLE_DISTANCE_M)
    rh = r / d[:, :, None]
    mr = np.sum(dip_m[None] * rh, axis=2)
    b = (3 * mr[:, :, None] * rh - dip_m[None]) / (2 * d[:, :, None] ** 3)
    return b.sum(axis=1)


def _phone_streams(
    sc: Scenario, body: _Body, mo: _PhoneMotion, seed: int, t0_ns: int
) -> tuple[dict[str, ImuChunk], dict[str, Any]]:
    p = sc.phone
    if p.gravity_mode not in ("total", "split"):
        raise ValueError(f"gravity_mode must be 'total' or 'split', not {p.gravity_mode!r}")
    duration = float(body.t[-1])
    rng_t = _rng(seed, "imu_times")
    gaps = _gaps(rng_t, duration, p.gap_prob_per_s, p.gap_s)
    ta = _sample_times(rng_t, duration, p.rate_hz, p, gaps)
    tg = _sample_times(rng_t, duration, p.gyro_rate_hz, p, gaps)
    tm = _sample_times(rng_t, duration, p.mag_rate_hz, p, gaps)
    # accelerometer
    rng_a = _rng(seed, "acc")
    f = _interp_cols(ta, body.t, mo.f_p)
    total = f + np.asarray(p.acc_bias) + rng_a.normal(0.0, p.acc_noise, f.shape)
    # gyroscope with a random-walk bias
    rng_g = _rng(seed, "gyro")
    w = _interp_cols(tg, body.t, mo.w_p)
    steps = np.diff(np.concatenate([[0.0], tg]))
    walk = np.cumsum(rng_g.normal(0.0, 1.0, w.shape) * (p.gyro_bias_walk * np.sqrt(steps))[:, None], axis=0)
    gyro = w + np.asarray(p.gyro_bias) + walk + rng_g.normal(0.0, p.gyro_noise, w.shape)
    # magnetometer: h = A Rᵀ (h_E + h_racks(p)) + b
    rng_m = _rng(seed, "mag")
    dip_pos, dip_m = _rack_dipoles(sc, rng_m)
    r_m = _interp_cols(tm, body.t, mo.r_wp.reshape(-1, 9)).reshape(-1, 3, 3)
    # the rack field changes slowly along the path: evaluate it at RACK_FIELD_HZ and interpolate
    t_f = np.arange(0.0, duration + 1.0 / RACK_FIELD_HZ, 1.0 / RACK_FIELD_HZ)
    field_f = _rack_field(_interp_cols(t_f, body.t, mo.pos), dip_pos, dip_m)
    h_world = sc.earth.vector()[None, :] + _interp_cols(tm, t_f, field_f)
    h_phone = np.einsum("nji,nj->ni", r_m, h_world)
    mag = (
        h_phone @ np.asarray(p.soft_iron).T
        + np.asarray(p.hard_iron_uT)
        + rng_m.normal(0.0, p.mag_noise_uT, h_phone.shape)
    )
    # NaN samples (optional)
    rng_n = _rng(seed, "nan")
    for arr in (total, gyro, mag):
        bad = rng_n.random(len(arr)) < p.nan_prob
        arr[bad] = np.nan
    ns = lambda tt: t0_ns + np.round(tt * NS_PER_S).astype(np.int64)  # noqa: E731
    imu: dict[str, ImuChunk] = {}
    if p.gravity_mode == "total":
        imu["totalacceleration"] = ImuChunk("totalacceleration", ns(ta), total)
    else:
        # Android's fused gravity: true gravity plus a little low-passed linear acceleration, norm g
        g_true = _interp_cols(ta, body.t, mo.r_wp[:, 2, :]) * GRAVITY
        lin = _interp_cols(ta, body.t, mo.lin_p)
        alpha = 1.0 / (GRAVITY_FUSION_TAU_S * p.rate_hz)
        leak = lfilter([alpha], [1.0, alpha - 1.0], lin, axis=0)
        g_est = g_true + p.gravity_leak * leak
        g_est *= GRAVITY / np.linalg.norm(g_est, axis=1, keepdims=True)
        imu["accelerometer"] = ImuChunk("accelerometer", ns(ta), total - g_est)
        imu["gravity"] = ImuChunk("gravity", ns(ta), g_est)
    imu["gyroscope"] = ImuChunk("gyroscope", ns(tg), gyro)
    if p.has_magnetometer:
        imu["magnetometer"] = ImuChunk("magnetometer", ns(tm), mag)
    hidden = {
        "acc_bias": np.asarray(p.acc_bias, dtype=float),
        "gyro_bias": np.asarray(p.gyro_bias, dtype=float),
        "gyro_bias_walk_end": walk[-1].copy() if len(walk) else np.zeros(3),
        "hard_iron_uT": np.asarray(p.hard_iron_uT, dtype=float),
        "soft_iron": np.asarray(p.soft_iron, dtype=float),
        "earth_field_uT": sc.earth.vector(),
        "declination_rad": math.radians(sc.earth.declination_deg),
        "mount_rotation": sc.phone.mount_rotation(),
        "rack_dipoles": (dip_pos, dip_m),
        "gaps_s": gaps,
    }
    if mo.grips is not None:
        hidden["hand_grips"] = mo.grips
    return {k: imu[k] for k in SENSORS if k in imu}, hidden
