"""A fixed-interval smoother of the fused filter: the Rauch–Tung–Striebel pass, for offline tracks.

The paper's filter (Eq. 8–12) is causal: the pose at t uses the data up to t, as a live map must.
A track looked at afterwards (``humantrack track --source smoothed``, an incident's review) can
use the data after t as well. With fixes a second or more apart, the forward filter's pose between
two fixes knows only the last one, and an interpolation of the fixes knows both: the smoother
gives the fused track that knowledge without losing the PDR's shape between them.

The forward filter logs itself (:class:`SmootherLog`): before and after every prediction (Eq. 8,
a step or a share of one, or a diffusion), its state and covariance. Everything the filter does
between two predictions (a fix's correction, Eq. 10; a heading's, Eq. 12; an initialisation, the
guard's re-initialisation) is taken as one measurement at that instant: the smoother needs only
the posterior before each prediction and the prior after it. The prediction's Jacobian F is that
of Eq. 8, ∂(x, y)/∂θ = (−Δy, Δx) for the position's change (Δx, Δy) when the displacement follows
θ (heading known, or the last heading followed after an IMU hole), else the identity (the heading
unknown: a step diffuses the position; a course from the fixes: not θ's). Eq. 8's Jacobians
compose by adding their displacements, so any run of predictions has the same form.

The backward pass (Rauch, Tung and Striebel 1965), from the last node N (the filter's state now):

    C_k = P_k|k F_kᵀ P_k+1|k⁻¹
    x_k|N = x_k|k + C_k (x_k+1|N − x_k+1|k)        (θ's difference wrapped)
    P_k|N = P_k|k + C_k (P_k+1|N − P_k+1|k) C_kᵀ

Each fused pose the filter emitted gets its node's smoothed state (source ``smoothed``; its
heading stays NaN where the filter's was, unless the stretch below gave it).

Where the forward filter walked with the heading unknown (a walk's start, sparse fixes), a step
only diffused the position, and the pass alone would interpolate between the fixes. It does carry
the heading back from where it became known, so those steps are laid out along it between the
fixes that bound them (:func:`shape_unknown_heading`; IPIN dev walks with a fix every 10 s: the
waypoints in such stretches 1.69 → 0.48 m). The live tracker never smooths: the log grows by a
node per prediction, which an offline run can afford and a shift-long live session need not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from tracker.ekf import wrap
from tracker.types import Pose

#: The source name of the smoothed poses.
SMOOTHED = "smoothed"


@dataclass
class SmootherLog:
    """The forward filter's predictions and emitted poses, in order (see the module docstring)."""

    #: Per prediction: the posterior before it (x 3, P 3x3), the prior after it, and the
    #: position's change with the displacement following θ (Δx, Δy m) or None (F = I).
    before_x: list[NDArray[np.float64]] = field(default_factory=list)
    before_P: list[NDArray[np.float64]] = field(default_factory=list)
    after_x: list[NDArray[np.float64]] = field(default_factory=list)
    after_P: list[NDArray[np.float64]] = field(default_factory=list)
    coupling: list[tuple[float, float] | None] = field(default_factory=list)
    #: Per prediction made with the heading unknown (the position diffused instead of moving): the
    #: step's share Δs (m); None for the others.
    diffused: list[float | None] = field(default_factory=list)
    #: The fused poses emitted, each with its node: the number of predictions before it.
    poses: list[tuple[int, Pose]] = field(default_factory=list)

    def predicted(
        self,
        x_before: NDArray[np.float64],
        P_before: NDArray[np.float64],
        x_after: NDArray[np.float64],
        P_after: NDArray[np.float64],
        follows_heading: bool,
        diffused_ds: float | None = None,
    ) -> None:
        """One prediction of the filter: its state before and after (copied), whether the
        displacement followed θ (then F couples the position to θ, Eq. 8), and with the heading
        unknown the step's share Δs (m) that diffused the position instead of moving it."""
        self.before_x.append(np.array(x_before, dtype=float))
        self.before_P.append(np.array(P_before, dtype=float))
        self.after_x.append(np.array(x_after, dtype=float))
        self.after_P.append(np.array(P_after, dtype=float))
        self.coupling.append(
            (float(x_after[0] - x_before[0]), float(x_after[1] - x_before[1])) if follows_heading else None
        )
        self.diffused.append(diffused_ds)

    def emitted(self, pose: Pose) -> None:
        """A fused pose of the filter's current state (at the current node)."""
        self.poses.append((len(self.before_x), pose))

    def smoothed_poses(
        self, x_now: NDArray[np.float64], P_now: NDArray[np.float64], max_heading_sigma: float | None = None
    ) -> list[Pose]:
        """The emitted poses, smoothed over everything logged (the filter's state now: x_now,
        P_now), source :data:`SMOOTHED`, in the order emitted. max_heading_sigma (rad): where the
        forward filter's heading was unknown but the smoothed one is within it, the stretch
        follows the PDR's shape (:func:`shape_unknown_heading`); None: it is left as the pass
        gives it."""
        if not self.poses:
            return []
        xs, Ps = rts(self.before_x, self.before_P, self.after_x, self.after_P, self.coupling, x_now, P_now)
        shaped: set[int] = set()
        if max_heading_sigma is not None:
            shaped = shape_unknown_heading(xs, Ps, self, max_heading_sigma)
        out = []
        for k, p in self.poses:
            x, P = xs[k], Ps[k]
            heading = float(x[2]) if not math.isnan(p.heading) or k in shaped else float("nan")
            out.append(replace(p, source=SMOOTHED, x=float(x[0]), y=float(x[1]), heading=heading, cov=P))
        return out


def _jacobian(coupling: tuple[float, float] | None) -> NDArray[np.float64]:
    """Eq. 8's F for a position change (Δx, Δy) m that followed θ: ∂(x, y)/∂θ = (−Δy, Δx); None: I."""
    F = np.eye(3)
    if coupling is not None:
        F[0, 2], F[1, 2] = -coupling[1], coupling[0]
    return F


def rts(
    before_x: list[NDArray[np.float64]],
    before_P: list[NDArray[np.float64]],
    after_x: list[NDArray[np.float64]],
    after_P: list[NDArray[np.float64]],
    coupling: list[tuple[float, float] | None],
    x_now: NDArray[np.float64],
    P_now: NDArray[np.float64],
) -> tuple[list[NDArray[np.float64]], list[NDArray[np.float64]]]:
    """The Rauch–Tung–Striebel backward pass over M predictions (module docstring): node k's
    posterior is ``before_*[k]`` (k < M) or the state now (k = M), node k+1's prior
    ``after_*[k]``, F_k from ``coupling[k]``. Returns the smoothed (x, P) of nodes 0..M.

    A prior whose covariance cannot be inverted (a filter not yet placed) passes nothing back:
    the smoothed node is the forward one."""
    m = len(before_x)
    xs: list[NDArray[np.float64]] = [np.empty(0)] * (m + 1)
    Ps: list[NDArray[np.float64]] = [np.empty(0)] * (m + 1)
    xs[m], Ps[m] = np.array(x_now, dtype=float), np.array(P_now, dtype=float)
    for k in range(m - 1, -1, -1):
        Pk, Pa = before_P[k], after_P[k]
        F = _jacobian(coupling[k])
        try:
            # C_k = P_k|k F_kᵀ P_k+1|k⁻¹; P_k+1|k symmetric: C_kᵀ = P_k+1|k⁻¹ F_k P_k|k.
            C = np.linalg.solve(Pa, F @ Pk).T
        except np.linalg.LinAlgError:
            xs[k], Ps[k] = before_x[k], Pk
            continue
        dx = xs[k + 1] - after_x[k]  # x_k+1|N − x_k+1|k
        dx[2] = float(wrap(float(dx[2])))
        x = before_x[k] + C @ dx  # x_k|N = x_k|k + C_k (x_k+1|N − x_k+1|k)
        x[2] = float(wrap(float(x[2])))
        P = Pk + C @ (Ps[k + 1] - Pa) @ C.T  # P_k|N = P_k|k + C_k (P_k+1|N − P_k+1|k) C_kᵀ
        xs[k], Ps[k] = x, 0.5 * (P + P.T)  # symmetric in floating point
    return xs, Ps


def shape_unknown_heading(
    xs: list[NDArray[np.float64]], Ps: list[NDArray[np.float64]], log: SmootherLog, max_sigma: float
) -> set[int]:
    """Where the forward filter walked with the heading unknown, the smoothed track follows the
    PDR's shape (mutates ``xs``; returns the nodes it moved).

    With the heading unknown a step only diffuses the position (F = I): the pass interpolates the
    positions between the fixes, and walks no shape. But it carries the heading back from where it
    became known (θ turns by the gyroscope's Δθ in both modes, and P_θθ ≈ P_θθ of the next node, so
    C_θθ ≈ 1): each such step's direction is then φ_k = θ_k|N + Δθ_k/2 (Eq. 8's mid-step heading).
    Between two nodes whose positions the fixes set (an update moved the filter: the posterior
    differs from the prior; or the stretch's ends) the steps are laid out along φ_k from the first,
    and the misclosure with the second is shared out along the path (a bridge):

        x_m = x_a + Σ_{k<m} Δs_k (cos φ_k, sin φ_k) + (s_m / s_b) · (x_b − x_a − D)

    s_m: the path length from a to m, D: the whole displacement a→b. Only where the smoothed
    heading's σ is within ``max_sigma`` (rad) along the whole stretch between the two."""
    m = len(log.diffused)
    shaped: set[int] = set()
    k = 0
    while k < m:
        if log.diffused[k] is None:
            k += 1
            continue
        j = k
        while j < m and log.diffused[j] is not None:
            j += 1
        # predictions k..j-1 diffused: nodes k..j; anchors where a fix moved the filter
        anchors = [k] + [n for n in range(k + 1, j) if _updated(log, n)] + [j]
        for a, b in zip(anchors[:-1], anchors[1:], strict=True):
            if b - a < 2 or any(Ps[n][2, 2] > max_sigma * max_sigma for n in range(a, b)):
                continue
            steps = []
            for n in range(a, b):
                ds = float(log.diffused[n] or 0.0)
                dth = float(wrap(float(log.after_x[n][2] - log.before_x[n][2])))
                phi = float(xs[n][2]) + 0.5 * dth
                steps.append((ds * math.cos(phi), ds * math.sin(phi), ds))
            length = sum(d for _, _, d in steps)
            if length <= 0.0:
                continue
            dx = float(xs[b][0] - xs[a][0]) - sum(v[0] for v in steps)  # x_b − x_a − D
            dy = float(xs[b][1] - xs[a][1]) - sum(v[1] for v in steps)
            px, py, walked = float(xs[a][0]), float(xs[a][1]), 0.0
            for n in range(a + 1, b):
                sx, sy, ds = steps[n - a - 1]
                px, py, walked = px + sx, py + sy, walked + ds
                w = walked / length
                xs[n] = np.array([px + w * dx, py + w * dy, xs[n][2]])
                shaped.add(n)
        k = j
    return shaped


def _updated(log: SmootherLog, n: int) -> bool:
    """Whether something between predictions n−1 and n moved the position (a fix's update)."""
    a, b = log.after_x[n - 1], log.before_x[n]
    return bool(a[0] != b[0] or a[1] != b[1])


__all__ = ["SMOOTHED", "SmootherLog", "rts", "shape_unknown_heading"]
