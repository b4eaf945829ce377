"""Output codecs: tracker poses, steps and events <-> the compact blobs of the ``outputs`` table.

Each chunk is one :func:`server.codec.pack` of column arrays; unpacking gives back the same values
bit for bit (times int64 ns, positions m, headings rad, covariances as (3, 3)).
"""

from __future__ import annotations

import json

import numpy as np

from server import codec
from tracker.types import Pose, StepEvent, TrackerEvent


def pack_poses(poses: list[Pose]) -> bytes:
    return codec.pack(
        {
            "t": np.array([p.t_ns for p in poses], dtype=np.int64),
            "xyh": np.array([(p.x, p.y, p.heading) for p in poses], dtype=np.float64).reshape(-1, 3),
            "lb": np.array([(p.step_length, p.beta) for p in poses], dtype=np.float64).reshape(-1, 2),
            "cov": np.array([p.cov for p in poses], dtype=np.float64).reshape(-1, 9),
            "source": [p.source for p in poses],
            "activity": [p.activity for p in poses],
            "trigger": [p.trigger for p in poses],
        }
    )


def unpack_poses(blob: bytes) -> list[Pose]:
    a = codec.unpack(blob)
    return [
        Pose(
            t_ns=int(a["t"][i]),
            x=float(a["xyh"][i, 0]),
            y=float(a["xyh"][i, 1]),
            heading=float(a["xyh"][i, 2]),
            source=a["source"][i],
            activity=a["activity"][i],
            step_length=float(a["lb"][i, 0]),
            beta=float(a["lb"][i, 1]),
            cov=a["cov"][i].reshape(3, 3).copy(),
            trigger=a["trigger"][i],
        )
        for i in range(len(a["t"]))
    ]


def pack_steps(steps: list[StepEvent]) -> bytes:
    return codec.pack(
        {
            "t0": np.array([s.t_start_ns for s in steps], dtype=np.int64),
            "t1": np.array([s.t_end_ns for s in steps], dtype=np.int64),
            "v": np.array([[s.a_max, s.a_min, s.omega_mean, s.length_m] for s in steps]).reshape(-1, 4),
            "n": np.array([s.samples for s in steps], dtype=np.int64),
        }
    )


def unpack_steps(blob: bytes) -> list[StepEvent]:
    a = codec.unpack(blob)
    return [
        StepEvent(int(a["t0"][i]), int(a["t1"][i]), *map(float, a["v"][i]), samples=int(a["n"][i]))
        for i in range(len(a["t0"]))
    ]


def pack_events(events: list[TrackerEvent]) -> bytes:
    return codec.pack(
        {
            "t": np.array([e.t_ns for e in events], dtype=np.int64),
            "event": [e.event for e in events],
            "value": [json.dumps(e.value) for e in events],
        }
    )


def unpack_events(blob: bytes) -> list[TrackerEvent]:
    a = codec.unpack(blob)
    return [
        TrackerEvent(int(a["t"][i]), a["event"][i], json.loads(a["value"][i])) for i in range(len(a["t"]))
    ]
