"""UWB (Section IV.C): multilateration, EKF measurement models, body shadowing, anchor self-calibration."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tracker.uwb import (
    blinker_xy,
    calibrate_anchors,
    classical_mds,
    fix_model,
    is_body_shadowed,
    linearized_position,
    multilaterate,
    multilaterate_epochs,
    range_model,
)

# Six anchors on the perimeter of a 30 x 16 m area, like the paper's Fig. 6, already in the paper's
# frame: anchor 1 at the origin, anchor 2 on +x, the others at y > 0.
SITE = {
    "1": (0.0, 0.0, 2.5),
    "2": (20.0, 0.0, 2.4),
    "3": (30.0, 8.0, 2.5),
    "4": (25.0, 16.0, 2.6),
    "5": (5.0, 16.0, 2.5),
    "6": (-3.0, 8.0, 2.45),
}
IDS = list(SITE)
ANCHORS = np.array([SITE[i] for i in IDS])
TAG_Z = 1.0


def true_ranges(xy, anchors=ANCHORS, tag_z=TAG_Z):
    return np.linalg.norm(anchors - np.array([xy[0], xy[1], tag_z]), axis=1)


def inter_anchor_ranges(rng=None, noise=0.0, repeats=1, site=SITE, skip=()):
    ids = list(site)
    out = []
    for i, a in enumerate(ids):
        for b in ids[i + 1 :]:
            if (a, b) in skip:
                continue
            d = float(np.linalg.norm(np.subtract(site[a], site[b])))
            for _ in range(repeats):
                out.append((a, b, d + (rng.normal(0, noise) if noise else 0.0)))
    return out


def rot(a):
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


# -- multilateration ---------------------------------------------------------------------------------


@pytest.mark.parametrize("xy", [(10.0, 5.0), (0.5, 0.5), (28.0, 15.0), (-2.0, 8.0), (12.0, 20.0)])
def test_multilateration_is_exact_on_noise_free_ranges(xy):
    res = multilaterate(ANCHORS, true_ranges(xy), TAG_Z)
    assert res is not None and res.ok
    np.testing.assert_allclose(res.xy, xy, atol=1e-6)
    assert res.rms < 1e-6 and res.n_anchors == 6
    assert np.allclose(res.cov, res.cov.T) and np.all(np.linalg.eigvalsh(res.cov) > 0)


def test_linearized_guess_is_exact_on_noise_free_ranges_with_known_heights():
    np.testing.assert_allclose(
        linearized_position(ANCHORS, true_ranges((7.0, 3.0)), TAG_Z), (7.0, 3.0), atol=1e-9
    )


def test_three_anchors_suffice():
    res = multilaterate(ANCHORS[[0, 1, 4]], true_ranges((9.0, 6.0))[[0, 1, 4]], TAG_Z)
    assert res.ok and res.n_anchors == 3
    np.testing.assert_allclose(res.xy, (9.0, 6.0), atol=1e-6)


@pytest.mark.parametrize("bad", range(6))
def test_one_nlos_range_barely_moves_the_robust_fix(bad):
    rng = np.random.default_rng(bad)
    truth = np.array([11.0, 6.0])
    r = true_ranges(truth) + rng.normal(0, 0.05, 6)
    r[bad] += 3.0  # NLOS: always longer
    robust = multilaterate(ANCHORS, r, TAG_Z)
    plain = multilaterate(ANCHORS, r, TAG_Z, loss="linear", refine_loss=None)
    err_robust = np.linalg.norm(robust.xy - truth)
    err_plain = np.linalg.norm(plain.xy - truth)
    assert err_robust < 0.12
    assert err_robust < 0.25 * err_plain
    assert np.argmax(np.abs(robust.residuals)) == bad  # the outlier stands out


def test_covariance_grows_with_range_noise():
    unit = np.random.default_rng(0).normal(0, 1, 6)
    xy = (12.0, 7.0)
    low = multilaterate(
        ANCHORS, true_ranges(xy) + 0.05 * unit, TAG_Z, loss="linear", refine_loss=None, min_sigma_m=0.0
    )
    high = multilaterate(
        ANCHORS, true_ranges(xy) + 0.5 * unit, TAG_Z, loss="linear", refine_loss=None, min_sigma_m=0.0
    )
    assert np.trace(high.cov) == pytest.approx(100 * np.trace(low.cov), rel=0.1)  # σ² scales, J barely
    # the floor: a perfect fit still has a covariance of min_sigma² (JᵀJ)⁻¹
    exact = multilaterate(ANCHORS, true_ranges(xy), TAG_Z, min_sigma_m=0.1)
    assert np.trace(exact.cov) > 0.01 * 2 / 6


def test_too_few_or_unusable_ranges_give_none():
    r = true_ranges((5.0, 5.0))
    assert multilaterate(ANCHORS[:2], r[:2], TAG_Z) is None
    r2 = r.copy()
    r2[2:] = np.nan
    assert multilaterate(ANCHORS, r2, TAG_Z) is None
    collinear = np.array([[0.0, 0, 2], [10, 0, 2], [20, 0, 2]])
    assert multilaterate(collinear, true_ranges((5.0, 5.0), collinear), TAG_Z) is None


def test_epochs_group_ranges_and_give_a_uwb_only_track():
    rng = np.random.default_rng(1)
    path = np.column_stack([np.linspace(2, 18, 20), np.linspace(3, 10, 20)])
    t0 = 1_700_000_000_000_000_000
    t, ids, rr = [], [], []
    for k, p in enumerate(path):
        r = true_ranges(p)
        for j, aid in enumerate(IDS):
            if k == 5 and j >= 2:
                continue  # epoch 5 has only two anchors: no fix
            t.append(t0 + k * 100_000_000 + j * 3_000_000)  # 10 Hz, anchors 3 ms apart
            ids.append(aid)
            rr.append(r[j] + rng.normal(0, 0.02))
    t.append(t0 + 7 * 100_000_000 + 1_000_000)  # an unknown anchor is ignored
    ids.append("99")
    rr.append(1.0)
    fixes = multilaterate_epochs(
        np.array(t), ids, np.array(rr), {k: np.array(v) for k, v in SITE.items()}, TAG_Z, window_ns=50_000_000
    )
    assert len(fixes) == 19
    keep = np.array([k for k in range(20) if k != 5])
    np.testing.assert_array_equal(fixes.t_ns, t0 + keep * 100_000_000 + 7_500_000)
    err = np.hypot(fixes.x - path[keep, 0], fixes.y - path[keep, 1])
    assert err.max() < 0.1
    assert np.all(fixes.n_anchors == 6)
    uf = fixes.to_fixes()
    assert len(uf) == 19 and np.all(np.isnan(uf.quality))


# -- measurement models ------------------------------------------------------------------------------


def numeric_jacobian(f, x, eps=1e-6):
    x = np.asarray(x, dtype=float)
    cols = []
    for k in range(len(x)):
        dx = np.zeros_like(x)
        dx[k] = eps
        cols.append((np.asarray(f(x + dx)) - np.asarray(f(x - dx))) / (2 * eps))
    return np.stack(cols, axis=-1)


@settings(max_examples=60, deadline=None)
@given(
    x=st.floats(-10, 40),
    y=st.floats(-10, 30),
    th=st.floats(-np.pi, np.pi),
    lever=st.floats(0.0, 0.5),
    k=st.integers(0, 5),
)
def test_range_model_jacobian_matches_finite_differences(x, y, th, lever, k):
    state = np.array([x, y, th])
    r, jac = range_model(state[:2], th, ANCHORS[k], TAG_Z, lever)
    num = numeric_jacobian(lambda s: range_model(s[:2], s[2], ANCHORS[k], TAG_Z, lever)[0], state)
    np.testing.assert_allclose(jac, num, atol=1e-6)
    blink = blinker_xy(state, lever)
    assert r == pytest.approx(np.linalg.norm(np.r_[blink, TAG_Z] - ANCHORS[k]), abs=1e-12)


@settings(max_examples=60, deadline=None)
@given(x=st.floats(-50, 50), y=st.floats(-50, 50), th=st.floats(-4, 4), lever=st.floats(0.0, 0.5))
def test_fix_model_jacobian_matches_finite_differences(x, y, th, lever):
    state = np.array([x, y, th])
    h, jac = fix_model(state, lever)
    num = numeric_jacobian(lambda s: fix_model(s, lever)[0], state)
    np.testing.assert_allclose(jac, num, atol=1e-6)
    np.testing.assert_allclose(h, blinker_xy(state, lever))


def test_the_blinker_sits_behind_the_body_centre():
    np.testing.assert_allclose(blinker_xy(np.array([1.0, 2.0, np.pi / 2]), 0.1), (1.0, 1.9), atol=1e-12)
    r, _ = range_model(np.array([0.0, 0.0]), 0.0, np.array([5.0, 0.0, 1.0]), 1.0, 0.1)
    assert r == pytest.approx(5.1)  # facing the anchor: 10 cm farther


def test_anchors_in_front_of_the_walker_are_body_shadowed():
    body = np.array([10.0, 5.0])
    assert is_body_shadowed(body, 0.0, np.array([20.0, 5.0])) is True  # straight ahead
    assert is_body_shadowed(body, 0.0, np.array([0.0, 5.0])) is False  # behind
    assert is_body_shadowed(body, np.pi / 2, np.array([11.0, 15.0])) is True
    np.testing.assert_array_equal(
        is_body_shadowed(body, np.pi / 4, ANCHORS[:, :2], half_angle_deg=30.0),
        [False, False, False, True, False, False],
    )
    # a narrower cone drops an anchor 60° off the heading
    side = body + 10 * np.array([np.cos(np.radians(60)), np.sin(np.radians(60))])
    assert is_body_shadowed(body, 0.0, side) and not is_body_shadowed(body, 0.0, side, half_angle_deg=45)


# -- anchor self-calibration -------------------------------------------------------------------------


def assert_geometry(cal, atol):
    for aid in IDS:
        np.testing.assert_allclose(cal.positions[aid], SITE[aid], atol=atol, err_msg=aid)


def test_anchor_calibration_is_exact_without_noise():
    cal = calibrate_anchors(inter_anchor_ranges(), {k: v[2] for k, v in SITE.items()})
    assert cal.order == tuple(IDS)
    assert_geometry(cal, 1e-6)
    assert cal.rms < 1e-8


def test_anchor_calibration_recovers_the_geometry_from_noisy_repeated_ranges():
    rng = np.random.default_rng(3)
    cal = calibrate_anchors(
        inter_anchor_ranges(rng, noise=0.05, repeats=5), {k: v[2] for k, v in SITE.items()}
    )
    assert_geometry(cal, 0.06)
    assert 0.005 < cal.rms < 0.05
    assert all(n == 5 for n in cal.counts.values()) and len(cal.pair_residuals) == 15


def test_anchor_calibration_works_with_missing_pairs():
    rng = np.random.default_rng(4)
    skip = {("1", "3"), ("2", "5"), ("4", "6")}  # 12 of 15 pairs: still rigid (9 unknowns)
    cal = calibrate_anchors(
        inter_anchor_ranges(rng, noise=0.03, repeats=3, skip=skip), {k: v[2] for k, v in SITE.items()}
    )
    assert_geometry(cal, 0.08)
    assert len(cal.pair_residuals) == 12


@settings(max_examples=25, deadline=None)
@given(
    theta=st.floats(-np.pi, np.pi),
    shift=st.tuples(st.floats(-100, 100), st.floats(-100, 100)),
    flip=st.booleans(),
)
def test_anchor_calibration_lands_in_the_paper_frame_whatever_the_surveyed_frame(theta, shift, flip):
    moved = {}
    for k, (x, y, z) in SITE.items():
        p = rot(theta) @ np.array([x, -y if flip else y]) + np.asarray(shift)
        moved[k] = (p[0], p[1], z)
    cal = calibrate_anchors(inter_anchor_ranges(site=moved), {k: v[2] for k, v in SITE.items()})
    assert_geometry(cal, 1e-5)


def test_order_chooses_anchor_1_and_anchor_2():
    cal = calibrate_anchors(inter_anchor_ranges(), 2.5, order=["5", "4"])
    assert cal.order[:2] == ("5", "4")
    np.testing.assert_allclose(cal.positions["5"][:2], (0, 0), atol=1e-9)
    assert cal.positions["4"][1] == pytest.approx(0, abs=1e-9) and cal.positions["4"][0] > 0
    assert sum(cal.positions[k][1] > 0 for k in ("1", "2", "3", "6")) >= 3
    assert all(p[2] == 2.5 for p in cal.positions.values())


def test_natural_id_order_puts_anchor_10_after_9():
    site = {str(i): (5.0 * (i % 4), 6.0 * (i // 4), 0.0) for i in range(1, 11)}
    cal = calibrate_anchors(inter_anchor_ranges(site=site))
    assert cal.order == tuple(str(i) for i in range(1, 11))


@pytest.mark.parametrize(
    ("ranges", "message"),
    [
        ([("1", "2", 5.0)] * 3, None),  # two anchors are fine: a segment on +x
        ([("1", "1", 5.0)], "itself"),
        ([("1", "2", -1.0)], "positive"),
        ([("1", "2", 5.0), ("3", "4", 5.0)], "separate groups"),
        ([("1", "2", 5.0), ("2", "3", 5.0), ("3", "4", 4.0), ("1", "4", 3.0)], "cannot fix"),
    ],
)
def test_bad_range_sets_are_explained(ranges, message):
    if message is None:
        cal = calibrate_anchors(ranges)
        np.testing.assert_allclose(cal.positions["2"], (5.0, 0.0, 0.0))
        return
    with pytest.raises(ValueError, match=message):
        calibrate_anchors(ranges)


def test_classical_mds_recovers_distances():
    xy = ANCHORS[:, :2]
    d = np.linalg.norm(xy[:, None] - xy[None], axis=2)
    out = classical_mds(d)
    np.testing.assert_allclose(np.linalg.norm(out[:, None] - out[None], axis=2), d, atol=1e-9)
