"""Store throughput: phone messages through the one SQLite writer with group commit (issue 10).

    python scripts/bench_store.py [--phones 1000] [--seconds 5] [--synchronous FULL]

Each of ``--phones`` phones sends ``--seconds`` one-second messages (80 Hz accelerometer,
gyroscope and magnetometer: 240 samples each), all submitted at once as the ingest routes would
(``Store.ingest_phone``, each resolving after its COMMIT). Prints samples/s and messages/s of
store throughput (submit of the first to COMMIT of the last) and the number of transactions.
The samples are compressed before (as ``serve --ingest-workers`` does, in the ingest processes)
unless ``--pack-in-writer``.
"""

from __future__ import annotations

import argparse
import asyncio
import tempfile
import time
from pathlib import Path

import numpy as np

from server.batches import PhoneBatch
from server.store import Store

#: Samples per sensor in a one-second message at 80 Hz.
PER_SENSOR = 80
SENSORS = ("accelerometer", "gyroscope", "magnetometer")


def batches(phones: int, seconds: int) -> list[PhoneBatch]:
    rng = np.random.default_rng(1)
    t0 = time.time_ns() - seconds * 10**9
    out = []
    for k in range(seconds):
        t = t0 + k * 10**9 + np.arange(PER_SENSOR, dtype=np.int64) * 12_500_000
        for p in range(phones):
            sensors = {s: (t.copy(), rng.normal(size=(PER_SENSOR, 3))) for s in SENSORS}
            out.append(PhoneBatch(f"phone-{p}", f"sess-{p}", k + 1, time.time_ns(), sensors))
    return out


async def run(store: Store, todo: list[PhoneBatch]) -> float:
    t0 = time.perf_counter()
    await asyncio.gather(*(store.ingest_phone(b, True) for b in todo))
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--phones", type=int, default=1000)
    ap.add_argument("--seconds", type=int, default=5)
    ap.add_argument("--synchronous", default="FULL")
    ap.add_argument(
        "--pack-in-writer",
        action="store_true",
        help="compress the samples in the writer thread (single-process serve) instead of before, "
        "as the ingest processes do",
    )
    a = ap.parse_args()
    todo = batches(a.phones, a.seconds)
    if not a.pack_in_writer:
        for b in todo:
            b.pack()
    n = sum(b.n_samples for b in todo)
    with tempfile.TemporaryDirectory() as d:
        store = Store(Path(d) / "h.db", a.synchronous, batch_max=512).open()
        try:
            wall = asyncio.run(run(store, todo))
            commits = store._writer.commits if store._writer else 0  # noqa: SLF001 - a figure, read only
        finally:
            store.close()
    print(f"{len(todo)} messages, {n} samples in {wall:.2f} s: {n / wall / 1e6:.2f} M samples/s, "
          f"{len(todo) / wall:.0f} messages/s, {commits} transactions (synchronous={a.synchronous}, "
          f"{'packed in the writer' if a.pack_in_writer else 'packed before'})")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
