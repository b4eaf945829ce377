"""``humantrack report SESSION --db PATH -o FILE.html [--reference REF] [--labels FILE] [--json FILE]``.

Writes a stored session's report (the same page as ``GET /api/v1/sessions/{id}/report.html``) from
the SQLite store, without a running server.

REF is a reference file: JSON as the reference route takes it (``{"kind": "polyline"|"points"|"track",
...}``), or CSV with a header: ``x,y`` (a polyline) or ``time_ns,x,y`` (a timed track; add
``--reference-kind points`` for timed points). ``--save-reference`` also stores it with the session.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

from server.reports import Reference, build_report
from server.reports import from_store as fs
from server.reports.model import ActivityLabels


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("session", help="session id (as GET /api/v1/sessions lists them)")
    parser.add_argument("--db", required=True, type=Path, help="the server's SQLite file")
    parser.add_argument("-o", "--output", required=True, type=Path, help="HTML file to write")
    parser.add_argument("--json", type=Path, help="also write the report's numbers as JSON here")
    parser.add_argument("--reference", type=Path, help="reference file (JSON, or CSV x,y / time_ns,x,y)")
    parser.add_argument(
        "--reference-kind",
        choices=("polyline", "points", "track"),
        help="for a CSV reference: what its rows are (default: from the header)",
    )
    parser.add_argument("--reference-label", default="", help="text shown for the reference")
    parser.add_argument("--save-reference", action="store_true", help="store the reference with the session")
    parser.add_argument("--labels", type=Path, help='activity labels JSON {"t_ns": [...], "labels": [...]}')


def read_reference(path: Path, kind: str | None = None, label: str = "") -> Reference:
    """A reference from a JSON or CSV file. Raises ValueError with the file and what was expected."""
    text = path.read_text()
    if path.suffix.lower() == ".json" or text.lstrip().startswith("{"):
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            raise ValueError(f"{path}: not valid JSON (line {e.lineno}: {e.msg})") from e
        if label and isinstance(d, dict):
            d.setdefault("label", label)
        return Reference.from_dict(d)
    rows = list(csv.reader(text.splitlines()))
    if not rows:
        raise ValueError(f"{path}: empty; expected a header x,y or time_ns,x,y")
    header = [h.strip() for h in rows[0]]
    cols = {h: i for i, h in enumerate(header)}
    if "x" not in cols or "y" not in cols:
        raise ValueError(
            f"{path}: line 1: expected a header with x and y (and time_ns for a timed reference)"
        )
    timed = "time_ns" in cols or "t_ns" in cols
    tcol = cols.get("time_ns", cols.get("t_ns"))
    xs, ys, ts = [], [], []
    for n, row in enumerate(rows[1:], start=2):
        if not row or not "".join(row).strip():
            continue
        try:
            xs.append(float(row[cols["x"]]))
            ys.append(float(row[cols["y"]]))
            if timed:
                ts.append(int(row[tcol]))
        except (ValueError, IndexError) as e:
            raise ValueError(f"{path}: line {n}: expected numbers in columns {', '.join(header)}") from e
    xy = np.column_stack([xs, ys]) if xs else np.zeros((0, 2))
    kind = kind or ("track" if timed else "polyline")
    if kind != "polyline" and not timed:
        raise ValueError(f"{path}: a {kind} reference needs a time_ns column")
    return Reference(
        kind, xy, np.array(ts, dtype=np.int64) if kind != "polyline" else None, label or path.name
    )


def run(args: argparse.Namespace) -> int:
    from server.errors import NotFound
    from server.store import Store

    if not args.db.exists():
        print(f"humantrack report: no database at {args.db}", file=sys.stderr)
        return 2
    try:
        ref = (
            read_reference(args.reference, args.reference_kind, args.reference_label)
            if args.reference
            else None
        )
        labels: ActivityLabels | None = None
        if args.labels:
            labels = fs.labels_from_dict(json.loads(args.labels.read_text()))
    except (OSError, ValueError) as e:
        print(f"humantrack report: {e}", file=sys.stderr)
        return 2
    with Store(args.db) as store:
        try:
            if ref is not None and args.save_reference:
                fs.put_reference(store, args.session, ref)
            if labels is not None and args.save_reference:
                fs.put_labels(store, args.session, labels)
            data = fs.load_report_input(store, args.session, reference=ref, labels=labels)
        except NotFound as e:
            print(f"humantrack report: {e.detail}", file=sys.stderr)
            return 1
    rep = build_report(data)
    args.output.write_text(rep.html, encoding="utf-8")
    if args.json:
        args.json.write_text(rep.json_text(), encoding="utf-8")
    missing = rep.json["missing"]
    print(f"wrote {args.output} ({len(rep.html) / 1e6:.1f} MB)" + (f" and {args.json}" if args.json else ""))
    for m in missing:
        print(f"  not in the report: {m}")
    return 0
