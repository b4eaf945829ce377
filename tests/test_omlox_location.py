"""The omlox-style Location object of a pose (server/runtime/omlox.py): what the stream and the
safety service get for every pose."""

from __future__ import annotations

import math

import numpy as np

from server.runtime.omlox import location
from tracker.types import Pose

T = 1_700_000_000_123_456_789  # 2023-11-14T22:13:20.123456789Z


def _pose(cov: np.ndarray | None = None, heading: float = 0.5) -> Pose:
    p = Pose(T, 1.234567, -2.5, heading, "fused", "motion", trigger="uwb")
    return p if cov is None else Pose(T, 1.234567, -2.5, heading, "fused", "motion", trigger="uwb", cov=cov)


def test_the_accuracy_is_the_root_of_the_larger_eigenvalue_of_the_position_covariance() -> None:
    rng = np.random.default_rng(5)
    for _ in range(500):
        a = rng.normal(size=(3, 3))
        cov = a @ a.T * rng.uniform(1e-4, 10.0)
        want = math.sqrt(max(float(np.linalg.eigvalsh(cov[:2, :2]).max()), 0.0))
        assert location("p", _pose(cov))["accuracy"] == round(want, 4)
    # a diagonal one: the larger variance; an unknown one (a uwb pose's NaN): no accuracy
    assert location("p", _pose(np.diag([0.04, 0.09, 1.0])))["accuracy"] == 0.3
    assert "accuracy" not in location("p", _pose())


def test_a_location_carries_the_pose_its_times_and_its_heading_in_degrees() -> None:
    loc = location("alice", _pose(heading=-math.pi / 2), sent_ns=T + 2_000_000_000)
    assert loc["position"] == {"type": "Point", "coordinates": [1.2346, -2.5]}
    assert loc["timestamp_generated"] == "2023-11-14T22:13:20.123Z"
    assert loc["timestamp_sent"] == "2023-11-14T22:13:22.123Z"
    assert loc["true_heading"] == 270.0
    assert loc["properties"] == {
        "person_id": "alice",
        "source": "fused",
        "activity": "motion",
        "trigger": "uwb",
        "time_ns": T,
    }
    assert "true_heading" not in location("alice", _pose(heading=float("nan")))
