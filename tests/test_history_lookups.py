"""The filter's fast lookups give the same answers as the plain scans they replace."""

from __future__ import annotations

import numpy as np
import pytest

from tracker.pdr import History
from tracker.settings import TrackerSettings
from tracker.uwb_history import UwbHistory


def _series(rng: np.random.Generator, n: int, gap_share: float) -> np.ndarray:
    dt = rng.integers(5_000_000, 15_000_000, n)  # 5-15 ms
    dt[rng.random(n) < gap_share] = 400_000_000  # gaps of 0.4 s
    return np.cumsum(dt).astype(np.int64)


@pytest.mark.parametrize("hot", [True, False])  # times kept as a list (Θ) or as an int64 array
def test_covers_and_index_equal_the_sample_by_sample_check_and_searchsorted(hot: bool) -> None:
    rng = np.random.default_rng(3)
    gap_ns, slack_ns = 200_000_000, 50_000_000
    for gap_share in (0.0, 0.01):
        t = _series(rng, 3000, gap_share)
        # A short memory, so that the buffers are compacted while the series grows.
        fast, plain = History(1, int(2e9), gap_ns, hot=hot), History(1, int(2e9), hot=not hot)
        lo = 0
        while lo < len(t):
            hi = min(len(t), lo + int(rng.integers(1, 120)))
            fast.append(t[lo:hi], np.zeros(hi - lo))
            plain.append(t[lo:hi], np.zeros(hi - lo))
            lo = hi
            last = int(t[hi - 1])
            for _ in range(20):
                t0 = int(rng.integers(int(fast.t[0]) - 10**8, last + 10**8))
                t1 = t0 + int(rng.choice([0, 10**7, 10**8, 10**9, 3 * 10**9]))
                # ... and intervals that end just after the last sample (within the slack)
                t1b = last + int(rng.integers(-slack_ns, slack_ns))
                for a, b in ((t0, t1), (min(t0, t1b), t1b)):
                    assert fast.covers(a, b, slack_ns, gap_ns) == plain.covers(a, b, slack_ns, gap_ns)
                assert fast.index(t0) == int(np.searchsorted(fast.t, t0))


def test_uwb_positions_found_by_binary_search_equal_the_scan_of_all_points() -> None:
    rng = np.random.default_rng(5)
    s = TrackerSettings()
    hist = UwbHistory(s)
    t = 0
    for _ in range(400):
        t += int(rng.integers(20_000_000, 300_000_000))
        x, y, sig = (float(v) for v in rng.normal(size=3))
        hist.add(t, x, y, abs(sig))
        hist.trim(t)
        q = t - int(rng.integers(0, int(s.uwb_history_s * 1e9)))
        got = hist.position(q)
        # The same question asked of a history that cannot search (out of order from the start).
        scan = UwbHistory(s)
        scan._ordered = False
        scan.points.extend(hist.points)
        scan._times.extend(hist._times)
        want = scan.position(q)
        assert (got is None) == (want is None)
        if got is not None and want is not None:
            assert got[0].tolist() == want[0].tolist() and got[1:] == want[1:]
