"""Proximity alerts (omlox CollisionEvent): a parked robot on walks with truth, moving robots,
stale robots, person–person alerts, and the uncertainty disc."""

from __future__ import annotations

import numpy as np
import pytest

from tests.safety_walks import line_walk, run, truth_proximity, warehouse_walk
from tracker.safety import CollisionEvent, PersonPose, RobotState, SafetyEvaluator, SafetySettings, pose_sigma
from tracker.units import NS_PER_S

MAX_ERROR_S = 1.0
#: An end is decided once the distance is proximity_end_tolerance_m (+ k·σ) past the threshold:
#: at the walks' ~1 m/s that is at most this long after the truth end (s).
MAX_END_DECISION_S = 1.5
T0 = 1_700_000_000 * NS_PER_S
#: The parked robot of the warehouse walk: in the first aisle, 0.9 m beside the walking line.
PARKED = RobotState("agv1", 0, 26.0, 8.0, radius_m=0.5)


def starts_and_ends(events: list) -> list[CollisionEvent]:
    return [e for e in events if isinstance(e, CollisionEvent) and e.collision_type != "colliding"]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_every_truth_start_and_end_near_a_parked_robot_is_reported_within_a_second(seed):
    walk = warehouse_walk(seed)
    ev = SafetyEvaluator()
    events = run(ev, walk, robots=[PARKED])
    thr = ev.settings.proximity_m + 0.5
    truth = truth_proximity(walk, PARKED.x, PARKED.y, thr)
    got = starts_and_ends(events)
    assert [e.collision_type for e in got] == [typ for typ, _ in truth] and truth
    for e, (typ, t) in zip(got, truth, strict=True):
        stamp = e.start_time_ns if typ == "collision_start" else e.end_time_ns
        assert abs(stamp - t) <= MAX_ERROR_S * NS_PER_S
        limit = MAX_ERROR_S if typ == "collision_start" else MAX_END_DECISION_S
        assert -MAX_ERROR_S * NS_PER_S <= e.time_ns - t <= limit * NS_PER_S
    end = got[-1]
    true_min = float(np.min(np.hypot(walk.x - PARKED.x, walk.y - PARKED.y)))
    assert abs(end.min_distance - true_min) < 0.6  # noise σ = 0.2 m per axis
    collidings = [e for e in events if isinstance(e, CollisionEvent) and e.collision_type == "colliding"]
    span_s = (got[1].time_ns - got[0].time_ns) / NS_PER_S
    assert (
        len(collidings) == int(span_s / ev.settings.colliding_interval_s)
        or len(collidings) == int(span_s) - 1
    )


def test_a_walk_past_the_robot_outside_the_threshold_raises_nothing():
    # 2.5 m threshold (2 m + 0.5 m radius), walking 3.6 m from the robot's centre
    for seed in range(5):
        assert (
            run(
                SafetyEvaluator(),
                line_walk(0, 3.6, 20, 3.6, seed=seed),
                robots=[RobotState("r", 0, 10.0, 0.0, radius_m=0.5)],
            )
            == []
        )


def test_a_robot_driving_at_a_still_person_starts_an_alert_at_the_threshold():
    ev = SafetyEvaluator()
    person = PersonPose("p", T0, 0.0, 0.0, 0.05)
    out = []
    for k in range(100):
        t = T0 + k * NS_PER_S // 10
        out += ev.update(
            t, [person] if k == 0 else [], [RobotState("r", t, 10.05 - 0.1 * k, 0.0, radius_m=0.3)]
        )
    (start,) = [e for e in out if e.collision_type == "collision_start"]
    # threshold 2.3 m, minus the 2σ = 0.1 m disc: the robot is at 10.05 - 0.1 k < 2.4 m first at k = 77
    assert start.time_ns == T0 + 77 * NS_PER_S // 10
    assert start.to_omlox()["collisions"] == [
        {"id": "p", "object_type": "person"},
        {"id": "r", "object_type": "robot"},
    ]


def test_a_robot_that_stops_reporting_ends_its_alerts():
    ev = SafetyEvaluator()
    (start,) = ev.update(T0, [PersonPose("p", T0, 0, 0)], [RobotState("r", T0, 1, 0)])
    assert start.collision_type == "collision_start"
    assert ev.in_alert() == {"p", "r"}
    assert ev.update(T0 + 4 * NS_PER_S, [], []) == []
    (end,) = ev.update(T0 + 6 * NS_PER_S, [], [])
    assert (end.collision_type, end.end_time_ns) == ("collision_end", T0)
    assert ev.robots() == [] and ev.in_alert() == set()


def test_person_person_alerts_are_off_unless_switched_on():
    a, b = PersonPose("a", T0, 0, 0), PersonPose("b", T0, 0.8, 0)
    assert SafetyEvaluator().update(T0, [a, b]) == []
    (ev,) = SafetyEvaluator(SafetySettings(person_proximity_m=1.5)).update(T0, [b, a])
    assert ev.collision_type == "collision_start"
    assert ev.to_omlox()["collisions"] == [
        {"id": "a", "object_type": "person"},
        {"id": "b", "object_type": "person"},
    ]


def test_an_uncertain_person_is_in_an_alert_sooner():
    robot = RobotState("r", T0, 0, 0, radius_m=0.5)
    far = PersonPose("p", T0, 2.8, 0, 0.05)  # 2.8 m from the centre: 0.3 m outside the 2.5 m threshold
    assert SafetyEvaluator().update(T0, [far], [robot]) == []
    unsure = PersonPose("p", T0, 2.8, 0, 0.3)
    (ev,) = SafetyEvaluator().update(T0, [unsure], [robot])
    assert ev.collision_type == "collision_start" and ev.center_distance == pytest.approx(2.8)


def test_pose_sigma_is_the_larger_axis_of_the_position_covariance():
    assert pose_sigma(np.diag([0.04, 0.09, 1.0])) == pytest.approx(0.3)
    assert np.isnan(pose_sigma(np.full((3, 3), np.nan)))


def test_collision_end_has_the_omlox_fields():
    ev = SafetyEvaluator()
    ev.update(T0, [PersonPose("p", T0, 0, 0, 0.0)], [RobotState("r", T0, 1.0, 0)])
    (end,) = ev.update(T0, [PersonPose("p", T0 + NS_PER_S, 5.0, 0, 0.0)], [])
    d = end.to_omlox()
    assert d["collision_type"] == "collision_end"
    assert d["start_time"] == "2023-11-14T22:13:20.000Z" and d["end_time"] == "2023-11-14T22:13:21.000Z"
    assert d["center_distance"] == pytest.approx(4.0) and d["properties"]["min_distance"] == pytest.approx(
        1.0
    )
    assert d["time_ns"] == T0 + NS_PER_S


def test_report_tables_from_stored_events_give_dwell_and_near_misses():
    from tests.test_fences import warehouse_fences
    from tracker.safety import FenceEvent, event_from_omlox, near_misses, zone_table

    walk = warehouse_walk(0)
    events = run(SafetyEvaluator(fences=warehouse_fences()), walk, robots=[PARKED])
    back = [event_from_omlox(e.to_omlox()) for e in events]  # as the store gives them back
    rows = {r.fence_id: r for r in zone_table(back, until_ns=int(walk.t_ns[-1]))}
    exits = [
        e
        for e in events
        if isinstance(e, FenceEvent) and e.event_type == "region_exit" and e.fence_id == "cross"
    ]
    assert rows["cross"].entries == 3 and rows["cross"].kind == "danger" and rows["cross"].persons == ("p1",)
    assert rows["cross"].total_dwell_s == pytest.approx(sum(e.dwell_s for e in exits), abs=0.01)
    assert rows["cross"].longest_dwell_s == pytest.approx(max(e.dwell_s for e in exits), abs=0.01)
    assert rows["dock"].entries == 2  # the walk ends in the dock: the open stay counts to the end
    (nm,) = near_misses(back)
    end = [e for e in events if isinstance(e, CollisionEvent) and e.collision_type == "collision_end"][0]
    assert (nm.person_id, nm.other_id, nm.other_type) == ("p1", "agv1", "robot")
    assert nm.min_distance_m == pytest.approx(end.min_distance, abs=1e-4) and nm.duration_s > 1.0
