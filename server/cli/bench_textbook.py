"""A textbook EKF on the same files as ``humantrack track``: the baseline of the throughput bench.

    python -m server.cli.bench_textbook --phone PHONE --uwb UWB.csv [--site SITE.json] -o TRACK.csv

Issue 10 asks that ``humantrack track`` of a shift be no slower than "a textbook EKF on the same
file". This is that EKF, written the way a textbook (or filterpy) writes it, with numpy matrices:

- state s = [x, y, θ, v] (m, m, rad, m/s; GF), a unicycle walking at speed v along θ;
- predict at every gyroscope sample: θ += ω_v Δt, [x, y] += v Δt [cos θ, sin θ], P = F P Fᵀ + Q,
  ω_v the angular rate about the vertical (the gyroscope projected on gravity, gravity being the
  accelerometer averaged over ``GRAVITY_WINDOW_S``);
- update at every UWB fix: K = P Hᵀ (H P Hᵀ + R)⁻¹, H = [I₂ 0], P = (I − K H) P, with a
  chi-square gate for outliers.

It reads with the same readers and writes with the same track writer as ``humantrack track`` (a
``fused`` row after each fix and the ``uwb`` row of the fix), so the two are timed on the same work
of input and output. It is a benchmark baseline, not a tracker: no step detection, no magnetometer,
no learning. UWB fixes only (no raw ranges).
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np
from numpy.typing import NDArray

from tracker.formats import FormatError, read_phone, read_uwb, write_track_csv
from tracker.types import Pose

#: s: the accelerometer averaged over this window is the gravity direction (a walk's accelerations
#: average out over a couple of steps).
GRAVITY_WINDOW_S = 1.0
#: m/s per √s: random walk of the walking speed (a walker speeds up and slows down within seconds).
SPEED_NOISE = 0.5
#: rad per √s: random walk of the heading on top of the gyroscope (its noise and bias).
HEADING_NOISE = 0.05
#: m per √s: random walk of the position on top of the unicycle motion (sway, side steps).
POSITION_NOISE = 0.1
#: m: standard deviation of a UWB fix per axis (the simulator's and a DWM1001's order).
FIX_SIGMA = 0.3
#: chi-square(2) at 0.999: fixes farther out are refused (NLOS).
GATE_CHI2 = 13.8
#: s: a gap between gyroscope samples longer than this is not integrated (the phone paused).
MAX_DT_S = 0.5
EXIT_USAGE = 2


def vertical_rate(
    acc_t: NDArray[np.int64], acc: NDArray[np.float64], gyro_t: NDArray[np.int64], gyro: NDArray[np.float64]
) -> NDArray[np.float64]:
    """ω_v (rad/s) at each gyroscope sample: the rate about "up", up being the accelerometer's
    moving average over ``GRAVITY_WINDOW_S`` (acc (N, 3) m/s² with gravity, phone frame; gyro
    (M, 3) rad/s; times ns)."""
    dt = float(np.median(np.diff(acc_t))) / 1e9 if len(acc_t) > 1 else 0.01
    w = max(1, int(round(GRAVITY_WINDOW_S / dt)))
    c = np.vstack([np.zeros((1, 3)), np.cumsum(acc, axis=0)])
    hi = np.arange(1, len(acc) + 1)
    lo = np.maximum(0, hi - w)
    g = (c[hi] - c[lo]) / (hi - lo)[:, None]
    up = np.stack([np.interp(gyro_t, acc_t, g[:, k]) for k in range(3)], axis=1)
    up /= np.linalg.norm(up, axis=1, keepdims=True)
    return np.einsum("ij,ij->i", gyro, up)


def textbook_ekf(
    gyro_t: NDArray[np.int64],
    omega: NDArray[np.float64],
    fix_t: NDArray[np.int64],
    fix_xy: NDArray[np.float64],
) -> list[Pose]:
    """Run the EKF: predict per gyroscope sample (gyro_t ns, omega rad/s about the vertical),
    update per fix (fix_t ns, fix_xy (K, 2) m GF). Returns a ``fused`` pose after each fix and
    the ``uwb`` pose of each fix, in time order."""
    H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
    R = np.eye(2) * FIX_SIGMA**2
    I4 = np.eye(4)
    x: NDArray[np.float64] | None = None
    P = np.zeros((4, 4))
    t_last = 0
    poses: list[Pose] = []
    nan = float("nan")
    i, n = 0, len(gyro_t)
    for k in range(len(fix_t)):
        tf = int(fix_t[k])
        # predict at every gyroscope sample up to the fix
        while i < n and gyro_t[i] <= tf:
            if x is not None:
                dt = (int(gyro_t[i]) - t_last) / 1e9
                if 0.0 < dt <= MAX_DT_S:
                    x, P = _predict(x, P, float(omega[i]), dt)
                t_last = int(gyro_t[i])
            i += 1
        z = fix_xy[k]
        poses.append(Pose(tf, float(z[0]), float(z[1]), nan, "uwb", trigger="uwb"))
        if x is None:
            x = np.array([z[0], z[1], 0.0, 0.0])
            P = np.diag([FIX_SIGMA**2, FIX_SIGMA**2, math.pi**2, 1.0])
            t_last = tf
        else:
            # y = z − H x; S = H P Hᵀ + R; K = P Hᵀ S⁻¹
            y = z - H @ x
            S = H @ P @ H.T + R
            Si = np.linalg.inv(S)
            if float(y @ Si @ y) <= GATE_CHI2:
                K = P @ H.T @ Si
                x = x + K @ y
                x[2] = (x[2] + math.pi) % (2 * math.pi) - math.pi
                P = (I4 - K @ H) @ P
        poses.append(Pose(tf, float(x[0]), float(x[1]), float(x[2]), "fused", trigger="uwb"))
    return poses


def _predict(
    x: NDArray[np.float64], P: NDArray[np.float64], omega: float, dt: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """s' = f(s): θ += ω Δt, [x, y] += v Δt [cos θ, sin θ]; P = F P Fᵀ + Q (F = ∂f/∂s)."""
    th, v = float(x[2]), float(x[3])
    c, s = math.cos(th), math.sin(th)
    xn = np.array([x[0] + v * c * dt, x[1] + v * s * dt, th + omega * dt, v])
    F = np.array(
        [[1.0, 0.0, -v * s * dt, c * dt], [0.0, 1.0, v * c * dt, s * dt], [0, 0, 1.0, 0], [0, 0, 0, 1.0]]
    )
    Q = np.diag([POSITION_NOISE**2 * dt, POSITION_NOISE**2 * dt, HEADING_NOISE**2 * dt, SPEED_NOISE**2 * dt])
    return xn, F @ P @ F.T + Q


def main(argv: list[str] | None = None) -> int:
    """Read the phone file and the UWB fixes, run :func:`textbook_ekf`, write the track CSV."""
    p = argparse.ArgumentParser(
        prog="python -m server.cli.bench_textbook", description=__doc__.splitlines()[0]
    )
    p.add_argument("--phone", required=True)
    p.add_argument("--uwb", required=True)
    p.add_argument("--site", help="accepted for the same command line as humantrack track; unused")
    p.add_argument("-o", "--output", required=True)
    args = p.parse_args(argv)
    try:
        rec = read_phone(args.phone)
        uwb = read_uwb(args.uwb)
    except FormatError as e:
        print(f"bench_textbook: {e}", file=sys.stderr)
        return EXIT_USAGE
    acc, gyro = rec.chunks.get("totalacceleration"), rec.chunks.get("gyroscope")
    fixes = next(iter(uwb.fixes.values()), None)
    if acc is None or gyro is None or fixes is None:
        print("bench_textbook: needs totalacceleration, gyroscope and UWB fixes", file=sys.stderr)
        return EXIT_USAGE
    omega = vertical_rate(acc.t_ns, acc.xyz, gyro.t_ns, gyro.xyz)
    poses = textbook_ekf(gyro.t_ns, omega, fixes.t_ns, np.stack([fixes.x, fixes.y], axis=1))
    write_track_csv(args.output, poses)
    print(
        f"{len(gyro.t_ns)} gyroscope samples, {len(fixes.t_ns)} fixes; wrote {len(poses)} rows to {args.output}"
    )
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
