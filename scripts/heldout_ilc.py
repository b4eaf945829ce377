"""A second real-phone dataset, held out: the Indoor Location Competition 2.0 sample traces.

    python scripts/heldout_ilc.py GITDIR [--min-s 40] [--every 4] [--settings 1,1,0 10,0.3,0 ...]
                                  [--setting NAME=VALUE ...] [--ipin IPIN_GITDIR]

GITDIR: the git directory that the search tool's fetch made of the public repository
``github:location-competition/indoor-location-competition-20`` (Microsoft Research's sample data,
MIT licence; not copied here). Its ``data/site*/<floor>/path_data_files/*.txt`` are walks in two
Chinese malls, an Android phone (OPPO PBCM10, 50 Hz) held flat in front of the surveyor, with
``TYPE_WAYPOINT`` lines: positions on the floor plan (m) that the surveyor labelled while walking.

The same protocol as the IPIN bench (``server/cli/bench_realphones.py``, issue 9): fixes from the
waypoint polyline, linear in time, seeded noise, the fused track and the fixes scored at every
waypoint but the first. Two more figures say what the protocol measures on these walks:

- a constant-velocity Kalman filter on the fixes alone (no phone), per axis, white acceleration
  of ``--cv-q`` m²/s³: the synthetic fixes move in straight lines at constant speed between
  waypoints, which is that filter's own model;
- how well the polyline agrees with the phone: at each waypoint between two segments of 2 m or
  more, the polyline's turn against the gyroscope's turn (the rate about gravity, integrated from
  mid-segment to mid-segment). A PDR that follows the walker is scored against the polyline, so
  where they disagree the fused track is penalised for being right.

Nothing here is tuned on: it is a check on walks the tracker was not developed on.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from server.cli import bench_realphones as b  # noqa: E402
from server.cli.bench_data import read_dataset_file  # noqa: E402
from tracker.formats import read_phone  # noqa: E402
from tracker.person import run_tracker  # noqa: E402
from tracker.settings import TrackerSettings  # noqa: E402
from tracker.types import ImuChunk, UwbFixes  # noqa: E402

NS_PER_MS = 1_000_000


def trace_names(gitdir: str) -> list[str]:
    out = subprocess.run(
        ["git", f"--git-dir={gitdir}", "ls-tree", "-r", "--name-only", "HEAD"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    return sorted(n for n in out if "/path_data_files/" in n and n.endswith(".txt"))


def read_trace(gitdir: str, name: str) -> tuple[list[ImuChunk], np.ndarray, np.ndarray] | None:
    """(chunks, waypoint times ns (N,), waypoints m (N, 2)) of one trace, or None when the
    snapshot lacks the file's content. The phone's data through :func:`tracker.formats.read_phone`
    (what ``humantrack track`` reads); the waypoints from the ``TYPE_WAYPOINT`` lines."""
    data = read_dataset_file(gitdir, name)
    if data is None:
        return None
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / Path(name).name
        path.write_bytes(data)
        rec = read_phone(path)
    wp: list[tuple[int, float, float]] = []
    for line in data.decode("utf-8", "replace").splitlines():
        f = line.split("\t")
        if len(f) >= 4 and f[1] == "TYPE_WAYPOINT":
            try:
                wp.append((int(f[0]), float(f[2]), float(f[3])))
            except ValueError:
                continue
    wp.sort()
    t_ns = np.array([w[0] for w in wp], dtype=np.int64) * NS_PER_MS
    xy = np.array([[w[1], w[2]] for w in wp], dtype=float).reshape(-1, 2)
    return list(rec.chunks.values()), t_ns, xy


def score(
    chunks: list[ImuChunk],
    t_ns: np.ndarray,
    xy: np.ndarray,
    rate: float,
    sigma: float,
    outl: float,
    settings: TrackerSettings | None = None,
    smoothed: bool = False,
) -> tuple[float, float, float] | None:
    """(fixes alone, fused, smoothed) mean error (m) at the waypoints but the first, as the IPIN
    bench; settings: the tracker's (None: the defaults); smoothed: score the smoothed track too
    (else NaN)."""
    t0 = int(t_ns[0])
    t_s = (t_ns - t0) / 1e9
    tf, fxy = b.synthesise_fixes(t_s, xy, rate, sigma, outl, b.SEED)
    tf_ns = t0 + np.round(tf * 1e9).astype(np.int64)
    n = len(tf_ns)
    fixes = UwbFixes(tf_ns, fxy[:, 0].copy(), fxy[:, 1].copy(), np.zeros(n), np.full(n, np.nan))
    out = run_tracker(chunks, fixes=fixes, settings=settings, smooth=smoothed)
    scores = b.waypoint_errors(out, t_ns, xy, tf_ns, fxy)
    if scores is None:
        return None
    fixes_m, fused_m, smoothed_m, _ = scores
    return fixes_m, fused_m, smoothed_m if smoothed_m is not None else float("nan")


def cv_filter(t: np.ndarray, z: np.ndarray, sigma: float, q: float) -> np.ndarray:
    """A constant-velocity Kalman filter on one axis of the fixes (causal): its estimates."""
    x = np.array([z[0], 0.0])
    P = np.diag([sigma**2, 1.0])
    out = [z[0]]
    for k in range(1, len(z)):
        dt = t[k] - t[k - 1]
        F = np.array([[1.0, dt], [0.0, 1.0]])
        x = F @ x
        P = F @ P @ F.T + q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
        K = P[:, 0] / (P[0, 0] + sigma**2)
        x = x + K * (z[k] - x[0])
        P = P - np.outer(K, P[0, :])
        out.append(x[0])
    return np.array(out)


def cv_score(t_ns: np.ndarray, xy: np.ndarray, rate: float, sigma: float, outl: float, q: float) -> float:
    t_s = (t_ns - t_ns[0]) / 1e9
    tf, fxy = b.synthesise_fixes(t_s, xy, rate, sigma, outl, b.SEED)
    X, Y = cv_filter(tf, fxy[:, 0], sigma, q), cv_filter(tf, fxy[:, 1], sigma, q)
    e = [
        math.hypot(np.interp(tw, tf, X) - ex, np.interp(tw, tf, Y) - ny)
        for tw, (ex, ny) in zip(t_s[1:], xy[1:], strict=True)
        if tw <= tf[-1]
    ]
    return float(np.mean(e))


def turn_disagreement(chunks: list[ImuChunk], t_ns: np.ndarray, xy: np.ndarray) -> list[float]:
    """|polyline turn − gyroscope turn| (degrees) at each waypoint between two segments ≥ 2 m."""
    by = {c.sensor: c for c in chunks}
    if "gyroscope" not in by or "totalacceleration" not in by:
        return []
    acc, gyr = by["totalacceleration"], by["gyroscope"]
    ta, tg = acc.t_ns / 1e9, gyr.t_ns / 1e9
    cs = np.vstack([np.zeros(3), np.cumsum(acc.xyz, axis=0)])
    lo, hi = np.searchsorted(ta, tg - 0.5), np.searchsorted(ta, tg + 0.5)
    g = (cs[hi] - cs[lo]) / np.maximum(hi - lo, 1)[:, None]  # gravity: 1 s mean of the accelerometer
    g /= np.maximum(np.linalg.norm(g, axis=1), 1e-9)[:, None]
    w = np.sum(gyr.xyz * g, axis=1)
    th = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(tg))])
    ts = t_ns / 1e9
    d = np.diff(xy, axis=0)
    ang, length = np.arctan2(d[:, 1], d[:, 0]), np.hypot(d[:, 0], d[:, 1])
    mid = 0.5 * (ts[1:] + ts[:-1])
    out = []
    for k in range(1, len(ang)):
        if length[k] < 2.0 or length[k - 1] < 2.0:
            continue
        poly = math.remainder(ang[k] - ang[k - 1], 2 * math.pi)
        gyro = np.interp(mid[k], tg, th) - np.interp(mid[k - 1], tg, th)
        out.append(abs(math.degrees(math.remainder(poly - gyro, 2 * math.pi))))
    return out


def ipin_checks(gitdir: str, settings: list[tuple[float, ...]], q: float) -> None:
    """The turn agreement and the CV filter on the IPIN 2023 development walks."""
    walks = []
    for w in b.DEV_WALKS:
        with tempfile.TemporaryDirectory() as d:
            path = Path(d) / f"{w}.txt"
            path.write_bytes(b.read_logfile(gitdir, w))
            rec = read_phone(path)
        refs = rec.reference_points
        t_ns = np.array([r.t_ns for r in refs], dtype=np.int64)
        xy = b.local_waypoints([r.lat for r in refs], [r.lon for r in refs])
        walks.append((list(rec.chunks.values()), t_ns, xy))
    turns = [d for c, t, xy in walks for d in turn_disagreement(c, t, xy)]
    p = np.percentile(turns, [50, 75, 90])
    print(
        f"IPIN dev walks: polyline turn vs gyroscope turn at {len(turns)} waypoints: median {p[0]:.1f}°, "
        f"p75 {p[1]:.1f}°, p90 {p[2]:.1f}°"
    )
    for rate, sigma, outl in settings:
        cv = [cv_score(t, xy, rate, sigma, outl, q) for _, t, xy in walks]
        print(
            f"IPIN dev walks, {rate:g} Hz, σ {sigma:g} m, {outl:.0%} outliers: CV filter on the fixes {np.mean(cv):.3f} m"
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("gitdir")
    ap.add_argument(
        "--min-s", type=float, default=40.0, help="walks at least this long (s) between waypoints"
    )
    ap.add_argument("--every", type=int, default=1, help="every N-th trace (1: all)")
    ap.add_argument("--cv-q", type=float, default=0.3, help="the CV filter's white acceleration (m²/s³)")
    ap.add_argument("--settings", nargs="*", default=["1,1,0", "10,0.3,0", "10,0.3,0.05"])
    ap.add_argument(
        "--ipin",
        metavar="GITDIR",
        help="the IPIN 2023 Track 3 git directory: the same two "
        "checks on its development walks, for comparison (their tracker figures: humantrack bench)",
    )
    ap.add_argument(
        "--setting",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a TrackerSettings field for a second fused figure, VALUE as JSON (repeatable)",
    )
    ap.add_argument(
        "--smoothed",
        action="store_true",
        help="score the smoothed track as well (humantrack track --source smoothed; offline only)",
    )
    a = ap.parse_args(argv)
    other = None
    if a.setting:
        pairs = [text.partition("=") for text in a.setting]
        other = dataclasses.replace(TrackerSettings(), **{k: json.loads(v) for k, _, v in pairs})
    if a.ipin:
        ipin_checks(a.ipin, [tuple(float(v) for v in s.split(",")) for s in a.settings], a.cv_q)
    settings = [tuple(float(v) for v in s.split(",")) for s in a.settings]
    walks, absent = [], 0
    names = trace_names(a.gitdir)[:: a.every]
    for name in names:
        trace = read_trace(a.gitdir, name)
        if trace is None:
            absent += 1
            continue
        chunks, t_ns, xy = trace
        if len(t_ns) >= 3 and chunks and (t_ns[-1] - t_ns[0]) / 1e9 >= a.min_s:
            walks.append((name, chunks, t_ns, xy))
    print(f"{len(names)} traces ({absent} not in the snapshot): {len(walks)} walks of at least {a.min_s:g} s")
    turns = [d for _, c, t, xy in walks for d in turn_disagreement(c, t, xy)]
    if turns:
        p = np.percentile(turns, [50, 75, 90])
        print(
            f"polyline turn vs gyroscope turn at {len(turns)} waypoints: median {p[0]:.1f}°, p75 {p[1]:.1f}°, p90 {p[2]:.1f}°"
        )
    for rate, sigma, outl in settings:
        res = [
            (r, cv_score(t, xy, rate, sigma, outl, a.cv_q))
            for _, c, t, xy in walks
            if (r := score(c, t, xy, rate, sigma, outl, smoothed=a.smoothed))
        ]
        fixes = float(np.mean([r[0][0] for r in res]))
        fused = float(np.mean([r[0][1] for r in res]))
        cv = float(np.mean([r[1] for r in res]))
        ratios = np.array([r[0][1] / r[0][0] for r in res])
        print(
            f"{rate:g} Hz, σ {sigma:g} m, {outl:.0%} outliers: {len(res)} walks, fixes {fixes:.3f} m, "
            f"fused {fused:.3f} m ({fused / fixes:.2f}×; per walk median {np.median(ratios):.2f}, "
            f"worst {ratios.max():.2f}, {int((ratios > 1.1).sum())} above 1.1), "
            f"CV filter on the fixes {cv:.3f} m ({cv / fixes:.2f}×)"
        )
        if a.smoothed:
            smooth = float(np.mean([r[0][2] for r in res]))
            print(f"    smoothed (offline): {smooth:.3f} m ({smooth / fixes:.2f}×)")
        if other is not None:
            alt = [r for _, c, t, xy in walks if (r := score(c, t, xy, rate, sigma, outl, other))]
            fused2 = float(np.mean([r[1] for r in alt]))
            print(f"    with {' '.join(a.setting)}: fused {fused2:.3f} m ({fused2 / fixes:.2f}×)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
