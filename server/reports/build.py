"""Build a session report (the paper's Section V for one session) from plain values.

``build_report(data: ReportInput) -> Report``: pure and deterministic (no store, no clock, no network).
``Report.json`` holds every number; ``Report.html`` is one self-contained page (figures inline as
base64 PNG, CSS inline, no external URL) rendered from the same numbers.

The error numbers come from :mod:`tracker.accuracy` and are not recomputed here; this module decides
*what* is compared with what (which source, which reference, which instants) and lays it out:
the sections in :mod:`server.reports.sections`, the figures in :mod:`server.reports.report_figures`,
the page in :mod:`server.reports.render`.

Two ways of scoring a track (issue 2): the paper's *path error* (distance from each estimate to the
reference path, regardless of time; Tables III–IV) and the *timed error* (distance to where the person
truly was at the estimate's time), which needs a timed reference track.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from typing import Any

from server.reports.common import NS, _clean, _span
from server.reports.model import SOURCES, ReportInput
from server.reports.render import _render
from server.reports.report_figures import _figures
from server.reports.safety_section import safety
from server.reports.sections import accuracy, activity, data_quality, learning, summary
from server.reports.settings import ReportSettings

__all__ = ["Report", "ReportSettings", "build_report", "report_json"]

#: Version of the JSON layout; bump when a key changes meaning.
REPORT_VERSION = 1


@dataclass(frozen=True)
class Report:
    """A built report: ``html`` (one self-contained page) and ``json`` (the same numbers, JSON-ready)."""

    html: str
    json: dict[str, Any]

    def json_text(self, indent: int | None = 2) -> str:
        """The JSON as text (NaN and infinities already replaced by null)."""
        return json.dumps(self.json, indent=indent, allow_nan=False)


def _iso(t_ns: int | None) -> str | None:
    if t_ns is None:
        return None
    return datetime.fromtimestamp(t_ns / NS, tz=UTC).isoformat(timespec="seconds")


def _strip_private(d: Any) -> Any:
    """Drop keys starting with '_' (raw arrays kept only for figures)."""
    if isinstance(d, Mapping):
        return {k: _strip_private(x) for k, x in d.items() if not str(k).startswith("_")}
    if isinstance(d, list):
        return [_strip_private(x) for x in d]
    return d


def _compute(data: ReportInput, rs: ReportSettings) -> tuple[dict[str, Any], dict[str, Any], int, int]:
    """(JSON document, raw sections for the figures, start ns, end ns)."""
    if not data.variants:
        raise ValueError("a report needs at least one variant (the session's tracker output)")
    start_or_none, end_or_none = _span(data)
    missing: list[str] = []
    if start_or_none is None or end_or_none is None:
        start = end = 0
        missing.append("no data at all in this session")
    else:
        start, end = start_or_none, end_or_none
    t0 = start
    variants = []
    for v in data.variants:
        sec = {
            "name": v.name,
            "summary": summary(v, start, end, data),
            "accuracy": accuracy(v, data, rs, t0),
            "activity": activity(v, data, rs, start, max(end, start + 1)),
            "learning": learning(v, rs, t0),
        }
        variants.append(sec)
    sections: dict[str, Any] = {
        "variants": variants,
        "data_quality": data_quality(data, data.variants[0], rs, t0),
        "safety": safety(data, start, end),
    }
    main = variants[0]
    if data.reference is None:
        missing.append(main["accuracy"]["missing"])
    if data.labels is None:
        missing.append(main["activity"]["missing"])
    missing += sections["data_quality"]["missing"]
    for s in main["accuracy"].get("missing_sources", []):
        missing.append(f"no {s} track in this session: its errors are not shown")
    if data.reference is None:
        missing += [f"no {s} track in this session" for s in SOURCES if not len(data.variants[0].track(s))]
    if data.site is None:
        missing.append("no site (anchors, racks) known: the plan shows the tracks only")
    if data.variants[0].magcal_state is None:
        missing.append("the magnetometer was never calibrated (no calibration ellipse)")
    if not data.variants[0].steps:
        missing.append("no steps detected")
    m = data.meta
    doc: dict[str, Any] = {
        "report_version": REPORT_VERSION,
        "session": {
            "id": m.session_id,
            "person": m.person,
            "device": m.device,
            "tag": m.tag,
            "start_ns": start,
            "start_utc": _iso(start),
            "duration_s": (end - start) / NS,
        },
        "site": None
        if data.site is None
        else {
            "name": data.site.name,
            "anchors": len(data.site.anchors),
            "racks": len(data.site.racks),
        },
        "missing": missing,
        "variants": _strip_private(variants),
        "data_quality": _strip_private(sections["data_quality"]),
        "safety": sections["safety"],
        "settings": asdict(rs),
    }
    return _clean(doc), sections, start, end


def report_json(data: ReportInput, settings: ReportSettings | None = None) -> dict[str, Any]:
    """Only the numbers (what ``build_report(data).json`` holds), without drawing any figure."""
    return _compute(data, settings or ReportSettings())[0]


def build_report(data: ReportInput, settings: ReportSettings | None = None) -> Report:
    """The report of one session: every number in ``.json``, the page in ``.html``.

    A session without UWB, without a reference, without labels or without any track still gets a
    report; ``json["missing"]`` and the page say what could not be computed and why.
    """
    rs = settings or ReportSettings()
    doc, sections, start, end = _compute(data, rs)
    figs = _figures(data, sections, rs, start, end) if start != end else {}
    html = _render(doc, figs)
    return Report(html=html, json=doc)
