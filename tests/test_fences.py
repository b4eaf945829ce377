"""Fences: validation of omlox Fence bodies, signed distances, and the hysteresis on walks with truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.safety_walks import line_walk, run, truth_fence_crossings, warehouse_walk
from tracker.safety import (
    Fence,
    FenceError,
    FenceEvent,
    FenceGeometry,
    PersonPose,
    SafetyEvaluator,
    SafetySettings,
    fences_from_site_zones,
    parse_fence,
)
from tracker.units import NS_PER_S

#: Largest allowed error (s) between a truth crossing and the event's entry_time / exit_time, and
#: between a truth entry and the entry's report.
MAX_ERROR_S = 1.0
#: An exit is decided once the position is exit_tolerance (+ k·σ for danger kinds) outside; at the
#: walks' slowest crossing speed (~0.9 m/s) that is at most this long after the truth crossing (s).
MAX_EXIT_DECISION_S = 1.5
#: Without hysteresis and without the uncertainty disc (pure point-in-polygon).
NO_HYSTERESIS = SafetySettings(
    exit_tolerance_m=0.0, tolerance_timeout_s=0.0, exit_delay_s=0.0, uncertain_kinds=()
)


def square(fid: str = "f", kind: str = "work", **extra: object) -> Fence:
    return parse_fence(
        fid,
        {
            "region": {"type": "Polygon", "coordinates": [[[0, 0], [20, 0], [20, 5], [0, 5]]]},
            "kind": kind,
            **extra,
        },
    )


def warehouse_fences() -> list[Fence]:
    return [
        parse_fence(
            "cross",
            {
                "name": "cross aisle",
                "region": {
                    "type": "Polygon",
                    "coordinates": [[[18, 5], [22, 5], [22, 19], [18, 19], [18, 5]]],
                },
                "kind": "danger",
            },
        ),
        parse_fence(
            "dock",
            {
                "region": {"type": "Polygon", "coordinates": [[[0, 0], [5, 0], [5, 4], [0, 4]]]},
                "kind": "work",
            },
        ),
        parse_fence(
            "charger",
            {"region": {"type": "Point", "coordinates": [37, 10]}, "radius": 1.5, "kind": "restricted"},
        ),
    ]


# --- validation ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("body", "field"),
    [
        (
            {"region": {"type": "Polygon", "coordinates": [[[0, 0], [4, 4], [4, 0], [0, 4]]]}},
            "region.coordinates",
        ),
        ({"region": {"type": "Polygon", "coordinates": [[[0, 0], [4, 0], [0, 0]]]}}, "region.coordinates[0]"),
        (
            {"region": {"type": "Polygon", "coordinates": [[[0, 0], [4, 0], [4, float("nan")], [0, 4]]]}},
            "region.coordinates[0][2][1]",
        ),
        (
            {"region": {"type": "Polygon", "coordinates": [[[0, 0], [4, 0], [4, float("inf")], [0, 4]]]}},
            "region.coordinates[0][2][1]",
        ),
        (
            {
                "region": {"type": "Polygon", "coordinates": [[[0, 0], [4, 0], [4, 4]]]},
                "exit_tolerance": -0.1,
            },
            "exit_tolerance",
        ),
        (
            {
                "region": {"type": "Polygon", "coordinates": [[[0, 0], [4, 0], [4, 4]]]},
                "tolerance_timeout": -1,
            },
            "tolerance_timeout",
        ),
        (
            {"region": {"type": "Polygon", "coordinates": [[[0, 0], [4, 0], [4, 4]]]}, "exit_delay": "soon"},
            "exit_delay",
        ),
        ({"region": {"type": "Point", "coordinates": [1, 2]}}, "radius"),
        ({"region": {"type": "Point", "coordinates": [1, 2]}, "radius": -2}, "radius"),
        ({"region": {"type": "LineString", "coordinates": [[0, 0], [1, 1]]}}, "region.type"),
        (
            {"region": {"type": "Polygon", "coordinates": [[[0, 0], [4, 0], [4, 4]]]}, "crs": "EPSG:4326"},
            "crs",
        ),
        ({}, "region"),
        ({"region": {"type": "Polygon", "coordinates": [[[0, 0], [4, 0], [4, 4]]]}, "kind": ""}, "kind"),
    ],
)
def test_bad_fence_body_is_rejected_naming_the_field(body, field):
    with pytest.raises(FenceError) as e:
        parse_fence("f", body)
    assert e.value.field == field
    assert str(e.value).startswith(f"{field}: ")
    assert isinstance(e.value, ValueError)


def test_self_intersecting_polygon_says_so():
    with pytest.raises(FenceError, match="self-intersecting"):
        parse_fence("f", {"region": {"type": "Polygon", "coordinates": [[[0, 0], [4, 4], [4, 0], [0, 4]]]}})


def test_fence_round_trips_through_its_omlox_form():
    f = parse_fence(
        "f",
        {
            "name": "press",
            "region": {"type": "Polygon", "coordinates": [[[0, 0], [4, 0], [4, 4], [0, 4]]]},
            "kind": "danger",
            "exit_tolerance": 0.2,
            "properties": {"owner": "ops"},
        },
    )
    again = parse_fence("f", f.to_omlox())
    assert again == f
    assert f.to_omlox()["region"]["coordinates"][0][0] == f.to_omlox()["region"]["coordinates"][0][-1]


def test_site_zones_become_fences_and_a_bad_zone_names_its_index():
    fences = fences_from_site_zones(
        [
            {"name": "dock", "polygon": [[0, 8], [5, 8], [5, 12], [0, 12]]},
            {"name": "press", "kind": "danger", "polygon": [[6, 0], [8, 0], [8, 2]]},
        ]
    )
    assert [(f.id, f.kind) for f in fences] == [("zone:dock", "zone"), ("zone:press", "danger")]
    with pytest.raises(FenceError) as e:
        fences_from_site_zones(
            [
                {"name": "ok", "polygon": [[0, 0], [1, 0], [1, 1]]},
                {"name": "bad", "polygon": [[0, 0], [1, 0]]},
            ]
        )
    assert e.value.field == "zones[1].polygon"


def test_settings_reject_a_negative_tolerance():
    with pytest.raises(ValueError, match="exit_tolerance_m"):
        SafetySettings(exit_tolerance_m=-1.0)


# --- geometry --------------------------------------------------------------------------------------


def test_signed_distance_matches_shapely_inside_and_outside_with_a_hole():
    f = parse_fence(
        "h",
        {
            "region": {
                "type": "Polygon",
                "coordinates": [[[0, 0], [10, 0], [10, 10], [0, 10]], [[4, 4], [6, 4], [6, 6], [4, 6]]],
            }
        },
    )
    c = parse_fence("c", {"region": {"type": "Point", "coordinates": [20, 5]}, "radius": 2.0})
    rng = np.random.default_rng(3)
    x, y = rng.uniform(-3, 25, 500), rng.uniform(-3, 13, 500)
    d = FenceGeometry([f, c]).signed_distance(x, y)
    import shapely

    poly = f.shape()
    for k in range(x.size):
        p = shapely.Point(x[k], y[k])
        expect = -poly.exterior.distance(p) if poly.contains(p) else poly.distance(p)
        if poly.contains(p):
            expect = -min(
                poly.exterior.distance(p), *(shapely.LinearRing(r.coords).distance(p) for r in poly.interiors)
            )
        assert d[k, 0] == pytest.approx(expect, abs=1e-9)
        assert d[k, 1] == pytest.approx(math.hypot(x[k] - 20, y[k] - 5) - 2.0, abs=1e-9)


# --- walks with ground truth -------------------------------------------------------------------


def match(events: list[FenceEvent], truth: list[tuple[str, str, int]]) -> tuple[list[float], list[float]]:
    """For each truth crossing the one event of its fence and type nearest in time: (stamp error,
    report delay) in s. Fails when an event is missing or there are more events than crossings."""
    assert len(events) == len(truth), (len(events), len(truth))
    stamp_err, delay = [], []
    for fid, typ, t in truth:
        cands = [e for e in events if e.fence_id == fid and e.event_type == typ]
        assert cands, (fid, typ)
        stamps = [e.entry_time_ns if typ == "region_entry" else e.exit_time_ns for e in cands]
        k = int(np.argmin([abs(s - t) for s in stamps]))
        stamp_err.append((stamps[k] - t) / NS_PER_S)
        delay.append((cands[k].time_ns - t) / NS_PER_S)
    return stamp_err, delay


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_every_truth_entry_and_exit_of_the_warehouse_walk_is_reported_within_a_second(seed):
    walk = warehouse_walk(seed)
    fences = warehouse_fences()
    events = [e for e in run(SafetyEvaluator(fences=fences), walk) if isinstance(e, FenceEvent)]
    truth = truth_fence_crossings(walk, FenceGeometry(fences))
    assert len(truth) >= 10
    stamp_err, delay = match(events, truth)
    assert max(abs(e) for e in stamp_err) <= MAX_ERROR_S
    for (_, typ, _), dl in zip(truth, delay, strict=True):
        assert -MAX_ERROR_S <= dl <= (MAX_ERROR_S if typ == "region_entry" else MAX_EXIT_DECISION_S)
    # dwell on exit is exit_time - entry_time
    for e in events:
        if e.event_type == "region_exit":
            assert e.dwell_s == pytest.approx((e.exit_time_ns - e.entry_time_ns) / NS_PER_S)


@pytest.mark.parametrize("kind", ["work", "danger"])
@pytest.mark.parametrize("inside_m", [0.3, 0.5])
def test_a_walk_along_just_inside_an_edge_gives_one_entry_and_one_exit(kind, inside_m):
    for seed in range(5):
        walk = line_walk(-3, 5 - inside_m, 23, 5 - inside_m, seed=seed)
        events = run(SafetyEvaluator(fences=[square(kind=kind)]), walk)
        stamp_err, _ = match(events, truth_fence_crossings(walk, FenceGeometry([square(kind=kind)])))
        assert [e.event_type for e in events] == ["region_entry", "region_exit"]
        assert max(abs(e) for e in stamp_err) <= MAX_ERROR_S


def test_a_walk_along_outside_an_edge_gives_no_event():
    # 1 m outside a work area; 1.5 m outside a danger zone (its boundary grows by k·σ = 0.4 m)
    for seed in range(5):
        assert (
            run(SafetyEvaluator(fences=[square(kind="work")]), line_walk(-3, 6.0, 23, 6.0, seed=seed)) == []
        )
        assert (
            run(SafetyEvaluator(fences=[square(kind="danger")]), line_walk(-3, 6.5, 23, 6.5, seed=seed)) == []
        )


def flaps(settings: SafetySettings, kind: str, seeds: range) -> float:
    """Mean number of events beyond one entry and one exit, walking exactly along an edge."""
    extra = [
        len(run(SafetyEvaluator(settings, [square(kind=kind)]), line_walk(-3, 5.0, 23, 5.0, seed=s))) - 2
        for s in seeds
    ]
    return float(np.mean(extra))


def test_hysteresis_stops_flapping_along_an_edge():
    with_h = flaps(SafetySettings(), "work", range(10))
    without = flaps(NO_HYSTERESIS, "work", range(10))
    print(
        f"flapping along an edge, extra events per 26 m walk: with hysteresis {with_h:.1f}, without {without:.1f}"
    )
    assert without >= 10
    assert with_h <= 1.0


def test_exit_delay_waits_for_a_position_back_inside():
    f = square(exit_tolerance=0.0, tolerance_timeout=0.0, exit_delay=0.5)
    ev = SafetyEvaluator(SafetySettings(uncertain_kinds=()), [f])
    t0 = 1_700_000_000 * NS_PER_S
    ms = NS_PER_S // 1000
    assert [e.event_type for e in ev.update(t0, [PersonPose("p", t0, 10, 2)])] == ["region_entry"]
    assert ev.update(t0, [PersonPose("p", t0 + 100 * ms, 10, 6)]) == []  # out: exit due
    assert ev.update(t0, [PersonPose("p", t0 + 400 * ms, 10, 6)]) == []  # still waiting
    assert ev.update(t0, [PersonPose("p", t0 + 500 * ms, 10, 4)]) == []  # back in: cancelled
    assert ev.update(t0, [PersonPose("p", t0 + 700 * ms, 10, 6)]) == []
    (out,) = ev.update(t0, [PersonPose("p", t0 + 1200 * ms, 10, 6)])
    assert (out.event_type, out.exit_time_ns, out.time_ns) == ("region_exit", t0 + 700 * ms, t0 + 1200 * ms)
    assert out.dwell_s == pytest.approx(0.7)


def test_an_uncertain_person_is_inside_a_danger_zone_sooner_and_a_work_area_not():
    t0 = 1_700_000_000 * NS_PER_S
    for kind, expect in (("danger", ["region_entry"]), ("work", [])):
        ev = SafetyEvaluator(fences=[square(kind=kind)])
        # 0.3 m outside the top edge with σ = 0.2 m: inside the 2σ disc
        assert [e.event_type for e in ev.update(t0, [PersonPose("p", t0, 10, 5.3, 0.2)])] == expect
    ev = SafetyEvaluator(fences=[square(kind="danger")])
    assert ev.update(t0, [PersonPose("p", t0, 10, 5.3, 0.1)]) == []  # 2σ = 0.2 m does not reach


def test_events_do_not_depend_on_how_positions_are_batched():
    walk = warehouse_walk(0)
    fences = warehouse_fences()
    one_by_one = run(SafetyEvaluator(fences=fences), walk)
    ev = SafetyEvaluator(fences=fences)
    batched = []
    poses = [
        PersonPose("p1", int(t), float(x), float(y), 0.2)
        for t, x, y in zip(walk.est_t_ns, walk.est_x, walk.est_y, strict=True)
    ]
    for k in range(0, len(poses), 7):
        for p in poses[k : k + 3]:  # several updates per tick, then an update with nothing new
            batched += ev.update(p.t_ns, [p])
        batched += ev.update(poses[min(k + 6, len(poses) - 1)].t_ns, [])
        batched += ev.update(0, poses[k + 3 : k + 7][::-1])  # several poses of one person in one call
    assert [e.to_omlox() for e in batched] == [e.to_omlox() for e in one_by_one]


def test_a_changed_fence_applies_to_people_already_tracked():
    t0 = 1_700_000_000 * NS_PER_S
    ev = SafetyEvaluator(fences=[square()])
    assert [e.event_type for e in ev.update(t0, [PersonPose("p", t0, 10, 2)])] == ["region_entry"]
    moved = parse_fence(
        "f", {"region": {"type": "Polygon", "coordinates": [[[30, 0], [40, 0], [40, 5], [30, 5]]]}}
    )
    ev.set_fences([moved])
    (out,) = ev.update(t0, [PersonPose("p", t0 + NS_PER_S, 10, 2)])
    assert (out.event_type, out.fence_id) == ("region_exit", "f")
    assert ev.inside("p") == []
    ev.set_fences([])
    assert ev.update(t0, [PersonPose("p", t0 + 2 * NS_PER_S, 35, 2)]) == []


def test_fence_event_has_the_omlox_fields():
    t0 = 1_700_000_000 * NS_PER_S
    ev = SafetyEvaluator(fences=[square(kind="danger")])
    (entry,) = ev.update(t0, [PersonPose("w1", t0, 10, 2, 0.1)])
    (exit_,) = ev.update(t0, [PersonPose("w1", t0 + 5 * NS_PER_S, 10, 9, 0.1)])
    d = exit_.to_omlox()
    assert set(d) >= {
        "id",
        "fence_id",
        "event_type",
        "trackable_id",
        "entry_time",
        "exit_time",
        "time_ns",
        "properties",
    }
    assert d["event_type"] == "region_exit" and d["trackable_id"] == "w1" and d["fence_id"] == "f"
    assert d["entry_time"] == "2023-11-14T22:13:20.000Z" and d["exit_time"] == "2023-11-14T22:13:25.000Z"
    assert d["properties"] == {"kind": "danger", "fence_name": "f", "dwell_s": 5.0}
    assert entry.to_omlox()["event_type"] == "region_entry" and "exit_time" not in entry.to_omlox()
    assert entry.id != exit_.id
