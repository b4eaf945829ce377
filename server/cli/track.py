"""``humantrack track``: track a recording offline and write DESIGN.md's track CSV.

    humantrack track --phone PHONE [--uwb UWB.csv] [--site SITE.json] [--source fused|pdr|uwb|smoothed|all]
                     [--tag TAG] [--events EVENTS.csv] -o TRACK.csv

PHONE is any recording :func:`tracker.formats.read_phone` reads (Sensor Logger push JSON Lines, a
Sensor Logger zipped-CSV export folder or .zip, a GetSensorData/IPIN logfile, an Oxford step-counter
CSV). The track has one ``pdr`` and one ``fused`` row per detected step, ``fused`` rows between
steps (about one a second after the fixes' corrections while no step draws the pose, and at a
re-initialisation: rows with no step length), and one ``uwb`` row per UWB fix; ``--source`` keeps
one kind. ``--source smoothed`` writes the fused rows smoothed over the whole recording instead
(:mod:`tracker.smoother`: each row also uses the data after it; not what a live map can show, so
never part of ``all``). ``--uwb`` and ``--site`` are optional (PDR only); UWB ranges need
the site's anchors. Problems with the input files are reported as "PATH:LINE: what was expected,
what was found" on stderr with exit code 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tracker.formats import (
    FormatError,
    PhoneRecording,
    UwbData,
    detect_ios_unstandardised,
    read_phone,
    read_site,
    read_uwb,
    standardise,
    write_events_csv,
    write_track_csv,
)
from tracker.types import ImuChunk, Pose, Site, TrackerOutput, UwbFixes, UwbRanges

SOURCES = ("fused", "pdr", "uwb", "smoothed", "all")
EXIT_USAGE = 2


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``humantrack track``."""
    parser.add_argument(
        "--phone", required=True, metavar="PHONE", help="phone recording (file, folder or .zip)"
    )
    parser.add_argument("--uwb", metavar="UWB.csv", help="UWB fixes or ranges CSV (optional)")
    parser.add_argument("--site", metavar="SITE.json", help="site JSON (needed for UWB ranges)")
    parser.add_argument("--source", choices=SOURCES, default="all", help="which rows to write (default all)")
    parser.add_argument("--tag", help="UWB tag to use when the UWB file has several")
    parser.add_argument(
        "--events", metavar="EVENTS.csv", help="also write what the tracker learned and decided"
    )
    parser.add_argument("-o", "--output", required=True, metavar="TRACK.csv", help="track CSV to write")


class UsageError(Exception):
    """The inputs are readable but cannot be used together (reported like a FormatError)."""


def _pick_tag(uwb: UwbData, tag: str | None) -> tuple[UwbFixes | None, UwbRanges | None]:
    tags = uwb.tags
    if tag is None:
        if len(tags) > 1:
            raise UsageError(f"{uwb.path}: the file has tags {', '.join(tags)}: choose one with --tag")
        if not tags:
            return None, None
        tag = tags[0]
    elif tag not in tags:
        raise UsageError(f"{uwb.path}: no tag {tag!r} in the file (it has {', '.join(tags) or 'none'})")
    return uwb.fixes.get(tag), uwb.ranges.get(tag)


def track(
    chunks: dict[str, ImuChunk],
    fixes: UwbFixes | None = None,
    ranges: UwbRanges | None = None,
    site: Site | None = None,
    smooth: bool = False,
) -> TrackerOutput:
    """Run :func:`tracker.person.run_tracker` over a whole recording (it cuts the IMU on its
    window grid, :data:`tracker.feeding.OFFLINE_WINDOW_S`, and interleaves the UWB data by time).

    chunks: sensor -> all samples (sorted). fixes / ranges: one tag's UWB data. site: needed for
    ranges. smooth: the smoothed fused poses as well (source ``smoothed``)."""
    from tracker.person import run_tracker

    return run_tracker(chunks.values(), fixes=fixes, ranges=ranges, site=site, smooth=smooth)


def track_rows(out: TrackerOutput, source: str = "all") -> list[Pose]:
    """The track CSV's rows, in time order: every fused pose (at each detected step, and between
    steps: after fixes while no step draws it, and at a re-initialisation), the pdr poses (at
    steps) and the uwb poses. The same rows as the server's ``track.csv`` of the session: a track
    that says where the worker was at any time, standing included (with the step rows alone, a
    reader interpolating in time would slide a standing worker towards their next step). In the
    site's frame: the stretch tracked before any UWB (trigger ``relative``) is left out when fixes
    placed the rest (:meth:`TrackerOutput.on_site`; a phone alone keeps its own frame's rows)."""
    sources = ("fused", "pdr", "uwb") if source == "all" else (source,)
    kept = {id(p) for src in sources for p in out.on_site(src)}
    keep = [p for p in out.poses if id(p) in kept]
    keep.sort(key=lambda p: p.t_ns)  # stable: a step's rows keep the tracker's order
    return keep


def _load(args: argparse.Namespace) -> tuple[PhoneRecording, UwbFixes | None, UwbRanges | None, Site | None]:
    rec = read_phone(args.phone)
    has_acc = "totalacceleration" in rec.chunks or {"accelerometer", "gravity"} <= set(rec.chunks)
    if not has_acc:
        found = ", ".join(rec.chunks) or "no IMU data"
        raise UsageError(
            f"{rec.path}: expected accelerometer samples (totalacceleration, or accelerometer with gravity); found {found}"
        )
    site = read_site(args.site) if args.site else None
    fixes = ranges = None
    if args.uwb:
        uwb = read_uwb(args.uwb)
        fixes, ranges = _pick_tag(uwb, args.tag)
        if ranges is not None and len(ranges) and site is None:
            raise UsageError(
                f"{uwb.path}: the file holds UWB ranges; a site is needed for ranges: give its anchors with --site SITE.json"
            )
    return rec, fixes, ranges, site


def run(args: argparse.Namespace) -> int:
    """``humantrack track``: read, track, write; one summary line on stdout."""
    prog = "humantrack track"
    try:
        rec, fixes, ranges, site = _load(args)
    except (FormatError, UsageError) as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return EXIT_USAGE
    chunks = rec.chunks
    check = detect_ios_unstandardised(chunks)
    if check:
        print(
            f"{prog}: {rec.path}: iOS frames without 'Standardise Units & Frames' ({check.reason}): converted",
            file=sys.stderr,
        )
        chunks = standardise(chunks, check)
    for note in rec.notes:
        print(f"{prog}: {rec.path}: {note}", file=sys.stderr)
    out = track(chunks, fixes, ranges, site, smooth=args.source == "smoothed")
    rows = track_rows(out, args.source)
    try:
        write_track_csv(args.output, rows)
        if args.events:
            write_events_csv(args.events, sorted(out.events, key=lambda e: e.t_ns))
    except OSError as e:
        print(f"{prog}: cannot write {e.filename}: {e.strerror}", file=sys.stderr)
        return EXIT_USAGE
    counts = {s: sum(1 for p in rows if p.source == s) for s in ("fused", "pdr", "uwb", "smoothed")}
    truth = f" (the file's ground truth: {rec.truth_steps})" if rec.truth_steps is not None else ""
    n_fix = len(fixes) if fixes is not None else 0
    n_rng = len(ranges) if ranges is not None else 0
    uwb_in = f"{n_fix} UWB fixes" + (f", {n_rng} UWB ranges" if n_rng else "")
    print(
        f"{Path(args.phone).name}: {len(out.steps)} steps{truth} in {rec.duration_s:.1f} s, "
        f"{rec.n_samples} IMU samples, {uwb_in}; wrote {len(rows)} rows "
        f"({counts['fused']} fused, {counts['pdr']} pdr, {counts['uwb']} uwb"
        + (f", {counts['smoothed']} smoothed" if counts["smoothed"] else "")
        + f") to {args.output}"
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run ``humantrack track`` with ``argv`` (for tests and ``python -m server.cli.track``)."""
    parser = argparse.ArgumentParser(prog="humantrack track", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
