"""Real phone walks in ``humantrack bench``: hand-held phones with surveyed waypoints, UWB-like fixes.

The walks are the IPIN 2023 competition Track 3 training logfiles (GetSensorData format, hand-held
Android phones, 50-200 Hz IMU, ``POSI`` lines = surveyed waypoints with their times). Cite:
Torres-Sospedra et al., *Datasets and Supporting Materials for the IPIN 2023 Competition Track 3*,
Zenodo 2023, doi 10.5281/zenodo.8362205. The logfiles are never copied into this repository: the
bench reads them from the fetched git directory of ``github:Kenny5269/2023_IPIN_Competition_Track03``
(``--realphones GITDIR``, or the environment variable ``HUMANTRACK_REALPHONES``), or from a folder
holding the ``.txt`` logfiles, and says so and skips them when neither is given.

Protocol (issue 9; the same as ``../shared/eval/realphones.py``, the reference scorer):

1. the waypoints (latitude, longitude) become local east/north metres at the first one
   (equirectangular, Earth radius 6 371 km);
2. fixes are synthesised from the waypoint polyline, linear in time between consecutive waypoints,
   at RATE Hz from the first waypoint's time, with seeded Gaussian noise of SIGMA m per axis; a
   share OUTLIERS of them is moved 2-5 m in a uniform direction (NLOS);
3. the tracker runs on the logfile with those fixes (in-process here, exactly what
   ``humantrack track --source fused`` does), and the fused track (one row per step, linearly
   interpolated) and the fixes alone are scored at every waypoint time but the first, where the
   polyline is exact;
4. per walk and pooled (mean over walks of the mean error), with the fused/fixes ratio; and the
   consistency of the filter: the normalised innovation squared (NIS) of the UWB fix updates, its
   mean (2 for a consistent 2-D filter) and the share of fixes inside the two-sided 95 % χ²(2) band.

Only the development walks (training trials 01-05, all repetitions) are run by default: trials 21
and above are kept for evaluation.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from server.cli.bench_data import read_dataset_file
from tracker.types import ImuChunk, Pose, TrackerOutput, UwbFixes

#: Environment variable naming the git directory (or folder) of the IPIN 2023 Track 3 logfiles.
ENV_VAR = "HUMANTRACK_REALPHONES"
#: Folder of the training logfiles inside the competition repository.
FOLDER = "01 Logfiles/01 IPIN2023_T3_TrainingTrials (training)"
#: The development walks (issue 9): trials 01-05, four repetitions each.
DEV_WALKS: tuple[str, ...] = tuple(
    f"TrainingTrial{t:02d}_repetition{r:02d}" for t in range(1, 6) for r in range(1, 5)
)
#: Mean Earth radius for the local east/north conversion (m), as the reference scorer uses.
EARTH_RADIUS_M = 6_371_000.0
#: Sensors ``--without`` can leave out, as a phone that has none.
WITHOUT_SENSORS: tuple[str, ...] = ("gyroscope", "magnetometer")
#: The three fix settings of the protocol: (name, rate Hz, sigma m, outlier share).
SETTINGS: tuple[tuple[str, float, float, float], ...] = (
    ("1 Hz, σ 1 m", 1.0, 1.0, 0.0),
    ("10 Hz, σ 0.3 m", 10.0, 0.3, 0.0),
    ("10 Hz, σ 0.3 m, 5 % outliers", 10.0, 0.3, 0.05),
)
#: NLOS outliers are moved this far (m), uniformly.
OUTLIER_MIN_M = 2.0
OUTLIER_MAX_M = 5.0
#: Seed of the fix noise (the reference scorer's).
SEED = 0
#: Two-sided 95 % band of a χ²(2) variable (the NIS of one 2-D fix): −2 ln(0.975), −2 ln(0.025).
NIS_BAND_2D = (-2.0 * math.log(0.975), -2.0 * math.log(0.025))
NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class WalkResult:
    """The scores of one walk at one setting: mean errors (m) at the waypoints, NIS figures."""

    walk: str
    fixes_m: float
    fused_m: float
    waypoints: int
    nis_mean: float
    nis_in_band: float
    gated: int
    events: dict[str, int]
    #: The smoothed track's mean error (m; :mod:`tracker.smoother`), None when not asked for.
    smoothed_m: float | None = None

    @property
    def ratio(self) -> float:
        return self.fused_m / self.fixes_m if self.fixes_m > 0 else float("nan")


def source_from(arg: str | None) -> str | None:
    """The logfile source: the argument, else $HUMANTRACK_REALPHONES, else None (skip)."""
    return arg or os.environ.get(ENV_VAR) or None


def read_logfile(source: str, walk: str) -> bytes:
    """The logfile of ``walk`` from a git directory (``git show HEAD:...``) or a plain folder."""
    name = f"IPIN2023_T3_{walk}.txt"
    data = read_dataset_file(source, f"{FOLDER}/{name}", name)
    if data is None:
        raise FileNotFoundError(
            f"{source}: no {name} (not a folder holding it, nor the competition's git directory)"
        )
    return data


def local_waypoints(lat: Sequence[float], lon: Sequence[float]) -> NDArray[np.float64]:
    """(N, 2) east/north metres of the waypoints in a local frame at the first one (equirectangular)."""
    la = np.radians(np.asarray(lat, dtype=float))
    lo = np.radians(np.asarray(lon, dtype=float))
    k = math.cos(float(la[0]))
    return np.column_stack([(lo - lo[0]) * EARTH_RADIUS_M * k, (la - la[0]) * EARTH_RADIUS_M])


def synthesise_fixes(
    t_s: NDArray[np.float64],
    xy: NDArray[np.float64],
    rate_hz: float,
    sigma_m: float,
    outliers: float = 0.0,
    seed: int = SEED,
    corr_s: float = 0.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Fixes along the waypoint polyline, linear in time, with noise and NLOS outliers.

    t_s: (N,) waypoint times (s, any origin); xy: (N, 2) m. Returns (fix times s, (M, 2) fixes m),
    the fixes rounded to the millimetre as a fixes CSV holds them. The random draws are the
    reference scorer's, in its order (noise x, noise y, outlier flags, directions, distances).
    corr_s: the noise correlated in time over this (s), first-order Gauss-Markov with the same σ
    (:func:`correlate`; 0: white, the protocol's)."""
    rng = np.random.default_rng(seed)
    tf = np.arange(t_s[0], t_s[-1], 1.0 / rate_hz)
    nx, ny = rng.normal(0, sigma_m, len(tf)), rng.normal(0, sigma_m, len(tf))
    if corr_s > 0:
        nx, ny = correlate(nx, corr_s * rate_hz), correlate(ny, corr_s * rate_hz)
    fx = np.interp(tf, t_s, xy[:, 0]) + nx
    fy = np.interp(tf, t_s, xy[:, 1]) + ny
    nlos = rng.random(len(tf)) < outliers
    ang = rng.uniform(0, 2 * np.pi, len(tf))
    dist = rng.uniform(OUTLIER_MIN_M, OUTLIER_MAX_M, len(tf))
    fx = np.where(nlos, fx + dist * np.cos(ang), fx)
    fy = np.where(nlos, fy + dist * np.sin(ang), fy)
    return tf, np.round(np.column_stack([fx, fy]), 3)


def correlate(w: NDArray[np.float64], n_corr: float) -> NDArray[np.float64]:
    """White noise w made first-order Gauss-Markov over n_corr samples, with the same variance:
    e_k = ρ e_{k−1} + √(1 − ρ²) w_k, ρ = e^{−1/n_corr} (a master's smoothing, the multipath of a
    place, the body's shadow: fix errors that last). A robustness variant, not the protocol."""
    from scipy.signal import lfilter

    if len(w) == 0:
        return w
    rho = math.exp(-1.0 / n_corr)
    g = math.sqrt(1.0 - rho * rho)
    # e_0 = w_0: the first fix's error is already at its stationary spread
    e = lfilter([g], [1.0, -rho], w, zi=[(1.0 - g) * w[0]])[0]
    return np.asarray(e, dtype=float)


def imu_holes(chunks: Sequence[ImuChunk], t0_ns: int, every_s: float, hole_s: float) -> list[ImuChunk]:
    """The phone's samples with a hole of ``hole_s`` every ``every_s`` (s), the first
    ``every_s``/2 after t0_ns, in every sensor at once: a logging app's hiccups (an app paused,
    a batch lost) while the UWB fixes go on. A robustness variant of the protocol, not part of
    it."""
    out = []
    for c in chunks:
        phase = (c.t_ns - t0_ns - int(every_s * NS_PER_S / 2)) % int(every_s * NS_PER_S)
        keep = phase >= int(hole_s * NS_PER_S)
        out.append(ImuChunk(c.sensor, c.t_ns[keep], c.xyz[keep]))
    return out


def rotate_phone(chunks: Sequence[ImuChunk], angles_deg: Sequence[float]) -> list[ImuChunk]:
    """The phone's samples as the same phone held another way round would log them: every
    sensor's vectors in a frame turned by the x-y-z Euler angles ``angles_deg`` (degrees; 0, 0, 90:
    landscape, 180, 0, 0: face down). The walker's motion is the recording's. A robustness variant
    of the protocol, not part of it."""
    from scipy.spatial.transform import Rotation

    R = Rotation.from_euler("xyz", list(angles_deg), degrees=True).as_matrix()
    return [ImuChunk(c.sensor, c.t_ns, c.xyz @ R.T) for c in chunks]


def scale_gyroscope(chunks: Sequence[ImuChunk], scale: float) -> list[ImuChunk]:
    """The phone's samples with every gyroscope reading times ``scale``: a gyroscope whose scale
    factor is off (a MEMS part's sensitivity is good to a few per cent), reading every rotation
    that much too large or small. A robustness variant of the protocol, not part of it."""
    return [ImuChunk(c.sensor, c.t_ns, c.xyz * scale) if c.sensor == "gyroscope" else c for c in chunks]


def nlos_bursts(
    tf: NDArray[np.float64], fxy: NDArray[np.float64], share: float, seconds: float, metres: float, seed: int
) -> NDArray[np.float64]:
    """The fixes with NLOS bursts: about ``share`` of the walk's time in bursts of ``seconds``,
    each moving every fix in it by ``metres`` in one direction (a rack or a body between the tag
    and the anchors for a while, not fix by fix). Drawn from their own stream of ``seed``, after
    the fixes' noise. A robustness variant of the protocol, not part of it."""
    rng = np.random.default_rng([seed, 1])
    out = fxy.copy()
    span = float(tf[-1] - tf[0]) if len(tf) else 0.0
    n = int(round(share * span / seconds)) if span > seconds else 0
    starts = rng.uniform(tf[0], tf[-1] - seconds, n) if n else np.empty(0)
    angles = rng.uniform(0.0, 2.0 * np.pi, n)
    for t0, a in zip(starts, angles, strict=True):
        m = (tf >= t0) & (tf < t0 + seconds)
        out[m] += metres * np.array([np.cos(a), np.sin(a)])
    return np.round(out, 3)


def fix_drops(tf: NDArray[np.float64], share: float, seed: int) -> NDArray[np.bool_]:
    """Which fixes are left when each is lost with probability ``share`` (a tag not heard by
    enough anchors, a packet lost), drawn from their own stream of ``seed``. A robustness variant
    of the protocol, not part of it."""
    return np.random.default_rng([seed, 2]).random(len(tf)) >= share


def fix_gaps(tf: NDArray[np.float64], every_s: float, gap_s: float) -> NDArray[np.bool_]:
    """Which fixes a UWB outage of ``gap_s`` every ``every_s`` (s) leaves, the first ``every_s``/2
    after the first fix (the phone goes on). A robustness variant of the protocol, not part of
    it."""
    phase = (tf - tf[0] - every_s / 2) % every_s if len(tf) else tf
    return phase >= gap_s


def nis_figures(out: TrackerOutput) -> tuple[float, float, int]:
    """(mean NIS, share inside the 95 % χ²(2) band, fixes gated) of the fused filter's fix updates."""
    d2 = np.array([n.d2 for n in out.nis if n.dof == 2], dtype=float)
    if len(d2) == 0:
        return float("nan"), float("nan"), 0
    lo, hi = NIS_BAND_2D
    gated = sum(1 for n in out.nis if n.dof == 2 and not n.accepted)
    return float(d2.mean()), float(np.mean((d2 >= lo) & (d2 <= hi))), gated


def run_walk(
    text: bytes,
    walk: str,
    rate_hz: float,
    sigma_m: float,
    outliers: float = 0.0,
    settings: Any = None,
    seed: int = SEED,
    shift_s: float = 0.0,
    holes: tuple[float, float] | None = None,
    without: Sequence[str] = (),
    rotate_deg: Sequence[float] | None = None,
    bursts: tuple[float, float, float] | None = None,
    gaps: tuple[float, float] | None = None,
    corr_s: float = 0.0,
    gyro_scale: float = 1.0,
    drop: float = 0.0,
    smoothed: bool = False,
) -> WalkResult | None:
    """Track one walk with synthesised fixes (noise from ``seed``) and score it (None: no
    waypoints or no fused rows). shift_s: the fixes are stamped this much late (s), as by a
    master whose clock is off; the fixes alone are scored at their true times. holes: (every s,
    hole s) cut out of the phone's samples (:func:`imu_holes`; None: none). without: sensors
    left out, as a phone that has none (``gyroscope``, ``magnetometer``). rotate_deg: the phone
    held another way round (:func:`rotate_phone`); bursts: (share, s, m) of NLOS bursts
    (:func:`nlos_bursts`); gaps: (every s, gap s) of UWB outages (:func:`fix_gaps`; the fixes
    alone are interpolated across them, as the scorer does); corr_s: the fix noise correlated
    over this (s, :func:`correlate`); gyro_scale: the gyroscope's readings times this
    (:func:`scale_gyroscope`); drop: the share of the fixes lost at random (:func:`fix_drops`;
    the fixes alone are interpolated across them); smoothed: the smoothed track scored as well
    (:mod:`tracker.smoother`, ``humantrack track --source smoothed``)."""
    from tracker.formats import read_phone
    from tracker.person import run_tracker

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"{walk}.txt"
        path.write_bytes(text)
        rec = read_phone(path)
    refs = rec.reference_points
    if len(refs) < 2:
        return None
    t0 = refs[0].t_ns
    t_s = np.array([(r.t_ns - t0) / NS_PER_S for r in refs])
    xy = local_waypoints([r.lat for r in refs], [r.lon for r in refs])
    tf, fxy = synthesise_fixes(t_s, xy, rate_hz, sigma_m, outliers, seed, corr_s)
    if bursts is not None:
        fxy = nlos_bursts(tf, fxy, *bursts, seed)
    if gaps is not None:
        keep = fix_gaps(tf, *gaps)
        tf, fxy = tf[keep], fxy[keep]
    if drop:
        keep = fix_drops(tf, drop, seed)
        tf, fxy = tf[keep], fxy[keep]
    tf_true = t0 + np.round(tf * NS_PER_S).astype(np.int64)  # where the fixes are scored
    tf_ns = tf_true + int(round(shift_s * NS_PER_S))  # as they are stamped
    n = len(tf_ns)
    fixes = UwbFixes(tf_ns, fxy[:, 0].copy(), fxy[:, 1].copy(), np.zeros(n), np.full(n, np.nan))
    chunks = [c for c in rec.chunks.values() if c.sensor not in without]
    if holes is not None:
        chunks = imu_holes(chunks, t0, *holes)
    if rotate_deg is not None:
        chunks = rotate_phone(chunks, rotate_deg)
    if gyro_scale != 1.0:
        chunks = scale_gyroscope(chunks, gyro_scale)
    out = run_tracker(chunks, fixes=fixes, settings=settings, smooth=smoothed)
    scores = waypoint_errors(out, np.array([r.t_ns for r in refs]), xy, tf_true, fxy)
    if scores is None:
        return None
    fixes_m, fused_m, smoothed_m, n_waypoints = scores
    nis_mean, nis_band, gated = nis_figures(out)
    counts: dict[str, int] = {}
    for e in out.events:
        if e.event in ("reinit", "guard", "mount", "clock_found"):
            key = e.event if e.event == "clock_found" else f"{e.event}:{e.value}"
            counts[key] = counts.get(key, 0) + 1
    return WalkResult(walk, fixes_m, fused_m, n_waypoints, nis_mean, nis_band, gated, counts, smoothed_m)


def waypoint_errors(
    out: TrackerOutput,
    t_ns: NDArray[np.int64],
    xy: NDArray[np.float64],
    tf_ns: NDArray[np.int64],
    fxy: NDArray[np.float64],
) -> tuple[float, float, float | None, int] | None:
    """The protocol's scores of one walk: mean errors (m) at the waypoints but the first (times
    t_ns (N,) ns, xy (N, 2) m) that fall within the fused track's span, of the fixes alone (times
    tf_ns (M,) ns, fxy (M, 2) m, interpolated in time), the fused track and the smoothed one
    (None when ``out`` has none), and the number of waypoints scored. None: no fused rows, or
    no waypoint within them. Each track is interpolated in time at the waypoints."""
    from server.cli.track import track_rows

    rows = track_rows(out, "fused")  # in time order
    if not rows:
        return None
    tw = np.asarray(t_ns[1:], dtype=float)
    keep = (tw >= rows[0].t_ns) & (tw <= rows[-1].t_ns)
    if not keep.any():
        return None
    tw, wxy = tw[keep], np.asarray(xy[1:])[keep]

    def mean_error(t: NDArray[np.float64], x: NDArray[np.float64], y: NDArray[np.float64]) -> float:
        return float(np.mean(np.hypot(np.interp(tw, t, x) - wxy[:, 0], np.interp(tw, t, y) - wxy[:, 1])))

    def of(poses: Sequence[Pose]) -> float:
        return mean_error(
            *(np.array([getattr(p, k) for p in poses], dtype=float) for k in ("t_ns", "x", "y"))
        )

    smoothed = track_rows(out, "smoothed")
    fixes = mean_error(np.asarray(tf_ns, dtype=float), fxy[:, 0], fxy[:, 1])
    return fixes, of(rows), of(smoothed) if smoothed else None, int(keep.sum())


def realphones_figures(
    source: str | None,
    walks: Sequence[str] = DEV_WALKS,
    settings_list: Sequence[tuple[str, float, float, float]] = SETTINGS,
    progress: Callable[[str], None] | None = None,
    tracker_settings: Any = None,
    seed: int = SEED,
    shift_s: float = 0.0,
    holes: tuple[float, float] | None = None,
    without: Sequence[str] = (),
    rotate_deg: Sequence[float] | None = None,
    bursts: tuple[float, float, float] | None = None,
    gaps: tuple[float, float] | None = None,
    corr_s: float = 0.0,
    gyro_scale: float = 1.0,
    drop: float = 0.0,
    smoothed: bool = False,
) -> dict[str, Any]:
    """Every setting's per-walk and pooled figures, JSON-ready; {'missing': why} when no source.
    seed: of the fix noise (the reference scorer's by default; others show how much a walk's
    figure owes to one draw of the noise). smoothed: the smoothed track's figures as well."""
    if source is None:
        return {"missing": f"no logfiles given (--realphones GITDIR or ${ENV_VAR})"}
    say = progress or (lambda _msg: None)
    texts = {w: read_logfile(source, w) for w in walks}
    out: dict[str, Any] = {
        "source": source,
        "seed": seed,
        "clock_shift_s": shift_s,
        "imu_holes": list(holes) if holes else None,
        "without": list(without),
        "rotate_deg": list(rotate_deg) if rotate_deg is not None else None,
        "nlos_bursts": list(bursts) if bursts else None,
        "fix_gaps": list(gaps) if gaps else None,
        "fix_corr_s": corr_s,
        "gyro_scale": gyro_scale,
        "fix_drop": drop,
        "smoothed": smoothed,
        "settings": [],
    }
    variant = {
        "shift_s": shift_s,
        "holes": holes,
        "without": without,
        "rotate_deg": rotate_deg,
        "bursts": bursts,
        "gaps": gaps,
        "corr_s": corr_s,
        "gyro_scale": gyro_scale,
        "drop": drop,
        "smoothed": smoothed,
    }
    for name, rate, sigma, outl in settings_list:
        rows = []
        for w in walks:
            say(f"real phones: {w} at {name}")
            r = run_walk(texts[w], w, rate, sigma, outl, tracker_settings, seed, **variant)
            if r is not None:
                rows.append(r)
        fixes = float(np.mean([r.fixes_m for r in rows])) if rows else float("nan")
        fused = float(np.mean([r.fused_m for r in rows])) if rows else float("nan")
        out["settings"].append(
            {
                "name": name,
                "rate_hz": rate,
                "sigma_m": sigma,
                "outliers": outl,
                "walks": [
                    {
                        "walk": r.walk,
                        "fixes_m": r.fixes_m,
                        "fused_m": r.fused_m,
                        "ratio": r.ratio,
                        "smoothed_m": r.smoothed_m,
                        "waypoints": r.waypoints,
                        "nis_mean": r.nis_mean,
                        "nis_in_band": r.nis_in_band,
                        "gated": r.gated,
                        "events": r.events,
                    }
                    for r in rows
                ],
                "fixes_m": fixes,
                "fused_m": fused,
                "ratio": fused / fixes if rows else float("nan"),
                "smoothed_m": float(np.mean([r.smoothed_m for r in rows if r.smoothed_m is not None]))
                if rows and smoothed
                else None,
                "worst_ratio": max((r.ratio for r in rows), default=float("nan")),
                "nis_mean": float(np.nanmean([r.nis_mean for r in rows])) if rows else float("nan"),
                "nis_in_band": float(np.nanmean([r.nis_in_band for r in rows])) if rows else float("nan"),
            }
        )
    return out


def realphones_tables(fig: dict[str, Any]) -> list[Any]:
    """Rich tables of :func:`realphones_figures` (one per setting)."""
    from rich.table import Table

    tables = []
    smoothed = bool(fig.get("smoothed"))
    for s in fig["settings"]:
        shift = fig.get("clock_shift_s") or 0.0
        variant = f", fixes stamped {shift:g} s late" if shift else ""
        variant += "".join(f", no {w}" for w in fig.get("without") or ())
        if fig.get("rotate_deg") is not None:
            variant += ", phone turned by " + "/".join(f"{a:g}" for a in fig["rotate_deg"]) + "°"
        if fig.get("nlos_bursts"):
            share, secs, metres = fig["nlos_bursts"]
            variant += f", NLOS bursts ({100 * share:g} % of the time, {secs:g} s, {metres:g} m)"
        if fig.get("fix_gaps"):
            variant += ", UWB gone {1:g} s every {0:g} s".format(*fig["fix_gaps"])
        if fig.get("fix_corr_s"):
            variant += f", fix noise correlated over {fig['fix_corr_s']:g} s"
        if fig.get("fix_drop"):
            variant += f", {100 * fig['fix_drop']:g} % of the fixes lost"
        if fig.get("gyro_scale", 1.0) != 1.0:
            variant += f", gyroscope reading {fig['gyro_scale']:g}× every rotation"
        t = Table(
            title=f"Real phones (IPIN 2023 Track 3, Torres-Sospedra et al., doi 10.5281/zenodo.8362205): {s['name']}{variant}"
        )
        cols = ["walk", "waypoints", "fixes m", "fused m", "fused/fixes"]
        cols += ["smoothed m", "smoothed/fixes"] if smoothed else []
        for c in (*cols, "NIS mean", "NIS in 95 % band", "gated", "events"):
            t.add_column(c)
        for w in s["walks"]:
            ev = ", ".join(f"{k}×{v}" for k, v in sorted(w["events"].items()))
            t.add_row(
                w["walk"],
                str(w["waypoints"]),
                f"{w['fixes_m']:.2f}",
                f"{w['fused_m']:.2f}",
                f"{w['ratio']:.2f}",
                *_smooth_cells(w, smoothed),
                f"{w['nis_mean']:.2f}",
                f"{100 * w['nis_in_band']:.0f} %",
                str(w["gated"]),
                ev,
            )
        t.add_row(
            f"pooled ({len(s['walks'])} walks)",
            "",
            f"{s['fixes_m']:.2f}",
            f"{s['fused_m']:.2f}",
            f"{s['ratio']:.2f} (worst {s['worst_ratio']:.2f})",
            *_smooth_cells(s, smoothed),
            f"{s['nis_mean']:.2f}",
            f"{100 * s['nis_in_band']:.0f} %",
            "",
            "",
        )
        tables.append(t)
    return tables


def _smooth_cells(row: dict[str, Any], on: bool) -> list[str]:
    """The smoothed track's cells of a table row (none when it was not scored)."""
    if not on:
        return []
    return [f"{row['smoothed_m']:.2f}", f"{row['smoothed_m'] / row['fixes_m']:.2f}"]


def run_and_print(arg: str | None, console: Any) -> dict[str, Any]:
    """The bench's real-phone part: figures for the source given (or $HUMANTRACK_REALPHONES),
    the smoothed track's beside the fused one's, printed on ``console``; says so and skips when
    there is none."""
    import sys

    fig = realphones_figures(
        source_from(arg),
        progress=lambda msg: print(f"bench: {msg}", file=sys.stderr, flush=True),
        smoothed=True,
    )
    if "missing" in fig:
        console.print(f"Real phones: skipped ({fig['missing']})")
    else:
        for t in realphones_tables(fig):
            console.print(t)
    return fig


def own_setting(text: str) -> tuple[str, float, float, float]:
    """``--fixes RATE,SIGMA[,OUTLIERS]`` as a setting (name, Hz, m, share). ValueError, saying
    what was expected, when it is not one (0 < RATE ≤ 100, 0 < SIGMA ≤ 50, 0 ≤ OUTLIERS < 1)."""
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) not in (2, 3):
        raise ValueError(f"--fixes: expected RATE,SIGMA[,OUTLIERS], got {text!r}")
    rate, sigma, outl = vals[0], vals[1], vals[2] if len(vals) == 3 else 0.0
    if not (0 < rate <= 100 and 0 < sigma <= 50 and 0 <= outl < 1):
        raise ValueError(
            f"--fixes: expected 0 < RATE <= 100 Hz, 0 < SIGMA <= 50 m, 0 <= OUTLIERS < 1, got {text!r}"
        )
    name = f"{rate:g} Hz, σ {sigma:g} m" + (f", {100 * outl:g} % outliers" if outl else "")
    return name, rate, sigma, outl


def _floats(text: str, n: int, option: str, what: str) -> tuple[float, ...]:
    """``n`` comma-separated finite numbers of a command-line option, or ValueError naming it."""
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"{option}: expected {what}, got {text!r}")
    return vals


def main(argv: list[str] | None = None) -> int:
    """``python -m server.cli.bench_realphones GITDIR [WALK ...] [--setting N | --fixes
    RATE,SIGMA[,OUTLIERS]] [--seed N] [--clock-shift S] [--imu-holes EVERY,HOLE] [--without
    SENSOR] [--rotate X,Y,Z] [--nlos-bursts SHARE,SECONDS,METRES] [--fix-gaps EVERY,GAP]
    [--fix-corr SECONDS] [--gyro-scale K] [--fix-drop SHARE] [--smoothed]``: the tables alone."""
    import argparse

    from rich.console import Console

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("source", nargs="?", help=f"git directory or folder (default ${ENV_VAR})")
    ap.add_argument("walks", nargs="*", help="walk names (default the 20 development walks)")
    ap.add_argument("--setting", type=int, action="append", help="setting index 0-2 (default all)")
    ap.add_argument(
        "--fixes",
        metavar="RATE,SIGMA[,OUTLIERS]",
        action="append",
        help="a setting of your own instead: fixes at RATE Hz with SIGMA m of noise and a share "
        "OUTLIERS of NLOS outliers (a robustness variant; repeatable)",
    )
    ap.add_argument(
        "--seed", type=int, default=SEED, help=f"seed of the fix noise (default {SEED}, the scorer's)"
    )
    ap.add_argument(
        "--clock-shift",
        type=float,
        default=0.0,
        help="stamp the fixes this many seconds late, as a master whose clock is off (default 0)",
    )
    ap.add_argument(
        "--imu-holes",
        metavar="EVERY,HOLE",
        help="cut HOLE seconds out of the phone's samples every EVERY seconds, as a logging app's "
        "hiccups (a robustness variant; default none)",
    )
    ap.add_argument(
        "--without",
        choices=WITHOUT_SENSORS,
        action="append",
        default=[],
        help="leave a sensor out, as a phone that has none (a robustness variant; repeatable)",
    )
    ap.add_argument(
        "--rotate",
        metavar="X,Y,Z",
        help="turn the phone's frame by these x-y-z Euler angles (degrees), as the same phone held "
        "another way round (a robustness variant; default none)",
    )
    ap.add_argument(
        "--nlos-bursts",
        metavar="SHARE,SECONDS,METRES",
        help="put a SHARE of the walk's time in NLOS bursts of SECONDS, each moving its fixes "
        "METRES one way (a robustness variant; default none)",
    )
    ap.add_argument(
        "--fix-gaps",
        metavar="EVERY,GAP",
        help="leave the fixes out for GAP seconds every EVERY seconds, as UWB outages (a "
        "robustness variant; default none)",
    )
    ap.add_argument(
        "--fix-corr",
        metavar="SECONDS",
        type=float,
        default=0.0,
        help="correlate the fix noise in time over SECONDS (first-order Gauss-Markov, the same σ), "
        "as a master's smoothing or a place's multipath (a robustness variant; default 0, white)",
    )
    ap.add_argument(
        "--gyro-scale",
        metavar="K",
        type=float,
        default=1.0,
        help="multiply every gyroscope reading by K, as a gyroscope whose scale factor is off "
        "(a robustness variant; default 1)",
    )
    ap.add_argument(
        "--fix-drop",
        metavar="SHARE",
        type=float,
        default=0.0,
        help="lose each fix with probability SHARE, as a tag not heard or a packet lost (a "
        "robustness variant; default 0)",
    )
    ap.add_argument(
        "--smoothed",
        action="store_true",
        help="score the smoothed track as well (humantrack track --source smoothed: each pose also "
        "uses the data after it; offline only)",
    )
    a = ap.parse_args(argv)
    if not 0 <= a.fix_drop < 1:
        ap.error(f"--fix-drop: expected 0 ≤ SHARE < 1, got {a.fix_drop:g}")
    if a.fix_corr < 0:
        ap.error(f"--fix-corr: expected SECONDS ≥ 0, got {a.fix_corr:g}")
    if not 0.5 <= a.gyro_scale <= 2.0:
        ap.error(f"--gyro-scale: expected K between 0.5 and 2, got {a.gyro_scale:g}")
    holes = rotate = bursts = gaps = None
    try:
        if a.imu_holes:
            holes = _floats(a.imu_holes, 2, "--imu-holes", "EVERY,HOLE in seconds")
            if not 0 < holes[1] < holes[0]:
                raise ValueError(f"--imu-holes: expected 0 < HOLE < EVERY, got {a.imu_holes!r}")
        if a.rotate:
            rotate = _floats(a.rotate, 3, "--rotate", "X,Y,Z in degrees")
        if a.nlos_bursts:
            bursts = _floats(a.nlos_bursts, 3, "--nlos-bursts", "SHARE,SECONDS,METRES")
            if not (0 < bursts[0] < 1 and bursts[1] > 0 and bursts[2] > 0):
                raise ValueError(
                    f"--nlos-bursts: expected 0 < SHARE < 1, SECONDS > 0, METRES > 0, got {a.nlos_bursts!r}"
                )
        if a.fix_gaps:
            gaps = _floats(a.fix_gaps, 2, "--fix-gaps", "EVERY,GAP in seconds")
            if not 0 < gaps[1] < gaps[0]:
                raise ValueError(f"--fix-gaps: expected 0 < GAP < EVERY, got {a.fix_gaps!r}")
    except ValueError as e:
        ap.error(str(e))
    sel = [SETTINGS[i] for i in a.setting] if a.setting else list(SETTINGS)
    if a.fixes:
        try:
            sel = [own_setting(text) for text in a.fixes]
        except ValueError as e:
            ap.error(str(e))
    fig = realphones_figures(
        source_from(a.source),
        a.walks or DEV_WALKS,
        sel,
        seed=a.seed,
        shift_s=a.clock_shift,
        holes=holes,
        without=a.without,
        rotate_deg=rotate,
        bursts=bursts,
        gaps=gaps,
        corr_s=a.fix_corr,
        gyro_scale=a.gyro_scale,
        drop=a.fix_drop,
        smoothed=a.smoothed,
    )
    console = Console(width=200)
    if "missing" in fig:
        console.print(f"real phones: skipped ({fig['missing']})")
        return 0
    for t in realphones_tables(fig):
        console.print(t)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
