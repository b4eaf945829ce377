"""The Rauch–Tung–Striebel pass of tracker/smoother.py: exact on a linear-Gaussian chain (the batch
least-squares solution), and on the tracker, the smoothed track nearer the walk than the causal one,
the causal one unchanged by the log."""

from __future__ import annotations

import numpy as np
import pytest

from loggers import sim
from server.cli.bench_scenarios import make_scenario
from tracker.feeding import feed_offline
from tracker.person import PersonTracker
from tracker.smoother import SMOOTHED, SmootherLog, rts, shape_unknown_heading
from tracker.types import ImuChunk


def _chain(seed: int, m: int = 25):
    """A linear-Gaussian chain with Eq. 8's Jacobians: x_k+1 = F_k x_k + u_k + w, F_k = I with the
    position coupled to θ by (−Δy, Δx); a position fix at every other node. Returns the forward
    filter's log, its final state, and the batch least-squares smoothed states."""
    rng = np.random.default_rng(seed)
    m0, P0 = np.array([0.0, 0.0, 0.2]), np.diag([4.0, 4.0, 0.3])
    H, R = np.eye(3)[:2], np.diag([0.5, 0.7])
    Fs, us, Qs, zs = [], [], [], {}
    for k in range(m):
        c = rng.normal(0, 0.7, 2) if k % 3 else None
        F = np.eye(3)
        if c is not None:
            F[0, 2], F[1, 2] = -c[1], c[0]
        A = rng.normal(0, 0.15, (3, 3))
        Fs.append((F, c))
        us.append(rng.normal(0, [0.5, 0.5, 0.05]))  # θ's differences stay within ±π (wrapped)
        Qs.append(A @ A.T + 0.01 * np.eye(3))
    for k in range(0, m + 1, 2):
        zs[k] = rng.normal(0, 2.0, 2)
    # Forward Kalman filter, logged.
    log = SmootherLog()
    x, P = m0.copy(), P0.copy()
    for k in range(m + 1):
        if k in zs:
            S = H @ P @ H.T + R
            K = P @ H.T @ np.linalg.inv(S)
            x = x + K @ (zs[k] - H @ x)
            P = (np.eye(3) - K @ H) @ P
        if k == m:
            break
        F, c = Fs[k]
        xa, Pa = F @ x + us[k], F @ P @ F.T + Qs[k]
        log.before_x.append(x.copy())
        log.before_P.append(P.copy())
        log.after_x.append(xa)
        log.after_P.append(Pa)
        log.coupling.append(None if c is None else (float(c[0]), float(c[1])))
        x, P = xa, Pa
    # Batch: minimise the whole quadratic (prior, dynamics, fixes) at once.
    n = 3 * (m + 1)
    A_rows, b_rows = [], []

    def add(W, Jrow, r):
        L = np.linalg.cholesky(np.linalg.inv(W))
        A_rows.append(L.T @ Jrow)
        b_rows.append(L.T @ r)

    J = np.zeros((3, n))
    J[:, :3] = np.eye(3)
    add(P0, J, m0)
    for k in range(m):
        F, _ = Fs[k]
        J = np.zeros((3, n))
        J[:, 3 * (k + 1) : 3 * (k + 2)] = np.eye(3)
        J[:, 3 * k : 3 * k + 3] = -F
        add(Qs[k], J, us[k])
    for k, z in zs.items():
        J = np.zeros((2, n))
        J[:, 3 * k : 3 * k + 3] = H
        add(R, J, z)
    X = np.linalg.lstsq(np.vstack(A_rows), np.concatenate(b_rows), rcond=None)[0]
    return log, x, P, X.reshape(m + 1, 3)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rts_equals_the_batch_least_squares_solution_of_a_linear_gaussian_chain(seed):
    log, x, P, batch = _chain(seed)
    xs, Ps = rts(log.before_x, log.before_P, log.after_x, log.after_P, log.coupling, x, P)
    xs = np.array(xs)
    np.testing.assert_allclose(xs[:, :2], batch[:, :2], atol=1e-8)
    dtheta = (xs[:, 2] - batch[:, 2] + np.pi) % (2 * np.pi) - np.pi  # θ comes back wrapped
    np.testing.assert_allclose(dtheta, 0.0, atol=1e-8)
    for k in range(len(xs)):  # smoothing never adds uncertainty
        assert np.trace(Ps[k]) <= np.trace(log.before_P[k] if k < len(log.before_P) else P) + 1e-12


def test_a_prior_that_cannot_be_inverted_passes_nothing_back():
    x0, P0 = np.array([1.0, 2.0, 0.1]), np.diag([0.5, 0.5, 0.1])
    singular = np.zeros((3, 3))
    xs, _ = rts([x0], [P0], [x0 + 1], [singular], [None], np.array([9.0, 9.0, 0.0]), np.eye(3))
    np.testing.assert_array_equal(xs[0], x0)


def _tracked(name: str, smooth: bool):
    rec = sim.simulate(make_scenario(name, 0), 0)
    tr = PersonTracker(site=rec.site, smooth=smooth)
    imu = [c for c in rec.stream(1.0, fixes=False, ranges=False) if isinstance(c, ImuChunk)]
    out = feed_offline(tr, imu, rec.fixes, None, 0)
    return rec, tr, out


def _errors(rec, poses):
    t = np.array([p.t_ns for p in poses])
    tx, ty = np.interp(t, rec.truth.t_ns, rec.truth.x), np.interp(t, rec.truth.t_ns, rec.truth.y)
    return np.hypot(np.array([p.x for p in poses]) - tx, np.array([p.y for p in poses]) - ty)


@pytest.fixture(scope="module")
def sparse_walk():
    return _tracked("handheld_sparse", smooth=True)


def test_the_smoothed_track_is_nearer_the_walk_than_the_causal_one(sparse_walk):
    rec, tr, out = sparse_walk
    fused = out.by_source("fused")
    smoothed = tr.smoothed()
    assert {p.source for p in smoothed} == {SMOOTHED}
    assert [p.t_ns for p in smoothed] == [p.t_ns for p in fused]
    e_f, e_s = _errors(rec, fused), _errors(rec, smoothed)
    # handheld_sparse (a hand-held phone, fixes 1 Hz with 1 m of noise): 0.91 → 0.65 m.
    assert e_s.mean() < 0.85 * e_f.mean()
    assert np.percentile(e_s, 95) < np.percentile(e_f, 95)


def test_the_log_does_not_change_the_causal_track(sparse_walk):
    _, _, logged = sparse_walk
    _, _, plain = _tracked("handheld_sparse", smooth=False)
    assert [repr((p.t_ns, p.x, p.y, p.heading)) for p in logged.poses] == [
        repr((p.t_ns, p.x, p.y, p.heading)) for p in plain.poses
    ]


def test_smoothed_needs_a_tracker_made_to_smooth():
    with pytest.raises(ValueError, match="smooth=True"):
        PersonTracker().smoothed()


def _unknown_heading_log(headings, ds=0.7):
    """A log of steps walked with the heading unknown (the position diffused, θ turned by the
    gyroscope), from the origin, the walker's true headings per step; a fix placed the last node.
    Returns the log and the true positions of the nodes."""
    log = SmootherLog()
    true = [np.zeros(2)]
    x = np.array([0.0, 0.0, headings[0]])
    for k, th in enumerate(headings):
        nxt = headings[k + 1] if k + 1 < len(headings) else th
        after = np.array([x[0], x[1], nxt])
        P = np.diag([1.0, 1.0, 0.01])
        log.predicted(x, P, after, P, False, ds)
        true.append(true[-1] + ds * np.array([np.cos(0.5 * (th + nxt)), np.sin(0.5 * (th + nxt))]))
        x = after
    return log, np.array(true)


def test_a_stretch_walked_with_the_heading_unknown_follows_the_pdr_between_its_fixes():
    # ten steps east, then ten north: the fixes at the two ends only
    headings = [0.0] * 10 + [np.pi / 2] * 10
    log, true = _unknown_heading_log(headings)
    n = len(true)
    xs = [np.array([true[0][0], true[0][1], headings[0]])]
    xs += [np.array([np.nan, np.nan, headings[min(k, len(headings) - 1)]]) for k in range(1, n - 1)]
    xs.append(np.array([true[-1][0], true[-1][1], headings[-1]]))
    Ps = [np.diag([0.1, 0.1, 0.01])] * n
    moved = shape_unknown_heading(xs, Ps, log, max_sigma=0.3)
    assert moved == set(range(1, n - 1))
    got = np.array([x[:2] for x in xs])
    np.testing.assert_allclose(got, true, atol=1e-9)  # round the corner, not across the diagonal
    across = true[0] + 0.5 * (true[-1] - true[0])  # where interpolating the two fixes puts node 10
    assert np.hypot(*(true[10] - across)) > 4.0


def test_a_heading_the_smoother_does_not_know_leaves_the_stretch_alone():
    log, true = _unknown_heading_log([0.0] * 6)
    xs = [np.array([k * 0.5, 0.0, 0.0]) for k in range(len(true))]
    before = [x.copy() for x in xs]
    Ps = [np.diag([0.1, 0.1, 1.0])] * len(true)  # σ_θ 1 rad
    assert shape_unknown_heading(xs, Ps, log, max_sigma=0.3) == set()
    np.testing.assert_array_equal(np.array(xs), np.array(before))


def test_sparse_fixes_smoothed_walk_the_pdr_before_the_first_heading():
    """paper_loop with a fix every 10 s from the true path: the stretch before the heading is
    known walks the PDR's shape instead of cutting between the fixes."""
    rec = sim.simulate(make_scenario("paper_loop", 0), 0)
    t = np.arange(rec.truth.t_ns[0], rec.truth.t_ns[-1], 10 * 1_000_000_000)
    rng = np.random.default_rng(0)
    from tracker.types import UwbFixes

    fixes = UwbFixes(
        t,
        np.interp(t, rec.truth.t_ns, rec.truth.x) + rng.normal(0, 0.3, len(t)),
        np.interp(t, rec.truth.t_ns, rec.truth.y) + rng.normal(0, 0.3, len(t)),
        np.zeros(len(t)),
        np.full(len(t), np.nan),
    )
    imu = [c for c in rec.stream(1.0, fixes=False, ranges=False) if isinstance(c, ImuChunk)]
    tr = PersonTracker(site=rec.site, smooth=True)
    out = feed_offline(tr, imu, fixes, None, 0)
    fused = out.by_source("fused")
    smoothed = tr.smoothed()
    unknown = np.array([np.isnan(p.heading) for p in fused])
    assert unknown.sum() > 5
    e_f, e_s = _errors(rec, fused), _errors(rec, smoothed)
    assert e_s[unknown].mean() < 0.6 * e_f[unknown].mean()
    assert e_s.mean() < e_f.mean()
