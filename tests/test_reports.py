"""Session reports from plain values: the numbers are tracker.accuracy', the page stands alone.

The session is hand-made (a walk along a line with stops, noisy fused / UWB tracks, a drifting PDR
track, an NLOS-biased anchor, a 3 s UWB gap) so that every figure has a known answer.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from html_check import check_page

from server.reports import (
    ActivityLabels,
    DataQualityInput,
    Reference,
    ReportInput,
    ReportSettings,
    SessionMeta,
    Track,
    VariantData,
    build_report,
    report_json,
)
from server.reports.common import stable_since
from tracker import accuracy
from tracker.accuracy import simplify_path
from tracker.types import Anchor, Rack, Site, StepEvent, TrackerEvent, UwbRanges
from tracker.units import NS_PER_S as NS

T0 = 1_700_000_000_000_000_000
NLOS_ANCHOR = "3"
NLOS_BIAS_M = 0.6
UWB_GAP = (30.0, 33.0)  # s: no UWB fixes in this span


def walk(dt: float = 0.01) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Truth: stand 10 s, 20 m along +x at 1 m/s, stand 5 s, walk back, stand 5 s. (t_ns, x, y)."""
    t, x = [0.0], [0.0]
    for dur, v in [(10, 0.0), (20, 1.0), (5, 0.0), (20, -1.0), (5, 0.0)]:
        for _ in range(int(round(dur / dt))):
            t.append(t[-1] + dt)
            x.append(x[-1] + v * dt)
    ta, xa = np.array(t), np.array(x) + 2.0
    return T0 + np.round(ta * NS).astype(np.int64), xa, np.full_like(xa, 3.0)


SITE = Site(
    anchors=(Anchor("1", 0, 0, 2), Anchor("2", 25, 0, 2), Anchor("3", 25, 8, 2), Anchor("4", 0, 8, 2)),
    racks=(Rack(5, 5, 20, 6),),
    name="test hall",
)


def session(
    seed: int = 1, uwb: bool = True, reference: str | None = "track", labels: bool = True, variants: int = 1
) -> ReportInput:
    rng = np.random.default_rng(seed)
    tn, x, y = walk()
    ts = (tn - T0) / NS
    step_idx = np.arange(0, len(tn), 50)
    step_idx = step_idx[np.abs(np.gradient(x, ts))[step_idx] > 0.05]
    n = len(step_idx)
    fused = Track(tn[step_idx], x[step_idx] + rng.normal(0, 0.2, n), y[step_idx] + rng.normal(0, 0.2, n))
    pdr = Track(tn[step_idx], x[step_idx] + np.linspace(0, 2, n), y[step_idx] + np.linspace(0, 1, n))
    ui = np.arange(0, len(tn), 10)
    ui = ui[(ts[ui] < UWB_GAP[0]) | (ts[ui] > UWB_GAP[1])]
    uwb_track = Track(tn[ui], x[ui] + rng.normal(0, 0.3, len(ui)), y[ui] + rng.normal(0, 0.3, len(ui)))
    steps = [
        StepEvent(int(tn[i]) - NS // 4, int(tn[i]), 2.0, -2.0, 0.0, 0.5 + 0.01 * rng.normal(), 40)
        for i in step_idx
    ]
    ev = [
        TrackerEvent(int(T0 + 2.0 * NS), "activity", "still"),
        TrackerEvent(int(T0 + 10.3 * NS), "activity", "motion"),
        TrackerEvent(int(T0 + 30.5 * NS), "activity", "still"),
        TrackerEvent(int(T0 + 35.2 * NS), "activity", "motion"),
        TrackerEvent(int(T0 + 55.4 * NS), "activity", "still"),
        TrackerEvent(int(T0 + 20 * NS), "magcal", "stable"),
        TrackerEvent(int(T0 + 12 * NS), "uwb_gated", 25.0),
    ]
    for k in range(20):
        ev.append(TrackerEvent(int(T0 + (11 + k) * NS), "beta", 0.45 + 0.1 * np.exp(-k / 3)))
        ev.append(TrackerEvent(int(T0 + (11 + k) * NS), "samples_per_step", 40 + 5 * np.exp(-k / 2)))
    # the fix noise learned: 0.5 m at first, 0.3 m from 25 s on; correlated over 0.8 s from 40 s on
    ev += [
        TrackerEvent(int(T0 + t * NS), "fix_noise", v)
        for t, v in ((3, 0.5), (15, 0.4), (25, 0.3), (50, 0.32))
    ]
    ev += [TrackerEvent(int(T0 + 40 * NS), "fix_corr", 0.8)]
    ang = rng.uniform(0, 2 * np.pi, 300)
    cmat, centre, radius = np.array([[1.2, 0.1], [0.1, 0.8]]), np.array([12.0, -5.0]), 20.0
    raw = centre + radius * np.column_stack([np.cos(ang), np.sin(ang)]) @ np.linalg.inv(cmat).T
    mag = {
        "center": centre.tolist(),
        "matrix": cmat.tolist(),
        "radius": radius,
        "stable": True,
        "samples": raw.tolist(),
    }
    counters = {
        "imu_samples": 2 * len(tn),
        "imu_dropped_nonfinite": 2,
        "uwb_fixes": len(ui) if uwb else 0,
        "uwb_gated": 1,
        "mag_rejected": 17,
        "steps": n,
    }
    vs = [
        VariantData(
            "live" if i == 0 else f"v{i}",
            {"fused": fused, "pdr": pdr, "uwb": uwb_track if uwb else None},
            steps,
            ev,
            {} if i == 0 else {"beta_prior": 0.5 + 0.1 * i},
            counters,
            mag,
        )
        for i in range(variants)
    ]
    imu = {s: np.sort(tn + rng.integers(0, NS // 1000, len(tn))) for s in ("totalacceleration", "gyroscope")}
    ranges = None
    if uwb:
        rt, ra, rr = [], [], []
        for i in ui:
            for a in SITE.anchors:
                d = np.sqrt((x[i] - a.x) ** 2 + (y[i] - a.y) ** 2 + (SITE.tag_height_m - a.z) ** 2)
                rt.append(tn[i])
                ra.append(a.id)
                rr.append(d + rng.normal(0, 0.05) + (NLOS_BIAS_M if a.id == NLOS_ANCHOR else 0.0))
        ranges = UwbRanges(np.array(rt), tuple(ra), np.array(rr))
    quality = DataQualityInput(imu, tn[ui] if uwb else None, ranges)
    ref = None
    if reference == "track":
        ref = Reference("track", np.column_stack([x, y]), tn, "simulator truth")
    elif reference == "polyline":
        ref = Reference("polyline", np.array([[2.0, 3.5], [22.0, 3.5]]), None, "line y = 3.5")
    elif reference == "points":
        pts_t = T0 + np.array([5, 34, 58]) * NS  # 34 s: 0.9 s after the UWB gap
        ref = Reference("points", np.array([[2.0, 3.0], [22.0, 3.0], [2.0, 3.0]]), pts_t, "marks")
    lab = None
    if labels:
        lab = ActivityLabels(
            T0 + np.array([0, 10, 30, 35, 55]) * NS, ("still", "motion", "still", "motion", "still")
        )
    meta = SessionMeta("s1", "alice", "phone-1", "tag-7", T0, float(ts[-1]))
    return ReportInput(meta, vs, SITE, quality, ref, lab)


@pytest.fixture(scope="module")
def full():
    data = session()
    return data, build_report(data)


def test_path_and_timed_errors_equal_tracker_metrics(full) -> None:
    data, rep = full
    acc = rep.json["variants"][0]["accuracy"]
    v = data.variants[0]
    for source in ("fused", "uwb", "pdr"):
        tr = v.track(source)
        path = accuracy.error_stats(accuracy.distance_to_polyline(tr.xy, data.reference.xy)).as_dict()
        timed = accuracy.error_stats(
            accuracy.error_vs_time(tr.t_ns, tr.xy, data.reference.t_ns, data.reference.xy)
        ).as_dict()
        tol = ReportSettings().path_tolerance_m  # the path is simplified to within this
        for key in ("n", "mean", "min", "max", "p75", "p95", "rmse"):
            assert acc["path"][source][key] == pytest.approx(path[key], abs=tol), (source, key)
        assert acc["path"][source]["cov"] == pytest.approx(path["cov"], abs=4 * tol * path["mean"] + tol**2)
        for key in ("n", "mean", "cov", "min", "max", "p75", "p95", "rmse"):
            assert acc["timed"][source][key] == pytest.approx(timed[key], rel=1e-12, abs=1e-15), (source, key)
    # the made-up tracks rank as built: fused (0.2 m noise) < UWB (0.3 m) < PDR (drift to 2 m)
    means = {s: acc["timed"][s]["mean"] for s in ("fused", "uwb", "pdr")}
    assert means["fused"] < means["uwb"] < means["pdr"]
    assert acc["timed"]["pdr"]["max"] == pytest.approx(np.hypot(2, 1), abs=0.05)


def test_end_error_and_stops_follow_the_reference(full) -> None:
    data, rep = full
    acc = rep.json["variants"][0]["accuracy"]
    pdr = data.variants[0].track("pdr")
    # the PDR track ends 2 m, 1 m off: its end error is that offset
    assert acc["at_end"]["pdr"]["error_m"] == pytest.approx(np.hypot(2, 1), abs=1e-9)
    # the truth stands still 0-10 s, 30-35 s and 55-60 s: three stops found at their middles
    stops = acc["at_stops"]["uwb"]["t_s"]
    assert len(stops) == 3
    assert stops == pytest.approx([5.0, 32.5, 57.5], abs=0.02)
    # UWB fixes go on during stops; the PDR track (poses at steps only) has its last pose of each
    # walk at the stop's start, within the stop's window (half the stop + 1 s)
    assert acc["at_stops"]["uwb"]["with_estimate"] == 3
    assert (
        acc["at_stops"]["pdr"]["with_estimate"] == 3
    )  # the first step after the first stop is within its 1 s pad
    # at 32.5 s the nearest PDR pose is the last step of the walk out, ~2.5 s earlier, 2 m drifted
    t_last = pdr.t_ns[pdr.t_ns <= T0 + 32.5 * NS][-1]
    assert (T0 + 32.5 * NS - t_last) / NS == pytest.approx(2.5, abs=0.6)
    assert acc["at_stops"]["pdr"]["error_m"][1] == pytest.approx(
        np.hypot(*(pdr.xy[pdr.t_ns == t_last][0] - [22, 3]))
    )


def test_confusion_matrix_matches_the_hand_count(full) -> None:
    _, rep = full
    c = rep.json["variants"][0]["activity"]["confusion"]
    # every 0.5 s over 60 s: 4 instants before the first decision; detection lags each change by
    # 0.2-0.5 s, so exactly one instant per change is wrong: 2 false negatives, 2 false positives
    assert (c["tp"], c["fp"], c["tn"], c["fn"]) == (78, 2, 34, 2)
    assert c["accuracy"] == pytest.approx(112 / 116)
    assert c["sensitivity"] == pytest.approx(78 / 80)
    assert c["specificity"] == pytest.approx(34 / 36)
    assert c["ppv"] == pytest.approx(78 / 80)
    assert c["npv"] == pytest.approx(34 / 36)
    s = rep.json["variants"][0]["summary"]
    assert s["time_still_s"] == pytest.approx(8.3 + 4.7 + 4.6)
    assert s["time_motion_s"] == pytest.approx(20.2 + 20.2)
    assert s["time_unknown_s"] == pytest.approx(2.0)


def test_learning_reports_final_values_and_when_they_settled(full) -> None:
    _, rep = full
    lr = rep.json["variants"][0]["learning"]
    assert lr["beta"]["updates"] == 20
    assert lr["beta"]["final"] == pytest.approx(0.45 + 0.1 * np.exp(-19 / 3))
    # β = 0.45 + 0.1 e^(−k/3) is within 5 % of its final value from k = 5 on (t = 16 s)
    assert lr["beta"]["stable_since_s"] == pytest.approx(16.0)
    assert lr["magcal"]["stable_since_s"] == pytest.approx(20.0)
    assert lr["magcal"]["state"]["radius_uT"] == 20.0
    assert lr["acc_bias"]["updates"] == 0 and lr["acc_bias"]["final"] is None
    assert lr["fix_sigma"]["updates"] == 4 and lr["fix_sigma"]["final"] == 0.32
    assert lr["fix_sigma"]["stable_since_s"] == pytest.approx(25.0)  # within 25 % of 0.32 m from then
    assert lr["fix_corr"]["final"] == 0.8 and lr["fix_corr"]["t_s"] == pytest.approx([40.0])


def test_stable_since_known_answers() -> None:
    t = np.arange(6, dtype=np.int64)
    assert stable_since(t, np.array([5, 1, 1.01, 0.99, 1, 1.0]), 0.05, 0.0) == 1
    assert stable_since(t, np.array([1, 1, 1, 1, 2, 1.0]), 0.05, 0.0) == 5
    assert stable_since(t, np.array([1.0, 1.0, 1.0, 1.0, 1.0, 1.0]), 0.0, 0.0) == 0
    assert stable_since(t[:1], np.array([1.0]), 0.05, 0.0) is None


def test_data_quality_finds_the_uwb_gap_and_the_nlos_anchor(full) -> None:
    data, rep = full
    dq = rep.json["data_quality"]
    assert dq["uwb"]["gaps"] == 1
    # fixes every 0.1 s with none strictly inside 30-33 s: one gap of 3.1-3.2 s, as stored
    assert 3.1 - 1e-9 <= dq["uwb"]["longest_gap_s"] <= 3.2 + 1e-9
    assert dq["uwb"]["longest_gap_s"] == pytest.approx(np.diff(data.quality.uwb_fix_times).max() / NS)
    assert dq["uwb"]["median_rate_hz"] == pytest.approx(10.0, rel=1e-6)
    assert dq["phone"]["gyroscope"]["median_rate_hz"] == pytest.approx(100.0, rel=0.01)
    res = dq["nlos"]["residuals"]["per_anchor"]
    assert res[NLOS_ANCHOR]["suspect_nlos"] is True
    assert res[NLOS_ANCHOR]["median_m"] == pytest.approx(NLOS_BIAS_M, abs=0.02)
    for aid in ("1", "2", "4"):
        assert res[aid]["suspect_nlos"] is False and abs(res[aid]["median_m"]) < 0.02
    fixes = len(data.quality.uwb_fix_times)
    assert dq["anchors"]["seen"] == {a: fixes for a in ("1", "2", "3", "4")}
    assert dq["nlos"]["gated_fixes"] == 1


def test_html_is_well_formed_self_contained_and_has_every_figure(full) -> None:
    _, rep = full
    c = check_page(rep.html)
    assert (
        c.tags.count("img") == 8
    )  # trajectory, error/time, CDF, activity, learning, magcal, residuals, intervals
    assert "@media print" in rep.html
    for text in ("Tables III–IV", "Table II", "Fig. 3", "Fig. 6", "ISO/IEC 18305"):
        assert text in rep.html
    # the page shows the JSON's numbers
    fused_mean = rep.json["variants"][0]["accuracy"]["timed"]["fused"]["mean"]
    assert f"<td>{fused_mean:.2f}</td>" in rep.html
    json.loads(rep.json_text())  # strict JSON: no NaN


def test_report_is_deterministic(full) -> None:
    _, rep = full
    again = build_report(session())
    assert again.html == rep.html and again.json == rep.json
    assert report_json(session()) == rep.json


def test_session_without_uwb_says_what_is_missing() -> None:
    rep = build_report(session(uwb=False))
    check_page(rep.html)
    missing = " ".join(rep.json["missing"])
    assert "no UWB fixes" in missing and "no uwb track" in missing
    assert rep.json["data_quality"]["uwb"] is None
    assert "uwb" not in rep.json["variants"][0]["accuracy"]["timed"]
    assert "No UWB fixes in this session" in rep.html


def test_session_without_reference_or_labels_says_what_is_missing() -> None:
    rep = build_report(session(reference=None, labels=False))
    c = check_page(rep.html)
    assert rep.json["variants"][0]["accuracy"] == {
        "available": False,
        "missing": "no reference set for this session: no error figures",
    }
    assert rep.json["variants"][0]["activity"]["confusion"] is None
    assert "no reference set for this session" in rep.html
    assert "no activity labels" in rep.html
    assert c.tags.count("img") == 6  # no error figures


def test_polyline_reference_scores_distance_to_the_path() -> None:
    acc = report_json(session(reference="polyline"))["variants"][0]["accuracy"]
    assert acc["timed"] == {}
    assert acc["path"]["uwb"]["n"] == len(session(reference="polyline").variants[0].track("uwb"))
    assert acc["at_end"]["fused"]["against"].startswith("distance of the last estimate")
    data = session(reference="polyline")
    fused = data.variants[0].track("fused")
    direct = accuracy.distance_to_polyline(fused.xy, data.reference.xy)
    assert acc["path"]["fused"]["mean"] == pytest.approx(float(np.mean(direct)), rel=1e-12)


def test_timed_points_reference_scores_the_points() -> None:
    data = session(reference="points")
    rep = build_report(data)
    acc = rep.json["variants"][0]["accuracy"]
    uwb = data.variants[0].track("uwb")
    direct = accuracy.errors_at_points(uwb.t_ns, uwb.xy, data.reference.t_ns, data.reference.xy, NS)
    assert acc["timed"]["uwb"]["n"] == 3
    assert acc["timed"]["uwb"]["mean"] == pytest.approx(float(np.mean(direct)), rel=1e-12)
    assert acc["stops_found_by"] == "reference points"
    check_page(rep.html)


def test_variants_are_put_side_by_side() -> None:
    rep = build_report(session(variants=2))
    assert [v["name"] for v in rep.json["variants"]] == ["live", "v1"]
    assert rep.json["variants"][1]["summary"]["settings"] == {"beta_prior": pytest.approx(0.6)}
    assert 'id="variants"' in rep.html and "beta_prior=0.6" in rep.html
    assert check_page(rep.html).tags.count("img") == 10


def test_session_with_no_data_at_all_still_gets_a_report() -> None:
    data = ReportInput(SessionMeta("empty"), [VariantData("live", {})])
    rep = build_report(data)
    check_page(rep.html)
    assert "no data at all in this session" in rep.json["missing"]
    assert "no steps detected" in rep.json["missing"]


@pytest.mark.parametrize(
    "body, field",
    [
        ({"kind": "circle"}, "reference.kind"),
        ({"kind": "polyline", "points": [[0, 0]]}, "at least 2"),
        ({"kind": "polyline", "points": [[0, "a"], [1, 1]]}, "could not convert"),
        ({"kind": "points", "points": [[0, 0]]}, "malformed point"),
        ({"kind": "track", "t_ns": [2, 1], "x": [0, 1], "y": [0, 1]}, "increase strictly"),
        ({"kind": "track", "t_ns": [1, 2], "x": [0, float("nan")], "y": [0, 1]}, "finite"),
    ],
)
def test_bad_reference_is_refused_naming_the_problem(body: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        Reference.from_dict(body)


def test_reference_round_trips_through_json() -> None:
    for kind in ("track", "polyline", "points"):
        ref = session(reference=kind).reference
        back = Reference.from_dict(json.loads(json.dumps(ref.to_dict())))
        assert back.kind == ref.kind and np.array_equal(back.xy, ref.xy)
        assert (back.t_ns is None and ref.t_ns is None) or np.array_equal(back.t_ns, ref.t_ns)


def test_path_simplification_keeps_turning_points_and_stays_within_tolerance() -> None:
    rng = np.random.default_rng(4)
    # out along x, back to the middle, then an arc: the turn-back vertex must survive
    line = np.column_stack([np.linspace(0, 10, 1001), np.zeros(1001)])
    back = np.column_stack([np.linspace(10, 5, 501), np.zeros(501)])
    ang = np.linspace(0, np.pi, 300)
    arc = np.column_stack([5 + 2 * np.sin(ang), 2 - 2 * np.cos(ang)])
    path = np.vstack([line, back, arc])
    simple = simplify_path(path, 1e-4)
    assert len(simple) < len(path) / 5
    assert any(np.allclose(p, [10, 0]) for p in simple)
    probes = rng.uniform(-3, 13, (400, 2))
    exact = accuracy.distance_to_polyline(probes, path)
    approx = accuracy.distance_to_polyline(probes, simple)
    assert np.max(np.abs(exact - approx)) <= 1e-4
    assert np.max(accuracy.distance_to_polyline(path, simple)) <= 1e-4


@pytest.fixture(scope="module")
def simulated():
    from loggers.sim import paper_line, simulate
    from server.reports.from_recording import input_from_recording

    rec = simulate(paper_line(0), 0)
    return rec, input_from_recording(rec)


def test_simulated_session_report_equals_tracker_metrics(simulated) -> None:
    """The paper's first experiment, simulated: the report's numbers are run_tracker's + tracker.accuracy'."""
    from tracker.person import run_tracker

    rec, data = simulated
    doc = report_json(data)
    out = run_tracker(list(rec.imu.values()), rec.fixes, rec.ranges, rec.site)
    truth = rec.truth
    ref_xy = np.column_stack([truth.x, truth.y])
    acc = doc["variants"][0]["accuracy"]
    tol = ReportSettings().path_tolerance_m
    for source in ("fused", "uwb", "pdr"):
        poses = sorted(out.by_source(source), key=lambda p: p.t_ns)
        t = np.array([p.t_ns for p in poses], dtype=np.int64)
        xy = np.array([[p.x, p.y] for p in poses])
        timed = accuracy.error_stats(accuracy.error_vs_time(t, xy, truth.t_ns, ref_xy)).as_dict()
        path = accuracy.error_stats(accuracy.distance_to_polyline(xy, ref_xy)).as_dict()
        assert acc["timed"][source]["n"] == timed["n"] == len(poses)
        for key in ("mean", "cov", "min", "max", "p75", "p95", "rmse"):
            assert acc["timed"][source][key] == pytest.approx(timed[key], rel=1e-12, abs=1e-15), (source, key)
            assert acc["path"][source][key] == pytest.approx(path[key], abs=2 * tol), (source, key)
    # activity: Tables I-II from the truth's labels, every 0.5 s, directly
    start = rec.t_start_ns
    grid = np.arange(start, start + int(rec.duration_s * NS), int(0.5 * NS), dtype=np.int64)
    act = [(e.t_ns, e.value) for e in out.events if e.event == "activity"]
    detected = accuracy.labels_at(grid, np.array([a for a, _ in act]), [b for _, b in act])
    true = accuracy.labels_at(grid, data.labels.t_ns, data.labels.labels)
    assert doc["variants"][0]["activity"]["confusion"] == pytest.approx(
        accuracy.activity_confusion(detected, true).as_dict(), nan_ok=True
    )
    s = doc["variants"][0]["summary"]
    assert s["steps"] == len(out.steps)
    assert s["received"]["imu_samples"] == sum(len(c) for c in rec.imu.values())
    assert doc["data_quality"]["uwb"]["count"] == len(rec.fixes)
    assert doc["missing"] == []


def test_process_inputs_feeds_the_tracker_exactly_as_run_tracker(simulated) -> None:
    from server.reports.from_recording import recording_inputs
    from server.reports.from_store import process_inputs
    from tracker.person import run_tracker
    from tracker.settings import TrackerSettings

    rec, _ = simulated
    mine = process_inputs(recording_inputs(rec), TrackerSettings()).output
    theirs = run_tracker(list(rec.imu.values()), rec.fixes, rec.ranges if len(rec.ranges) else None, rec.site)
    key = lambda p: repr((p.t_ns, p.source, p.x, p.y, p.heading))  # noqa: E731  (repr: NaN == NaN)
    assert [key(p) for p in mine.poses] == [key(p) for p in theirs.poses]
    assert mine.steps == theirs.steps
    assert [(e.t_ns, e.event, e.value) for e in mine.events] == [
        (e.t_ns, e.event, e.value) for e in theirs.events
    ]


def test_the_report_scores_the_smoothed_track_beside_the_causal_ones(simulated) -> None:
    """The smoothed track (tracker/smoother.py) in the accuracy tables: run_tracker's own, nearer the
    truth than the fused track on the paper's first experiment, and in the HTML."""
    from tracker.person import run_tracker

    rec, data = simulated
    doc = report_json(data)
    acc = doc["variants"][0]["accuracy"]
    out = run_tracker(list(rec.imu.values()), rec.fixes, rec.ranges, rec.site, smooth=True)
    poses = sorted(out.by_source("smoothed"), key=lambda p: p.t_ns)
    t = np.array([p.t_ns for p in poses], dtype=np.int64)
    xy = np.array([[p.x, p.y] for p in poses])
    truth = rec.truth
    timed = accuracy.error_stats(
        accuracy.error_vs_time(t, xy, truth.t_ns, np.column_stack([truth.x, truth.y]))
    ).as_dict()
    assert acc["timed"]["smoothed"]["n"] == timed["n"] == len(poses) > 0
    assert acc["timed"]["smoothed"]["mean"] == pytest.approx(timed["mean"], rel=1e-12)
    assert acc["timed"]["smoothed"]["mean"] < acc["timed"]["fused"]["mean"]
    assert "smoothed" not in acc["missing_sources"] and doc["missing"] == []
    assert "fused, smoothed (offline)" in build_report(data).html
