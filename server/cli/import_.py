"""``humantrack import FILE --db PATH [--uwb UWB.csv [--tag TAG]] [--device ID] [--person NAME | --no-pair]``

Writes a phone recording (and its UWB file) into the server's SQLite store as one stored session,
with its original times: the way in for a recording older than the 24 h a live server accepts
(``humantrack replay --time now`` is the other way: it resends the data shifted to now).

FILE is any recording :func:`tracker.formats.read_phone` reads. Its samples go through the same
checks as the ingest routes (:mod:`server.parse`: Sensor Logger messages of 0.25 s, the iOS frame
detection, the UWB rules), each message stamped as received at its last sample's time, so the
session's times are the recording's. Phone and tag are paired into one person as ``humantrack
replay`` does (``--person``, ``--device``, ``--tag``, ``--no-pair``). The session's track is then
computed by the tracker over the stored raw data and stored as the live track, so the sessions
API, the track CSV and the report show it at once. The server may be running or stopped: the import
is its own writer on the SQLite file (WAL). Times that are not wall-clock times (e.g. Oxford's ns
since boot) are refused: replay those with ``--time now``.

Exit status: 0 stored; 2 unreadable file or unusable times; 3 the session is already stored.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import time
import uuid
from pathlib import Path
from typing import Any

from loggers.replay import pair, uwb_outgoing
from server.batches import PhoneBatch, UwbBatch
from server.config import Settings
from server.errors import HumantrackError, NotFound
from server.parse import UwbMessage, sensorlogger_batch, uwb_batches, validate
from server.reports.from_store import process_inputs
from server.store import IngestResult, Person, Store
from tracker.formats import FormatError, push_messages, read_phone, read_uwb
from tracker.settings import TrackerSettings

#: Seconds of samples per stored message (what Sensor Logger pushes by default).
BATCH_S = 0.25
#: The time check of the ingest routes, against a message's own "received" time (its last sample):
#: every sample of one message lies within this of it (s).
MESSAGE_SPAN_S = 60.0
#: Samples stamped before this (epoch ns, 2000-01-01) are not wall-clock times.
EPOCH_MIN_NS = 946_684_800 * 1_000_000_000
#: The ``source`` of the imported UWB batches (the server de-duplicates UWB on source + messageId).
UWB_SOURCE = "import"
EXIT_BAD_INPUT, EXIT_EXISTS = 2, 3


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``humantrack import``."""
    parser.add_argument(
        "file", help="phone recording (Sensor Logger JSONL/export, GetSensorData, Oxford CSV)"
    )
    parser.add_argument("--db", required=True, type=Path, help="the server's SQLite file")
    parser.add_argument("--uwb", default=None, help="UWB CSV (fixes or ranges) of the same walk")
    parser.add_argument(
        "--tag", default=None, help="store the UWB data under this tag id (default: the file's)"
    )
    parser.add_argument(
        "--device", default=None, help="store the phone data as this device id (default: the file's)"
    )
    parser.add_argument(
        "--person",
        default=None,
        help="register this person with the phone and the tag (default: named after the device); "
        "without --device, also store as device PERSON",
    )
    parser.add_argument("--no-pair", action="store_true", help="register no person (auto-registration)")
    parser.add_argument("--session", default=None, help="session id (default: the file's, else a new one)")


def phone_batches(rec: Any, device: str, session: str) -> list[PhoneBatch]:
    """The recording as the Sensor Logger route would store it, each message received at its last sample."""
    out: list[PhoneBatch] = []
    frames: dict[str, str] = {}  # the session's frame, once a message has shown it
    for msg in push_messages(rec.chunks, device, session, BATCH_S):
        received = max(int(r["time"]) for r in msg["payload"])
        parsed = sensorlogger_batch(json.dumps(msg).encode(), received, MESSAGE_SPAN_S, frames.get)
        if parsed is None:  # the app's test push: nothing to store
            continue
        batch, _ = parsed
        if batch.frame is not None:
            frames[session] = batch.frame
        out.append(batch)
    return out


def uwb_store_batches(
    uwb: Any, tag: str | None, session: str, site: Any, settings: Settings
) -> list[UwbBatch]:
    """The UWB file as the UWB route would store it (per tag, 0.25 s messages, received at their last datum)."""
    out: list[UwbBatch] = []
    for o in uwb_outgoing(uwb, tag, session, 0, BATCH_S):
        body = dict(o.body)  # type: ignore[arg-type]
        body["source"] = UWB_SOURCE
        batches, _ = uwb_batches(
            validate(UwbMessage, body),
            o.t_ns,
            MESSAGE_SPAN_S,
            site,
            settings.uwb_site_margin_m,
            settings.max_range_m,
        )
        out += batches
    return out


async def _ingest(
    store: Store, phone: list[PhoneBatch], tags: list[UwbBatch], auto_register: bool
) -> list[IngestResult]:
    """Store the batches as the ingest routes do (each committed before this returns)."""
    out = [await store.ingest_phone(b, auto_register) for b in phone]
    if tags:
        out += await store.ingest_uwb(tags, auto_register)
    return out


def run(args: argparse.Namespace) -> int:
    """``humantrack import``: read, check, store the raw data, track it, store the track."""
    path = Path(args.file)
    try:
        rec = read_phone(path)
        uwb = read_uwb(args.uwb) if args.uwb else None
    except FormatError as e:
        print(f"import: {e}")
        return EXIT_BAD_INPUT
    for note in rec.notes:
        print(f"import: {path}: {note}")
    t0 = rec.t_start_ns
    if t0 is None:
        print(f"import: {path}: no samples")
        return EXIT_BAD_INPUT
    if t0 < EPOCH_MIN_NS:
        print(
            f"import: {path}: its times ({t0} ns) are not wall-clock times (a clock since boot?); "
            "send it with its times shifted to now: humantrack replay FILE --server URL --time now"
        )
        return EXIT_BAD_INPUT
    device = args.device or args.person or rec.device_id or f"import-{path.stem}"
    session = args.session or rec.session_id or f"import-{uuid.uuid4().hex[:12]}"
    settings = Settings(db=args.db)
    wall0 = time.monotonic()
    with Store(args.db, synchronous=settings.sqlite_synchronous) as store:
        try:
            store.session(session)
            print(f"import: session {session!r} is already stored in {args.db}; give --session NEW-ID")
            return EXIT_EXISTS
        except NotFound:
            pass
        try:
            phone = phone_batches(rec, device, session)
            tags = (
                uwb_store_batches(uwb, args.tag, session, store.site(), settings) if uwb is not None else []
            )
        except HumantrackError as e:
            print(f"import: {path}: {e}")
            return EXIT_BAD_INPUT
        paired = pair(args, device, uwb)
        if paired is not None:
            person, tag, note = paired
            if note:
                print(f"import: {note}")
            store.put_person(Person(person, None, device, tag, auto=False))
        results = asyncio.run(_ingest(store, phone, tags, settings.auto_register))
        person_id = results[0].person_id if results else None
        processed = process_inputs(store.session_inputs(session), TrackerSettings())
        store.append_live(person_id or "", session, processed.output).result()
        info = store.session(session)
    fused = sum(1 for p in processed.output.poses if p.source == "fused")
    print(
        f"import: stored session {session!r} of device {device!r} (person {person_id!r}) in {args.db}: "
        f"{info.n_messages} messages, {info.n_samples} samples, {sum(b.n_fixes for b in tags)} UWB fixes, "
        f"{sum(b.n_ranges for b in tags)} ranges; track: {fused} fused poses, "
        f"{len(processed.output.steps)} steps ({time.monotonic() - wall0:.1f} s)"
    )
    return 0
