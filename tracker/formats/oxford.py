"""Oxford step-counter CSV (no header): ``t_ns_since_boot,ax,ay,az,app_steps,truth_steps[,hw_steps]``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tracker.formats.common import (
    PhoneRecording,
    Row,
    column,
    require_fields,
    sorted_chunk,
)


def read_oxford(path: Path, text: str) -> PhoneRecording:
    spath = str(path)
    rows: list[Row] = [(no, line.split(",")) for no, line in enumerate(text.splitlines(), 1) if line.strip()]
    expected = "'timestamp_ns,acc_x,acc_y,acc_z,app_steps,truth_steps[,hw_steps]' (Oxford step-counter CSV)"
    require_fields(spath, rows, 6, expected, ",")
    t = column(spath, rows, 0, "i", "timestamp (ns since boot)")
    xyz = np.column_stack(
        [column(spath, rows, k, "f", f"acc {c}") for k, c in zip((1, 2, 3), "xyz", strict=True)]
    )
    app = column(spath, rows, 4, "f", "the app's step count")
    truth = column(spath, rows, 5, "f", "the ground-truth step count")
    # An all-zero gravity-included sample is impossible: the sensor's start-up placeholder.
    valid = np.any(xyz != 0.0, axis=1)
    invalid = int(len(t) - np.count_nonzero(valid))
    chunk, dups, back = sorted_chunk("totalacceleration", t[valid], xyz[valid])
    return PhoneRecording(
        path=spath,
        kind="oxford",
        chunks={"totalacceleration": chunk},
        session_id=path.stem,
        truth_steps=int(truth[-1] - truth[0]),
        app_steps=int(app[-1] - app[0]),
        duplicates=dups,
        backwards=back,
        invalid=invalid,
        platform="android",
    )
