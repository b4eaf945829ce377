"""Magnetometer calibration (Eq. 6–7, Section III.D): ellipse fit known answers and the online calibration."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tracker.magcal import (
    EllipseFit,
    MagCalSettings,
    OnlineMagCal,
    calibrate,
    fit_ellipse,
    heading,
)

FIELD_UT = 30.0  # horizontal Earth field
DT_NS = 12_500_000  # 80 Hz


def rot(a: float) -> np.ndarray:
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


def soft_iron(ratio: float, angle: float) -> np.ndarray:
    """Symmetric soft-iron matrix: stretch by ``ratio`` along ``angle``."""
    return rot(angle) @ np.diag([ratio, 1.0]) @ rot(angle).T


def raw_readings(
    yaw: np.ndarray,
    rng: np.random.Generator,
    center=(35.0, -20.0),
    ratio: float = 1.4,
    angle: float = 0.6,
    noise: float = 0.5,
    distortion: np.ndarray | None = None,
) -> np.ndarray:
    """Phone-frame horizontal field of a phone at yaw ψ (CCW from the field): R(−ψ) h, distorted."""
    s = soft_iron(ratio, angle) if distortion is None else distortion
    h = np.stack([FIELD_UT * np.cos(-yaw), FIELD_UT * np.sin(-yaw)], axis=1)
    return h @ s.T + np.asarray(center) + rng.normal(0.0, noise, (len(yaw), 2))


def wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def walk_yaw(n: int) -> np.ndarray:
    """Straight stretches alternating with full turns (400 samples each)."""
    turning = (np.arange(n) // 400) % 2 == 1
    return np.cumsum(np.where(turning, 2 * np.pi / 400, 0.0))


# -- batch fit ---------------------------------------------------------------------------------------


def test_ellipse_fit_recovers_center_axes_and_angle_exactly_without_noise():
    th = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    pts = (rot(0.5) @ np.vstack([40 * np.cos(th), 28 * np.sin(th)])).T + [30.0, -25.0]
    f = fit_ellipse(pts)
    assert f is not None
    np.testing.assert_allclose(f.center, [30.0, -25.0], atol=1e-9)
    assert f.a == pytest.approx(40.0, abs=1e-9)
    assert f.b == pytest.approx(28.0, abs=1e-9)
    assert f.angle == pytest.approx(0.5, abs=1e-12)
    assert f.radius == pytest.approx(np.sqrt(40 * 28), abs=1e-9)
    # the conic passes through every point
    x, y = pts.T
    a, b, c, d, e, g = f.coeffs
    assert np.max(np.abs(a * x * x + b * x * y + c * y * y + d * x + e * y + g)) < 1e-9


def test_calibrated_readings_lie_on_the_circle_and_offset_matches_eq6():
    rng = np.random.default_rng(0)
    yaw = rng.uniform(-np.pi, np.pi, 200)
    raw = raw_readings(yaw, rng, noise=0.0)
    f = fit_ellipse(raw)
    cal = calibrate(f, raw)
    np.testing.assert_allclose(np.linalg.norm(cal, axis=1), f.radius, rtol=1e-9)
    np.testing.assert_allclose(raw @ f.matrix.T + f.offset, cal, atol=1e-9)  # h_E = C h_m + g
    assert np.allclose(f.matrix, f.matrix.T) and np.all(np.linalg.eigvalsh(f.matrix) > 0)


@pytest.mark.parametrize(
    ("center", "ratio", "angle"),
    [
        ((40.0, -40.0), 1.5, 0.3),
        ((-40.0, 10.0), 1.2, -1.1),
        ((0.0, 40.0), 1.0, 0.0),
        ((25.0, 25.0), 1.5, 1.5),
    ],
)
def test_ellipse_fit_on_noisy_data_recovers_the_distortion_and_heading_within_one_degree(
    center, ratio, angle
):
    rng = np.random.default_rng(42)
    yaw = rng.uniform(-np.pi, np.pi, 600)
    f = fit_ellipse(raw_readings(yaw, rng, center=center, ratio=ratio, angle=angle, noise=1.0))
    assert f is not None
    np.testing.assert_allclose(f.center, center, atol=0.3)
    assert f.a == pytest.approx(FIELD_UT * ratio, rel=0.01)
    assert f.b == pytest.approx(FIELD_UT, rel=0.01)
    if ratio > 1.1:
        assert abs(wrap(np.array([2 * (f.angle - angle)]))[0] / 2) < np.radians(2)
    # headings of clean readings through the noisy fit: the phone's yaw is −atan2(hy, hx)
    test_yaw = np.linspace(-np.pi, np.pi, 361)
    clean = raw_readings(test_yaw, rng, center=center, ratio=ratio, angle=angle, noise=0.0)
    err = wrap(-heading(calibrate(f, clean)) - test_yaw)
    assert np.degrees(np.max(np.abs(err))) < 1.0


def test_a_rotated_soft_iron_matrix_leaves_only_a_constant_heading_offset():
    rng = np.random.default_rng(7)
    yaw = rng.uniform(-np.pi, np.pi, 600)
    distortion = rot(0.2) @ soft_iron(1.3, 0.4)  # not symmetric: hides a 0.2 rad rotation
    f = fit_ellipse(raw_readings(yaw, rng, distortion=distortion, noise=0.5))
    test_yaw = np.linspace(-np.pi, np.pi, 361)
    clean = raw_readings(test_yaw, rng, distortion=distortion, noise=0.0)
    err = wrap(-heading(calibrate(f, clean)) - test_yaw)
    offset = np.angle(np.mean(np.exp(1j * err)))
    assert abs(offset) > np.radians(5)  # the rotation is there ...
    assert np.degrees(np.max(np.abs(wrap(err - offset)))) < 1.0  # ... and it is all that is left


def test_heading_is_the_field_angle_in_the_phone_frame():
    np.testing.assert_allclose(
        heading(np.array([[1.0, 0.0], [0.0, 2.0], [-3.0, 0.0]])), [0, np.pi / 2, np.pi]
    )


@pytest.mark.parametrize(
    "pts",
    [
        np.zeros((0, 2)),
        np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 1.0], [2.0, 2.0]]),  # four points
        np.column_stack([np.arange(20.0), 2 * np.arange(20.0) + 1]),  # a line
        np.tile([3.0, 4.0], (20, 1)),  # one point
        np.column_stack([np.arange(20.0), np.arange(20.0) ** 2]),  # a parabola
        np.array([[0.0, 0.0], [1.0, np.nan], [2.0, 1.0], [3.0, 3.0], [1.0, 5.0], [0.0, 2.0]]),
    ],
    ids=["empty", "four", "line", "point", "parabola", "nan"],
)
def test_points_that_do_not_determine_an_ellipse_give_none(pts):
    assert fit_ellipse(pts) is None


@settings(max_examples=40, deadline=None)
@given(
    shift=st.tuples(st.floats(-500, 500), st.floats(-500, 500)),
    theta=st.floats(-np.pi, np.pi),
    seed=st.integers(0, 2**32 - 1),
)
def test_ellipse_fit_is_invariant_to_rotation_and_translation_of_the_data(shift, theta, seed):
    rng = np.random.default_rng(seed)
    pts = raw_readings(rng.uniform(-np.pi, np.pi, 80), rng, noise=0.8)
    f = fit_ellipse(pts)
    g = fit_ellipse(pts @ rot(theta).T + np.asarray(shift))
    assert f is not None and g is not None
    np.testing.assert_allclose(g.center, rot(theta) @ f.center + np.asarray(shift), atol=1e-6)
    assert g.a == pytest.approx(f.a, rel=1e-7)
    assert g.b == pytest.approx(f.b, rel=1e-7)
    np.testing.assert_allclose(g.matrix, rot(theta) @ f.matrix @ rot(theta).T, atol=1e-6)


# -- online calibration --------------------------------------------------------------------------


def feed(cal: OnlineMagCal, xy: np.ndarray, yaw: np.ndarray | None, chunk: int, t0: int = 0) -> None:
    t = t0 + np.arange(len(xy), dtype=np.int64) * DT_NS
    for i in range(0, len(xy), chunk):
        cal.add(t[i : i + chunk], xy[i : i + chunk], None if yaw is None else yaw[i : i + chunk])


@pytest.mark.parametrize(
    ("center", "ratio", "angle"), [((40.0, -40.0), 1.5, 0.8), ((-30.0, 20.0), 1.1, -0.4)]
)
def test_online_calibration_becomes_stable_and_gives_the_phone_yaw(center, ratio, angle):
    rng = np.random.default_rng(5)
    yaw = walk_yaw(4000)
    xy = raw_readings(yaw, rng, center=center, ratio=ratio, angle=angle, noise=0.5)
    cal = OnlineMagCal()
    feed(cal, xy, None, chunk=64)
    assert cal.stable
    assert [e for _, e in cal.events] == ["stable"]
    np.testing.assert_allclose(cal.fit.center, center, atol=0.5)
    phi, valid = cal.apply(xy[-1000:])
    assert valid.mean() > 0.99
    err = np.degrees(wrap(phi - yaw[-1000:]))
    assert np.sqrt(np.mean(err**2)) < 1.5  # per-reading noise ~1°, no bias
    assert abs(np.mean(err)) < 0.5


def test_online_calibration_is_not_stable_before_it_has_seen_enough_headings():
    rng = np.random.default_rng(1)
    yaw = walk_yaw(4000)
    xy = raw_readings(yaw, rng)
    cal = OnlineMagCal()
    feed(cal, xy[:400], None, chunk=50)  # the first straight stretch: one heading
    assert not cal.stable
    phi, valid = cal.apply(xy[:10])
    assert not valid.any() and np.all(np.isnan(phi))
    st_ = cal.state()
    assert st_["stable"] is False and len(st_["samples"]) > 0


@pytest.mark.parametrize("noise", [0.0, 0.5, 2.0])
def test_online_calibration_refuses_to_become_stable_from_a_small_arc(noise):
    rng = np.random.default_rng(11)
    yaw = np.radians(80) * np.sin(np.linspace(0, 20 * np.pi, 8000)) / 2 + 0.3  # swinging over 80°
    cal = OnlineMagCal()
    feed(cal, raw_readings(yaw, rng, noise=noise), None, chunk=100)
    assert not cal.stable


def test_gyro_yaw_spread_also_qualifies_the_heading_coverage():
    rng = np.random.default_rng(2)
    yaw = walk_yaw(4000)
    xy = raw_readings(yaw, rng)
    strict = MagCalSettings(min_bins=13)  # the bins alone can never qualify
    a, b = OnlineMagCal(strict), OnlineMagCal(strict)
    feed(a, xy, None, chunk=100)
    feed(b, xy, yaw, chunk=100)
    assert not a.stable
    assert b.stable


def test_disturbed_readings_are_rejected_and_do_not_move_the_calibration():
    rng = np.random.default_rng(3)
    yaw = walk_yaw(6000)
    xy = raw_readings(yaw, rng)
    xy[4200:4500] += [12.0, -9.0]  # 15 µT of steel rack for ~4 s
    cal = OnlineMagCal()
    feed(cal, xy, None, chunk=80)
    assert cal.stable
    assert [e for _, e in cal.events] == ["stable"]
    _, valid = cal.apply(xy)
    assert not valid[4200:4500].any()
    assert valid[5000:].mean() > 0.99
    assert cal.n_rejected >= 300 // cal.settings.decimation - 1
    np.testing.assert_allclose(cal.fit.center, (35.0, -20.0), atol=0.5)


def test_calibration_is_lost_when_the_hard_iron_changes_and_then_found_again():
    rng = np.random.default_rng(4)
    yaw = walk_yaw(16000)
    xy = raw_readings(yaw, rng)
    xy[6000:] += [25.0, 10.0]  # the phone now sits next to a magnet
    cal = OnlineMagCal()
    feed(cal, xy, None, chunk=200)
    assert [e for _, e in cal.events] == ["stable", "lost", "stable"]
    t_lost = cal.events[1][0]
    assert 6000 * DT_NS < t_lost <= (6000 + 4 * cal.settings.reject_window) * DT_NS
    np.testing.assert_allclose(cal.fit.center, (60.0, -10.0), atol=0.5)


def test_online_calibration_does_not_depend_on_chunking():
    rng = np.random.default_rng(9)
    yaw = walk_yaw(5000)
    xy = raw_readings(yaw, rng)
    xy[3000:3200] += [15.0, 5.0]
    xy[100] = np.nan
    results = []
    for chunk in (1, 7, 100, 5000):
        cal = OnlineMagCal()
        feed(cal, xy, yaw, chunk=chunk)
        phi, valid = cal.apply(xy)
        results.append((cal.events, cal.state(), phi, valid))
    ev0, st0, phi0, v0 = results[0]
    assert ev0 and ev0[0][1] == "stable"
    for ev, st_, phi, v in results[1:]:
        assert ev == ev0
        assert st_ == st0
        np.testing.assert_array_equal(phi, phi0)
        np.testing.assert_array_equal(v, v0)


@settings(max_examples=15, deadline=None)
@given(cuts=st.lists(st.integers(1, 2999), max_size=12), seed=st.integers(0, 1000))
def test_online_calibration_gives_the_same_result_for_any_chunking(cuts, seed):
    rng = np.random.default_rng(seed)
    yaw = walk_yaw(3000)
    xy = raw_readings(yaw, rng)
    t = np.arange(3000, dtype=np.int64) * DT_NS
    whole = OnlineMagCal(MagCalSettings(decimation=2))
    whole.add(t, xy, yaw)
    parts = OnlineMagCal(MagCalSettings(decimation=2))
    bounds = [0, *sorted(set(cuts)), 3000]
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        parts.add(t[a:b], xy[a:b], yaw[a:b])
    assert parts.events == whole.events
    assert parts.state() == whole.state()


def test_state_is_json_ready_and_bounded():
    import json

    rng = np.random.default_rng(6)
    yaw = walk_yaw(8000)
    cal = OnlineMagCal(MagCalSettings(state_samples=100))
    feed(cal, raw_readings(yaw, rng), None, chunk=500)
    s = cal.state()
    json.dumps(s)
    assert s["stable"] is True and len(s["samples"]) == 100
    assert isinstance(cal.fit, EllipseFit)
    assert s["radius"] == pytest.approx(FIELD_UT * np.sqrt(1.4), rel=0.02)
    np.testing.assert_allclose(s["matrix"], cal.fit.matrix)


def test_each_reading_takes_the_calibration_in_force_when_it_was_read_whatever_the_chunking():
    # The filter asks for headings of past readings: a reading read before the calibration was
    # stable has none, even if the calibration is stable by the time the chunk ends.
    rng = np.random.default_rng(4)
    yaw = walk_yaw(5000)
    xy = raw_readings(yaw, rng)
    xy[3000:3200] += [15.0, 5.0]
    t = np.arange(5000, dtype=np.int64) * DT_NS
    runs = []
    for chunk in (1, 13, 250, 5000):
        cal = OnlineMagCal()
        phis, valids = [], []
        for a in range(0, 5000, chunk):
            phi, valid = cal.add_apply(t[a : a + chunk], xy[a : a + chunk], yaw[a : a + chunk])
            phis.append(phi)
            valids.append(valid)
        runs.append((np.concatenate(phis), np.concatenate(valids), cal.events))
    phi0, v0, ev0 = runs[0]
    t_stable = next(tt for tt, what in ev0 if what == "stable")
    assert not v0[t < t_stable].any() and v0[t >= t_stable].any()
    for phi, v, ev in runs[1:]:
        assert ev == ev0
        np.testing.assert_array_equal(v, v0)
        np.testing.assert_array_equal(phi, phi0)
