"""EKF (Eq. 8-12): known answers, Joseph form, gating."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tracker import ekf


def test_predict_matches_a_hand_computed_step():
    x = np.array([1.0, 2.0, 0.0])
    P = np.diag([0.1, 0.1, 0.01])
    xn, Pn = ekf.predict(x, P, ds=0.7, dtheta=math.pi / 2, sigma_ds=0.0, sigma_dtheta=0.0)
    th = math.pi / 4  # mid-step heading
    assert np.allclose(xn, [1.0 + 0.7 * math.cos(th), 2.0 + 0.7 * math.sin(th), math.pi / 2])
    J = np.array([[1, 0, -0.7 * math.sin(th)], [0, 1, 0.7 * math.cos(th)], [0, 0, 1]])
    assert np.allclose(Pn, J @ P @ J.T)


def test_straight_step_with_zero_turn_is_the_papers_eq_8():
    x = np.array([0.0, 0.0, 0.3])
    xn, _ = ekf.predict(x, np.eye(3) * 0.01, 0.5, 0.0, 0.05, 0.01)
    assert np.allclose(xn[:2], [0.5 * math.cos(0.3), 0.5 * math.sin(0.3)])


def test_heading_update_wraps_the_residual():
    x = np.array([0.0, 0.0, math.pi - 0.05])
    P = np.diag([1.0, 1.0, 0.1])
    z = -math.pi + 0.05  # 0.1 rad away across the ±π seam
    res = np.array([ekf.wrap(z - x[2])])
    u = ekf.update(x, P, res, np.array([[0.0, 0.0, 1.0]]), np.array([[0.1]]))
    assert u.accepted
    assert abs(ekf.wrap(u.x[2] - (math.pi - 0.0))) < 0.051
    assert abs(res[0] - 0.1) < 1e-12


def test_a_five_metre_outlier_is_gated():
    x = np.array([0.0, 0.0, 0.0])
    P = np.diag([0.05, 0.05, 0.01])
    u = ekf.update(x, P, np.array([5.0, 0.0]), np.eye(2, 3), np.eye(2) * 0.09, gate=13.8)
    assert not u.accepted
    assert u.d2 > 13.8
    assert np.array_equal(u.x, x)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-3, 3), min_size=3, max_size=3),
    st.floats(0.01, 2.0),
    st.floats(0.001, 1.0),
    st.floats(0.0, 1.0),
    st.floats(-1.0, 1.0),
)
def test_covariance_stays_symmetric_positive_definite(res3, r_var, p_var, ds, dth):
    x = np.zeros(3)
    P = np.eye(3) * p_var
    for _ in range(20):
        x, P = ekf.predict(x, P, ds, dth, 0.05 * ds, 0.01)
        u = ekf.update(x, P, np.array(res3[:2]), np.eye(2, 3), np.eye(2) * r_var)
        x, P = u.x, u.P
        u = ekf.update(x, P, np.array([res3[2]]), np.array([[0.0, 0.0, 1.0]]), np.array([[r_var]]))
        x, P = u.x, u.P
        assert np.allclose(P, P.T)
        assert np.all(np.linalg.eigvalsh(P) > 0)


def _matrix_update(x, P, res, H, R):
    """The textbook matrix form (filterpy's): S, K by solve, Joseph form, symmetrised."""
    S = H @ P @ H.T + R
    d2 = float(res @ np.linalg.solve(S, res))
    K = np.linalg.solve(S, H @ P).T
    xn = x + K @ res
    xn[2] = ekf.wrap(float(xn[2]))
    IKH = np.eye(3) - K @ H
    Pn = IKH @ P @ IKH.T + K @ R @ K.T
    return xn, 0.5 * (Pn + Pn.T), d2


def test_scalar_one_and_two_dimensional_updates_equal_the_matrix_form():
    rng = np.random.default_rng(7)
    for m in (1, 2):
        for _ in range(200):
            A = rng.normal(size=(3, 3))
            P = A @ A.T + 0.01 * np.eye(3)
            x = rng.normal(size=3)
            H = rng.normal(size=(m, 3))
            B = rng.normal(size=(m, m))
            R = B @ B.T + 0.1 * np.eye(m)
            res = rng.normal(size=m)
            u = ekf.update(x, P, res, H, R)
            xn, Pn, d2 = _matrix_update(x, P, res, H, R)
            assert u.accepted
            assert np.allclose(u.x[:2], xn[:2], rtol=1e-9, atol=1e-9)
            assert abs(ekf.wrap(u.x[2] - xn[2])) < 1e-9
            assert np.allclose(u.P, Pn, rtol=1e-8, atol=1e-10)
            assert math.isclose(u.d2, d2, rel_tol=1e-9)
