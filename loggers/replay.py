"""``humantrack replay``: stream a recorded phone file (and its UWB file) to a server.

``humantrack replay FILE --server URL [--token T] [--speed 1|N|max] [--uwb UWB.csv [--tag TAG]]
[--device ID] [--person NAME | --no-pair]``

FILE is any phone recording :func:`tracker.formats.read_phone` reads: Sensor Logger push JSON Lines,
a Sensor Logger zipped-CSV export (folder or .zip), a GetSensorData/IPIN logfile, or an Oxford
step-counter CSV (accelerometer only). It goes out as Sensor Logger push messages, one per batch
period of sample time, through the phone logger's spool and retrying uploader
(:mod:`loggers.phone_logger`); a UWB CSV (fixes or ranges, :func:`tracker.formats.read_uwb`) is
replayed alongside on the same timeline, to ``/api/v1/ingest/uwb``.

Who: the phone data goes out as device ``--device`` (default: the file's device id, else
``replay-<file name>``). Phone and tag are one person: before sending, the replay registers
(``PUT /api/v1/persons/{person}``) the person ``--person`` (default: named after the device) with
the device and, given ``--uwb``, the file's one tag (or ``--tag``), so that the UWB fixes correct
that phone's track. ``--no-pair`` registers nobody (the server auto-registers phone and tag as two
persons). For compatibility, ``--person NAME`` without ``--device`` also sends as device NAME.

Pacing: real time by default (a message leaves when the last sample in it would have been taken),
``--speed N`` N times faster, ``--speed max`` as fast as the server takes it.

Times: the server refuses samples stamped far from its clock, and some recordings are stamped in
another clock (Oxford: ns since boot) or long ago. ``--time auto`` (default) shifts phone and UWB
times by one common offset so the recording starts now, when its first sample is more than
:data:`AUTO_SHIFT_S` from now; ``--time now`` always shifts, ``--time keep`` never does.
A Sensor Logger JSON Lines file replayed with its own times and device is resent exactly as
recorded (the same lines, the same messageIds).

Resuming: the run's session id and time offset are kept in the spool, apart for each server (the
spool's scope is the server URL: a replay to a second server sends everything again). If a replay is interrupted
(Ctrl-C, ``kill -9``, a server outage longer than the drain timeout), running the same command again
resends what is pending and continues where it stopped, with the same messageIds, so the server
stores every message once. A replay of a file whose previous run finished starts a new session
(a Sensor Logger JSON Lines file resent as recorded keeps its own session: a second run to the
same server has nothing to send).

Exit status: 0 every message acknowledged; 1 some still pending (run again); 2 unreadable file;
3 nothing was sent (the reason is printed: no samples, or all already acknowledged by this server).
"""

from __future__ import annotations

import argparse
import hashlib
import heapq
import json
import re
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from loggers._cli import parse_speed
from loggers.phone_logger import (
    SENSORLOGGER_ROUTE,
    UWB_ROUTE,
    Spool,
    Uploader,
    UploaderSettings,
    message_key,
    server_scope,
)
from tracker.formats import FormatError, PhoneRecording, UwbData, push_messages, read_phone, read_uwb
from tracker.types import ImuChunk, UwbFixes, UwbRanges
from tracker.units import NS_PER_S

#: --time auto shifts a recording whose first sample is further than this from now (s).
AUTO_SHIFT_S = 12 * 3600.0
#: After the replay, the server's step count is read once it has been steady this long (s).
SETTLE_S = 1.5
SETTLE_POLL_S = 0.25
SETTLE_MAX_S = 30.0
#: How often the progress display refreshes (Hz).
PROGRESS_REFRESH_HZ = 4.0
#: Exit status when the run sent nothing (see the module docstring).
EXIT_NOTHING_SENT = 3
#: What a person id may hold (server/routes/persons.py ID_PATTERN); other characters become '-'.
PERSON_ID_BAD = re.compile(r"[^A-Za-z0-9_.:\-]")
PERSON_ID_MAX = 100


@dataclass(frozen=True)
class Outgoing:
    """One message of the replay timeline: when it is due (sample time, ns), route, key, body."""

    t_ns: int
    route: str
    key: str
    body: dict[str, Any] | bytes
    samples: int


@dataclass
class ReplaySummary:
    """What a replay did: messages made/queued/acknowledged, POSTs sent, retries, rejections."""

    session_id: str
    device_id: str
    messages: int = 0
    queued: int = 0
    resumed: int = 0
    samples: int = 0
    uwb_messages: int = 0
    sent: int = 0
    acknowledged: int = 0
    retried: int = 0
    rejected: int = 0
    pending: int = 0
    wall_s: float = 0.0
    time_offset_ns: int = 0
    server_person: str | None = None
    server_steps: int | None = None
    paired_person: str | None = None
    paired_tag: str | None = None
    nothing_sent: str = ""

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def shift_chunks(chunks: dict[str, ImuChunk], offset_ns: int) -> dict[str, ImuChunk]:
    """The same samples with ``offset_ns`` added to every time."""
    if offset_ns == 0:
        return dict(chunks)
    return {k: ImuChunk(c.sensor, c.t_ns + np.int64(offset_ns), c.xyz) for k, c in chunks.items()}


def choose_offset(rec: PhoneRecording, mode: str, now_ns: int) -> int:
    """Time offset (ns) for ``--time auto|now|keep`` (see the module docstring)."""
    t0 = rec.t_start_ns
    if t0 is None or mode == "keep":
        return 0
    if mode == "now" or abs(now_ns - t0) > AUTO_SHIFT_S * NS_PER_S:
        return now_ns - t0
    return 0


def file_fingerprint(path: Path) -> str:
    """A short id of a file or folder's content (size and name of each file, its first 64 KiB)."""
    h = hashlib.sha1()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for p in files:
        h.update(p.name.encode())
        h.update(str(p.stat().st_size).encode())
        with open(p, "rb") as f:
            h.update(f.read(65536))
    return h.hexdigest()[:16]


def phone_outgoing(
    rec: PhoneRecording, device_id: str, session_id: str, offset_ns: int, batch_s: float, raw: bool
) -> Iterator[Outgoing]:
    """The phone messages of the replay, in time order.

    raw: resend the file's own push messages unchanged (JSON Lines, no shift, same device).
    """
    if raw and rec.messages is not None:
        for i in range(len(rec.messages)):
            msg = rec.messages[i]
            times = [int(r["time"]) for r in msg.get("payload", []) if isinstance(r, dict) and "time" in r]
            if not times:
                continue
            key = message_key(
                str(msg.get("deviceId")), str(msg.get("sessionId")), int(msg.get("messageId", i))
            )
            yield Outgoing(max(times), SENSORLOGGER_ROUTE, key, rec.messages.raw(i).encode(), len(times))
        return
    for msg in push_messages(shift_chunks(rec.chunks, offset_ns), device_id, session_id, batch_s):
        payload = msg["payload"]
        yield Outgoing(
            int(payload[-1]["time"]),
            SENSORLOGGER_ROUTE,
            message_key(device_id, session_id, msg["messageId"]),
            msg,
            len(payload),
        )


def _uwb_rows(
    uwb: UwbData, tag_override: str | None, offset_ns: int
) -> list[tuple[int, str, dict[str, Any]]]:
    rows: list[tuple[int, str, dict[str, Any]]] = []
    for tag, fx in uwb.fixes.items():
        rows += _fix_rows(tag_override or tag, fx, offset_ns)
    for tag, rg in uwb.ranges.items():
        rows += _range_rows(tag_override or tag, rg, offset_ns)
    rows.sort(key=lambda r: r[0])
    return rows


def _fix_rows(tag: str, fx: UwbFixes, offset_ns: int) -> list[tuple[int, str, dict[str, Any]]]:
    out = []
    for t, x, y, z, q in zip(
        fx.t_ns.tolist(), fx.x.tolist(), fx.y.tolist(), fx.z.tolist(), fx.quality.tolist(), strict=True
    ):
        d: dict[str, Any] = {"tag": tag, "time_ns": t + offset_ns, "x": x, "y": y}
        if np.isfinite(z):
            d["z"] = z
        if np.isfinite(q):
            d["quality"] = q
        out.append((t + offset_ns, "fixes", d))
    return out


def _range_rows(tag: str, rg: UwbRanges, offset_ns: int) -> list[tuple[int, str, dict[str, Any]]]:
    return [
        (t + offset_ns, "ranges", {"tag": tag, "time_ns": t + offset_ns, "anchor": a, "range_m": r})
        for t, a, r in zip(rg.t_ns.tolist(), rg.anchor, rg.range_m.tolist(), strict=True)
    ]


def uwb_outgoing(
    uwb: UwbData, tag: str | None, session_id: str, offset_ns: int, batch_s: float
) -> Iterator[Outgoing]:
    """UWB batches of the replay (one per ``batch_s`` of UWB time), in time order."""
    rows = _uwb_rows(uwb, tag, offset_ns)
    if not rows:
        return
    batch_ns = max(1, round(batch_s * NS_PER_S))
    t_first = rows[0][0]
    seq = 0
    i = 0
    while i < len(rows):
        k = (rows[i][0] - t_first) // batch_ns
        # messageId unique per source across runs: the server de-duplicates on (source, messageId).
        body: dict[str, Any] = {"source": "replay", "messageId": f"{session_id}/{seq}"}
        j = i
        while j < len(rows) and (rows[j][0] - t_first) // batch_ns == k:
            body.setdefault(rows[j][1], []).append(rows[j][2])
            j += 1
        yield Outgoing(rows[j - 1][0], UWB_ROUTE, f"uwb/replay/{session_id}/{seq}", body, j - i)
        seq += 1
        i = j


def replay(
    rec: PhoneRecording,
    uploader: Uploader,
    *,
    device_id: str,
    session_id: str,
    offset_ns: int,
    speed: float | None,
    uwb: UwbData | None = None,
    tag: str | None = None,
    raw: bool = False,
    progress: Any = None,
    drain_timeout_s: float = 60.0,
) -> ReplaySummary:
    """Stream ``rec`` (and ``uwb``) through ``uploader``, paced by sample time / ``speed`` (None: max).

    progress: a callable (done, total) for the progress display, or None.
    Returns the summary after waiting up to ``drain_timeout_s`` for the spool to drain.
    """
    batch_s = uploader.settings.batch_period_s
    streams = [phone_outgoing(rec, device_id, session_id, offset_ns, batch_s, raw)]
    if uwb is not None:
        streams.append(uwb_outgoing(uwb, tag, session_id, offset_ns, batch_s))
    timeline = list(heapq.merge(*streams, key=lambda o: o.t_ns))
    summary = ReplaySummary(session_id=session_id, device_id=device_id, time_offset_ns=offset_ns)
    summary.messages = len(timeline)
    wall0 = time.monotonic()
    t0 = timeline[0].t_ns if timeline else 0
    for n, out in enumerate(timeline, 1):
        if speed is not None:
            delay = wall0 + (out.t_ns - t0) / NS_PER_S / speed - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        if uploader.spool.known(out.key):
            summary.resumed += 1
        elif uploader.submit(out.route, out.key, out.body):
            summary.queued += 1
        if out.route == SENSORLOGGER_ROUTE:
            summary.samples += out.samples
        else:
            summary.uwb_messages += 1
        if progress is not None:
            progress(n, len(timeline))
    uploader.close(drain_timeout_s)
    s = uploader.stats
    summary.sent, summary.acknowledged, summary.retried, summary.rejected = (
        s.sent,
        s.acknowledged,
        s.retried,
        s.rejected,
    )
    summary.pending = uploader.pending()
    summary.wall_s = time.monotonic() - wall0
    return summary


def server_person(
    server: str, token: str | None, device_id: str, settle_s: float, poll_s: float = SETTLE_POLL_S
) -> dict[str, Any] | None:
    """The server's view of the person using ``device_id`` (GET /api/v1/persons), or None.

    Polls until the person's step count has not changed for ``settle_s`` (the server tracks a
    little behind ingest), at most :data:`SETTLE_MAX_S`. Any HTTP failure gives None.
    """
    import httpx

    headers = {"Authorization": f"Bearer {token}"} if token else {}
    deadline = time.monotonic() + SETTLE_MAX_S
    last: dict[str, Any] | None = None
    stable_since = time.monotonic()
    with httpx.Client(timeout=UploaderSettings.timeout_s, headers=headers) as client:
        while True:
            try:
                reply = client.get(server.rstrip("/") + "/api/v1/persons")
            except httpx.HTTPError:
                return last
            if reply.status_code != 200:
                return last
            person = next((p for p in reply.json() if p.get("device_id") == device_id), None)
            if person is None or last is None or person.get("steps") != last.get("steps"):
                stable_since = time.monotonic()
            last = person
            if time.monotonic() - stable_since >= settle_s or time.monotonic() > deadline:
                return last
            time.sleep(poll_s)


def register_person(server: str, token: str | None, person: str, device_id: str, tag_id: str | None) -> str:
    """PUT /api/v1/persons/{person} pairing the phone (and tag) so their data feed one tracker.

    Returns '' on success, else the reason (the replay goes on: auto-registration still takes the data).
    """
    import httpx

    body: dict[str, Any] = {"device_id": device_id}
    if tag_id:
        body["tag_id"] = tag_id
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    try:
        reply = httpx.put(
            f"{server.rstrip('/')}/api/v1/persons/{person}",
            json=body,
            headers=headers,
            timeout=UploaderSettings.timeout_s,
        )
    except httpx.HTTPError as e:
        return f"{type(e).__name__}: {e}"
    return "" if reply.status_code < 300 else f"HTTP {reply.status_code}: {reply.text[:200]}"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``humantrack replay``."""
    parser.add_argument(
        "file", help="phone recording (Sensor Logger JSONL/export, GetSensorData, Oxford CSV)"
    )
    parser.add_argument("--server", required=True, help="server base URL, e.g. http://127.0.0.1:8000")
    parser.add_argument("--token", default=None, help="ingest token (bearer)")
    parser.add_argument(
        "--speed", type=parse_speed, default=1.0, help="1 (real time), N (N times faster) or max"
    )
    parser.add_argument(
        "--device", default=None, help="send the phone data as this device id (default: the file's)"
    )
    parser.add_argument(
        "--person",
        default=None,
        help="register this person with the phone and the UWB tag (default: named after the device); "
        "without --device, also send as device PERSON",
    )
    parser.add_argument(
        "--no-pair",
        action="store_true",
        help="register no person (the server auto-registers phone and tag apart)",
    )
    parser.add_argument("--uwb", default=None, help="UWB CSV (fixes or ranges) to replay alongside")
    parser.add_argument(
        "--tag", default=None, help="post the UWB data under this tag id (default: the file's)"
    )
    parser.add_argument(
        "--time",
        choices=("auto", "now", "keep"),
        default="auto",
        help="shift times so the recording starts now: auto (if far from now), now, keep",
    )
    parser.add_argument("--session", default=None, help="session id to send under (default: new, or resumed)")
    parser.add_argument(
        "--spool",
        default=".humantrack/replay-spool.sqlite",
        help="spool file (unsent messages; what was sent is remembered per server URL)",
    )
    parser.add_argument(
        "--batch-period",
        type=float,
        default=UploaderSettings.batch_period_s,
        help="seconds of samples per message (default 0.25)",
    )
    parser.add_argument("--timeout", type=float, default=UploaderSettings.timeout_s, help="seconds per POST")
    parser.add_argument(
        "--drain-timeout",
        type=float,
        default=60.0,
        help="seconds to wait at the end for the server to take what is pending",
    )
    parser.add_argument(
        "--settle",
        type=float,
        default=SETTLE_S,
        help="then read the person's step count from the server once steady this long (s; 0: skip)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")


def _resume_state(
    uploader: Uploader, run_key: str, session: str | None, rec: PhoneRecording, mode: str
) -> tuple[str, int]:
    """(session id, offset) for this run: resumed from the spool if the last run of this file did not finish."""
    spool = uploader.spool
    if session is None:
        prev = spool.get_meta(f"run/{run_key}")
        if prev is not None and spool.get_meta(f"complete/{prev}") is None:
            session = prev
    if session is None:
        session = f"replay-{uuid.uuid4().hex[:12]}"
    spool.set_meta(f"run/{run_key}", session)
    offset = int(spool.meta_default(f"offset/{session}", str(choose_offset(rec, mode, time.time_ns()))))
    return session, offset


def run(args: argparse.Namespace) -> int:
    """``humantrack replay``: read, stream, show progress, print the summary."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    console = Console(stderr=True, soft_wrap=True)
    path = Path(args.file)
    try:
        rec = read_phone(path)
        uwb = read_uwb(args.uwb) if args.uwb else None
    except FormatError as e:
        console.print(f"replay: {e}", markup=False)
        return 2
    for note in rec.notes:
        console.print(f"replay: {path}: {note}", markup=False)
    settings = UploaderSettings(batch_period_s=args.batch_period, timeout_s=args.timeout)
    scope = server_scope(args.server)
    uploader = Uploader(args.server, args.token, Spool(args.spool, scope=scope), settings).start()
    device = args.device or args.person or rec.device_id or f"replay-{path.stem}"
    run_key = f"{file_fingerprint(path)}/{device}/{args.uwb or ''}"
    session, offset = _resume_state(uploader, run_key, args.session, rec, args.time)
    raw = (
        rec.messages is not None
        and offset == 0
        and args.device is None
        and args.person is None
        and args.session is None
    )
    if raw:
        session = rec.session_id or session
    if not args.json:
        console.print(
            f"replay: {path.name} ({rec.kind}, {rec.n_samples} samples, {rec.duration_s:.1f} s, "
            f"sensors {', '.join(rec.chunks)}) as device {device!r} session {session!r}"
            + (f", times shifted by {offset / NS_PER_S:.3f} s" if offset else ""),
            markup=False,
        )
    paired = pair(args, device, uwb)
    if paired is not None:
        person, tag, note = paired
        if note:
            console.print(f"replay: {note}", markup=False)
        why = register_person(args.server, args.token, person, device, tag)
        if why:
            console.print(
                f"replay: could not register person {person!r} ({why}); sending anyway", markup=False
            )
            paired = None
        elif not args.json:
            console.print(
                f"replay: person {person!r} registered with device {device!r}"
                + (f" and UWB tag {tag!r}" if tag else ""),
                markup=False,
            )
    with Progress(
        TextColumn("[bold]replay"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn(
            "acked {task.fields[acked]} retried {task.fields[retried]} pending {task.fields[pending]}"
        ),
        TimeRemainingColumn(),
        console=console,
        disable=args.no_progress,
        refresh_per_second=PROGRESS_REFRESH_HZ,
    ) as bar:
        task = bar.add_task("replay", total=None, acked=0, retried=0, pending=0)
        last = [0.0]

        def progress(done: int, total: int) -> None:
            now = time.monotonic()
            if done == total or now - last[0] >= 1.0 / PROGRESS_REFRESH_HZ:
                last[0] = now
                s = uploader.stats
                bar.update(
                    task,
                    completed=done,
                    total=total,
                    acked=s.acknowledged,
                    retried=s.retried,
                    pending=uploader.pending(),
                )

        try:
            summary = replay(
                rec,
                uploader,
                device_id=device,
                session_id=session,
                offset_ns=offset,
                speed=args.speed,
                uwb=uwb,
                tag=args.tag,
                raw=raw,
                progress=progress,
                drain_timeout_s=args.drain_timeout,
            )
        except KeyboardInterrupt:
            uploader.close(0)
            console.print(
                f"replay: interrupted; {uploader.pending()} messages pending in {args.spool} "
                "(run the same command again to resume)"
            )
            return 130
    if summary.pending == 0:
        uploader.spool.set_meta(f"complete/{session}", "1")
    if paired is not None:
        summary.paired_person, summary.paired_tag = paired[0], paired[1]
    if summary.sent == 0:
        summary.nothing_sent = nothing_sent_reason(summary, scope, args.spool)
    person = None
    if summary.acknowledged and args.settle > 0:
        person = server_person(
            args.server, args.token, summary.device_id if not raw else rec.device_id, args.settle
        )
    if person is not None:
        summary.server_person = str(person.get("id"))
        summary.server_steps = person.get("steps")
    if args.json:
        print(json.dumps(summary.as_dict()))
    else:
        console.print(
            f"replay: {summary.messages} messages ({summary.samples} samples, {summary.uwb_messages} UWB batches) "
            f"in {summary.wall_s:.1f} s: queued {summary.queued}, resumed {summary.resumed}, "
            f"sent {summary.sent}, acknowledged {summary.acknowledged}, retried {summary.retried}, "
            f"rejected {summary.rejected}, pending {summary.pending}",
            markup=False,
        )
        if person is not None:
            console.print(
                f"server: person {person.get('id')!r}, session {person.get('session_id')!r}, "
                f"steps {person.get('steps')}, activity {person.get('activity')}",
                markup=False,
            )
        for key, status, text in uploader.spool.rejected()[-5:]:
            console.print(f"  rejected {key}: HTTP {status} {text[:200]}", markup=False)
        if summary.pending:
            console.print(
                f"replay: server unreachable or slow ({uploader.stats.last_error}); "
                f"{summary.pending} messages kept in {args.spool}: run again to resend",
                markup=False,
            )
    if summary.nothing_sent:
        console.print(f"replay: nothing sent: {summary.nothing_sent}", markup=False)
        return EXIT_NOTHING_SENT
    return 0 if summary.pending == 0 else 1


def nothing_sent_reason(summary: ReplaySummary, scope: str, spool: str) -> str:
    """Why a run posted nothing, and what to do about it."""
    if summary.messages == 0:
        return "the recording has no samples to send"
    if summary.resumed == summary.messages:
        return (
            f"all {summary.messages} messages of session {summary.session_id!r} were already "
            f"acknowledged by {scope} in an earlier run (spool {spool}). To send them again as a new "
            "session, add --session NEW-ID (or use another --spool)"
        )
    return f"{summary.resumed} of {summary.messages} messages were already sent to {scope}; the rest made no request"


def person_id_for(device: str) -> str:
    """A person id (the server's pattern) named after a device id."""
    return PERSON_ID_BAD.sub("-", device)[:PERSON_ID_MAX] or "replay"


def pair(args: argparse.Namespace, device: str, uwb: UwbData | None) -> tuple[str, str | None, str] | None:
    """(person id, tag id or None, note for the user) to register before the replay, or None for none.

    A person is registered when ``--person`` is given or a UWB file is (phone and tag are one person);
    the tag is ``--tag`` or the UWB file's only tag. ``--no-pair``: None.
    """
    if args.no_pair or (args.person is None and uwb is None):
        return None
    person = args.person or person_id_for(device)
    tags = ([args.tag] if args.tag else list(uwb.tags)) if uwb is not None else []
    if len(tags) == 1:
        return person, tags[0], ""
    note = (
        f"the UWB file has {len(tags)} tags ({', '.join(tags)}): give --tag to say which one is this phone's; "
        "pairing the phone only"
        if tags
        else ""
    )
    return person, None, note
