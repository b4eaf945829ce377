"""The report page: the Jinja template, its number filters and the figure slots."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jinja2

from server.reports import figures
from server.reports.model import TRACKS

TEMPLATES = Path(__file__).parent / "templates"


def _fmt(v: Any, digits: int = 2) -> str:
    """A number for the page: fixed digits, '—' for missing."""
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return f"{v:,}"
    if isinstance(v, float):
        out = f"{v:.{digits}f}"
        return out[1:] if out.startswith("-") and float(out) == 0 else out  # no "-0.00"
    return str(v)


def _pct(v: Any) -> str:
    return "—" if v is None else f"{100 * float(v):.1f} %"


_ENV = jinja2.Environment(
    loader=jinja2.FileSystemLoader(TEMPLATES),
    autoescape=jinja2.select_autoescape(["html", "j2"]),
    undefined=jinja2.StrictUndefined,
    trim_blocks=True,
    lstrip_blocks=True,
)
_ENV.filters["num"] = _fmt
_ENV.filters["pct"] = _pct


#: Every figure the page may show (absent ones are None).
FIGURE_KEYS = (
    "trajectory",
    "error_vs_time",
    "error_cdf",
    "activity",
    "learning",
    "magcal",
    "intervals",
    "residuals",
    "variants",
    "variants_cdf",
)


def _render(doc: dict[str, Any], figs: Mapping[str, str]) -> str:
    return _ENV.get_template("report.html.j2").render(
        r=doc,
        fig={k: figs.get(k) for k in FIGURE_KEYS},
        sources=TRACKS,
        source_label={k: v[1] for k, v in figures.SOURCE_STYLE.items()},
    )
