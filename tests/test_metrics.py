"""Metrics (Section V, Tables I–IV, ISO/IEC 18305, EvAAL) on hand-computed examples."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tracker.accuracy import (
    Confusion,
    activity_confusion,
    distance_to_polyline,
    error_stats,
    error_vs_time,
    errors_at_points,
    heading_error,
    labels_at,
    mean_abs_step_count_error,
    step_count_error,
    truth_at,
)

T0 = 1_700_000_000_000_000_000  # epoch ns: too big for float64 to hold exactly


def test_error_stats_match_hand_computed_values():
    s = error_stats(np.array([1.0, 2.0, 3.0, 4.0, np.nan]))
    assert s.n == 4
    assert s.mean == 2.5
    assert s.cov == pytest.approx(1.25)  # population variance: ((1.5² + 0.5²) · 2) / 4
    assert s.std == pytest.approx(math.sqrt(1.25))
    assert (s.min, s.max, s.median) == (1.0, 4.0, 2.5)
    assert s.p75 == pytest.approx(3.25)  # linear interpolation between 3 and 4
    assert s.p95 == pytest.approx(3.85)
    assert s.rmse == pytest.approx(math.sqrt(7.5))
    d = s.as_dict()
    assert d["cov"] == s.cov and set(d) == {
        "n",
        "mean",
        "cov",
        "std",
        "min",
        "max",
        "median",
        "p75",
        "p95",
        "rmse",
    }


def test_error_stats_of_nothing_are_nan():
    s = error_stats(np.array([np.nan, np.inf]))
    assert s.n == 0 and math.isnan(s.mean) and math.isnan(s.p95)


def test_distance_to_the_paper_reference_line():
    line = np.array([[0.0, 0.0], [10.0, 0.0]])  # "from anchor 2 to anchor 5"
    xy = np.array([[5.0, 1.0], [-3.0, 4.0], [12.0, 0.0], [7.0, -0.5], [np.nan, 0.0]])
    d = distance_to_polyline(xy, line)
    np.testing.assert_allclose(d[:4], [1.0, 5.0, 2.0, 0.5])
    assert math.isnan(d[4])


def test_distance_to_a_polyline_takes_the_nearest_segment():
    loop = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    xy = np.array([[9.0, 5.0], [5.0, 9.5], [11.0, 11.0], [5.0, 5.0]])
    np.testing.assert_allclose(distance_to_polyline(xy, loop), [1.0, 0.5, math.sqrt(2), 5.0])
    np.testing.assert_allclose(distance_to_polyline(np.array([[3.0, 4.0]]), np.array([[0.0, 0.0]])), [5.0])
    # a repeated vertex (zero-length segment) is harmless
    np.testing.assert_allclose(
        distance_to_polyline(np.array([[1.0, 1.0]]), np.array([[0.0, 0.0], [0.0, 0.0], [2.0, 0.0]])), [1.0]
    )


@settings(max_examples=50, deadline=None)
@given(
    pts=st.lists(st.tuples(st.floats(-50, 50), st.floats(-50, 50)), min_size=1, max_size=20),
    verts=st.lists(st.tuples(st.floats(-50, 50), st.floats(-50, 50)), min_size=2, max_size=6),
)
def test_polyline_distance_is_never_more_than_to_any_densely_sampled_point(pts, verts):
    xy, v = np.array(pts), np.array(verts)
    d = distance_to_polyline(xy, v)
    s = np.linspace(0, 1, 201)[:, None]
    dense = np.concatenate([a + s * (b - a) for a, b in zip(v[:-1], v[1:], strict=True)])
    brute = np.min(np.linalg.norm(xy[:, None] - dense[None], axis=2), axis=1)
    assert np.all(d <= brute + 1e-9)
    seg = max(np.linalg.norm(b - a) for a, b in zip(v[:-1], v[1:], strict=True))
    assert np.all(brute - d <= seg / 200 + 1e-9)


def test_error_vs_time_interpolates_the_truth_at_each_estimate():
    truth_t = T0 + np.array([0, 1_000_000_000, 2_000_000_000])
    truth_xy = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])
    t = T0 + np.array([500_000_000, 1_500_000_000, 1_000_000_001, -1, 2_000_000_001])
    xy = np.array([[1.0, 1.0], [2.0, 1.0], [2.0, 0.0], [0.0, 0.0], [2.0, 2.0]])
    e = error_vs_time(t, xy, truth_t, truth_xy)
    np.testing.assert_allclose(e[:3], [1.0, 0.0, 2e-9], atol=1e-12)
    assert np.isnan(e[3]) and np.isnan(e[4])  # outside the truth span
    np.testing.assert_allclose(truth_at(T0 + np.array([250_000_000]), truth_t, truth_xy), [[0.5, 0.0]])


def test_the_paper_score_ignores_time_and_the_live_map_score_does_not():
    # an estimate on the path but a second late: zero error by the paper's measure, 1 m by the live map's
    truth_t = T0 + np.arange(11) * 1_000_000_000
    truth_xy = np.column_stack([np.arange(11.0), np.zeros(11)])
    est_t = truth_t[1:]
    est_xy = truth_xy[:-1]
    assert np.max(distance_to_polyline(est_xy, truth_xy)) == 0.0
    np.testing.assert_allclose(error_vs_time(est_t, est_xy, truth_t, truth_xy), 1.0)


def test_errors_at_timed_reference_points():
    t = T0 + np.array([0, 1_000, 2_000, 10_000])
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    ref_t = T0 + np.array([1_100, 1_500, 2_600, 6_000, 10_000])
    ref_xy = np.array([[1.0, 1.0], [0.0, 0.0], [2.0, 2.0], [0.0, 0.0], [3.0, 4.0]])
    e = errors_at_points(t, xy, ref_t, ref_xy, max_dt_ns=700)
    # 1_500 is equidistant from 1_000 and 2_000: the earlier wins
    np.testing.assert_allclose(e[[0, 1, 2, 4]], [1.0, 1.0, 2.0, 4.0])
    assert math.isnan(e[3])  # nothing within 700 ns of 6_000
    assert np.all(np.isnan(errors_at_points(t[:0], xy[:0], ref_t, ref_xy, 10)))


def test_heading_error_wraps():
    np.testing.assert_allclose(
        heading_error(np.array([3.1, -3.1, 0.5]), np.array([-3.1, 3.1, 0.2])),
        [-(2 * np.pi - 6.2), 2 * np.pi - 6.2, 0.3],
        atol=1e-12,
    )


def test_table_i_counts_give_table_ii_figures():
    # Table I: TP 259, FP 5, TN 34, FN 7 (positive = motion)
    pred = ["motion"] * 259 + ["motion"] * 5 + ["still"] * 34 + ["still"] * 7
    true = ["motion"] * 259 + ["still"] * 5 + ["still"] * 34 + ["motion"] * 7
    c = activity_confusion(pred, true)
    assert (c.tp, c.fp, c.tn, c.fn) == (259, 5, 34, 7)
    # Table II: 96 / 97 / 87 / 98 / 83 %
    assert [round(100 * v) for v in (c.accuracy, c.sensitivity, c.specificity, c.ppv, c.npv)] == [
        96,
        97,
        87,
        98,
        83,
    ]
    assert c.as_dict()["npv"] == pytest.approx(34 / 41)


def test_confusion_is_nan_where_undefined_and_ignores_unknown():
    c = activity_confusion(["motion", "unknown", "motion"], ["motion", "still", "unknown"])
    assert (c.tp, c.fp, c.tn, c.fn) == (1, 0, 0, 0)
    assert c.accuracy == 1.0 and c.sensitivity == 1.0 and c.ppv == 1.0
    assert math.isnan(c.specificity) and math.isnan(c.npv)
    empty = Confusion(0, 0, 0, 0)
    assert all(
        math.isnan(v) for v in (empty.accuracy, empty.sensitivity, empty.specificity, empty.ppv, empty.npv)
    )
    with pytest.raises(ValueError):
        activity_confusion(["motion"], [])


def test_activity_events_become_per_sample_labels():
    t = T0 + np.arange(0, 10) * 100
    ev_t = T0 + np.array([250, 0, 700])  # not sorted
    lab = labels_at(t, ev_t, ["motion", "still", "still"])
    assert list(lab) == ["still"] * 3 + ["motion"] * 4 + ["still"] * 3
    assert list(labels_at(t[:2], ev_t[:1] + 1000, ["motion"])) == ["unknown", "unknown"]


def test_confusion_on_a_common_time_base_from_events():
    grid = T0 + np.arange(0, 20_000, 100)
    truth = labels_at(grid, T0 + np.array([0, 5_000, 15_000]), ["still", "motion", "still"])
    pred = labels_at(grid, T0 + np.array([0, 5_500, 15_000]), ["still", "motion", "still"])  # 0.5 µs late
    c = activity_confusion(pred, truth)
    assert (c.tp, c.fp, c.tn, c.fn) == (95, 0, 100, 5)


def test_step_count_error_is_relative_and_signed():
    assert step_count_error(98, 100) == pytest.approx(-0.02)
    assert step_count_error(103, 100) == pytest.approx(0.03)
    assert math.isnan(step_count_error(3, 0))
    assert mean_abs_step_count_error([98, 103, 5], [100, 100, 0]) == pytest.approx(0.025)
    assert math.isnan(mean_abs_step_count_error([], []))
