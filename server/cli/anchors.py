"""``humantrack anchors calibrate RANGES.csv -o SITE.json``: anchor self-calibration (Section IV.C).

Reads inter-anchor ranges (CSV ``a,b,range_m``, header optional, repeated measurements allowed),
finds the anchor positions in the paper's global frame (anchor 1 at the origin, x toward anchor 2,
the other anchors at y > 0) with :func:`tracker.uwb.calibrate_anchors`, and writes DESIGN.md's site
JSON. Errors in the input are reported as ``PATH:LINE: what was expected`` with exit status 2.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from tracker.formats import FormatError, read_anchor_ranges, write_site
from tracker.uwb import calibrate_anchors

#: Exit status for bad input (as argparse uses).
EXIT_USAGE = 2


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``anchors`` command's options (``calibrate`` is its one action)."""
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    cal = sub.add_parser(
        "calibrate",
        help="anchor positions from inter-anchor ranges",
        description="Anchor self-calibration: classical MDS then robust least squares, into the paper's "
        "frame (anchor 1 at the origin, x toward anchor 2, the others at y > 0).",
    )
    cal.add_argument(
        "ranges", metavar="RANGES.csv", help="inter-anchor ranges 'a,b,range_m' (header optional)"
    )
    cal.add_argument("-o", "--output", metavar="SITE.json", required=True, help="site JSON to write")
    cal.add_argument(
        "--z",
        metavar="Z",
        default=None,
        help="anchor heights in metres: one number for all, or 'id=z,id=z,...' for each (default 0)",
    )
    cal.add_argument(
        "--order",
        metavar="IDS",
        default=None,
        help="comma-separated anchor ids: the first is anchor 1 (origin), the second anchor 2 (x axis); "
        "default: natural order of the ids",
    )
    cal.add_argument(
        "--tag-height", type=float, default=1.0, metavar="M", help="blinker height in metres (1.0)"
    )
    cal.add_argument("--name", default="site", help="site name written to the JSON")


def _fail(message: str) -> int:
    print(f"humantrack anchors: {message}", file=sys.stderr)
    return EXIT_USAGE


def _parse_z(text: str | None) -> dict[str, float] | float | None:
    """--z: None, one number, or 'id=z,...'. Raises ValueError with what was expected."""
    if text is None:
        return None
    text = text.strip()
    if "=" not in text:
        try:
            z = float(text)
        except ValueError:
            raise ValueError(f"--z: expected a height in metres or 'id=z,...'; found {text!r}") from None
        if not math.isfinite(z):
            raise ValueError(f"--z: expected a finite height; found {text!r}")
        return z
    out: dict[str, float] = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        key, sep, val = part.partition("=")
        try:
            z = float(val)
        except ValueError:
            z = math.nan
        if not sep or not key.strip() or not math.isfinite(z):
            raise ValueError(f"--z: expected 'id=z' with z in metres; found {part!r}")
        out[key.strip()] = z
    return out


def _data_lines(path: Path) -> list[int]:
    """1-based line numbers of the data rows, in the order read_anchor_ranges returns them."""
    lines: list[int] = []
    first = True
    for no, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        if first:
            first = False
            f = [v.strip() for v in s.split(",")]
            if len(f) >= 3 and f[2].lower() in ("range_m", "range"):
                continue
        lines.append(no)
    return lines


def _check_values(path: Path, ranges: list[tuple[str, str, float]]) -> str | None:
    """The first row that is well-formed but not a usable range, as 'PATH:LINE: message'."""
    bad = next(
        (k for k, (a, b, r) in enumerate(ranges) if a == b or not math.isfinite(r) or r <= 0),
        None,
    )
    if bad is None:
        return None
    lines = _data_lines(path)
    where = f"{path}:{lines[bad]}" if bad < len(lines) else str(path)
    a, b, r = ranges[bad]
    if a == b:
        return f"{where}: expected two different anchor ids; found {a!r} twice"
    return f"{where}: expected range_m (column 3) to be a positive distance in metres; found {r!r}"


def run(args: argparse.Namespace) -> int:
    """Calibrate the anchors and write the site; print the residual rms. Returns the exit status."""
    if args.action != "calibrate":  # pragma: no cover - argparse enforces the choice
        return _fail(f"unknown action {args.action!r}")
    path = Path(args.ranges)
    try:
        ranges = read_anchor_ranges(path)
    except FormatError as e:
        return _fail(str(e))
    problem = _check_values(path, ranges)
    if problem:
        return _fail(problem)
    try:
        z = _parse_z(args.z)
    except ValueError as e:
        return _fail(str(e))
    order = [s.strip() for s in args.order.split(",") if s.strip()] if args.order else None
    if not math.isfinite(args.tag_height):
        return _fail("--tag-height: expected a finite height in metres")
    try:
        cal = calibrate_anchors(ranges, anchor_z=z, order=order)
    except ValueError as e:
        return _fail(f"{path}: {e}")
    site = cal.to_site(tag_height_m=args.tag_height, name=args.name)
    try:
        write_site(args.output, site)
    except OSError as e:
        return _fail(f"{args.output}: cannot write the site ({e.strerror})")
    n_meas = sum(cal.counts.values())
    print(f"{len(cal.order)} anchors from {len(cal.counts)} pairs ({n_meas} ranges)")
    for aid in cal.order:
        x, y, zz = cal.positions[aid]
        print(f"  anchor {aid:>4}: x {x:9.3f}  y {y:9.3f}  z {zz:6.2f} m")
    worst = max(cal.pair_residuals.items(), key=lambda kv: abs(kv[1]))
    print(f"residual rms {cal.rms:.3f} m (worst pair {worst[0][0]}-{worst[0][1]}: {worst[1]:+.3f} m)")
    print(f"wrote {args.output}")
    return 0
