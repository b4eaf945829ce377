"""What a re-track after late data costs: a long simulated walk served by an in-process runtime,
with a stretch of the phone's data delivered after the fixes for it (a spool after a Wi-Fi outage).

    python scripts/bench_retrack.py [--walk 1200] [--late-from 0.9] [--late-to 0.95] [--window 0 120]

For each ``retrack_window_s`` given: the re-track's CPU time (trackers in the runtime's thread, so
it includes the tracking), the messages it fed, the fused track's error against the truth from
the late time on and over the whole walk, and its largest distance from ``humantrack track``'s
(``run_tracker``) at the same pose times. Messages are delivered as fast as the runtime takes them,
so ingest goes on while the re-track reads the store. Run it with ``taskset -c 1`` on a noisy machine.
"""

from __future__ import annotations

import argparse
import asyncio
import tempfile
import time
from pathlib import Path

import numpy as np

from server.batches import PhoneBatch, UwbBatch
from server.cli.bench_throughput import long_walk
from server.config import Settings
from server.runtime import Runtime
from server.store import Person, Store
from tracker.person import run_tracker
from tracker.types import ImuChunk

DELAY_NS = 50_000_000  # network delay of a message delivered live


def _messages(rec, piece_s: float = 0.25) -> tuple[list[PhoneBatch], list[UwbBatch]]:
    phone: list[PhoneBatch] = []
    uwb: list[UwbBatch] = []
    sensors: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for item in rec.stream(piece_s):
        if isinstance(item, ImuChunk):
            sensors[item.sensor] = (item.t_ns, item.xyz)
            continue
        if sensors:
            t1 = max(int(t[-1]) for t, _ in sensors.values())
            phone.append(PhoneBatch("ph", "s1", len(phone), t1 + DELAY_NS, sensors))
            sensors = {}
        uwb.append(UwbBatch("tag", int(item.t_ns[-1]) + DELAY_NS, "master", f"u{len(uwb)}", item))
    return phone, uwb


def _late_order(phone, uwb, late_from: float, late_to: float) -> list[PhoneBatch | UwbBatch]:
    """In time order, but the phone's messages in [late_from, late_to) of the walk arrive after
    the fixes for that stretch, when the outage ends."""
    a, b = int(len(phone) * late_from), int(len(phone) * late_to)
    ta, tb = phone[a].t_range()[0], phone[b].t_range()[0]

    def t_end(x):
        return x.t_range()[1]

    spool_ns = phone[b].received_ns + DELAY_NS
    late = [PhoneBatch(x.device_id, x.session_id, x.message_id, spool_ns, x.sensors) for x in phone[a:b]]
    return (
        sorted(phone[:a] + [u for u in uwb if t_end(u) < ta], key=t_end)
        + [u for u in uwb if ta <= t_end(u) < tb]
        + late
        + sorted(phone[b:] + [u for u in uwb if t_end(u) >= tb], key=t_end)
    )


def run(rec, order, window_s: float, offline: np.ndarray) -> dict[str, float]:
    cost: list[float] = []
    retrack = Runtime._retrack

    def timed(self, p):
        t0 = time.process_time()
        retrack(self, p)
        cost.append(time.process_time() - t0)

    with tempfile.TemporaryDirectory() as d:
        store = Store(Path(d) / "h.sqlite").open()
        try:
            store.put_site(rec.site)
            store.put_person(Person("w", device_id="ph", tag_id="tag"))
            rt = Runtime(store, Settings(tracker_workers=0, retrack_window_s=window_s))
            rt._retrack = timed.__get__(rt)  # type: ignore[method-assign]
            rt.start(rebuild=False)
            rt.ready.wait(10)
            for x in order:
                if isinstance(x, PhoneBatch):
                    asyncio.run(store.ingest_phone(x, False))
                    rt.submit_phone("w", x)
                else:
                    asyncio.run(store.ingest_uwb([x], False))
                    rt.submit_uwb("w", x)
                while rt.inbox_depth > 50:
                    time.sleep(0.001)
            rt.stop()
            store.wait_written()
            out = store.session_output("s1")
            events = [e for e in out.events if e.event == "retrack"]
        finally:
            store.close()
    f = np.array([[p.t_ns, p.x, p.y] for p in out.poses if p.source == "fused"])
    t = rec.truth.t_ns
    err = np.hypot(f[:, 1] - np.interp(f[:, 0], t, rec.truth.x), f[:, 2] - np.interp(f[:, 0], t, rec.truth.y))
    after = f[:, 0] >= events[0].t_ns if events else np.zeros(len(f), bool)
    _, i, j = np.intersect1d(f[:, 0], offline[:, 0], return_indices=True)
    return {
        "retracks": len(events),
        "cpu_s": sum(cost),
        "messages": rt.counters["retracked_messages"],
        "after_mean": float(err[after].mean()) if after.any() else float("nan"),
        "after_p95": float(np.percentile(err[after], 95)) if after.any() else float("nan"),
        "mean": float(err.mean()),
        "to_offline": float(np.hypot(*(f[i, 1:] - offline[j, 1:]).T).max()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--walk", type=float, default=1200.0, help="walk length (s)")
    ap.add_argument(
        "--late-from", type=float, default=0.9, help="the late stretch's start (fraction of the walk)"
    )
    ap.add_argument("--late-to", type=float, default=0.95, help="... and its end")
    ap.add_argument("--window", type=float, nargs="+", default=[0.0, 120.0], help="retrack_window_s values")
    args = ap.parse_args()
    rec = long_walk(args.walk)
    phone, uwb = _messages(rec)
    order = _late_order(phone, uwb, args.late_from, args.late_to)
    out = run_tracker([c for b in phone for c in b.chunks()], fixes=rec.fixes, site=rec.site)
    offline = np.array([[p.t_ns, p.x, p.y] for p in out.poses if p.source == "fused"])
    print(
        f"{args.walk:.0f} s walk, {len(order)} messages; phone late from {args.late_from:.0%} to {args.late_to:.0%}"
    )
    print(
        "| retrack_window_s | re-tracks | CPU (s) | messages fed | error after (mean / p95, m) "
        "| error, whole walk (m) | from the offline track, max (m) |"
    )
    print("|---:|---:|---:|---:|---|---:|---:|")
    for w in args.window:
        r = run(rec, order, w, offline)
        print(
            f"| {w:g} | {r['retracks']} | {r['cpu_s']:.2f} | {r['messages']} | "
            f"{r['after_mean']:.3f} / {r['after_p95']:.3f} | {r['mean']:.3f} | {r['to_offline']:.3f} |"
        )


if __name__ == "__main__":
    main()
