"""UWB: multilateration, range and fix models for the EKF, body shadowing, anchor self-calibration.

Section IV.C of the paper: a blinker on the person's belt ranges to anchors on the perimeter; a
multilateration turns ≥ 3 ranges into a 2-D position (known anchor and tag heights); the anchors
calibrate themselves from inter-anchor ranges into the global frame (GF): anchor 1 at the origin, the
x axis toward anchor 2, y so that the frame is Cartesian with the other anchors on the positive side.

The blinker sits on the back of the belt: ``lever_arm_m`` behind the body centre along the heading θ,
so blinker = body − L·[cos θ, sin θ]. The EKF state [x, y, θ] is the body centre (what is scored).

Pure: numpy and scipy only, no I/O, no clock, no global random state.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tracker.types import Anchor, Site, UwbFixes

#: Fewest anchors for a 2-D fix with known heights (Section IV.C).
MIN_ANCHORS = 3
#: Floor on the per-range standard deviation used for a fix's covariance (m): even a perfect fit of
#: three ranges (zero residuals, one degree of freedom) does not mean a perfect position; ~DW1000 noise.
DEFAULT_MIN_SIGMA_M = 0.05
#: Anchors fitted to fewer than this distance apart are considered coincident (m).
_EPS_M = 1e-9


# ---------------------------------------------------------------------------------------------------
# Multilateration
# ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class MultilaterationResult:
    """A 2-D position from ranges (Section IV.C).

    xy: (2,) m, GF, the blinker.  cov: (2, 2) m², from (JᵀJ)⁻¹ times the residual variance (floored).
    residuals: (M,) m, predicted − measured range for every anchor used.  rms: m.
    n_anchors: anchors used.  ok: least squares converged and the geometry determines the position.
    """

    xy: NDArray[np.float64]
    cov: NDArray[np.float64]
    residuals: NDArray[np.float64]
    rms: float
    n_anchors: int
    ok: bool


def linearized_position(
    anchors: NDArray[np.float64], ranges: NDArray[np.float64], tag_z: float
) -> NDArray[np.float64] | None:
    """Section IV.C: closed-form 2-D position from ranges by differencing the squared range equations.

    |p − a_i|² = ρ_i² with ρ_i² = r_i² − (z_i − tag_z)²; subtracting the mean equation removes |p|²:
    −2 (a_i − ā)ᵀ p = ρ_i² − mean(ρ²) − (|a_i|² − mean|a|²), solved by least squares.

    anchors: (M, 3) m, GF.  ranges: (M,) m, 3-D blinker–anchor ranges.  tag_z: m, blinker height.
    Returns (2,) m, or None when the anchors are collinear (rank < 2).
    """
    a = np.asarray(anchors, dtype=float)
    r = np.asarray(ranges, dtype=float)
    rho2 = r**2 - (a[:, 2] - tag_z) ** 2
    axy = a[:, :2]
    n2 = np.sum(axy**2, axis=1)
    lhs = -2.0 * (axy - axy.mean(axis=0))
    rhs = (rho2 - rho2.mean()) - (n2 - n2.mean())
    sol, _, rank, _ = np.linalg.lstsq(lhs, rhs, rcond=None)
    if rank < 2:
        return None
    return sol


def multilaterate(
    anchors: NDArray[np.float64],
    ranges: NDArray[np.float64],
    tag_z: float,
    x0: NDArray[np.float64] | None = None,
    loss: str = "soft_l1",
    f_scale: float = 0.3,
    min_sigma_m: float = DEFAULT_MIN_SIGMA_M,
    refine_loss: str | None = "cauchy",
) -> MultilaterationResult | None:
    """Section IV.C: robust 2-D multilateration of the blinker from ≥ 3 ranges.

    Minimises Σ ρ(r̂_i(p) − r_i) with r̂_i(p) = sqrt(|p − a_i,xy|² + (z_i − tag_z)²) by
    ``scipy.optimize.least_squares`` with a robust loss (soft-L1 by default: an NLOS range, always
    too long, pulls far less than in plain least squares).

    anchors: (M, 3) m, GF anchor positions.  ranges: (M,) m, measured ranges (non-finite ones dropped).
    tag_z: m, blinker height above the GF floor.  x0: (2,) m initial guess, or None for the closed-form
    :func:`linearized_position`.  loss, f_scale: least_squares' robust loss and its scale (m).
    min_sigma_m: floor of the range standard deviation used in the covariance.
    refine_loss: a second, more strongly redescending loss (same f_scale) started from the first
        solution, which then sits close enough for its non-convexity not to matter; with one NLOS
        range in six it cuts the pull of the outlier about threefold against soft-L1 alone.
        None skips it.
    Returns None with fewer than 3 usable ranges or anchors that do not span the plane.
    """
    a = np.asarray(anchors, dtype=float).reshape(-1, 3)
    r = np.asarray(ranges, dtype=float).reshape(-1)
    if len(a) != len(r):
        raise ValueError(f"{len(a)} anchors but {len(r)} ranges")
    use = np.isfinite(r) & np.all(np.isfinite(a), axis=1) & (r >= 0)
    a, r = a[use], r[use]
    m = len(r)
    if m < MIN_ANCHORS:
        return None
    start = linearized_position(a, r, tag_z) if x0 is None else np.asarray(x0, dtype=float)
    if start is None or not np.all(np.isfinite(start)):
        return None
    axy = a[:, :2]
    dz2 = (a[:, 2] - tag_z) ** 2

    def fun(p: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.sqrt(np.sum((p - axy) ** 2, axis=1) + dz2) - r

    def jac(p: NDArray[np.float64]) -> NDArray[np.float64]:
        d = p - axy
        rh = np.maximum(np.sqrt(np.sum(d**2, axis=1) + dz2), _EPS_M)
        return d / rh[:, None]

    # Imported here, not with the module: ~0.3 s that tracking with master fixes never needs.
    from scipy.optimize import least_squares

    sol = least_squares(fun, start, jac=jac, loss=loss, f_scale=f_scale, method="trf")
    if refine_loss is not None and sol.success and m > MIN_ANCHORS:
        sol = least_squares(fun, sol.x, jac=jac, loss=refine_loss, f_scale=f_scale, method="trf")
    p = sol.x
    res = fun(p)
    j = jac(p)
    rms = float(np.sqrt(np.mean(res**2)))
    dof = m - 2
    sigma2 = max(float(np.sum(res**2)) / dof if dof > 0 else 0.0, min_sigma_m**2)
    jtj = j.T @ j
    sv = np.linalg.svd(jtj, compute_uv=False)
    rank_ok = sv[-1] > 1e-9 * max(sv[0], 1e-300)
    cov = sigma2 * np.linalg.inv(jtj) if rank_ok else np.full((2, 2), np.inf)
    ok = bool(sol.success and rank_ok and np.all(np.isfinite(p)))
    return MultilaterationResult(xy=p, cov=cov, residuals=res, rms=rms, n_anchors=m, ok=ok)


@dataclass(frozen=True, eq=False)
class EpochFixes:
    """UWB-only fixes multilaterated from raw ranges, one per epoch (Section IV.C).

    t_ns: (N,) int64, mean time of the epoch's ranges (UWB master clock).  x, y: (N,) m, GF blinker.
    cov: (N, 2, 2) m².  rms: (N,) m range residual rms.  n_anchors: (N,) int.
    Only epochs with a usable fix (``ok``) are kept.
    """

    t_ns: NDArray[np.int64]
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    cov: NDArray[np.float64]
    rms: NDArray[np.float64]
    n_anchors: NDArray[np.int64]

    def __len__(self) -> int:
        return len(self.t_ns)

    def to_fixes(self) -> UwbFixes:
        """As :class:`tracker.types.UwbFixes` (z and quality unknown: NaN)."""
        return UwbFixes(t_ns=self.t_ns, x=self.x, y=self.y)


def multilaterate_epochs(
    t_ns: NDArray[np.int64],
    anchor_ids: Sequence[str],
    ranges: NDArray[np.float64],
    anchors: dict[str, NDArray[np.float64]],
    tag_z: float,
    window_ns: int,
    loss: str = "soft_l1",
    f_scale: float = 0.3,
) -> EpochFixes:
    """Section IV.C: a UWB-only track from raw ranges, one multilateration per epoch.

    An epoch starts at a range and takes every following range stamped within ``window_ns`` of its
    first one (ranges with the same timestamp are always one epoch). An anchor ranged twice in an
    epoch contributes the median of its ranges. Ranges from anchors not in ``anchors`` are ignored.
    A fix is stamped with the mean time of the ranges it used.

    t_ns: (N,) int64 epoch ns (UWB master clock), in time order (sorted stably if not).
    anchor_ids: (N,) anchor id of each range.  ranges: (N,) m.
    anchors: anchor id -> (3,) m GF position (e.g. ``Site.anchor_xyz()``).  tag_z: m, blinker height.
    window_ns: epoch window (e.g. half the UWB period).
    """
    t = np.asarray(t_ns, dtype=np.int64).reshape(-1)
    r = np.asarray(ranges, dtype=float).reshape(-1)
    ids = [str(s) for s in anchor_ids]
    if not (len(t) == len(r) == len(ids)):
        raise ValueError("t_ns, anchor_ids and ranges must have the same length")
    order = np.argsort(t, kind="stable")
    t, r, ids = t[order], r[order], [ids[i] for i in order]
    out_t: list[int] = []
    out_xy: list[NDArray[np.float64]] = []
    out_cov: list[NDArray[np.float64]] = []
    out_rms: list[float] = []
    out_n: list[int] = []
    i = 0
    n = len(t)
    while i < n:
        j = int(np.searchsorted(t, t[i] + window_ns, side="right"))
        j = max(j, i + 1)
        per: dict[str, list[float]] = {}
        used: list[int] = []
        for k in range(i, j):
            if ids[k] in anchors and np.isfinite(r[k]):
                per.setdefault(ids[k], []).append(float(r[k]))
                used.append(k)
        if len(per) >= MIN_ANCHORS:
            keys = sorted(per)
            a = np.array([np.asarray(anchors[k], dtype=float) for k in keys])
            rr = np.array([float(np.median(per[k])) for k in keys])
            res = multilaterate(a, rr, tag_z, loss=loss, f_scale=f_scale)
            if res is not None and res.ok:
                t0 = int(t[used[0]])
                out_t.append(t0 + int(round(float(np.mean(t[used] - t0)))))
                out_xy.append(res.xy)
                out_cov.append(res.cov)
                out_rms.append(res.rms)
                out_n.append(res.n_anchors)
        i = j
    xy = np.array(out_xy).reshape(-1, 2)
    return EpochFixes(
        t_ns=np.array(out_t, dtype=np.int64),
        x=xy[:, 0].copy(),
        y=xy[:, 1].copy(),
        cov=np.array(out_cov).reshape(-1, 2, 2),
        rms=np.array(out_rms, dtype=float),
        n_anchors=np.array(out_n, dtype=np.int64),
    )


# ---------------------------------------------------------------------------------------------------
# Measurement models for the EKF
# ---------------------------------------------------------------------------------------------------


def blinker_xy(state: NDArray[np.float64], lever_arm_m: float) -> NDArray[np.float64]:
    """Section IV.C (belt-worn blinker): blinker = body − L [cos θ, sin θ].

    state: (3,) [x m, y m, θ rad], GF body centre and heading.  lever_arm_m: L, m behind the centre.
    Returns (2,) m, GF.
    """
    x, y, th = (float(v) for v in state)
    return np.array([x - lever_arm_m * np.cos(th), y - lever_arm_m * np.sin(th)])


def range_model(
    xy_body: NDArray[np.float64],
    heading: float,
    anchor: NDArray[np.float64],
    tag_z: float,
    lever_arm_m: float,
) -> tuple[float, NDArray[np.float64]]:
    """Section IV.C, scalar range update: predicted blinker–anchor range and its Jacobian.

    r̂ = sqrt(|b − a_xy|² + (tag_z − a_z)²), b = body − L [cos θ, sin θ];
    ∂r̂/∂[x, y] = (b − a_xy)ᵀ / r̂,  ∂r̂/∂θ = (b − a_xy) · L [sin θ, −cos θ] / r̂.

    xy_body: (2,) m GF body centre.  heading: θ rad, CCW from GF +x.  anchor: (3,) m GF.
    tag_z: m, blinker height.  lever_arm_m: L, m (blinker behind the body centre).
    Returns (predicted range m, (3,) Jacobian wrt [x, y, θ]).
    """
    ax, ay, az = (float(v) for v in anchor)
    c, s = np.cos(heading), np.sin(heading)
    bx = float(xy_body[0]) - lever_arm_m * c
    by = float(xy_body[1]) - lever_arm_m * s
    dx, dy, dz = bx - ax, by - ay, tag_z - az
    r = float(np.sqrt(dx * dx + dy * dy + dz * dz))
    rr = max(r, _EPS_M)
    jac = np.array([dx / rr, dy / rr, (dx * lever_arm_m * s - dy * lever_arm_m * c) / rr])
    return r, jac


def fix_model(
    state: NDArray[np.float64], lever_arm_m: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Eq. 11–12 with the lever arm: predicted blinker position of a UWB fix and its Jacobian.

    h(x) = [x − L cos θ, y − L sin θ];  H = [[1, 0, L sin θ], [0, 1, −L cos θ]].
    state: (3,) [x m, y m, θ rad] GF body centre.  lever_arm_m: L, m.
    Returns ((2,) m GF, (2, 3) H).
    """
    th = float(state[2])
    h = np.array([[1.0, 0.0, lever_arm_m * np.sin(th)], [0.0, 1.0, -lever_arm_m * np.cos(th)]], dtype=float)
    return blinker_xy(state, lever_arm_m), h


def is_body_shadowed(
    xy_body: NDArray[np.float64],
    heading: float,
    anchor_xy: NDArray[np.float64],
    half_angle_deg: float = 90.0,
) -> bool | NDArray[np.bool_]:
    """Section IV.C (body shadowing): is the anchor in front of the walker?

    The blinker is on the back of the belt, so the body stands between it and any anchor within
    ``half_angle_deg`` of the heading: that range passes through the body and reads long.

    xy_body: (2,) m GF body centre.  heading: θ rad.  anchor_xy: (2,) or (M, 2) m GF (z ignored if
    given as (3,) / (M, 3)).  Returns bool, or (M,) bool for several anchors.
    """
    a = np.asarray(anchor_xy, dtype=float)
    single = a.ndim == 1
    a = a.reshape(-1, a.shape[-1])[:, :2]
    d = a - np.asarray(xy_body, dtype=float)[:2]
    dist = np.linalg.norm(d, axis=1)
    fwd = d @ np.array([np.cos(heading), np.sin(heading)])
    out = fwd > np.cos(np.deg2rad(half_angle_deg)) * dist
    out &= dist > _EPS_M
    return bool(out[0]) if single else out


# ---------------------------------------------------------------------------------------------------
# Anchor self-calibration
# ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class AnchorCalibration:
    """Anchor positions in the GF from inter-anchor ranges (Section IV.C).

    positions: anchor id -> (3,) m [x, y, z], GF (anchor 1 at the origin, x toward anchor 2).
    rms: m, rms of the per-pair residuals.  pair_residuals: (a, b) -> m, fitted 3-D distance minus the
    mean measured range.  order: ids in GF order (the first is anchor 1, the second anchor 2).
    counts: (a, b) -> number of measurements averaged.
    """

    positions: dict[str, NDArray[np.float64]]
    rms: float
    pair_residuals: dict[tuple[str, str], float]
    order: tuple[str, ...]
    counts: dict[tuple[str, str], int]

    def to_site(self, tag_height_m: float = 1.0, name: str = "site") -> Site:
        """A :class:`tracker.types.Site` with these anchors (in ``order``)."""
        anchors = tuple(Anchor(i, *(float(v) for v in self.positions[i])) for i in self.order)
        return Site(anchors=anchors, tag_height_m=tag_height_m, name=name)


def _natural_key(s: str) -> tuple[int, int, str]:
    return (0, int(s), s) if re.fullmatch(r"\d+", s) else (1, 0, s)


def _anchor_order(ids: Iterable[str], order: Sequence[str] | None) -> list[str]:
    all_ids = sorted(set(ids), key=_natural_key)
    if order is None:
        # the paper's labels: anchor "1" is the origin and "2" the x axis whenever they exist
        head = [i for i in ("1", "2") if i in all_ids]
        return head + [i for i in all_ids if i not in head]
    head = [str(o) for o in order]
    unknown = [o for o in head if o not in all_ids]
    if unknown:
        raise ValueError(f"order names anchors with no range: {', '.join(unknown)}")
    if len(set(head)) != len(head):
        raise ValueError("order repeats an anchor")
    return head + [i for i in all_ids if i not in head]


def classical_mds(d: NDArray[np.float64], dim: int = 2) -> NDArray[np.float64]:
    """Classical (Torgerson) MDS: B = −½ J D⁽²⁾ J, X = V_k Λ_k^½ for the k largest eigenvalues.

    d: (n, n) m, symmetric distance matrix (zero diagonal).  Returns (n, dim) m, centred coordinates
    (any rotation/reflection).
    """
    n = len(d)
    j = np.eye(n) - np.ones((n, n)) / n
    b = -0.5 * j @ (d**2) @ j
    lam, vec = np.linalg.eigh((b + b.T) / 2)
    idx = np.argsort(lam)[::-1][:dim]
    return vec[:, idx] * np.sqrt(np.maximum(lam[idx], 0.0))


def _to_paper_frame(xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rigid transform (with reflection if needed): point 0 at the origin, point 1 on +x, majority y > 0."""
    p = xy - xy[0]
    if len(p) > 1:
        ang = np.arctan2(p[1, 1], p[1, 0])
        c, s = np.cos(-ang), np.sin(-ang)
        p = p @ np.array([[c, -s], [s, c]]).T
        p[1, 1] = 0.0
    rest = p[2:, 1]
    if len(rest):
        pos, neg = int(np.sum(rest > 0)), int(np.sum(rest < 0))
        if neg > pos or (neg == pos and rest.sum() < 0):
            p[:, 1] = -p[:, 1]
    return p


def calibrate_anchors(
    ranges: Iterable[tuple[str, str, float]],
    anchor_z: dict[str, float] | float | None = None,
    order: Sequence[str] | None = None,
    loss: str = "soft_l1",
    f_scale: float = 0.1,
) -> AnchorCalibration:
    """Section IV.C: anchor self-calibration from inter-anchor ranges, into the paper's GF.

    1. Average repeated measurements of each unordered pair.
    2. Project out the known height differences: d_h² = r² − (z_a − z_b)².
    3. Classical MDS on the horizontal distances (missing pairs filled by shortest paths through the
       range graph, only as a starting point).
    4. Least-squares refinement (``scipy.optimize.least_squares``, robust loss) of the measured pairs
       only, 3-D distances, in the gauge anchor 1 = (0, 0), anchor 2 = (x₂, 0).
    5. Reflect if needed so that most other anchors have y > 0.

    ranges: (a, b, range_m) triples, m; repeats allowed, a == b and non-finite ranges are errors.
    anchor_z: known heights (m): one per anchor (dict), one for all (float), or None (all 0).
    order: GF order of ids: the first is anchor 1 (origin), the second anchor 2 (x axis); default
        natural sort of the ids (so "1", "2", ... "10").  loss, f_scale: robust loss and its scale (m).
    Raises ValueError when there are fewer than 2 anchors, the range graph is disconnected, or the
    measured pairs do not fix the geometry (not rigid).
    """
    sums: dict[tuple[str, str], float] = {}
    counts: dict[tuple[str, str], int] = {}
    for k, item in enumerate(ranges):
        try:
            a, b, r = str(item[0]), str(item[1]), float(item[2])
        except (TypeError, ValueError, IndexError) as e:
            raise ValueError(f"range {k}: expected (a, b, range_m), got {item!r}") from e
        if a == b:
            raise ValueError(f"range {k}: anchor {a!r} ranged to itself")
        if not np.isfinite(r) or r <= 0:
            raise ValueError(f"range {k}: range between {a!r} and {b!r} must be a positive number, got {r}")
        key = (a, b) if _natural_key(a) <= _natural_key(b) else (b, a)
        sums[key] = sums.get(key, 0.0) + r
        counts[key] = counts.get(key, 0) + 1
    ids = _anchor_order((i for key in sums for i in key), order)
    n = len(ids)
    if n < 2:
        raise ValueError("anchor self-calibration needs ranges between at least 2 anchors")
    pos = {a: i for i, a in enumerate(ids)}
    if anchor_z is None:
        z = np.zeros(n)
    elif isinstance(anchor_z, dict):
        missing = [a for a in ids if a not in anchor_z]
        if missing:
            raise ValueError(f"anchor_z has no height for anchors {', '.join(missing)}")
        z = np.array([float(anchor_z[a]) for a in ids])
    else:
        z = np.full(n, float(anchor_z))
    pairs = sorted(sums, key=lambda k: (pos[k[0]], pos[k[1]]))
    ia = np.array([pos[a] for a, _ in pairs])
    ib = np.array([pos[b] for _, b in pairs])
    rm = np.array([sums[k] / counts[k] for k in pairs])
    wt = np.sqrt(np.array([counts[k] for k in pairs], dtype=float))
    dz2 = (z[ia] - z[ib]) ** 2
    dh = np.sqrt(np.maximum(rm**2 - dz2, 0.0))

    graph = np.zeros((n, n))
    graph[ia, ib] = graph[ib, ia] = np.maximum(dh, _EPS_M)
    from scipy.optimize import least_squares
    from scipy.sparse.csgraph import connected_components, shortest_path

    ncomp, _ = connected_components(graph > 0, directed=False)
    if ncomp > 1:
        raise ValueError(f"the ranges connect the anchors into {ncomp} separate groups; need one")
    n_free = 2 * n - 3 if n >= 2 else 0
    if len(pairs) < n_free:
        raise ValueError(
            f"{len(pairs)} distinct pairs cannot fix {n} anchors in 2-D (need at least {n_free}); "
            "range more pairs"
        )
    full = shortest_path(graph, directed=False)
    full[ia, ib] = full[ib, ia] = dh
    init = _to_paper_frame(classical_mds(full))

    def unpack(v: NDArray[np.float64]) -> NDArray[np.float64]:
        p = np.zeros((n, 2))
        p[1, 0] = v[0]
        p[2:] = v[1:].reshape(-1, 2)
        return p

    def fun(v: NDArray[np.float64]) -> NDArray[np.float64]:
        p = unpack(v)
        d = np.sqrt(np.sum((p[ia] - p[ib]) ** 2, axis=1) + dz2)
        return wt * (d - rm)

    v0 = np.concatenate([[init[1, 0]], init[2:].reshape(-1)])
    sol = least_squares(fun, v0, loss=loss, f_scale=f_scale, method="trf", x_scale="jac")
    p = unpack(sol.x)
    if len(sol.jac) and np.linalg.matrix_rank(sol.jac, tol=1e-8 * max(np.abs(sol.jac).max(), 1e-300)) < len(
        v0
    ):
        raise ValueError("the measured pairs do not fix the anchor geometry (not rigid); range more pairs")
    if p[1, 0] < 0:  # refinement may push anchor 2 through the origin: keep +x toward it
        p[:, 0] = -p[:, 0]
    p = _to_paper_frame(p)
    d = np.sqrt(np.sum((p[ia] - p[ib]) ** 2, axis=1) + dz2)
    res = d - rm
    positions = {a: np.array([p[i, 0], p[i, 1], z[i]]) for i, a in enumerate(ids)}
    return AnchorCalibration(
        positions=positions,
        rms=float(np.sqrt(np.mean(res**2))),
        pair_residuals={k: float(v) for k, v in zip(pairs, res, strict=True)},
        order=tuple(ids),
        counts=dict(counts),
    )
