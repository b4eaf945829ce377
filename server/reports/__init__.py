"""Session reports: the paper's Section V for one session, as one self-contained HTML page and JSON.

Pure part: :func:`build_report` turns a :class:`ReportInput` (plain values) into a :class:`Report`.
Store part: :mod:`server.reports.from_store` reads a session from the store into a ReportInput.

Modules: :mod:`.model` (the input values), :mod:`.settings` (``ReportSettings``), :mod:`.build`
(``build_report``: the JSON document), :mod:`.sections` (one function per section), :mod:`.common`
(helpers they share), :mod:`.report_figures` (which figures a report shows), :mod:`.figures`
(drawing one figure), :mod:`.render` (the HTML page), :mod:`.from_store` / :mod:`.from_recording`
(inputs from the store or from recording files).
"""

from __future__ import annotations

from server.reports.build import Report, ReportSettings, build_report, report_json
from server.reports.model import (
    ActivityLabels,
    DataQualityInput,
    Reference,
    ReportInput,
    SessionMeta,
    Track,
    VariantData,
)

__all__ = [
    "ActivityLabels",
    "DataQualityInput",
    "Reference",
    "Report",
    "ReportInput",
    "ReportSettings",
    "SessionMeta",
    "Track",
    "VariantData",
    "build_report",
    "report_json",
]
