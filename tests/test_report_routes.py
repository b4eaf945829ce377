"""The report routes and ``humantrack report`` on a simulated session streamed into a real store.

A simulated walk (the paper's first experiment) goes in through the ingest routes, is tracked live
by the runtime, and its true track is posted as the reference: the report's numbers then equal
tracker.accuracy computed directly on the stored tracks. Re-processing adds a variant without
touching the raw data; bad settings, references and tokens are refused with a clear 4xx.
"""

from __future__ import annotations

import json
import time
from dataclasses import replace

import numpy as np
import pytest
from fastapi.testclient import TestClient
from html_check import check_page
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from server_fixtures import AUTH, READ_AUTH, wait_for
from server_fixtures import settings as server_settings

from loggers.sim import paper_line, simulate
from server.app import create_app
from server.reports.build import ReportSettings
from server.reports.from_recording import truth_labels
from server.store import LIVE
from tracker import accuracy
from tracker.person import run_tracker
from tracker.settings import TrackerSettings
from tracker.units import NS_PER_S as NS

IMU, UWB = "/api/v1/ingest/imu", "/api/v1/ingest/uwb"
SID, NO_UWB = "sim-line", "imu-only"
#: the simulator's sessions start in 2023: let the server take old timestamps
SKEW_S = 10 * 365 * 86400.0


def _stream(
    c: TestClient, rec, session: str, device: str, seconds: float | None = None, uwb: bool = True
) -> None:
    """Post the recording in 1 s messages (IMU, then the UWB master's data of the same second)."""
    t0 = rec.t_start_ns
    end = rec.t_end_ns if seconds is None else t0 + int(seconds * NS)
    for k, lo in enumerate(range(t0, end, NS), start=1):
        hi = min(lo + NS, end)
        sensors = {}
        for name, ch in rec.imu.items():
            m = (ch.t_ns >= lo) & (ch.t_ns < hi)
            if m.any():
                xyz = ch.xyz[m]
                sensors[name] = {
                    "t_ns": ch.t_ns[m].tolist(),
                    "x": xyz[:, 0].tolist(),
                    "y": xyz[:, 1].tolist(),
                    "z": xyz[:, 2].tolist(),
                }
        r = c.post(IMU, json={"deviceId": device, "sessionId": session, "messageId": k, "sensors": sensors})
        assert r.status_code == 200, r.text
        if not uwb:
            continue
        f, g = rec.fixes, rec.ranges
        lo_u, hi_u = lo + rec.clock_offset_ns, hi + rec.clock_offset_ns
        fm = (f.t_ns >= lo_u) & (f.t_ns < hi_u)
        gm = (g.t_ns >= lo_u) & (g.t_ns < hi_u)
        body = {
            "messageId": f"{session}-{k}",
            "fixes": [
                {"tag": rec.tag_id, "time_ns": int(t), "x": float(x), "y": float(y), "quality": float(q)}
                for t, x, y, q in zip(f.t_ns[fm], f.x[fm], f.y[fm], f.quality[fm], strict=True)
            ],
            "ranges": [
                {"tag": rec.tag_id, "time_ns": int(t), "anchor": a, "range_m": float(rr)}
                for t, a, rr in zip(g.t_ns[gm], np.asarray(g.anchor)[gm], g.range_m[gm], strict=True)
            ],
        }
        if body["fixes"] or body["ranges"]:
            r = c.post(UWB, json=body)
            assert r.status_code == 200, r.text


def _settled(store, session: str) -> bool:
    """True once the runtime has written the session's live track and stopped adding to it."""
    n = len(store.session_output(session).poses)
    time.sleep(1.0)
    return n > 0 and len(store.session_output(session).poses) == n


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    rec = simulate(paper_line(0), 0)
    tmp = tmp_path_factory.mktemp("reports")
    app = create_app(server_settings(tmp, max_clock_skew_s=SKEW_S, map_port=0))
    with TestClient(app, headers=AUTH) as c:
        assert c.put("/api/v1/site", json=rec.site.to_dict()).status_code == 200
        assert (
            c.put("/api/v1/persons/alice", json={"device_id": "sim-phone", "tag_id": rec.tag_id}).status_code
            == 200
        )
        assert c.put("/api/v1/persons/bob", json={"device_id": "bob-phone"}).status_code == 200
        _stream(c, rec, SID, "sim-phone")
        _stream(c, rec, NO_UWB, "bob-phone", seconds=20.0, uwb=False)
        store = c.app.state.store
        wait_for(lambda: _settled(store, SID), timeout=120, period=0.1)
        wait_for(lambda: _settled(store, NO_UWB), timeout=60, period=0.1)
        yield c, rec, store, tmp


def _truth_body(rec) -> dict:
    t = rec.truth
    return {
        "kind": "track",
        "label": "simulator truth",
        "t_ns": t.t_ns.tolist(),
        "x": t.x.tolist(),
        "y": t.y.tolist(),
    }


def test_report_numbers_equal_tracker_metrics_on_the_stored_tracks(server) -> None:
    c, rec, store, _ = server
    r = c.post(f"/api/v1/sessions/{SID}/reference", json=_truth_body(rec))
    assert r.status_code == 201 and r.json()["points"] == len(rec.truth.t_ns)
    doc = c.get(f"/api/v1/sessions/{SID}/report.json", headers=READ_AUTH).json()
    live = store.session_output(SID, LIVE)
    ref_t, ref_xy = rec.truth.t_ns, np.column_stack([rec.truth.x, rec.truth.y])
    acc = doc["variants"][0]["accuracy"]
    assert doc["variants"][0]["name"] == LIVE
    tol = ReportSettings().path_tolerance_m
    for source in ("fused", "uwb", "pdr"):
        poses = sorted(live.by_source(source), key=lambda p: p.t_ns)
        assert poses, source
        t = np.array([p.t_ns for p in poses], dtype=np.int64)
        xy = np.array([[p.x, p.y] for p in poses])
        timed = accuracy.error_stats(accuracy.error_vs_time(t, xy, ref_t, ref_xy)).as_dict()
        path = accuracy.error_stats(accuracy.distance_to_polyline(xy, ref_xy)).as_dict()
        for key in ("n", "mean", "cov", "min", "max", "p75", "p95", "rmse"):
            assert acc["timed"][source][key] == pytest.approx(timed[key], rel=1e-12, abs=1e-15), (source, key)
        for key in ("mean", "max", "p95", "rmse"):
            assert acc["path"][source][key] == pytest.approx(path[key], abs=2 * tol), (source, key)
    s = doc["variants"][0]["summary"]
    assert s["steps"] == len(live.steps) > 40
    assert s["received"]["imu_samples"] == sum(len(ch) for ch in rec.imu.values())
    assert doc["data_quality"]["uwb"]["count"] == len(rec.fixes)
    assert set(doc["data_quality"]["anchors"]["seen"]) == {a.id for a in rec.site.anchors}
    assert doc["session"]["person"] == "alice" and doc["session"]["tag"] == rec.tag_id


def test_labels_give_the_confusion_matrix(server) -> None:
    c, rec, store, _ = server
    lab = truth_labels(rec)
    r = c.post(f"/api/v1/sessions/{SID}/labels", json={"t_ns": lab.t_ns.tolist(), "labels": list(lab.labels)})
    assert r.status_code == 201
    doc = c.get(f"/api/v1/sessions/{SID}/report.json").json()
    conf = doc["variants"][0]["activity"]["confusion"]
    info = store.session(SID)
    grid = np.arange(info.started_ns, info.ended_ns, NS // 2, dtype=np.int64)
    ev = [(e.t_ns, e.value) for e in store.session_output(SID).events if e.event == "activity"]
    direct = accuracy.activity_confusion(
        accuracy.labels_at(grid, np.array([t for t, _ in ev]), [v for _, v in ev]),
        accuracy.labels_at(grid, lab.t_ns, lab.labels),
    ).as_dict()
    assert conf == pytest.approx(direct, nan_ok=True)
    assert conf["accuracy"] > 0.8


def test_reprocess_adds_a_variant_and_leaves_raw_data_alone(server) -> None:
    c, rec, store, _ = server
    before = store.counts()
    raw_before = [
        (b.message_id, {k: (t.tobytes(), v.tobytes()) for k, (t, v) in b.sensors.items()})
        for b in store.phone_batches(SID)
    ]
    r = c.post(
        f"/api/v1/sessions/{SID}/reprocess", json={"variant": "beta-060", "settings": {"beta_prior": 0.6}}
    )
    assert r.status_code == 201, r.text
    assert r.json()["variant"] == "beta-060" and r.json()["settings"] == {"beta_prior": 0.6}
    assert store.counts() == before
    raw_after = [
        (b.message_id, {k: (t.tobytes(), v.tobytes()) for k, (t, v) in b.sensors.items()})
        for b in store.phone_batches(SID)
    ]
    assert raw_after == raw_before
    # the variant is run_tracker on the stored raw data with the changed settings, smoothed too
    inp = store.session_inputs(SID)
    expect = run_tracker(
        inp.chunks, inp.fixes, inp.ranges, inp.site, replace(TrackerSettings(), beta_prior=0.6), smooth=True
    )
    got = store.session_output(SID, "beta-060")
    key = lambda p: repr((p.t_ns, p.source, p.x, p.y))  # noqa: E731
    assert sorted(map(key, got.poses)) == sorted(map(key, expect.poses))
    assert len(got.steps) == len(expect.steps)
    # the report shows both side by side
    doc = c.get(f"/api/v1/sessions/{SID}/report.json").json()
    names = [v["name"] for v in doc["variants"]]
    assert names[0] == LIVE and "beta-060" in names
    v = doc["variants"][names.index("beta-060")]
    assert v["summary"]["settings"] == {"beta_prior": 0.6}
    assert v["summary"]["counters"]["steps"] == len(expect.steps)
    # a second run without a name gets one
    r2 = c.post(f"/api/v1/sessions/{SID}/reprocess", json={"settings": {"magcal": {}}})
    assert r2.status_code == 201 and r2.json()["variant"] == "reprocess-1"


def test_report_html_is_served_self_contained_with_variants_side_by_side(server) -> None:
    c, rec, _, tmp = server
    c.post(f"/api/v1/sessions/{SID}/reference", json=_truth_body(rec))
    r = c.get(f"/api/v1/sessions/{SID}/report.html", headers=READ_AUTH)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    page = check_page(r.text)
    assert page.tags.count("img") >= 7
    assert "Timed error" in r.text and "simulator truth" in r.text
    # the re-processed variant (previous test) is shown beside the live one
    assert 'id="variants"' in r.text and "beta_prior=0.6" in r.text
    (tmp / "served.html").write_text(r.text)


@pytest.mark.parametrize(
    "body, field",
    [
        ({"settings": {"no_such_setting": 1}}, "settings.no_such_setting"),
        ({"settings": {"beta_prior": "heavy"}}, "settings.beta_prior"),
        ({"settings": {"threshold_memory": 2.5}}, "settings.threshold_memory"),
        ({"settings": {"magcal": {"nope": 1}}}, "settings.magcal.nope"),
        ({"settings": {}, "variant": "live"}, "variant"),
        ({"settings": {}, "variant": "../x"}, "variant"),
        ({"beta_prior": 0.6}, "beta_prior"),
    ],
)
def test_reprocess_refuses_bad_settings_with_422(server, body: dict, field: str) -> None:
    c, _, store, _ = server
    variants = store.variants(SID)
    r = c.post(f"/api/v1/sessions/{SID}/reprocess", json=body)
    assert r.status_code == 422, r.text
    assert r.json()["field"] == field
    assert store.variants(SID) == variants


def test_references_and_routes_refuse_bad_input(server) -> None:
    c, _, _, _ = server
    base = f"/api/v1/sessions/{SID}"
    assert c.post(f"{base}/reference", json={"kind": "circle"}).status_code == 422
    r = c.post(f"{base}/reference", json={"kind": "polyline", "points": [[0, 0]]})
    assert r.status_code == 422 and "at least 2" in r.json()["detail"]
    r = c.post(f"{base}/reference", json={"kind": "track", "t_ns": [2, 1], "x": [0, 1], "y": [0, 1]})
    assert r.status_code == 422 and "increase" in r.json()["detail"]
    assert (
        c.post(
            f"{base}/reference", content=b"{not json", headers={"content-type": "application/json"}
        ).status_code
        == 400
    )
    assert c.post(f"{base}/labels", json={"t_ns": [1], "labels": ["dancing"]}).status_code == 422
    assert c.get("/api/v1/sessions/nope/report.html").status_code == 404
    assert (
        c.post(
            "/api/v1/sessions/nope/reference", json={"kind": "polyline", "points": [[0, 0], [1, 1]]}
        ).status_code
        == 404
    )
    assert c.post("/api/v1/sessions/nope/reprocess", json={}).status_code == 404
    # tokens: none -> 401; the read token reads reports but cannot write
    assert c.get(f"{base}/report.json", headers={"authorization": ""}).status_code == 401
    assert c.get(f"{base}/report.json", headers=READ_AUTH).status_code == 200
    ok_ref = {"kind": "polyline", "points": [[0, 0], [1, 1]]}
    assert c.post(f"{base}/reference", json=ok_ref, headers=READ_AUTH).status_code == 403
    assert c.post(f"{base}/reprocess", json={}, headers=READ_AUTH).status_code == 403


def test_session_without_uwb_or_reference_gets_a_report_saying_so(server) -> None:
    c, _, _, _ = server
    r = c.get(f"/api/v1/sessions/{NO_UWB}/report.html")
    assert r.status_code == 200
    check_page(r.text)
    doc = c.get(f"/api/v1/sessions/{NO_UWB}/report.json").json()
    missing = " ".join(doc["missing"])
    assert "no reference set for this session" in missing
    assert "no UWB fixes in this session" in missing
    assert "no raw UWB ranges" in missing
    assert doc["data_quality"]["uwb"] is None
    assert doc["variants"][0]["summary"]["steps"] > 5  # 20 s of walking data still tracked
    assert "No UWB fixes in this session" in r.text and "no reference set" in r.text


def test_report_command_writes_the_same_report(server, tmp_path) -> None:
    from server.cli import main

    c, rec, store, tmp = server
    db = tmp / "data" / "h.db"
    ref = tmp_path / "truth.csv"
    ref.write_text(
        "time_ns,x,y\n"
        + "".join(f"{t},{x},{y}\n" for t, x, y in zip(rec.truth.t_ns, rec.truth.x, rec.truth.y, strict=True))
    )
    out, js = tmp_path / "r.html", tmp_path / "r.json"
    assert (
        main(["report", SID, "--db", str(db), "-o", str(out), "--json", str(js), "--reference", str(ref)])
        == 0
    )
    check_page(out.read_text())
    doc = json.loads(js.read_text())
    live = store.session_output(SID, LIVE)
    truth_xy = np.column_stack([rec.truth.x, rec.truth.y])
    for source in ("fused", "uwb", "pdr"):
        poses = sorted(live.by_source(source), key=lambda p: p.t_ns)
        t = np.array([p.t_ns for p in poses], dtype=np.int64)
        xy = np.array([[p.x, p.y] for p in poses])
        direct = accuracy.error_stats(accuracy.error_vs_time(t, xy, rec.truth.t_ns, truth_xy))
        assert doc["variants"][0]["accuracy"]["timed"][source]["mean"] == pytest.approx(
            direct.mean, rel=1e-12
        )
    assert main(["report", "nope", "--db", str(db), "-o", str(out)]) == 1
    assert main(["report", SID, "--db", str(tmp_path / "missing.db"), "-o", str(out)]) == 2
    bad = tmp_path / "bad.csv"
    bad.write_text("time_ns,x,y\n1,2\n")
    assert main(["report", SID, "--db", str(db), "-o", str(out), "--reference", str(bad)]) == 2


_json = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**70), 2**70)
    | st.floats(allow_nan=False)
    | st.text(max_size=5),
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.dictionaries(
            st.sampled_from(["kind", "points", "t_ns", "x", "y", "labels", "label", "z"]), inner, max_size=5
        )
    ),
    max_leaves=12,
)
_kinds = st.sampled_from(["polyline", "points", "track"])


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    body=_json,
    kind=_kinds,
    points=st.lists(st.lists(st.integers(-(2**70), 2**70) | st.floats(), max_size=3), max_size=4),
)
def test_any_reference_or_labels_body_gets_a_4xx_or_success_never_5xx(server, body, kind, points) -> None:
    c, _, _, _ = server
    for b in (
        body,
        {"kind": kind, "points": points},
        {"kind": kind, "t_ns": points, "x": points, "y": points},
    ):
        for route in ("reference", "labels"):
            # json.dumps writes NaN and Infinity as Python's json reader (the server's) accepts them
            r = c.post(
                f"/api/v1/sessions/{NO_UWB}/{route}",
                content=json.dumps(b),
                headers={"content-type": "application/json"},
            )
            assert r.status_code in (201, 400, 422), (route, b, r.text)
