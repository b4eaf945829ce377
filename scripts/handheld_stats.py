"""How a hand-held phone moves while walking: real walks beside the simulator's ``handheld`` mount.

    python scripts/handheld_stats.py [GITDIR] [--seeds 0,1,2]

GITDIR: the IPIN 2023 Track 3 logfiles (git directory of ``github:Kenny5269/2023_IPIN_Competition_Track03``
or a folder holding the ``.txt`` files; default ``$HUMANTRACK_REALPHONES``; without it only the
simulator is measured). Only the development walks (training trials 01-05) are read. Cite:
Torres-Sospedra et al., *Datasets and Supporting Materials for the IPIN 2023 Competition Track 3*,
Zenodo 2023, doi 10.5281/zenodo.8362205.

Both go through the same measurement, on the accelerometer (gravity included) and gyroscope
resampled at FS_HZ:

- gravity: the accelerometer low-passed at GRAVITY_CUTOFF_HZ (zero phase); up = its direction;
- frame: up, the phone's x axis made horizontal ("lateral"), and their cross product (horizontal,
  toward the phone's top: "forward");
- walking with the phone in front: the 1 s RMS of the vertical acceleration above WALK_RMS and
  the phone's top (y) pitched FRONT_PITCH_DEG above the horizontal;
- pitch jumps per minute in front (pitch changing by more than PITCH_JUMP_DEG within PITCH_JUMP_S);
- per band (stride, step, shake): the amplitude √2·RMS of the band-passed acceleration (m/s²) and
  of the angle (deg: angular rate amplitude / (2π f), f the band's geometric centre) about each axis.

Figures: the median over the walks (real) or the seeds (simulated paper_loop, mount ``handheld``).
They set the defaults of :class:`loggers.sim.HandHold`; the tracker is never tuned with them.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.signal import butter, filtfilt

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from loggers import sim  # noqa: E402
from server.cli.bench_realphones import DEV_WALKS, read_logfile, source_from  # noqa: E402

#: Resampling rate (Hz) of both streams.
FS_HZ = 50.0
#: Cut-off (Hz) of the gravity low-pass.
GRAVITY_CUTOFF_HZ = 0.3
#: Walking: 1 s RMS of the vertical acceleration above this (m/s²).
WALK_RMS = 0.8
#: "In front": the phone's top pitched between these (deg) above the horizontal.
FRONT_PITCH_DEG = (25.0, 80.0)
#: A pitch jump (a re-grip, the phone turned to the face): the pitch changes by more than
#: PITCH_JUMP_DEG within PITCH_JUMP_S, in front.
PITCH_JUMP_DEG = 10.0
PITCH_JUMP_S = 2.0
#: Bands (Hz): stride (half the step frequency), step, and the shake above.
BANDS: dict[str, tuple[float, float]] = {"stride": (0.6, 1.3), "step": (1.3, 3.0), "shake": (3.0, 12.0)}


def _resample(t: NDArray[np.float64], v: NDArray[np.float64], tq: NDArray[np.float64]) -> NDArray[np.float64]:
    order = np.argsort(t)
    return np.stack([np.interp(tq, t[order], v[order, j]) for j in range(v.shape[1])], axis=1)


def motion_figures(
    t_acc: NDArray[np.float64], acc: NDArray[np.float64], t_gyr: NDArray[np.float64], gyr: NDArray[np.float64]
) -> dict[str, float]:
    """The figures of one walk. t_*: (N,) s; acc: (N, 3) m/s², phone frame, gravity included;
    gyr: (M, 3) rad/s, phone frame."""
    tq = np.arange(max(t_acc[0], t_gyr[0]), min(t_acc[-1], t_gyr[-1]), 1.0 / FS_HZ)
    a, w = _resample(t_acc, acc, tq), _resample(t_gyr, gyr, tq)
    b, c = butter(2, GRAVITY_CUTOFF_HZ, fs=FS_HZ)
    g = filtfilt(b, c, a, axis=0)
    up = g / np.linalg.norm(g, axis=1, keepdims=True)
    pitch = np.degrees(np.arcsin(np.clip(up[:, 1], -1.0, 1.0)))
    lat = np.array([1.0, 0.0, 0.0]) - up[:, :1] * up
    lat /= np.linalg.norm(lat, axis=1, keepdims=True)
    fwd = np.cross(up, lat)
    lin = a - g
    parts = {
        "acc_vertical": np.sum(lin * up, 1),
        "acc_lateral": np.sum(lin * lat, 1),
        "acc_forward": np.sum(lin * fwd, 1),
        "rot_vertical": np.sum(w * up, 1),
        "rot_lateral": np.sum(w * lat, 1),
        "rot_forward": np.sum(w * fwd, 1),
    }
    k = int(FS_HZ)
    rms = np.sqrt(np.convolve(parts["acc_vertical"] ** 2, np.ones(k) / k, "same"))
    walking = rms > WALK_RMS
    front = walking & (pitch > FRONT_PITCH_DEG[0]) & (pitch < FRONT_PITCH_DEG[1])
    lag = int(PITCH_JUMP_S * FS_HZ)
    jump = (np.abs(pitch[lag:] - pitch[:-lag]) > PITCH_JUMP_DEG) & front[lag:] & front[:-lag]
    minutes = front.sum() / FS_HZ / 60.0
    out = {
        "front_share": float(front.sum() / max(walking.sum(), 1)),
        "pitch_deg": float(np.median(pitch[front])) if front.any() else float("nan"),
        "pitch_jumps_per_min": float(np.count_nonzero(np.diff(jump.astype(int)) == 1) / max(minutes, 1e-9)),
    }
    for name, x in parts.items():
        for band, (lo, hi) in BANDS.items():
            bb, cb = butter(2, [lo, hi], btype="band", fs=FS_HZ)
            amp = float(np.sqrt(2.0) * np.std(filtfilt(bb, cb, x)[front])) if front.any() else float("nan")
            if name.startswith("rot"):
                amp = float(np.degrees(amp / (2 * np.pi * np.sqrt(lo * hi))))
            out[f"{name}_{band}"] = amp
    return out


def real_walk(source: str, walk: str) -> dict[str, float]:
    """The figures of one IPIN logfile (its accelerometer and gyroscope, sensor times)."""
    from tracker.formats import read_phone

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"{walk}.txt"
        path.write_bytes(read_logfile(source, walk))
        rec = read_phone(path)
    acc, gyr = rec.chunks["totalacceleration"], rec.chunks["gyroscope"]
    t0 = min(int(acc.t_ns[0]), int(gyr.t_ns[0]))
    return motion_figures((acc.t_ns - t0) / 1e9, acc.xyz, (gyr.t_ns - t0) / 1e9, gyr.xyz)


def simulated_walk(seed: int, mount: str = "handheld") -> dict[str, float]:
    """The figures of the simulated paper_loop with ``mount``."""
    rec = sim.simulate(sim.paper_loop(seed, mount=mount), seed)
    acc, gyr = rec.imu["totalacceleration"], rec.imu["gyroscope"]
    return motion_figures(acc.t_ns / 1e9, acc.xyz, gyr.t_ns / 1e9, gyr.xyz)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("gitdir", nargs="?", help="IPIN 2023 Track 3 logfiles (default $HUMANTRACK_REALPHONES)")
    ap.add_argument("--seeds", default="0,1,2", help="simulator seeds (default 0,1,2)")
    args = ap.parse_args(argv)
    columns: dict[str, list[dict[str, float]]] = {}
    source = source_from(args.gitdir)
    if source is None:
        print("no real walks given (GITDIR or $HUMANTRACK_REALPHONES): the simulator only", file=sys.stderr)
    else:
        columns["real (20 dev walks)"] = [real_walk(source, w) for w in DEV_WALKS]
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    columns["sim handheld"] = [simulated_walk(s) for s in seeds]
    keys = list(next(iter(columns.values()))[0])
    print("figure".ljust(24) + "".join(name.rjust(22) for name in columns))
    for k in keys:
        print(k.ljust(24) + "".join(f"{np.median([r[k] for r in rows]):22.2f}" for rows in columns.values()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
