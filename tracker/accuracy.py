"""Scoring tracks and detectors the way the paper does (Section V, Tables I–IV), and then some.

- :func:`error_stats`: Table III/IV columns (mean, "Cov" = variance, min, max) plus EvAAL's 75th
  percentile, the 95th, median and RMSE.
- :func:`distance_to_polyline`: the paper's error, distance of each estimate to the reference path
  ("a line from anchor 2 to anchor 5"), regardless of time; :func:`path_errors` computes it in
  bounded memory, optionally against the path simplified by :func:`simplify_path`.
- :func:`error_vs_time`: the error a live map has, distance to where the person truly was at the
  estimate's timestamp.
- :func:`errors_at_points`: ISO/IEC 18305-style errors at timed reference points (stops, the end).
- :func:`activity_confusion` and :func:`labels_at`: Table I–II (accuracy, sensitivity, specificity,
  PPV, NPV), sample-wise on a common time base.
- :func:`step_count_error`: relative, signed.

Pure: numpy only, no I/O, no clock, no global random state. Undefined figures are NaN, never errors.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

#: Percentiles reported beside the paper's figures (EvAAL scores the 75th).
P75 = 75.0
P95 = 95.0


@dataclass(frozen=True)
class ErrorStats:
    """Summary of position errors (m), Section V, Tables III–IV.

    n: finite errors counted.  mean, std, min, max, median, p75, p95, rmse: m.
    cov: m², the variance (population, ddof = 0), what the paper's tables call "Cov".
    """

    n: int
    mean: float
    cov: float
    std: float
    min: float
    max: float
    median: float
    p75: float
    p95: float
    rmse: float

    def as_dict(self) -> dict[str, float | int]:
        """The figures as a plain dict (JSON-ready)."""
        return asdict(self)


def error_stats(err: NDArray[np.float64]) -> ErrorStats:
    """Section V, Tables III–IV: mean, Cov (variance), min, max, plus median, p75, p95, std, RMSE.

    err: (N,) m, error of each estimate (non-finite values are ignored). All NaN when none is finite.
    """
    e = np.asarray(err, dtype=float).reshape(-1)
    e = e[np.isfinite(e)]
    if len(e) == 0:
        nan = float("nan")
        return ErrorStats(0, nan, nan, nan, nan, nan, nan, nan, nan, nan)
    var = float(np.var(e))
    return ErrorStats(
        n=int(len(e)),
        mean=float(np.mean(e)),
        cov=var,
        std=float(np.sqrt(var)),
        min=float(np.min(e)),
        max=float(np.max(e)),
        median=float(np.median(e)),
        p75=float(np.percentile(e, P75)),
        p95=float(np.percentile(e, P95)),
        rmse=float(np.sqrt(np.mean(e**2))),
    )


def distance_to_polyline(xy: NDArray[np.float64], polyline: NDArray[np.float64]) -> NDArray[np.float64]:
    """Section V: distance of each estimate to the reference path (the paper's "line from anchor 2 to 5").

    xy: (N, 2) m, GF estimates.  polyline: (M, 2) m, GF vertices of the reference path (M ≥ 1; one
    vertex is a point). Returns (N,) m, the distance to the nearest point of any segment (NaN for
    non-finite estimates).
    """
    p = np.asarray(xy, dtype=float).reshape(-1, 2)
    v = np.asarray(polyline, dtype=float).reshape(-1, 2)
    if len(v) == 0:
        raise ValueError("polyline needs at least one vertex")
    if len(v) == 1:
        return np.linalg.norm(p - v[0], axis=1)
    a, b = v[:-1], v[1:]  # (S, 2) segments a→b
    ab = b - a
    len2 = np.sum(ab**2, axis=1)
    ap = p[:, None, :] - a[None, :, :]  # (N, S, 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(len2 > 0, np.sum(ap * ab, axis=2) / np.where(len2 > 0, len2, 1.0), 0.0)
    s = np.clip(s, 0.0, 1.0)
    closest = a[None, :, :] + s[:, :, None] * ab[None, :, :]
    d = np.linalg.norm(p[:, None, :] - closest, axis=2)
    out = np.min(d, axis=1) if d.shape[1] else np.full(len(p), np.nan)
    out[~np.all(np.isfinite(p), axis=1)] = np.nan
    return out


def simplify_path(v: NDArray[np.float64], tol_m: float) -> NDArray[np.float64]:
    """Douglas–Peucker: the fewest vertices of ``v`` (M, 2) m such that every dropped vertex lies
    within ``tol_m`` (m) of the kept segment that replaces it.

    Distances are to the segment (clamped), not its line, so a path that turns back on itself keeps
    its turning point. As the distance to a segment is convex, the whole original path then lies within
    ``tol_m`` of the simplified one, and any point's distance to the path changes by at most ``tol_m``.
    """
    v = np.asarray(v, dtype=float).reshape(-1, 2)
    if len(v) < 3:
        return v
    keep = np.zeros(len(v), dtype=bool)
    keep[0] = keep[-1] = True
    stack = [(0, len(v) - 1)]
    while stack:
        i, j = stack.pop()
        if j <= i + 1:
            continue
        a, ab = v[i], v[j] - v[i]
        pts = v[i + 1 : j] - a
        len2 = float(ab @ ab)
        s = np.clip(pts @ ab / len2, 0.0, 1.0) if len2 > 0 else np.zeros(len(pts))
        d = np.hypot(*(pts - s[:, None] * ab).T)
        k = int(np.argmax(d))
        if d[k] > tol_m:
            keep[i + 1 + k] = True
            stack += [(i, i + 1 + k), (i + 1 + k, j)]
    return v[keep]


def path_errors(
    xy: NDArray[np.float64], path: NDArray[np.float64], tol_m: float | None, budget: int
) -> NDArray[np.float64]:
    """Section V, the paper's error in bounded memory: :func:`distance_to_polyline` of each estimate.

    xy: (N, 2) m, GF estimates.  path: (M, 2) m, GF reference path.  tol_m: if not None the path is
    first simplified to this tolerance (m) by :func:`simplify_path` (a 100 Hz reference track has a
    vertex every centimetre), so each distance is within ``tol_m`` of the exact one; None keeps every
    vertex.  budget: estimates × path segments per call (bounds memory), at least one estimate per
    call. Returns (N,) m; chunking does not change any value.
    """
    v = np.asarray(path, dtype=float).reshape(-1, 2) if tol_m is None else simplify_path(path, tol_m)
    p = np.asarray(xy, dtype=float).reshape(-1, 2)
    step = max(1, budget // max(1, len(v)))
    parts = [distance_to_polyline(p[i : i + step], v) for i in range(0, len(p), step)]
    return np.concatenate(parts) if parts else np.zeros(0)


def truth_at(
    t_ns: NDArray[np.int64], truth_t_ns: NDArray[np.int64], truth_xy: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Where the person truly was at each time: linear interpolation of the truth track.

    t_ns: (N,) int64 epoch ns.  truth_t_ns: (K,) int64 epoch ns, increasing.  truth_xy: (K, 2) m GF.
    Returns (N, 2) m; NaN outside [truth_t_ns[0], truth_t_ns[-1]].
    """
    tt = np.asarray(truth_t_ns, dtype=np.int64).reshape(-1)
    txy = np.asarray(truth_xy, dtype=float).reshape(-1, 2)
    t = np.asarray(t_ns, dtype=np.int64).reshape(-1)
    if len(tt) != len(txy):
        raise ValueError(f"truth has {len(tt)} times but {len(txy)} positions")
    out = np.full((len(t), 2), np.nan)
    if len(tt) == 0:
        return out
    t0 = tt[0]  # work relative to the first truth time: epoch ns do not fit a float64 exactly
    rel = (t - t0).astype(float)
    trel = (tt - t0).astype(float)
    inside = (t >= tt[0]) & (t <= tt[-1])
    out[inside, 0] = np.interp(rel[inside], trel, txy[:, 0])
    out[inside, 1] = np.interp(rel[inside], trel, txy[:, 1])
    return out


def error_vs_time(
    t_ns: NDArray[np.int64],
    xy: NDArray[np.float64],
    truth_t_ns: NDArray[np.int64],
    truth_xy: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Section V (Fig. 5, live-map sense): distance to where the person truly was at each estimate's time.

    t_ns: (N,) int64 epoch ns of the estimates.  xy: (N, 2) m GF estimates.
    truth_t_ns: (K,) int64 epoch ns, increasing.  truth_xy: (K, 2) m GF, linearly interpolated.
    Returns (N,) m; NaN outside the truth's time span.
    """
    p = np.asarray(xy, dtype=float).reshape(-1, 2)
    return np.linalg.norm(p - truth_at(t_ns, truth_t_ns, truth_xy), axis=1)


def errors_at_points(
    t_ns: NDArray[np.int64],
    xy: NDArray[np.float64],
    ref_t_ns: NDArray[np.int64],
    ref_xy: NDArray[np.float64],
    max_dt_ns: int,
) -> NDArray[np.float64]:
    """Section V, ISO/IEC 18305 style: error at timed reference points (at stops, at the end).

    For each reference point, the estimate nearest in time (ties: the earlier) within ``max_dt_ns``.
    t_ns: (N,) int64 epoch ns of the estimates.  xy: (N, 2) m GF.  ref_t_ns: (K,) int64 epoch ns.
    ref_xy: (K, 2) m GF.  max_dt_ns: largest |Δt| accepted.
    Returns (K,) m; NaN where no estimate is close enough in time.
    """
    t = np.asarray(t_ns, dtype=np.int64).reshape(-1)
    p = np.asarray(xy, dtype=float).reshape(-1, 2)
    rt = np.asarray(ref_t_ns, dtype=np.int64).reshape(-1)
    rp = np.asarray(ref_xy, dtype=float).reshape(-1, 2)
    if len(t) != len(p) or len(rt) != len(rp):
        raise ValueError("times and positions must have the same length")
    out = np.full(len(rt), np.nan)
    if len(t) == 0:
        return out
    order = np.argsort(t, kind="stable")
    ts, ps = t[order], p[order]
    j = np.searchsorted(ts, rt)
    lo = np.clip(j - 1, 0, len(ts) - 1)
    hi = np.clip(j, 0, len(ts) - 1)
    dlo = np.abs(rt - ts[lo])
    dhi = np.abs(ts[hi] - rt)
    best = np.where(dhi < dlo, hi, lo)
    dt = np.minimum(dlo, dhi)
    ok = dt <= max_dt_ns
    out[ok] = np.linalg.norm(ps[best[ok]] - rp[ok], axis=1)
    return out


def heading_error(est: NDArray[np.float64], truth: NDArray[np.float64]) -> NDArray[np.float64]:
    """Wrapped heading difference est − truth, rad in [−π, π). est, truth: (N,) rad."""
    d = np.asarray(est, dtype=float) - np.asarray(truth, dtype=float)
    return (d + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class Confusion:
    """Table I–II: confusion counts and the figures derived from them (NaN where undefined)."""

    tp: int
    fp: int
    tn: int
    fn: int

    @staticmethod
    def _ratio(num: int, den: int) -> float:
        return num / den if den > 0 else float("nan")

    @property
    def n(self) -> int:
        return self.tp + self.fp + self.tn + self.fn

    @property
    def accuracy(self) -> float:
        """(TP + TN) / all."""
        return self._ratio(self.tp + self.tn, self.n)

    @property
    def sensitivity(self) -> float:
        """TP / (TP + FN), the recall of the positive class."""
        return self._ratio(self.tp, self.tp + self.fn)

    @property
    def specificity(self) -> float:
        """TN / (TN + FP)."""
        return self._ratio(self.tn, self.tn + self.fp)

    @property
    def ppv(self) -> float:
        """TP / (TP + FP), positive predictive value."""
        return self._ratio(self.tp, self.tp + self.fp)

    @property
    def npv(self) -> float:
        """TN / (TN + FN), negative predictive value."""
        return self._ratio(self.tn, self.tn + self.fn)

    def as_dict(self) -> dict[str, float | int]:
        """Counts and figures as a plain dict (JSON-ready)."""
        return {
            "tp": self.tp,
            "fp": self.fp,
            "tn": self.tn,
            "fn": self.fn,
            "accuracy": self.accuracy,
            "sensitivity": self.sensitivity,
            "specificity": self.specificity,
            "ppv": self.ppv,
            "npv": self.npv,
        }


def activity_confusion(
    pred_labels: Sequence[str] | NDArray[np.str_],
    true_labels: Sequence[str] | NDArray[np.str_],
    positive: str = "motion",
    ignore: Sequence[str] = ("unknown",),
) -> Confusion:
    """Section V, Tables I–II: sample-wise confusion of an activity detector (positive = motion).

    pred_labels, true_labels: (N,) labels on a common time base (see :func:`labels_at`). A sample is
    positive when its label equals ``positive`` and negative otherwise; samples where either label is
    in ``ignore`` are not counted.
    """
    pred = np.asarray(pred_labels, dtype=object).reshape(-1)
    true = np.asarray(true_labels, dtype=object).reshape(-1)
    if len(pred) != len(true):
        raise ValueError(f"{len(pred)} predicted labels but {len(true)} true labels")
    ign = set(ignore)
    use = np.array([p not in ign and t not in ign for p, t in zip(pred, true, strict=True)], dtype=bool)
    pp = np.array([p == positive for p in pred[use]], dtype=bool)
    tp_ = np.array([t == positive for t in true[use]], dtype=bool)
    return Confusion(
        tp=int(np.sum(pp & tp_)),
        fp=int(np.sum(pp & ~tp_)),
        tn=int(np.sum(~pp & ~tp_)),
        fn=int(np.sum(~pp & tp_)),
    )


def labels_at(
    t_ns: NDArray[np.int64],
    event_t_ns: NDArray[np.int64],
    event_labels: Sequence[str],
    initial: str = "unknown",
) -> NDArray[np.object_]:
    """Per-sample labels from label-change events (e.g. the tracker's 'activity' events).

    A sample takes the label of the latest event at or before its time; before the first event,
    ``initial``. t_ns: (N,) int64 epoch ns.  event_t_ns: (K,) int64 epoch ns (sorted stably if not).
    event_labels: (K,) labels. Returns (N,) object array of labels.
    """
    t = np.asarray(t_ns, dtype=np.int64).reshape(-1)
    et = np.asarray(event_t_ns, dtype=np.int64).reshape(-1)
    lab = np.asarray(list(event_labels), dtype=object).reshape(-1)
    if len(et) != len(lab):
        raise ValueError(f"{len(et)} event times but {len(lab)} labels")
    order = np.argsort(et, kind="stable")
    et, lab = et[order], lab[order]
    idx = np.searchsorted(et, t, side="right") - 1
    out = np.full(len(t), initial, dtype=object)
    has = idx >= 0
    out[has] = lab[idx[has]]
    return out


def step_count_error(detected: int, truth: int) -> float:
    """Relative, signed step-count error (detected − truth) / truth; NaN when truth is 0."""
    if truth == 0:
        return float("nan")
    return (detected - truth) / truth


def mean_abs_step_count_error(detected: Sequence[int], truth: Sequence[int]) -> float:
    """Mean of |step_count_error| over several recordings (e.g. the six Oxford files); NaN if none."""
    if len(detected) != len(truth):
        raise ValueError(f"{len(detected)} detected counts but {len(truth)} true counts")
    errs = [abs(step_count_error(d, t)) for d, t in zip(detected, truth, strict=True)]
    errs = [e for e in errs if np.isfinite(e)]
    return float(np.mean(errs)) if errs else float("nan")
