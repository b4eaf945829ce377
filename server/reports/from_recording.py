"""A report straight from a simulated recording (``loggers.sim.Recording``), no store involved.

The simulator knows the truth, so its sessions get everything: the true track as the reference and
the true activity as labels. Used by the tests and handy for benchmarks:

    rec = simulate(paper_line(0), 0)
    data = input_from_recording(rec)             # runs the tracker with default settings
    Path("line.html").write_text(build_report(data).html)
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from server.reports.from_store import Processed, process_inputs, settings_with
from server.reports.model import (
    ActivityLabels,
    DataQualityInput,
    Reference,
    ReportInput,
    SessionMeta,
    VariantData,
)
from tracker.types import ImuChunk, Site, UwbFixes, UwbRanges


@dataclass
class RecordingInputs:
    """A recording shaped like ``server.store.SessionInputs`` (what :func:`process_inputs` reads)."""

    chunks: list[ImuChunk]
    fixes: UwbFixes | None
    ranges: UwbRanges | None
    site: Site | None
    clock_offset_ns: int = 0  # a recording's UWB times are in the phone's clock


def recording_inputs(rec: Any) -> RecordingInputs:
    """The tracker input a recording delivers: every IMU stream whole, its fixes and ranges (None if empty)."""
    return RecordingInputs(
        chunks=[c for c in rec.imu.values() if len(c)],
        fixes=rec.fixes if len(rec.fixes) else None,
        ranges=rec.ranges if len(rec.ranges) else None,
        site=rec.site,
    )


def truth_reference(rec: Any) -> Reference:
    """The true body-centre track (phone clock) as a timed reference."""
    t = rec.truth
    return Reference("track", np.column_stack([t.x, t.y]), t.t_ns, f"simulator truth ({rec.scenario.name})")


def truth_labels(rec: Any) -> ActivityLabels:
    """The true activity as change points."""
    act = np.asarray(rec.truth.activity).astype(str)
    change = np.concatenate([[0], np.flatnonzero(act[1:] != act[:-1]) + 1])
    return ActivityLabels(rec.truth.t_ns[change], tuple(act[change]))


def input_from_recording(
    rec: Any,
    variants: Mapping[str, Mapping[str, Any]] | None = None,
    processed: Sequence[tuple[str, Mapping[str, Any], Processed]] | None = None,
    reference: bool = True,
    labels: bool = True,
) -> ReportInput:
    """A ReportInput for a simulated recording.

    variants: name -> TrackerSettings overrides to run (default ``{"live": {}}``), or ``processed``:
    (name, overrides, result) already run. reference / labels: include the truth.
    """
    inputs = recording_inputs(rec)
    runs = list(processed or [])
    if not runs:
        for name, overrides in (variants or {"live": {}}).items():
            runs.append(
                (name, dict(overrides), process_inputs(inputs, settings_with(overrides), smooth=True))
            )
    vs = [
        VariantData(
            name=name,
            tracks={s: p.output.on_site(s) for s in ("fused", "pdr", "uwb", "smoothed")},
            steps=p.output.steps,
            events=p.output.events,
            settings=overrides,
            counters=p.counters,
            magcal_state=p.magcal_state,
        )
        for name, overrides, p in runs
    ]
    quality = DataQualityInput.from_inputs(inputs)
    return ReportInput(
        meta=SessionMeta(
            session_id=f"sim-{rec.scenario.name}-{rec.seed}",
            person="simulated walker",
            device="simulated phone",
            tag=rec.tag_id,
            start_ns=rec.t_start_ns,
            duration_s=rec.duration_s,
        ),
        variants=vs,
        site=rec.site,
        quality=quality,
        reference=truth_reference(rec) if reference else None,
        labels=truth_labels(rec) if labels else None,
    )
